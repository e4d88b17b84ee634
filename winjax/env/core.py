"""The environment: ``reset`` and ``step`` as pure single-env functions (the caller vmaps and jits)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from winjax.env import geometry
from winjax.env.config import WARP_NJMAX, EnvConfig
from winjax.physics import make_physics
from winjax.scene.builder import (
    BASE_CENTRE,
    BASE_RADIUS,
    LINKS,
    Scene,
    build_scene,
    target_quat,
    window_start_quat,
)
from winjax.scene.config import IIWA_JOINT_LIMITS
from winjax.types import EnvState, TaskState


@dataclasses.dataclass(frozen=True)
class _Constants:
    """Arrays the pure functions index; built once on the host."""

    start_qpos: np.ndarray  # [7]
    joint_limits: np.ndarray  # [7]
    max_delta: np.ndarray  # [7] rad per control step at action 1
    window_pos: np.ndarray  # [3]
    window_quat: np.ndarray  # [4]
    window_half: np.ndarray  # [3]
    target_pos: np.ndarray  # [3]
    target_quat: np.ndarray  # [4]
    seg_a: np.ndarray  # [7, 3] capsule end points in their link frames
    seg_b: np.ndarray  # [7, 3]
    radius: np.ndarray  # [8] link1..7 and the base sphere
    base_center: np.ndarray  # [3]
    chain_pos: np.ndarray  # [8, 3] link1..7 and the tool: body position in its parent
    chain_rot: np.ndarray  # [8, 3, 3] ... and orientation; joints turn about each link's z
    chain_quat: np.ndarray  # [8, 4] ... the same orientations as quaternions
    ee_offset: np.ndarray  # [3] the tool-face site in the tool frame
    eq_data: np.ndarray  # [neq, mjNEQDATA] the model's equality data (the grasp welds' poses)


def _quat_to_mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, np.float64))
    return out.reshape(3, 3)


def _constants(scene: Scene, cfg: EnvConfig) -> _Constants:
    sc = scene.config
    m = scene.mj_model
    joints = [m.dof_jntid[d] for d in scene.ids.arm_dof]
    if not (np.allclose(m.jnt_axis[joints], [0, 0, 1]) and np.allclose(m.jnt_pos[joints], 0)):
        raise NotImplementedError(
            "tool_position needs the arm's hinges about each link's z through its origin (the builder's arm)"
        )
    chain = [m.jnt_bodyid[j] for j in joints] + [scene.ids.tool_body]
    return _Constants(
        start_qpos=np.array(sc.start_qpos),
        joint_limits=np.array(IIWA_JOINT_LIMITS),
        max_delta=np.array(sc.max_joint_delta) * cfg.action_scale,
        window_pos=np.array(sc.window_pos),
        window_quat=window_start_quat(sc),
        window_half=np.array(sc.window_size) / 2,
        target_pos=np.array(sc.target_pos),
        target_quat=target_quat(sc),
        seg_a=np.array([link.segment[0] for link in LINKS], dtype=np.float64),
        seg_b=np.array([link.segment[1] for link in LINKS], dtype=np.float64),
        radius=np.array([link.radius for link in LINKS] + [BASE_RADIUS]),
        base_center=np.array(BASE_CENTRE),
        chain_pos=np.array(m.body_pos[chain]),
        chain_rot=np.array([_quat_to_mat(m.body_quat[b]) for b in chain]),
        chain_quat=np.array(m.body_quat[chain]),
        ee_offset=np.array(m.site_pos[scene.ids.ee_site]),
        eq_data=np.array(m.eq_data),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Env:
    """The window task. Construct with ``make_env``; satisfies ``winjax.types.Env``.

    ``env.reset(key)`` and ``env.step(state, action)`` are the auto-resetting pair a learner uses;
    the module functions ``reset(env, key)`` and ``step(env, state, action)`` step without it.
    """

    config: EnvConfig
    scene: Scene
    physics: object
    consts: _Constants

    @property
    def observation_size(self) -> int:
        return {"paper": 21, "targets": 21 + 7, "rich": 21 + 7 + 3 + 3 + 3 + 1}[self.config.observation]

    @property
    def action_size(self) -> int:
        return 7

    @property
    def backend(self) -> str:
        return self.physics.name

    def reset(self, key: jax.Array) -> EnvState:
        return reset(self, key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return step_autoreset(self, state, action)

    def start_from(self, start: StartState, key: jax.Array) -> EnvState:
        """The first state of an episode at a stored ``StartState`` (e.g. a demonstration's step).

        The grasp flag follows the welds: a start with a grasp weld on is a held window (its pickup
        reward counted as paid). Used by the ``reset`` demo strategy.
        """
        return state_at(self, start, key, grasped=self._holds_window(start))

    def vary_target(self, start: StartState, key: jax.Array, scale: jax.Array) -> StartState:
        """``start`` with the target's pose re-drawn as the task's starts draw it, around its own
        and within ``scale`` times the task's ranges (0: ``start`` as it is). The target is a marker
        nothing touches, so every state of a demonstration stays a state of the task with it moved;
        the ``reset`` strategy varies its demo starts so (``reset_target_range``)."""
        cfg, ids = self.config, self.scene.ids
        shift, yaw = _pose_jitter(key, 3, scale, cfg.target_xyz_range, cfg.target_yaw_range)
        quat = geometry.quat_mul(geometry.yaw_quat(yaw), start.mocap_quat[ids.target_mocap])
        return start.replace(
            mocap_pos=start.mocap_pos.at[ids.target_mocap].add(shift),
            mocap_quat=start.mocap_quat.at[ids.target_mocap].set(quat),
        )

    def vary_window(self, start: StartState, key: jax.Array, scale: jax.Array) -> StartState:
        """``start`` with the window's pose re-drawn as the task's starts draw it, around its own and
        within ``scale`` times the task's ranges (0, or a start that holds the window: ``start`` as
        it is). Before the pickup the panel rests on the ground more than the pickup radius from the
        tool, so the shift of a few centimetres keeps it a state of the task; the ``reset`` strategy
        varies its demo starts so (``reset_panel_range``)."""
        cfg, ids = self.config, self.scene.ids
        scale = jnp.where(self._holds_window(start), 0.0, scale)
        shift, yaw = _pose_jitter(key, 2, scale, cfg.window_xy_range, cfg.window_yaw_range)
        at = ids.window_qpos
        quat = geometry.quat_mul(geometry.yaw_quat(yaw), start.qpos[at + 3 : at + 7])
        # At scale 0 (or held) the shift is 0 and the turn the identity: the start as it is, exactly.
        return start.replace(qpos=start.qpos.at[at : at + 2].add(shift).at[at + 3 : at + 7].set(quat))

    def toward_task(self, start: StartState, key: jax.Array, width: jax.Array) -> StartState:
        """``start`` moved ``width`` of the way to a fresh draw of the task's own start (`draw_start`
        with ``key``): joint angles and servo targets, velocities, the window's pose and the target's,
        each interpolated (quaternions normalised). 0, or a start that holds the window: ``start`` as
        it is; 1: the task's own draw, exactly. The ``reset`` strategy's forward phase widens the
        starts at a demonstration's first state so (``reset_widen``): at every width the arm and the
        window are where some blend of two states of the task has them, before the pickup."""
        ids = self.scene.ids
        task = draw_start(self, key)
        w = jnp.clip(jnp.asarray(width, jnp.float32), 0.0, 1.0)
        lerp = lambda a, b: a + w * (b.astype(a.dtype) - a)  # noqa: E731
        at = ids.window_qpos
        qpos = (
            lerp(start.qpos, task.qpos)
            .at[at + 3 : at + 7]
            .set(_nlerp(start.qpos[at + 3 : at + 7], task.qpos[at + 3 : at + 7], w))
        )
        blended = start.replace(
            qpos=qpos,
            qvel=lerp(start.qvel, task.qvel),
            ctrl=lerp(start.ctrl, task.ctrl),
            mocap_pos=start.mocap_pos.at[ids.target_mocap].set(
                lerp(start.mocap_pos[ids.target_mocap], task.mocap_pos[ids.target_mocap])
            ),
            mocap_quat=start.mocap_quat.at[ids.target_mocap].set(
                _nlerp(start.mocap_quat[ids.target_mocap], task.mocap_quat[ids.target_mocap], w)
            ),
        )
        # The ends exactly: the interpolation's rounding (and normalising) would move them by an ulp.
        at_task = start.replace(**{f: getattr(task, f) for f in PHYSICS_FIELDS})
        pick = lambda cond, a, b: jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)  # noqa: E731
        blended = pick(w >= 1.0, at_task, blended)
        return pick(self._holds_window(start) | (w <= 0.0), start, blended)

    def _holds_window(self, start: StartState) -> jax.Array:
        """bool[]: a grasp weld of ``start`` is on (the window is held)."""
        return jnp.any(start.eq_active[jnp.array(self.scene.ids.weld_eqs)])

    def start_of(self, state: EnvState) -> StartState:
        """The ``StartState`` that `start_from` starts an episode at ``state``'s physics from (with its
        grip under ``grasp="hold"``). The ``reset`` strategy keeps the agent's own pickups so."""
        return StartState(**{f: getattr(state.physics, f) for f in PHYSICS_FIELDS}, grip=state.task.grip)


