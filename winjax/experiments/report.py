"""The text report of a results dict, or of a results file (whole, or partial from a cut run)."""

from __future__ import annotations

import math

import numpy as np

from winjax.experiments import record
from winjax.experiments.analysis import PEERS, peer_ratio
from winjax.experiments.spec import ConvergencePreset, as_ran


def _num(v, spec: str) -> str:
    """``v`` formatted, or ``-`` where there is no number (NaN, stored as None in the JSON)."""
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _f2(v) -> str:
    return _num(v, ".2f")


def _fmt_ci(x: dict, key: str) -> str:
    """``value [low, high]``, marked ``>=`` where censored runs make it a lower bound; one run has no
    interval."""
    lo, hi = x[key + "_ci"]
    at_least = ">=" if x.get("censored") else ""
    return f"{at_least}{_num(x[key], ',.0f')} [{_num(lo, ',.0f')}, {_num(hi, ',.0f')}]"


# How a speed-up from censored times reads (`winjax.experiments.stats.bound`).
_BOUND_MARK = {"lower bound": ">=", "upper bound": "<="}


def _ratio(sp: dict, width: int) -> str:
    mark = _BOUND_MARK.get(sp.get("bound"), "")
    return f"{mark + _f2(sp['ratio']):>{width}} [{_f2(sp['ci'][0])}, {_f2(sp['ci'][1])}]"


def _bound_note(sp: dict) -> str:
    b = sp.get("bound")
    return "" if b in (None, "estimate") else f" ({b})"


def report(p: ConvergencePreset, results: dict) -> str:
    lines = [f"# convergence {p.name} on {results['device']} ({results['date']})"]
    a = results["analysis"]
    for crit, per in a["settings"].items():
        lines.append(
            f"\n## time to threshold '{crit}' in {a['unit']} (IQM / median with 95% CI; a run that never "
            "reached it counts at its budget, and >= marks a lower bound)"
        )
        col = max([26, *map(len, per)])
        lines.append(
            f"{'setting':<{col}} {'reached':>8} {'IQM':>30} {'median':>30} {'speed-up':>22} {'P(impr.)':>9}"
        )
        for setting, e in per.items():
            s = e["summary"]
            row = f"{setting:<{col}} {s['reached']:>3}/{s['n']:<4} {_fmt_ci(s, 'iqm'):>30} {_fmt_ci(s, 'median'):>30}"
            if "speedup_iqm" in e:
                sp = e["speedup_iqm"]
                row += f" {_ratio(sp, 6)} {_f2(e['p_improvement']['p']):>8}  {e['verdict']}{_bound_note(sp)}"
            lines.append(row)
        if a["verdicts"].get(crit):
            lines.append(f"verdicts over seeds: {a['verdicts'][crit]}")
        strat = a.get("strategies", {}).get(crit, {})
        if len({k.rsplit(" N", 1)[0] for k in strat}) > 1:
            lines.append("strategies (M2 runs pooled over demonstrations; speed-up = IQM ratio, 95% CI):")
            width = max([24, *map(len, strat)])
            for k, e in strat.items():
                row = f"  {k:<{width}} vs M1 {_ratio(e['vs_M1'], 7)}{_bound_note(e['vs_M1'])}"
                if "vs_paper" in e:
                    row += f"  vs paper {_ratio(e['vs_paper'], 7)}{_bound_note(e['vs_paper'])}"
                lines.append(row + f"  per demo vs M1 {e['counts_vs_M1']}")
        if crit in a.get("seed0", {}):
            lines.append(f"the paper's one-seed protocol (seed 0): {a['seed0'][crit]['counts']}")
    if results.get("curriculum"):
        lines.append("\n## the reverse-then-forward curriculum (median over seeds)")
        lines += curriculum_lines(results["curriculum"])
    if "winjax" not in results:  # a partial file: the run was cut before its last group ended
        lines.append(f"\npartial results: settings done {len(results.get('settings_done', []))}")
        return "\n".join(lines)
    w = results["winjax"]
    lines.append(
        f"\nwinjax: {w['agents']} agents in {w['groups_run']} group(s) of one program, compile {w['compile_s']:.1f}s, "
        f"run {w['run_s']:.1f}s, {w['env_steps_per_s']:,.0f} env steps/s (all agents, learning included)"
        + (f"; MJX Warp kernel build {w['warp_build_s']:.1f}s before it" if w.get("warp_build_s") else "")
    )
    if "solo" in results:
        lines.append(solo_line(results["solo"]))
    for peer in PEERS:
        if peer in results:
            r = results[peer]
            if "skipped" in r:
                lines.append(f"{peer}: skipped: {r['skipped']}")
            else:
                rate = r.get("env_steps_per_s") or math.nan
                when = r.get("time_to_success") or "never (censored at the budget)"
                lines.append(f"{peer}: {rate:,.0f} env steps/s, time to success: {when}")
                ratio = peer_ratio(results, peer)
                if ratio:
                    lines.append(f"  {ratio['text']}")
    return "\n".join(lines)


