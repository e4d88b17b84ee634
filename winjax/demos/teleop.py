"""The teleoperation controller: a marker pose (a person's hand controller) becomes an env action.

As the paper's VR controllers did, the marker first has to be brought to the end effector; when it
overlaps the tool (its centre within ``bind_radius`` of the tool's mass centre) the two bind, keeping
the tool's pose in the marker's frame at that moment. From then on the desired tool pose is the
marker's pose composed with that offset; per control step a few damped-least-squares iterations on
the C model turn it into joint targets, and the change of the joint targets, clipped by the joints'
speed limits, is the env action (``delta / max_delta`` in [-1, 1]).

The controller works on the *commanded* joint targets (``ctrl``), never on the measured angles: its
output depends on the marker and the targets only, so a marker trajectory and a start state fix a
demonstration exactly.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from winjax.scene.builder import Scene
from winjax.scene.config import IIWA_JOINT_LIMITS


@dataclasses.dataclass(frozen=True)
class TeleopConfig:
    """How the marker drives the arm.

    Attributes:
        bind_radius: marker centre to the tool's mass centre at which they bind [m].
        ik_iters: damped-least-squares iterations per control step.
        damping: DLS damping (added to J Jᵀ) [m²].
        rot_weight: weight of the orientation error against the position error [m/rad].
        posture_gain: null-space pull of the joint targets towards the start pose per iteration
            (keeps the redundant arm's elbow where a person expects it).
        speed_fraction: fraction of the joints' speed limits the controller may use.
        limit_margin: joint targets stay this far inside the joint ranges [rad] (the range
            constraint is soft: a target at the limit lets the joint pass it by a few mrad).
    """

    bind_radius: float = 0.05
    ik_iters: int = 3
    damping: float = 1e-4
    rot_weight: float = 0.5
    posture_gain: float = 0.02
    speed_fraction: float = 1.0
    limit_margin: float = 0.02

    def __post_init__(self):
        for name in ("bind_radius", "damping", "rot_weight", "speed_fraction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"TeleopConfig.{name} must be positive and finite, got {v!r}")
        if self.ik_iters < 1:
            raise ValueError(f"TeleopConfig.ik_iters must be >= 1, got {self.ik_iters}")
        if not 0.0 <= self.posture_gain < 1.0:
            raise ValueError(f"TeleopConfig.posture_gain must be in [0, 1), got {self.posture_gain}")
        if self.speed_fraction > 1.0:
            raise ValueError(f"TeleopConfig.speed_fraction must be <= 1, got {self.speed_fraction}")


def quat_to_mat(quat) -> np.ndarray:
    """3x3 rotation of a wxyz quaternion (normalised first)."""
    q = np.asarray(quat, float)
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q / np.linalg.norm(q))
    return out.reshape(3, 3)


def mat_to_quat(mat) -> np.ndarray:
    """The wxyz quaternion (w >= 0) of a 3x3 rotation."""
    out = np.zeros(4)
    mujoco.mju_mat2Quat(out, np.asarray(mat, float).reshape(9))
    return out if out[0] >= 0 else -out


def rotation_error(current: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Small-angle axis-angle vector that turns ``current`` towards ``desired`` (both 3x3)."""
    return 0.5 * sum(np.cross(current[:, i], desired[:, i]) for i in range(3))


class TeleopController:
    """Marker pose -> env action, with binding. One per recording (it holds the binding).

    Args:
        scene: the compiled scene (its C model does the kinematics).
        max_delta: f[7]: joint-target change per step at action 1 (``env.consts.max_delta``).
        config: see `TeleopConfig`.
    """

    def __init__(self, scene: Scene, max_delta, config: TeleopConfig | None = None):
        self.scene = scene
        self.config = TeleopConfig() if config is None else config
        self.max_delta = np.asarray(max_delta, float)
        m = scene.mj_model
        self._m, self._d = m, mujoco.MjData(m)
        self._qadr = np.array(scene.ids.arm_qpos)
        self._dofs = np.array(scene.ids.arm_dof)
        self._lim = np.array(IIWA_JOINT_LIMITS) - self.config.limit_margin
        self._rest = np.array(scene.config.start_qpos)
        self._jacp, self._jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self.bound = False
        self.bind_step = -1
        self.offset_pos = np.zeros(3)  # tool face in the marker frame
        self.offset_rot = np.eye(3)

    def tool_pose(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kinematics of joint angles ``q``: tool-face position, its 3x3 rotation, tool mass centre."""
        d = self._d
        d.qpos[self._qadr] = q
        mujoco.mj_kinematics(self._m, d)
        ids = self.scene.ids
        return (
            d.site_xpos[ids.ee_site].copy(),
            d.site_xmat[ids.ee_site].reshape(3, 3).copy(),
            d.xipos[ids.tool_body].copy(),
        )

    def marker_for_tool(self, tool_pos, tool_rot) -> tuple[np.ndarray, np.ndarray]:
        """The marker pose (position, wxyz) that asks for a given tool-face pose (once bound)."""
        rot = np.asarray(tool_rot) @ self.offset_rot.T
        return np.asarray(tool_pos) - rot @ self.offset_pos, mat_to_quat(rot)

    def desired_tool(self, marker_pos, marker_quat) -> tuple[np.ndarray, np.ndarray]:
        rm = quat_to_mat(marker_quat)
        return np.asarray(marker_pos, float) + rm @ self.offset_pos, rm @ self.offset_rot

    def try_bind(self, step: int, ctrl, marker_pos, marker_quat) -> bool:
        """Binds when the marker overlaps the tool; returns whether it is bound."""
        if not self.bound:
            pos, rot, centre = self.tool_pose(ctrl)
            if np.linalg.norm(np.asarray(marker_pos) - centre) < self.config.bind_radius:
                rm = quat_to_mat(marker_quat)
                self.offset_pos = rm.T @ (pos - np.asarray(marker_pos, float))
                self.offset_rot = rm.T @ rot
                self.bound, self.bind_step = True, step
        return self.bound

    def bind_at_tool(self, step: int) -> None:
        """Binds as if the marker sat on the tool face (no offset): the marker pose is then the tool-face
        target itself (the web recorder's gizmo starts there)."""
        self.offset_pos, self.offset_rot = np.zeros(3), np.eye(3)
        self.bound, self.bind_step = True, step

    def ik(self, ctrl, pos, rot) -> np.ndarray:
        """Joint targets near ``ctrl`` that move the tool face towards ``pos``/``rot`` (DLS steps)."""
        cfg = self.config
        q = np.asarray(ctrl, float).copy()
        eye6 = np.eye(6)
        for _ in range(cfg.ik_iters):
            d = self._d
            d.qpos[self._qadr] = q
            mujoco.mj_kinematics(self._m, d)
            mujoco.mj_comPos(self._m, d)
            ids = self.scene.ids
            err = np.concatenate(
                [
                    pos - d.site_xpos[ids.ee_site],
                    cfg.rot_weight * rotation_error(d.site_xmat[ids.ee_site].reshape(3, 3), rot),
                ]
            )
            mujoco.mj_jacSite(self._m, d, self._jacp, self._jacr, ids.ee_site)
            jac = np.vstack([self._jacp[:, self._dofs], cfg.rot_weight * self._jacr[:, self._dofs]])
            jjt_inv = np.linalg.inv(jac @ jac.T + cfg.damping * eye6)
            dq = jac.T @ (jjt_inv @ err)
            if cfg.posture_gain:
                null = np.eye(7) - jac.T @ jjt_inv @ jac
                dq = dq + cfg.posture_gain * null @ (self._rest - q)
            q = np.clip(q + dq, -self._lim, self._lim)
        return q

    def action(self, step: int, ctrl, marker_pos, marker_quat) -> np.ndarray:
        """The env action f32[7] in [-1, 1] for this control step (zeros until bound)."""
        if not self.try_bind(step, ctrl, marker_pos, marker_quat):
            return np.zeros(7, np.float32)
        pos, rot = self.desired_tool(marker_pos, marker_quat)
        q = self.ik(ctrl, pos, rot)
        limit = self.config.speed_fraction
        return np.clip((q - np.asarray(ctrl, float)) / self.max_delta, -limit, limit).astype(np.float32)
