"""Results of several runs of one preset (e.g. its strategies split over several processes) as one
analysis, report and set of plots."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence

from winjax.bench import provenance
from winjax.experiments import record
from winjax.experiments.analysis import analyse
from winjax.experiments.report import report
from winjax.experiments.spec import as_ran

_SAME_ACROSS_RUNS = ("preset", "criteria")
_SAME_CONFIG = ("env", "hp", "seeds", "demos", "n_values", "budget_updates", "max_agents")


def merge_results(paths: Sequence[str], out_dir: str | None, log=print) -> dict:
    """Pools the agents of several result files of one preset and analyses them together.

    Each file must come from the same preset, criteria and configuration (learner strategy apart): a
    setting run in several files (M1 in each call, say) pools its runs as more seeds. Learning curves
    are per setting; one run in several files keeps the first file's curve. Writes
    ``convergence_<preset>.json`` (with ``sources``: each file's device, date and winjax block) and
    its plots to ``out_dir``, logs the report, and returns the merged results.
    """
    loaded = [(path, record.load(path)) for path in paths]
    if len(loaded) < 2:
        raise ValueError(f"merging needs at least two result files, got {len(loaded)}")
    first_path, first = loaded[0]
    for path, r in loaded:
        for key in ("preset", "criteria", "config", "agents"):
            if key not in r:
                raise ValueError(f"{path}: no {key!r} field: not a finished convergence result")
        for key in _SAME_ACROSS_RUNS:
            if r[key] != first[key]:
                raise ValueError(f"{path}: {key} differs from {first_path}'s: {r[key]!r} vs {first[key]!r}")
        for key in _SAME_CONFIG:
            if r["config"].get(key) != first["config"].get(key):
                raise ValueError(f"{path}: config.{key} differs from {first_path}'s")
    devices = {r["device"] for _, r in loaded}
    if len(devices) > 1:
        log(
            f"winjax: warning: the files come from different devices ({', '.join(sorted(devices))}): "
            "compare wall-clock seconds within a file only"
        )
    # The same setting and base seed in two files is one set of runs twice (the same PRNG keys), not
    # more seeds: each part of a split run needs its own --seed.
    owner: dict[tuple, str] = {}
    for path, r in loaded:
        seed = r.get("base_seed", 0)  # files written before base_seed was recorded used the default
        for setting in sorted({row["setting"] for row in r["agents"]}):
            if (setting, seed) in owner:
                raise ValueError(
                    f"{path}: setting {setting} with base seed {seed} is also in {owner[setting, seed]}: the "
                    "same runs, not more seeds (give each part of a split run its own --seed)"
                )
            owner[setting, seed] = path
    times = [dict(row, source=i) for i, (_, r) in enumerate(loaded) for row in r["agents"]]
    p = as_ran(first["preset"], times)
    mine = json.loads(json.dumps(dataclasses.asdict(p.criteria)))  # tuples as the file has lists
    if {k: first["criteria"].get(k) for k in mine} != mine:
        raise ValueError(
            f"{first_path}: its criteria are not the {p.name} preset's of this version of winjax "
            f"({ {k: first['criteria'].get(k) for k in mine} } vs {mine})"
        )
    if "M1" not in {row["setting"] for row in times}:
        raise ValueError("none of the files has M1 runs: the speed-ups need them")
    with_curves = [r["curves"] for _, r in loaded if r.get("curves")]
    if not with_curves:
        raise ValueError("none of the files has learning curves (partial results only)")
    curves = {"updates": with_curves[0]["updates"], "env_steps": with_curves[0]["env_steps"], "settings": {}}
    diagnostics, seen = {}, {}
    for _, r in loaded:
        # A partial file (a run cut after some groups) has its agents' times but no curves.
        for name, c in (r.get("curves") or {"settings": {}})["settings"].items():
            seen[name] = seen.get(name, 0) + 1
            curves["settings"].setdefault(name, c)
        for name, d in (r.get("demo_diagnostics") or {}).items():
            diagnostics.setdefault(name, d)
    results = {
        **provenance.stamp("convergence", device=" / ".join(sorted(devices))),
        "versions": first["versions"],
        "preset": first["preset"],
        "description": first["description"] + f" (merged from {len(loaded)} runs)",
        "config": dict(first["config"], strategies=list(p.strategies)),
        "criteria": first["criteria"],
        "sources": [
            {
                "file": os.path.basename(path),
                "base_seed": r.get("base_seed", 0),
                "date": r["date"],
                "device": r["device"],
                "versions": r["versions"],
                "strategies": sorted({row["strategy"] for row in r["agents"] if row["demo"] is not None}),
                "partial": "curves" not in r,
                "winjax": r.get("winjax"),
            }
            for path, r in loaded
        ],
        "agents": times,
        "analysis": analyse(p, times),
        "analysis_updates": analyse(p, times, "updates"),
        "curves": curves,
        "curves_note": "a setting run in several files shows the first file's curve: "
        + ", ".join(f"{k} ({v} files)" for k, v in seen.items() if v > 1),
        "demo_diagnostics": diagnostics,
    }
    w = [r["winjax"] for _, r in loaded if r.get("winjax")]
    run_s = sum(x["run_s"] for x in w)
    results["winjax"] = {
        "agents": len(times),
        "groups_run": sum(x["groups_run"] for x in w),
        "compile_s": sum(x["compile_s"] for x in w),
        "warp_build_s": sum(x.get("warp_build_s") or 0.0 for x in w),
        "run_s": run_s,
        "env_steps_per_s": sum(x["env_steps_per_s"] * x["run_s"] for x in w) / run_s if run_s else math.nan,
    }
    results = record.save(results, out_dir, p.name)
    log(report(p, results))
    return results
