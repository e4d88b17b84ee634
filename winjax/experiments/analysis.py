"""Time to threshold of every agent, read off its evals and censored where it never got there, and its
statistics: per setting, per strategy, the paper's one-seed protocol, and winjax against the peers.

The statistics themselves (IQM, bootstrap intervals, speed-ups, verdicts) are `winjax.experiments.stats`.
"""

from __future__ import annotations

import math

import numpy as np

from winjax.experiments import stats
from winjax.experiments.spec import ConvergencePreset

# The peers in the report: brax's PPO (on winjax's env), PyBullet + SB3 (the paper's stack), and SB3 on
# winjax's physics.
PEERS = ("brax", "pybullet", "sb3_winjax")


def agent_times(p: ConvergencePreset, run: dict) -> list[dict]:
    """Per agent and criterion: time to threshold in updates, env steps and seconds (or censored)."""
    per_update = p.ppo.env_steps_per_update
    out = []
    for g in run["groups"]:
        curves, clock = g["curves"], g["clock_s"]
        updates = curves["update"]
        demo_rows = np.zeros((len(g["agents"]), max(g["updates"], 1)), np.int64)
        for r in g["update_rows"]:
            demo_rows[r["seed"], r["update"]] = r.get("demo_rows") or 0
        demo_cum = np.cumsum(demo_rows, axis=1)
        for row, agent in enumerate(g["agents"]):
            setting, seed = run["agents"][agent]
            times = {}
            for crit in p.criteria.thresholds():
                i = stats.first_sustained(
                    curves[crit["metric"]][row], crit["threshold"], p.criteria.patience, crit["strict"]
                )
                reached = i is not None
                # Censored at the last update observed: the budget, or where the group stopped (a
                # wall-clock budget, or every agent meeting the primary criterion).
                u = int(updates[i]) if reached else int(g["updates"])
                wall = float(clock[i]) if reached else float(clock[-1]) if len(clock) else math.nan
                times[crit["name"]] = {
                    "reached": reached,
                    "updates": u,
                    "env_steps": u * per_update,
                    # Demo rows take slot places of simulated rows; counted on top, as the samples seen.
                    "env_steps_plus_demo": u * per_update
                    + int(demo_cum[row, min(u, demo_cum.shape[1]) - 1] if u else 0),
                    "wall_s": wall,
                    "wall_s_with_compile": wall + g["compile_s"],
                }
            out.append(
                {
                    "agent": agent,
                    "setting": setting.name,
                    "demo": setting.demo,
                    "n": setting.n,
                    "strategy": setting.strategy,
                    "seed": seed,
                    "times": times,
                }
            )
    return out


def _censored(rows: list[dict], crit: str, unit: str) -> stats.Censored:
    return stats.Censored.of(
        [r["times"][crit][unit] if r["times"][crit]["reached"] else None for r in rows],
        [r["times"][crit][unit] for r in rows],
    )


def _strategy_summary(times: list[dict], crit: str, unit: str, base: stats.Censored) -> dict:
    """Per demo strategy and N: all its M2 runs pooled over demonstrations, against M1 and ``paper``.

    Also the per-demonstration verdicts against M1 (how many demonstrations make it faster, on par,
    slower) and against ``paper`` with the same demonstration and N.
    """
    m2 = [r for r in times if r["demo"] is not None]
    out = {}
    for st in sorted({r["strategy"] for r in m2}):
        for n in sorted({r["n"] for r in m2 if r["strategy"] == st}):
            rows = [r for r in m2 if r["strategy"] == st and r["n"] == n]
            pooled = _censored(rows, crit, unit)
            entry = {"summary": stats.summarize(pooled), "vs_M1": stats.speedup(base, pooled)}
            # The paper's strategy at the same N, else at its own largest N (a curriculum runs at an
            # N of its own: it is compared with the paper's strategy as the paper ran it).
            paper = [r for r in m2 if r["strategy"] == "paper" and r["n"] == n]
            if not paper:
                paper_ns = [r["n"] for r in m2 if r["strategy"] == "paper"]
                paper = [r for r in m2 if r["strategy"] == "paper" and paper_ns and r["n"] == max(paper_ns)]
            if st != "paper" and paper:
                entry["vs_paper"] = stats.speedup(_censored(paper, crit, unit), pooled)
            per_demo = {}
            for d in sorted({r["demo"] for r in rows}):
                mine = _censored([r for r in rows if r["demo"] == d], crit, unit)
                v = {"vs_M1": stats.verdict(stats.speedup(base, mine)["ci"])}
                theirs = [r for r in paper if r["demo"] == d]
                if st != "paper" and theirs:
                    v["vs_paper"] = stats.verdict(stats.speedup(_censored(theirs, crit, unit), mine)["ci"])
                per_demo[d] = v
            entry["per_demo"] = per_demo
            entry["counts_vs_M1"] = _counts(v["vs_M1"] for v in per_demo.values())
            out[f"{st} N{n}"] = entry
    return out


