"""The convergence benchmark end to end at its ``cpu-quick`` preset (the CI run), and its command line."""

import json
import os

import numpy as np
import pytest

from winjax import experiments
from winjax.bench import cli, provenance
from winjax.experiments import run as running
from winjax.experiments.analysis import peer_ratio
from winjax.experiments.report import report


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("conv")
    lines = []
    p = experiments.preset("shaped-cpu-quick")
    results = experiments.run_experiment(p, str(out), seed=0, progress=False, peers=True, log=lines.append)
    return p, results, out, lines


def test_every_agent_is_timed_and_none_is_dropped(quick):
    p, r, _, _ = quick
    arms = 1 + len(p.strategies) * len(p.demos) * len(p.n_values)
    assert len(r["agents"]) == p.agents == p.seeds * arms
    for setting in p.settings():
        rows = [a for a in r["agents"] if a["setting"] == setting.name]
        assert sorted(a["seed"] for a in rows) == list(range(p.seeds))
        summary = r["analysis"]["settings"]["success"][setting.name]["summary"]
        assert summary["n"] == p.seeds and summary["reached"] + summary["censored"] == p.seeds
    for a in r["agents"]:
        t = a["times"]["success"]
        # A tiny budget: nobody converges, so every run is censored at the budget it spent.
        assert not t["reached"] and t["updates"] == p.budget_updates
        assert t["env_steps"] == p.budget_updates * p.ppo.env_steps_per_update
        assert t["wall_s_with_compile"] >= t["wall_s"] > 0
        if a["demo"] is not None:
            # Demo transitions count on top of the simulated steps while demos were active.
            assert t["env_steps_plus_demo"] > t["env_steps"]
        else:
            assert t["env_steps_plus_demo"] == t["env_steps"]


