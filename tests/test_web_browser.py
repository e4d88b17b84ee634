"""The pages in a real browser (headless Chromium, the system's, through Playwright).

A demonstration is recorded through the recorder page's own controls, the target typed along the
scripted expert's plan; it must pass ``winjax demos check`` and end in installation. A screenshot must
show the scene and the arm (the pixels that change when the arm is hidden are many, and orange). A
second recording, started with its key, loses its browser mid-recording: it pauses and writes no file. The viewer page
plays a bundled demonstration to its end.
"""

import glob
import io
import json
import os
import time

import numpy as np
import pytest

pytest.importorskip("viser", reason="the web pages need the 'web' extra")
pytest.importorskip("playwright", reason="the browser test needs playwright (the 'web-test' extra)")

from winjax.web.browser import PageControls, browser_page, chromium_path, drive_plan  # noqa: E402

if chromium_path() is None:
    pytest.skip("no system Chromium at /usr/bin/chromium (apt-get install chromium)", allow_module_level=True)

from winjax.demos.bundled import BUNDLED_DIR, read_manifest  # noqa: E402
from winjax.demos.io import load_demos  # noqa: E402
from winjax.web.plan import expert_plan  # noqa: E402
from winjax.web.playback import playback_from_demo  # noqa: E402
from winjax.web.recorder import RecorderPage  # noqa: E402
from winjax.web.server import free_port, open_server, page_url  # noqa: E402
from winjax.web.viewer import SPEED_LABEL, ViewerPage  # noqa: E402

KUKA_ORANGE = np.array([242, 115, 13])


def _png(page) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(page.screenshot()))[..., :3].astype(int)


def _wait(predicate, timeout=30.0):
    end = time.perf_counter() + timeout
    while not predicate():
        assert time.perf_counter() < end, "timed out"
        time.sleep(0.05)


@pytest.fixture()
def served():
    servers = []

    def serve(label):
        port = free_port()
        servers.append(open_server("127.0.0.1", port, label))
        return servers[-1], page_url("127.0.0.1", port)

    yield serve
    for s in servers:
        s.stop()


def test_a_demonstration_recorded_in_the_browser_passes_the_check(demo_env, served, tmp_path, capsys):
    from winjax.cli import main

    plan = expert_plan(demo_env, seed=0)
    server, url = served("winjax recorder")
    web = RecorderPage(server, demo_env, str(tmp_path), seed=0)
    rec = web.recorder
    with browser_page(url) as page:
        c = PageControls(page, "ready ·")
        c.dismiss_notifications()
        c.press("Start")
        drive_plan(c, plan, demo_env.config.scene.control_dt)
        c.wait_for_text("Verdict:", timeout_s=60)
        assert "Verdict: usable" in c.text(), c.text()

        shot = _png(page)
        assert shot.std() > 20 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 500  # not blank
        arm = [f for b, f in web.nodes.frames.items() if 1 <= b <= demo_env.scene.ids.tool_body]
        for f in arm:
            f.visible = False
        page.wait_for_timeout(1500)
        without = _png(page)
        for f in arm:
            f.visible = True
        changed = np.abs(shot - without).max(axis=-1) > 40
        orange = np.linalg.norm(shot - KUKA_ORANGE, axis=-1) < 90
        assert changed.mean() > 0.003 and (changed & orange).sum() > 0.3 * changed.sum()

        c.press("Save")
        c.wait_for_text("saved ")
        page.keyboard.press("r")  # the Start key; and the browser goes away mid-recording
        _wait(lambda: rec.steps > 10)
    _wait(lambda: rec.phase == "paused")
    files = glob.glob(str(tmp_path / "*.npz"))
    assert len(files) == 1 and rec.saved == files and not glob.glob(str(tmp_path / ".*"))
    web.close()

    capsys.readouterr()
    assert main(["demos", "check", files[0], "--json", str(tmp_path / "check.json")]) == 0
    assert "1 of 1 usable" in capsys.readouterr().out
    report = json.loads((tmp_path / "check.json").read_text())[files[0]][0]
    demos = load_demos(files[0])
    ep = demos.episode(0)
    assert report["installed"] and ep["key_states"][2] == demos.lengths[0] and ep["terminations"][-1]
    assert demos.metadata["recorder"] == "web" and ep["bind_steps"] == 0


def test_the_viewer_page_plays_a_bundled_demonstration_to_its_end(demo_env, served):
    entries = read_manifest()["files"]
    shortest = min(entries, key=lambda e: e["length"])["file"]
    playback = playback_from_demo(
        demo_env.scene, load_demos(os.path.join(BUNDLED_DIR, shortest)), 0, shortest
    )
    server, url = served("winjax viewer")
    viewer = ViewerPage(server, demo_env.scene, playback)
    t = playback.steps
    try:
        with browser_page(url) as page:
            c = PageControls(page, f"step 0 / {t}")
            c.fields(SPEED_LABEL).first.click()
            page.get_by_role("option", name="64x", exact=True).click()
            c.press("Play")
            c.wait_for_text(f"step {t} / {t}", timeout_s=60)
            assert "installation at" in c.text() and viewer.index == t
    finally:
        viewer.close()
