"""The web recorder without a page or browser: phases, stop/discard/save, a browser that
disconnects mid-recording, the verdict on an installed recording, and the real-time clock."""

import os
import time

import numpy as np
import pytest

from winjax.demos.recorder import record_headless
from winjax.web.pacing import RealtimeClock
from winjax.web.plan import QUICK
from winjax.web.recording import Recorder, judge


def _wait(predicate, timeout=30.0):
    end = time.perf_counter() + timeout
    while not predicate():
        assert time.perf_counter() < end, "timed out"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def rec(demo_env, tmp_path_factory):
    return Recorder(demo_env, str(tmp_path_factory.mktemp("web")), seed=3)


def _record_a_little(s, seconds=0.2):
    assert s.phase == "ready" and s.start()
    _wait(lambda: s.steps >= round(seconds / s.env.config.scene.control_dt))


def test_the_target_starts_on_the_tool_face_and_checks_its_input(rec):
    pos, quat = rec.target
    face, rot, _ = rec.controller.tool_pose(np.asarray(rec.state.physics.ctrl))
    np.testing.assert_allclose(pos, face)
    assert rec.controller.bound and rec.controller.bind_step == 0
    with pytest.raises(ValueError, match="finite"):
        rec.set_target([0.0, np.nan, 0.0], quat)
    with pytest.raises(ValueError, match="zero"):
        rec.set_target(pos, [0.0, 0.0, 0.0, 0.0])
    rec.set_target(pos, 2.0 * quat)  # normalised
    np.testing.assert_allclose(np.linalg.norm(rec.target[1]), 1.0)


def test_a_stopped_recording_is_judged_unusable_and_not_saved(rec):
    _record_a_little(rec)
    assert not rec.start()  # already recording
    assert rec.stop()
    _wait(lambda: rec.phase == "stopped")
    v = rec.verdict
    assert not v.usable and v.score is None and "stopped before installation" in v.summary
    assert rec.recording.steps >= 12 and rec.recording.episode["truncations"][-1]
    assert rec.save() is None and "only a usable" in rec.message
    assert rec.discard() and rec.phase == "ready" and rec.seed == 3
    assert not os.listdir(rec.out_dir)


def test_a_disconnected_browser_pauses_the_recording_until_it_resumes(rec):
    rec.keep_on_disconnect = True
    _record_a_little(rec)
    rec.clients_changed(0)
    assert rec.phase == "paused"
    time.sleep(0.1)
    held = rec.steps
    time.sleep(0.2)
    assert rec.steps == held  # no physics while paused
    assert rec.start() and rec.phase == "recording"
    _wait(lambda: rec.steps > held + 5)
    assert rec.discard()
    _wait(lambda: rec.phase == "ready")
    assert rec.message == "discarded" and not os.listdir(rec.out_dir)


def test_a_disconnected_browser_discards_the_recording_if_the_page_says_so(rec):
    rec.keep_on_disconnect = False
    _record_a_little(rec)
    rec.clients_changed(1)  # another browser still there: nothing happens
    assert rec.phase == "recording"
    rec.clients_changed(0)
    _wait(lambda: rec.phase == "ready")
    assert rec.message == "discarded" and rec.recording is None
    assert not os.listdir(rec.out_dir)


def test_the_verdict_on_an_installed_recording_is_the_validators(demo_env):
    from winjax.demos.expert import ScriptedExpert
    from winjax.demos.recorder import demos_from_recordings
    from winjax.demos.validate import validate

    rec = record_headless(demo_env, ScriptedExpert(demo_env.scene, 0, style=QUICK), 0)
    verdict, demos = judge(demo_env, rec, 0)
    report = validate(demo_env, demos_from_recordings(demo_env, [rec], "human"))[0]
    assert verdict.usable and verdict.score == pytest.approx(report.score)
    assert f"{report.score:.1f} / 100" in verdict.summary and "usable" in verdict.report
    assert demos.metadata["recorder"] == "web" and demos.metadata["source"] == "human"


def test_the_clock_paces_counts_missed_deadlines_and_gives_up_a_long_lag():
    slept = []
    clock = RealtimeClock(0.01, max_lag=0.05, sleep=slept.append)
    clock.step_started()
    clock.step_done()  # quick: sleeps out the slot
    assert clock.missed == 0 and len(slept) == 1 and 0 < slept[0] <= 0.01
    clock.step_started()
    time.sleep(0.1)  # far past its slot: missed, and the clock restarts instead of rushing
    clock.step_done()
    assert clock.missed == 1 and clock._k == 0
    s = clock.summary()
    assert s["steps"] == 2 and s["missed"] == 1 and s["max_ms"] >= 100 and s["p50_ms"] <= s["p99_ms"]
    with pytest.raises(ValueError, match="positive"):
        RealtimeClock(0.0)


def test_the_pages_without_the_web_extra_are_one_line(monkeypatch, capsys):
    import builtins

    from winjax.cli import main

    real_import = builtins.__import__

    def without_viser(name, *args, **kwargs):
        if name.split(".")[0] == "viser":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_viser)
    assert main(["view", "--demo", "demos/demo_00.npz"]) == 2
    assert main(["demos", "record", "--web"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert (
        err
        == [
            "winjax: error: the web pages need the 'web' extra (pip install 'winjax[web]'): no module named 'viser'"
        ]
        * 2
    )
