"""brax's PPO as a peer: a ``brax.envs.Env`` view of the window task, the settings that match winjax's
learner, and the runs the benchmarks compare with (extra ``brax``).

brax's training wrappers add the time limit (``episode_length``) and auto-reset, so the adapter
steps without either; episodes it ends are terminations (installation or collision).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time

import jax
import jax.numpy as jnp
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as brax_ppo

from winjax.env import core
from winjax.experiments import stats
from winjax.ppo.networks import ACTIVATIONS, HIDDEN_INIT_SCALE, MEAN_INIT_SCALE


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


def _device_put_replicated(x, devices):
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices))), x)


def _device_put_sharded(xs, devices):
    return jax.tree.map(lambda *a: jax.device_put(jnp.stack([jnp.asarray(v) for v in a])), *xs)


@contextlib.contextmanager
def jax_shim():
    """brax 0.14.2 calls ``jax.device_put_replicated``/``device_put_sharded``, gone from jax >= 0.10.

    Inside the block the ``jax`` module has single-process equivalents (stack along a new leading
    device axis) where it lacks them; on leaving, the ones added are removed again, so nothing outside
    brax's run sees a patched ``jax``.
    """
    added = []
    for name, fn in (
        ("device_put_replicated", _device_put_replicated),
        ("device_put_sharded", _device_put_sharded),
    ):
        if not hasattr(jax, name):
            setattr(jax, name, fn)
            added.append(name)
    try:
        yield
    finally:
        for name in added:
            delattr(jax, name)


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


def train(env, **kwargs):
    """``brax.training.agents.ppo.train`` on `BraxWindowEnv(env)` inside `jax_shim`: brax's own
    ``(make_policy, params, metrics)``."""
    with jax_shim():
        return brax_ppo.train(environment=BraxWindowEnv(env), **kwargs)


class _StopBrax(Exception):
    pass


def train_to_threshold(env, config, hp, updates: int, criteria, log=print) -> dict:
    """brax's PPO on ``env`` with winjax's learner ``config``/``hp`` (`brax_ppo_settings`) for at most
    ``updates`` updates, stopped at the convergence benchmark's ``criteria`` (`Criteria`).

    brax evaluates on its own random start states (``criteria.eval_episodes`` of them) with the
    deterministic policy; its success rate is ``eval/episode_installed`` (the installation flag summed
    over each eval episode, which ends at installation).
    """
    c = criteria
    per_update = config.env_steps_per_update
    evals, streak = [], [0]
    t0 = time.perf_counter()

    def progress(step, metrics):
        if "eval/episode_installed" not in metrics:
            return
        row = {
            "env_steps": int(step),
            "wall_s_with_compile": time.perf_counter() - t0,
            "success_rate": float(metrics["eval/episode_installed"]),
            "episode_return": float(metrics["eval/episode_reward"]),
        }
        evals.append(row)
        streak[0] = streak[0] + 1 if row["success_rate"] >= c.success_rate else 0
        if streak[0] >= c.patience:
            raise _StopBrax

    stopped = False
    try:
        train(
            env,
            num_timesteps=updates * per_update,
            num_evals=max(2, updates // c.eval_every + 1),
            num_eval_envs=c.eval_episodes,
            episode_length=env.config.max_steps,
            **brax_ppo_settings(config, hp),
            progress_fn=progress,
            seed=0,
        )
    except _StopBrax:
        stopped = True
    total = time.perf_counter() - t0
    i = stats.first_sustained([e["success_rate"] for e in evals], c.success_rate, c.patience)
    out = {
        "config": "brax.training.agents.ppo.train with brax_ppo_settings: the lone winjax agent's envs, "
        "batch shape, learning rate, discount, GAE, clip, network, initial policy and deterministic evals",
        "ppo": dataclasses.asdict(config),
        "evals": evals,
        "total_s": total,
        "stopped_at_threshold": stopped,
        "budget_env_steps": updates * per_update,
        "time_to_success": None
        if i is None
        else {"env_steps": evals[i]["env_steps"], "wall_s_with_compile": evals[i]["wall_s_with_compile"]},
    }
    if len(evals) >= 2 and evals[-1]["env_steps"] > evals[0]["env_steps"]:
        out["env_steps_per_s"] = (evals[-1]["env_steps"] - evals[0]["env_steps"]) / (
            evals[-1]["wall_s_with_compile"] - evals[0]["wall_s_with_compile"]
        )
    log(f"brax: {len(evals)} evals in {total:.1f}s, time to success: {out['time_to_success']}")
    return out


def throughput(env, config, hp, updates_per_call: int, max_steps: int) -> dict:
    """brax's PPO env steps/s on ``env`` at winjax's batch shape: 3 training epochs of
    ``updates_per_call`` updates each, no eval rollouts; its own ``training/sps`` of the last epoch (the
    first includes its compile, reported as the difference)."""
    epoch_steps = config.env_steps_per_update * updates_per_call
    epochs = []

    def progress(step, metrics):
        if "training/sps" in metrics:
            epochs.append((time.perf_counter(), float(metrics["training/sps"])))

    t = time.perf_counter()
    train(
        env,
        num_timesteps=3 * epoch_steps,
        num_evals=4,
        run_evals=False,
        episode_length=max_steps,
        **brax_ppo_settings(config, hp),
        progress_fn=progress,
        seed=0,
    )
    total_s = time.perf_counter() - t
    if len(epochs) < 2:
        return {"error": f"brax reported {len(epochs)} training epochs", "total_s": total_s}
    sps = epochs[-1][1]
    first_epoch_s = epoch_steps / epochs[0][1]
    return {
        "env_steps_per_s": sps,
        "compile_s_estimate": first_epoch_s - epoch_steps / sps,  # first epoch minus a steady one
        "epoch_sps": [s for _, s in epochs],
        "total_s": total_s,
    }
