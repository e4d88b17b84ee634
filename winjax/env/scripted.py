"""A minimal scripted plan in joint space (pick, lift, install), used by tests and examples.

The demonstrations' scripted expert builds smoother, human-like motion on top of the same IK.
"""

from __future__ import annotations

import numpy as np

from winjax.scene.builder import Scene
from winjax.scene.ik import solve_ik, tool_pose_for_window

TOOL_DOWN = np.diag([-1.0, 1.0, -1.0])  # tool z down, tool x along world -x


def joint_waypoints(
    scene: Scene, window_pos=None, target_pos=None, target_quat=None, hover: float = 0.05, lift: float = 0.4
) -> list[np.ndarray]:
    """Joint targets: above the grasp point, lifted, and holding the window at the target."""
    cfg = scene.config
    window_pos = np.asarray(cfg.window_pos if window_pos is None else window_pos, float)
    grasp = window_pos + np.array([0.0, 0.0, cfg.window_size[2] / 2 + hover])
    q_pick, _ = solve_ik(scene, grasp, TOOL_DOWN)
    q_lift, _ = solve_ik(scene, grasp + np.array([0.0, 0.0, lift]), TOOL_DOWN, q0=q_pick)
    pos, rot = tool_pose_for_window(
        scene,
        cfg.target_pos if target_pos is None else target_pos,
        cfg.target_quat if target_quat is None else target_quat,
    )
    q_install, _ = solve_ik(scene, pos, rot, q0=q_lift)
    return [q_pick, q_lift, q_install]


def track_action(q_target: np.ndarray, ctrl: np.ndarray, max_delta: np.ndarray) -> np.ndarray:
    """The action (in [-1, 1]) that moves the joint targets towards ``q_target`` at full speed."""
    return np.clip((np.asarray(q_target) - np.asarray(ctrl)) / max_delta, -1.0, 1.0).astype(np.float32)


def waypoint_actions(
    scene: Scene, start_ctrl, waypoints, max_delta, steps_per_waypoint: int = 70
) -> np.ndarray:
    """An open-loop action sequence [T, 7] through ``waypoints`` (the joint targets integrate exactly)."""
    ctrl = np.asarray(start_ctrl, float).copy()
    lim = np.array(scene.mj_model.jnt_range[:7, 1])
    actions = []
    for q in waypoints:
        for _ in range(steps_per_waypoint):
            a = track_action(q, ctrl, max_delta)
            ctrl = np.clip(ctrl + a * max_delta, -lim, lim)
            actions.append(a)
    return np.stack(actions)
