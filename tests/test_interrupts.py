"""Ctrl-C at any moment: during start-up, set-up, a compile, training, an eval or a checkpoint write the
run stops cleanly (exit code 130, one line, no traceback) and a resume computes what an uninterrupted
run does.

The signal is sent by the process itself at a named point (`winjax.interrupts.point`, through
``WINJAX_SIGINT_AT``), so each test hits its point exactly; one test also sends it from outside. The
driver's points use the probe runs of ``driver_runs`` (compiled once, served by the persistent cache);
the command line's own handling runs ``winjax train`` in a subprocess.
"""

import os
import signal
import subprocess
import sys

import driver_runs as runs
import jax
import numpy as np
import pytest

from winjax import interrupts
from winjax.ppo import checkpoint as ckpt

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
TINY = [
    "ppo.num_envs=2",
    "ppo.unroll_length=2",
    "ppo.num_minibatches=1",
    "ppo.num_epochs=1",
    "ppo.policy_hidden=4",
    "ppo.value_hidden=4",
    "env.max_steps=4",
    "env.nthread=1",
    "run.eval_every=1",
    "run.eval_episodes=1",
    "run.budget_updates=1",
]


def _leaves(tree):
    return [
        np.asarray(jax.random.key_data(x) if jax.numpy.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


def _saved_step(out_dir):
    store = ckpt.CheckpointStore(os.path.join(out_dir, ckpt.CHECKPOINT_SUBDIR), read_only=True)
    try:
        return store.latest_step()
    finally:
        store.close()


# (point, updates done when the run stops): chunks of 4 updates, a checkpoint after each.
POINTS = [("setup", 0), ("compile", 0), ("train:2", 8), ("eval", 4), ("checkpoint:2", 8)]


@pytest.mark.parametrize("at, updates", POINTS, ids=[p for p, _ in POINTS])
def test_ctrl_c_at_each_point_stops_cleanly_and_the_resume_is_exact(at, updates, monkeypatch, capsys):
    name = "sigint-" + at.replace(":", "-")
    monkeypatch.setenv(interrupts.SIGINT_AT_ENV, at)
    broken = runs.run(name)
    monkeypatch.delenv(interrupts.SIGINT_AT_ENV)
    err = capsys.readouterr().err
    assert broken.stop_reason == "interrupted" and broken.updates == updates
    assert err.count("winjax: interrupted") == 1 and "Traceback" not in err, err
    # What was trained is saved; nothing is saved when nothing was.
    assert _saved_step(broken.out_dir) == (updates or None)
    if at == "setup":
        assert broken.compile_s == 0.0  # a Ctrl-C during set-up does not wait for the compiles

    resumed = runs.run(name, resume=True)
    straight = runs.straight()
    assert resumed.stop_reason == "budget" and resumed.updates == 12
    assert resumed.history["updates"] == straight.history["updates"]  # every metric, bit for bit
    assert resumed.history["evals"] == straight.history["evals"]
    for a, b in zip(_leaves(resumed.carry), _leaves(straight.carry), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.fixture(autouse=True)
def _sigint_reaches_the_commands():
    # A process started in the background by a shell without job control has SIGINT ignored, and its
    # children inherit that. A handler of its own is reset to the default in a child, so the commands
    # below take Ctrl-C as a terminal's foreground process does, whatever started the tests.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _winjax_train(out, *extra, sigint_at=None, **kw):
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop(interrupts.SIGINT_AT_ENV, None)
    if sigint_at:
        env[interrupts.SIGINT_AT_ENV] = sigint_at
    argv = [
        sys.executable,
        "-m",
        "winjax.cli",
        "train",
        "--out",
        out,
        "--no-progress",
        *extra,
        "--set",
        *TINY,
    ]
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_cli_ctrl_c_during_start_up_exits_130_with_one_line(tmp_path):
    """Before any env or program exists: the first Ctrl-C ends the command at once."""
    out = str(tmp_path / "run")
    proc = _winjax_train(out, sigint_at="startup")
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 130, stderr
    assert stderr.split() == ["winjax:", "interrupted"] and not stdout, stderr
    assert not os.path.exists(out)


def test_cli_ctrl_c_from_outside_before_the_first_update_exits_130(tmp_path):
    """A real SIGINT from another process once the run has announced itself (its set-up, or just before):
    exit code 130, one line about it, no traceback and no checkpoint."""
    out = str(tmp_path / "run")
    proc = _winjax_train(out, "--resume")
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith("winjax: preset"):
            break
    proc.send_signal(signal.SIGINT)
    stdout, rest = proc.communicate(timeout=600)
    stderr = "".join(lines) + rest
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "Traceback" not in stdout, stderr
    assert sum("interrupted" in line for line in stderr.splitlines()) == 1, stderr
    assert not os.path.isdir(os.path.join(out, ckpt.CHECKPOINT_SUBDIR)) or _saved_step(out) is None


def test_a_ctrl_c_inside_a_garbage_collector_callback_is_raised_at_the_next_point():
    """Python prints and drops an exception raised in a gc callback (JAX registers one): a Ctrl-C that
    lands there is kept and raised at the next point instead of being lost."""
    import gc

    from winjax import interrupts

    def callback(phase, info):
        interrupts._abort(signal.SIGINT, sys._getframe())

    gc.callbacks.append(callback)
    try:
        gc.collect()
    finally:
        gc.callbacks.remove(callback)
    with pytest.raises(KeyboardInterrupt):
        interrupts.point("setup")
    interrupts.point("setup")  # raised once
    with pytest.raises(KeyboardInterrupt):
        interrupts._abort(signal.SIGINT, sys._getframe())  # outside a callback: at once
