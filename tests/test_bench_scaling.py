"""The scaling benchmark (`winjax.bench.scaling`): a tiny CPU run of ``benchmarks/scaling.py`` over 2
forced host devices writes its JSON rows; the efficiency, time-to-threshold and table arithmetic on
made-up rows."""

import json
import os
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "benchmarks", "scaling.py")


# A hang guard, not a time limit: the run takes about 50 s alone on a 2-core CPU and twice that while
# the other test worker compiles beside it.
@pytest.mark.timeout(420)
def test_tiny_run_on_two_host_devices_writes_rows(tmp_path):
    out = tmp_path / "scaling.json"
    env = dict(os.environ, JAX_PLATFORMS="cpu", TF_CPP_MIN_LOG_LEVEL="2")
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "device_count" not in f]
    env["XLA_FLAGS"] = " ".join([*flags, "--xla_force_host_platform_device_count=2"])
    cmd = [sys.executable, SCRIPT, "tiny", "--backend", "c", "--modes", "weak", "seeds", "--devices", "2"]
    proc = subprocess.run(
        [*cmd, "--seeds-per-device", "1", "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["benchmark"] == "scaling" and data["device_detail"]["device_count"] == 2
    assert data["versions"]["jax"] and data["date"] and data["config"]["preset"] == "tiny"
    weak, seeds = data["rows"]
    assert (weak["mode"], weak["devices"], weak["num_envs"], weak["envs_per_device"]) == ("weak", 2, 8, 4)
    assert (seeds["mode"], seeds["seeds"], seeds["seeds_per_device"], seeds["num_envs"]) == ("seeds", 2, 1, 4)
    for r in data["rows"]:
        assert r["updates"] == 4 and r["stop_reason"] == "budget"
        assert r["env_steps"] == 4 * r["num_envs"] * 4 * r["seeds"]  # updates x envs x unroll x seeds
        assert r["env_steps_per_s"] > 0 and r["compile_s"] > 0
        assert r["time_to_threshold_s"] is None  # censored: 4 updates learn nothing
    assert "steps/s" in proc.stdout and "weak" in proc.stdout


def test_efficiency_and_time_to_threshold():
    from winjax.bench import scaling as m
    from winjax.ppo.run_config import RunConfig

    timing = [{"update": u, "chunk_s": 1.0, "eval_s": 0.5} for u in (10, 20, 30, 40)]
    evals = [
        {"update": u, "success_rate": s, "episode_return": 0.0}
        for u, s in zip((10, 20, 30, 40), (0.5, 0.95, 0.99, 1.0), strict=True)
    ]
    c = m._clocks({"timing": timing, "evals": evals}, RunConfig(success_threshold=0.9, patience=2))
    assert c == {
        "threshold_update": 30,
        "time_to_threshold_s": 4.5,
        "first_reached_update": 20,
        "first_reached_s": 3.0,
    }
    row = dict(
        num_envs=64, seeds=1, compile_s=1.0, wall_s=10.0, stop_reason="threshold", final_success_rate=1.0
    )
    rows = [
        dict(row, mode="weak", devices=1, env_steps_per_s=100.0, time_to_threshold_s=8.0),
        dict(row, mode="weak", devices=4, env_steps_per_s=340.0, time_to_threshold_s=4.0, wall_s=5.0),
        dict(row, mode="seeds", devices=2, env_steps_per_s=150.0, time_to_threshold_s=None),
    ]
    m.efficiency(rows)
    assert rows[1]["efficiency"] == pytest.approx(0.85)
    assert rows[1]["time_to_threshold_ratio"] == 2.0 and rows[1]["wall_ratio"] == 2.0
    assert "efficiency" not in rows[2]  # no k = 1 row of its mode
    text = m.table(rows)
    assert "0.85" in text and "censored" in text
