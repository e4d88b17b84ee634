"""SB3's PPO on winjax's own physics: the convergence benchmark's third peer.

PyBullet + SB3 (`winjax.peers.pybullet`) differs from winjax in its simulator and its learner at
once. This peer runs the PyBullet peer's task (`peer_env_config`: the 21-number state, the same
shaping and episode length) on winjax's simulator (C MuJoCo through `winjax.env.gym.WindowEnv`) and
trains Stable-Baselines3's PPO on it with the PyBullet peer's settings, evals and stopping
(`winjax.peers.sb3_runner`). Against PyBullet + SB3 only the simulator differs; against winjax, the
learner (and winjax's richer observation where its preset uses one).

Needs the ``peers`` extra (stable-baselines3, gymnasium, a CPU torch)::

  python -m winjax.peers.sb3 --budget-s 600 --eval-every 10000 --out peer_sb3_winjax.json

Nothing here starts JAX on import: the command sets XLA's flags first.
"""

from __future__ import annotations

import dataclasses
import functools
import sys

from winjax.bench.provenance import versions as _versions
from winjax.peers import sb3_runner

__all__ = ["peer_env_config", "train"]


def versions() -> dict:
    return _versions(("mujoco", "jax", "stable_baselines3", "torch", "gymnasium", "numpy"))


def train(env_config, budget_s: float, **run) -> dict:
    """Trains SB3 PPO on ``env_config``'s task (an `EnvConfig`) in winjax's C MuJoCo env (one thread per
    env, as SB3 steps its envs one after another); ``run``: `winjax.peers.sb3_runner.train_sb3`'s
    settings, which say how the run is clocked, evaluated and stopped, and SB3's."""
    from winjax.env import make_env
    from winjax.env.gym import WindowEnv

    config = dataclasses.replace(env_config, backend="c", nthread=1)
    env = make_env(config)  # one env: its jitted reset and step serve every WindowEnv over it
    return sb3_runner.train_sb3(
        functools.partial(WindowEnv, env=env),
        WindowEnv(env=env),
        budget_s,
        benchmark="peer_sb3_winjax",
        env=dataclasses.asdict(config),
        vec_env="DummyVecEnv (one process) of winjax.env.gym.WindowEnv",
        versions=versions(),
        **run,
    )


def peer_env_config(max_steps: int, scene=None):
    """The PyBullet peer's task on winjax's physics: the 21-number state, `EnvConfig.shaped`'s shaping
    (the weights the PyBullet env copies) and its episode length, so that only the simulator differs."""
    from winjax.env import EnvConfig

    extra = {} if scene is None else {"scene": scene}
    return EnvConfig.shaped(backend="c", nthread=1, observation="paper", max_steps=max_steps, **extra)


def main(argv=None) -> dict:
    args = sb3_runner.parser(__doc__, out=None).parse_args(argv)
    res = train(peer_env_config(args.max_steps), **sb3_runner.run_settings(args))
    return sb3_runner.finish(res, "SB3 PPO on winjax's physics (C MuJoCo)", args.out, "sb3_peer")


if __name__ == "__main__":
    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()
    sys.exit(0 if main() else 1)
