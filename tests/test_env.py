"""The window task on the C MuJoCo backend: rewards, endings, auto-reset, NaN guard, compile count."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax.env import EnvConfig, make_env, step
from winjax.env.scripted import joint_waypoints, waypoint_actions
from winjax.scene.config import SceneConfig

STEP = np.float32(-1 / 3000)
FIXED = dict(
    window_xy_range=0.0, window_yaw_range=0.0, target_xyz_range=0.0, target_yaw_range=0.0, joint_noise=0.0
)


@pytest.fixture(scope="package")
def c_env():
    return make_env(EnvConfig(backend="c", **FIXED))


@pytest.fixture(scope="package")
def c_rollout(c_env):
    """One compiled program: a scanned rollout of raw (non-resetting) steps."""

    def run(state, actions):
        def body(s, a):
            s = step(c_env, s, a)
            return s, (s.reward, s.done, s.truncated, s.task.grasped, s.obs)

        return jax.lax.scan(body, state, actions)

    return jax.jit(run)


def scripted_actions(env):
    wps = joint_waypoints(env.scene)
    return waypoint_actions(env.scene, env.scene.config.start_qpos, wps, env.consts.max_delta)


def test_scripted_pickup_then_installation(c_env, c_rollout):
    state = c_env.reset(jax.random.key(0))
    actions = scripted_actions(c_env)
    final, (reward, done, truncated, grasped, _) = c_rollout(state, jnp.asarray(actions))
    reward, done, grasped = map(np.asarray, (reward, done, grasped))
    end = int(np.argmax(done))
    assert done.any(), "the scripted plan never finished the task"
    events = {int(t): float(reward[t]) for t in np.nonzero(reward != STEP)[0] if t <= end}
    pick = int(np.argmax(grasped))
    assert events == {pick: 1.0, end: 2.0}, events
    assert pick < end and not bool(np.asarray(truncated)[end])
    # Exactly the paper's return: +1 +2 and -1/3000 for every other step.
    np.testing.assert_allclose(reward[: end + 1].sum(), 3.0 + (end - 1) * STEP, rtol=1e-5)
    assert bool(final.task.installed[end] if final.task.installed.ndim else final.task.installed)


def test_arm_loaded_by_window_holds_pose(c_env, c_rollout):
    """Servos + gravity compensation keep the tool within 2 cm of where it was with 8 kg on it."""
    state = c_env.reset(jax.random.key(0))
    actions = scripted_actions(c_env)
    pick_done = 140  # after the lift waypoint: window held up in the air
    mid, _ = c_rollout(state, jnp.asarray(actions[:pick_done]))
    assert bool(mid.task.grasped)
    held, _ = c_rollout(mid, jnp.zeros((120, 7), jnp.float32))
    m = c_env.scene.mj_model
    import mujoco

    d = mujoco.MjData(m)

    def tool_at(q):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        return d.site_xpos[c_env.scene.ids.ee_site].copy()

    # Tracking error: where the tool is against where the joint targets put it.
    err = np.linalg.norm(tool_at(np.asarray(held.physics.qpos[:7])) - tool_at(np.asarray(held.physics.ctrl)))
    assert err < 0.02, f"the arm sags {err:.3f} m under the window"
    wz = float(held.physics.qpos[c_env.scene.ids.window_qpos + 2])
    assert wz > 0.3, f"the window should hang from the tool, found at z = {wz:.3f}"


def test_collision_ends_episode_with_minus_one():
    # A window placed under the arm's base: the arm touches it at once.
    env = make_env(EnvConfig(backend="c", scene=SceneConfig(window_pos=(-0.42, 0.0, 0.02)), **FIXED))
    s = jax.jit(lambda st, a: step(env, st, a))(env.reset(jax.random.key(0)), jnp.zeros(7))
    assert float(s.reward) == -1.0 and bool(s.done) and not bool(s.truncated) and bool(s.task.collided)


def test_truncation_at_max_steps(c_rollout, c_env):
    env = dataclasses.replace(c_env, config=dataclasses.replace(c_env.config, max_steps=5))
    state = env.reset(jax.random.key(0))
    run = jax.jit(
        lambda st, a: jax.lax.scan(
            lambda s, x: (step(env, s, x), (step(env, s, x).done, step(env, s, x).truncated)), st, a
        )
    )
    _, (done, trunc) = run(state, jnp.zeros((6, 7)))
    assert np.asarray(done)[:5].tolist() == [False] * 4 + [True]
    assert bool(np.asarray(trunc)[4])


def test_autoreset_fresh_starts_and_terminal_obs():
    env = make_env(EnvConfig(backend="c", max_steps=3))
    keys = jax.random.split(jax.random.key(1), 4)
    state = jax.vmap(env.reset)(keys)
    stepper = jax.jit(jax.vmap(env.step))
    starts = [np.asarray(state.obs)]
    for _ in range(3):
        prev = state
        state = stepper(state, jnp.ones((4, 7)) * 0.5)
    assert np.asarray(state.done).all() and np.asarray(state.truncated).all()
    # The terminal observation is where the finished episode ended, the obs is a new start.
    ended = stepper(prev, jnp.ones((4, 7)) * 0.5)
    np.testing.assert_allclose(np.asarray(ended.terminal_obs), np.asarray(state.terminal_obs))
    assert not np.allclose(np.asarray(state.obs), np.asarray(state.terminal_obs))
    assert np.asarray(state.step).tolist() == [0] * 4
    starts.append(np.asarray(state.obs))
    # Fresh random starts: differ across envs and from the first episode's starts.
    assert not np.allclose(starts[0], starts[1])
    assert len({tuple(np.round(o[7:9], 5)) for o in starts[1]}) == 4


def test_rich_observation_tool_position_is_right_at_fresh_and_auto_reset_starts():
    """The tool position is forward kinematics of the qpos: MuJoCo's own site position at every start."""
    import mujoco

    env = make_env(EnvConfig(backend="c", observation="rich", max_steps=2, nthread=1))
    m, ids = env.scene.mj_model, env.scene.ids
    state = jax.vmap(env.reset)(jax.random.split(jax.random.key(4), 2))
    stepper = jax.jit(jax.vmap(env.step))
    snaps = [state]
    for _ in range(2):
        state = stepper(state, jnp.ones((2, 7)) * 0.7)
        snaps.append(state)
    assert np.asarray(snaps[-1].step).tolist() == [0, 0]  # the last snapshot is an auto-reset start
    d = mujoco.MjData(m)
    for snap in snaps:
        for b in range(2):
            d.qpos[:] = np.asarray(snap.physics.qpos[b])
            mujoco.mj_kinematics(m, d)
            obs = np.asarray(snap.obs[b])
            np.testing.assert_allclose(obs[28:31], d.site_xpos[ids.ee_site], atol=2e-5)
            np.testing.assert_allclose(obs[31:34], d.site_xpos[ids.grasp_site] - obs[28:31], atol=2e-5)


