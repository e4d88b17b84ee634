"""The PyBullet peer (winjax/peers/pybullet.py): its task matches winjax's. Needs the ``peers`` extra."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")
pytest.importorskip("gymnasium")

from winjax.peers import pybullet as peer  # noqa: E402

NO_NOISE = dict(window_xy_range=0, window_yaw_range=0, target_xyz_range=0, target_yaw_range=0, joint_noise=0)


@pytest.fixture
def make():
    envs = []

    def _make(**kw):
        envs.append(peer.PyBulletWindowEnv(**kw))
        return envs[-1]

    yield _make
    for e in envs:
        e.close()


def _phi(info):
    """winjax's shaped potential from a step's info, with `EnvConfig.shaped()`'s weights."""
    from winjax.env.config import EnvConfig

    e = EnvConfig.shaped()
    return -(
        e.shaping_ee_to_window * (0.0 if info["grasped"] else info["grasp_dist"])
        + e.shaping_window_to_target * info["pos_err"]
        + e.shaping_window_rotation * info["rot_err"]
    )


def _move_tool_above_grasp_point(env, height):
    """Sets the joints (resetJointState) to an IK solution with the tool face ``height`` above the grasp point."""
    import pybullet as pb

    gp = env.grasp_point()
    want = gp + np.array([0.0, 0.0, height])
    down = pb.getQuaternionFromEuler([math.pi, 0.0, 0.0])
    aim = want + np.array([0.0, 0.0, peer.FLANGE_Z + peer.TOOL_LENGTH])
    for _ in range(20):
        sol = pb.calculateInverseKinematics(
            env.arm, peer.EE_LINK, aim.tolist(), down, maxNumIterations=200, physicsClientId=env.client
        )
        for j in range(7):
            pb.resetJointState(env.arm, j, sol[j], 0.0, physicsClientId=env.client)
        err = env.tool_position() - want
        if np.linalg.norm(err) < 1e-4:
            break
        aim = aim - err
    env.ctrl = np.array(sol[:7])
    return float(np.linalg.norm(env.tool_position() - gp))


def test_constants_match_winjax():
    from winjax.env.config import EnvConfig
    from winjax.scene import config as sc

    s, e = sc.SceneConfig(), EnvConfig.shaped()
    assert peer.IIWA_VELOCITY_LIMITS == sc.IIWA_VELOCITY_LIMITS
    assert peer.IIWA_JOINT_LIMITS == sc.IIWA_JOINT_LIMITS
    assert peer.IIWA_TORQUE_LIMITS == sc.IIWA_TORQUE_LIMITS
    assert peer.START_QPOS == s.start_qpos
    assert (peer.WINDOW_SIZE, peer.WINDOW_MASS, peer.WINDOW_POS) == (
        s.window_size,
        s.window_mass,
        s.window_pos,
    )
    assert (peer.TARGET_POS, peer.TARGET_QUAT) == (s.target_pos, s.target_quat)
    assert (peer.PHYSICS_DT, peer.CONTROL_DT, peer.SUBSTEPS, peer.TOOL_LENGTH) == (
        s.physics_dt,
        s.control_dt,
        s.substeps,
        s.tool_length,
    )
    assert (peer.PICKUP_THRESHOLD, peer.INSTALL_POS_TOL, peer.INSTALL_ROT_TOL) == (
        e.pickup_threshold,
        e.install_pos_tol,
        e.install_rot_tol,
    )
    assert (peer.PICKUP_REWARD, peer.INSTALL_REWARD, peer.COLLISION_REWARD, peer.STEP_PENALTY) == (
        e.pickup_reward,
        e.install_reward,
        e.collision_reward,
        e.step_penalty,
    )
    assert (peer.WINDOW_XY_RANGE, peer.WINDOW_YAW_RANGE, peer.TARGET_XYZ_RANGE) == (
        e.window_xy_range,
        e.window_yaw_range,
        e.target_xyz_range,
    )
    assert (peer.TARGET_YAW_RANGE, peer.JOINT_NOISE) == (e.target_yaw_range, e.joint_noise)
    assert peer.SHAPING_WEIGHT == e.shaping_ee_to_window
    assert peer.TARGET_SHAPING_WEIGHT == e.shaping_window_to_target
    assert peer.ROTATION_SHAPING_WEIGHT == e.shaping_window_rotation


