"""Do the physics backends agree? C MuJoCo (the oracle) against MJX JAX and MJX Warp, same actions.

Two workloads, each stepped through winjax's own `reset`/`step` on every backend:
  * the scripted plan (one env, fixed start): pickup and installation steps, rewards, and the largest
    joint and window-position gaps along the way;
  * the scripted plan plus Gaussian action noise on a batch of random starts, each env following the
    plan from its own episode's step, auto-reset on (several episodes an env): the counts of pickups,
    collisions and episode ends, which differ if contacts or constraints do; on MJX
    Warp also the most constraint rows any world used (`nefc`) against the room set aside (`njmax`).

MJX Warp runs on a CPU too (warp-lang's CPU device; slowly): put warp-lang and mujoco-warp on the path.

    python benchmarks/backend_agreement.py --envs 32 --noise 0.3 --out runs/agree.json
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--envs", type=int, default=32, help="batch of the noisy workload")
    ap.add_argument("--noise", type=float, default=0.3, help="action noise std (action units)")
    ap.add_argument("--horizon", type=int, default=600, help="control steps of the noisy workload")
    ap.add_argument("--backends", default="c,jax,warp", help="comma-separated: c, jax, warp")
    ap.add_argument(
        "--jax-max-geom-pairs",
        type=int,
        default=None,
        help="MJX JAX's narrow-phase pairs per geom-type group (SceneConfig.mjx_max_geom_pairs; -1: all)",
    )
    ap.add_argument("--out", default=os.path.join("runs", "backend_agreement.json"), help="JSON results path")
    args = ap.parse_args(argv)

    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()
    import jax
    import jax.numpy as jnp

    from winjax.bench.provenance import stamp, write_result
    from winjax.env import EnvConfig, make_env, step
    from winjax.env.scripted import joint_waypoints, waypoint_actions
    from winjax.experiments.run import warp_sized_for
    from winjax.scene import SceneConfig

    names = [b.strip() for b in args.backends.split(",") if b.strip()]
    if "warp" in names and importlib.util.find_spec("mujoco_warp") is None:
        print("mujoco_warp is not importable: skipping the warp backend", file=sys.stderr)
        names.remove("warp")
    if names[0] != "c":
        raise SystemExit("--backends must start with c (the oracle)")
    fixed = dict(
        window_xy_range=0.0, window_yaw_range=0.0, target_xyz_range=0.0, target_yaw_range=0.0, joint_noise=0.0
    )

    def config(name, batch, **kw):
        if name == "c":
            return EnvConfig(backend="c", **kw)
        if name == "jax" and args.jax_max_geom_pairs is not None:
            kw["scene"] = SceneConfig(mjx_max_geom_pairs=args.jax_max_geom_pairs)
        return warp_sized_for(EnvConfig(backend="mjx", mjx_impl=name, **kw), batch)

    c_env = make_env(EnvConfig(backend="c", **fixed))
    plan = jnp.asarray(
        waypoint_actions(
            c_env.scene, c_env.scene.config.start_qpos, joint_waypoints(c_env.scene), c_env.consts.max_delta
        )
    )
    # Each env follows the plan from its own episode's step (an episode restarts it), plus noise.
    max_steps = 200
    plan_by_step = jnp.zeros((max_steps, 7)).at[: min(len(plan), max_steps)].set(plan[:max_steps])
    noise = args.noise * jax.random.normal(jax.random.key(1), (args.horizon, args.envs, 7))

    def scripted(env):
        def body(s, a):
            s = step(env, s, a)
            return s, (s.physics.qpos, s.reward, s.done, s.task.grasped)

        return jax.jit(lambda s, a: jax.lax.scan(body, s, a)[1])

    def batch(env, warp):
        def run(keys, noise):
            st = jax.vmap(env.reset)(keys)

            def body(s, n):
                s = jax.vmap(env.step)(s, plan_by_step[s.step] + n)  # auto-resetting
                rows = s.physics._impl.nefc if warp else jnp.zeros((args.envs,), jnp.int32)
                return s, (s.done, s.task.grasped, s.task.collided, s.reward, rows)

            return jax.lax.scan(body, st, noise)[1]

        return jax.jit(run)

    rows, ref = {}, {}
    for name in names:
        t0 = time.perf_counter()
        env = c_env if name == "c" else make_env(config(name, 1, **fixed))
        q, r, d, g = map(np.asarray, scripted(env)(env.reset(jax.random.key(0)), plan))
        benv = make_env(config(name, args.envs, observation="rich", max_steps=max_steps))
        bd, bg, bc, br, nefc = map(
            np.asarray, batch(benv, name == "warp")(jax.random.split(jax.random.key(0), args.envs), noise)
        )
        row = dict(
            seconds=time.perf_counter() - t0,
            pickup_step=int(np.argmax(g)) if g.any() else None,
            install_step=int(np.argmax(d)) if d.any() else None,
            return_=float(r.sum()),
            noisy=dict(
                episode_ends=int(bd.sum()),
                installations=int((br > 1.5).sum()),  # the +2 (no shaping here)
                grasped_steps=int(bg.sum()),
                collided_steps=int(bc.sum()),
                mean_return_per_env=float(br.sum() / args.envs),
            ),
        )
        if name == "warp":
            row["noisy"].update(nefc_max=int(nefc.max()), njmax=int(benv.physics.data0._impl.njmax))
        if name == "c":
            ref = dict(q=q, r=r)
        else:
            row.update(
                rewards_equal=bool(np.array_equal(r, ref["r"])),
                joint_gap_max=float(np.abs(q[:, :7] - ref["q"][:, :7]).max()),
                window_gap_max=float(np.linalg.norm(q[:, 7:10] - ref["q"][:, 7:10], axis=-1).max()),
            )
        rows[name] = row
        print(name, row, flush=True)
    write_result(
        args.out,
        dict(
            **stamp("backend_agreement"),
            config=dict(vars(args), plan_steps=int(plan.shape[0])),
            backends=rows,
        ),
    )
    return 0
