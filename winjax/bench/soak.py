"""Soak: a long training run that counts compilations and watches host and device memory.

One M1 run of a training preset (default ``quick``: C MuJoCo on a CPU; ``gpu`` on a GPU) for many
updates, with a callback that samples after every chunk: the process's resident memory, the device's
bytes in use (where the device reports them) and the XLA compilations so far (JAX's
``backend_compile`` events). A healthy run compiles each of its programs once, in the first chunk and
its eval, and then neither compiles again nor grows. The result says how many compilations came after
the first chunk and how much memory grew from update ``--from-update`` to the end.

    python -m winjax.bench.soak --num-envs 64 --updates 2000            # the 2-core CPU figure
    python -m winjax.bench.soak --preset gpu --impl warp --num-envs 65536 --updates 1000 --unroll-length 8
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

from winjax.bench import provenance
from winjax.checks import COUNT, check

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def resident_bytes() -> int:
    """This process's resident set size now (Linux ``/proc/self/statm``; 0 where it is missing)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def device_bytes() -> int | None:
    """Bytes in use on the first JAX device, or None where the device does not say (CPUs)."""
    import jax

    stats = jax.devices()[0].memory_stats()
    return None if not stats else int(stats.get("bytes_in_use", 0))


class Sampler:
    """A training callback: one memory and compile sample after each chunk."""

    def __init__(self, on_sample=None):
        from jax import monitoring

        self.on_sample = on_sample
        self.compiles = 0
        self.samples: list[dict] = []
        self.t0 = time.perf_counter()
        monitoring.register_event_duration_secs_listener(self._event)

    def _event(self, name: str, duration: float, **kwargs) -> None:
        if name == COMPILE_EVENT:
            self.compiles += 1

    def __call__(self, info) -> None:
        self.samples.append(
            {
                "update": info.updates,
                "wall_s": time.perf_counter() - self.t0,
                "compiles": self.compiles,
                "host_rss_bytes": resident_bytes(),
                "device_bytes": device_bytes(),
                "steps_per_s": info.steps_per_s,
            }
        )
        if self.on_sample is not None:
            self.on_sample(self.samples)


def growth(samples: list[dict], key: str, from_update: int) -> dict | None:
    """``key``'s change from the first sample at or after ``from_update`` to the last, absolute and in
    percent (None when the device does not report it or the run is too short)."""
    rows = [s for s in samples if s["update"] >= from_update and s[key] is not None]
    if len(rows) < 2:
        return None
    first, last = rows[0][key], rows[-1][key]
    return {
        "from_update": rows[0]["update"],
        "to_update": rows[-1]["update"],
        "start": first,
        "end": last,
        "max": max(r[key] for r in rows),
        "percent": 100.0 * (last - first) / first if first else None,
    }


def soak(
    preset: str,
    num_envs: int,
    updates: int,
    eval_every: int,
    from_update: int,
    unroll_length: int | None = None,
    out: str | None = None,
    impl: str | None = None,
) -> dict:
    """Runs the soak; with ``out``, the record so far is written there after every chunk (marked
    ``"complete": false``), so a run stopped early still leaves what it measured."""
    from winjax.env import make_env
    from winjax.env.config import warp_sized_for
    from winjax.ppo.driver import train
    from winjax.ppo.presets import preset as training_preset

    p = training_preset(preset).m1()
    if impl is not None:
        p = dataclasses.replace(p, env=dataclasses.replace(p.env, mjx_impl=impl))
    ppo = dataclasses.replace(
        p.ppo, num_envs=num_envs, num_updates=updates, unroll_length=unroll_length or p.ppo.unroll_length
    )
    run = dataclasses.replace(
        p.run, eval_every=eval_every, success_threshold=None, budget_minutes=None, budget_updates=updates
    )
    env_config = warp_sized_for(p.env, run.worlds(num_envs))
    stamp = provenance.stamp("soak")
    config = {
        "preset": preset,
        "num_envs": num_envs,
        "updates": updates,
        "eval_every": eval_every,
        "from_update": from_update,
        "env": dataclasses.asdict(env_config),
        "ppo": dataclasses.asdict(ppo),
    }

    def record(samples: list[dict], complete: bool) -> dict:
        s = samples
        return {
            **stamp,
            "config": config,
            "complete": complete,
            "updates_done": s[-1]["update"] if s else 0,
            "compiles_in_first_chunk": s[0]["compiles"] - before if s else 0,
            "compiles_after_first_chunk": s[-1]["compiles"] - s[0]["compiles"] if s else 0,
            "host_rss_growth": growth(s, "host_rss_bytes", from_update),
            "device_bytes_growth": growth(s, "device_bytes", from_update),
            "samples": s,
        }

    def partial(samples: list[dict]) -> None:
        r = record(samples, complete=False)
        provenance.write_result(out, r)
        print(
            f"soak: update {r['updates_done']}/{updates}, {r['compiles_after_first_chunk']} compilations "
            f"after the first chunk, host {samples[-1]['host_rss_bytes'] / 2**20:.1f} MiB",
            flush=True,
        )

    env = make_env(env_config)
    sampler = Sampler(partial if out else None)
    before = sampler.compiles
    result = train(env, ppo, p.hp, run, callbacks=(sampler,), progress=False, tensorboard=False)
    r = record(sampler.samples, complete=True)
    r["updates_done"] = result.updates
    return r


def report(r: dict) -> str:
    def pct(g):
        if not g or g["percent"] is None:
            return "not reported"
        return f"{g['percent']:+.2f} % ({g['start'] / 2**20:.1f} -> {g['end'] / 2**20:.1f} MiB, max {g['max'] / 2**20:.1f})"

    host, dev = r["host_rss_growth"], r["device_bytes_growth"]
    frm = host["from_update"] if host else r["config"]["from_update"]
    return "\n".join(
        [
            f"soak: {r['config']['preset']}, {r['config']['num_envs']} envs, {r['updates_done']} updates on {r['device']}",
            f"compilations: {r['compiles_in_first_chunk']} in the first chunk and its eval, "
            f"{r['compiles_after_first_chunk']} after it",
            f"host memory from update {frm} to the end: {pct(host)}",
            f"device memory: {pct(dev)}",
        ]
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="quick", help="training preset (winjax.ppo.presets)")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--updates", type=int, default=2000)
    p.add_argument(
        "--unroll-length",
        type=int,
        default=None,
        help="env steps per env and update (default: the preset's); fewer make a long soak shorter",
    )
    p.add_argument(
        "--impl", choices=("jax", "warp"), default=None, help="MJX's implementation (default: the preset's)"
    )
    p.add_argument("--eval-every", type=int, default=50, help="updates per chunk (one sample each)")
    p.add_argument("--from-update", type=int, default=100, help="growth is measured from here")
    p.add_argument("--out", default=provenance.default_out("soak.json"))
    args = p.parse_args(argv)
    for name in ("num_envs", "updates", "eval_every"):
        check(f"--{name.replace('_', '-')}", getattr(args, name), COUNT)
    if args.unroll_length is not None:
        check("--unroll-length", args.unroll_length, COUNT)
    r = soak(
        args.preset,
        args.num_envs,
        args.updates,
        args.eval_every,
        args.from_update,
        args.unroll_length,
        args.out,
        args.impl,
    )
    provenance.write_result(args.out, r)
    print(report(r))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
