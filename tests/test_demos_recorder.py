"""The recorder (headless), the scripted expert and the validator on a short demonstration.

One short demo (about 550 control steps: a quick, skilled expert; conftest.py's ``short_demo``) is
recorded once per pytest run on the C backend; the headless recorder fed its marker trajectory must
reproduce it exactly, and the validator must accept it and reject tampered copies.
"""

import dataclasses

import numpy as np
import pytest

from winjax.demos import convert
from winjax.demos.expert import ScriptedExpert
from winjax.demos.io import load_demos, save_demos
from winjax.demos.recorder import (
    demos_from_recordings,
    load_marker_trajectory,
    marker_source_from_array,
    record_headless,
)
from winjax.demos.schema import DemoError, Demos
from winjax.demos.validate import format_report, validate
from winjax.env import EnvConfig, make_env


def test_scripted_expert_picks_up_and_installs(short_demo):
    demos, expert = short_demo
    ep = demos.episode(0)
    t = demos.lengths[0]
    _, pick, inst = ep["key_states"].tolist()
    assert 300 < t < 1000 and 0 < ep["bind_steps"] < pick < inst == t
    assert ep["rewards"][pick - 1] == 1.0 and ep["rewards"][-1] == 2.0
    assert np.sum(ep["rewards"] > 0) == 2 and ep["terminations"][-1] and not ep["truncations"].any()
    # Before binding the arm does not move; after it, the marker drives it.
    assert np.all(ep["actions"][: ep["bind_steps"]] == 0) and np.abs(ep["actions"]).max() > 0.1
    assert [ph for _, ph in expert.log][:7] == [
        "reach",
        "approach",
        "descend",
        "lift",
        "carry",
        "align",
        "insert",
    ]


def test_headless_recorder_from_a_marker_file_reproduces_the_demo(short_demo, demo_env, tmp_path):
    demos, _ = short_demo
    path = save_demos(str(tmp_path / "short.npz"), demos)
    marker = load_marker_trajectory(path)
    np.save(tmp_path / "marker.npy", marker)
    rec = record_headless(
        demo_env, marker_source_from_array(load_marker_trajectory(str(tmp_path / "marker.npy"))), 0
    )
    assert rec.ok and rec.steps == demos.lengths[0]
    again = demos_from_recordings(demo_env, [rec], "headless")
    for name in ("obs", "actions", "ctrl", "qvel", "rewards", "key_states", "final_qpos"):
        np.testing.assert_array_equal(again.arrays[name], demos.arrays[name], err_msg=name)
    reports = validate(demo_env, load_demos(path, scene=demo_env))
    assert all(r.usable for r in reports), format_report(reports)
    r = reports[0]
    assert r.replay_error == 0.0 and r.events_match and r.installed and not r.collided
    assert 0 < r.efficiency <= 1 and 0 < r.score <= 100


def test_validator_rejects_tampered_and_failing_demos(short_demo, demo_env):
    demos, _ = short_demo
    a = demos.arrays
    # 1. One action changed in the middle: the replay leaves the logged states.
    actions = a["actions"].copy()
    actions[200:260] = np.clip(actions[200:260] + 0.8, -1, 1)
    bad = Demos.create(dict(a, actions=actions), demos.metadata)
    # 2. A logged state off by 1 cm.
    obs = a["obs"].copy()
    obs[300, 8] += 0.01
    off = Demos.create(dict(a, obs=obs), demos.metadata)
    # (One episode each: the same batch shape as the test above, so no new compile.)
    reports = validate(demo_env, bad) + validate(demo_env, off)
    assert not reports[0].usable and reports[0].replay_error > 1e-3
    assert not reports[1].usable and 0.009 < reports[1].replay_error < 0.011
    assert "replay differs" in reports[1].problems[0]


def test_validator_refuses_another_scene(short_demo):
    from winjax.scene import SceneConfig

    other = make_env(EnvConfig(backend="c", nthread=1, scene=SceneConfig(window_mass=7.5)))
    with pytest.raises(DemoError, match="scene_hash"):
        validate(other, short_demo[0])


def test_csv_log_import_finds_the_events(short_demo, demo_env, tmp_path):
    demos, _ = short_demo
    path = convert.export_csv(demos, str(tmp_path / "log.csv"))
    back = convert.import_csv(path, demo_env)
    _, pick, inst = demos.episode(0)["key_states"].tolist()
    _, pick2, inst2 = back.episode(0)["key_states"].tolist()
    # The env tests the pickup inside its last substep; the log only has the states after it.
    assert abs(pick2 - pick) <= 2 and abs(inst2 - inst) <= 2
    n = min(inst, inst2)
    np.testing.assert_array_equal(back.states(0)[:n], demos.states(0)[:n])
    assert back.metadata["replayable"] is False and back.metadata["source"] == "csv"
    reports = validate(demo_env, back)  # checks without replay: events from the log
    assert reports[0].installed and np.isnan(reports[0].replay_error)


def test_marker_sources_check_their_input():
    with pytest.raises(ValueError, match=r"\(T, 7\)"):
        marker_source_from_array(np.zeros((5, 6)))
    with pytest.raises(ValueError, match="finite"):
        marker_source_from_array(np.full((5, 7), np.nan))
    src = marker_source_from_array(np.arange(14.0).reshape(2, 7))
    assert src(5, None)[0].tolist() == [7.0, 8.0, 9.0]  # holds the last pose


def test_expert_is_deterministic_and_styles_differ(demo_env):
    a, b = ScriptedExpert(demo_env.scene, 3), ScriptedExpert(demo_env.scene, 3)
    assert dataclasses.asdict(a.style) == dataclasses.asdict(b.style)
    styles = {round(ScriptedExpert(demo_env.scene, s).style.skill, 3) for s in range(6)}
    assert len(styles) == 6
