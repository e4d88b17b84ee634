"""brax's PPO trains the window task through the adapter (tiny run on the C backend)."""

import functools

import jax
import numpy as np

from winjax.env import EnvConfig, make_env
from winjax.env.brax_adapter import BraxWindowEnv, install_brax_jax_shim


def test_brax_ppo_runs_on_adapter():
    install_brax_jax_shim()
    from brax.training.agents.ppo import train as brax_ppo

    env = BraxWindowEnv(make_env(EnvConfig(backend="c", max_steps=20)))
    state = jax.jit(env.reset)(jax.random.key(0))
    assert state.obs.shape == (21,)
    progress = []
    train = functools.partial(
        brax_ppo.train,
        num_timesteps=2 * 8 * 4 * 2,
        episode_length=20,
        num_envs=8,
        batch_size=8,
        num_minibatches=2,
        unroll_length=4,
        num_updates_per_batch=1,
        num_evals=2,
        seed=0,
        progress_fn=lambda step, metrics: progress.append((step, metrics)),
    )
    make_policy, params, metrics = train(environment=env)
    assert progress and np.isfinite(float(progress[-1][1]["eval/episode_reward"]))
    policy = make_policy(params, deterministic=True)
    action, _ = policy(state.obs[None], jax.random.key(1))
    assert action.shape == (1, 7) and np.isfinite(np.asarray(action)).all()
