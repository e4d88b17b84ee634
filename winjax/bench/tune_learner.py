"""How many updates the shaped task's PPO learner needs to reach the success threshold, per setting.

A grid of hyperparameters (learning rate, gamma, initial log std) x seeds trains as lanes of one vmapped
program (M1, no demonstrations), evaluated every 10 updates on 32 fixed start states with the
deterministic policy; time to threshold is the convergence benchmark's (success >= 0.9 for 2
consecutive evals, censored at the budget). It picks the learner of the GPU convergence presets.

    python benchmarks/tune_learner.py --backend mjx --impl warp --envs 128 --updates 300 --seeds 4
    python benchmarks/tune_learner.py --backend c --envs 128 --lr 1e-3 3e-3 --seeds 2   # CPU

Prints one line per setting (median updates, how many seeds reached it, seconds), and for each seed that
never reached it where its final policy takes the window (closest distance to the opening, the angle
there, the arm's posture: `winjax.env.diagnostics`); writes JSON with device, versions, config and date.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--backend", choices=["c", "mjx"], default="c")
    ap.add_argument("--impl", choices=["jax", "warp"], default="warp")
    ap.add_argument("--envs", type=int, default=128, help="envs per lane")
    ap.add_argument("--unroll", type=int, default=32)
    ap.add_argument("--minibatches", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=2, help="seeds per setting")
    ap.add_argument("--lr", type=float, nargs="+", default=[1e-3, 3e-3])
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.98])
    ap.add_argument("--log-std", type=float, nargs="+", default=[-0.5])
    ap.add_argument("--ent-coef", type=float, nargs="+", default=[0.0])
    ap.add_argument(
        "--rotation-shaping",
        type=float,
        default=None,
        help="EnvConfig.shaping_window_rotation [per radian] (default: EnvConfig.shaped()'s)",
    )
    ap.add_argument(
        "--target-shaping",
        type=float,
        default=None,
        help="EnvConfig.shaping_window_to_target [per metre] (default: EnvConfig.shaped()'s)",
    )
    ap.add_argument("--max-steps", type=int, default=200, help="episode time limit (control steps)")
    ap.add_argument(
        "--warp-njmax",
        type=int,
        default=None,
        help="EnvConfig.warp_njmax, MJX Warp's constraint rows per world (default: winjax's)",
    )
    ap.add_argument("--out", default=os.path.join("runs", "tune_learner.json"), help="JSON results path")
    args = ap.parse_args(argv)

    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()
    import jax
    import jax.numpy as jnp

    from winjax.bench.provenance import device_name, stamp, write_result
    from winjax.env import make_env
    from winjax.env.config import EnvConfig
    from winjax.experiments.curves import eval_curves
    from winjax.experiments.run import warp_sized_for
    from winjax.experiments.stats import first_sustained
    from winjax.ppo import driver
    from winjax.ppo.config import PPOConfig
    from winjax.ppo.hparams import HParams
    from winjax.ppo.run_config import RunConfig

    grid = list(itertools.product(args.lr, args.gamma, args.log_std, args.ent_coef))
    lanes = [g for g in grid for _ in range(args.seeds)]
    run = RunConfig(seeds=len(lanes), eval_every=10, eval_episodes=32, patience=2)
    env_cfg = EnvConfig.shaped(
        backend=args.backend,
        mjx_impl=args.impl,
        observation="rich",
        max_steps=args.max_steps,
        **{
            k: v
            for k, v in (
                ("shaping_window_rotation", args.rotation_shaping),
                ("shaping_window_to_target", args.target_shaping),
                ("warp_njmax", args.warp_njmax),
            )
            if v is not None
        },
    )
    env = make_env(warp_sized_for(env_cfg, len(lanes) * max(args.envs, run.eval_episodes)))
    ppo = PPOConfig(
        num_envs=args.envs,
        unroll_length=args.unroll,
        num_minibatches=args.minibatches,
        num_epochs=args.epochs,
        num_updates=args.updates,
        policy_hidden=(64, 64),
        value_hidden=(64, 64),
    )
    hps = [
        HParams.create(policy_lr=lr, value_lr=lr, gamma=g, init_log_std=s, ent_coef=e)
        for lr, g, s, e in lanes
    ]
    hp = jax.tree.map(lambda *x: jnp.stack(x), *hps)
    t0 = time.perf_counter()
    clock = []

    def on_chunk(info):
        clock.append(time.perf_counter() - t0)
        succ = np.array([r["success_rate"] for r in info.evals])
        print(
            f"update {info.updates}: success mean {succ.mean():.2f}, {int(np.sum(succ >= run.success_threshold))}"
            f"/{len(succ)} lanes >= {run.success_threshold:g}, {info.steps_per_s:,.0f} env steps/s, {clock[-1]:.0f}s",
            file=sys.stderr,
            flush=True,
        )

    res = driver.train(env, ppo, hp, run, callbacks=[on_chunk], progress=False)
    curves = eval_curves(res.evals, len(lanes))
    approach = final_approach(env, res, args.max_steps, run.eval_episodes)
    updates, per_lane = curves["update"].tolist(), curves["success_rate"]
    rows = []
    for i, (lr, g, s, e) in enumerate(grid):
        lane_ids = list(range(i * args.seeds, (i + 1) * args.seeds))
        hits = [first_sustained(per_lane[j], run.success_threshold, run.patience) for j in lane_ids]
        reached = [updates[h] for h in hits if h is not None]
        times = [updates[h] if h is not None else args.updates for h in hits]
        rows.append(
            dict(
                policy_lr=lr,
                gamma=g,
                init_log_std=s,
                ent_coef=e,
                reached=len(reached),
                seeds=args.seeds,
                updates_to_success=[updates[h] if h is not None else None for h in hits],
                median_updates_censored=float(np.median(times)),
                final_success_mean=float(np.nanmean(per_lane[lane_ids, -1])),
                # What the lanes that fail do instead: pick up and drop, collide, or never pick up.
                final_pickup_mean=float(np.nanmean(curves["pickup_rate"][lane_ids, -1])),
                final_collision_mean=float(np.nanmean(curves["collision_rate"][lane_ids, -1])),
                success_curves=np.round(per_lane[lane_ids], 4).tolist(),
                final_approach=[approach[j] for j in lane_ids],
            )
        )
    steps_per_update = ppo.env_steps_per_update
    print(
        f"# tune_learner ({device_name()}): {args.backend}{'/' + args.impl if args.backend == 'mjx' else ''}, "
        f"shaping: target {env_cfg.shaping_window_to_target:g}/m, angle {env_cfg.shaping_window_rotation:g}/rad, "
        f"{args.envs} envs x {args.unroll} unroll, {args.minibatches} minibatches x {args.epochs} epochs, "
        f"{len(lanes)} lanes, {res.compile_s:.1f}s compile, {clock[-1] if clock else 0:.0f}s total, "
        f"{steps_per_update:,} env steps per update"
    )
    for r in rows:
        print(
            f"lr {r['policy_lr']:g} gamma {r['gamma']:g} log_std {r['init_log_std']:g} ent {r['ent_coef']:g}: "
            f"{r['reached']}/{r['seeds']} reached, median {r['median_updates_censored']:g} updates "
            f"(censored at {args.updates}), each {r['updates_to_success']}, final success "
            f"{r['final_success_mean']:.2f}, pickup {r['final_pickup_mean']:.2f}, "
            f"collision {r['final_collision_mean']:.2f}"
        )
        for j, (hit, a) in enumerate(zip(r["updates_to_success"], r["final_approach"], strict=True)):
            if hit is None:
                print(f"  seed {j} never reached it; its final policy's closest approach: {a}")
    write_result(
        args.out,
        dict(
            **stamp("tune_learner"),
            config=dict(
                vars(args),
                env_steps_per_update=steps_per_update,
                env=env_cfg,  # written as its dict
            ),
            eval_updates=updates,
            compile_s=res.compile_s,
            wall_s=clock[-1] if clock else None,
            settings=rows,
            criterion=f"success >= {run.success_threshold:g} on {run.eval_episodes} fixed starts for "
            f"{run.patience} consecutive evals (every {run.eval_every} updates)",
        ),
    )
    print(f"wrote {os.path.abspath(args.out)}")
    return 0


def final_approach(env, res, steps: int, episodes: int) -> list[dict]:
    """Per lane: where its final deterministic policy takes the window (`winjax.env.diagnostics`), from
    ``episodes`` start states drawn apart from the evals'."""
    import jax

    from winjax.env import diagnostics

    keys = jax.random.split(jax.random.key(12345), episodes)

    def lane(learner):
        act = lambda state: res.ppo.act(learner, state.obs)  # noqa: E731
        return jax.vmap(lambda k: diagnostics.closest_approach(env, act, k, steps))(keys)

    out = jax.jit(jax.vmap(lane))(res.carry.learner)
    lanes = jax.tree.leaves(out)[0].shape[0]
    return [diagnostics.summary(jax.tree.map(lambda x, j=j: x[j], out)) for j in range(lanes)]
