"""SB3's PPO on winjax's own physics, the convergence benchmark's third peer (winjax/peers/sb3.py).

Training needs the ``peers`` extra (stable-baselines3 and torch) and is skipped without it; how the
benchmark reports the peer, or says why it was skipped, is checked either way.
"""

import sys

import pytest

from winjax import experiments
from winjax.experiments.analysis import peer_ratio
from winjax.experiments.report import report
from winjax.experiments.run import run_sb3_peer
from winjax.peers import sb3 as sb3_peer


def test_sb3_trains_on_winjax_physics_and_keeps_the_pybullet_peers_record():
    pytest.importorskip(
        "stable_baselines3", reason="the peers extra (stable-baselines3, torch) is not installed"
    )
    res = sb3_peer.train(
        sb3_peer.peer_env_config(max_steps=10),
        budget_s=2.0,
        eval_every_steps=128,
        eval_episodes=2,
        patience=1,
        n_steps_total=128,
        batch_size=64,
        n_epochs=1,
        verbose=False,
    )
    assert res["benchmark"] == "peer_sb3_winjax" and res["stop_reason"] in ("budget", "threshold")
    assert res["env_steps"] >= 128 and res["train_steps_per_s"] > 0 and len(res["evals"]) >= 2
    assert all(0.0 <= e["success_rate"] <= 1.0 and e["mean_length"] <= 10 for e in res["evals"])
    env = res["config"]["env"]
    assert env["backend"] == "c" and env["observation"] == "paper" and env["shaping_window_to_target"] == 3.0
    assert res["config"]["sb3"]["n_steps"] == 128 and res["versions"]["stable_baselines3"]


def test_the_benchmark_reports_the_third_peer_or_why_it_was_skipped(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as without the peers extra
    p = experiments.preset("shaped-cpu-peers")
    assert p.pybullet_budget_s  # the CPU report runs the SB3 peers
    skipped = run_sb3_peer(p, "sb3", log=lambda _: None)
    assert "pip install 'winjax[peers]'" in skipped["skipped"]
    results = {
        "device": "CPU",
        "date": "today",
        "analysis": {"settings": {}, "verdicts": {}, "unit": "s"},
        "winjax": {"agents": 1, "groups_run": 1, "compile_s": 1.0, "run_s": 9.0, "env_steps_per_s": 5e3},
        "base_seed": 0,
        "agents": [
            {"setting": "M1", "seed": 0, "times": {"success": {"reached": True, "wall_s_with_compile": 30.0}}}
        ],
        "pybullet": {"skipped": "no pybullet"},
        "sb3_winjax": {"env_steps_per_s": 450.0, "time_to_success": None, "wall_s": 600.0},
    }
    text = report(p, results)
    assert "pybullet: skipped: no pybullet" in text
    assert "sb3_winjax: 450 env steps/s, time to success: never" in text
    ratio = peer_ratio(results, "sb3_winjax")
    assert ratio["lower_bound"] and ratio["ratio"] == pytest.approx(20.0)