def test_groups_share_one_compiled_program(quick):
    """Every group, whatever its agents' strategies, runs the one program compiled first."""
    p, r, _, _ = quick
    groups = r["winjax"]["groups"]
    assert len(groups) == -(-p.agents // p.max_agents) >= 2
    assert groups[0]["compile_s"] > 0 and all(g["compile_s"] == 0 for g in groups[1:])
    assert {g["strategy"] for g in groups} == {"switch+dapg"}  # paper and recompute+dapg
    # The groups mix strategies: a group is a slice of the agents, not of one strategy.
    ids = set(groups[1]["agents"])
    strategies = {a["strategy"] for a in r["agents"] if a["demo"] is not None and a["agent"] in ids}
    assert strategies == {"paper", "recompute+dapg"}


def test_results_carry_device_versions_config_and_criteria(quick, tmp_path):
    p, r, out, _ = quick
    with open(os.path.join(out, "convergence_shaped-cpu-quick.json")) as f:
        saved = json.load(f)
    assert saved["device"].startswith("CPU") and saved["versions"]["jax"]
    provenance.check(saved)  # the one result schema: commit, command, ISO-UTC date...
    assert saved["benchmark"] == "convergence" and saved["command"]
    assert saved["config"]["ppo"]["num_envs"] == p.ppo.num_envs
    assert saved["criteria"]["patience"] == p.criteria.patience
    assert [t["name"] for t in saved["criteria"]["thresholds"]] == ["success", "return>0", "return>2.97"]
    assert saved["date"][:4].isdigit()
    # Demo diagnostics of the learner for every M2 setting, over the updates with demos.
    diag = saved["demo_diagnostics"]
    assert set(diag) == {s.name for s in p.settings() if s.demo is not None}
    for d in diag.values():
        assert max(d["update"]) < int(p.hp.demo_updates) and all(v is not None for v in d["demo_ratio"])


def test_curves_have_bands_for_every_setting(quick):
    p, r, _, _ = quick
    c = r["curves"]
    assert len(c["env_steps"]) == p.budget_updates // p.criteria.eval_every
    for name in (s.name for s in p.settings()):
        for key in ("success_rate", "task_return"):
            band = c["settings"][name][key]
            m, lo, hi = (np.asarray(band[k], float) for k in ("mean", "low", "high"))
            assert np.all(lo <= m + 1e-9) and np.all(m <= hi + 1e-9)


def test_plots_are_written_and_not_blank(quick):
    import imageio.v2 as imageio

    p, r, out, _ = quick
    names = sorted(os.path.basename(x) for x in r["plots"])
    # One N only: no speed-up-vs-N plot.
    kinds = ("curves", "demo_diagnostics", "peers", "per_demo")
    assert names == [f"convergence_shaped-cpu-quick_{k}.png" for k in kinds]
    # The peers plot draws M1's mean success against its group's clock, one point per eval.
    m1 = r["winjax"]["m1_curve"]
    assert m1["agents"] == p.seeds and len(m1["success_rate"]) == p.budget_updates // p.criteria.eval_every
    assert np.all(np.diff(m1["wall_s_with_compile"]) > 0) and m1["wall_s_with_compile"][0] > 0
    for path in r["plots"]:
        img = np.asarray(imageio.imread(path))
        assert img.std() > 5, f"{path} looks blank"


def test_strategies_are_compared_with_m1_and_paper(quick):
    p, r, _, lines = quick
    strat = r["analysis"]["strategies"]["success"]
    assert set(strat) == {"paper N2", "recompute+dapg N2"}
    other = strat["recompute+dapg N2"]
    assert "vs_paper" in other and "vs_paper" not in strat["paper N2"]
    assert set(other["per_demo"]) == {"0", "1"} or set(other["per_demo"]) == {0, 1}
    assert sum(other["counts_vs_M1"].values()) == len(p.demos)
    assert "strategies (M2 runs pooled" in lines[-1]


def test_results_of_split_runs_merge_into_one_analysis(quick, tmp_path):
    """Strategies split over two runs: each file has its own M1, pooled as more seeds."""
    p, _, out, _ = quick
    with open(os.path.join(out, "convergence_shaped-cpu-quick.json")) as f:
        saved = json.load(f)
    paths = []
    for seed, name in enumerate(("paper", "recompute+dapg")):
        part = dict(saved, agents=[a for a in saved["agents"] if a["demo"] is None or a["strategy"] == name])
        part["base_seed"] = seed  # as `--seed` gives each run its own agents
        if name != "paper":  # as a run cut after its first group leaves it: times, no curves
            part = {k: v for k, v in part.items() if k not in ("curves", "winjax")}
        paths.append(str(tmp_path / f"{name}.json"))
        with open(paths[-1], "w") as f:
            json.dump(part, f)
    lines = []
    merged = experiments.merge_results(paths, str(tmp_path / "merged"), log=lines.append)
    success = merged["analysis"]["settings"]["success"]
    assert success["M1"]["summary"]["n"] == 2 * p.seeds
    assert success["M2 d0 N2 recompute+dapg"]["summary"]["n"] == p.seeds
    assert "vs_paper" in merged["analysis"]["strategies"]["success"]["recompute+dapg N2"]
    assert [s["strategies"] for s in merged["sources"]] == [["paper"], ["recompute+dapg"]]
    assert [s["partial"] for s in merged["sources"]] == [False, True]
    assert os.path.exists(tmp_path / "merged" / "convergence_shaped-cpu-quick.json") and merged["plots"]
    with open(tmp_path / "merged" / "convergence_shaped-cpu-quick.json") as f:
        provenance.check(json.load(f))
    assert "strategies (M2 runs pooled" in lines[-1]
    bad = dict(saved, criteria=dict(saved["criteria"], patience=9))
    with open(tmp_path / "bad.json", "w") as f:
        json.dump(bad, f)
    with pytest.raises(ValueError, match="bad.json: criteria differs"):
        experiments.merge_results([paths[0], str(tmp_path / "bad.json")], None, log=lines.append)
    with open(tmp_path / "same_seed.json", "w") as f:
        json.dump(dict(json.load(open(paths[1])), base_seed=0), f)
    with pytest.raises(ValueError, match="same_seed.json: setting M1 with base seed 0 is also in"):
        experiments.merge_results([paths[0], str(tmp_path / "same_seed.json")], None, log=lines.append)
    with pytest.raises(ValueError, match="nope.json: not a readable"):
        experiments.merge_results([paths[0], str(tmp_path / "nope.json")], None, log=lines.append)
    with pytest.raises(ValueError, match="at least two"):
        experiments.merge_results(paths[:1], None, log=lines.append)


def test_report_and_peers(quick):
    _, r, _, lines = quick
    text = lines[-1]
    assert "time to threshold 'success'" in text and "M2 d0 N2" in text and "brax" in text
    b = r["brax"]
    assert "skipped" not in b, b
    assert b["evals"] and all(0.0 <= e["success_rate"] <= 1.0 for e in b["evals"])
    assert r["solo"]["compile_s"] > 0 and not r["solo"]["reached"]


def test_cli_help_lists_every_option(capsys):
    from winjax.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "convergence", "--help"])
    text = capsys.readouterr().out
    for flag in ("--preset", "--out", "--seeds", "--budget-updates", "--max-agents", "--no-peers", "--impl"):
        assert flag in text
    assert "default: shaped-cpu-quick" in text
    assert tuple(experiments.PRESETS) == cli.PRESET_NAMES


