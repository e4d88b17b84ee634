"""Plots of a convergence run (from its results dict alone, so a committed JSON can be re-plotted).

- ``curves``: Figure-4 style learning curves, mean success rate and task return per setting with 95 %
  bootstrap bands over seeds, M1 against the M2 settings.
- ``per_demo``: time to the success threshold per demonstration (IQM with its interval; M1's as a band).
- ``speedup_vs_n``: the M2/M1 speed-up (IQM ratio and interval) against N, one line per demonstration.
- ``peers``: winjax's M1 against brax's PPO and PyBullet + SB3 in the same run, by env steps and by
  wall-clock seconds.
"""

from __future__ import annotations

import os
import re

import matplotlib
import numpy as np
from matplotlib.figure import (
    Figure,
)  # drawn without pyplot: importing this never changes a notebook's backend

_M2 = re.compile(r"M2 d(\d+) N(\d+)(?: (\S+))?")


def _parse(setting: str) -> tuple[int, int, str] | None:
    """``(demo, N, strategy)`` of an M2 setting's name; None for M1."""
    m = _M2.fullmatch(setting)
    return (int(m.group(1)), int(m.group(2)), m.group(3) or "paper") if m else None


def plot_curves(results: dict, path: str) -> str:
    c = results["curves"]
    x = np.asarray(c["env_steps"], float)
    fig = Figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    settings = list(c["settings"])
    m2 = [s for s in settings if s != "M1"]
    # One line per N (demos pooled by averaging their means) keeps many settings readable.
    by_n: dict[tuple, list[str]] = {}
    for s in m2:
        d, n, st = _parse(s)
        by_n.setdefault((st, n), []).append(s)
    colors = matplotlib.colormaps["viridis"](np.linspace(0.15, 0.85, max(len(by_n), 1)))
    ppo = results.get("config", {}).get("ppo", {})
    per_update = ppo.get("num_envs", 0) * ppo.get("unroll_length", 0)
    for ax, key, label in (
        (axes[0], "success_rate", "success rate"),
        (axes[1], "task_return", "task return"),
    ):
        m1 = c["settings"]["M1"][key]
        ax.plot(x, np.asarray(m1["mean"], float), color="k", lw=2, label="M1 (no demos)")
        ax.fill_between(x, np.asarray(m1["low"], float), np.asarray(m1["high"], float), color="k", alpha=0.15)
        for color, (n, names) in zip(colors, sorted(by_n.items()), strict=False):

            def arr(k, key=key, names=names):
                return np.nanmean([np.asarray(c["settings"][s][key][k], float) for s in names], axis=0)

            st, nn = n
            ax.plot(x, arr("mean"), color=color, lw=1.5, label=f"M2 {st} N={nn} ({len(names)} demos)")
            ax.fill_between(x, arr("low"), arr("high"), color=color, alpha=0.12)
        for row in results.get("criteria", {}).get("thresholds", []):
            if row["metric"] == key:  # the criteria's thresholds, as the paper's Figure 4 draws 0 and 2.97
                ax.axhline(row["threshold"], color="grey", ls=":", lw=1)
        ax.set_xlabel("env steps per agent")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if per_update:  # updates on top: at the paper's batch shape these are its epochs
            top = ax.secondary_xaxis("top", functions=(lambda v: v / per_update, lambda u: u * per_update))
            top.set_xlabel(f"updates ({per_update:,} env steps each)", fontsize=8)
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"{results['preset']} on {results['device']}: mean over seeds, 95% bootstrap band "
        "(M2 bands: mean over demos of per-demo bands)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _summaries(results: dict, crit: str = "success"):
    return results["analysis"]["settings"].get(crit, {})


