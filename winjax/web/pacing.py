"""A loop's real-time pace: each step waits for its slot of ``period`` seconds, and its work is timed."""

from __future__ import annotations

import time

import numpy as np

MAX_LAG = 0.25  # s behind the clock after which the loop gives the lag up instead of rushing to catch up


class RealtimeClock:
    """Paces a loop at one step per ``period`` seconds and records each step's work time.

    Call `begin` before the first step, `step_started` when a step's work starts and `step_done` when
    it ends: `step_done` sleeps until the step's slot is over. A step that ends after its slot counts
    as a missed deadline; the next steps then start at once to catch up, unless the loop is more than
    ``max_lag`` behind, when the clock restarts from now (a slow moment is not followed by a burst).
    """

    def __init__(self, period: float, max_lag: float = MAX_LAG, sleep=time.sleep):
        if not period > 0:
            raise ValueError(f"the clock's period must be positive, got {period!r}")
        self.period = float(period)
        self.max_lag = float(max_lag)
        self._sleep = sleep
        self.work: list[float] = []  # s, per step
        self.late: list[bool] = []  # per step: ended after its slot
        self.begin()

    def begin(self) -> None:
        """Restarts the slots from now (the counts are kept)."""
        self._t0 = self._started = time.perf_counter()
        self._k = 0

    def step_started(self) -> None:
        self._started = time.perf_counter()

    def step_done(self) -> None:
        now = time.perf_counter()
        self.work.append(now - self._started)
        self._k += 1
        deadline = self._t0 + self._k * self.period
        self.late.append(now > deadline)
        if now > deadline:
            if now - deadline > self.max_lag:
                self.begin()
        else:
            self._sleep(deadline - now)

    @property
    def missed(self) -> int:
        return int(sum(self.late))

    def clear(self) -> None:
        """Forgets the steps timed so far."""
        self.work.clear()
        self.late.clear()

    def summary(self) -> dict:
        """Step work times [ms] (p50, p99, max) and the missed deadlines, of every step so far."""
        w = np.asarray(self.work) * 1e3
        if not len(w):
            return {"steps": 0, "missed": 0}
        return {
            "steps": len(w),
            "p50_ms": float(np.percentile(w, 50)),
            "p99_ms": float(np.percentile(w, 99)),
            "max_ms": float(w.max()),
            "missed": int(self.missed),
            "missed_fraction": self.missed / len(w),
            "period_ms": self.period * 1e3,
        }
