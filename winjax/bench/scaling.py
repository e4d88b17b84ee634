"""Scaling over the devices of one host: env steps/s (learning included) and wall-clock to the threshold.

Every row is one driver run, `winjax.ppo.driver.train(..., devices=jax.devices()[:k])`, of a fixed preset,
with its compile (chunk and eval programs, ahead of time) kept apart from its clock:

* ``strong``: the same global batch (the preset's ``num_envs``) split over k devices;
* ``weak``: the same batch per device: ``k * num_envs`` envs over k devices (minibatch count fixed, so
  each minibatch grows k-fold; the k = 1 row is strong's);
* ``seeds``: a multi-seed experiment of ``--seeds-per-device * max k`` seeds (the same S on every k)
  with whole seeds per device (``split="seed"``: no communication inside a chunk). This is how a
  many-seed experiment such as the convergence benchmark's groups spreads over the GPUs.

Per row: compile seconds; env steps/s including learning (all seeds; the median chunk after the
first, and the total over all chunks); the wall-clock (training and evals, compile apart) at which the
stop rule fired (every seed's success rate >= the threshold for ``patience`` evals), None where the
budget ran out first (censored), and when the threshold was first reached. Efficiency is
``rate_k / (k * rate_1)`` in every mode; the time-to-threshold ratio is ``t_1 / t_k``.

Usage (one run per machine; JSON rewritten after every row):
  python benchmarks/scaling.py gpu --backend mjx --impl warp --max-devices 8
  python benchmarks/scaling.py gpu --backend mjx --impl jax --modes strong weak --budget-minutes 2
  XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/scaling.py tiny --backend c  # CPU smoke
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time

import jax
import numpy as np

from winjax.bench import provenance
from winjax.experiments.run import warp_sized_for

MODES = ("strong", "weak", "seeds")
TINY = (
    "env.max_steps=20",
    "ppo.num_envs=4",
    "ppo.unroll_length=4",
    "ppo.num_minibatches=2",
    "ppo.num_epochs=1",
    "ppo.policy_hidden=8",
    "ppo.value_hidden=8",
    "ppo.demo_slot=0",
    "run.eval_every=2",
    "run.eval_episodes=2",
    "run.eval_steps=5",
    "run.budget_updates=4",
    "run.patience=1",
)


def load_preset(name: str, backend: str | None, impl: str, overrides):
    """The named preset (``tiny``: ``quick`` cut down for a CPU smoke test) with backend and overrides."""
    from winjax.ppo import presets

    p = presets.preset("quick" if name == "tiny" else name)
    extra = list(TINY) if name == "tiny" else []
    if backend is not None:
        extra.append(f"env.backend={backend}")
    extra.append(f"env.mjx_impl={impl}")
    return dataclasses.replace(presets.apply_overrides(p, [*extra, *overrides]), name=name)


def device_counts(max_devices: int | None, counts) -> list[int]:
    n = jax.device_count() if max_devices is None else min(max_devices, jax.device_count())
    if counts:
        bad = [k for k in counts if not 1 <= k <= n]
        if bad:
            raise SystemExit(f"--devices {bad}: this machine lends 1 to {n} device(s)")
        return sorted(set(counts))
    return [k for k in (1, 2, 4, 8, 16, 32) if k <= n]


def _clocks(history: dict, stop) -> dict:
    """Clock (training + eval seconds, compile apart) when the stop rule fired and first held."""
    timing = history["timing"]
    clock = dict(
        zip(
            (t["update"] for t in timing),
            np.cumsum([t["chunk_s"] + t["eval_s"] for t in timing]),
            strict=True,
        )
    )
    by_update: dict[int, list] = {}
    for r in history["evals"]:
        by_update.setdefault(r["update"], []).append(r)
    streak, first, fired = 0, None, None
    for u in sorted(by_update):
        if stop.met(by_update[u]):
            streak += 1
            first = u if first is None else first
            if streak >= stop.patience and fired is None:
                fired = u
        else:
            streak = 0
    return {
        "threshold_update": fired,
        "time_to_threshold_s": None if fired is None else float(clock[fired]),
        "first_reached_update": first,
        "first_reached_s": None if first is None else float(clock[first]),
    }


def run_row(p, mode: str, k: int, total_seeds: int, budget_minutes: float | None) -> dict:
    from winjax.env import make_env
    from winjax.ppo.driver import train

    num_envs = p.ppo.num_envs * (k if mode == "weak" else 1)
    seeds = total_seeds if mode == "seeds" else p.run.seeds
    config = dataclasses.replace(p.ppo, num_envs=num_envs)
    config = dataclasses.replace(config, demo_slot=min(config.demo_slot, config.batch_size))
    # Warp sizes contacts for all worlds of a call (EnvConfig.warp_naconmax): every seed's envs.
    env = make_env(warp_sized_for(p.env, seeds * max(num_envs, p.run.eval_episodes)))
    run = p.run.replace(seeds=seeds)
    if budget_minutes is not None:
        run = run.replace(budget_minutes=budget_minutes)
    t0 = time.perf_counter()
    r = train(
        env,
        config,
        p.hp,
        run,
        devices=jax.devices()[:k],
        split="seed" if mode == "seeds" else "env",
        progress=False,
        tensorboard=False,
    )
    total_s = time.perf_counter() - t0
    timing = r.history["timing"]
    rates = [t["env_steps_per_s"] for t in timing]
    chunk_s = sum(t["chunk_s"] for t in timing)
    evals = r.final_eval()
    return {
        "mode": mode,
        "devices": k,
        "num_envs": num_envs,
        "envs_per_device": num_envs // k if mode != "seeds" else num_envs,
        "seeds": seeds,
        "seeds_per_device": seeds // k if mode == "seeds" else seeds,
        "compile_s": r.compile_s,
        "updates": r.updates,
        "env_steps": r.env_steps * seeds,
        "stop_reason": r.stop_reason,
        "env_steps_per_s": float(np.median(rates[1:] or rates)) if rates else math.nan,
        "env_steps_per_s_total": r.env_steps * seeds / chunk_s if chunk_s else math.nan,
        "train_s": chunk_s,
        "eval_s": sum(t["eval_s"] for t in timing),
        "wall_s": r.wall_s,
        "total_s_with_compile": total_s,
        **_clocks(r.history, run),
        "final_success_rate": _mean(evals, "success_rate"),
        "final_return": _mean(evals, "episode_return"),
    }


def _mean(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else None


def efficiency(rows: list[dict]) -> None:
    """Adds ``efficiency`` and ``time_to_threshold_ratio`` against each mode's k = 1 row (in place)."""
    base = {r["mode"]: r for r in rows if r["devices"] == 1}
    for r in rows:
        b = base.get(r["mode"])
        if b is None:
            continue
        r["efficiency"] = r["env_steps_per_s"] / (r["devices"] * b["env_steps_per_s"])
        t1, tk = b["time_to_threshold_s"], r["time_to_threshold_s"]
        r["time_to_threshold_ratio"] = None if t1 is None or tk is None else t1 / tk
        r["wall_ratio"] = b["wall_s"] / r["wall_s"] if r["wall_s"] else None