def plot_per_demo(results: dict, path: str, crit: str = "success") -> str | None:
    per = _summaries(results, crit)
    m2 = {s: e for s, e in per.items() if _parse(s)}
    if not m2:
        return None
    unit = results["analysis"]["unit"]
    ns = sorted({(_parse(s)[2], _parse(s)[1]) for s in m2})
    demos = sorted({_parse(s)[0] for s in m2})
    fig = Figure(figsize=(max(6, len(demos) * 0.8), 4))
    ax = fig.subplots()
    width = 0.8 / len(ns)
    names = {(_parse(s)[2], _parse(s)[1], _parse(s)[0]): s for s in m2}
    for j, (st, n) in enumerate(ns):
        xs, ys, lo, hi = [], [], [], []
        for i, d in enumerate(demos):
            e = m2.get(names.get((st, n, d), ""))
            if e is None:
                continue
            s = e["summary"]
            xs.append(i + (j - (len(ns) - 1) / 2) * width)
            ys.append(s["iqm"])
            lo.append(s["iqm"] - (s["iqm_ci"][0] if s["iqm_ci"][0] is not None else s["iqm"]))
            hi.append((s["iqm_ci"][1] if s["iqm_ci"][1] is not None else s["iqm"]) - s["iqm"])
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=f"{st} N={n}")
    m1 = per["M1"]["summary"]
    ax.axhline(m1["iqm"], color="k", lw=1.5, label="M1 IQM")
    if m1["iqm_ci"][0] is not None:
        ax.axhspan(m1["iqm_ci"][0], m1["iqm_ci"][1], color="k", alpha=0.1)
    ax.set_xticks(range(len(demos)), [f"d{d}" for d in demos])
    ax.set_xlabel("demonstration")
    ax.set_ylabel(f"time to '{crit}' ({unit}, IQM, 95% CI; censored at budget)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_speedup_vs_n(results: dict, path: str, crit: str = "success") -> str | None:
    per = {s: e for s, e in _summaries(results, crit).items() if _parse(s) and _parse(s)[2] == "paper"}
    if len({_parse(s)[1] for s in per}) < 2:
        return None
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    demos = sorted({_parse(s)[0] for s in per})
    for d in demos:
        rows = sorted((_parse(s)[1], e["speedup_iqm"]) for s, e in per.items() if _parse(s)[0] == d)
        n = [r[0] for r in rows]
        ratio = [r[1]["ratio"] for r in rows]
        ax.plot(n, ratio, marker="o", lw=1, alpha=0.7, label=f"d{d}")
    # The mean over demos with the intervals' mean as a rough band.
    ns = sorted({_parse(s)[1] for s in per})
    mean = [np.mean([e["speedup_iqm"]["ratio"] for s, e in per.items() if _parse(s)[1] == n]) for n in ns]
    ax.plot(ns, mean, color="k", lw=2.5, label="mean over demos")
    ax.axhline(1.0, color="r", ls="--", lw=1)
    ax.set_xlabel("N (updates with demonstrations)")
    ax.set_ylabel("speed-up over M1 (IQM ratio)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_diagnostics(results: dict, path: str) -> str | None:
    """The learner's view of the demo rows while demos are active, averaged over a strategy's settings:
    importance ratios (quantiles), clipped fraction, advantages before and after normalisation, and
    the share of the policy gradient that comes from demo rows."""
    diag = results.get("demo_diagnostics") or {}
    if not diag:
        return None
    panels = (
        ("ratio π/μ (q10, q50, q90)", ("demo_ratio_q10", "demo_ratio_q50", "demo_ratio_q90"), "log"),
        ("clipped fraction at update start", ("demo_clip_frac_start",), "linear"),
        ("mean advantage: raw (dashed), normalised", ("demo_adv_raw_mean", "demo_adv_mean"), "symlog"),
        ("share of policy gradient from demo rows", ("demo_grad_share",), "linear"),
    )
    by_strategy: dict[str, list[dict]] = {}
    for setting, d in diag.items():
        parsed = _parse(setting)
        if parsed:
            by_strategy.setdefault(parsed[2], []).append(d)
    fig = Figure(figsize=(4 * len(panels), 3.4))
    axes = fig.subplots(1, len(panels))
    colors = matplotlib.colormaps["tab10"](np.arange(len(by_strategy)))
    for color, (st, ds) in zip(colors, sorted(by_strategy.items()), strict=False):
        for ax, (title, keys, scale) in zip(axes, panels, strict=True):
            for k, style in zip(keys, ("--", "-", ":"), strict=False):
                ys = [np.asarray(d.get(k) or [], float) for d in ds]
                us = [np.asarray(d["update"], float) for d in ds]
                if not any(len(y) for y in ys):
                    continue
                grid = np.unique(np.concatenate(us))
                mean = np.nanmean(
                    [
                        np.interp(grid, u, y, left=np.nan, right=np.nan)
                        for u, y in zip(us, ys, strict=True)
                        if len(y)
                    ],
                    axis=0,
                )
                ax.plot(grid, mean, style, color=color, label=st if k == keys[-1] else None)
            ax.set_title(title, fontsize=9)
            ax.set_yscale(scale)
            ax.set_xlabel("update")
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path


def _trailing_mean(y, window: int) -> np.ndarray:
    """The mean of each value and the ``window - 1`` before it, skipping missing ones (NaN)."""
    y = np.asarray([np.nan if v is None else v for v in y], float)
    out = np.full(len(y), np.nan)
    for i in range(len(y)):
        part = y[max(0, i - window + 1) : i + 1]
        if np.isfinite(part).any():
            out[i] = np.nanmean(part)
    return out


def plot_curriculum(results: dict, path: str) -> str | None:
    """The reverse-then-forward curriculum, one colour a strategy: how far back the frontier stands
    (each demonstration's median seed thin, the median over demonstrations thick), success from the
    frontier (and from the agent's own pickups, dashed), how the frontier's episodes end (collided solid, timed out dashed, had picked the window
    up dotted) and the chance p_k
    that an episode starts at it; rates as 20-update trailing means."""
    cur = results.get("curriculum") or {}
    if not cur:
        return None
    by_strategy: dict[str, list[dict]] = {}
    for name, d in sorted(cur.items()):
        parsed = _parse(name)
        by_strategy.setdefault(parsed[2] if parsed else name, []).append(d)
    fig = Figure(figsize=(16, 4.2))
    axes = fig.subplots(1, 4)
    colors = matplotlib.colormaps["tab10"](np.arange(len(by_strategy)) % 10)
    window = 20
    # (panel, key, rate, line style): a rate restarts whenever the frontier moves, so it is smoothed.
    panels = (
        (0, "frontier_q50", False, "-"),
        (1, "frontier_rate", True, "-"),
        (1, "own_success", True, "--"),
        (2, "collided", True, "-"),
        (2, "timed_out", True, "--"),
        (2, "picked", True, ":"),
        (3, "probability", False, "-"),
        (3, "width", False, "--"),
    )
    for color, (strategy, runs) in zip(colors, by_strategy.items(), strict=True):
        for i, key, rate, style in panels:
            ys = []
            for d in runs:
                if key not in d:  # written before the outcomes were recorded
                    continue
                y = _trailing_mean(d[key], window) if rate else np.asarray(d[key], float)
                axes[i].plot(d["update"], y, color=color, alpha=0.3, lw=0.8, ls=style)
                ys.append((np.asarray(d["update"], float), y))
            if not ys:
                continue
            n = min(len(y) for _, y in ys)
            label = None
            if i == 0:
                label = f"{strategy} ({len(runs)} demo{'s' if len(runs) > 1 else ''})"
            with np.errstate(all="ignore"):
                median = np.nanmedian(np.stack([y[:n] for _, y in ys]), axis=0)
            axes[i].plot(ys[0][0][:n], median, color=color, lw=2.2, ls=style, label=label)
    if not any("collided" in d for d in cur.values()):
        # A record written before the outcomes were counted.
        axes[2].text(
            0.5, 0.5, "not recorded in this run", ha="center", va="center", transform=axes[2].transAxes
        )
    titles = (
        "frontier: fraction of the demo walked back",
        f"success from the frontier -, from own pickups -- ({window}-update mean)",
        "frontier episodes: collided -, timed out --, had picked up :",
        "p_k (start at it) -, width of the widened starts --",
    )
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("update")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    fig.legend(loc="lower center", ncol=min(len(by_strategy), 3), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=100)
    return path


def plot_peers(results: dict, path: str) -> str | None:
    """Success rate of winjax's M1 agents, brax's PPO and PyBullet + SB3 against env steps and against
    wall-clock seconds (winjax and brax from their start, compile included; PyBullet's training clock)."""
    m1 = (results.get("winjax") or {}).get("m1_curve")
    lines = []
    if m1:
        lines.append((f"winjax M1 ({m1['agents']} agent(s), mean)", "k", m1, "wall_s_with_compile"))
    brax = results.get("brax") or {}
    if brax.get("evals"):
        lines.append(("brax PPO", "tab:orange", _columns(brax["evals"]), "wall_s_with_compile"))
    pyb = results.get("pybullet") or {}
    if pyb.get("evals"):
        lines.append(("PyBullet + SB3 PPO", "tab:green", _columns(pyb["evals"]), "wall_s"))
    if len(lines) < 2:
        return None
    fig = Figure(figsize=(11, 4))
    axes = fig.subplots(1, 2)
    threshold = results.get("criteria", {}).get("success_rate")
    for ax, xkey, xlabel in ((axes[0], "env_steps", "env steps"), (axes[1], None, "wall-clock seconds")):
        for label, color, data, wall in lines:
            x = np.asarray(data[xkey if xkey else wall], float)
            ax.plot(x, np.asarray(data["success_rate"], float), color=color, lw=1.8, label=label)
        if threshold is not None:
            ax.axhline(threshold, color="grey", ls=":", lw=1)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("eval success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[1].set_xscale("log")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(
        f"{results['preset']} on {results['device']}: winjax against its peers, same run", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _columns(rows: list[dict]) -> dict[str, list]:
    return {k: [r.get(k) for r in rows] for k in rows[0]}


def plot_all(results: dict, out_dir: str, name: str) -> list[str]:
    paths = [plot_curves(results, os.path.join(out_dir, f"convergence_{name}_curves.png"))]
    for fn, suffix in (
        (plot_peers, "peers"),
        (plot_per_demo, "per_demo"),
        (plot_speedup_vs_n, "speedup_vs_n"),
        (plot_diagnostics, "demo_diagnostics"),
        (plot_curriculum, "curriculum"),
    ):
        p = fn(results, os.path.join(out_dir, f"convergence_{name}_{suffix}.png"))
        if p:
            paths.append(p)
    return paths
