"""``winjax view``: a `Playback` in the browser, with a timeline to scrub, play/pause and a speed.

The timeline's marks and the page's text show the pickup, installation and collision steps and the
rewards (the step's and the return so far). Keys (viser's command palette, Ctrl/Cmd+K): Space plays
or pauses, the left and right arrows step back and on, Home and End jump to the ends.
"""

from __future__ import annotations

import threading

import numpy as np

from winjax.web.playback import Playback
from winjax.web.scene import SceneNodes, set_view
from winjax.web.server import open_server, page_url, serve_until

SPEEDS = ("0.25x", "1x", "4x", "16x", "64x")
TICK_HZ = 30.0  # frames shown per second while playing
STEP_LABEL = "Step"
SPEED_LABEL = "Speed"


def _marker_body(m, mocap: int) -> int:
    return int(np.flatnonzero(np.asarray(m.body_mocapid) == mocap)[0])


class ViewerPage:
    """The viewer's GUI on ``server``, playing ``playback`` on ``scene``."""

    def __init__(self, server, scene, playback: Playback):
        self.server, self.playback = server, playback
        self.nodes = SceneNodes(server, scene.mj_model)
        if not playback.marker:
            self.nodes.frames[_marker_body(scene.mj_model, scene.ids.marker_mocap)].visible = False
        set_view(server)
        self._lock = threading.Lock()
        self.index, self.playing = 0, False
        self._position = 0.0  # fractional state index while playing
        p, gui = playback, server.gui
        gui.add_markdown(f"**{p.title}**\n\n{p.steps} steps ({p.steps * p.dt:.1f} s)")
        self.info = gui.add_markdown("")
        marks = tuple((k, name) for k, name in p.events) or None
        self.slider = gui.add_slider(STEP_LABEL, min=0, max=p.steps, step=1, initial_value=0, marks=marks)
        self.play = gui.add_button("Play", hint="play or pause (key: space)")
        self.speed = gui.add_dropdown(SPEED_LABEL, SPEEDS, initial_value="1x")
        gui.add_markdown(_events_text(p))
        self.slider.on_update(self._scrubbed)
        self.play.on_click(lambda _: self.toggle())
        keys = (
            ("Play or pause", "space", self.toggle),
            ("Step back", "arrowleft", lambda: self.seek(self.index - 1)),
            ("Step on", "arrowright", lambda: self.seek(self.index + 1)),
            ("To the start", "home", lambda: self.seek(0)),
            ("To the end", "end", lambda: self.seek(p.steps)),
        )
        for label, key, action in keys:
            gui.add_command(label, hotkey=key).on_trigger(lambda _, f=action: f())
        self._closed = threading.Event()
        self.seek(0)
        self._thread = threading.Thread(target=self._player, name="winjax-web-viewer", daemon=True)
        self._thread.start()

    def seek(self, index: int) -> None:
        """Shows state ``index`` (clipped to the episode)."""
        with self._lock:
            self._position = float(np.clip(index, 0, self.playback.steps))
            self._show(int(self._position))

    def _show(self, i: int) -> None:
        p = self.playback
        self.index = i
        self.nodes.show(p.qpos[i], p.mocap_pos[i], p.mocap_quat[i])
        self.slider.value = i
        self.info.content = _state_text(p, i)

    def toggle(self) -> None:
        with self._lock:
            if not self.playing and self.index >= self.playback.steps:
                self._position = 0.0  # from the start again
            self.playing = not self.playing
            self.play.label = "Pause" if self.playing else "Play"

    def close(self) -> None:
        self._closed.set()
        self._thread.join()

    def _scrubbed(self, event) -> None:
        if event.client is not None:  # a person moved the slider (not our own `seek`)
            self.seek(int(self.slider.value))

    def _player(self) -> None:
        period = 1.0 / TICK_HZ
        while not self._closed.wait(period):
            with self._lock:
                if not self.playing:
                    continue
                steps = self.playback.steps
                speed = float(self.speed.value.rstrip("x"))
                self._position = min(self._position + speed * period / self.playback.dt, steps)
                self._show(int(self._position))
                if self._position >= steps:
                    self.playing = False
                    self.play.label = "Play"


def _state_text(p: Playback, i: int) -> str:
    reward = f"{p.rewards[i - 1]:+.4f}" if i > 0 else "-"
    passed = [f"{name} at {k}" for k, name in p.events if k <= i]
    end = " · **end**" if i == p.steps else ""
    return f"step {i} / {p.steps} · {i * p.dt:.2f} s · reward {reward} · return {p.returns[i]:+.3f}{end}" + (
        f"\n\n{', '.join(passed)}" if passed else ""
    )


def _events_text(p: Playback) -> str:
    if not p.events:
        return "No pickup, installation or collision in this episode."
    rows = [f"- {name} at step {k} ({k * p.dt:.1f} s), reward {p.rewards[k - 1]:+g}" for k, name in p.events]
    return "Events (marked on the timeline):\n\n" + "\n".join(rows)


def serve_viewer(scene, playback: Playback, host: str = "127.0.0.1", port: int = 8080, until=None) -> None:
    """Serves the viewer page until Ctrl-C (or until ``until()`` is true)."""
    server = open_server(host, port, "winjax viewer")
    page = ViewerPage(server, scene, playback)
    print(f"viewer page: {page_url(host, port)} (Ctrl-C ends)", flush=True)
    try:
        serve_until(until)
    finally:
        page.close()
        server.stop()
