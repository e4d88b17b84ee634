"""``winjax demos record --web``: the recorder page, a `Recorder` shown and driven in a browser.

The page shows the site (`SceneNodes`) and a transform gizmo on the tool face: drag it, or type its
position and rotation into the page's number fields, and the arm follows it while recording. The
buttons (and their keys) start, stop, discard and save; the validator's verdict and score appear
when a recording stops. Keys, through viser's command palette (Ctrl/Cmd+K lists them; they are
ignored while a number field has the focus):

    R          start (or resume) recording
    Space      stop
    Backspace  discard
    S          save (a usable demonstration only)
"""

from __future__ import annotations

import dataclasses
import threading
import warnings

import jax
import numpy as np
from scipy.spatial.transform import Rotation

from winjax.web.recording import Recorder
from winjax.web.scene import SceneNodes, set_view
from winjax.web.server import open_server, page_url, serve_until

BUTTONS = (  # label, key (viser's hotkey name), what it does
    ("Start", "R", "start or resume recording"),
    ("Stop", "space", "stop recording (the validator then judges it)"),
    ("Discard", "backspace", "drop this recording"),
    ("Save", "S", "save the stopped recording if it is usable"),
)
POSITION_LABEL = "Position (m)"
ROTATION_LABEL = "Rotation z, x, y (deg)"
# Turns about the world's z, then x, then y axis. The task's turns are about z (yaw) and y (tilting
# the panel upright), so the middle (x) angle stays small, far from the Euler sequence's lock at ±90°
# (where roll-pitch-yaw would lock once the panel is upright), and each field changes smoothly.
EULER = "zxy"
KEEP_LABEL = "Pause if the browser disconnects (else discard)"
GIZMO_SCALE = 0.2
# The scene is sent at half the control rate, by a thread of its own: sending it (viser's message
# buffer, its lock and its event loop) then never holds up a physics step.
DISPLAY_HZ = 30.0


def quat_to_angles(quat) -> np.ndarray:
    """The page's rotation angles [deg] (`EULER`, about fixed axes) of a wxyz quaternion."""
    w, x, y, z = np.asarray(quat, float)
    with warnings.catch_warnings():  # at the lock two angles share one turn: any split is right
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_quat([x, y, z, w]).as_euler(EULER, degrees=True)


def angles_to_quat(angles) -> np.ndarray:
    """The wxyz quaternion (w >= 0) of the page's rotation angles [deg]."""
    x, y, z, w = Rotation.from_euler(EULER, np.asarray(angles, float), degrees=True).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def _marker_body(m, mocap: int) -> int:
    return int(np.flatnonzero(np.asarray(m.body_mocapid) == mocap)[0])


