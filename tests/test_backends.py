"""MJX against C MuJoCo (the oracle): same start, same controls, same trajectory and task events."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from winjax.env import EnvConfig, make_env, step
from winjax.env.scripted import joint_waypoints, waypoint_actions

FIXED = dict(
    window_xy_range=0.0, window_yaw_range=0.0, target_xyz_range=0.0, target_yaw_range=0.0, joint_noise=0.0
)


def _rollout(env):
    def run(state, actions):
        def body(s, a):
            s = step(env, s, a)
            return s, (s.physics.qpos, s.reward, s.done, s.task.grasped)

        return jax.lax.scan(body, state, actions)[1]

    return jax.jit(run)


@pytest.fixture(scope="module")
def trajectories():
    envs = {b: make_env(EnvConfig(backend=b, **FIXED)) for b in ("c", "mjx")}
    c = envs["c"]
    actions = waypoint_actions(
        c.scene, c.scene.config.start_qpos, joint_waypoints(c.scene), c.consts.max_delta
    )
    actions = jnp.asarray(actions)
    out = {}
    for name, env in envs.items():
        state = env.reset(jax.random.key(0))
        out[name] = jax.tree.map(np.asarray, _rollout(env)(state, actions))
    return out


def test_mjx_matches_c_mujoco(trajectories):
    out = trajectories
    (qc, rc, dc, gc), (qm, rm, dm, gm) = out["c"], out["mjx"]
    # Same events at the same steps: pickup, then installation.
    assert gc.any() and int(np.argmax(gc)) == int(np.argmax(gm))
    assert dc.any() and int(np.argmax(dc)) == int(np.argmax(dm))
    np.testing.assert_array_equal(rc, rm)
    # With 4 solver iterations the two drift apart while the servos saturate during the lift (up to
    # ~0.03 rad) and re-converge once the arm settles.
    err = np.abs(qc[:, :7] - qm[:, :7])
    assert err.max() < 0.05 and err.mean() < 5e-3 and err[-1].max() < 2e-3, (err.max(), err.mean())
    werr = np.linalg.norm(qc[:, 7:10] - qm[:, 7:10], axis=-1)
    assert werr.max() < 0.04 and werr.mean() < 5e-3 and werr[-1] < 2e-3, (werr.max(), werr.mean())
