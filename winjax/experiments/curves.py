"""The curves of a run: each group's evals as arrays, the mean curve of every setting with its band, M1
against the clock (what the peers are drawn against), the learner's demo-row diagnostics and the
curriculum's frontier. A run is `winjax.experiments.run.run_winjax`'s dict."""

from __future__ import annotations

import numpy as np

from winjax.experiments import stats
from winjax.experiments.spec import ConvergencePreset


def eval_curves(evals: list[dict], agents: int) -> dict[str, np.ndarray]:
    """Eval rows into arrays ``[agents, evals]`` per metric (plus the update of each eval)."""
    updates = sorted({r["update"] for r in evals})
    index = {u: i for i, u in enumerate(updates)}
    out = {"update": np.asarray(updates, np.int64)}
    for key in ("success_rate", "task_return", "episode_return", "pickup_rate", "collision_rate"):
        arr = np.full((agents, len(updates)), np.nan)
        for r in evals:
            v = r.get(key)
            arr[r["seed"], index[r["update"]]] = np.nan if v is None else v
        out[key] = arr
    return out


def m1_wall_curve(w: dict, steps_per_update: int) -> dict | None:
    """M1's mean eval success rate against its group's clock (compile included) and env steps: the
    curve the peers' are drawn against. Every agent of a group shares its clock."""
    for g in w["groups"]:
        rows = [r for r, a in enumerate(g["agents"]) if w["agents"][a][0].demo is None]
        if rows and len(g["clock_s"]):
            success = np.asarray(g["curves"]["success_rate"], float)[rows]
            n = min(success.shape[1], len(g["clock_s"]))
            return {
                "env_steps": (np.asarray(g["curves"]["update"][:n]) * steps_per_update).tolist(),
                "wall_s_with_compile": (np.asarray(g["clock_s"][:n]) + g["compile_s"]).tolist(),
                "success_rate": np.nanmean(success[:, :n], axis=0).tolist(),
                "agents": len(rows),
            }
    return None


def setting_curves(w: dict, p: ConvergencePreset) -> dict:
    """Per setting: mean success rate and task return over seeds with 95 % bands, against env steps.

    A group that stopped at the threshold has its last eval carried forward to the budget, so every
    seed contributes at every point. A group stopped by the clock (or interrupted) has no points after
    its last eval, and the curves end where the last such group's evals do: updates that never ran are
    not drawn as a plateau.
    """
    n_points = p.budget_updates // p.criteria.eval_every
    grid = (np.arange(1, n_points + 1) * p.criteria.eval_every).astype(int)
    per_agent = {}
    lasts, clock_stopped = [], False
    for g in w["groups"]:
        upd = np.asarray(g["curves"]["update"])
        carried = g.get("stop_reason") == "threshold"
        last = int(upd[-1]) if len(upd) else 0
        lasts.append(last)
        clock_stopped |= not carried
        ran = carried | (grid <= last)
        for row, agent in enumerate(g["agents"]):
            vals = {}
            for key in ("success_rate", "task_return"):
                y = g["curves"][key][row]
                idx = np.searchsorted(upd, grid, side="right") - 1
                vals[key] = (
                    np.where((idx >= 0) & ran, y[np.clip(idx, 0, len(y) - 1)], np.nan)
                    if len(y)
                    else grid * np.nan
                )
            per_agent[agent] = vals
    keep = grid <= (max(lasts) if clock_stopped else grid[-1])
    grid = grid[keep]
    per_agent = {a: {k: v[keep] for k, v in vals.items()} for a, vals in per_agent.items()}
    out = {
        "updates": grid.tolist(),
        "env_steps": (grid * p.ppo.env_steps_per_update).tolist(),
        "settings": {},
    }
    for s in w["settings"]:
        ids = [i for i, (st, _) in enumerate(w["agents"]) if st == s]
        entry = {}
        for key in ("success_rate", "task_return"):
            arr = np.stack([per_agent[i][key] for i in ids])
            mean, lo, hi = stats.mean_band(arr)
            entry[key] = {"mean": mean.tolist(), "low": lo.tolist(), "high": hi.tolist()}
        out["settings"][s.name] = entry
    return out


