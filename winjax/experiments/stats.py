"""Statistics of time to threshold: censored times, bootstrap intervals, speed-ups and verdicts.

Every time is censored at the budget when a run never reaches its threshold: such a run counts with the
budget as its time (a lower bound on its true time), never dropped, so a setting that fails often looks
no better than it is. Intervals are percentile bootstraps from `scipy.stats.bootstrap` (resampling runs
within each setting independently); IQM is the 25 % trimmed mean of Agarwal et al. (2021).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import stats as sps

CONFIDENCE = 0.95
N_RESAMPLES = 2000


def first_sustained(
    values: Sequence[float], threshold: float, patience: int, strict: bool = False
) -> int | None:
    """Index of the first evaluation from which ``value >= threshold`` (``>`` if strict) holds for
    ``patience`` consecutive evaluations; None if it never does (NaN never meets a threshold).

    The run must have been evaluated ``patience`` times from that point on: a criterion first met at
    one of the last ``patience - 1`` evaluations of a run is not yet sustained.
    """
    if patience < 1:
        raise ValueError(f"patience must be >= 1, got {patience}")
    v = np.asarray(values, float)
    with np.errstate(invalid="ignore"):
        ok = (v > threshold) if strict else (v >= threshold)
    streak = 0
    for i, good in enumerate(ok):
        streak = streak + 1 if good else 0
        if streak == patience:
            return i - patience + 1
    return None


@dataclasses.dataclass(frozen=True)
class Censored:
    """Times to threshold of a group of runs, each either reached or censored at its budget."""

    times: np.ndarray  # f64[n]: the time reached, or the budget where censored
    censored: np.ndarray  # bool[n]

    @classmethod
    def of(cls, times: Sequence[float | None], budget: float | Sequence[float]) -> Censored:
        """``None`` entries are runs that never reached the threshold: censored at ``budget``."""
        budgets = np.broadcast_to(np.asarray(budget, float), (len(times),))
        cens = np.array([t is None for t in times], bool)
        vals = np.array([b if t is None else float(t) for t, b in zip(times, budgets, strict=True)], float)
        if np.any(vals[~cens] > budgets[~cens]):
            raise ValueError("a reached time exceeds its budget")
        return cls(vals, cens)

    @property
    def n(self) -> int:
        return int(self.times.shape[0])

    @property
    def reached(self) -> int:
        return int(np.sum(~self.censored))


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed from each end)."""
    return sps.trim_mean(x, 0.25, axis=axis)


def median(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.median(x, axis=axis)


def _interval(samples: tuple[np.ndarray, ...], statistic: Callable, seed: int) -> tuple[float, float]:
    if any(s.shape[0] < 2 for s in samples):
        return (math.nan, math.nan)
    if all(np.ptp(s) == 0 for s in samples):
        value = float(statistic(*samples, axis=-1))
        return (value, value)
    res = sps.bootstrap(
        samples,
        statistic,
        n_resamples=N_RESAMPLES,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        paired=False,
        rng=np.random.default_rng(seed),
    )
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def summarize(c: Censored, seed: int = 0) -> dict:
    """Median and IQM with 95 % bootstrap intervals, and how many runs reached the threshold."""
    t = c.times
    return {
        "n": c.n,
        "reached": c.reached,
        "censored": c.n - c.reached,
        "median": float(np.median(t)) if c.n else math.nan,
        "median_ci": _interval((t,), median, seed),
        "iqm": float(iqm(t)) if c.n else math.nan,
        "iqm_ci": _interval((t,), iqm, seed),
    }


def speedup(base: Censored, new: Censored, statistic: Callable = iqm, seed: int = 0) -> dict:
    """``statistic(base) / statistic(new)`` (> 1: ``new`` reaches the threshold sooner) and its interval.

    With censored runs the ratio is a bound, not an estimate: if ``new`` is censored its true time is
    larger (the ratio is optimistic for it), if ``base`` is censored the ratio is pessimistic.
    """

    def ratio(a, b, axis=-1):
        return statistic(a, axis=axis) / np.maximum(statistic(b, axis=axis), 1e-12)

    return {
        "ratio": float(ratio(base.times, new.times)),
        "ci": _interval((base.times, new.times), ratio, seed),
        "statistic": statistic.__name__,
        "bound": bound(base, new),
    }


def bound(base: Censored, new: Censored) -> str:
    """What a speed-up ``base / new`` computed from censored times is: ``estimate`` (no run censored),
    ``lower bound`` (only ``base`` has censored runs), ``upper bound`` (only ``new`` has), ``no bound``
    (both have), or ``none reached`` (every run of both censored: a tie within the budget)."""
    if base.reached == 0 and new.reached == 0:
        return "none reached"
    b, n = bool(np.any(base.censored)), bool(np.any(new.censored))
    return {(False, False): "estimate", (True, False): "lower bound", (False, True): "upper bound"}.get(
        (b, n), "no bound"
    )


def _prob_less(new: np.ndarray, base: np.ndarray, axis: int = -1) -> np.ndarray:
    # P(new < base) + P(new == base) / 2 over all pairs: the Mann-Whitney U statistic over n_new * n_base.
    a = np.expand_dims(new, -1)
    b = np.expand_dims(base, -2)
    return np.mean((a < b) + 0.5 * (a == b), axis=(-2, -1))


def probability_of_improvement(base: Censored, new: Censored, seed: int = 0) -> dict:
    """P(T_new < T_base) (ties count one half), with its bootstrap interval.

    Two runs censored at the same budget tie: neither is known to be faster.
    """

    def stat(b, n, axis=-1):
        return _prob_less(n, b)

    return {
        "p": float(_prob_less(new.times, base.times)),
        "ci": _interval((base.times, new.times), stat, seed),
    }


def verdict(ratio_ci: tuple[float, float]) -> str:
    """``faster`` if the speed-up's interval lies above 1, ``slower`` below 1, else ``on par``."""
    lo, hi = ratio_ci
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "undetermined"
    if lo > 1.0:
        return "faster"
    if hi < 1.0:
        return "slower"
    return "on par"


def mean_band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs (axis 0) at each point, with a 95 % bootstrap band; ``curves`` is f[runs, points]."""
    curves = np.asarray(curves, float)
    mean = np.nanmean(curves, axis=0)
    if curves.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    low = np.empty_like(mean)
    high = np.empty_like(mean)
    flat = np.all(np.ptp(curves, axis=0) == 0, axis=None)
    if flat:
        return mean, mean.copy(), mean.copy()
    res = sps.bootstrap(
        (curves,),
        np.mean,
        axis=0,
        n_resamples=1000,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(seed),
    )
    low[:] = np.where(np.ptp(curves, axis=0) == 0, mean, res.confidence_interval.low)
    high[:] = np.where(np.ptp(curves, axis=0) == 0, mean, res.confidence_interval.high)
    return mean, low, high
