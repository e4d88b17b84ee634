"""The convergence benchmark's statistics on synthetic data with known answers."""

import math

import numpy as np
import pytest

from winjax.experiments import stats


def test_first_sustained_needs_patience_consecutive_evals():
    v = [0.1, 0.95, 0.2, 0.9, 0.92, 0.97, 0.3]
    assert stats.first_sustained(v, 0.9, 1) == 1
    assert stats.first_sustained(v, 0.9, 3) == 3
    assert stats.first_sustained(v, 0.9, 4) is None
    # Strict threshold (the paper's "return > 0"): equal is not enough.
    assert stats.first_sustained([0.0, 0.0, 1e-3], 0.0, 1, strict=True) == 2
    # NaN never meets a threshold; a criterion met only at the run's last eval is not yet sustained.
    assert stats.first_sustained([math.nan, 1.0], 0.5, 2) is None
    with pytest.raises(ValueError, match="patience"):
        stats.first_sustained(v, 0.9, 0)


def test_censored_runs_count_at_their_budget():
    c = stats.Censored.of([100, None, 300], budget=1000)
    np.testing.assert_array_equal(c.times, [100, 1000, 300])
    np.testing.assert_array_equal(c.censored, [False, True, False])
    assert (c.n, c.reached) == (3, 2)
    s = stats.summarize(c)
    assert s["median"] == 300 and s["censored"] == 1
    with pytest.raises(ValueError, match="exceeds its budget"):
        stats.Censored.of([2000], budget=1000)


def test_all_censored_is_a_tie_not_a_win():
    base = stats.Censored.of([None] * 6, budget=500)
    new = stats.Censored.of([None] * 6, budget=500)
    sp = stats.speedup(base, new)
    assert sp["ratio"] == 1.0 and sp["ci"] == (1.0, 1.0)
    assert stats.probability_of_improvement(base, new)["p"] == 0.5
    assert stats.verdict(sp["ci"]) == "on par"


def test_a_speedup_from_censored_times_says_which_bound_it_is():
    reached = stats.Censored.of([100, 200, 300], budget=1000)
    some = stats.Censored.of([100, None, 300], budget=1000)
    none = stats.Censored.of([None, None], budget=1000)
    assert stats.speedup(reached, reached)["bound"] == "estimate"
    # A censored M1's true times are longer: the speed-up over it can only be larger.
    assert stats.speedup(none, reached)["bound"] == "lower bound"
    assert stats.speedup(some, reached)["bound"] == "lower bound"
    assert stats.speedup(reached, some)["bound"] == "upper bound"
    assert stats.speedup(some, some)["bound"] == "no bound"
    assert stats.speedup(none, none)["bound"] == "none reached"


def test_the_report_marks_lower_bounds():
    from winjax.experiments.report import _fmt_ci, _ratio

    summary = {"iqm": 4000.0, "iqm_ci": (4000.0, 4000.0), "censored": 2}
    assert _fmt_ci(summary, "iqm") == ">=4,000 [4,000, 4,000]"
    assert _fmt_ci(dict(summary, censored=0), "iqm") == "4,000 [4,000, 4,000]"
    sp = stats.speedup(
        stats.Censored.of([None] * 3, budget=900), stats.Censored.of([90, 100, 110], budget=900)
    )
    assert _ratio(sp, 8).strip().startswith(">=9.00")


def test_clear_win_is_faster_with_an_interval_above_one():
    rng = np.random.default_rng(0)
    base = stats.Censored.of(list(rng.uniform(900, 1100, 12)), budget=2000)
    new = stats.Censored.of(list(rng.uniform(180, 220, 12)), budget=2000)
    sp = stats.speedup(base, new)
    assert 4.0 < sp["ratio"] < 6.0
    assert sp["ci"][0] > 1.0 and sp["ci"][0] <= sp["ratio"] <= sp["ci"][1]
    pi = stats.probability_of_improvement(base, new)
    assert pi["p"] == 1.0
    assert stats.verdict(sp["ci"]) == "faster"
    # The same pair the other way round is slower.
    back = stats.speedup(new, base)
    assert stats.verdict(back["ci"]) == "slower"
    assert stats.probability_of_improvement(new, base)["p"] == 0.0


def test_overlapping_settings_are_on_par():
    rng = np.random.default_rng(1)
    a = stats.Censored.of(list(rng.normal(1000, 200, 10).clip(1)), budget=5000)
    b = stats.Censored.of(list(rng.normal(1000, 200, 10).clip(1)), budget=5000)
    sp = stats.speedup(a, b)
    assert sp["ci"][0] < 1.0 < sp["ci"][1]
    assert stats.verdict(sp["ci"]) == "on par"
    assert 0.2 < stats.probability_of_improvement(a, b)["p"] < 0.8


