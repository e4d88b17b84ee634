"""The recorder-latency benchmark's result, from a short run without a browser (the browser scenarios
are the benchmark's; the browser test drives the same page)."""

import pytest

pytest.importorskip("viser", reason="the web recorder needs the 'web' extra")

from winjax.bench import provenance, recorder_latency  # noqa: E402


def test_a_short_run_without_a_browser_times_every_step(tmp_path):
    r = recorder_latency.latency(0.5, ("alone",))
    provenance.check(r)
    (row,) = r["rows"]
    assert row["scenario"] == "alone" and not row["browser"] and row["steps"] == 30
    assert 0 < row["p50_ms"] <= row["p90_ms"] <= row["p99_ms"] <= row["max_ms"]
    assert 0 <= row["missed"] <= row["steps"] and r["config"]["control_hz"] == pytest.approx(60.0)
    path = provenance.write_result(str(tmp_path / "latency.json"), r)
    assert "alone: p50" in recorder_latency.report(r) and path.endswith("latency.json")
