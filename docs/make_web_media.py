"""Regenerates the browser pages' pictures (docs/web.md) with the project's own code and browser driver.

    python docs/make_web_media.py        # docs/recorder.png and docs/recording.gif

A headless Chromium (the system's, /usr/bin/chromium) opens the recorder page and records the scripted
expert's quick demonstration through the page's own fields, exactly as tests/test_web_browser.py does,
while Chromium's screencast keeps the frames it paints; the screenshot is the page once the validator's
verdict is shown, the frames become a small GIF through imageio. Needs the 'web-test' extra.
"""

from __future__ import annotations

import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
GIF_WIDTH = 640
GIF_FPS = 6


def record(png: str, gif: str) -> None:
    import io

    import imageio.v2 as imageio
    import numpy as np
    from PIL import Image

    from winjax.demos.bundled import bundled_env_config
    from winjax.env import make_env
    from winjax.web.browser import PageControls, Screencast, browser_page, drive_plan
    from winjax.web.plan import expert_plan
    from winjax.web.recorder import RecorderPage
    from winjax.web.server import free_port, open_server, page_url

    env = make_env(bundled_env_config())
    plan = expert_plan(env, seed=0)
    port = free_port()
    server = open_server("127.0.0.1", port, "winjax recorder")
    with tempfile.TemporaryDirectory() as tmp:
        page = RecorderPage(server, env, os.path.join(tmp, "demos"), seed=0)
        try:
            with browser_page(page_url("127.0.0.1", port)) as browser:
                c = PageControls(browser, "ready ·")
                c.dismiss_notifications(wait_s=20)  # the software-WebGL notice comes with the 3D view
                browser.wait_for_timeout(1000)
                cast = Screencast(browser, max_width=GIF_WIDTH)
                c.press("Start")
                drive_plan(c, plan, env.config.scene.control_dt)
                c.wait_for_text("Verdict:", timeout_s=120)
                c.dismiss_notifications(wait_s=0)
                browser.wait_for_timeout(1500)
                frames = cast.stop()
                browser.screenshot(path=png)
                print(f"wrote {png}: {page.recorder.verdict.summary}")
        finally:
            page.close()
            server.stop()
    # Resampled to GIF_FPS by the frames' own timestamps (Chromium sends a frame when the page changes).
    times = np.array([t for t, _ in frames]) - frames[0][0]
    picks = np.searchsorted(times, np.arange(0.0, times[-1], 1.0 / GIF_FPS), side="right") - 1
    out = []
    for i in picks:
        im = Image.open(io.BytesIO(frames[i][1])).convert("RGB")
        im = im.resize((GIF_WIDTH, round(im.height * GIF_WIDTH / im.width)), Image.LANCZOS)
        out.append(np.asarray(im.quantize(colors=128, method=Image.Quantize.MEDIANCUT).convert("RGB")))
    imageio.mimsave(gif, out, duration=1000 / GIF_FPS, loop=0)
    print(f"wrote {gif}: {len(out)} frames, {os.path.getsize(gif) / 2**20:.2f} MiB")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv:
        print(__doc__)
        return 2
    record(os.path.join(HERE, "recorder.png"), os.path.join(HERE, "recording.gif"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
