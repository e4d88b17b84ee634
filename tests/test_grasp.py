"""``EnvConfig.grasp="hold"``: a pickup welds the window where the tool met it, each world its own pose."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax.env import EnvConfig, core, make_env, step
from winjax.env.scripted import joint_waypoints, waypoint_actions

FIXED = dict(
    window_xy_range=0.0, window_yaw_range=0.0, target_xyz_range=0.0, target_yaw_range=0.0, joint_noise=0.0
)


def _angle_deg(a, b):
    """Rotation between unit quaternions [..., 4], in degrees."""
    dot = np.abs(np.sum(np.asarray(a) * np.asarray(b), -1))
    return np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _scripted_pickup(env):
    """The state one step after the scripted plan's pickup, and the plan's actions from there."""
    actions = waypoint_actions(
        env.scene, env.scene.config.start_qpos, joint_waypoints(env.scene), env.consts.max_delta
    )
    state = env.reset(jax.random.key(0))
    one = jax.jit(lambda s, a: step(env, s, a))
    for t, a in enumerate(actions):
        state = one(state, jnp.asarray(a))
        if bool(state.task.grasped):
            return state, actions[t + 1 :]
    raise AssertionError("the scripted plan never picked the window up")


@pytest.fixture(scope="module", params=["c", "mjx"])
def held(request):
    env = make_env(EnvConfig(backend=request.param, grasp="hold", **FIXED))
    return env, *_scripted_pickup(env)


def test_snap_keeps_no_grip_in_the_task_state():
    env = make_env(EnvConfig(backend="c", **FIXED))
    assert env.reset(jax.random.key(0)).task.grip is None
    with pytest.raises(ValueError, match="EnvConfig.grasp must be 'snap' or 'hold', got 'glue'"):
        EnvConfig(grasp="glue")


def test_the_pickup_records_where_the_tool_met_the_window(held):
    env, state, _ = held
    np.testing.assert_allclose(state.task.grip, core.grip_pose(env, state.physics), atol=1e-5)
    # The scripted plan meets the window close to the snap's own pose, not exactly at it.
    built = env.consts.eq_data[env.scene.ids.weld_eqs[0], 3:10]
    assert not np.allclose(state.task.grip, built, atol=1e-4)


def test_each_world_holds_its_window_at_its_own_grip(held):
    env, state, actions = held
    # 60 steps on, the window is off the ground. World 1's grip turned 10 degrees about the tool's
    # axis: its weld turns the window there, world 0's keeps it where it was met.
    lift = jax.jit(lambda s, a: jax.lax.scan(lambda s, a: (step(env, s, a), None), s, a)[0])
    state = lift(state, jnp.asarray(actions[:60]))
    turn = np.array([np.cos(np.radians(5)), 0.0, 0.0, np.sin(np.radians(5))], np.float32)
    grip = np.asarray(state.task.grip)
    turned = grip.copy()
    turned[3:] = np.asarray(core.geometry.quat_mul(jnp.asarray(turn), jnp.asarray(grip[3:])))
    both = jax.tree.map(lambda x: jnp.stack([x, x]), state)
    both = both.replace(task=both.task.replace(grip=jnp.stack([grip, turned])))
    run = jax.jit(jax.vmap(lambda s: jax.lax.fori_loop(0, 30, lambda _, s: step(env, s, jnp.zeros(7)), s)))
    out = run(both)
    now = np.asarray(jax.vmap(lambda p: core.grip_pose(env, p))(out.physics))
    # The weld yields about a degree under the window's weight, held off the tool's axis.
    assert _angle_deg(now[0, 3:], grip[3:]) < 2.0
    assert _angle_deg(now[1, 3:], turned[3:]) < 2.0 and _angle_deg(now[1, 3:], grip[3:]) > 8.0
    assert np.abs(now[:, :3] - grip[:3]).max() < 1e-2


def test_a_held_window_stays_where_the_tool_met_it_through_the_carry(held):
    env, state, actions = held
    grip = np.asarray(state.task.grip)

    def body(s, a):
        s = step(env, s, a)
        return s, (core.grip_pose(env, s.physics), s.done)

    _, (poses, done) = jax.jit(lambda s, a: jax.lax.scan(body, s, a))(state, jnp.asarray(actions))
    poses, done = np.asarray(poses), np.asarray(done)
    end = int(np.argmax(done)) if done.any() else len(done)
    assert end > 50
    # The weld yields under the window's weight and the arm's accelerations, by millimetres and a degree.
    assert np.abs(poses[:end, :3] - grip[:3]).max() < 1e-2
    assert _angle_deg(poses[:end, 3:], grip[3:]).max() < 2.0


def test_an_episode_restarted_at_a_pickup_holds_the_window_at_its_grip(held):
    """``start_of`` and ``start_from`` restart an episode at the agent's own pickup (what the reset
    curriculum's ``reset_own`` does): the same physics state, held, at the grip where it was met."""
    env, state, _ = held
    again = env.start_from(env.start_of(state), jax.random.key(1))
    for f in core.PHYSICS_FIELDS:
        np.testing.assert_array_equal(getattr(again.physics, f), getattr(state.physics, f))
    np.testing.assert_array_equal(again.task.grip, state.task.grip)
    assert bool(again.task.grasped) and bool(again.task.picked_reward_given)
    np.testing.assert_allclose(again.obs, state.obs, atol=1e-6)