_DEMO_KEYS = (
    "demo_ratio",
    "demo_clip_frac",
    "demo_abs_adv",
    "demo_abs_adv_raw",
    "demo_adv_mean",
    "demo_adv_raw_mean",
    "demo_ratio_q10",
    "demo_ratio_q50",
    "demo_ratio_q90",
    "demo_clip_frac_start",
    "demo_grad_share",
)


def demo_diagnostics(w: dict) -> dict:
    """Per setting: the learner's demo-row statistics over the updates where demos were active."""
    out = {}
    for g in w["groups"]:
        for r in g["update_rows"]:
            if not r.get("demo_active"):
                continue
            setting, _ = w["agents"][g["agents"][r["seed"]]]
            d = out.setdefault(setting.name, {k: [] for k in _DEMO_KEYS} | {"update": []})
            d["update"].append(r["update"])
            for k in _DEMO_KEYS:
                d[k].append(_digits(r.get(k)))
    # A strategy that puts no demo rows in the batch (``reset`` alone) records zeros: nothing to show.
    return {name: _thinned(d) for name, d in out.items() if any(v for k in _DEMO_KEYS for v in d[k])}


def curriculum(w: dict) -> dict:
    """Per setting of the ``reset`` strategy, per update, over its seeds: the frontier as a fraction
    of the demo walked back (median and quartiles), success from the frontier, the share of the
    seeds in the forward phase, p_k, success from the task's own starts in training, the shares of
    the update's frontier episodes that ended in a collision or at their horizon or had picked the
    window up, and the policy's standard deviation, approximate KL and training episodes' return
    (medians). Empty without the strategy."""
    lengths = w.get("demo_starts")
    # Per setting and update: (the agent's seed, its update row).
    rows: dict[str, dict[int, list[tuple[int, dict]]]] = {}
    for g in w["groups"]:
        for r in g["update_rows"]:
            setting, seed = w["agents"][g["agents"][r["seed"]]]
            if setting.demo is None or "reset" not in setting.strategy.partition("@")[0].split("+"):
                continue
            rows.setdefault(setting.name, {}).setdefault(r["update"], []).append((seed, r))
    out = {}
    for name, by_update in rows.items():
        demo = next(s.demo for s in w["settings"] if s.name == name)
        span = max(int(lengths[demo]) - 1, 1) if lengths is not None else None
        d = {
            k: []
            for k in ("update", "frontier_q25", "frontier_q50", "frontier_q75", "frontier_rate")
            + ("policy_std", "approx_kl", "episode_return")
        }
        d |= {
            "forward_share": [],
            "probability": [],
            "width": [],
            "collided": [],
            "timed_out": [],
            "picked": [],
        }
        d |= {"own_share": [], "own_success": [], "task_success": []}
        d["demo_steps"] = span
        for u in sorted(by_update):
            rs = [r for _, r in by_update[u]]
            if all(r.get("reset_frontier_steps") is not None for r in rs):
                # In demo steps: ``reset_back`` counts motion, not steps, with reset_by_motion.
                back = np.asarray([r["reset_frontier_steps"] for r in rs], float)
            else:
                back = np.asarray([r.get("reset_back") or 0 for r in rs], float)
            frac = np.minimum(back / span, 1.0) if span else back
            q = np.quantile(frac, [0.25, 0.5, 0.75])
            d["update"].append(u)
            d["frontier_q25"].append(float(q[0]))
            d["frontier_q50"].append(float(q[1]))
            d["frontier_q75"].append(float(q[2]))
            d["frontier_rate"].append(float(np.mean([r.get("reset_frontier_rate") or 0.0 for r in rs])))
            forward = [r.get("reset_forward") for r in rs]
            # 0 is the forward phase's first update, not a missing value.
            d["forward_share"].append(float(np.mean([f is not None and f >= 0 for f in forward])))
            d["probability"].append(float(np.mean([r.get("reset_probability") or 0.0 for r in rs])))
            # How far the demo starts have moved towards the task's own (reset_widen).
            d["width"].append(float(np.mean([r.get("reset_width") or 0.0 for r in rs])))
            # How this update's judged demo-started episodes ended, pooled over seeds (None if none
            # ended): a frontier that stalls on collisions wants another fix than one that times out.
            ended = sum(r.get("reset_ended") or 0 for r in rs)
            for k, col in (
                ("collided", "reset_collisions"),
                ("timed_out", "reset_timeouts"),
                ("picked", "reset_picked"),
            ):
                n = sum(r.get(col) or 0 for r in rs)
                d[k].append(float(n / ended) if ended and all(r.get(col) is not None for r in rs) else None)
            # The starts at the agent's own pickups: their share of the curriculum's starts, and how
            # often the episodes from them installed (None without any).
            d["own_share"].append(_pooled_rate(rs, "reset_starts", "reset_own_starts"))
            d["own_success"].append(_pooled_rate(rs, "reset_own_ended", "reset_own_successes"))
            # The episodes from the task's own starts while the curriculum acts, which gate the
            # forward phase with reset_forward_threshold.
            d["task_success"].append(_pooled_rate(rs, "reset_task_ended", "reset_task_successes"))
            # The learner's state beside the frontier's (median over seeds): a stall with a shrinking
            # policy and a growing KL is the learner's, not the curriculum's. The training episodes'
            # return, from the task's own starts once the forward phase has ended, is the stochastic
            # policy's success beside the evals' deterministic one.
            for k in ("policy_std", "approx_kl", "episode_return"):
                vals = [r[k] for r in rs if r.get(k) is not None]
                d[k].append(float(np.median(vals)) if vals else None)
        # Where each seed's curriculum ended (the loop's last update, its rows and frontiers): the
        # medians above hide how many seeds got how far.
        ends = sorted(zip(by_update[u], frac, strict=True), key=lambda e: e[0][0])
        d["end_by_seed"] = {
            str(seed): {
                "frontier": _digits(float(f)) if span else None,
                "forward": r.get("reset_forward"),
                "probability": _digits(r.get("reset_probability")),
                "width": _digits(r.get("reset_width")),
            }
            for (seed, r), f in ends
        }
        # Shares and fractions of a few hundred episodes or demo steps: four digits say all they can.
        out[name] = _thinned(
            {k: [_digits(v) for v in vs] if isinstance(vs, list) else vs for k, vs in d.items()}
        )
    return out


