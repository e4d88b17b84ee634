"""Driver runs shared by ``test_driver*.py`` and ``test_checkpoint*.py`` (each run once per pytest run).

A probe env, two vmapped seeds, three chunks of four updates: run straight through, and run with a
Ctrl-C after the first chunk and then resumed. Every run compiles the same chunk program, which the
persistent compilation cache (conftest) serves after the first.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import signal
import tempfile

from winjax.ppo import HParams, PPOConfig
from winjax.ppo import probes as P
from winjax.ppo.driver import RunConfig, train

ENV = P.ObsActionProbe(scale=0.5)

# ``winjax train --set`` settings of a tiny run on the window env (C MuJoCo), shared by the command-line
# tests so that the compilation cache serves one program to all of them.
TINY_TRAIN = (
    "ppo.num_envs=4",
    "ppo.unroll_length=4",
    "ppo.num_minibatches=1",
    "ppo.num_epochs=1",
    "ppo.policy_hidden=8",
    "ppo.value_hidden=8",
    "env.max_steps=6",
    "env.nthread=1",
    "run.eval_every=1",
    "run.eval_episodes=2",
    "ppo.demo_slot=0",
)
CONFIG = PPOConfig(
    num_envs=4,
    unroll_length=4,
    num_minibatches=2,
    num_epochs=2,
    num_updates=12,
    policy_hidden=(8, 8),
    value_hidden=(8, 8),
)
HP = HParams.create(policy_lr=3e-3, value_lr=1e-2, gamma=0.8)
SEEDS = 2
__all__ = ["train"]
RUN = RunConfig(seed=7, seeds=SEEDS, eval_every=4, eval_episodes=4, eval_steps=3)
KW = dict(progress=False)


@functools.cache
def base_dir() -> str:
    path = tempfile.mkdtemp(prefix="winjax-driver-")
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path


def run(name: str, run: RunConfig = RUN, **kw):
    return train(ENV, CONFIG, HP, run, out_dir=f"{base_dir()}/{name}", **{**KW, **kw})


@functools.cache
def straight():
    """12 updates without a break."""
    return run("straight")


def _ctrl_c_after_first_chunk(info):
    if info.updates == 4:
        signal.raise_signal(signal.SIGINT)  # what a Ctrl-C at the terminal delivers


@functools.cache
def interrupted():
    """Ctrl-C during the second chunk's bookkeeping: the run saves and stops after 4 updates."""
    return run("broken", callbacks=[_ctrl_c_after_first_chunk])


@functools.cache
def resumed():
    interrupted()
    return run("broken", resume=True)