def test_vary_target_moves_only_the_target_within_the_tasks_ranges():
    """Scale 0 is the start as it is, bit for bit; scale 1 moves the target within the task's own
    ranges around the start's, and nothing else."""
    from winjax.env.core import draw_start

    env = make_env(EnvConfig(backend="c", nthread=1))
    ids = env.scene.ids
    start = draw_start(env, jax.random.key(0))
    keys = jax.random.split(jax.random.key(1), 64)
    vary = jax.jit(jax.vmap(env.vary_target, in_axes=(None, 0, None)))
    same = vary(start, keys, 0.0)
    for name in ("qpos", "qvel", "ctrl", "eq_active", "mocap_pos", "mocap_quat"):
        np.testing.assert_array_equal(np.asarray(getattr(same, name))[3], np.asarray(getattr(start, name)))
    moved = vary(start, keys, 1.0)
    shift = np.asarray(moved.mocap_pos[:, ids.target_mocap] - start.mocap_pos[ids.target_mocap])
    assert np.abs(shift).max() <= env.config.target_xyz_range + 1e-6 and np.abs(shift).max() > 0.01
    dots = np.abs(
        np.asarray(moved.mocap_quat[:, ids.target_mocap]) @ np.asarray(start.mocap_quat[ids.target_mocap])
    )
    turn = 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))
    assert turn.max() <= env.config.target_yaw_range + 1e-3 and turn.max() > 0.02
    np.testing.assert_array_equal(
        np.asarray(moved.qpos), np.broadcast_to(np.asarray(start.qpos), moved.qpos.shape)
    )
    others = np.array([i for i in range(start.mocap_pos.shape[0]) if i != ids.target_mocap])
    np.testing.assert_array_equal(
        np.asarray(moved.mocap_pos[:, others]),
        np.broadcast_to(np.asarray(start.mocap_pos[others]), moved.mocap_pos[:, others].shape),
    )