def _counts(verdicts) -> dict[str, int]:
    verdicts = list(verdicts)
    return {k: verdicts.count(k) for k in ("faster", "on par", "slower")}


def analyse(p: ConvergencePreset, times: list[dict], unit: str = "env_steps") -> dict:
    """Per setting and criterion: summaries; per M2 setting: speed-up over M1, P(improvement), verdict."""
    by_setting: dict[str, list[dict]] = {}
    for r in times:
        by_setting.setdefault(r["setting"], []).append(r)
    out = {"unit": unit, "settings": {}, "verdicts": {}, "seed0": {}}
    for crit in p.criteria.thresholds():
        name = crit["name"]
        base = _censored(by_setting["M1"], name, unit)
        per = {}
        for setting, rows in by_setting.items():
            c = _censored(rows, name, unit)
            entry = {"summary": stats.summarize(c)}
            if setting != "M1":
                entry["speedup_iqm"] = stats.speedup(base, c, stats.iqm)
                entry["speedup_median"] = stats.speedup(base, c, stats.median)
                entry["p_improvement"] = stats.probability_of_improvement(base, c)
                entry["verdict"] = stats.verdict(entry["speedup_iqm"]["ci"])
            per[setting] = entry
        out["settings"][name] = per
        counts = {}
        for entry in per.values():
            if "verdict" in entry:
                counts[entry["verdict"]] = counts.get(entry["verdict"], 0) + 1
        out["verdicts"][name] = counts
        out.setdefault("strategies", {})[name] = _strategy_summary(times, name, unit, base)
        if p.paper_seed0:
            # The paper's protocol: one run per setting; faster/slower by at least one eval interval.
            seed0 = {r["setting"]: r for r in times if r["seed"] == 0}
            t1 = seed0["M1"]["times"][name]
            step = p.criteria.eval_every * (p.ppo.env_steps_per_update if unit == "env_steps" else 1)
            v = {}
            for setting, r in seed0.items():
                if setting == "M1":
                    continue
                t2 = r["times"][name]
                if not (t1["reached"] or t2["reached"]):
                    v[setting] = "on par"
                elif t2[unit] + step <= t1[unit] and t2["reached"]:
                    v[setting] = "faster"
                elif t1[unit] + step <= t2[unit] and t1["reached"]:
                    v[setting] = "slower"
                else:
                    v[setting] = "on par"
            out["seed0"][name] = {"verdicts": v, "counts": _counts(v.values())}
    return out


def peer_ratio(results: dict, peer: str) -> dict | None:
    """How much sooner winjax reached success than ``peer`` in wall-clock, from a results dict.

    winjax's time is its lone agent's (``solo``) where there is one, else the base seed's M1 agent's,
    compile included; brax's includes its compile; the SB3 peers' is their training time. A peer that
    never reached it gives a lower bound (its censored time). None where winjax never reached it.
    """
    solo = results.get("solo") or {}
    mine, who = None, ""
    if (solo.get("time_to_success") or {}).get("reached"):
        mine, who = solo["time_to_success"]["wall_s_with_compile"], "lone agent"
    else:
        base = results.get("base_seed", 0)
        for a in results.get("agents", []):
            t = a["times"].get("success", {})
            if a["setting"] == "M1" and a["seed"] == base and t.get("reached"):
                mine, who = t["wall_s_with_compile"], f"M1 seed {base}"
                break
    r = results.get(peer) or {}
    if mine is None or "skipped" in r:
        return None
    t = r.get("time_to_success")
    if t:
        theirs, bound = t.get("wall_s_with_compile", t.get("wall_s")), False
    else:
        theirs, bound = r.get("total_s") or r.get("wall_s"), True
    if not theirs:
        return None
    x = theirs / mine
    text = (
        f"winjax ({who}, {mine:.1f}s incl. compile) {'at least ' if bound else ''}{x:.1f}x sooner than "
        f"{peer} ({theirs:.1f}s{', censored' if bound else ''})"
    )
    return {"ratio": x, "lower_bound": bound, "winjax_s": mine, "peer_s": theirs, "text": text}
