"""The paper's own stack as a peer: the window task in PyBullet, trained by Stable-Baselines3 PPO on a CPU.

The paper built its construction site in PyBullet and trained PPO on a CPU. This module rebuilds that
stack around winjax's task definition (``winjax/env/config.py``, ``winjax/env/core.py``), so a convergence
benchmark can set the two side by side on the same machine:

  * `PyBulletWindowEnv`: a ``gymnasium.Env`` (PyBullet DIRECT mode) with pybullet_data's KUKA iiwa, the
    window box, the (visual) target and a ground plane; winjax's start noise, 21-number state, joint-target
    actions, automatic pickup, installation, collision and step rewards, optional potential-based shaping.
  * `train`: SB3 PPO (`winjax.peers.sb3_runner`) with a deterministic-policy eval on fixed start states every ``eval_every_steps``,
    stopping at a time budget or a success threshold held for ``patience`` evals.

Usage (needs the ``peers`` extra: ``pip install -e .[peers]``, a CPU torch first)::

  python -m winjax.peers.pybullet --budget-s 600 --eval-every 10000 \\
      --out runs/peer_pybullet_sb3.json

The module imports neither JAX nor winjax's task (only its result writer): winjax's numbers are copied
below and a test checks them.
"""

from __future__ import annotations

import functools
import math
import os
import sys

import gymnasium as gym
import numpy as np
import pybullet as pb
import pybullet_data

from winjax.bench import provenance
from winjax.peers import sb3_runner

# --- winjax's task numbers (winjax/scene/config.py, winjax/env/config.py); tests check they agree ----------
IIWA_JOINT_LIMITS = (2.96706, 2.0944, 2.96706, 2.0944, 2.96706, 2.0944, 3.05433)
IIWA_VELOCITY_LIMITS = (1.483529, 1.483529, 1.745329, 1.308996, 2.268928, 2.356194, 2.356194)
IIWA_TORQUE_LIMITS = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
START_QPOS = (0.0, 0.0, 0.0, 1.57, 0.0, -1.57, 0.0)
WINDOW_SIZE = (0.6, 0.5, 0.04)
WINDOW_MASS = 8.0
WINDOW_POS = (-0.52, 0.0, 0.02)
TARGET_POS = (-0.88, 0.0, 0.52)
TARGET_QUAT = (0.0, 0.70710678, 0.0, 0.70710678)  # w, x, y, z
PHYSICS_DT = 1.0 / 240.0
CONTROL_DT = 1.0 / 60.0
SUBSTEPS = 4
TOOL_LENGTH = 0.10  # flange to the (virtual) suction-plate face
FLANGE_Z = 0.045  # link 7's frame to its flange face
PICKUP_THRESHOLD = 0.10
INSTALL_POS_TOL = 0.05
INSTALL_ROT_TOL = math.radians(15.0)
PICKUP_REWARD, INSTALL_REWARD, COLLISION_REWARD = 1.0, 2.0, -1.0
STEP_PENALTY = -1.0 / 3000.0
WINDOW_XY_RANGE, WINDOW_YAW_RANGE = 0.025, 0.05
TARGET_XYZ_RANGE, TARGET_YAW_RANGE = 0.02, 0.05
JOINT_NOISE = 0.02
SHAPING_WEIGHT = 1.0  # EnvConfig.shaped(): w_ee = 1 [reward per metre]
TARGET_SHAPING_WEIGHT = 3.0  # EnvConfig.shaped(): w_target = 3 [reward per metre]
ROTATION_SHAPING_WEIGHT = 1.0  # EnvConfig.shaped(): w_rot = 1 [reward per radian]

EE_LINK = 6  # pybullet index of lbr_iiwa_link_7 (the flange link)
ARM_LINKS = tuple(range(-1, 7))  # base (-1) and links 1-7: the bodies a collision counts (the tool has none)


# --- quaternions (w, x, y, z), as winjax/env/geometry.py ---------------------------------------------------
def quat_mul(a, b) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_conj(q) -> np.ndarray:
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def _cross(a, b) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def quat_rotate(q, v) -> np.ndarray:
    """Rotates the 3-vector ``v`` by the unit quaternion ``q`` (plain floats: np.cross is slow on 3-vectors)."""
    w, u = float(q[0]), (float(q[1]), float(q[2]), float(q[3]))
    t = [2.0 * c for c in _cross(u, v)]
    ut = _cross(u, t)
    return np.array([v[i] + w * t[i] + ut[i] for i in range(3)])


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def panel_angle(q_window, q_target) -> float:
    """Rotation angle between two box poses up to the box's half-turn symmetry (winjax's ``panel_angle``)."""
    rel = quat_mul(quat_conj(q_target), q_window)
    rel = rel / np.linalg.norm(rel)
    return float(2.0 * math.acos(min(1.0, float(np.max(np.abs(rel))))))


