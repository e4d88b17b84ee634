"""The training driver: chunked updates with evals, records, Ctrl-C and exact resume, stopping rules,
and eval metrics from the window task's flags."""

import csv
import functools
import json
import os

import driver_runs as runs
import jax
import numpy as np
import pytest

from winjax.ppo import records
from winjax.ppo.driver import RunConfig, nonfinite_warnings


def _leaves(tree):
    return [
        np.asarray(jax.random.key_data(x) if jax.numpy.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


def test_straight_run_records_every_update_and_eval():
    r = runs.straight()
    assert r.stop_reason == "budget" and r.updates == 12
    assert r.env_steps == 12 * runs.CONFIG.batch_size
    assert len(r.history["updates"]) == 12 * runs.SEEDS
    assert [e["update"] for e in r.evals] == [4, 4, 8, 8, 12, 12]
    assert all(e["success_rate"] is None for e in r.evals)  # probes have no task flags
    out = r.out_dir
    with open(os.path.join(out, records.UPDATES_CSV)) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12 * runs.SEEDS
    assert {r["nonfinite_actions"] for r in rows} == {"0"}  # counted, and none in a normal run
    with open(os.path.join(out, records.EVALS_CSV)) as f:
        assert len(f.readlines()) == 1 + 3 * runs.SEEDS
    with open(os.path.join(out, records.METRICS_JSON)) as f:
        saved = json.load(f)
    assert saved["history"]["updates"] == r.history["updates"]
    assert os.path.getsize(os.path.join(out, records.PLOT_PNG)) > 1000
    assert os.listdir(os.path.join(out, "tb"))  # tensorboardX is installed here
    # It learns: the deterministic action moves towards scale * obs, so the eval return rises.
    first, last = r.evals[0]["episode_return"], r.final_eval()[0]["episode_return"]
    assert last > first


def test_nonfinite_values_are_warned_about_per_chunk():
    clean = [
        {"update": u, "seed": s, "nonfinite_rows": 0, "nonfinite_actions": 0}
        for u in range(4, 8)
        for s in (0, 1)
    ]
    assert nonfinite_warnings(clean, 4, 7) == []
    bad = [dict(r, nonfinite_actions=(0, 0, 3, 1)[r["update"] - 4]) for r in clean]
    (line,) = nonfinite_warnings(bad, 4, 7)
    assert line.startswith("winjax: warning: updates 4-7: the policy gave 8 non-finite actions"), line


def test_callbacks_see_every_hook_and_the_loop_state_is_saved_typed():
    from winjax.ppo.callbacks import Callback
    from winjax.ppo.driver import LoopState

    class Recorder(Callback):
        def __init__(self):
            self.calls = []

        def start(self, start):
            self.calls.append(("start", start.updates, start.max_updates))

        def chunk(self, info):
            self.calls.append(("chunk", info.first, info.updates, len(info.update_rows)))

        def saved(self, record):
            self.calls.append(("saved", LoopState(**record["driver"]).updates))

        def end(self, record):
            self.calls.append(("end", record["driver"]["stop_reason"]))

    rec = Recorder()
    r = runs.run("callbacks", callbacks=[rec])
    chunks = [("chunk", u, u + 4, 4 * runs.SEEDS) for u in (0, 4, 8)]
    saves = [("saved", u) for u in (4, 8, 12)]
    assert rec.calls == [
        ("start", 0, 12),
        *[c for pair in zip(chunks, saves, strict=True) for c in pair],
        ("end", "budget"),
    ]
    assert r.history["updates"] == runs.straight().history["updates"]


def test_ctrl_c_saves_and_resume_is_exact():
    broken = runs.interrupted()
    assert broken.stop_reason == "interrupted" and broken.updates == 4
    resumed = runs.resumed()
    straight = runs.straight()
    assert resumed.updates == 12
    assert resumed.history["updates"] == straight.history["updates"]  # every metric, bit for bit
    assert resumed.history["evals"] == straight.history["evals"]
    for a, b in zip(_leaves(resumed.carry), _leaves(straight.carry), strict=True):
        np.testing.assert_array_equal(a, b)


def test_existing_checkpoint_needs_resume_and_the_same_settings():
    out = runs.straight().out_dir
    with pytest.raises(ValueError, match="already holds a checkpoint"):
        runs.train(runs.ENV, runs.CONFIG, runs.HP, runs.RUN, out_dir=out, **runs.KW)
    with pytest.raises(ValueError, match="other settings.*policy_lr"):
        hp = runs.HP.replace(policy_lr=runs.HP.policy_lr * 2)
        runs.train(runs.ENV, runs.CONFIG, hp, runs.RUN, out_dir=out, resume=True, **runs.KW)


def test_resume_of_a_finished_run_stops_at_once_and_budget_extends_it():
    r = runs.run("straight", resume=True)
    assert r.stop_reason == "budget" and r.updates == 12 and r.compile_s == 0.0
    assert r.history == runs.straight().history


def test_threshold_stops_after_patience_consecutive_evals():
    # Every eval return of this probe is above -10: the criterion holds at once, so two chunks run.
    run = runs.RUN.replace(success_threshold=None, return_threshold=-10.0, patience=2, budget_updates=40)
    r = runs.train(runs.ENV, runs.CONFIG, runs.HP, run, **runs.KW)
    assert r.stop_reason == "threshold" and r.updates == 8 and r.out_dir is None
    assert r.history["updates"] == runs.straight().history["updates"][: 8 * runs.SEEDS]
    assert RunConfig(success_threshold=0.5).met([{"success_rate": 0.6}, {"success_rate": 0.5}])
    assert not RunConfig(success_threshold=0.5).met([{"success_rate": 0.6}, {"success_rate": None}])


def test_eval_reads_the_window_task_flags():
    """C MuJoCo env where the first step picks the window up and collides: both flags, length 1."""
    from winjax.env import EnvConfig, make_env
    from winjax.ppo import make_ppo
    from winjax.ppo.evaluation import evaluate, has_task_flags

    env = make_env(
        EnvConfig(backend="c", max_steps=4, pickup_threshold=10.0, collision_margin=10.0, nthread=1)
    )
    assert has_task_flags(env) and not has_task_flags(runs.ENV)
    ppo = make_ppo(env, runs.CONFIG)
    learner = ppo.init(jax.random.key(0), runs.HP).learner
    keys = jax.random.split(jax.random.key(1), 3)
    ev = jax.jit(lambda lrn: evaluate(ppo, lrn, keys, 3))(learner)
    assert float(ev.pickup_rate) == 1.0 and float(ev.collision_rate) == 1.0
    assert float(ev.success_rate) == 0.0 and float(ev.episode_length) == 1.0 and float(ev.ended) == 1.0
    # +1 pickup and -1 collision on the same step.
    np.testing.assert_allclose(float(ev.episode_return), 0.0, atol=1e-6)


def test_parked_evals_score_as_unparked_ones():
    """Ended eval episodes sit at their start (cheap physics) instead of where they ended: same scores."""
    from winjax.env import EnvConfig, make_env
    from winjax.ppo import make_ppo
    from winjax.ppo.evaluation import _evaluate

    # Margin 0.3 m: some starts collide at once, others run on; every step is a chance to end.
    env = make_env(EnvConfig(backend="c", max_steps=8, collision_margin=0.3, nthread=1))
    ppo = make_ppo(env, runs.CONFIG)
    learners = jax.vmap(lambda k: ppo.init(k, runs.HP).learner)(jax.random.split(jax.random.key(0), 2))
    keys = jax.random.split(jax.random.key(3), 4)
    got = {
        park: jax.jit(lambda lr, park=park: _evaluate(ppo, lr, keys, 6, early_exit=False, park_ended=park))(
            learners
        )
        for park in (True, False)
    }
    assert 0.0 < float(np.mean(got[True].ended)) and float(np.min(got[True].episode_length)) < 6
    for name, w in vars(got[False]).items():
        np.testing.assert_allclose(
            np.asarray(getattr(got[True], name)), np.asarray(w), rtol=1e-6, err_msg=name
        )


def test_evaluate_seeds_equals_evaluate_vmapped_over_seeds():
    """The driver's eval (seeds inside, stops once all episodes ended) against `evaluate` vmapped."""
    from winjax.env import EnvConfig, make_env
    from winjax.ppo import make_ppo
    from winjax.ppo.evaluation import early_exit_default, evaluate, evaluate_seeds

    # Collisions end every episode at its first step: the while loop stops long before 50 steps.
    env = make_env(EnvConfig(backend="c", max_steps=60, collision_margin=10.0, nthread=1))
    keys = jax.random.split(jax.random.key(1), 3)
    for e in (runs.ENV, env):
        assert early_exit_default(e)  # on a CPU evals stop early, whatever the env
        ppo = make_ppo(e, runs.CONFIG)
        init = jax.vmap(lambda k, ppo=ppo: ppo.init(k, runs.HP).learner)
        learners = init(jax.random.split(jax.random.key(0), 2))
        want = jax.jit(jax.vmap(functools.partial(evaluate, ppo, keys=keys, steps=50)))(learners)
        got = jax.jit(functools.partial(evaluate_seeds, ppo, keys=keys, steps=50))(learners)
        for name, w in vars(want).items():
            np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(w), rtol=1e-6, err_msg=name)
        assert np.shape(got.episode_return) == (2,)
