"""A ``brax.envs.Env`` view of the window task, so brax's own PPO trains it unchanged.

brax's training wrappers add the time limit (``episode_length``) and auto-reset, so the adapter
steps without either; episodes it ends are terminations (installation or collision).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState

from winjax.env import core


class BraxWindowEnv(BraxEnv):
    """Wraps a ``winjax.env.Env``; ``pipeline_state`` holds winjax's ``EnvState``."""

    def __init__(self, env: core.Env):
        self._env = env

    @property
    def winjax_env(self) -> core.Env:
        return self._env

    @property
    def observation_size(self) -> int:
        return self._env.observation_size

    @property
    def action_size(self) -> int:
        return self._env.action_size

    @property
    def backend(self) -> str:
        return self._env.backend

    def _metrics(self, s):
        t = s.task
        return {
            "picked": t.grasped.astype(jnp.float32),
            "installed": t.installed.astype(jnp.float32),
            "collided": t.collided.astype(jnp.float32),
        }

    def reset(self, rng: jax.Array) -> BraxState:
        s = core.reset(self._env, rng)
        return BraxState(
            pipeline_state=s,
            obs=s.obs,
            reward=s.reward,
            done=jnp.zeros((), jnp.float32),
            metrics=self._metrics(s),
        )

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        s = core.step(self._env, state.pipeline_state, action)
        # The time limit is brax's (EpisodeWrapper); here only the task ends an episode.
        done = (s.done & ~s.truncated).astype(jnp.float32)
        return state.replace(
            pipeline_state=s,
            obs=s.obs,
            reward=s.reward,
            done=done,
            metrics={**state.metrics, **self._metrics(s)},
        )


def install_brax_jax_shim() -> None:
    """brax 0.14.2 calls ``jax.device_put_replicated``/``device_put_sharded``, gone from jax >= 0.10.

    Adds single-process equivalents (stack along a new leading device axis) if they are missing. Called
    only by code that runs brax's trainer, never on import.
    """
    if not hasattr(jax, "device_put_replicated"):

        def device_put_replicated(x, devices):
            return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices))), x)

        jax.device_put_replicated = device_put_replicated
    if not hasattr(jax, "device_put_sharded"):

        def device_put_sharded(xs, devices):
            return jax.tree.map(lambda *a: jax.device_put(jnp.stack([jnp.asarray(v) for v in a])), *xs)

        jax.device_put_sharded = device_put_sharded


def brax_ppo_settings(config, hp) -> dict:
    """``brax.training.agents.ppo.train`` arguments matching a winjax `PPOConfig` and `HParams`, in one
    place so every comparison with brax uses the same mapping.

    Matched: envs, unroll, minibatches (brax's ``batch_size`` is envs per minibatch), epochs,
    observation normaliser, discount, GAE λ, clip, entropy cost, gradient clip, network widths and
    activation, the action distribution (a Gaussian with a state-independent std starting at
    ``exp(hp.init_log_std)``, tanh-squashed or not as ``config.policy`` says), winjax's orthogonal
    initialisation with its near-zero initial mean, and evaluation with the deterministic policy (the
    benchmark's criterion; brax's default evaluates the stochastic one). brax has one Adam for both
    networks, so it gets the policy's learning rate (winjax's value net has its own, ``hp.value_lr``),
    and its value output layer shares the hidden layers' init scale. A time limit is not a termination
    in either (brax masks the truncated step out of its GAE; winjax bootstraps from it).
    """
    import functools
    import math

    from brax.training.agents.ppo import networks as ppo_networks

    from winjax.ppo.networks import ACTIVATIONS, HIDDEN_INIT_SCALE, MEAN_INIT_SCALE

    ortho = jax.nn.initializers.orthogonal
    return dict(
        num_envs=config.num_envs,
        unroll_length=config.unroll_length,
        batch_size=config.num_envs // config.num_minibatches,
        num_minibatches=config.num_minibatches,
        num_updates_per_batch=config.num_epochs,
        normalize_observations=config.normalize_obs,
        learning_rate=float(hp.policy_lr),
        discounting=float(hp.gamma),
        gae_lambda=float(hp.gae_lambda),
        clipping_epsilon=float(hp.clip_eps),
        entropy_cost=float(hp.ent_coef),
        max_grad_norm=float(hp.max_grad_norm),
        deterministic_eval=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=config.policy_hidden,
            value_hidden_layer_sizes=config.value_hidden,
            activation=ACTIVATIONS[config.activation],
            distribution_type="tanh_normal" if config.policy == "tanh" else "normal",
            noise_std_type="log",
            init_noise_std=math.exp(float(hp.init_log_std)),
            policy_network_kernel_init_fn=ortho,
            policy_network_kernel_init_kwargs={"scale": HIDDEN_INIT_SCALE},
            value_network_kernel_init_fn=ortho,
            value_network_kernel_init_kwargs={"scale": HIDDEN_INIT_SCALE},
            mean_kernel_init_fn=ortho,
            mean_kernel_init_kwargs={"scale": MEAN_INIT_SCALE},
        ),
    )
