"""The recorder and viewer pages on a real viser server, without a browser: the scene nodes, the target's
fields and gizmo, the viewer's playback of a demonstration and of a rollout, and the clear errors (a
port already taken, a checkpoint that is missing or of another env)."""

import os
import socket
import time
import types

import mujoco
import numpy as np
import pytest

pytest.importorskip("viser", reason="the web pages need the 'web' extra")

from winjax.demos.bundled import BUNDLED_DIR  # noqa: E402
from winjax.demos.io import load_demos  # noqa: E402
from winjax.web import server as web_server  # noqa: E402
from winjax.web.playback import checkpoint_playback, playback_from_demo, playback_from_rollout  # noqa: E402
from winjax.web.recorder import RecorderPage, angles_to_quat, quat_to_angles  # noqa: E402
from winjax.web.scene import SceneNodes, visible_geoms  # noqa: E402
from winjax.web.viewer import ViewerPage  # noqa: E402


@pytest.fixture(scope="module")
def server():
    s = web_server.open_server("127.0.0.1", web_server.free_port(), "test")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def demo():
    return load_demos(os.path.join(BUNDLED_DIR, "demo_00.npz"))


def test_a_port_already_taken_is_one_line(capsys):
    from winjax.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ValueError, match=f"port {port} on 127.0.0.1 is already in use"):
            web_server.open_server("127.0.0.1", port, "test")
        path = os.path.join(BUNDLED_DIR, "demo_00.npz")
        assert main(["view", "--demo", path, "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already in use: pass another --port" in err


def test_only_loopback_is_served_without_a_warning():
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        assert web_server.is_loopback(host) and web_server.host_warning(host, 8080) is None
    for host in ("0.0.0.0", "192.168.1.20", "example.org"):
        assert "no authentication" in web_server.host_warning(host, 8080)


def test_the_scene_has_every_visible_geom_and_moves_only_what_moved(server, demo_env):
    m = demo_env.scene.mj_model
    nodes = SceneNodes(server, m, root="/scene_test")
    assert {int(m.geom_bodyid[i]) for i in visible_geoms(m)} == set(nodes.frames)
    assert all(m.geom_group[i] < 3 for i in visible_geoms(m)) and len(visible_geoms(m)) >= 30
    qpos = np.array(m.key_qpos[0])
    sent = dict(nodes._sent)
    qpos[6] += 0.3  # the last arm joint: the bodies beyond it move, the rest stay
    nodes.show(qpos)
    moved = {b for b in nodes.frames if not np.array_equal(nodes._sent[b], sent[b])}
    link7, tool = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("link7", "tool"))
    assert moved == {link7, tool}
    np.testing.assert_allclose(nodes.frames[tool].position, nodes._d.xpos[tool], atol=1e-6)


def test_angles_round_trip_and_the_target_fields_follow_the_gizmo(server, demo_env, tmp_path):
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(20, 4)):
        q = q / np.linalg.norm(q) * np.sign(q[0])
        np.testing.assert_allclose(angles_to_quat(quat_to_angles(q)), q, atol=1e-12)
    page = RecorderPage(server, demo_env, str(tmp_path))
    pos, quat = page.recorder.target
    np.testing.assert_allclose(page.position.value, pos, atol=1e-4)
    page.gizmo.position = tuple(pos + [0.05, 0.0, 0.0])
    page._dragged(None)  # what a drag in the page calls
    np.testing.assert_allclose(page.recorder.target[0], pos + [0.05, 0.0, 0.0])
    np.testing.assert_allclose(page.position.value[0], pos[0] + 0.05, atol=1e-4)
    page.rotation.value = (90.0, 0.0, 180.0)  # our own assignment: ignored until the page sends it
    page._typed(types.SimpleNamespace(client=object()))
    np.testing.assert_allclose(page.recorder.target[1], angles_to_quat([90.0, 0.0, 180.0]))
    np.testing.assert_allclose(page.gizmo.wxyz, angles_to_quat([90.0, 0.0, 180.0]))
    assert page.buttons["Start"].disabled is False and page.buttons["Save"].disabled is True
    page.close()


def test_the_viewer_plays_a_demonstration_to_its_end(server, demo, demo_env):
    p = playback_from_demo(demo_env.scene, demo, 0, "demo_00")
    ep, states = demo.episode(0), demo.states(0)
    _, pick, inst = ep["key_states"].tolist()
    assert p.steps == len(ep["actions"]) == inst and p.events == ((pick, "pickup"), (inst, "installation"))
    np.testing.assert_array_equal(p.qpos[:, :14], states[:, :14])
    assert p.returns[-1] == pytest.approx(float(np.sum(ep["rewards"], dtype=np.float64)))
    page = ViewerPage(server, demo_env.scene, p)
    try:
        page.seek(pick)
        assert f"step {pick} / {p.steps}" in page.info.content and "pickup at" in page.info.content
        page.speed.value = "64x"
        page.toggle()
        assert page.playing and page.play.label == "Pause"
        deadline = 30.0
        while page.playing and deadline > 0:
            deadline -= 0.1
            time.sleep(0.1)
        assert page.index == p.steps and "**end**" in page.info.content and page.play.label == "Play"
    finally:
        page.close()
    with pytest.raises(ValueError, match="no episode 3"):
        playback_from_demo(demo_env.scene, demo, 3)


def test_a_rollout_records_states_rewards_and_no_marker(demo_env):
    p = playback_from_rollout(demo_env, lambda obs: np.zeros(7, np.float32), seed=1, max_steps=12)
    assert p.steps == 12 and p.qpos.shape == (13, 14) and p.mocap_pos.shape == (13, 2, 3)
    assert not p.marker and p.events == () and np.all(p.rewards < 0)
    np.testing.assert_allclose(p.qpos[0], p.qpos[-1], atol=1e-2)  # a still arm stays about where it was


def test_a_checkpoint_that_is_missing_or_of_another_env_is_refused(tmp_path):
    import driver_runs as runs

    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        checkpoint_playback(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="not the window task"):
        checkpoint_playback(runs.straight().out_dir)
