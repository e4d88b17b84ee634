"""Eval cost: what a step of the convergence benchmark's evaluation costs, and where that comes from.

On the benchmark's eval batch (``--agents`` S x ``--episodes`` E worlds, ``--steps`` T, the env of a
convergence preset with MJX Warp's contact buffer sized as the benchmark sizes it), per graph mode:

  * ``eval``: the driver's eval program (`evaluate_seeds`, a fixed-length scan) of freshly initialised
    policies, with ended episodes parked at their start (the default) and, for comparison, left where
    they ended (``park_ended=False``);
  * ``fresh``: T raw env steps (no auto-reset) from reset states, zero and random actions;
  * ``held``: the same from the bundled demonstrations' last start states (the window held at its
    frame, where eval episodes that installed or collided stay when they are not parked).

Each program is compiled apart (``.lower().compile()``) and timed as the best of ``--reps`` calls.
With ``--calls N`` the eval program alone is called N times back to back, then N times with a
training update of every agent before each call (the driver's pattern), and every call's time is
kept: MJX Warp's default graph mode replays a captured CUDA graph only for the buffer addresses it
was captured with. Prints ms per step and writes a result (`winjax.bench.provenance`:
provenance, config, rows) to ``--out``.

Usage:
  python benchmarks/eval_cost.py --agents 110 --graph-modes WARP WARP_STAGED --out runs/eval_cost.json
  python benchmarks/eval_cost.py --impl jax --agents 2 --episodes 2 --steps 4   # a CPU smoke run
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax
import jax.numpy as jnp

from winjax.bench import provenance
from winjax.bench.env_throughput import time_fn


def timed(fn, args, steps: int, reps: int) -> dict:
    # After a warm-up call (Warp captures its graphs on the first calls).
    compile_s, run_s = time_fn(jax.jit(fn), *args, reps=reps)
    return {"compile_s": compile_s, "run_s": run_s, "ms_per_step": 1e3 * run_s / steps}


def call_by_call(compiled, args, steps: int, calls: int) -> dict:
    """Seconds of each of ``calls`` back-to-back eval calls (the first included)."""
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t)
    return {"call_s": times, "ms_per_step": 1e3 * min(times[1:] or times) / steps}


def measure(p, graph_mode: str | None, agents: int, episodes: int, steps: int, reps: int, calls: int) -> dict:
    from winjax.env import core, make_env
    from winjax.experiments.run import bundled_demo_set, warp_sized_for
    from winjax.ppo import make_ppo
    from winjax.ppo.demo import demo_start_state
    from winjax.ppo.evaluation import _evaluate

    worlds = agents * max(p.ppo.num_envs, episodes)
    env_config = warp_sized_for(dataclasses.replace(p.env, warp_graph_mode=graph_mode), worlds)
    env = make_env(env_config)
    # The eval program is what is measured, not the learner: one env per agent keeps init cheap.
    ppo = make_ppo(env, dataclasses.replace(p.ppo, num_envs=1, demo_slot=0))
    hp = p.hp
    learners = jax.jit(jax.vmap(lambda k: ppo.init(k, hp).learner))(
        jax.random.split(jax.random.key(0), agents)
    )
    eval_keys = jax.random.split(jax.random.key(1), episodes)
    row = {"graph_mode": graph_mode, "worlds": agents * episodes, "warp_naconmax": env_config.warp_naconmax}
    if calls:
        # The driver's pattern: a training update of every agent between evals, its carry donated.
        trainer = make_ppo(env, dataclasses.replace(p.ppo, demo_slot=0))
        carry = jax.jit(jax.vmap(lambda k: trainer.init(k, hp)))(jax.random.split(jax.random.key(0), agents))
        update = jax.jit(jax.vmap(lambda c: trainer.update(c, hp)[0]), donate_argnums=0)
        box = [update(carry)]

        def train_once():
            box[0] = jax.block_until_ready(update(box[0]))

        fn = jax.jit(lambda lr, k: _evaluate(trainer, lr, k, steps, early_exit=False))
        compiled = fn.lower(box[0].learner, eval_keys).compile()
        row["eval_calls_back_to_back"] = call_by_call(compiled, (box[0].learner, eval_keys), steps, calls)
        times = []
        for _ in range(calls):
            train_once()
            t = time.perf_counter()
            jax.block_until_ready(compiled(box[0].learner, eval_keys))
            times.append(time.perf_counter() - t)
        row["eval_calls_after_update"] = {"call_s": times, "ms_per_step": 1e3 * min(times) / steps}
        return row

    for park in (True, False):
        row[f"eval_park_{park}"] = timed(
            lambda lr, k, park=park: _evaluate(ppo, lr, k, steps, early_exit=False, park_ended=park),
            (learners, eval_keys),
            steps,
            reps,
        )

    step = jax.vmap(jax.vmap(lambda s, a: core.step(env, s, a)))

    def run(state, key, random_actions: bool):
        def body(carry, _):
            s, k = carry
            k, ka = jax.random.split(k)
            a = jax.random.uniform(ka, (agents, episodes, 7), minval=-1.0, maxval=1.0)
            return (step(s, a if random_actions else jnp.zeros_like(a)), k), None

        (s, _), _ = jax.lax.scan(body, (state, key), None, length=steps)
        return jnp.sum(s.reward) + jnp.sum(s.physics.qpos)

    keys = jax.random.split(jax.random.key(2), agents * episodes).reshape(agents, episodes)
    fresh = jax.jit(jax.vmap(jax.vmap(env.reset)))(keys)
    demos = bundled_demo_set(p, env)
    hps = jax.tree.map(
        lambda *x: jnp.stack(x),
        *[
            hp.replace(demo_index=jnp.int32(i % len(p.demos)), reset_window=jnp.int32(0))
            for i in range(agents)
        ],
    )
    held = jax.jit(
        jax.vmap(lambda h, k: demo_start_state(env, demos, h, jnp.int32(0), k, episodes)),
    )(hps, jax.random.split(jax.random.key(3), agents))
    for name, state in (("fresh", fresh), ("held", held)):
        for random_actions in (False, True):
            label = f"{name}_{'random' if random_actions else 'zero'}"
            row[label] = timed(
                lambda s, k, r=random_actions: run(s, k, r), (state, jax.random.key(4)), steps, reps
            )
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--preset", default="shaped-protocol", help="convergence preset whose env and learner to use"
    )
    ap.add_argument(
        "--impl", choices=("jax", "warp"), default=None, help="MJX implementation (default: the preset's)"
    )
    ap.add_argument("--agents", type=int, default=110)
    ap.add_argument("--episodes", type=int, default=32)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--calls", type=int, default=0, help="time N single eval calls instead (see above)")
    ap.add_argument(
        "--graph-modes", nargs="+", default=["default"], help="warp graph modes ('default': MJX's)"
    )
    ap.add_argument("--out", default=os.path.join("runs", "eval_cost.json"), help="JSON results path")
    args = ap.parse_args(argv)
    from winjax.experiments.spec import preset
    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()

    p = preset(args.preset)
    if args.impl is not None:
        p = dataclasses.replace(p, env=dataclasses.replace(p.env, mjx_impl=args.impl))
    rows = []
    for mode in args.graph_modes:
        row = measure(
            p,
            None if mode == "default" else mode,
            args.agents,
            args.episodes,
            args.steps,
            args.reps,
            args.calls,
        )
        rows.append(row)
        cells = "  ".join(f"{k} {v['ms_per_step']:.2f}" for k, v in row.items() if isinstance(v, dict))
        print(f"graph mode {mode}: ms/step  {cells}", flush=True)
        for name, v in row.items():
            if name.startswith("eval_calls"):
                print(f"graph mode {mode}: {name} s  {[round(x, 3) for x in v['call_s']]}", flush=True)
        config = {
            "preset": p.name,
            "impl": p.env.mjx_impl,
            "agents": args.agents,
            "episodes": args.episodes,
            "steps": args.steps,
            "reps": args.reps,
            "calls": args.calls,
        }
        provenance.write_result(args.out, provenance.stamped("eval_cost", config=config, rows=rows))
