"""The experiment's one record writer: every results file (whole, partial, solo or merged) in the one
result schema (`winjax.bench.provenance`), written whole or not at all, and read back."""

from __future__ import annotations

import dataclasses
import json
import os

from winjax.bench import provenance
from winjax.experiments.spec import ConvergencePreset


def path(out_dir: str, name: str, tail: str = "") -> str:
    """Where a preset's results go: ``<out_dir>/convergence_<name><tail>.json``."""
    return os.path.join(out_dir, f"convergence_{name}{tail}.json")


def header(p: ConvergencePreset, seed: int) -> dict:
    """What every results file starts with: provenance, preset, base seed and criteria."""
    return {
        **provenance.stamp("convergence"),
        "preset": p.name,
        "base_seed": seed,
        "criteria": dict(
            dataclasses.asdict(p.criteria),
            thresholds=p.criteria.thresholds(),
            time_to_threshold="the first eval from which the criterion holds for `patience` consecutive "
            "evals; runs that never reach it are censored at the budget",
        ),
    }


def save(results: dict, out_dir: str | None, name: str) -> dict:
    """``results`` as the file holds them (NaN as None), written with their plots under ``out_dir``
    (none where it is None); the plots' paths under ``plots``."""
    results = provenance.plain(results)
    if out_dir:
        from winjax.experiments import plots  # matplotlib, only where something is drawn

        provenance.write_result(path(out_dir, name), results)
        results["plots"] = plots.plot_all(results, out_dir, name)
    return results


def load(source: str) -> dict:
    try:
        with open(source) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{source}: not a readable results JSON ({e})") from e
