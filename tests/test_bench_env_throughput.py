"""The replayed bare-MJX baseline of the env-throughput benchmark does winjax's own physics work, exactly."""

import jax
import numpy as np

from winjax.bench import env_throughput
from winjax.env import EnvConfig, make_env


def test_replay_reproduces_winjax_states():
    # Short episodes, so auto-resets come between some recorded steps.
    env = make_env(EnvConfig(backend="mjx", mjx_impl="jax", max_steps=6))
    batch, steps = 3, 16
    state = env_throughput.start_batch(env, batch)
    recorded = env_throughput.record_workload(env, state, jax.random.key(env_throughput.ACTIONS_KEY), steps)
    assert recorded["qpos"].shape == (steps, batch, env.scene.mj_model.nq)
    _, qpos = env_throughput.replay_fn(env, keep_qpos=True)(state.physics, recorded)
    after, start_next = np.asarray(qpos)[:-1], np.asarray(recorded["qpos"])[1:]
    gap = np.abs(after - start_next).max(-1)  # [steps - 1, batch]
    reset = np.asarray(recorded["time"])[1:] == 0  # a fresh start's clock is 0
    assert reset.any() and (~reset).any()
    # Where no reset came between, each replayed step ends where winjax's next step starts from.
    np.testing.assert_array_equal(gap[~reset], 0.0)
    assert gap[reset].max() > 1e-3  # and the check can tell a different state apart
