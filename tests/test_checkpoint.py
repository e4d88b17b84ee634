"""Orbax checkpoints: a save that dies midway leaves the previous one the latest, a checkpoint loads
for evaluation in one call, its arrays keep their tree paths, and one of the first format still loads
and resumes."""

import os
import shutil

import driver_runs as runs
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax.ppo import checkpoint as ckpt


def _copy_run(name):
    src = runs.straight().out_dir
    dst = os.path.join(runs.base_dir(), name)
    shutil.copytree(src, dst)
    return dst


def test_load_checkpoint_and_policy_in_one_call():
    r = runs.straight()
    ck = ckpt.load_checkpoint(r.out_dir)
    assert ck.step == 12 and ck.seeds == runs.SEEDS and ck.config == runs.CONFIG
    assert ck.history["updates"] == r.history["updates"]
    np.testing.assert_array_equal(np.asarray(ck.hparams.policy_lr), np.asarray(r.hparams.policy_lr))
    obs = jnp.array([[-1.0], [1.0]])
    for seed in range(runs.SEEDS):
        np.testing.assert_array_equal(ckpt.load_policy(r.out_dir, seed)(obs), r.policy(seed)(obs))
    with pytest.raises(ValueError, match="cannot be rebuilt"):
        ck.make_env()  # a probe: only the window env is rebuilt from a checkpoint
    with pytest.raises(FileNotFoundError):
        ckpt.load_checkpoint(os.path.join(runs.base_dir(), "nowhere"))


def test_a_save_killed_midway_leaves_the_previous_checkpoint():
    out = _copy_run("crash")
    directory = os.path.join(out, ckpt.CHECKPOINT_SUBDIR)
    r = runs.straight()
    with ckpt.CheckpointStore(directory) as store:
        assert store.latest_step() == 12
        keys = jax.random.split(jax.random.key(0), 4)
        # The arrays are written first; the metadata then fails to serialise, as a crash would stop it.
        with pytest.raises(TypeError):
            store.save(16, r.carry, keys, {"history": object()})
        assert store.latest_step() == 12
    # A process killed mid-write leaves orbax's temporary directory behind: it is never read as a step.
    os.makedirs(os.path.join(directory, "20.orbax-checkpoint-tmp-1234", "learner"))
    assert ckpt.load_checkpoint(out).step == 12
    resumed = runs.run("crash", resume=True, run=runs.RUN.replace(budget_updates=12))
    assert resumed.updates == 12 and resumed.history == r.history


def test_configs_round_trip_through_json():
    import dataclasses
    import json

    from winjax.env import EnvConfig
    from winjax.ppo import HParams, PPOConfig

    cfg = PPOConfig.paper()
    assert ckpt.ppo_config_from_json(ckpt.ppo_config_to_json(cfg)) == cfg
    hp = HParams.paper()
    back = ckpt.hparams_from_json(ckpt.hparams_to_json(hp))
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(hp), strict=True):
        assert a.dtype == b.dtype and np.asarray(a) == np.asarray(b)
    with pytest.raises(ValueError, match=r"PPOConfig has no field\(s\) \['warp'\]"):
        ckpt.ppo_config_from_json(dict(ckpt.ppo_config_to_json(cfg), warp=1))
    # A number of a strategy this version does not register is refused, not dropped.
    with pytest.raises(ValueError, match=r"HParams has no field\(s\) \['toy_increment'\]"):
        ckpt.hparams_from_json(dict(ckpt.hparams_to_json(hp), toy_increment=3))

    env_config = EnvConfig(max_steps=7)
    config = json.loads(json.dumps(dataclasses.asdict(env_config)))
    # The env by its registry name and config; format 1 wrote {"kind": "window", ...}.
    for record in ({"name": "window", "config": config}, {"kind": "window", "config": config}):
        assert ckpt.env_from_json(record).config == env_config
    again = json.loads(json.dumps(ckpt.env_to_json(ckpt.env_from_json(record))))
    assert again == {"name": "window", "config": config}
    assert ckpt.env_to_json(runs.ENV) == {"name": None, "type": "winjax.ppo.probes.ObsActionProbe"}
    with pytest.raises(ValueError, match=r"env \(winjax.ppo.probes.ObsActionProbe\) cannot be rebuilt"):
        ckpt.env_from_json({"kind": "custom", "type": "winjax.ppo.probes.ObsActionProbe"})


def test_leaves_are_stored_under_their_tree_paths():
    r = runs.straight()
    names = set(ckpt._flat(r.carry.learner))
    assert ".params.policy['params']['MLP_0']['Dense_0']['kernel']" in names and ".obs_stats.mean" in names
    assert "['env_state'].physics.context" in ckpt._flat({"env_state": r.carry.env_state})
    with ckpt.CheckpointStore(os.path.join(r.out_dir, ckpt.CHECKPOINT_SUBDIR), read_only=True) as store:
        meta = store.restore_meta()
    assert meta["format"] == ckpt.FORMAT_VERSION == 2 and meta["leaves"]["learner"] == len(names)