def solo_line(s: dict) -> str:
    return (
        f"solo agent ({s['setting']}): compile {s['compile_s']:.1f}s, kernel build "
        f"{s.get('warp_build_s') or 0:.1f}s, {s['env_steps_per_s']:,.0f} env steps/s; success after "
        f"{s['time_to_success']}"
    )


def _recent(d: dict, first: int, key: str) -> list:
    """The values of series ``key`` from entry ``first`` on, without the missing ones."""
    return [x for x in (d.get(key) or [])[first:] if x is not None]


def curriculum_lines(curriculum: dict) -> list[str]:
    """The report's view of the curriculum: when the median seed's frontier reached the demo's first
    state, when half the seeds had begun the forward phase, and how the frontier's episodes of the
    last 20 updates ended and whether they had picked the window up (where the record has it)."""
    lines = []
    for name, d in sorted(curriculum.items()):
        u = np.asarray(d["update"])
        reached = u[np.asarray(d["frontier_q50"]) >= 1.0]
        forward = u[np.asarray(d["forward_share"]) >= 0.5]
        at = lambda x: f"update {int(x[0])}" if len(x) else "never"  # noqa: E731
        last = d["frontier_q50"][-1] if d["frontier_q50"] else 0.0
        line = (
            f"  {name:<26} frontier at the demo's start: {at(reached)}; forward phase (half the seeds): "
            f"{at(forward)}; median frontier at the end {last:.0%} of the demo"
        )
        # The record may keep every k-th update only (curves.MAX_POINTS): the last 20 by update number.
        first = int(np.searchsorted(u, u[-1] - 20, side="right")) if len(u) else 0
        shares = {k: _recent(d, first, k) for k in ("collided", "timed_out")}
        if all(shares.values()):
            collided, timed_out = (float(np.mean(v)) for v in shares.values())
            line += (
                f"; its episodes of the last 20 updates: {collided:.0%} collided, {timed_out:.0%} timed out"
            )
            picked = _recent(d, first, "picked")
            if picked:
                line += f", {float(np.mean(picked)):.0%} had picked the window up"
        # Updates without any start at the agent's own pickups count as a share of 0.
        own = _recent(d, first, "own_share")
        if any(own):
            success = _recent(d, first, "own_success")
            line += f"; {float(np.mean(own)):.0%} of its starts at the agent's own pickups"
            if success:
                line += f", {float(np.mean(success)):.0%} of those installed"
        ends = list((d.get("end_by_seed") or {}).values())
        if ends:
            n = len(ends)
            begun = sum((e["forward"] is not None and e["forward"] >= 0) for e in ends)
            done = sum(e["probability"] == 0.0 for e in ends)
            line += f"; seeds at the end: {begun} of {n} in the forward phase, {done} of {n} done (p = 0)"
        lines.append(line)
    return lines


def report_file(path: str) -> str:
    """The report of a results file, whole or partial (its preset's strategies as the file ran them)."""
    results = record.load(path)
    for key in ("preset", "device", "date", "analysis", "agents"):
        if not results.get(key):
            raise ValueError(f"{path}: no {key!r} field: not a convergence result with an analysis")
    return report(as_ran(results["preset"], results["agents"]), results)