def test_vary_window_moves_only_a_resting_window_within_the_tasks_ranges():
    """Scale 0 is the start as it is, bit for bit; scale 1 moves a resting window's xy and yaw within
    the task's own ranges around the start's and nothing else; a start that holds it stays as it is."""
    from winjax.env.core import draw_start

    env = make_env(EnvConfig(backend="c", nthread=1))
    ids, at = env.scene.ids, env.scene.ids.window_qpos
    start = draw_start(env, jax.random.key(0))
    keys = jax.random.split(jax.random.key(1), 64)
    vary = jax.jit(jax.vmap(env.vary_window, in_axes=(None, 0, None)))
    fields = ("qpos", "qvel", "ctrl", "eq_active", "mocap_pos", "mocap_quat")
    same = vary(start, keys, 0.0)
    for name in fields:
        np.testing.assert_array_equal(np.asarray(getattr(same, name))[3], np.asarray(getattr(start, name)))
    moved = vary(start, keys, 1.0)
    q0, q = np.asarray(start.qpos), np.asarray(moved.qpos)
    shift = q[:, at : at + 3] - q0[at : at + 3]
    assert np.abs(shift[:, :2]).max() <= env.config.window_xy_range + 1e-6
    assert np.abs(shift[:, :2]).max() > 0.01 and np.abs(shift[:, 2]).max() == 0.0
    dots = np.abs(q[:, at + 3 : at + 7] @ q0[at + 3 : at + 7])
    turn = 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))
    assert turn.max() <= env.config.window_yaw_range + 1e-3 and turn.max() > 0.02
    others = np.setdiff1d(np.arange(q0.shape[0]), np.arange(at, at + 7))
    np.testing.assert_array_equal(q[:, others], np.broadcast_to(q0[others], (64, others.size)))
    held = start.replace(eq_active=start.eq_active.at[ids.weld_eqs[0]].set(True))
    np.testing.assert_array_equal(np.asarray(vary(held, keys, 1.0).qpos)[5], q0)


def test_toward_task_moves_a_start_to_the_tasks_own_draw():
    """Width 0 (or a held window) is the start as it is and width 1 the task's own draw from the same
    key, bit for bit; between them joints, window and target lie on the way, quaternions unit."""
    from winjax.env.core import draw_start

    env = make_env(EnvConfig(backend="c", nthread=1))
    ids, at = env.scene.ids, env.scene.ids.window_qpos
    start = draw_start(env, jax.random.key(0))
    start = start.replace(qvel=start.qvel + 0.1)  # mid-motion, as a demonstration's state is
    key = jax.random.key(1)
    toward = jax.jit(env.toward_task)
    fields = ("qpos", "qvel", "ctrl", "eq_active", "mocap_pos", "mocap_quat")
    same, task, drawn = toward(start, key, 0.0), toward(start, key, 1.0), draw_start(env, key)
    held = start.replace(eq_active=start.eq_active.at[ids.weld_eqs[0]].set(True))
    for name in fields:
        np.testing.assert_array_equal(np.asarray(getattr(same, name)), np.asarray(getattr(start, name)))
        np.testing.assert_array_equal(np.asarray(getattr(task, name)), np.asarray(getattr(drawn, name)))
        np.testing.assert_array_equal(
            np.asarray(getattr(toward(held, key, 0.5), name)), np.asarray(getattr(held, name))
        )
    half = toward(start, key, 0.5)
    mid = lambda a, b: (np.asarray(a) + np.asarray(b)) / 2  # noqa: E731
    arm = np.asarray(ids.arm_qpos)
    np.testing.assert_allclose(np.asarray(half.qpos)[arm], mid(start.qpos, drawn.qpos)[arm], atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(half.qpos)[at : at + 3], mid(start.qpos, drawn.qpos)[at : at + 3], atol=1e-6
    )
    np.testing.assert_allclose(np.asarray(half.qvel), mid(start.qvel, drawn.qvel), atol=1e-6)
    np.testing.assert_allclose(np.asarray(half.ctrl), mid(start.ctrl, drawn.ctrl), atol=1e-6)
    t = ids.target_mocap
    np.testing.assert_allclose(
        np.asarray(half.mocap_pos)[t], mid(start.mocap_pos, drawn.mocap_pos)[t], atol=1e-6
    )
    for q, q0, q1 in (
        (half.qpos[at + 3 : at + 7], start.qpos[at + 3 : at + 7], drawn.qpos[at + 3 : at + 7]),
        (half.mocap_quat[t], start.mocap_quat[t], drawn.mocap_quat[t]),
    ):
        q, q0, q1 = (np.asarray(x, float) for x in (q, q0, q1))
        assert abs(np.linalg.norm(q) - 1.0) < 1e-6
        # Halfway along the turn: as far from either end.
        assert abs(abs(q @ q0) - abs(q @ q1)) < 1e-5 and abs(q @ q0) >= abs(q0 @ q1) - 1e-6