def test_cli_rejects_bad_values_in_one_line(capsys):
    from winjax.cli import main

    assert main(["bench", "convergence", "--seeds", "0"]) == 2
    assert capsys.readouterr().err.strip() == "winjax: error: --seeds must be >= 1, got 0"
    with pytest.raises(SystemExit):
        main(["bench", "convergence", "--preset", "nope"])
    assert main(["bench", "convergence", "--no-solo", "--solo-only"]) == 2
    assert "--no-solo and --solo-only contradict" in capsys.readouterr().err
    assert main(["bench", "convergence", "--with-brax"]) == 2
    assert "--with-brax goes with --solo-only" in capsys.readouterr().err
    assert main(["bench", "convergence", "--budget-minutes", "0"]) == 2
    assert capsys.readouterr().err.strip() == "winjax: error: --budget-minutes must be > 0, got 0.0"


def test_cli_runs_a_gpu_preset_on_the_c_backend_with_chosen_demos(capsys):
    from winjax.cli import build_parser, main

    args = build_parser().parse_args(
        ["bench", "convergence", "--preset", "shaped-strategies", "--backend", "c", "--demos", "3,0"]
    )
    p = cli.resolve(args)
    assert p.env.backend == "c" and p.demos == (3, 0) and p.env.mjx_impl == "warp"
    assert p.budget_minutes is None
    swept = cli.resolve(
        build_parser().parse_args(
            ["bench", "convergence", "--preset", "shaped-n-sweep", "--n-values", "20,50"]
        )
    )
    assert swept.n_values == (20, 50) and swept.agents == swept.seeds * (1 + 2 * len(swept.demos))
    # A curriculum the preset runs at its own N takes the N asked for too.
    pinned = cli.resolve(
        build_parser().parse_args(["bench", "convergence", "--preset", "paper-task-strategies"])
    )
    assert pinned.strategy_n and {s.n for s in pinned.settings() if s.demo is not None} == {20, 500}
    asked = cli.resolve(
        build_parser().parse_args(
            ["bench", "convergence", "--preset", "paper-task-strategies", "--n-values", "3000"]
        )
    )
    assert {s.n for s in asked.settings() if s.demo is not None} == {3000}
    # The paper's strategy at N = 20 beside a curriculum at the whole budget, in one program.
    both = cli.resolve(
        build_parser().parse_args(
            ["bench", "convergence", "--preset", "paper-task-strategies", "--n-values", "20"]
            + ["--strategies", "paper,recompute+dapg+reset@retimed-target-gated"]
            + ["--strategy-n", "recompute+dapg+reset=3000"]
        )
    )
    assert {(s.strategy, s.n) for s in both.settings() if s.demo is not None} == {
        ("paper", 20),
        ("recompute+dapg+reset@retimed-target-gated", 3000),
    }
    assert (
        cli.resolve(
            build_parser().parse_args(["bench", "convergence", "--budget-minutes", "2.5"])
        ).budget_minutes
        == 2.5
    )
    assert [s.demo for s in p.settings() if s.demo is not None][:2] == [3, 0]
    for bad, message in (
        (["--demos", "10"], "--demos: '10' is not a bundled demonstration index (0..9)"),
        (["--demos", "1,1"], "--demos must name distinct indices, got '1,1'"),
        (
            ["--preset", "shaped-cpu-peers", "--demos", "1"],
            "--demos: preset 'shaped-cpu-peers' runs no demonstrations",
        ),
        (["--n-values", "0"], "--n-values: '0' is not a whole number of updates >= 1"),
        (["--n-values", "5,5"], "--n-values must name distinct values, got '5,5'"),
        (
            ["--preset", "shaped-cpu-peers", "--n-values", "5"],
            "--n-values: preset 'shaped-cpu-peers' runs no demonstrations",
        ),
        (["--strategy-n", "paper"], "--strategy-n: 'paper' is not STRATEGY=N"),
        (
            ["--strategy-n", "paper=0"],
            "--strategy-n: 'paper=0': N must be a whole number of updates >= 1, got '0'",
        ),
        (
            ["--strategy-n", "reset=5"],
            "--strategy-n: 'reset' is not a strategy this run compares (it has paper, recompute+dapg)",
        ),
        (["--strategy-n", "paper=5,paper=6"], "--strategy-n names 'paper' twice, got 'paper=5,paper=6'"),
    ):
        assert main(["bench", "convergence", *bad]) == 2
        assert capsys.readouterr().err.strip() == f"winjax: error: {message}"


