"""The pages in a real browser: headless Chromium through Playwright, driven by the pages' own controls.

For the browser test, the latency benchmark and the documentation's pictures. It uses the system's
Chromium (Debian's ``chromium`` package, ``/usr/bin/chromium``); Playwright's own browser downloads
are not needed. WebGL runs in software there (SwiftShader).
"""

from __future__ import annotations

import contextlib
import os
import time

import numpy as np

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist")
VIEWPORT = {"width": 1280, "height": 800}


def chromium_path() -> str | None:
    """The system Chromium (``WINJAX_CHROMIUM`` overrides), or None where there is none."""
    path = os.environ.get("WINJAX_CHROMIUM", CHROMIUM)
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


@contextlib.contextmanager
def browser_page(url: str, viewport=VIEWPORT):
    """A headless Chromium page open at ``url``."""
    try:
        from playwright.sync_api import sync_playwright
    except ModuleNotFoundError as e:
        raise ImportError(
            f"driving a browser needs playwright (pip install playwright): no module {e.name!r}"
        ) from None
    path = chromium_path()
    if path is None:
        raise FileNotFoundError(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True, args=list(CHROMIUM_ARGS))
        try:
            context = browser.new_context(viewport=viewport)
            page = context.new_page()
            page.goto(url)
            yield page
            context.close()
        finally:
            browser.close()


class Screencast:
    """The page's frames as Chromium paints them (the DevTools screencast: JPEG, with timestamps).

    Playwright's own video recording needs an ffmpeg build that it downloads; this needs nothing.
    """

    def __init__(self, page, max_width: int = 1280, quality: int = 80):
        self.frames: list[tuple[float, bytes]] = []  # (seconds, JPEG)
        self._cdp = page.context.new_cdp_session(page)
        self._cdp.on("Page.screencastFrame", self._frame)
        self._cdp.send("Page.startScreencast", {"format": "jpeg", "quality": quality, "maxWidth": max_width})

    def _frame(self, event) -> None:
        import base64

        self.frames.append((float(event["metadata"]["timestamp"]), base64.b64decode(event["data"])))
        self._cdp.send("Page.screencastFrameAck", {"sessionId": event["sessionId"]})

    def stop(self) -> list[tuple[float, bytes]]:
        self._cdp.send("Page.stopScreencast")
        return self.frames


class PageControls:
    """A viser page's GUI, found by the labels the pages give their controls."""

    def __init__(self, page, ready_text: str, timeout_s: float = 60.0):
        self.page = page
        self.timeout_ms = timeout_s * 1e3
        self.wait_for_text(ready_text)  # the page's GUI came over the websocket

    def fields(self, label: str):
        """The number fields of the input labelled ``label`` (three for a vector)."""
        row = (
            f"xpath=//label[text()='{label}']/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input"
        )
        return self.page.locator(row)

    def type_vector(self, label: str, values, decimals: int, last=None) -> None:
        """Types ``values`` into the fields of ``label`` (only those that differ from ``last``)."""
        fields = self.fields(label)
        for i, v in enumerate(values):
            text = f"{v:.{decimals}f}"
            if last is None or f"{last[i]:.{decimals}f}" != text:
                fields.nth(i).fill(text)

    def vector(self, label: str) -> np.ndarray:
        fields = self.fields(label)
        return np.array([float(fields.nth(i).input_value()) for i in range(fields.count())])

    def press(self, label: str) -> None:
        button = self.page.get_by_role("button", name=label, exact=True)
        button.wait_for(timeout=self.timeout_ms)
        self.page.wait_for_function("b => !b.disabled", arg=button.element_handle(), timeout=self.timeout_ms)
        button.click()

    def text(self) -> str:
        return self.page.inner_text("body")

    def wait_for_text(self, text: str, timeout_s: float | None = None) -> None:
        """Waits until the page shows ``text`` (JavaScript polling, no busy Python loop)."""
        timeout = self.timeout_ms if timeout_s is None else timeout_s * 1e3
        self.page.wait_for_function(
            "t => document.body.innerText.includes(t)", arg=text, timeout=timeout, polling=100
        )

    def dismiss_notifications(self, wait_s: float = 5.0) -> None:
        """Closes viser's notices (e.g. 'Software WebGL rendering detected', shown once the 3D view is up)
        so that pictures show the scene; waits up to ``wait_s`` for the first."""
        close = ".mantine-Notification-closeButton"
        if wait_s > 0:  # (Playwright's timeout 0 is no time limit)
            with contextlib.suppress(Exception):
                self.page.wait_for_selector(close, timeout=wait_s * 1e3)
        self.page.evaluate(f"document.querySelectorAll('{close}').forEach(b => b.click())")


def drive_plan(controls: PageControls, plan, dt: float) -> None:
    """Types the plan's targets into the recorder page's fields at the plan's pace, waiting at the
    pickup until the page says the window is held (a person looks before lifting)."""
    from winjax.web.recorder import POSITION_LABEL, ROTATION_LABEL, quat_to_angles

    last_p = last_r = None
    t0 = time.perf_counter()
    for i, (pos, quat) in enumerate(zip(plan.positions, plan.quats, strict=True)):
        if i == plan.pickup:
            controls.wait_for_text("window held", timeout_s=30)
            t0 = time.perf_counter() - (plan.steps[i] - plan.steps[0]) * dt
        angles = quat_to_angles(quat)
        controls.type_vector(POSITION_LABEL, pos, 4, last_p)
        controls.type_vector(ROTATION_LABEL, angles, 2, last_r)
        last_p, last_r = pos, angles
        lag = t0 + (plan.steps[i] - plan.steps[0]) * dt - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