def test_restart_where_puts_masked_envs_back_at_their_start():
    """The eval's parking: masked envs get the start's physics, step 0 and fresh flags; others keep all."""
    from winjax.env.core import restart_where

    env = make_env(EnvConfig(backend="c", max_steps=50, collision_margin=10.0, nthread=1))
    first = jax.vmap(env.reset)(jax.random.split(jax.random.key(2), 2))
    moved = jax.jit(jax.vmap(lambda s, a: step(env, s, a)))(first, jnp.ones((2, 7)))
    assert np.asarray(moved.task.collided).all() and np.asarray(moved.step).tolist() == [1, 1]
    mask = jnp.array([True, False])
    out = jax.jit(jax.vmap(lambda s, f, m: restart_where(env, s, f.physics, m)))(moved, first, mask)
    np.testing.assert_array_equal(np.asarray(out.physics.qpos[0]), np.asarray(first.physics.qpos[0]))
    np.testing.assert_array_equal(np.asarray(out.obs[0]), np.asarray(first.obs[0]))
    np.testing.assert_array_equal(np.asarray(out.physics.qpos[1]), np.asarray(moved.physics.qpos[1]))
    assert np.asarray(out.step).tolist() == [0, 1]
    assert np.asarray(out.task.collided).tolist() == [False, True]
    # What describes the step just taken stays: the reward and done of the ended episode.
    np.testing.assert_array_equal(np.asarray(out.reward), np.asarray(moved.reward))
    assert np.asarray(out.done).all()


def test_nan_physics_is_reset_and_counted():
    env = make_env(EnvConfig(backend="c"))
    state = env.reset(jax.random.key(2))
    bad = state.replace(physics=state.physics.replace(qvel=state.physics.qvel.at[0].set(jnp.nan)))
    out = jax.jit(env.step)(bad, jnp.zeros(7))
    assert bool(out.done) and bool(out.truncated) and int(out.nonfinite) == 1
    for leaf in jax.tree.leaves(out):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.isfinite(np.asarray(leaf)).all()


def test_one_compile_serves_all_steps(c_env):
    stepper = jax.jit(jax.vmap(c_env.step))
    state = jax.vmap(c_env.reset)(jax.random.split(jax.random.key(3), 2))
    for t in range(5):
        state = stepper(state, jnp.full((2, 7), 0.1 * t, jnp.float32))
    assert stepper._cache_size() == 1


def test_random_starts_are_clear_of_the_arm_and_frame():
    """No start state touches: the window stays off the arm, the base and the wall's sill."""
    import mujoco

    env = make_env(EnvConfig(backend="c"))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(7), 64))
    m = env.scene.mj_model
    d = mujoco.MjData(m)
    ids = env.scene.ids
    others = [
        g
        for g in range(m.ngeom)
        if (m.geom_contype[g] or m.geom_conaffinity[g])
        and g != ids.window_geom
        and mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) != "ground"
    ]
    fromto = np.zeros(6)
    for i in range(64):
        d.qpos[:] = np.asarray(states.physics.qpos[i])
        d.mocap_pos[:] = np.asarray(states.physics.mocap_pos[i])
        d.mocap_quat[:] = np.asarray(states.physics.mocap_quat[i])
        mujoco.mj_forward(m, d)
        gap = min(mujoco.mj_geomDistance(m, d, ids.window_geom, g, 0.5, fromto) for g in others)
        assert gap > 0.005, f"start {i}: the window is {gap:.3f} m from another geom"


