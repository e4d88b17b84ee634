"""The web recorder's recordings, apart from its page: phases, the physics loop, the verdict and the save.

Phases: ``ready`` (a start state shown, the target on the tool face) -> ``recording`` (the loop thread
steps the env at its control rate, the arm following the target) -> ``stopped`` (Stop pressed, or
the episode ended: installed, collided or at its step limit) -> ``ready`` again after Save or
Discard, with the next seed after a save. A recording whose last browser disconnects is ``paused``
(Start resumes it) or discarded, as the page's option says. On stop the validator runs on the
recording and its verdict decides whether it may be saved: only a usable demonstration is written
(atomically, `winjax.demos.io.save_demos`), so nothing ``--demos`` reads can be half-written or unusable.

The target is the teleop marker, bound to the tool face from the first step (`TeleopController.
bind_at_tool`): the tool face follows the target's pose itself.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import sys
import threading
import traceback
from collections.abc import Callable

import jax
import numpy as np

from winjax.demos.io import save_demos
from winjax.demos.recorder import Recording, demos_from_recordings, record_episode
from winjax.demos.teleop import TeleopConfig, TeleopController, mat_to_quat
from winjax.demos.validate import format_report, validate
from winjax.env import core
from winjax.web.pacing import RealtimeClock

PHASES = ("ready", "recording", "paused", "checking", "stopped")


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The validator's word on a recording: usable or not, its quality score and why."""

    usable: bool
    score: float | None  # [0, 100]; None when the validator could not run (not installed)
    summary: str  # one line
    report: str = ""  # the validator's table (`format_report`)


def judge(env, recording: Recording, seed: int) -> tuple[Verdict, object | None]:
    """The verdict on ``recording`` and, for an installed one, its checked `Demos` (else None)."""
    if not recording.ok:
        why = {"stopped": "stopped before installation", "truncated": "reached the step limit"}
        text = why.get(recording.status, "the arm collided with the window")
        return Verdict(False, None, f"unusable: {text} after {recording.steps} steps"), None
    demos = demos_from_recordings(env, [recording], "human", recorder="web", seed=seed)
    report = validate(env, demos)[0]
    usable = report.usable
    summary = (
        f"{'usable' if usable else 'unusable'}: score {report.score:.1f} / 100, "
        f"{report.length} steps ({report.seconds:.1f} s)"
    )
    if not usable:
        summary += "; " + "; ".join(report.problems)
    return Verdict(usable, report.score, summary, format_report([report])), demos


def demo_filename(seed: int, now: datetime.datetime | None = None) -> str:
    now = datetime.datetime.now(datetime.UTC) if now is None else now
    return f"web_{now.strftime('%Y%m%d-%H%M%S')}_seed{seed}.npz"


