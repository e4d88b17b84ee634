"""What an untrained policy finds on the paper's task, and what each departure from the paper changes.

The paper leaves the joint speed, the pickup radius and the start states unstated; winjax fixes them
(`docs/task.md`). For the task as built (`EnvConfig.paper()`) and for variants that relax one choice
each, two measurements:

  * ``random``: ``--episodes`` episodes of the full ``--steps`` under an untrained policy's action
    distribution, independent N(0, exp(``--log-std``)^2) per joint and step (Spinning Up's initial
    log std, -0.5, by default), with the env's clipping: the fraction that picks the window up (Wilson
    95 % interval), the median step of the first pickup, and the fractions ended by a collision and
    installed. PPO learns the pickup only from episodes that find it, so this is its first signal.
  * ``scripted``: the joint-space plan of `winjax.env.scripted` at full speed, closed on the task's
    flags (descend until picked up, lift, go to the install pose and wait): the control steps it needs
    to pick up and to install, and the task return that gives (3 - steps/3000, the best a policy can
    expect under the variant) against the paper's threshold of 2.97.

Usage:
  python benchmarks/exploration.py --out runs/exploration.json
  python benchmarks/exploration.py --episodes 4 --steps 50 --variants as-built   # a smoke run
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

# Each variant changes one of the choices the paper leaves open (`EnvConfig` fields).
_FIXED_SCENE = dict(
    window_xy_range=0.0, window_yaw_range=0.0, target_xyz_range=0.0, target_yaw_range=0.0, joint_noise=0.0
)
VARIANTS: dict[str, dict] = {
    "as-built": {},
    "joints-2x": {"action_scale": 2.0},
    "joints-4x": {"action_scale": 4.0},
    "joints-8x": {"action_scale": 8.0},
    "pickup-20cm": {"pickup_threshold": 0.2},
    "fixed-scene": _FIXED_SCENE,
    # All three relaxations at once: what they explain together.
    "relaxed": {"action_scale": 4.0, "pickup_threshold": 0.2, **_FIXED_SCENE},
}


def wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score 95 % interval of a binomial proportion ``k / n``."""
    from scipy import stats

    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def random_policy(env, episodes: int, steps: int, log_std: float, seed: int = 0) -> dict:
    """``episodes`` episodes of ``steps`` control steps under N(0, exp(log_std)^2) actions."""
    import jax
    import jax.numpy as jnp

    from winjax.env import core

    step = jax.vmap(lambda s, a: core.step(env, s, a))
    std = float(np.exp(log_std))

    def run(key):
        k_reset, k_act = jax.random.split(key)
        state = jax.vmap(lambda k: core.reset(env, k))(jax.random.split(k_reset, episodes))
        no = jnp.zeros(episodes, bool)
        carry = (state, k_act, jnp.ones(episodes, bool), jnp.full(episodes, -1, jnp.int32), no, no)

        def body(c, t):
            s, k, alive, picked_at, collided, installed = c
            k, ka = jax.random.split(k)
            s = step(s, std * jax.random.normal(ka, (episodes, env.action_size)))
            picked_at = jnp.where(alive & s.task.grasped & (picked_at < 0), t + 1, picked_at)
            collided = collided | (alive & s.task.collided)
            installed = installed | (alive & s.task.installed)
            return (s, k, alive & ~s.done, picked_at, collided, installed), None

        (_, _, _, picked_at, collided, installed), _ = jax.lax.scan(body, carry, jnp.arange(steps))
        return picked_at, collided, installed

    t = time.perf_counter()
    picked_at, collided, installed = (np.asarray(x) for x in jax.jit(run)(jax.random.key(seed)))
    picked = picked_at > 0
    k = int(picked.sum())
    return {
        "episodes": episodes,
        "steps": steps,
        "action_std": std,
        "picked": k / episodes,
        "picked_ci95": wilson(k, episodes),
        "first_pickup_median": float(np.median(picked_at[picked])) if k else None,
        "collided": float(collided.mean()),
        "installed": float(installed.mean()),
        "seconds": time.perf_counter() - t,
    }