def test_a_checkpoint_of_format_1_still_loads_and_resumes(monkeypatch):
    out = _copy_run("format1")
    directory = os.path.join(out, ckpt.CHECKPOINT_SUBDIR)
    r = runs.straight()
    for step in os.listdir(directory):
        shutil.rmtree(os.path.join(directory, step))
    # The writer of format 1: arrays under their positions, the env as {"kind": ...}.
    monkeypatch.setattr(ckpt, "FORMAT_VERSION", 1)
    with ckpt.CheckpointStore(os.path.join(r.out_dir, ckpt.CHECKPOINT_SUBDIR), read_only=True) as new:
        meta = new.restore_meta()
    meta["env"] = {"kind": "custom", "type": meta["env"]["type"]}
    with ckpt.CheckpointStore(directory) as store:
        store.save(12, r.carry, r.eval_keys, meta)
    monkeypatch.undo()
    with ckpt.CheckpointStore(directory, read_only=True) as store:
        assert store.restore_meta()["format"] == 1
    obs = jnp.array([[-1.0], [1.0]])
    np.testing.assert_array_equal(ckpt.load_policy(out, 1)(obs), r.policy(1)(obs))
    resumed = runs.run("format1", resume=True, run=runs.RUN.replace(budget_updates=12))
    assert resumed.updates == 12 and resumed.history == r.history
    meta["format"] = 7
    with ckpt.CheckpointStore(directory) as store:
        store._manager.save(13, args=ckpt.ocp.args.Composite(meta=ckpt.ocp.args.JsonSave(meta)), force=True)
    with pytest.raises(ValueError, match="checkpoint format 7 is not one this winjax reads"):
        ckpt.load_checkpoint(out)


def test_zero_size_leaves_round_trip_through_a_store(tmp_path):
    # MJX Warp's data has empty fields, which orbax refuses to write: they are left out and rebuilt.
    tree = {"a": jnp.arange(3.0), "empty": jnp.zeros((0, 4), jnp.int32), "key": jax.random.key(3)}
    flat = ckpt._flat(tree)
    assert sorted(flat) == ["['a']", "['key']"]
    abstract = jax.eval_shape(lambda: tree)
    back = ckpt._unflat(abstract, flat)
    assert back["empty"].shape == (0, 4) and back["empty"].dtype == jnp.int32
    np.testing.assert_array_equal(back["a"], tree["a"])
    np.testing.assert_array_equal(jax.random.key_data(back["key"]), jax.random.key_data(tree["key"]))
    with pytest.raises(
        ValueError, match=r"has 2 arrays where this run's state has 3 \(missing \[\"\['empty'\]\"\]"
    ):
        ckpt._unflat(jax.eval_shape(lambda: dict(tree, empty=jnp.zeros((1, 4)))), flat)


def test_a_checkpoint_from_before_strategy_state_still_resumes(tmp_path):
    # Earlier versions kept the reset curriculum's state under rest["demo_reset"], and their records
    # lack the hyperparameters and metrics added since.
    from winjax.ppo import records
    from winjax.ppo.strategies.reset import ResetState

    r = runs.straight()
    reset = jax.vmap(lambda b: ResetState.zeros(runs.CONFIG.num_envs).replace(back=b))(jnp.array([3, 40]))
    carry = r.carry.replace(strategy_state={"reset": reset})
    directory = str(tmp_path / ckpt.CHECKPOINT_SUBDIR)
    with ckpt.CheckpointStore(os.path.join(r.out_dir, ckpt.CHECKPOINT_SUBDIR), read_only=True) as new:
        meta = new.restore_meta()
    meta["hparams"] = {k: v for k, v in meta["hparams"].items() if k not in ("reset_pace", "reset_by_motion")}
    rest = {"env_state": carry.env_state, "tracker": carry.tracker, "key": carry.key, "eval": r.eval_keys}
    # Nor did they keep the curriculum's held flags (added since; they restore as False).
    learner, rest = ckpt._flat(carry.learner), ckpt._flat(dict(rest, demo_reset=reset.replace(held=None)))
    with ckpt.CheckpointStore(directory) as store:
        store._manager.save(
            12,
            args=ckpt.ocp.args.Composite(
                learner=ckpt.ocp.args.StandardSave(learner),
                rest=ckpt.ocp.args.StandardSave(rest),
                meta=ckpt.ocp.args.JsonSave(dict(meta, leaves={"learner": len(learner), "rest": len(rest)})),
            ),
            force=True,
        )
    with ckpt.CheckpointStore(directory, read_only=True) as store:
        assert store.restore_meta()["hparams"]["reset_pace"] == [1.0, 1.0]  # the default: the old rule
        got = store.restore(jax.eval_shape(lambda: carry), jax.eval_shape(lambda: r.eval_keys))
    for a, b in zip(
        jax.tree.leaves(got.carry.strategy_state), jax.tree.leaves(carry.strategy_state), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got.carry.strategy_state["reset"].back, [3, 40])

    # The run files take a metric added since as a new column, empty in the earlier rows.
    files = records.RunFiles(
        str(tmp_path / "files"), {"updates": [{"update": 0, "a": 1}], "evals": []}, False
    )
    files.updates([{"update": 1, "a": 2, "b": 3}])
    with open(tmp_path / "files" / records.UPDATES_CSV) as f:
        assert f.read().splitlines() == ["update,a,b", "0,1,", "1,2,3"]