class Recorder:
    """One person's recordings, one at a time. Thread-safe: the page's callbacks call it from viser's
    threads, the physics loop runs in its own.

    Args:
        env: a C-backend `winjax.env.Env` (its config's ``max_steps`` ends a recording); the
            validator replays on it too.
        out_dir: the folder saved demonstrations go to (``--demos`` reads every .npz in it).
        seed: the first recording's start state (``env.reset`` key); +1 after each save.
        teleop: controller settings.
        keep_on_disconnect: pause (True) or discard (False) a recording whose browser disconnects.
        on_frame: called with every state to show (from the loop thread, and on entering ``ready``):
            it must be quick (the page keeps the state for its own display thread).
        on_change: called when the phase, the message or the verdict changed, and a few times a second
            while recording.
    """

    def __init__(
        self,
        env,
        out_dir: str,
        seed: int = 0,
        teleop: TeleopConfig | None = None,
        keep_on_disconnect: bool = True,
        on_frame: Callable | None = None,
        on_change: Callable[[], None] | None = None,
    ):
        if env.backend != "c":
            raise ValueError(f"the web recorder steps the C MuJoCo backend, not {env.backend!r}")
        self.env = env
        self.out_dir = str(out_dir)
        self.seed = int(seed)
        self.teleop = teleop
        self.keep_on_disconnect = keep_on_disconnect
        self.on_frame = on_frame or (lambda state: None)
        self.on_change = on_change or (lambda: None)
        self.clock = RealtimeClock(env.config.scene.control_dt)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._resume = threading.Event()
        self._discard = False
        self._thread: threading.Thread | None = None
        self.saved: list[str] = []
        self.steps = 0
        self.grasped = False
        self._prepare("")
        self._warm_up()

    # -- what the page reads -----------------------------------------------------------------------

    @property
    def target(self) -> tuple[np.ndarray, np.ndarray]:
        """The target pose: position [m], wxyz quaternion."""
        with self._lock:
            return self._target[0].copy(), self._target[1].copy()

    def set_target(self, pos, quat) -> None:
        pos, quat = np.asarray(pos, np.float64), np.asarray(quat, np.float64)
        if (
            pos.shape != (3,)
            or quat.shape != (4,)
            or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat)))
        ):
            raise ValueError(f"a target is a finite position [3] and quaternion [4], got {pos} {quat}")
        n = np.linalg.norm(quat)
        if n < 1e-9:
            raise ValueError("a target quaternion must not be zero")
        with self._lock:
            self._target = (pos, quat / n)

    # -- the page's buttons ------------------------------------------------------------------------

    def start(self) -> bool:
        """Starts (or resumes a paused) recording; False if there is none to start."""
        with self._lock:
            if self.phase == "paused":
                self.phase, self.message = "recording", "resumed"
                self._resume.set()
            elif self.phase == "ready":
                self.phase, self.message = "recording", ""
                self._stop.clear()
                self._resume.set()
                self._discard = False
                self._thread = threading.Thread(target=self._run, name="winjax-web-recorder", daemon=True)
                self._thread.start()
            else:
                return False
        self.on_change()
        return True

    def stop(self) -> bool:
        with self._lock:
            if self.phase not in ("recording", "paused"):
                return False
            self._stop.set()
            self._resume.set()
        return True

    def discard(self) -> bool:
        """Drops the recording under way or the stopped one, and shows the same start state again."""
        with self._lock:
            if self.phase in ("recording", "paused"):
                self._discard = True
                self._stop.set()
                self._resume.set()
                return True
            if self.phase != "stopped":
                return False
            self._prepare("discarded")
        self.on_change()
        return True

    def save(self) -> str | None:
        """Writes the stopped recording if the validator found it usable; returns its path (or None)."""
        with self._lock:
            if self.phase != "stopped" or self.verdict is None or not self.verdict.usable:
                self.message = "nothing to save: only a usable demonstration is saved"
                self.on_change()
                return None
            path = save_demos(os.path.join(self.out_dir, demo_filename(self.seed)), self._demos)
            self.saved.append(path)
            self.seed += 1
            self._prepare(f"saved {path}")
        self.on_change()
        return path

    def clients_changed(self, connected: int) -> None:
        """The page's browsers: with none left, a recording under way pauses or is discarded."""
        with self._lock:
            if connected or self.phase != "recording":
                return
            if self.keep_on_disconnect:
                self.phase, self.message = "paused", "paused: the browser disconnected (Start resumes)"
                self._resume.clear()
            else:
                self._discard = True
                self._stop.set()
        self.on_change()

    def close(self) -> None:
        """Discards a recording under way and waits for the loop to end."""
        self.discard()
        if self._thread is not None:
            self._thread.join()

    # -- the loop ----------------------------------------------------------------------------------

    def _prepare(self, message: str) -> None:
        """The ready phase: the seed's start state, a controller bound at the tool face, the target there."""
        self.state = core.reset(self.env, jax.random.key(self.seed))
        self.controller = TeleopController(self.env.scene, self.env.consts.max_delta, self.teleop)
        self.controller.bind_at_tool(0)
        pos, rot, _ = self.controller.tool_pose(np.asarray(self.state.physics.ctrl))
        self._target = (pos, mat_to_quat(rot))
        self.phase, self.message = "ready", message
        self.recording, self.verdict, self._demos = None, None, None
        self.steps, self.grasped = 0, False
        self.on_frame(self.state)

    def _warm_up(self) -> None:
        """Compiles the env step now, so the first recorded step is not late by a compilation."""
        record_episode(self.env, lambda step, view: self.target, self.state, max_steps=1)

    def _source(self, step: int, view):
        if not self._resume.is_set():
            self._resume.wait()
            self.clock.begin()  # a pause is no missed deadline
        self.clock.step_started()
        self.grasped = view.grasped
        return self.target

    def _stepped(self, state, mpos, mquat) -> None:
        self.state = state
        self.steps += 1
        self.on_frame(state)
        if self.steps % 15 == 0:
            self.on_change()
        self.clock.step_done()

    def _run(self) -> None:
        try:
            self.clock.begin()
            rec = record_episode(
                self.env,
                self._source,
                self.state,
                seed=self.seed,
                should_stop=self._stop.is_set,
                on_step=self._stepped,
                controller=self.controller,
            )
            with self._lock:
                if self._discard:
                    self._prepare("discarded")
                    return
                self.recording = rec
                self.phase, self.message = "checking", f"{rec.status} after {rec.steps} steps: validating"
            self.on_change()
            verdict, demos = judge(self.env, rec, self.seed)
            with self._lock:
                self.verdict, self._demos = verdict, demos
                then = "Save or Discard" if verdict.usable else "Discard, then Start again"
                self.phase, self.message = "stopped", f"{rec.status} after {rec.steps} steps: {then}"
        except Exception as e:  # noqa: BLE001 (the page shows it; the server keeps serving)
            traceback.print_exc(file=sys.stderr)
            with self._lock:
                self._prepare(f"error: {type(e).__name__}: {e}")
        finally:
            self.on_change()