def test_ties_count_half_in_the_probability_of_improvement():
    base = stats.Censored.of([10, 20], budget=100)
    new = stats.Censored.of([10, 30], budget=100)
    # pairs (new, base): (10,10) tie, (10,20) win, (30,10) loss, (30,20) loss -> (0.5 + 1) / 4
    assert stats.probability_of_improvement(base, new)["p"] == pytest.approx(0.375)


def test_iqm_trims_a_quarter_from_each_end():
    x = np.array([1, 2, 3, 4, 5, 6, 7, 100.0])
    assert stats.iqm(x) == pytest.approx(np.mean([3, 4, 5, 6]))
    s = stats.summarize(stats.Censored.of(list(x), budget=1000))
    lo, hi = s["iqm_ci"]
    assert lo <= s["iqm"] <= hi


def test_single_run_has_no_interval():
    s = stats.summarize(stats.Censored.of([5], budget=10))
    assert s["median"] == 5 and all(math.isnan(v) for v in s["iqm_ci"])
    assert stats.verdict((math.nan, math.nan)) == "undetermined"


def test_mean_band_brackets_the_mean():
    rng = np.random.default_rng(2)
    curves = rng.uniform(0, 1, (8, 5))
    curves[:, 0] = 0.25  # a point where every run agrees has a zero-width band
    mean, lo, hi = stats.mean_band(curves)
    np.testing.assert_allclose(mean, curves.mean(0))
    assert np.all(lo <= mean + 1e-12) and np.all(mean <= hi + 1e-12)
    assert lo[0] == hi[0] == 0.25


def test_curriculum_summary_counts_the_forward_phase_from_its_first_update():
    from winjax.experiments import curves
    from winjax.experiments.spec import Setting

    setting = Setting(demo=0, n=10, strategy="reset")
    row = dict(update=0, reset_frontier_steps=30, reset_frontier_rate=0.5, reset_probability=0.9)
    rows = [
        dict(row, seed=0, reset_forward=0, policy_std=0.2, approx_kl=0.01, episode_return=-1.0),
        dict(row, seed=1, reset_forward=-1, policy_std=0.4, approx_kl=0.03, episode_return=2.0),
    ]
    outcomes = [
        dict(reset_ended=3, reset_collisions=1, reset_timeouts=2, reset_picked=3),
        dict(reset_ended=1, reset_collisions=1, reset_timeouts=0, reset_picked=0),
    ]
    rows = [dict(r, **o) for r, o in zip(rows, outcomes, strict=True)]
    w = {
        "settings": [setting],
        "agents": [(setting, 0), (setting, 1)],
        "groups": [{"agents": [0, 1], "update_rows": rows}],
        "demo_starts": np.array([61]),
    }
    d = curves.curriculum(w)[setting.name]
    assert d["forward_share"] == [0.5] and d["frontier_q50"] == [0.5] and d["demo_steps"] == 60
    np.testing.assert_allclose(
        [d["policy_std"][0], d["approx_kl"][0], d["episode_return"][0]], [0.3, 0.02, 0.5]
    )
    # Outcomes pooled over the seeds' ended frontier episodes: 2 of 4 collided, 2 of 4 timed out.
    assert d["collided"] == [0.5] and d["timed_out"] == [0.5] and d["picked"] == [0.75]
    # No frontier episode ended: no share, rather than a 0 that reads as none collided.
    for r in rows:
        r.update(reset_ended=0, reset_collisions=0, reset_timeouts=0, reset_picked=0)
    assert curves.curriculum(w)[setting.name]["collided"] == [None]


def test_curriculum_report_line_gives_how_the_last_frontier_episodes_ended():
    from winjax.experiments.report import curriculum_lines

    d = dict(update=[0, 1, 2], frontier_q50=[0.2, 0.5, 1.0], forward_share=[0.0, 0.0, 1.0])
    outcomes = dict(collided=[None, 0.5, 0.1], timed_out=[None, 0.5, 0.3], picked=[None, 0.2, 0.4])
    (line,) = curriculum_lines({"M2 d0 N9 reset": dict(d, **outcomes)})
    assert "frontier at the demo's start: update 2; forward phase (half the seeds): update 2" in line
    assert line.endswith(
        "median frontier at the end 100% of the demo; its episodes of the last 20 updates: 30% collided, 40% timed out, "
        "30% had picked the window up"
    )
    # A record written before the outcomes were kept reads as it did.
    (old,) = curriculum_lines({"M2 d0 N9 reset": d})
    assert old.endswith("median frontier at the end 100% of the demo")
    # Starts at the agent's own pickups: an update without any counts as a share of 0, and a run
    # without them (shares of 0 throughout) says nothing of them.
    own = dict(own_share=[None, 0.0, 0.5], own_success=[None, None, 0.2])
    (line,) = curriculum_lines({"M2 d0 N9 reset": dict(d, **outcomes, **own)})
    assert line.endswith("; 25% of its starts at the agent's own pickups, 20% of those installed")
    (none,) = curriculum_lines({"M2 d0 N9 reset": dict(d, **outcomes, own_share=[None, 0.0, 0.0])})
    assert "own pickups" not in none