def _pose_jitter(key: jax.Array, dims: int, scale, pos_range: float, yaw_range: float):
    """A shift of ``dims`` position coordinates and a yaw, each uniform in ``scale`` times its range
    (``Env.vary_target``, ``Env.vary_window``)."""
    k_pos, k_yaw = jax.random.split(key)
    scale = jnp.asarray(scale, jnp.float32)
    shift = jax.random.uniform(k_pos, (dims,), jnp.float32, -1.0, 1.0) * scale * pos_range
    yaw = jax.random.uniform(k_yaw, (), jnp.float32, -1.0, 1.0) * scale * yaw_range
    return shift, yaw


def _nlerp(a: jax.Array, b: jax.Array, w: jax.Array) -> jax.Array:
    """The unit quaternion ``w`` of the way from ``a`` to ``b`` along the shorter arc (normalised
    linear interpolation: the turns here are a few degrees, where it is as good as a slerp)."""
    b = jnp.where(jnp.dot(a, b) < 0, -b, b)
    q = a + w * (b - a)
    return q / jnp.linalg.norm(q)


def make_env(config: EnvConfig | None = None) -> Env:
    """Builds the scene, its physics backend and the task constants."""
    config = EnvConfig() if config is None else config
    scene = build_scene(config.scene)
    physics = make_physics(
        scene.mj_model,
        config.scene.substeps,
        config.backend,
        config.mjx_impl,
        config.nthread or None,
        warp_sizes=dict(
            naconmax=config.warp_naconmax,
            njmax=WARP_NJMAX if config.warp_njmax is None else config.warp_njmax,
        ),
        warp_graph_mode=config.warp_graph_mode,
    )
    return Env(config=config, scene=scene, physics=physics, consts=_constants(scene, config))


