"""The pickup probe on one demonstration with almost no noise: it must find the demonstration's own pickup."""

import numpy as np

from winjax.bench import pickups


def test_a_near_exact_replay_picks_up_with_the_demos_weld_and_does_not_collide():
    (row,) = pickups.probe(sigma=1e-5, back=8, after=5, envs=2, episodes=[0])
    assert row["demo"] == 0 and 0 < row["pickup_step"] < row["demo_steps"]
    assert row["picked"] == 2 and row["same_weld"] == 2
    assert row["collided_before_pickup"] == 0 and row["collided_after_pickup"] == 0
    assert row["demo_collides_after_pickup"] is False
    assert row["joint_distance_at_pickup_median"] < 1e-2
    assert row["demo_installs"] is True and row["grip_offset_median"] is None  # the snap keeps no grip
    text = pickups.report([row], 5)
    assert "all: 2 pickups, 2 with the demonstration's weld, 0 collided within 5 steps" in text


def test_the_welds_turn_is_zero_at_the_welded_pose_and_a_right_angle_a_quarter_turn_away():
    import mujoco

    from winjax.env import EnvConfig, make_env

    env = make_env(EnvConfig.paper(backend="c"))
    ids, m = env.scene.ids, env.scene.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    tool = d.sensordata[ids.sensor_ee_quat : ids.sensor_ee_quat + 4].copy()
    w = ids.window_qpos + 3
    # The window turned a half turn about the tool's x: the first weld's own pose, nothing to turn.
    half_x = np.array([0.0, 1.0, 0.0, 0.0])
    mujoco.mju_mulQuat(d.qpos[w : w + 4], tool, half_x)
    assert abs(float(pickups.snap_angle(env, pickups._forward(env, d.qpos)))) < 1e-3
    # A further quarter turn about the tool's z is 90 degrees from either weld.
    quarter_z = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    q = np.empty(4)
    mujoco.mju_mulQuat(q, half_x, quarter_z)
    mujoco.mju_mulQuat(d.qpos[w : w + 4], tool, q)
    assert abs(float(pickups.snap_angle(env, pickups._forward(env, d.qpos))) - 90.0) < 1e-2
