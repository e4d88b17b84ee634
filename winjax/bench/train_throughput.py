"""Training throughput: env steps/s of winjax PPO (learning included) against rollout alone and brax PPO.

For each number of envs, on the same env, device and run:
  * winjax PPO: the driver's chunk, ``jit(scan(update, K))`` with the carry donated; compile timed apart
    (``.lower().compile()``), then the best of ``--reps`` calls;
  * rollout alone: the same policy inference and env step, no learning (``winjax.ppo.rollout`` over
    ``K * unroll`` steps);
  * brax PPO: ``brax.training.agents.ppo.train`` on ``BraxWindowEnv`` with the same batch shape (envs,
    unroll, minibatches, epochs, network sizes); its own ``training/sps`` of the last epoch (the first
    epoch includes its compile, reported as the difference).
Peak device memory (``memory_stats()['peak_bytes_in_use']``, GPU) is read after each winjax measurement,
and XLA's own estimate of the PPO program's memory (``compiled.memory_analysis()``) is recorded.

Usage:
  python benchmarks/train_throughput.py --backend c --num-envs 16 64
  python benchmarks/train_throughput.py --backend mjx --num-envs 4096 16384 --out runs/train_mjx.json
  winjax bench train --backend c --num-envs 16 64    # the same
Prints a table and writes a result (`winjax.bench.provenance`) to --out (default runs/train_throughput.json),
rewritten after every row.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax

from winjax.bench import provenance


def peak_bytes() -> int | None:
    stats = jax.devices()[0].memory_stats() if hasattr(jax.devices()[0], "memory_stats") else None
    return None if not stats else stats.get("peak_bytes_in_use")


def memory_analysis(compiled) -> dict | None:
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None
    if m is None:
        return None
    names = ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes", "alias_size_in_bytes")
    return {n: int(getattr(m, n)) for n in names if hasattr(m, n)}


def bench_winjax(env, config, hp, updates_per_call: int, reps: int) -> dict:
    from winjax.ppo import make_ppo

    ppo = make_ppo(env, config)
    carry = jax.jit(ppo.init)(jax.random.key(0), hp)

    def chunk(carry, hp):
        return jax.lax.scan(lambda c, _: ppo.update(c, hp), carry, None, length=updates_per_call)

    t = time.perf_counter()
    compiled = jax.jit(chunk, donate_argnums=0).lower(carry, hp).compile()
    compile_s = time.perf_counter() - t
    carry, m = compiled(carry, hp)  # warm-up
    jax.block_until_ready(m)
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        carry, m = compiled(carry, hp)
        jax.block_until_ready((carry, m))
        best = min(best, time.perf_counter() - t)
    n = config.env_steps_per_update * updates_per_call
    return {
        "compile_s": compile_s,
        "run_s": best,
        "env_steps_per_s": n / best,
        "updates_per_s": updates_per_call / best,
        "peak_bytes": peak_bytes(),
        "memory_analysis": memory_analysis(compiled),
        "nonfinite_rows": int(jax.device_get(m["health/nonfinite_rows"]).sum()),
    }


def bench_rollout(env, config, hp, updates_per_call: int, reps: int) -> dict:
    from winjax.ppo import make_ppo
    from winjax.ppo.rollout import rollout

    ppo = make_ppo(env, config)
    carry = jax.jit(ppo.init)(jax.random.key(0), hp)
    steps = config.unroll_length * updates_per_call

    def run(carry):
        learner = carry.learner
        out = rollout(
            env,
            ppo.networks,
            learner.params,
            learner.obs_stats,
            carry.env_state,
            carry.tracker,
            carry.key,
            steps,
        )
        # Only the final states and a scalar leave the program: no [T, B] trajectory is materialised
        # beyond what the scan itself keeps.
        return carry.replace(env_state=out.env_state, tracker=out.tracker), out.stats.episodes

    t = time.perf_counter()
    compiled = jax.jit(run, donate_argnums=0).lower(carry).compile()
    compile_s = time.perf_counter() - t
    carry, e = compiled(carry)
    jax.block_until_ready(e)
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        carry, e = compiled(carry)
        jax.block_until_ready((carry, e))
        best = min(best, time.perf_counter() - t)
    n = config.num_envs * steps
    return {"compile_s": compile_s, "run_s": best, "env_steps_per_s": n / best, "peak_bytes": peak_bytes()}


def bench_brax(env, config, hp, updates_per_call: int, max_steps: int) -> dict:
    """brax's PPO at the same batch shape (`winjax.peers.brax.throughput`), with its peak memory."""
    from winjax import peers

    out = peers.load("brax").throughput(env, config, hp, updates_per_call, max_steps)
    return out if "error" in out else {**out, "peak_bytes": peak_bytes()}


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Adds the benchmark's options to ``p`` (this module's command line and ``winjax bench train``);
    returns it."""
    p.add_argument("--backend", choices=("c", "mjx"), default="c", help="physics backend")
    p.add_argument("--impl", choices=("jax", "warp"), default="jax", help="MJX implementation")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64], help="batch sizes, a row each")
    p.add_argument("--unroll", type=int, default=16, help="unroll length T per update")
    p.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch")
    p.add_argument("--epochs", type=int, default=4, help="epochs per update")
    p.add_argument("--hidden", type=int, nargs="+", default=[64, 64], help="policy and value MLP widths")
    p.add_argument("--updates-per-call", type=int, default=4, help="K: updates per timed chunk")
    p.add_argument("--max-steps", type=int, default=1000, help="episode length (time limit)")
    p.add_argument("--reps", type=int, default=3, help="timed calls per measurement (the best counts)")
    p.add_argument("--no-brax", action="store_true", help="skip brax's PPO")
    p.add_argument("--no-rollout", action="store_true", help="skip rollout alone")
    p.add_argument("--contacts-per-env", type=int, default=24, help="MJX Warp contact buffer per env")
    p.add_argument("--warp-graph-mode", default=None, help="EnvConfig.warp_graph_mode (None: MJX's choice)")
    p.add_argument(
        "--out",
        default=os.path.join("runs", "train_throughput.json"),
        help="JSON results path (rewritten after every row)",
    )
    return p


def main(argv=None):
    from winjax.runtime import prepare_jax_runtime

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    prepare_jax_runtime()
    return run(args)


def run(args) -> dict:
    """The benchmark for parsed options (`add_arguments`); prints a table, writes JSON."""

    from winjax.env import EnvConfig, make_env
    from winjax.ppo import HParams, PPOConfig

    def make(n):
        # Warp sizes its contact buffer for the whole batch (see EnvConfig.warp_naconmax).
        naconmax = args.contacts_per_env * n if args.impl == "warp" else None
        return make_env(
            EnvConfig(
                backend=args.backend,
                mjx_impl=args.impl,
                max_steps=args.max_steps,
                warp_naconmax=naconmax,
                warp_graph_mode=args.warp_graph_mode,
            )
        )

    def summary(rows):
        return provenance.stamped(
            "train_throughput",
            config={
                "backend": env.backend,
                "impl": args.impl,
                "warp_graph_mode": args.warp_graph_mode,
                "substeps": env.physics.substeps,
                "max_steps": args.max_steps,
                "updates_per_call": args.updates_per_call,
                "reps": args.reps,
                "ppo": {k: v for k, v in dataclasses.asdict(config).items() if k != "num_envs"},
                "xla_flags": os.environ.get("XLA_FLAGS", ""),
            },
            rows=rows,
        )

    hp = HParams.create()
    rows = []
    env = make(args.num_envs[0])
    for n in args.num_envs:
        env = make(n) if args.impl == "warp" else env
        config = PPOConfig(
            num_envs=n,
            unroll_length=args.unroll,
            num_minibatches=args.minibatches,
            num_epochs=args.epochs,
            policy_hidden=tuple(args.hidden),
            value_hidden=tuple(args.hidden),
        )
        row = {"num_envs": n, "winjax_ppo": bench_winjax(env, config, hp, args.updates_per_call, args.reps)}
        if not args.no_rollout:
            row["rollout_alone"] = bench_rollout(env, config, hp, args.updates_per_call, args.reps)
            row["ppo_over_rollout"] = (
                row["winjax_ppo"]["env_steps_per_s"] / row["rollout_alone"]["env_steps_per_s"]
            )
        if not args.no_brax:
            try:
                row["brax_ppo"] = bench_brax(env, config, hp, args.updates_per_call, args.max_steps)
            except Exception as e:  # noqa: BLE001 - report it and keep the other numbers
                row["brax_ppo"] = {"error": f"{type(e).__name__}: {e}"}
            if "env_steps_per_s" in row["brax_ppo"]:
                row["ppo_over_brax"] = (
                    row["winjax_ppo"]["env_steps_per_s"] / row["brax_ppo"]["env_steps_per_s"]
                )
        rows.append(row)
        w = row["winjax_ppo"]
        line = (
            f"envs {n:6d}  winjax PPO {w['env_steps_per_s']:12,.0f} steps/s (compile {w['compile_s']:5.1f}s)"
        )
        if "rollout_alone" in row:
            line += f"  rollout alone {row['rollout_alone']['env_steps_per_s']:12,.0f}  ratio {row['ppo_over_rollout']:.2f}"
        if "ppo_over_brax" in row:
            line += f"  brax PPO {row['brax_ppo']['env_steps_per_s']:12,.0f}  winjax/brax {row['ppo_over_brax']:.2f}"
        elif "brax_ppo" in row:
            line += f"  brax PPO: {row['brax_ppo'].get('error')}"
        if w["peak_bytes"]:
            line += f"  peak {w['peak_bytes'] / 2**30:.2f} GiB"
        print(line, flush=True)
        provenance.write_result(args.out, summary(rows))

    return summary(rows)