def test_reset_observation_and_start_pose(make):
    env = make(**NO_NOISE)
    obs, info = env.reset(seed=0)
    assert obs.shape == (21,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[:7], [0, 0, 0, 1.57, 0, -1.57, 0], atol=1e-6)
    np.testing.assert_allclose(obs[7:14], [-0.52, 0, 0.02, 1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(obs[14:], [-0.88, 0, 0.52, 0, 0.70710678, 0, 0.70710678], atol=1e-6)
    assert not (info["installed"] or info["grasped"] or info["collided"])
    # The start pose's tool face is winjax's (same kinematics): above the window, pointing down.
    np.testing.assert_allclose(env.tool_position(), [-0.40036, 0.0, 0.55432], atol=1e-4)

    noisy = make()
    obs, _ = noisy.reset(seed=1)
    assert np.all(np.abs(obs[:7] - np.array(peer.START_QPOS)) <= peer.JOINT_NOISE + 1e-6)
    assert np.all(np.abs(obs[7:9] - np.array(peer.WINDOW_POS[:2])) <= peer.WINDOW_XY_RANGE + 1e-6)
    again, _ = noisy.reset(seed=1)
    np.testing.assert_array_equal(obs, again)


def test_step_penalty_unshaped(make):
    env = make(shaped=False)
    env.reset(seed=0)
    for _ in range(3):
        _, r, term, trunc, info = env.step(np.zeros(7, np.float32))
        assert r == pytest.approx(-1.0 / 3000.0) and not (term or trunc)
        assert info["task_reward"] == r and not (info["grasped"] or info["collided"])


def test_pickup_weld_and_installation(make):
    env = make(shaped=False)
    env.reset(seed=3)
    assert 0.04 < _move_tool_above_grasp_point(env, 0.05) < 0.06  # inside the 0.10 m threshold
    _, r, term, _, info = env.step(np.zeros(7))
    assert info["picked"] and info["grasped"] and r == 1.0 and not term
    for _ in range(20):  # the fixed constraint pulls the grasp point onto the tool face
        _, r, _, _, info = env.step(np.zeros(7))
    assert r == pytest.approx(-1.0 / 3000.0) and not info["picked"]
    assert np.linalg.norm(env.tool_position() - env.grasp_point()) < 2e-3
    # winjax's target is where the held window sits at q = (0, -0.69, 0, 1.33, 0, 0.44, 0).
    goal = np.array([0.0, -0.69, 0.0, 1.33, 0.0, 0.44, 0.0])
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.clip((goal - env.ctrl) / env.max_delta, -1, 1))
        if term or trunc:
            break
    assert term and info["installed"] and not info["collided"] and r == 2.0


def test_pickup_not_beyond_threshold(make):
    env = make(shaped=False)
    env.reset(seed=3)
    assert 0.14 < _move_tool_above_grasp_point(env, 0.15) < 0.16
    _, r, _, _, info = env.step(np.zeros(7))
    assert not info["grasped"] and r == pytest.approx(-1.0 / 3000.0)


def test_arm_window_contact_is_a_collision(make):
    import pybullet as pb

    env = make(shaped=False, **NO_NOISE)
    env.reset(seed=0)
    elbow = pb.getLinkState(env.arm, 3, physicsClientId=env.client)[4]  # link 4, far from the tool
    pb.resetBasePositionAndOrientation(env.window, elbow, [0, 0, 0, 1], physicsClientId=env.client)
    _, r, term, trunc, info = env.step(np.zeros(7))
    assert info["collided"] and term and not trunc and r == -1.0


def test_random_episode_truncates_at_max_steps(make):
    env = make(max_steps=200)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps, trunc = 0, False
    while not trunc and steps < 300:
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 7))
        steps += 1
        assert not term
    assert steps == 200 and trunc and not info["installed"]


def test_shaping_telescopes(make):
    shaped, plain = make(shaped=True), make(shaped=False)
    shaped.reset(seed=5)
    plain.reset(seed=5)
    rng = np.random.default_rng(1)
    extra, infos = [], []
    for _ in range(60):
        a = rng.uniform(-1, 1, 7)
        _, rs, *_, info_s = shaped.step(a)
        _, rp, *_, info_p = plain.step(a)
        assert info_s["task_reward"] == rp  # the same physics and paper reward
        extra.append(rs - rp)
        infos.append(info_s)
    assert extra[0] == 0.0  # as winjax: the first step has no previous potential
    np.testing.assert_allclose(sum(extra), _phi(infos[-1]) - _phi(infos[0]), atol=1e-9)
    assert abs(sum(extra)) > 1e-3  # the arm moved: the test is not vacuous
