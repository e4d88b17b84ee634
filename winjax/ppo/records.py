"""Host-side metric records of a run: rows as plain dicts, CSV and JSON files, TensorBoard, a plot.

History rows are JSON-ready dicts (Python ints, floats, bools; NaN stored as None), one per update
and seed (``updates``) and one per eval and seed (``evals``). They go into the checkpoint, so a resumed
run rewrites its files from the checkpoint's history and continues them exactly.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from types import SimpleNamespace

import numpy as np

UPDATES_CSV = "updates.csv"
EVALS_CSV = "evals.csv"
METRICS_JSON = "metrics.json"
PLOT_PNG = "eval_curve.png"


def _py(x):
    """A numpy scalar as a JSON-ready Python value (NaN and inf as None)."""
    v = np.asarray(x).item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# The run files' names of the namespaced metrics that do not follow ``namespace_name``.
_FLAT_NAMES = {"reset/frontier": "reset_back"}
_BARE = ("train", "ppo", "health")  # namespaces whose metrics keep their bare names


def flat_name(name: str) -> str:
    """The run files' column of a namespaced metric: ``ppo/approx_kl -> approx_kl``, ``demo/rows ->
    demo_rows``, ``reset/frontier -> reset_back``."""
    if name in _FLAT_NAMES:
        return _FLAT_NAMES[name]
    space, _, rest = name.partition("/")
    return rest if space in _BARE else f"{space}_{rest}"


def flat_metrics(metrics: dict) -> SimpleNamespace:
    """The update metrics (`winjax.ppo.train.UpdateMetrics`) under the run files' flat names, as
    attributes (``m.demo_rows``); the one place the namespaced names meet the files' columns."""
    return SimpleNamespace(**{flat_name(k): v for k, v in metrics.items()})


def rows_from_tree(tree, prefix: dict, seeds: int, axis_updates: bool) -> list[dict]:
    """Rows from a host copy of a metrics struct.

    Args:
        tree: a flax struct or namespace of numpy arrays, ``[S, U]`` per field (``axis_updates``) or
            ``[S]``; a dict of namespaced metrics goes through `flat_metrics` first.
        prefix: fields put first in each row; values may be lists indexed ``[u]`` (``axis_updates``).
        seeds: S.
        axis_updates: whether the arrays have the update axis.
    """
    if isinstance(tree, dict):
        tree = flat_metrics(tree)
    fields = {k: np.asarray(v) for k, v in vars(tree).items()}
    rows = []
    n = next(iter(fields.values())).shape[1] if axis_updates else 1
    for u in range(n):
        for s in range(seeds):
            row = {k: (v[u] if isinstance(v, list) else v) for k, v in prefix.items()}
            row["seed"] = s
            for k, v in fields.items():
                row[k] = _py(v[s, u] if axis_updates else v[s])
            rows.append(row)
    return rows


class RunFiles:
    """Writes ``updates.csv``, ``evals.csv`` and ``metrics.json`` under ``out_dir`` (and TensorBoard events
    under ``out_dir/tb`` when ``tensorboardX`` is importable)."""

    def __init__(self, out_dir: str, history: dict, tensorboard: bool = True):
        self.out_dir = out_dir
        os.makedirs(out_dir, exist_ok=True)
        self._columns: dict[str, list[str]] = {}
        # Rewritten from the history: a resumed run drops rows written after its checkpoint.
        for name, rows in ((UPDATES_CSV, history["updates"]), (EVALS_CSV, history["evals"])):
            self._rewrite(name, rows)
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                SummaryWriter = None
            if SummaryWriter is not None:
                last = history["updates"][-1]["env_steps"] if history["updates"] else None
                self._tb = SummaryWriter(os.path.join(out_dir, "tb"), purge_step=last)

    def _rewrite(self, name: str, rows: Sequence[dict]) -> None:
        path = os.path.join(self.out_dir, name)
        if not rows:
            open(path, "w").close()
            return
        self._columns[name] = list(dict.fromkeys(k for row in rows for k in row))
        self._write(path, "w", name, rows)

    def append(self, name: str, rows: Sequence[dict]) -> None:
        if not rows:
            return
        path = os.path.join(self.out_dir, name)
        columns = self._columns.get(name)
        if columns is not None and not set(rows[0]) <= set(columns):
            # A run resumed from an older version's checkpoint: a metric added since gets a column,
            # empty in the rows before it.
            with open(path, newline="") as f:
                earlier = list(csv.DictReader(f))
            self._columns[name] = columns + [k for k in rows[0] if k not in columns]
            self._write(path, "w", name, earlier + list(rows))
            return
        if columns is None:
            self._columns[name] = list(rows[0])
        self._write(path, "a", name, rows, header=columns is None)

    def _write(self, path: str, mode: str, name: str, rows: Sequence[dict], header: bool = True) -> None:
        with open(path, mode, newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self._columns[name], restval="")
            if header:
                writer.writeheader()
            writer.writerows(rows)

    def updates(self, rows: Sequence[dict]) -> None:
        self.append(UPDATES_CSV, rows)
        self._scalars("train", rows)

    def evals(self, rows: Sequence[dict]) -> None:
        self.append(EVALS_CSV, rows)
        self._scalars("eval", rows)

    def _scalars(self, group: str, rows: Sequence[dict]) -> None:
        """Means over seeds, one point per env-step count."""
        if self._tb is None:
            return
        by_step: dict[int, list[dict]] = {}
        for r in rows:
            by_step.setdefault(r["env_steps"], []).append(r)
        for step, rs in by_step.items():
            for k in rs[0]:
                if k in ("seed", "env_steps", "update"):
                    continue
                vals = [r[k] for r in rs if isinstance(r[k], (int, float)) and not isinstance(r[k], bool)]
                if vals:
                    self._tb.add_scalar(f"{group}/{k}", float(np.mean(vals)), step)

    def json(self, payload: dict) -> None:
        path = os.path.join(self.out_dir, METRICS_JSON)
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            json.dump(payload, f)
        os.replace(tmp, path)  # never a half-written file

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def plot_evals(evals: Sequence[dict], path: str, title: str = "") -> str:
    """Plots the eval curve (rates and return against env steps, mean over seeds) to a PNG.

    Drawn on a bare `matplotlib.figure.Figure`: no pyplot figure is opened and the backend is left
    alone, so training inside a notebook does not switch off its inline plots.
    """
    from matplotlib.figure import Figure

    steps = sorted({r["env_steps"] for r in evals})

    def mean(key):
        out = []
        for s in steps:
            vals = [r[key] for r in evals if r["env_steps"] == s and r[key] is not None]
            out.append(np.mean(vals) if vals else np.nan)
        return np.array(out)

    fig = Figure(figsize=(10, 3.6))
    ax_rate, ax_ret = fig.subplots(1, 2)
    x = np.array(steps, float)
    for key, label in (
        ("success_rate", "success"),
        ("pickup_rate", "pickup"),
        ("collision_rate", "collision"),
    ):
        y = mean(key)
        if np.any(np.isfinite(y)):
            ax_rate.plot(x, y, marker=".", label=label)
    ax_rate.set_ylim(-0.02, 1.02)
    ax_rate.set_xlabel("env steps (per seed)")
    ax_rate.set_ylabel("rate over eval episodes")
    if ax_rate.lines:
        ax_rate.legend()
    ax_ret.plot(x, mean("episode_return"), marker=".", color="k")
    ax_ret.set_xlabel("env steps (per seed)")
    ax_ret.set_ylabel("eval return (deterministic policy)")
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