class RecorderPage:
    """The recorder's GUI on ``server`` around a `Recorder` (keyword arguments go to it)."""

    def __init__(self, server, env, out_dir: str, display_hz: float = DISPLAY_HZ, **recorder_kwargs):
        self.server = server
        m = env.scene.mj_model
        self.nodes = SceneNodes(server, m)
        # The gizmo is the marker: its sphere would only sit in the gizmo's centre.
        self.nodes.frames[_marker_body(m, env.scene.ids.marker_mocap)].visible = False
        set_view(server)
        self._phase_shown = None
        self._latest = None  # the newest state to show (the loop thread puts it, the display thread takes it)
        self._new_state = threading.Event()
        self._closed = threading.Event()
        self._display_period = 1.0 / display_hz
        self._guard = threading.Lock()  # one target update at a time (gizmo or fields)
        gui = server.gui
        self.status = gui.add_markdown("starting")
        with gui.add_folder("Target (the tool face)"):
            self.position = gui.add_vector3(POSITION_LABEL, (0.0, 0.0, 0.0), step=0.001)
            self.rotation = gui.add_vector3(ROTATION_LABEL, (0.0, 0.0, 0.0), step=0.1)
        self.buttons = {}
        for label, key, what in BUTTONS:
            self.buttons[label] = gui.add_button(label, hint=f"{what} (key: {key})", disabled=True)
        self.keep = gui.add_checkbox(KEEP_LABEL, recorder_kwargs.get("keep_on_disconnect", True))
        self.verdict = gui.add_markdown("")
        gui.add_markdown(
            "Keys: " + ", ".join(f"**{k}** {label.lower()}" for label, k, _ in BUTTONS) + ". Drag the gizmo "
            "or type the target; the arm follows while recording. The window is picked up when the tool "
            "touches it."
        )
        self.gizmo = server.scene.add_transform_controls("/target", scale=GIZMO_SCALE, depth_test=False)
        self.recorder = Recorder(
            env,
            out_dir,
            on_frame=self._put_state,
            on_change=self._refresh,
            **recorder_kwargs,
        )
        actions = {
            "Start": self.recorder.start,
            "Stop": self.recorder.stop,
            "Discard": self.recorder.discard,
            "Save": self.recorder.save,
        }
        for label, key, what in BUTTONS:
            self.buttons[label].on_click(lambda _, f=actions[label]: f())
            gui.add_command(f"{label} recording", description=what, hotkey=key).on_trigger(
                lambda _, f=actions[label]: f()
            )
        self.position.on_update(self._typed)
        self.rotation.on_update(self._typed)
        self.gizmo.on_update(self._dragged)
        self.keep.on_update(lambda _: setattr(self.recorder, "keep_on_disconnect", bool(self.keep.value)))
        server.on_client_disconnect(lambda _: self.recorder.clients_changed(len(server.get_clients())))
        self._display_thread = threading.Thread(target=self._display, name="winjax-web-display", daemon=True)
        self._display_thread.start()
        self._refresh()

    # -- target: gizmo <-> fields <-> recorder -----------------------------------------------------

    def _put_target(self, pos, quat) -> None:
        """Shows a target the recorder set (a new start state) on the gizmo and in the fields."""
        with self._guard:
            self.gizmo.position, self.gizmo.wxyz = tuple(pos), tuple(quat)
            self.position.value = tuple(np.round(pos, 4))
            self.rotation.value = tuple(np.round(quat_to_angles(quat), 2))

    def _typed(self, event) -> None:
        if event.client is None:  # our own assignment (`_put_target`, `_dragged`)
            return
        with self._guard:
            pos, quat = np.array(self.position.value), angles_to_quat(self.rotation.value)
            self.recorder.set_target(pos, quat)
            self.gizmo.position, self.gizmo.wxyz = tuple(pos), tuple(quat)

    def _dragged(self, event) -> None:
        with self._guard:
            pos, quat = np.array(self.gizmo.position), np.array(self.gizmo.wxyz)
            self.recorder.set_target(pos, quat)
            self.position.value = tuple(np.round(pos, 4))
            self.rotation.value = tuple(np.round(quat_to_angles(quat), 2))

    # -- what the page shows -----------------------------------------------------------------------

    def _put_state(self, state) -> None:
        self._latest = state
        self._new_state.set()

    def _display(self) -> None:
        """The display thread: the newest state, at most ``display_hz`` times a second."""
        while not self._closed.is_set():
            if not self._new_state.wait(0.1):
                continue
            self._new_state.clear()
            p = jax.device_get(self._latest.physics)
            self.nodes.show(p.qpos, p.mocap_pos, p.mocap_quat)
            self._closed.wait(self._display_period)

    def close(self) -> None:
        """Discards a recording under way and stops the loop and display threads."""
        self.recorder.close()
        self._closed.set()
        self._display_thread.join()

    def _refresh(self) -> None:
        if not hasattr(self, "recorder"):  # the recorder's first start state, before the GUI is wired
            return
        s = self.recorder
        phase = s.phase
        if phase != self._phase_shown and phase == "ready":
            self._put_target(*s.target)
        self._phase_shown = phase
        dt = s.env.config.scene.control_dt
        held = "held" if s.grasped else "not held"
        self.status.content = (
            f"**{phase}** · seed {s.seed} · step {s.steps} ({s.steps * dt:.1f} s) · window {held}"
            + (f"\n\n{s.message}" if s.message else "")
        )
        v = s.verdict
        self.verdict.content = "" if v is None else f"**Verdict:** {v.summary}"
        enabled = {
            "ready": ("Start",),
            "recording": ("Stop", "Discard"),
            "paused": ("Start", "Stop", "Discard"),
            "checking": (),
            "stopped": ("Save", "Discard") if v is not None and v.usable else ("Discard",),
        }[phase]
        for label, button in self.buttons.items():
            button.disabled = label not in enabled


@dataclasses.dataclass(frozen=True)
class ServeOptions:
    """Where the page is served and the recorder's settings."""

    out_dir: str = "demos/web"
    host: str = "127.0.0.1"
    port: int = 8080
    seed: int = 0
    keep_on_disconnect: bool = True


def serve_recorder(env, options: ServeOptions, teleop=None, until=None) -> list[str]:
    """Serves the recorder page until Ctrl-C (or until ``until()`` is true); returns the saved paths."""
    server = open_server(options.host, options.port, "winjax recorder")
    page = RecorderPage(
        server,
        env,
        options.out_dir,
        seed=options.seed,
        teleop=teleop,
        keep_on_disconnect=options.keep_on_disconnect,
    )
    print(f"recorder page: {page_url(options.host, options.port)} (Ctrl-C ends)", flush=True)
    try:
        serve_until(until)
    finally:
        unsaved = page.recorder.phase == "stopped" and page.recorder.verdict.usable
        page.close()
        server.stop()
    if unsaved:
        print("winjax: warning: the last usable recording was not saved", flush=True)
    return list(page.recorder.saved)