def test_cli_set_changes_the_presets_env_learner_and_hparams(capsys):
    from winjax.cli import build_parser, main

    args = build_parser().parse_args(
        ["bench", "convergence", "--preset", "paper-task-fidelity", "--backend", "c"]
        + ["--set", "env.action_scale=4", "--set", "hp.policy_lr=1e-3", "--set", "ppo.target_kl=0.02"]
    )
    p = cli.resolve(args)
    base = experiments.preset("paper-task-fidelity")
    assert p.env.action_scale == 4.0 and p.env.backend == "c" and p.env.max_steps == base.env.max_steps
    assert float(p.hp.policy_lr) == pytest.approx(1e-3) and float(p.hp.gamma) == float(base.hp.gamma)
    assert p.ppo.target_kl == 0.02 and p.ppo.num_envs == base.ppo.num_envs
    alone = cli.resolve(
        build_parser().parse_args(["bench", "convergence", "--preset", "paper-task", "--demos", "none"])
    )
    assert alone.demos == () and [s.name for s in alone.settings()] == ["M1"]
    # A setting no variant of the chosen strategies sets goes through.
    kept = ["--strategies", "recompute+dapg+reset@paced-all-slow", "--set", "hp.gamma=0.997"]
    both = cli.resolve(
        build_parser().parse_args(["bench", "convergence", "--preset", "paper-task-strategies", *kept])
    )
    assert float(both.hp.gamma) == pytest.approx(0.997)
    for bad, message in (
        (["--set", "env.action_scale=-1"], "EnvConfig.action_scale must be a finite number > 0, got -1.0"),
        (["--set", "env.nope=1"], "unknown setting env.nope"),
        (["--set", "run.eval_every=3"], "--set run.eval_every=3: a benchmark's run settings are its"),
    ):
        assert main(["bench", "convergence", "--preset", "paper-task-fidelity", *bad]) == 2
        assert capsys.readouterr().err.strip().startswith(f"winjax: error: {message}")
    # A variant's own setting would win over --set for its agents: refused, naming both.
    strategies = ["--strategies", "paper,recompute+dapg+reset@paced-all-slow"]
    for bad, message in (
        (
            ["--set", "hp.reset_pace=0.3"],
            "--set hp.reset_pace=0.3: the variant of recompute+dapg+reset@paced",
        ),
        (
            ["--set", "hp.policy_lr=1e-4"],
            "--set hp.policy_lr=1e-4: the variant of recompute+dapg+reset@paced",
        ),
    ):
        assert main(["bench", "convergence", "--preset", "paper-task-strategies", *strategies, *bad]) == 2
        assert capsys.readouterr().err.strip().startswith(f"winjax: error: {message}")


def test_solo_only_writes_the_single_agent_timing_with_provenance(tmp_path, monkeypatch):
    timing = {"setting": "M1", "compile_s": 1.0, "warp_build_s": 0.0, "env_steps_per_s": 5.0}
    timing["time_to_success"] = {"reached": False}
    monkeypatch.setattr(running, "run_solo", lambda p, seed, progress, log: dict(timing, seed=seed))
    lines = []
    experiments.run_solo_only(experiments.preset("shaped-cpu-quick"), str(tmp_path), seed=7, log=lines.append)
    with open(tmp_path / "convergence_shaped-cpu-quick_solo.json") as f:
        saved = json.load(f)
    assert saved["solo"]["seed"] == 7 and saved["base_seed"] == 7
    for key in ("device", "versions", "date", "criteria", "env"):
        assert saved[key]
    provenance.check(saved)
    assert lines == [
        "solo agent (M1): compile 1.0s, kernel build 0.0s, 5 env steps/s; success after {'reached': False}"
    ]