def test_potential_shaping_telescopes_and_is_off_by_default(c_env, c_rollout):
    """Shaping adds phi(s') - phi(s): summed over an episode it is phi(end) - phi(first step)."""
    shaped = make_env(EnvConfig.shaped(backend="c", **FIXED))

    def run(env):
        def body(s, a):
            s = step(env, s, a)
            return s, (s.reward, s.task.potential)

        return jax.jit(lambda st, a: jax.lax.scan(body, st, a)[1])

    actions = jnp.asarray(scripted_actions(c_env)[:120])
    r_sparse, _ = run(c_env)(c_env.reset(jax.random.key(0)), actions)
    r_shaped, phi = run(shaped)(shaped.reset(jax.random.key(0)), actions)
    r_sparse, r_shaped, phi = map(np.asarray, (r_sparse, r_shaped, phi))
    assert set(r_sparse.tolist()) <= {float(STEP), 1.0}
    extra = r_shaped - r_sparse
    assert extra[0] == 0.0 and abs(extra.sum() - (phi[-1] - phi[0])) < 1e-4
    assert extra[1:40].sum() > 0.1  # approaching the window is rewarded


def test_rotation_shaping_is_continuous_through_pickup(c_env):
    """phi = -w_rot * (window-to-target angle) from the start: constant while the window lies (about
    -pi/2: flat against an upright opening), no jump at pickup (a drop there would punish picking up),
    and above -install_rot_tol when the scripted plan installs."""
    env = make_env(EnvConfig(backend="c", shaping_window_rotation=1.0, **FIXED))

    def body(s, a):
        s = step(env, s, a)
        return s, (s.reward, s.task.potential, s.task.grasped, s.done)

    actions = jnp.asarray(scripted_actions(c_env))
    _, out = jax.jit(lambda st, a: jax.lax.scan(body, st, a))(env.reset(jax.random.key(0)), actions)
    reward, phi, grasped, done = map(np.asarray, out)
    end, pick = int(np.argmax(done)), int(np.argmax(grasped))
    assert done.any() and 0 < pick < end
    assert np.all(np.abs(phi[: pick + 1] - phi[0]) < 2e-3) and -1.8 < phi[0] < -1.3, phi[: pick + 1]
    assert -env.config.install_rot_tol < phi[end] < 0.0
    # The first step counts no shaping (there is no phi(s) before it); the rest telescope.
    sparse = np.where(np.isin(np.arange(len(reward)), [pick, end]), [0.0], STEP)
    sparse[pick], sparse[end] = 1.0, 2.0
    extra = reward[: end + 1] - sparse[: end + 1]
    assert abs(extra[1:].sum() - (phi[end] - phi[0])) < 1e-4 and extra[pick] < 0.01


def test_env_config_names_a_bad_field():
    with pytest.raises(
        ValueError, match=r"EnvConfig.warp_graph_mode must be None or one of .*WARP_STAGED.*'warp'"
    ):
        EnvConfig(warp_graph_mode="warp")
    with pytest.raises(ValueError, match=r"EnvConfig.pickup_threshold must be a finite number > 0, got -0.1"):
        EnvConfig(pickup_threshold=-0.1)
    assert EnvConfig(warp_graph_mode="WARP_STAGED").warp_graph_mode == "WARP_STAGED"
    with pytest.raises(ValueError, match=r"EnvConfig.warp_njmax must be None or an integer >= 1, got 0"):
        EnvConfig(warp_njmax=0)
    with pytest.raises(ValueError, match=r"EnvConfig.warp_naconmax must be None or an integer >= 1, got 2.5"):
        EnvConfig(warp_naconmax=2.5)
    assert EnvConfig().warp_njmax is None  # winjax's WARP_NJMAX rows, not Warp's 64