def scripted_plan(env, limit: int = 600, seed: int = 0) -> dict:
    """The joint-space plan at full speed from one start: the steps to pick up and to install."""
    import jax

    from winjax.env import core
    from winjax.env.scripted import joint_waypoints, track_action

    state = jax.jit(lambda k: core.reset(env, k))(jax.random.key(seed))
    step = jax.jit(lambda s, a: core.step(env, s, a))
    obs = np.asarray(state.obs)
    # The paper's state: 7 joint angles, the window's position and quaternion, the target's.
    waypoints = joint_waypoints(
        env.scene, window_pos=obs[7:10], target_pos=obs[14:17], target_quat=obs[17:21]
    )
    max_delta = np.asarray(env.consts.max_delta)
    phase, pickup, install, collided, task_return = 0, None, None, False, 0.0
    for t in range(1, limit + 1):
        ctrl = np.asarray(state.physics.ctrl)
        if phase == 1 and np.max(np.abs(waypoints[1] - ctrl)) < 1e-6:
            phase = 2  # lifted (as commanded): on to the install pose
        state = step(state, track_action(waypoints[phase], ctrl, max_delta))
        task_return += float(state.reward)
        if pickup is None and bool(state.task.grasped):
            pickup, phase = t, 1
        if bool(state.task.installed):
            install = t
        collided = bool(state.task.collided)
        if bool(state.done):
            break
    return {
        "pickup_step": pickup,
        "install_step": install,
        "collided": collided,
        "task_return": task_return if install else None,
        "limit": limit,
    }


def measure(variants: list[str], episodes: int, steps: int, log_std: float, backend: str, log=print) -> list:
    from winjax.env import EnvConfig, make_env

    rows = []
    for name in variants:
        env = make_env(EnvConfig.paper(backend=backend, **VARIANTS[name]))
        row = {"variant": name, "changes": VARIANTS[name]}
        row["random"] = random_policy(env, episodes, steps, log_std)
        row["scripted"] = scripted_plan(env)
        rows.append(row)
        log(format_row(row))
    return rows


def format_row(row: dict) -> str:
    r, s = row["random"], row["scripted"]
    lo, hi = r["picked_ci95"]
    first = "-" if r["first_pickup_median"] is None else f"{r['first_pickup_median']:.0f}"
    best = "-" if s["task_return"] is None else f"{s['task_return']:.3f}"
    return (
        f"{row['variant']:<12} random: picked {r['picked']:.2f} [{lo:.2f}, {hi:.2f}], first at {first:>5}, "
        f"collided {r['collided']:.2f}, installed {r['installed']:.2f} | scripted: pickup "
        f"{s['pickup_step'] or '-'}, install {s['install_step'] or '-'}, return {best}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=64, help="random-policy episodes per variant")
    ap.add_argument("--steps", type=int, default=3000, help="control steps per random-policy episode")
    ap.add_argument("--log-std", type=float, default=-0.5, help="log standard deviation of the actions")
    ap.add_argument(
        "--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), help="variants to measure"
    )
    ap.add_argument("--backend", choices=("c", "mjx"), default="c", help="physics backend")
    ap.add_argument("--out", default=os.path.join("runs", "exploration.json"), help="JSON results path")
    args = ap.parse_args(argv)
    for flag in ("episodes", "steps"):
        if getattr(args, flag) < 1:
            ap.error(f"--{flag} must be >= 1, got {getattr(args, flag)}")

    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()
    from winjax.bench import provenance

    rows = measure(args.variants, args.episodes, args.steps, args.log_std, args.backend)
    config = {
        "env": "EnvConfig.paper",
        "backend": args.backend,
        "episodes": args.episodes,
        "steps": args.steps,
        "log_std": args.log_std,
    }
    provenance.write_result(args.out, provenance.stamped("exploration", config=config, rows=rows))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