def test_solo_only_with_brax_compares_the_two(tmp_path, monkeypatch):
    timing = {"setting": "M1", "compile_s": 1.0, "warp_build_s": 0.0, "env_steps_per_s": 5.0}
    timing["time_to_success"] = {"reached": True, "wall_s_with_compile": 4.0}
    monkeypatch.setattr(running, "run_solo", lambda p, seed, progress, log: timing)
    seen = {}

    def fake_brax(p, env, log):
        seen["envs"] = env.config
        return {"time_to_success": {"wall_s_with_compile": 10.0}, "env_steps_per_s": 2.0}

    monkeypatch.setattr(running, "run_brax", fake_brax)
    lines = []
    p = experiments.preset("shaped-cpu-quick")
    experiments.run_solo_only(p, str(tmp_path), seed=0, log=lines.append, brax=True)
    with open(tmp_path / "convergence_shaped-cpu-quick_solo_brax.json") as f:
        saved = json.load(f)
    assert saved["peer_ratios"]["brax"]["ratio"] == pytest.approx(2.5)
    assert lines[-1] == "winjax (lone agent, 4.0s incl. compile) 2.5x sooner than brax (10.0s)"
    assert seen["envs"].backend == p.env.backend


def test_report_of_a_saved_file_whole_or_partial(quick, tmp_path):
    _, _, out, lines = quick
    whole = os.path.join(out, "convergence_shaped-cpu-quick.json")
    assert experiments.report_file(whole) == lines[-1]
    with open(whole) as f:
        saved = json.load(f)
    cut = {k: v for k, v in saved.items() if k not in ("winjax", "curves")}
    with open(tmp_path / "cut.json", "w") as f:
        json.dump(dict(cut, settings_done=["M1"]), f)
    text = experiments.report_file(str(tmp_path / "cut.json"))
    assert "partial results: settings done 1" in text and "M2 d0 N2 recompute+dapg" in text
    with open(tmp_path / "empty.json", "w") as f:
        json.dump({"preset": "shaped-cpu-quick"}, f)
    with pytest.raises(ValueError, match="empty.json: no 'device' field"):
        experiments.report_file(str(tmp_path / "empty.json"))


def test_peer_ratio_on_synthetic_results():
    agent = {"setting": "M1", "seed": 3, "times": {"success": {"reached": True, "wall_s_with_compile": 20.0}}}
    r = {"base_seed": 3, "agents": [agent], "brax": {"time_to_success": {"wall_s_with_compile": 50.0}}}
    got = peer_ratio(r, "brax")
    assert got["ratio"] == pytest.approx(2.5) and not got["lower_bound"] and "M1 seed 3" in got["text"]
    # The lone agent's time wins over the group's M1 agent where it reached the threshold.
    r["solo"] = {"time_to_success": {"reached": True, "wall_s_with_compile": 10.0}}
    assert peer_ratio(r, "brax")["ratio"] == pytest.approx(5.0)
    # A peer censored at its budget gives a lower bound; PyBullet's time is its training time.
    r["pybullet"] = {"time_to_success": None, "wall_s": 900.0}
    got = peer_ratio(r, "pybullet")
    assert got["ratio"] == pytest.approx(90.0) and got["lower_bound"] and "at least" in got["text"]
    assert peer_ratio({**r, "brax": {"skipped": "no brax"}}, "brax") is None
    never = {"setting": "M1", "seed": 3, "times": {"success": {"reached": False}}}
    assert peer_ratio({"base_seed": 3, "agents": [never], "brax": r["brax"]}, "brax") is None


