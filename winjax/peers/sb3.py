"""SB3's PPO on winjax's own physics: the convergence benchmark's third peer.

PyBullet + SB3 (`winjax.bench.pybullet_peer`) differs from winjax in its simulator and its learner at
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

import argparse
import dataclasses
import functools
import sys

from winjax.bench.provenance import versions as _versions
from winjax.peers import sb3_runner

__all__ = ["peer_env_config", "train"]


def versions() -> dict:
    return _versions(("mujoco", "jax", "stable_baselines3", "torch", "gymnasium", "numpy"))


def train(
    env_config,
    budget_s: float,
    seed: int = 0,
    eval_every_steps: int = 10_000,
    eval_episodes: int = 16,
    success_threshold: float = 0.9,
    patience: int = 3,
    n_envs: int = 1,
    *,
    env_rate_s: float = 0.0,
    threads: int = 1,
    note: str | None = None,
    verbose: bool = True,
    **sb3_overrides,
) -> dict:
    """Trains SB3 PPO on ``env_config``'s task (an `EnvConfig`) in winjax's C MuJoCo env (one thread per env, as SB3
    steps its envs one after another); see `winjax.peers.sb3_runner.train_sb3` for the clock, evals and
    stopping. ``env_rate_s`` > 0 first measures the env's random-action rate for that long."""
    from winjax.env import make_env
    from winjax.env.gym import WindowEnv

    config = dataclasses.replace(env_config, backend="c", nthread=1)
    env = make_env(config)  # one env: its jitted reset and step serve every WindowEnv over it
    env_rate = sb3_runner.measure_env_rate(WindowEnv(env=env), env_rate_s, seed) if env_rate_s > 0 else None
    run = sb3_runner.train_sb3(
        functools.partial(WindowEnv, env=env),
        WindowEnv(env=env),
        budget_s,
        seed,
        eval_every_steps,
        eval_episodes,
        success_threshold,
        patience,
        n_envs,
        threads=threads,
        verbose=verbose,
        **sb3_overrides,
    )
    return dict(
        benchmark="peer_sb3_winjax",
        date=run.pop("date"),
        config=dict(
            budget_s=budget_s,
            seed=seed,
            eval_every_steps=eval_every_steps,
            eval_episodes=eval_episodes,
            eval_seeds=f"reset(seed={sb3_runner.EVAL_SEED_BASE} + i), i < {eval_episodes}",
            success_threshold=success_threshold,
            patience=patience,
            n_envs=n_envs,
            vec_env="DummyVecEnv (one process) of winjax.env.gym.WindowEnv",
            env=dataclasses.asdict(config),
            sb3=run.pop("sb3"),
        ),
        versions=versions(),
        device=sb3_runner.device_info(note),
        env_steps_per_s_random=env_rate,
        **{k: v for k, v in run.items() if k != "device"},
    )


def peer_env_config(max_steps: int, scene=None):
    """The PyBullet peer's task on winjax's physics: the 21-number state, `EnvConfig.shaped`'s shaping
    (the weights the PyBullet env copies) and its episode length, so that only the simulator differs."""
    from winjax.env import EnvConfig

    extra = {} if scene is None else {"scene": scene}
    return EnvConfig.shaped(backend="c", nthread=1, observation="paper", max_steps=max_steps, **extra)


def main(argv=None) -> dict:
    from winjax.bench.provenance import write_result

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget-s", type=float, default=600.0, help="training seconds (evals excluded)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=10_000, help="env steps between evals")
    ap.add_argument("--eval-episodes", type=int, default=16)
    ap.add_argument("--threshold", type=float, default=0.9, help="success rate that stops the run")
    ap.add_argument("--patience", type=int, default=3, help="consecutive evals at the threshold")
    ap.add_argument("--max-steps", type=int, default=200, help="episode truncation")
    ap.add_argument("--n-envs", type=int, default=1, help="envs in one DummyVecEnv")
    ap.add_argument(
        "--env-rate-s", type=float, default=10.0, help="seconds of the random-action rate (0: skip)"
    )
    ap.add_argument("--note", default=None, help="stored with the device, e.g. 'shared CPU'")
    ap.add_argument("--out", default=None, help="JSON file to write")
    args = ap.parse_args(argv)
    res = train(
        peer_env_config(args.max_steps),
        args.budget_s,
        args.seed,
        args.eval_every,
        args.eval_episodes,
        args.threshold,
        args.patience,
        args.n_envs,
        env_rate_s=args.env_rate_s,
        note=args.note,
    )
    last = res["evals"][-1]
    print(f"SB3 PPO on winjax's physics (C MuJoCo), {res['device']['device']} ({res['device']['processor']})")
    if res["env_steps_per_s_random"] is not None:
        print(f"  random-action env rate: {res['env_steps_per_s_random']:,.0f} steps/s")
    print(
        f"  training: {res['env_steps']:,d} env steps in {res['wall_s']:.0f} s = {res['train_steps_per_s']:,.0f} "
        f"steps/s (evals {res['eval_wall_s']:.0f} s more)"
    )
    print(
        f"  last eval: success {last['success_rate']:.2f}, pickup {last['pickup_rate']:.2f}, "
        f"collision {last['collision_rate']:.2f}, return {last['mean_return']:+.3f}"
    )
    if args.out:
        write_result(args.out, res)
        print(f"  wrote {args.out}")
    return res


if __name__ == "__main__":
    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()
    sys.exit(0 if main() else 1)