def _f32(x) -> jax.Array:
    return jnp.asarray(x, jnp.float32)


def _task0(env: Env) -> TaskState:
    false = jnp.zeros((), bool)
    return TaskState(
        grasped=false,
        installed=false,
        collided=false,
        picked_reward_given=false,
        potential=jnp.zeros((), jnp.float32),
        has_potential=false,
        grip=_grip0(env),
    )


def _grip0(env: Env) -> jax.Array | None:
    """The first grasp weld's pose of the window in the tool frame as built (``grasp="hold"``), or
    None: with ``grasp="snap"`` the welds keep the model's poses and the task state has no grip."""
    if env.config.grasp != "hold":
        return None
    return _f32(env.consts.eq_data[env.scene.ids.weld_eqs[0], 3:10])


def grip_pose(env: Env, phys) -> jax.Array:
    """f32[7]: the window's pose in the tool's body frame (position, then wxyz quaternion) at ``phys``:
    where a ``grasp="hold"`` pickup welds it, so that the window stays where the tool met it.

    Pulling only its grasp point onto the tool face at that orientation lifts the window into the arm
    as often as the snap does (35 and 37 of the same 268 noisy pickups within a second,
    ``winjax.bench.pickups``)."""
    ids, c = env.scene.ids, env.consts
    q = phys.qpos[jnp.array(ids.arm_qpos)]
    pos, rot = _tool_frame(env, q)
    quat = jnp.array([1.0, 0.0, 0.0, 0.0], q.dtype)
    for i in range(len(c.chain_quat)):
        quat = geometry.quat_mul(quat, jnp.asarray(c.chain_quat[i], q.dtype))
        if i < len(q):
            turn = jnp.stack(
                [jnp.cos(q[i] / 2), jnp.zeros_like(q[i]), jnp.zeros_like(q[i]), jnp.sin(q[i] / 2)]
            )
            quat = geometry.quat_mul(quat, turn)
    wquat = phys.qpos[ids.window_qpos + 3 : ids.window_qpos + 7]
    wpos = phys.qpos[ids.window_qpos : ids.window_qpos + 3]
    rel_quat = geometry.quat_mul(geometry.quat_conj(quat), wquat / jnp.linalg.norm(wquat))
    return _f32(jnp.concatenate([rot.T @ (wpos - pos), rel_quat]))