@pytest.fixture(scope="module")
def paper_task(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_task")
    p = experiments.preset("paper-task-cpu")
    results = experiments.run_experiment(
        p, str(out), seed=0, progress=False, peers=False, log=lambda line: None
    )
    return p, results, out


def test_paper_task_cpu_runs_the_papers_task_with_both_strategies_in_one_program(paper_task):
    p, r, out = paper_task
    assert p.env.observation == "paper" and p.env.shaping_window_to_target == 0.0
    names = {a["setting"] for a in r["agents"]}
    assert names == {"M1", "M2 d0 N2", "M2 d1 N2", "M2 d0 N4 reset", "M2 d1 N4 reset"}
    assert len(r["agents"]) == 10 and len(r["winjax"]["groups"]) == 1
    assert r["winjax"]["groups"][0]["strategy"] == "paper+reset"
    # The curriculum is compared with the paper's strategy at the paper's N, and with M1.
    strat = r["analysis"]["strategies"]["success"]
    assert "vs_paper" in strat["reset N4"] and "vs_M1" in strat["paper N2"]
    assert set(r["analysis"]["seed0"]["success"]["verdicts"]) == names - {"M1"}


def test_paper_task_cpu_records_the_curriculum(paper_task):
    p, r, out = paper_task
    cur = r["curriculum"]
    assert set(cur) == {"M2 d0 N4 reset", "M2 d1 N4 reset"}
    for d in cur.values():
        assert d["update"] == list(range(p.budget_updates)) and d["demo_steps"] > 5000
        assert all(0.0 <= q <= 1.0 for q in d["frontier_q50"])
        assert d["probability"][0] == pytest.approx(0.9)  # reset_fraction while moving back
        # Each seed's end: its frontier as a fraction of the demo, its phase, p and the starts' width.
        ends = d["end_by_seed"]
        assert sorted(ends) == ["0", "1"]
        assert all(
            0.0 <= e["frontier"] <= 1.0 and e["forward"] >= -1 and e["width"] == 0.0 for e in ends.values()
        )
        # Of two seeds the median is their mean.
        mean = np.mean([e["frontier"] for e in ends.values()])
        assert mean == pytest.approx(d["frontier_q50"][-1], abs=1e-3)
        shares = [x for x in d["collided"] + d["timed_out"] if x is not None]
        assert shares and all(0.0 <= x <= 1.0 for x in shares)
    assert os.path.getsize(os.path.join(out, "convergence_paper-task-cpu_curriculum.png")) > 10_000
    text = report(p, r)
    assert "reverse-then-forward curriculum" in text and "M2 d1 N4 reset" in text
    assert "seeds at the end:" in text and "of 2 in the forward phase" in text


def test_curves_end_where_a_clock_stopped_group_stopped():
    """A group stopped by the clock has no points past its last eval (no plateau drawn over updates
    that never ran); one stopped at the threshold carries its last eval to the budget."""
    from types import SimpleNamespace

    from winjax.experiments import curves

    p = SimpleNamespace(
        budget_updates=100,
        criteria=SimpleNamespace(eval_every=10),
        ppo=SimpleNamespace(env_steps_per_update=5),
    )
    a, b = SimpleNamespace(name="M1"), SimpleNamespace(name="M2")

    def group(agents, updates, stop):
        y = np.arange(1, len(updates) + 1, dtype=float)[None].repeat(len(agents), 0)
        return {
            "agents": agents,
            "stop_reason": stop,
            "curves": {"update": np.asarray(updates), "success_rate": y / 10, "task_return": y},
        }

    w = {"settings": [a, b], "agents": [(a, 0), (b, 0)], "groups": [group([0], [10, 20, 30, 40], "budget")]}
    w["groups"].append(group([1], [10, 20], "threshold"))
    c = curves.setting_curves(w, p)
    assert c["updates"] == [10, 20, 30, 40] and c["env_steps"] == [50, 100, 150, 200]
    assert c["settings"]["M1"]["task_return"]["mean"] == [1.0, 2.0, 3.0, 4.0]
    assert c["settings"]["M2"]["task_return"]["mean"] == [1.0, 2.0, 2.0, 2.0]  # carried forward
    # Every group at the threshold: the curves run to the budget.
    w["groups"][0]["stop_reason"] = "threshold"
    c = curves.setting_curves(w, p)
    assert c["updates"][-1] == 100 and c["settings"]["M1"]["task_return"]["mean"][-1] == 4.0


def test_long_runs_keep_every_kth_update_of_their_diagnostics_and_the_report_reads_them_by_update():
    """A record keeps at most `curves.MAX_POINTS` entries of a per-update series, the first and the
    last among them, every series cut alike; the report's last 20 updates are 20 updates, not entries."""
    from winjax.experiments import curves
    from winjax.experiments.report import curriculum_lines

    n = 3 * curves.MAX_POINTS + 7
    d = {
        "update": list(range(n)),
        "frontier_q50": [1.0] * n,
        "forward_share": [1.0] * n,
        # Every episode of the last 20 updates collided; none before.
        "collided": [0.0] * (n - 20) + [1.0] * 20,
        "timed_out": [1.0] * (n - 20) + [0.0] * 20,
        "demo_steps": 300,
    }
    thin = curves._thinned(d)
    assert len(thin["update"]) <= curves.MAX_POINTS + 1
    assert thin["update"][0] == 0 and thin["update"][-1] == n - 1 and thin["demo_steps"] == 300
    assert all(len(v) == len(thin["update"]) for k, v in thin.items() if k != "demo_steps")
    assert [thin["collided"][i] for i in range(len(thin["update"]))] == [
        1.0 if u >= n - 20 else 0.0 for u in thin["update"]
    ]
    assert curves._thinned({"update": [0, 1], "x": [2, 3]}) == {"update": [0, 1], "x": [2, 3]}
    (line,) = curriculum_lines({"s": thin})
    assert "100% collided, 0% timed out" in line