def test_a_warp_batch_needs_a_sized_contact_buffer():
    from winjax.env.config import WARP_CONTACTS_PER_ENV, check_warp_sized, warp_sized_for

    warp = EnvConfig(backend="mjx", mjx_impl="warp")
    sized = warp_sized_for(warp, 4096)
    assert sized.warp_naconmax == WARP_CONTACTS_PER_ENV * 4096
    assert warp_sized_for(sized, 8).warp_naconmax == sized.warp_naconmax  # a size already set stays
    assert warp_sized_for(EnvConfig(backend="c"), 4096).warp_naconmax is None
    with pytest.raises(ValueError, match=r"train: EnvConfig.warp_naconmax is None for 4096 MJX Warp worlds"):
        check_warp_sized(warp, 4096)
    check_warp_sized(sized, 4096)
    check_warp_sized(warp, 1)  # Warp's default is one world's
    check_warp_sized(EnvConfig(backend="mjx"), 4096)  # MJX's JAX implementation sizes itself


def test_the_worlds_a_run_steps_are_its_seeds_batch_or_evals_whichever_is_larger():
    from winjax.ppo.run_config import RunConfig

    run = RunConfig(seeds=3, eval_episodes=16)
    assert run.worlds(128) == 3 * 128 and run.worlds(4) == 3 * 16
    assert run.worlds(128, seeds=5) == 5 * 128  # stacked hyperparameters count their own seeds


def test_closest_approach_of_the_scripted_plan_and_of_standing_still(c_env):
    from winjax.env import diagnostics

    actions = jnp.asarray(scripted_actions(c_env))

    def run(plan):
        def act(state):
            return jnp.where(plan, actions[jnp.minimum(state.step, actions.shape[0] - 1)], 0.0)

        return diagnostics.closest_approach(c_env, act, jax.random.key(0), 200)

    both = jax.jit(jax.vmap(run))(jnp.array([True, False]))
    plan, still = (diagnostics.summary(jax.tree.map(lambda x, i=i: x[i : i + 1], both)) for i in (0, 1))
    cfg = c_env.config
    assert plan["pickup_rate"] == 1.0 and plan["success_rate"] == 1.0 and plan["collision_rate"] == 0.0
    assert plan["closest_pos_err_m"] < cfg.install_pos_tol
    assert plan["angle_at_closest_deg"] < np.degrees(cfg.install_rot_tol)
    assert plan["min_angle_deg"] <= plan["angle_at_closest_deg"]
    np.testing.assert_allclose(
        np.linalg.norm(plan["offset_at_closest_m"]), plan["closest_pos_err_m"], atol=1e-3
    )
    assert len(plan["qpos_at_closest"]) == 7
    # Never holding the window: no closest approach to report.
    assert still["pickup_rate"] == 0.0 and still["success_rate"] == 0.0
    assert still["closest_pos_err_m"] is None and still["offset_at_closest_m"] is None
    assert not bool(both.grasped[1]) and bool(jnp.isinf(both.pos_err[1]))


def test_c_backend_callbacks_agree_and_bad_one_is_refused(c_env):
    """buffer_callback (the default, results written into XLA's buffers) and pure_callback step a
    vmapped batch to the same states, bit for bit; an unknown callback is refused by name."""
    from winjax.physics.cmujoco import CPhysics

    assert c_env.physics.callback == "buffer"
    pure = dataclasses.replace(c_env, physics=dataclasses.replace(c_env.physics, callback="pure"))
    keys = jax.random.split(jax.random.key(5), 3)
    actions = jax.random.uniform(jax.random.key(6), (12, 3, 7), minval=-1.0, maxval=1.0)

    def run(env):
        def body(s, a):
            s = jax.vmap(lambda s, a: step(env, s, a))(s, a)
            return s, (s.physics.qpos, s.physics.sensordata, s.physics.time, s.reward)

        return jax.jit(lambda k, a: jax.lax.scan(body, jax.vmap(env.reset)(k), a)[1])(keys, actions)

    for x, y in zip(run(c_env), run(pure), strict=True):
        assert np.all(np.isfinite(np.asarray(x)))
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    with pytest.raises(ValueError, match="callback must be 'buffer' or 'pure', got 'ffi'"):
        CPhysics.create(c_env.scene.mj_model, 4, 1, callback="ffi")