def observe(env: Env, phys) -> jax.Array:
    """The observation of a physics state: the paper's 21 numbers (or a variant, `EnvConfig.observation`)."""
    ids = env.scene.ids
    q = phys.qpos[jnp.array(ids.arm_qpos)]
    wq = phys.qpos[ids.window_qpos : ids.window_qpos + 7]
    tgt = jnp.concatenate([phys.mocap_pos[ids.target_mocap], phys.mocap_quat[ids.target_mocap]])
    obs = jnp.concatenate([q, wq, tgt])
    if env.config.observation == "targets":
        # The actions move the servo targets, not the joints: without them the arm's lag is hidden.
        obs = jnp.concatenate([obs, phys.ctrl[: len(ids.arm_qpos)]])
    if env.config.observation == "rich":
        ee = tool_position(env, q)
        qd = phys.qvel[jnp.array(ids.arm_dof)]
        grasped = jnp.any(phys.eq_active[jnp.array(ids.weld_eqs)]).astype(obs.dtype)[None]
        obs = jnp.concatenate([obs, qd, ee, _grasp_point(env, phys) - ee, tgt[:3] - wq[:3], grasped])
    return _f32(obs)


def tool_position(env: Env, q: jax.Array) -> jax.Array:
    """The tool-face site's world position at joint angles ``q`` [7] (forward kinematics).

    The observation reads this instead of the ``ee_pos`` sensor: sensors are only computed inside a
    physics step, so a fresh start (reset, auto-reset, a demo state) would show a stale or zero tool,
    and a step's sensors lag its qpos by a substep. This is a function of the qpos alone.
    """
    # Rotation matrices, not quaternions: a chain of quaternion products is pathologically slow on
    # XLA:CPU without --xla_cpu_use_fusion_emitters=false (6 ms against 0.2 ms for 64 envs).
    pos, rot = _tool_frame(env, q)
    return pos + rot @ jnp.asarray(env.consts.ee_offset, q.dtype)


