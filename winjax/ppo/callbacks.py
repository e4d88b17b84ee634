"""What a training loop reports to, and polls: the driver's callbacks.

`winjax.ppo.driver.train` calls each callback's hooks in order: ``setup`` first of all, ``start`` once
the run is restored or initialised, ``stop_reason`` at every safe point, ``chunk`` after each chunk's
eval, ``saved`` after each checkpoint and ``end`` whatever happens. The progress bar, the record files
(CSV, JSON, TensorBoard, the eval plot) and the Ctrl-C stop are callbacks like any other; a plain
function passed as a callback is called with each chunk's `ChunkInfo`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from collections.abc import Callable, Sequence

import numpy as np

from winjax import interrupts
from winjax.ppo import records


@dataclasses.dataclass(frozen=True)
class Start:
    """What ``start`` sees: the run's size and its history so far (a resumed run's is not empty)."""

    max_updates: int
    updates: int
    history: dict
    out_dir: str | None


@dataclasses.dataclass(frozen=True)
class ChunkInfo:
    """What ``chunk`` sees after each chunk (host values).

    Attributes:
        updates: updates done so far.
        env_steps: env steps per seed so far.
        evals: this chunk's eval rows, one per seed.
        steps_per_s: env steps a second over all seeds, learning included.
        chunk_s: this chunk's training seconds.
        eval_s: its eval's seconds.
        compile_s: compiling so far (chunk and eval programs).
        first: the chunk's first update.
        update_rows: its metric rows, one per update and seed (`winjax.ppo.records`).
    """

    updates: int
    env_steps: int
    evals: list[dict]
    steps_per_s: float
    chunk_s: float = math.nan
    eval_s: float = math.nan
    compile_s: float = math.nan
    first: int = 0
    update_rows: list[dict] = dataclasses.field(default_factory=list)


class Callback:
    """A training loop's observer; every hook does nothing unless overridden."""

    def setup(self) -> None:
        """Before anything is built or compiled."""

    def start(self, start: Start) -> None:
        """Before the first chunk."""

    def stop_reason(self) -> str | None:
        """A reason to stop now (polled at each safe point), or None."""
        return None

    def chunk(self, info: ChunkInfo) -> None:
        """After each chunk and its eval."""

    def saved(self, record: dict) -> None:
        """After each checkpoint, with the run's record (configs, loop state, history)."""

    def end(self, record: dict) -> None:
        """When the loop is left, normally or not, with the run's record."""


class OnChunk(Callback):
    """A plain function of each chunk's `ChunkInfo`."""

    def __init__(self, fn: Callable[[ChunkInfo], None]):
        self.fn = fn

    def chunk(self, info: ChunkInfo) -> None:
        self.fn(info)


def as_callbacks(callbacks: Sequence) -> list[Callback]:
    """Callbacks, plain functions wrapped in `OnChunk`."""
    out = []
    for cb in callbacks:
        if isinstance(cb, Callback):
            out.append(cb)
        elif callable(cb):
            out.append(OnChunk(cb))
        else:
            raise TypeError(f"train: a callback must be a Callback or a function, got {type(cb).__name__}")
    return out


class StopOnInterrupt(Callback):
    """The first Ctrl-C stops the run at the next safe point; a second one aborts (`winjax.interrupts`)."""

    def __init__(self):
        self.flag = interrupts.InterruptFlag()

    def setup(self) -> None:
        self.flag.__enter__()

    def stop_reason(self) -> str | None:
        return "interrupted" if self.flag.requested else None

    def end(self, record: dict) -> None:
        self.flag.__exit__()


def nonfinite_warnings(rows: Sequence[dict], first: int, last: int) -> list[str]:
    """Warning lines for the non-finite values counted in the metric rows of updates ``first``..``last``."""
    lines = []
    bad_rows = int(sum(r.get("nonfinite_rows") or 0 for r in rows))
    if bad_rows:
        lines.append(
            f"winjax: warning: updates {first}-{last}: {bad_rows} rollout rows had a non-finite reward or "
            "observation and were left out of training"
        )
    actions = int(sum(r.get("nonfinite_actions") or 0 for r in rows))
    if actions:
        lines.append(
            f"winjax: warning: updates {first}-{last}: the policy gave {actions} non-finite actions "
            "(NaN or inf), which the env sanitised: its parameters or inputs are not finite"
        )
    return lines


def _mean_row(rows: Sequence[dict], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else float("nan")


class ProgressBar(Callback):
    """A tqdm bar of updates with speed and eval rates, and the non-finite warnings (to stderr)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.bar = None
        self.bad_actions = 0

    def start(self, start: Start) -> None:
        self.bad_actions = sum(r.get("nonfinite_actions") or 0 for r in start.history["updates"])
        if self.enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=start.max_updates,
                initial=start.updates,
                unit="upd",
                dynamic_ncols=True,
                file=sys.stderr,
            )

    def chunk(self, info: ChunkInfo) -> None:
        self.bad_actions += int(sum(r.get("nonfinite_actions") or 0 for r in info.update_rows))
        for line in nonfinite_warnings(info.update_rows, info.first, info.updates - 1):
            self.write(line)
        if self.bar is None:
            return
        rows = info.evals
        post = {"steps/s": f"{info.steps_per_s:,.0f}", "ret": f"{_mean_row(rows, 'episode_return'):.3g}"}
        if self.bad_actions:
            post["NONFINITE ACTIONS"] = f"{self.bad_actions:,}"  # the run's total so far, once there are any
        if rows and rows[0].get("success_rate") is not None:
            post["success"] = f"{_mean_row(rows, 'success_rate'):.2f}"
            post["pickup"] = f"{_mean_row(rows, 'pickup_rate'):.2f}"
            post["collide"] = f"{_mean_row(rows, 'collision_rate'):.2f}"
        self.bar.set_postfix(post, refresh=False)
        self.bar.update(info.updates - info.first)

    def write(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr)

    def end(self, record: dict) -> None:
        if self.bar is not None:
            self.bar.close()


class RecordFiles(Callback):
    """``updates.csv``, ``evals.csv``, ``metrics.json``, TensorBoard events and the eval plot under ``out_dir``."""

    def __init__(self, out_dir: str, tensorboard: bool = True):
        self.out_dir = out_dir
        self.tensorboard = tensorboard
        self.files: records.RunFiles | None = None

    def start(self, start: Start) -> None:
        self.files = records.RunFiles(self.out_dir, start.history, tensorboard=self.tensorboard)

    def chunk(self, info: ChunkInfo) -> None:
        self.files.updates(info.update_rows)
        self.files.evals(info.evals)

    def saved(self, record: dict) -> None:
        self.files.json(record)

    def end(self, record: dict) -> None:
        if self.files is None:
            return
        self.files.json(record)
        evals = record["history"]["evals"]
        if evals:
            path = os.path.join(self.out_dir, records.PLOT_PNG)
            records.plot_evals(evals, path, title=os.path.basename(self.out_dir))
        self.files.close()