def _xyzw(q) -> list:
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


def _wxyz(q) -> np.ndarray:
    return np.array([q[3], q[0], q[1], q[2]], float)


class PyBulletWindowEnv(gym.Env):
    """The window pickup-and-installation task in PyBullet (DIRECT mode), one env per instance.

    Observation: f32[21] = 7 joint angles, window position and quaternion (w, x, y, z), target position and
    quaternion (w, x, y, z): the paper's state, in winjax's "paper" layout.
    Action: f32[7] in [-1, 1]: the change of each joint's position target, in units of its speed limit
    times the control period (1/60 s). Joints are position-controlled (POSITION_CONTROL, force capped at
    the iiwa's torque limits); each control step is 4 physics steps of 1/240 s.

    Rewards (winjax's, the paper's section 4.1): +1 once, when the tool face comes within 0.10 m of the
    window's grasp point (its top-face centre; a JOINT_FIXED constraint then attaches the window to the
    tool); +2 and termination when the grasped window's centre is within 0.05 m of the target's and its
    orientation within 15 deg (up to the panel's symmetry); -1 and termination when an arm link touches the
    window; -1/3000 on every other step. ``shaped`` adds phi(s') - phi(s), phi = -|tool - grasp point|
    (before pickup) - |window - target| - angle(window, target) (winjax's ``EnvConfig.shaped()``; like
    winjax, the first step of an episode has no previous potential and gets no shaping term). Episodes
    are truncated at ``max_steps``.

    ``info``: ``installed``, ``grasped``, ``collided`` (sticky over the episode), ``picked`` (this step),
    ``task_reward`` (the unshaped paper reward of this step), ``grasp_dist``, ``pos_err``, ``rot_err``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        max_steps: int = 200,
        shaped: bool = True,
        *,
        window_xy_range: float = WINDOW_XY_RANGE,
        window_yaw_range: float = WINDOW_YAW_RANGE,
        target_xyz_range: float = TARGET_XYZ_RANGE,
        target_yaw_range: float = TARGET_YAW_RANGE,
        joint_noise: float = JOINT_NOISE,
        position_gain: float = 0.3,
        velocity_gain: float = 1.0,
        weld_max_force: float = 2000.0,
        collision_margin: float = 0.0,
    ):
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = int(max_steps)
        self.shaped = bool(shaped)
        self.w_ee = SHAPING_WEIGHT if shaped else 0.0
        self.w_target = TARGET_SHAPING_WEIGHT if shaped else 0.0
        self.w_rot = ROTATION_SHAPING_WEIGHT if shaped else 0.0
        self.noise = dict(
            window_xy=window_xy_range,
            window_yaw=window_yaw_range,
            target_xyz=target_xyz_range,
            target_yaw=target_yaw_range,
            joint=joint_noise,
        )
        self.position_gain, self.velocity_gain = float(position_gain), float(velocity_gain)
        self.weld_max_force = float(weld_max_force)
        self.collision_margin = float(collision_margin)
        self.joint_limits = np.array(IIWA_JOINT_LIMITS)
        self.max_delta = np.array(IIWA_VELOCITY_LIMITS) * CONTROL_DT
        self.window_half = np.array(WINDOW_SIZE) / 2
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (21,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)

        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
        self.plane = pb.loadURDF("plane.urdf", physicsClientId=c)
        self.arm = pb.loadURDF("kuka_iiwa/model.urdf", [0, 0, 0], useFixedBase=True, physicsClientId=c)
        self.joints = list(range(7))
        half = self.window_half.tolist()
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.2, 0.4, 1.0, 0.5], physicsClientId=c
        )
        self.window = pb.createMultiBody(WINDOW_MASS, col, vis, list(WINDOW_POS), physicsClientId=c)
        tvis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.1, 0.9, 0.2, 0.4], physicsClientId=c
        )
        self.target = pb.createMultiBody(
            0.0, -1, tvis, list(TARGET_POS), _xyzw(TARGET_QUAT), physicsClientId=c
        )
        # Constraint frames are given in the link's inertial frame: link 7's COM sits 2 cm up its axis, unrotated.
        self.ee_com = np.array(pb.getDynamicsInfo(self.arm, EE_LINK, physicsClientId=c)[3])
        self.weld = None
        self.ctrl = np.array(START_QPOS)
        self._task = self._fresh_task()

    # -- helpers ---------------------------------------------------------------------------------------------
    @staticmethod
    def _fresh_task() -> dict:
        return dict(
            grasped=False, installed=False, collided=False, potential=0.0, has_potential=False, steps=0
        )

    def _tool(self):
        """World position and orientation (wxyz) of the tool face: link 7's frame + 0.145 m along its z."""
        st = pb.getLinkState(self.arm, EE_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        q = _wxyz(st[5])
        return np.array(st[4]) + quat_rotate(q, np.array([0.0, 0.0, FLANGE_Z + TOOL_LENGTH])), q

    def _window_pose(self):
        pos, orn = pb.getBasePositionAndOrientation(self.window, physicsClientId=self.client)
        return np.array(pos), _wxyz(orn)

    def grasp_point(self) -> np.ndarray:
        """The window's top-face centre (its local +z face), world frame."""
        wpos, wquat = self._window_pose()
        return wpos + quat_rotate(wquat, np.array([0.0, 0.0, self.window_half[2]]))

    def tool_position(self) -> np.ndarray:
        return self._tool()[0]

    def joint_positions(self) -> np.ndarray:
        states = pb.getJointStates(self.arm, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def _observe(self) -> np.ndarray:
        wpos, wquat = self._window_pose()
        tpos, torn = pb.getBasePositionAndOrientation(self.target, physicsClientId=self.client)
        return np.concatenate([self.joint_positions(), wpos, wquat, tpos, _wxyz(torn)]).astype(np.float32)

    def _arm_touches_window(self) -> bool:
        pts = pb.getContactPoints(bodyA=self.arm, bodyB=self.window, physicsClientId=self.client)
        return any(pt[3] in ARM_LINKS and pt[8] < self.collision_margin for pt in pts)

    def _attach(self, tool_quat, wquat) -> None:
        """Welds the window's grasp point to the tool face, its normal against the tool axis.

        As winjax's two welds: the window's x along the tool's x or against it (a half turn about x or y),
        whichever is nearer the window's pose now, so the snap is at most 90 deg.
        """
        rel = quat_mul(quat_conj(tool_quat), wquat)
        along = abs(rel[1]) >= abs(rel[2])
        orn = [1.0, 0.0, 0.0, 0.0] if along else [0.0, 1.0, 0.0, 0.0]  # xyzw: half turn about x / about y
        frame = np.array([0.0, 0.0, FLANGE_Z + TOOL_LENGTH + self.window_half[2]]) - self.ee_com
        self.weld = pb.createConstraint(
            self.arm,
            EE_LINK,
            self.window,
            -1,
            pb.JOINT_FIXED,
            [0, 0, 0],
            frame.tolist(),
            [0, 0, 0],
            parentFrameOrientation=orn,
            physicsClientId=self.client,
        )
        pb.changeConstraint(self.weld, maxForce=self.weld_max_force, physicsClientId=self.client)

    def _drive(self) -> None:
        pb.setJointMotorControlArray(
            self.arm,
            self.joints,
            pb.POSITION_CONTROL,
            targetPositions=self.ctrl.tolist(),
            forces=list(IIWA_TORQUE_LIMITS),
            positionGains=[self.position_gain] * 7,
            velocityGains=[self.velocity_gain] * 7,
            physicsClientId=self.client,
        )

    # -- gymnasium API ---------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A random start as winjax's ``draw_start``: joints, window xy/yaw and target xyz/yaw jittered.

        ``options={"qpos": 7 angles}`` overrides the (noisy) start joint angles.
        """
        super().reset(seed=seed)
        rng, n, c = self.np_random, self.noise, self.client
        u = lambda r, size=None: rng.uniform(-r, r, size)  # noqa: E731
        q = np.clip(np.array(START_QPOS) + u(n["joint"], 7), -self.joint_limits, self.joint_limits)
        wpos = np.array(WINDOW_POS) + np.array([*u(n["window_xy"], 2), 0.0])
        wquat = yaw_quat(u(n["window_yaw"]))
        tpos = np.array(TARGET_POS) + u(n["target_xyz"], 3)
        tquat = quat_mul(yaw_quat(u(n["target_yaw"])), np.array(TARGET_QUAT) / np.linalg.norm(TARGET_QUAT))
        if options and options.get("qpos") is not None:
            q = np.asarray(options["qpos"], float)
        if self.weld is not None:
            pb.removeConstraint(self.weld, physicsClientId=c)
            self.weld = None
        for j in self.joints:
            pb.resetJointState(self.arm, j, float(q[j]), 0.0, physicsClientId=c)
        self.ctrl = q.copy()
        self._drive()
        pb.resetBasePositionAndOrientation(self.window, wpos.tolist(), _xyzw(wquat), physicsClientId=c)
        pb.resetBaseVelocity(self.window, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        pb.resetBasePositionAndOrientation(self.target, tpos.tolist(), _xyzw(tquat), physicsClientId=c)
        self._task = self._fresh_task()
        return self._observe(), {"installed": False, "grasped": False, "collided": False}

    def step(self, action):
        t = self._task
        a = np.clip(np.nan_to_num(np.asarray(action, float)), -1.0, 1.0)
        self.ctrl = np.clip(self.ctrl + a * self.max_delta, -self.joint_limits, self.joint_limits)
        self._drive()
        for _ in range(SUBSTEPS):
            pb.stepSimulation(physicsClientId=self.client)

        tool, tool_quat = self._tool()
        wpos, wquat = self._window_pose()
        tpos, torn = pb.getBasePositionAndOrientation(self.target, physicsClientId=self.client)
        grasp_dist = float(np.linalg.norm(tool - self.grasp_point()))
        pos_err = float(np.linalg.norm(wpos - np.array(tpos)))
        rot_err = panel_angle(wquat, _wxyz(torn))
        collided = self._arm_touches_window()
        grasped = t["grasped"]
        picked = (not grasped) and grasp_dist < PICKUP_THRESHOLD
        installed = grasped and pos_err < INSTALL_POS_TOL and rot_err < INSTALL_ROT_TOL
        task_reward = PICKUP_REWARD * picked + INSTALL_REWARD * installed + COLLISION_REWARD * collided
        if not (picked or installed or collided):
            task_reward = STEP_PENALTY
        held = grasped or picked
        potential = -(
            self.w_ee * (0.0 if held else grasp_dist) + self.w_target * pos_err + self.w_rot * rot_err
        )
        reward = task_reward + (potential - t["potential"] if t["has_potential"] else 0.0)
        terminated = installed or collided
        steps = t["steps"] + 1
        truncated = steps >= self.max_steps and not terminated
        if picked:  # the weld acts from the next control step on, as winjax's
            self._attach(tool_quat, wquat)
        t.update(
            grasped=held,
            installed=t["installed"] or installed,
            collided=t["collided"] or collided,
            potential=potential,
            has_potential=True,
            steps=steps,
        )
        info = {
            "installed": t["installed"],
            "grasped": t["grasped"],
            "collided": t["collided"],
            "picked": picked,
            "task_reward": float(task_reward),
            "grasp_dist": grasp_dist,
            "pos_err": pos_err,
            "rot_err": rot_err,
        }
        return self._observe(), float(reward), bool(terminated), bool(truncated), info

    def close(self):
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None


# --- training -----------------------------------------------------------------------------------------------
def versions() -> dict:
    return provenance.versions(("pybullet", "stable_baselines3", "torch", "gymnasium", "numpy"))


def train(budget_s: float, *, max_steps: int = 200, shaped: bool = True, **run) -> dict:
    """Trains SB3 PPO on `PyBulletWindowEnv`; ``run``: `winjax.peers.sb3_runner.train_sb3`'s settings,
    which say how the run is clocked, evaluated and stopped, and SB3's."""
    env_kwargs = dict(max_steps=max_steps, shaped=shaped)
    eval_env = PyBulletWindowEnv(**env_kwargs)
    env = dict(
        max_steps=max_steps,
        shaped=shaped,
        observation="paper (21)",
        physics_dt=PHYSICS_DT,
        substeps=SUBSTEPS,
        position_gain=eval_env.position_gain,
        velocity_gain=eval_env.velocity_gain,
    )
    try:
        return sb3_runner.train_sb3(
            functools.partial(PyBulletWindowEnv, **env_kwargs),
            eval_env,
            budget_s,
            benchmark="peer_pybullet_sb3",
            env=env,
            vec_env="DummyVecEnv (one process)",
            versions=versions(),
            **run,
        )
    finally:
        eval_env.close()


def main(argv=None) -> dict:
    ap = sb3_runner.parser(__doc__, out=os.path.join("runs", "peer_pybullet_sb3.json"))
    ap.add_argument("--unshaped", action="store_true", help="the paper's sparse rewards only")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 beat 2 on the 2-core CPU)")
    args = ap.parse_args(argv)
    res = train(
        max_steps=args.max_steps,
        shaped=not args.unshaped,
        threads=args.threads,
        **sb3_runner.run_settings(args),
    )
    return sb3_runner.finish(res, "PyBullet + SB3 PPO peer", args.out, "pybullet_peer")


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
