"""A scripted expert that moves the teleoperation marker the way a person would.

It plans in tool-face poses, phase by phase, from what it sees (the window and target poses of the
observation, whether the window is held) and turns them into marker poses through the controller's
binding. Phases: reach the tool with the marker (binding), approach above the window, descend until
it is picked up, slide it away from the wall and lift it, carry it around the frame while turning it
upright, align it in front of the opening with a few corrections, insert it. Imperfection, all from one
seed: minimum-jerk segments of varied duration, pauses, overshoots with corrections, hesitations and a
small hand tremor; a ``skill`` in [0, 1] drawn per seed scales them, so demonstrations differ in quality.
The pace is set so that a demonstration lasts ``target_steps`` control steps, give or take the phases
that end on an event.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from winjax.demos.motion import Segment, Tremor, slerp
from winjax.demos.teleop import mat_to_quat, quat_to_mat
from winjax.scene.builder import Scene
from winjax.scene.ik import tool_pose_for_window

# Relative weights of the phases' durations (moves and pauses), before the pace is applied.
# The arm's base sphere reaches x = -0.155 at the window's height: keep the panel's near edge behind this.
BASE_CLEARANCE_X = -0.175
_PHASES = ("reach", "approach", "descend", "lift", "carry", "align", "insert")


@dataclasses.dataclass(frozen=True)
class ExpertStyle:
    """One demonstrator's habits (drawn from a seed by `ExpertStyle.draw`).

    Attributes:
        skill: 0 (hesitant, sloppy) to 1 (smooth, direct).
        target_steps: planned length of the demonstration [control steps].
        hover: height of the approach pose above the grasp point [m].
        lift: height of the window's centre after lifting [m].
        standoff: distance in front of the opening from which the window is inserted [m].
        detour: sideways offset of the carry's via point [m] (sign: side).
        tremor: amplitude of the hand tremor [m].
    """

    skill: float
    target_steps: int
    hover: float
    lift: float
    standoff: float
    detour: float
    tremor: float

    @classmethod
    def draw(cls, rng: np.random.Generator, length_range=(6600, 8300)) -> ExpertStyle:
        skill = float(rng.uniform(0.0, 1.0))
        return cls(
            skill=skill,
            target_steps=int(rng.integers(length_range[0], length_range[1] + 1)),
            hover=float(rng.uniform(0.15, 0.28)),
            lift=float(rng.uniform(0.38, 0.50)),
            standoff=float(rng.uniform(0.15, 0.25)),
            detour=float(rng.choice([-1.0, 1.0]) * rng.uniform(0.08, 0.2)),
            tremor=float((1.0 - skill) * rng.uniform(0.0015, 0.004) + 0.0005),
        )


class ScriptedExpert:
    """A marker source: ``expert(step, view) -> (marker_pos f[3], marker_quat f[4])``.

    ``view`` is the recorder's `RecorderView` (step, observation, grasped, installed, controller).
    Deterministic given ``seed``, the scene and the start state.

    Args:
        scene: the compiled scene.
        seed: draws the style and every imperfection.
        control_dt: control period [s].
        style: overrides the drawn style.
        length_range: range of ``target_steps`` when drawn.
    """

    def __init__(
        self,
        scene: Scene,
        seed: int,
        control_dt: float | None = None,
        style: ExpertStyle | None = None,
        length_range=(6600, 8300),
    ):
        self.scene = scene
        self.seed = seed
        self.dt = scene.config.control_dt if control_dt is None else control_dt
        self.rng = np.random.default_rng(seed)
        self.style = ExpertStyle.draw(self.rng, length_range) if style is None else style
        self.tremor = Tremor(self.rng, self.style.tremor, self.dt)
        # Nominal phase durations [s] (moves and pauses), scaled to the planned length.
        s = self.style.skill
        nominal = dict(reach=5, approach=12, descend=11, lift=12, carry=24, align=26, insert=10)
        jitter = {k: v * self.rng.uniform(0.75, 1.3) * (1.25 - 0.4 * s) for k, v in nominal.items()}
        scale = self.style.target_steps * self.dt / sum(jitter.values())
        self.budget = {k: v * scale for k, v in jitter.items()}  # seconds per phase
        self.queue: list[Segment] = []
        self.k = 0  # step within the head segment
        self.phase = "reach"
        self.marker = None  # last marker pose (pos, quat)
        self.tool = None  # last desired tool-face pose (pos, quat)
        self.log: list[tuple[int, str]] = []  # (step, phase) at each phase start

    # -- helpers ---------------------------------------------------------------------------------

    def _steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.dt)))

    def _move(self, pos, quat, seconds, label):
        p0, q0 = self._tail()
        self.queue.append(
            Segment(
                np.asarray(p0),
                np.asarray(q0),
                np.asarray(pos, float),
                np.asarray(quat, float),
                self._steps(seconds),
                label,
            )
        )

    def _pause(self, seconds, label):
        p, q = self._tail()
        self._move(p, q, seconds, label)

    def _tail(self):
        if self.queue:
            seg = self.queue[-1]
            return seg.pos1, seg.quat1
        return self.tool if self.phase != "reach" else self.marker

    def _move_with_overshoot(self, pos, quat, seconds, label, size):
        """A move that overshoots the goal by ``size`` metres along the motion, then corrects."""
        p0, _ = self._tail()
        d = np.asarray(pos) - p0
        n = np.linalg.norm(d)
        over = size * self.rng.uniform(0.5, 1.0) * (1.0 - 0.8 * self.style.skill)
        if n > 1e-6 and self.rng.uniform() < 0.85 - 0.5 * self.style.skill:
            self._move(np.asarray(pos) + d / n * over, quat, seconds * 0.85, label)
            self._pause(seconds * self.rng.uniform(0.05, 0.15), label)
            self._move(pos, quat, seconds * self.rng.uniform(0.2, 0.35), label)
        else:
            self._move(pos, quat, seconds, label)

    def _split(self, total: float, parts: int) -> np.ndarray:
        return total * self.rng.dirichlet(np.full(parts, 4.0))

    # -- what it sees ----------------------------------------------------------------------------

    def _tool_for_window(self, pos, quat, current_rot):
        """The tool-face pose that holds the window at ``pos``/``quat``, choosing between the panel's two
        in-plane half turns the one nearer the tool's current orientation (no needless wrist flip)."""
        best = None
        for q in (np.asarray(quat, float), _turn_local(quat, np.pi)):
            p, r = tool_pose_for_window(self.scene, pos, q)
            angle = np.arccos(np.clip((np.trace(r.T @ current_rot) - 1.0) / 2.0, -1.0, 1.0))
            if best is None or angle < best[0]:
                best = (angle, p, mat_to_quat(r))
        return best[1], best[2]

    @staticmethod
    def _scene_from_obs(obs):
        obs = np.asarray(obs, float)
        return obs[7:10], obs[10:14], obs[14:17], obs[17:21]

    # -- phases ----------------------------------------------------------------------------------

    def _plan(self, view) -> None:
        """Appends the segments of the current phase."""
        wpos, wquat, tpos, tquat = self._scene_from_obs(view.obs)
        b = self.budget[self.phase]
        sk = self.style.skill
        if self.phase == "reach":
            _, _, centre = view.controller.tool_pose(view.ctrl)
            t = self._split(b, 3)
            # Towards the tool, a look, then into it (binding ends the phase).
            near = centre + self.rng.normal(0.0, 0.04, 3) + np.array([0.0, 0.0, 0.06])
            self._pause(t[0], "reach")
            self._move(near, self.marker[1], t[1], "reach")
            self._move(centre, self.marker[1], t[2], "reach")
            self._pause(2.0, "reach")
        elif self.phase == "approach":
            gpos, gq = self._tool_for_window(wpos, wquat, quat_to_mat(self.tool[1]))
            self.grasp_pose = (gpos, gq)
            hover = gpos + np.array([0.0, 0.0, self.style.hover])
            t = self._split(b, 3)
            self._pause(t[0], "approach")
            self._move_with_overshoot(hover, gq, t[1], "approach", 0.04)
            self._pause(t[2], "approach")
        elif self.phase == "descend":
            gpos, gq = self.grasp_pose
            t = self._split(b, 3)
            mid = gpos + np.array([0.0, 0.0, self.style.hover * self.rng.uniform(0.45, 0.65)])
            self._move(mid, gq, t[0], "descend")  # a hesitation half way down
            self._pause(t[1] * (1.0 - 0.7 * sk), "descend")
            self._move(gpos + np.array([0.0, 0.0, 0.01]), gq, t[2], "descend")
            self._pause(3.0, "descend")
            self._move(gpos - np.array([0.0, 0.0, 0.02]), gq, 2.0, "descend")  # a push, if not yet
        elif self.phase == "lift":
            p, q = self.tool
            t = self._split(b, 4)
            self._pause(t[0], "lift")  # check the window is attached
            # Ease the panel away from the wall's bottom bar, as far as the arm's base allows.
            yaw = 2.0 * np.arctan2(wquat[3], wquat[0])
            half = self.scene.config.window_size
            near_edge = wpos[0] + 0.5 * (half[0] * abs(np.cos(yaw)) + half[1] * abs(np.sin(yaw)))
            slide = float(np.clip(BASE_CLEARANCE_X - near_edge, 0.0, 0.04)) * self.rng.uniform(0.6, 1.0)
            away = p + np.array([slide, 0.0, self.rng.uniform(0.0, 0.01)])
            self._move(away, q, t[1], "lift")
            up = away + np.array([0.0, 0.0, self.style.lift - wpos[2]])
            self._move_with_overshoot(up, q, t[2], "lift", 0.03)
            self._pause(t[3], "lift")
        elif self.phase == "carry":
            normal = quat_to_mat(tquat)[:, 2]
            pre_pos, pre_q = self._tool_for_window(
                tpos + normal * self.style.standoff, tquat, quat_to_mat(self.tool[1])
            )
            self.pre_pose = (pre_pos, pre_q)
            p, q = self.tool
            t = self._split(b, 4)
            via = 0.5 * (p + pre_pos) + np.array([0.0, self.style.detour, 0.05])
            self._move(via, slerp(q, pre_q, self.rng.uniform(0.35, 0.6)), t[0], "carry")
            self._pause(t[1], "carry")
            # Arrive a little off: a person's first placement is approximate.
            miss = self.rng.normal(0.0, 0.012 + 0.02 * (1 - sk), 3)
            tilt = self.rng.normal(0.0, np.radians(2 + 4 * (1 - sk)), 3)
            self._move_with_overshoot(pre_pos + miss, _turn(pre_q, tilt), t[2], "carry", 0.04)
            self._pause(t[3], "carry")
        elif self.phase == "align":
            pre_pos, pre_q = self.pre_pose
            n = int(self.rng.integers(2, 5)) if sk < 0.7 else int(self.rng.integers(1, 3))
            t = self._split(b, 2 * n)
            for i in range(n):
                # Each correction halves the remaining error (the last one lands on the pose).
                left = 0.5 ** (i + 1) if i < n - 1 else 0.0
                miss = self.rng.normal(0.0, 0.01, 3) * left
                tilt = self.rng.normal(0.0, np.radians(2.0), 3) * left
                self._move(pre_pos + miss, _turn(pre_q, tilt), t[2 * i], "align")
                self._pause(t[2 * i + 1], "align")
        elif self.phase == "insert":
            normal = quat_to_mat(tquat)[:, 2]
            goal_pos, gq = self._tool_for_window(tpos - normal * 0.01, tquat, quat_to_mat(self.pre_pose[1]))
            t = self._split(b, 2)
            half = 0.5 * (self.tool[0] + goal_pos)
            self._move(half, gq, t[0], "insert")
            self._move(goal_pos, gq, t[1], "insert")
            self._pause(5.0, "insert")
        else:  # "hold": the task should have ended; keep still
            self._pause(1.0, "hold")

    def _next_phase(self) -> None:
        i = _PHASES.index(self.phase) if self.phase in _PHASES else len(_PHASES)
        self.phase = _PHASES[i + 1] if i + 1 < len(_PHASES) else "hold"

    def __call__(self, step: int, view):
        ctl = view.controller
        if self.marker is None:
            m = self.scene.mj_model
            mid = self.scene.ids.marker_mocap
            self.marker = (
                np.array(m.key_mpos[0].reshape(-1, 3)[mid]),
                np.array(m.key_mquat[0].reshape(-1, 4)[mid]),
            )
        # Events end phases early: binding ends the reach, the pickup ends the descent.
        if self.phase == "reach" and ctl.bound:
            pos, rot, _ = ctl.tool_pose(view.ctrl)
            self.tool = (pos, mat_to_quat(rot))
            self.queue, self.k = [], 0
            self._next_phase()
        if self.phase == "descend" and view.grasped:
            self.queue, self.k = [], 0
            self._next_phase()
        while not self.queue:
            self.log.append((step, self.phase))
            self._plan(view)
            if not self.queue:
                self._next_phase()
        seg = self.queue[0]
        pose = seg.at(self.k)
        self.k += 1
        if self.k >= seg.steps:
            self.queue.pop(0)
            self.k = 0
            if not self.queue and self.phase not in ("reach", "descend"):
                self._next_phase()
            elif not self.queue and self.phase == "descend":
                self._pause(1.0, "descend")  # not picked up yet: wait (the push already happened)
        wobble = self.tremor(step)
        if self.phase == "reach":
            self.marker = pose
            return pose[0] + wobble, pose[1]
        self.tool = pose
        mpos, mquat = ctl.marker_for_tool(pose[0] + wobble, quat_to_mat(pose[1]))
        self.marker = (mpos, mquat)
        return mpos, mquat


def _turn_local(quat, angle: float) -> np.ndarray:
    """``quat`` turned by ``angle`` about its own z axis."""
    w, x, y, z = np.asarray(quat, float)
    c, s = np.cos(angle / 2), np.sin(angle / 2)
    return np.array([w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s])


def _turn(quat, rotvec) -> np.ndarray:
    """``quat`` turned by a small world-frame rotation vector."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.asarray(quat, float)
    axis = np.asarray(rotvec) / angle
    dq = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    w1, x1, y1, z1 = dq
    w2, x2, y2, z2 = quat
    q = np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
    return q / np.linalg.norm(q)