def _pooled_rate(rs: list[dict], ended: str, successes: str) -> float | None:
    """``successes`` over ``ended`` (counts of episodes or starts), pooled over the seeds' rows (None
    where ``ended`` is 0)."""
    n = sum(r.get(ended) or 0 for r in rs)
    return float(sum(r.get(successes) or 0 for r in rs) / n) if n else None


# Per-update diagnostics kept per setting and series: enough for every plot, while a run of thousands
# of updates x many settings would otherwise write tens of megabytes.
MAX_POINTS = 250


def _thinned(d: dict) -> dict:
    """``d`` with every list as long as ``d["update"]`` cut to at most `MAX_POINTS` entries: every
    k-th update, k the smallest that fits, and the last one, so that the record ends where the run did."""
    n = len(d["update"])
    stride = -(-n // MAX_POINTS)
    if stride <= 1:
        return d
    keep = list(range(0, n, stride))
    if keep[-1] != n - 1:
        keep.append(n - 1)
    return {k: [v[i] for i in keep] if isinstance(v, list) and len(v) == n else v for k, v in d.items()}


def _digits(v):
    """``v`` to the four significant digits the per-update diagnostics are kept at: statistics of a
    few hundred episodes or a batch's rows, which are stored for every update of every agent."""
    return float(f"{v:.4g}") if isinstance(v, float | np.floating) else v