def _tool_frame(env: Env, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The tool body's world position [3] and rotation matrix [3, 3] at joint angles ``q``."""
    c = env.consts
    pos, rot = jnp.zeros(3, q.dtype), jnp.eye(3, dtype=q.dtype)
    for i in range(len(c.chain_pos)):
        pos = pos + rot @ jnp.asarray(c.chain_pos[i], q.dtype)
        rot = rot @ jnp.asarray(c.chain_rot[i], q.dtype)
        if i < len(q):  # the tool (last) is fixed to link 7
            cos, sin = jnp.cos(q[i]), jnp.sin(q[i])
            rot = jnp.stack(
                [cos * rot[:, 0] + sin * rot[:, 1], cos * rot[:, 1] - sin * rot[:, 0], rot[:, 2]], 1
            )
    return pos, rot


def _grasp_point(env: Env, phys) -> jax.Array:
    ids, c = env.scene.ids, env.consts
    wpos = phys.qpos[ids.window_qpos : ids.window_qpos + 3]
    wquat = phys.qpos[ids.window_qpos + 3 : ids.window_qpos + 7]
    return wpos + geometry.quat_rotate(wquat, jnp.array([0.0, 0.0, c.window_half[2]], wpos.dtype))


def window_target_error(env: Env, phys) -> tuple[jax.Array, jax.Array]:
    """The window's offset from the target (window minus target position, [3]) and the angle between
    their poses up to the panel's symmetry [rad]: what the installation test compares."""
    ids = env.scene.ids
    wpos = phys.qpos[ids.window_qpos : ids.window_qpos + 3]
    wquat = phys.qpos[ids.window_qpos + 3 : ids.window_qpos + 7]
    tpos, tquat = phys.mocap_pos[ids.target_mocap], phys.mocap_quat[ids.target_mocap]
    return wpos - tpos, geometry.panel_angle(wquat, tquat)


def arm_window_distance(env: Env, phys) -> jax.Array:
    """Signed distance between the arm (links 1-7 and the base, not the tool) and the window."""
    ids, c = env.scene.ids, env.consts
    sd = phys.sensordata
    lpos = jnp.stack([sd[a : a + 3] for a in ids.sensor_link_pos])
    lquat = jnp.stack([sd[a : a + 4] for a in ids.sensor_link_quat])
    seg_a = lpos + geometry.quat_rotate(lquat, jnp.asarray(c.seg_a, lpos.dtype))
    seg_b = lpos + geometry.quat_rotate(lquat, jnp.asarray(c.seg_b, lpos.dtype))
    base = jnp.asarray(c.base_center, lpos.dtype)[None]
    seg_a = jnp.concatenate([seg_a, base])
    seg_b = jnp.concatenate([seg_b, base])
    wpos = phys.qpos[ids.window_qpos : ids.window_qpos + 3]
    wquat = phys.qpos[ids.window_qpos + 3 : ids.window_qpos + 7]
    wquat = wquat / jnp.linalg.norm(wquat)
    return geometry.capsules_box_distance(
        seg_a, seg_b, jnp.asarray(c.radius, lpos.dtype), wpos, wquat, jnp.asarray(c.window_half, lpos.dtype)
    )


@struct.dataclass
class StartState:
    """The physics state arrays of a fresh start (what a reset writes)."""

    qpos: jax.Array  # [nq]
    qvel: jax.Array  # [nv]
    ctrl: jax.Array  # [nu]
    eq_active: jax.Array  # bool[neq]
    mocap_pos: jax.Array  # [nmocap, 3]
    mocap_quat: jax.Array  # [nmocap, 4]
    # f32[7]: the window's weld pose in the tool frame of a held window (``grasp="hold"``); None: the
    # first grasp weld's pose as built (what a demonstration, recorded with the snap, holds it at).
    grip: jax.Array | None = None


# The fields of a `StartState` that are the physics state's (``grip`` is the task's).
PHYSICS_FIELDS = ("qpos", "qvel", "ctrl", "eq_active", "mocap_pos", "mocap_quat")


def draw_start(env: Env, key: jax.Array) -> StartState:
    """A random start: window and target poses and joint angles jittered around the defaults."""
    cfg, c, ids = env.config, env.consts, env.scene.ids
    k_joint, k_wxy, k_wyaw, k_txyz, k_tyaw = jax.random.split(key, 5)
    u = lambda k, shape, r: jax.random.uniform(k, shape, jnp.float32, -r, r)  # noqa: E731
    q = jnp.clip(_f32(c.start_qpos) + u(k_joint, (7,), cfg.joint_noise), -c.joint_limits, c.joint_limits)
    wpos = _f32(c.window_pos).at[:2].add(u(k_wxy, (2,), cfg.window_xy_range))
    wquat = geometry.quat_mul(geometry.yaw_quat(u(k_wyaw, (), cfg.window_yaw_range)), _f32(c.window_quat))
    tpos = _f32(c.target_pos) + u(k_txyz, (3,), cfg.target_xyz_range)
    tquat = geometry.quat_mul(geometry.yaw_quat(u(k_tyaw, (), cfg.target_yaw_range)), _f32(c.target_quat))

    m = env.scene.mj_model
    qpos = jnp.zeros((m.nq,), jnp.float32).at[jnp.array(ids.arm_qpos)].set(q)
    qpos = qpos.at[ids.window_qpos : ids.window_qpos + 3].set(wpos)
    qpos = qpos.at[ids.window_qpos + 3 : ids.window_qpos + 7].set(wquat)
    mocap_pos = _f32(m.key_mpos[0].reshape(m.nmocap, 3)).at[ids.target_mocap].set(tpos)
    mocap_quat = _f32(m.key_mquat[0].reshape(m.nmocap, 4)).at[ids.target_mocap].set(tquat)
    return StartState(
        qpos=qpos,
        qvel=jnp.zeros((m.nv,), jnp.float32),
        ctrl=q,
        eq_active=jnp.zeros((m.neq,), bool),
        mocap_pos=mocap_pos,
        mocap_quat=mocap_quat,
    )


def state_at(env: Env, start: StartState, key: jax.Array, grasped=False) -> EnvState:
    """The first `EnvState` of an episode that starts at ``start`` (``grasped``: the weld is on)."""
    phys = env.physics.init(
        start.qpos, start.qvel, start.ctrl, start.eq_active, start.mocap_pos, start.mocap_quat
    )
    obs = observe(env, phys)
    false = jnp.zeros((), bool)
    held = jnp.asarray(grasped, bool)
    return EnvState(
        physics=phys,
        obs=obs,
        reward=jnp.zeros((), jnp.float32),
        done=false,
        truncated=false,
        terminal_obs=obs,
        step=jnp.zeros((), jnp.int32),
        task=_task0(env).replace(
            grasped=held,
            picked_reward_given=held,
            grip=_grip0(env) if start.grip is None or env.config.grasp != "hold" else _f32(start.grip),
        ),
        key=key,
        nonfinite=jnp.zeros((), jnp.int32),
    )


def reset(env: Env, key: jax.Array) -> EnvState:
    """A fresh random start (see ``draw_start``) with its observation."""
    key_start, key_next = jax.random.split(key)
    return state_at(env, draw_start(env, key_start), key_next)


def control_target(env: Env, phys, action: jax.Array) -> jax.Array:
    """The servo targets a control step applies: the current ones moved by ``action`` (clipped to
    [-1, 1], NaN read as 0) in units of ``max_delta``, then clipped to the joint limits."""
    c = env.consts
    action = jnp.clip(jnp.nan_to_num(_f32(action)), -1.0, 1.0)
    lim = _f32(c.joint_limits)
    return jnp.clip(phys.ctrl + action * _f32(c.max_delta), -lim, lim)


def step(env: Env, state: EnvState, action: jax.Array) -> EnvState:
    """One control step (``substeps`` physics steps) without auto-reset.

    Args:
      action: f32[7] in [-1, 1]: the change of each joint target in units of its per-step maximum
        (the joint's speed limit times the control period times ``action_scale``).
    """
    cfg, ids = env.config, env.scene.ids
    phys = state.physics
    ctrl = control_target(env, phys, action)
    grasped = state.task.grasped
    with jax.named_scope("env/physics"):
        if cfg.grasp == "hold":
            eq_data = _f32(env.consts.eq_data).at[ids.weld_eqs[0], 3:10].set(state.task.grip)
            new = env.physics.step(phys, ctrl, phys.eq_active, eq_data)
        else:
            new = env.physics.step(phys, ctrl, phys.eq_active)

    with jax.named_scope("env/task"):
        ee = new.sensordata[ids.sensor_ee_pos : ids.sensor_ee_pos + 3]
        grasp_dist = jnp.linalg.norm(ee - _grasp_point(env, new))
        offset, rot_err = window_target_error(env, new)
        pos_err = jnp.linalg.norm(offset)
        collided = arm_window_distance(env, new) < cfg.collision_margin
        picked = ~grasped & (grasp_dist < cfg.pickup_threshold)
        installed = grasped & (pos_err < cfg.install_pos_tol) & (rot_err < cfg.install_rot_tol)
        event = picked | installed | collided
        reward = cfg.pickup_reward * picked + cfg.install_reward * installed + cfg.collision_reward * collided
        reward = jnp.where(event, reward, cfg.step_penalty)
        held = grasped | picked
        potential = -(
            cfg.shaping_ee_to_window * jnp.where(held, 0.0, grasp_dist)
            + cfg.shaping_window_to_target * pos_err
            + cfg.shaping_window_rotation * rot_err
        )
        reward = reward + jnp.where(state.task.has_potential, potential - state.task.potential, 0.0)
        terminated = installed | collided
        steps = state.step + 1
        truncated = (steps >= cfg.max_steps) & ~terminated

    # A weld switches on for the next control step; the window's weight loads the arm then. "snap":
    # the one of the two built-in poses nearer the window's; "hold": the first, at the window's pose.
    weld = jnp.array(ids.weld_eqs)
    grip = state.task.grip
    if cfg.grasp == "hold":
        grip = jnp.where(picked, grip_pose(env, new), grip)
        which = jnp.arange(len(ids.weld_eqs)) == 0
    else:
        tool_quat = new.sensordata[ids.sensor_ee_quat : ids.sensor_ee_quat + 4]
        wquat = new.qpos[ids.window_qpos + 3 : ids.window_qpos + 7]
        rel = geometry.quat_mul(geometry.quat_conj(tool_quat), wquat)
        along = jnp.abs(rel[1]) >= jnp.abs(rel[2])  # |<rel, (0,1,0,0)>| vs |<rel, (0,0,1,0)>|
        which = jnp.stack([along, ~along])
    eq = new.eq_active.at[weld].set(new.eq_active[weld] | (picked & which))
    new = new.replace(eq_active=eq)
    obs = observe(env, new)
    # A non-finite state never reaches the learner: the episode is cut (truncated) at the last finite
    # observation and counted; the auto-reset starts a fresh one.
    finite = jnp.all(jnp.isfinite(new.qpos)) & jnp.all(jnp.isfinite(new.qvel)) & jnp.all(jnp.isfinite(obs))
    obs = jnp.where(finite, obs, state.obs)
    reward = jnp.where(finite, reward, cfg.step_penalty).astype(jnp.float32)
    done = jnp.where(finite, terminated | truncated, True)
    task = TaskState(
        grasped=grasped | picked,
        installed=state.task.installed | installed,
        collided=state.task.collided | collided,
        picked_reward_given=state.task.picked_reward_given | picked,
        potential=jnp.where(finite, potential, 0.0).astype(jnp.float32),
        has_potential=finite,
        grip=grip,
    )
    return EnvState(
        physics=new,
        obs=obs,
        reward=reward,
        done=done,
        truncated=jnp.where(finite, truncated, True),
        terminal_obs=obs,
        step=steps,
        task=task,
        key=state.key,
        nonfinite=state.nonfinite + (~finite).astype(jnp.int32),
    )


def step_autoreset(env: Env, state: EnvState, action: jax.Array) -> EnvState:
    """``step``, then a finished episode restarts from a fresh random start (a new key each time).

    The returned state describes the new episode, with ``done``, ``truncated``, ``reward`` and
    ``terminal_obs`` of the step that ended the old one (see `restart_where`).
    """
    nxt = step(env, state, action)
    key_start, key_next = jax.random.split(nxt.key)
    return restart_where(env, nxt, draw_start(env, key_start), nxt.done).replace(key=key_next)


def restart_where(env: Env, state: EnvState, start, mask: jax.Array) -> EnvState:
    """``state``, or where ``mask`` holds the first state of an episode at ``start`` (a `StartState`).

    Only the arrays a reset writes are selected (``StartState``, plus the time and the solver's warm
    start): the derived fields are recomputed by the next physics step, and not copying them keeps
    this cheap on big batches. ``reward``, ``done``, ``truncated``, ``terminal_obs``, ``key`` and
    ``nonfinite`` stay ``state``'s.
    """
    pick = lambda a, b: jnp.where(mask, a, b)  # noqa: E731
    fields = {f: pick(getattr(start, f), getattr(state.physics, f)) for f in PHYSICS_FIELDS}
    fields["time"] = pick(jnp.zeros_like(state.physics.time), state.physics.time)
    if hasattr(state.physics, "qacc_warmstart"):
        fields["qacc_warmstart"] = pick(
            jnp.zeros_like(state.physics.qacc_warmstart), state.physics.qacc_warmstart
        )
    physics = state.physics.replace(**fields)
    return state.replace(
        physics=physics,
        obs=pick(observe(env, physics), state.obs),
        step=pick(jnp.zeros_like(state.step), state.step),
        task=jax.tree.map(pick, _task0(env), state.task),
    )
