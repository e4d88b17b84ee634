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


def test_brax_settings_match_winjax_learner():
    """The peer's network and evaluation follow winjax's learner (a fair comparison): deterministic
    eval, the same activation, a Gaussian whose std starts at winjax's and whose mean starts near 0."""
    from winjax.env.brax_adapter import brax_ppo_settings
    from winjax.ppo import HParams, PPOConfig

    cfg = PPOConfig(num_envs=8, unroll_length=4, num_minibatches=2, policy_hidden=(16, 16))
    s = brax_ppo_settings(cfg, HParams.create(init_log_std=-0.5))
    assert s["deterministic_eval"] is True
    assert s["batch_size"] * s["num_minibatches"] == cfg.num_envs
    nets = s["network_factory"](21, 7)
    params = nets.policy_network.init(jax.random.key(0))
    obs = jax.random.normal(jax.random.key(1), (64, 21))
    out = nets.policy_network.apply(None, params, obs)
    mean, std = (np.asarray(a) for a in out)  # brax's Gaussian policy returns (mean, std)
    np.testing.assert_allclose(std, np.exp(-0.5), rtol=1e-5)
    assert np.abs(mean).max() < 0.2
    hidden = params["params"]["MLP_0"]["hidden_0"]["kernel"]
    assert hidden.shape == (21, 16)
