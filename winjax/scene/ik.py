"""Inverse kinematics of the tool on the C model (host side, numpy): damped least squares."""

from __future__ import annotations

import mujoco
import numpy as np

from winjax.scene.builder import Scene
from winjax.scene.config import IIWA_JOINT_LIMITS


def tool_pose_for_window(scene: Scene, window_pos, window_quat) -> tuple[np.ndarray, np.ndarray]:
    """The tool-face pose (position, 3x3 rotation) that holds the welded window at a given pose."""
    rw = np.zeros(9)
    mujoco.mju_quat2Mat(rw, np.asarray(window_quat, float) / np.linalg.norm(window_quat))
    rw = rw.reshape(3, 3)
    # Welded: window = tool face rotated a half turn about x, half the thickness beyond the face.
    r_tool = rw @ np.diag([1.0, -1.0, -1.0])
    pos = np.asarray(window_pos, float) + r_tool[:, 2] * (-scene.config.window_size[2] / 2)
    return pos, r_tool


def solve_ik(
    scene: Scene,
    pos,
    rot=None,
    q0=None,
    iters: int = 200,
    damping: float = 1e-3,
    rot_weight: float = 0.5,
    tol: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """Joint angles that put the tool face at ``pos`` (and orientation ``rot``, 3x3, if given).

    Returns the joint angles (within limits) and the final position error [m].
    """
    m = scene.mj_model
    d = mujoco.MjData(m)
    ids = scene.ids
    q = np.array(scene.config.start_qpos if q0 is None else q0, float)
    lim = np.array(IIWA_JOINT_LIMITS)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    dofs = np.array(ids.arm_dof)
    for _ in range(iters):
        d.qpos[np.array(ids.arm_qpos)] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        err_p = np.asarray(pos) - d.site_xpos[ids.ee_site]
        rows, errs = [None], [err_p]
        mujoco.mj_jacSite(m, d, jacp, jacr, ids.ee_site)
        rows[0] = jacp[:, dofs]
        if rot is not None:
            cur = d.site_xmat[ids.ee_site].reshape(3, 3)
            # Rotation error as the axis-angle of rot @ cur^T (small-angle vector form).
            e = 0.5 * sum(np.cross(cur[:, i], np.asarray(rot)[:, i]) for i in range(3))
            rows.append(rot_weight * jacr[:, dofs])
            errs.append(rot_weight * e)
        jac, err = np.vstack(rows), np.concatenate(errs)
        if np.linalg.norm(err) < tol:
            break
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(len(err)), err)
        q = np.clip(q + dq, -lim, lim)
    d.qpos[np.array(ids.arm_qpos)] = q
    mujoco.mj_kinematics(m, d)
    return q, float(np.linalg.norm(np.asarray(pos) - d.site_xpos[ids.ee_site]))