def _fmt(x, spec: str, none: str = "-") -> str:
    return none if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table(rows: list[dict]) -> str:
    head = (
        f"{'mode':6s} {'k':>2s} {'envs':>7s} {'seeds':>5s} {'compile':>8s} {'steps/s':>13s} {'eff':>5s} "
        f"{'to thr. s':>9s} {'ratio':>6s} {'wall s':>8s} {'stop':>9s} {'success':>7s}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['mode']:6s} {r['devices']:2d} {r['num_envs']:7d} {r['seeds']:5d} {r['compile_s']:7.1f}s "
            f"{r['env_steps_per_s']:13,.0f} {_fmt(r.get('efficiency'), '5.2f'):>5s} "
            f"{_fmt(r['time_to_threshold_s'], '9.1f', 'censored'):>9s} "
            f"{_fmt(r.get('time_to_threshold_ratio'), '6.2f'):>6s} {r['wall_s']:8.1f} {r['stop_reason']:>9s} "
            f"{_fmt(r['final_success_rate'], '7.2f'):>7s}"
        )
    return "\n".join(lines)


def default_out(p, impl: str, n: int) -> str:
    d = jax.devices()[0]
    kind = d.platform if d.platform == "cpu" else getattr(d, "device_kind", d.platform)
    kind = "".join(c if c.isalnum() else "-" for c in kind.lower()).strip("-")
    backend = p.env.backend + (f"_{impl}" if p.env.backend == "mjx" else "")
    return os.path.join("runs", f"scaling_{p.name}_{backend}_{kind}_x{n}.json")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("preset", nargs="?", default="gpu", help="gpu, quick, paper (winjax.ppo.presets) or tiny")
    ap.add_argument(
        "--backend", choices=("c", "mjx"), default=None, help="physics backend (default: the preset's)"
    )
    ap.add_argument("--impl", choices=("jax", "warp"), default="jax", help="MJX implementation")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    ap.add_argument("--max-devices", type=int, default=None, help="use at most this many devices")
    ap.add_argument("--devices", type=int, nargs="+", default=None, help="device counts (default 1, 2, 4, 8)")
    ap.add_argument("--seeds-per-device", type=int, default=4, help="seeds mode: S = this x the largest k")
    ap.add_argument("--budget-minutes", type=float, default=None, help="per row (default: the preset's)")
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="preset overrides")
    ap.add_argument(
        "--out",
        default=None,
        help="JSON path (default: runs/scaling_<preset>_<backend>_<device>_x<n>.json)",
    )
    args = ap.parse_args(argv)
    from winjax.runtime import prepare_jax_runtime

    prepare_jax_runtime()

    p = load_preset(args.preset, args.backend, args.impl, args.set)
    counts = device_counts(args.max_devices, args.devices)
    total_seeds = args.seeds_per_device * max(counts)
    out = args.out or default_out(p, args.impl, max(counts))
    result = provenance.stamped(
        "scaling",
        config={
            "preset": p.name,
            "backend": p.env.backend,
            "impl": args.impl,
            "overrides": [*(TINY if args.preset == "tiny" else ()), *args.set],
            "modes": args.modes,
            "device_counts": counts,
            "seeds_mode_total_seeds": total_seeds,
            "budget_minutes": args.budget_minutes
            if args.budget_minutes is not None
            else p.run.budget_minutes,
            "env": dataclasses.asdict(p.env),
            "ppo": dataclasses.asdict(p.ppo),
            "hp": {f.name: np.asarray(getattr(p.hp, f.name)).tolist() for f in dataclasses.fields(p.hp)},
            "run": dataclasses.asdict(p.run),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        },
        rows=[],
    )
    print(
        f"scaling: {p.name} preset, {p.env.backend} backend, devices {counts} of {jax.device_count()} "
        f"({provenance.device_detail()['device_kind']}), modes {args.modes}; JSON to {out}",
        flush=True,
    )
    rows = result["rows"]
    for mode in args.modes:
        for k in counts:
            if mode == "weak" and k == 1 and any(r["mode"] == "strong" and r["devices"] == 1 for r in rows):
                row = dict(next(r for r in rows if r["mode"] == "strong" and r["devices"] == 1), mode="weak")
                row["same_run_as"] = "strong k=1"
            else:
                row = run_row(p, mode, k, total_seeds, args.budget_minutes)
            rows.append(row)
            efficiency(rows)
            print(table([row]).splitlines()[-1], flush=True)
            provenance.write_result(out, result)
    print("\n" + table(rows), flush=True)
    return result
