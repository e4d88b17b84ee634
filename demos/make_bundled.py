"""Regenerates the bundled demonstrations and their manifest, deterministically.

    python demos/make_bundled.py            # demos/demo_00.npz ... demo_09.npz, demos/manifest.json

The scripted expert (`winjax.demos.expert.ScriptedExpert`) drives the teleop recorder headless on the
env of `bundled_env_config` from ``env.reset(jax.random.key(seed))``, for seeds 0, 1, 2, ...; a seed
is skipped (and listed in the manifest) when its episode does not end in installation or its length
is outside 5800-7900 steps. The kept ones are validated together (exact replay) before the manifest
is written. Same library versions, same machine type: the same bytes; on other x86-64 machines, the
tolerances of ``REPRODUCIBILITY`` (written into the manifest).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time

BUNDLED_DATE = "2026-12-12T00:00:00+00:00"

# What a regeneration promises (tests/test_demos_bundled.py checks it). On the machine type that made
# the files they come back byte for byte. Elsewhere the expert's IK runs through other LAPACK kernels,
# and its actions can differ in their last bits; the physics then sees the same clipped targets.
REPRODUCIBILITY = {
    "same_machine_type": "byte-identical files",
    "across_machines": {
        "exact": "lengths, key states, integer and boolean arrays, metadata",
        "states_atol": 1e-9,
        "states_max_ulp": 1,
        "actions_max_ulp": 4,
    },
}


def main(argv=None) -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--out", default=here, help="folder for the files and manifest.json")
    p.add_argument("--count", type=int, default=10, help="how many demonstrations")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--min-steps", type=int, default=5800)
    p.add_argument("--max-steps", type=int, default=7900)
    args = p.parse_args(argv)

    from winjax.demos.bundled import MANIFEST, bundled_env_config, sha256
    from winjax.demos.expert import ScriptedExpert
    from winjax.demos.io import atomic_path, load_demos, save_demos
    from winjax.demos.recorder import demos_from_recordings, record_headless
    from winjax.demos.schema import Demos, concat_episodes
    from winjax.demos.validate import format_report, validate
    from winjax.env import make_env

    env = make_env(bundled_env_config())
    kept, skipped = [], []
    for seed in itertools.count(args.first_seed):
        if len(kept) == args.count:
            break
        if seed > args.first_seed + 10 * args.count:
            print("too many seeds skipped", file=sys.stderr)
            return 1
        t0 = time.perf_counter()
        expert = ScriptedExpert(env.scene, seed)
        rec = record_headless(env, expert, seed)
        ok = rec.ok and args.min_steps <= rec.steps <= args.max_steps
        print(
            f"seed {seed}: {rec.status}, {rec.steps} steps, skill {expert.style.skill:.2f} "
            f"({time.perf_counter() - t0:.1f} s){'' if ok else ' -> skipped'}",
            flush=True,
        )
        if not ok:
            skipped.append({"seed": seed, "status": rec.status, "steps": rec.steps})
            continue
        demos = demos_from_recordings(
            env,
            [rec],
            "scripted",
            date=BUNDLED_DATE,
            expert_seed=seed,
            expert_style=dataclasses.asdict(expert.style),
            expert_phases=[[s, ph] for s, ph in expert.log],
        )
        path = os.path.join(args.out, f"demo_{len(kept):02d}.npz")
        save_demos(path, demos)
        kept.append((seed, path, expert.style.skill))

    sets = [load_demos(path, scene=env) for _, path, _ in kept]
    together = Demos.create(concat_episodes([s.episode(0) for s in sets]), sets[0].metadata)
    reports = validate(env, together, length_range=(args.min_steps, args.max_steps))
    print(format_report(reports, "bundled demonstrations"))
    if not all(r.usable for r in reports):
        return 1
    files = []
    for (seed, path, skill), rep, s in zip(kept, reports, sets, strict=True):
        files.append(
            {
                "file": os.path.basename(path),
                "sha256": sha256(path),
                "bytes": os.path.getsize(path),
                "seed": seed,
                "length": rep.length,
                "key_states": [int(k) for k in s.episode(0)["key_states"]],
                "score": round(rep.score, 2),
                "efficiency": round(rep.efficiency, 3),
                "rms_jerk": round(rep.rms_jerk, 2),
                "idle_fraction": round(rep.idle_fraction, 3),
                "skill": round(skill, 3),
            }
        )
    manifest = {
        "schema_version": sets[0].metadata["schema_version"],
        "scene_hash": env.scene.config_hash,
        "generator": "demos/make_bundled.py",
        "date": BUNDLED_DATE,
        "reproducibility": REPRODUCIBILITY,
        "files": files,
        "skipped_seeds": skipped,
        "total_bytes": sum(f["bytes"] for f in files),
    }
    with atomic_path(os.path.join(args.out, MANIFEST), ".json") as tmp, open(tmp, "w") as f:
        json.dump(manifest, f, indent=1)
        f.write("\n")
    print(f"wrote {len(files)} files, {manifest['total_bytes']} bytes, and {MANIFEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
