"""brax's PPO trains the window task through the peer's adapter (tiny run on the C backend)."""

import jax
import numpy as np

from winjax.env import EnvConfig, make_env
from winjax.peers import brax as peer


def test_brax_ppo_runs_on_adapter_and_leaves_jax_unpatched():
    had = {name: hasattr(jax, name) for name in ("device_put_replicated", "device_put_sharded")}
    env = make_env(EnvConfig(backend="c", max_steps=20))
    state = jax.jit(peer.BraxWindowEnv(env).reset)(jax.random.key(0))
    assert state.obs.shape == (21,)
    progress = []
    make_policy, params, metrics = peer.train(
        env,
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
    assert progress and np.isfinite(float(progress[-1][1]["eval/episode_reward"]))
    # The shim lasts only as long as brax's run.
    assert {name: hasattr(jax, name) for name in had} == had
    policy = make_policy(params, deterministic=True)
    action, _ = policy(state.obs[None], jax.random.key(1))
    assert action.shape == (1, 7) and np.isfinite(np.asarray(action)).all()


def test_jax_shim_adds_what_jax_lacks_and_removes_it_after():
    before = hasattr(jax, "device_put_replicated")
    with peer.jax_shim():
        devices = jax.local_devices()
        assert jax.device_put_replicated(np.arange(3.0), devices).shape == (len(devices), 3)
    assert hasattr(jax, "device_put_replicated") == before


def test_brax_settings_match_winjax_learner():
    """The peer's network and evaluation follow winjax's learner (a fair comparison): deterministic
    eval, the same activation, a Gaussian whose std starts at winjax's and whose mean starts near 0."""
    from winjax.ppo import HParams, PPOConfig

    cfg = PPOConfig(num_envs=8, unroll_length=4, num_minibatches=2, policy_hidden=(16, 16))
    s = peer.brax_ppo_settings(cfg, HParams.create(init_log_std=-0.5))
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
