"""Collecting an unroll: ``lax.scan`` over time, ``vmap`` over environments."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.networks import Networks, Params
from winjax.ppo.normalize import ObsStats
from winjax.types import Env, EnvState


@struct.dataclass
class Transition:
    """One unroll, ``[T, B, ...]``.

    Attributes:
        obs: f32[T, B, obs]: observation the policy acted on (non-finite entries replaced by 0).
        action: f32[T, B, act]: raw (pre-squash) action.
        reward: f32[T, B].
        done: bool[T, B]: the episode ended at this step.
        truncated: bool[T, B]: it ended by the time limit.
        log_prob: f32[T, B]: behaviour log-prob of the action.
        value: f32[T, B]: V(obs).
        next_value: f32[T, B]: V(terminal_obs), the next observation of the same episode.
        finite: bool[T, B]: reward, obs and terminal_obs were all finite.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    done: jax.Array
    truncated: jax.Array
    log_prob: jax.Array
    value: jax.Array
    next_value: jax.Array
    finite: jax.Array


@struct.dataclass
class EpisodeTracker:
    """Running return and length of each environment's current episode, ``[B]`` each."""

    episode_return: jax.Array
    episode_length: jax.Array

    @classmethod
    def zeros(cls, num_envs: int) -> EpisodeTracker:
        return cls(
            episode_return=jnp.zeros((num_envs,), jnp.float32),
            episode_length=jnp.zeros((num_envs,), jnp.int32),
        )


@struct.dataclass
class RolloutStats:
    """Sums over an unroll's finished episodes (divide by ``episodes`` for means)."""

    episodes: jax.Array  # i32[]
    return_sum: jax.Array  # f32[]
    length_sum: jax.Array  # i32[]
    nonfinite_actions: jax.Array  # i32[]: env steps whose action (what the env got) had a NaN or inf


@struct.dataclass
class RolloutOutput:
    env_state: EnvState  # [B]
    tracker: EpisodeTracker
    transitions: Transition  # [T, B]
    stats: RolloutStats
    restart_carry: Any = None  # the restart hook's final carry (None without a hook)


def _finite_rows(x: jax.Array) -> jax.Array:
    return jnp.all(jnp.isfinite(x), axis=tuple(range(1, x.ndim)))


def rollout(
    env: Env,
    networks: Networks,
    params: Params,
    obs_stats: ObsStats,
    env_state: EnvState,
    tracker: EpisodeTracker,
    key: jax.Array,
    unroll_length: int,
    restart=None,
    restart_carry=None,
) -> RolloutOutput:
    """Runs the stochastic policy for ``unroll_length`` steps in every environment.

    Args:
        env: single-env functions; vmapped here over the leading axis of ``env_state``.
        networks: the networks.
        params: current parameters.
        obs_stats: normalisation statistics (held fixed during the unroll and the update after it, so
            that stored log-probs match the loss's at the first step).
        env_state: ``EnvState`` with leading axis B.
        tracker: running episode returns.
        key: PRNG key.
        unroll_length: static T.
        restart: optional ``hook(carry, next_state[B]) -> (carry, next_state[B])`` applied after every
            step, e.g. to start some new episodes elsewhere than the env's own auto-reset (the
            ``reset`` demo strategy); its carry starts at ``restart_carry``.

    Returns:
        `RolloutOutput` with the final env state, the tracker, the ``[T, B]`` transitions and the
        statistics of the episodes that finished.
    """
    step_env = jax.vmap(env.step)

    def step(carry, key_t):
        state, track, hook_carry = carry
        # A non-finite observation must not reach the networks: it would turn the action, and then the
        # physics, into NaN. The row is flagged and left out of training instead.
        obs = jnp.nan_to_num(state.obs, nan=0.0, posinf=0.0, neginf=0.0)
        dist = networks.dist(params.policy, obs_stats, obs)
        u = dist.sample(key_t)
        action = dist.to_env(u)
        next_state = step_env(state, action)
        if restart is not None:
            hook_carry, next_state = restart(hook_carry, next_state)
        terminal_obs = jnp.nan_to_num(next_state.terminal_obs, nan=0.0, posinf=0.0, neginf=0.0)
        finite = (
            jnp.isfinite(next_state.reward) & _finite_rows(state.obs) & _finite_rows(next_state.terminal_obs)
        )
        reward = jnp.where(finite, next_state.reward, 0.0)
        transition = Transition(
            obs=obs,
            action=u,
            reward=reward,
            done=next_state.done,
            truncated=next_state.truncated,
            log_prob=dist.log_prob(u),
            value=networks.value(params.value, obs_stats, obs),
            next_value=networks.value(params.value, obs_stats, terminal_obs),
            finite=finite,
        )
        ret = track.episode_return + reward
        length = track.episode_length + 1
        done = next_state.done
        finished = RolloutStats(
            episodes=jnp.sum(done.astype(jnp.int32)),
            return_sum=jnp.sum(jnp.where(done, ret, 0.0)),
            length_sum=jnp.sum(jnp.where(done, length, 0)),
            nonfinite_actions=jnp.sum((~_finite_rows(action)).astype(jnp.int32)),
        )
        track = EpisodeTracker(
            episode_return=jnp.where(done, 0.0, ret), episode_length=jnp.where(done, 0, length)
        )
        return (next_state, track, hook_carry), (transition, finished)

    keys = jax.random.split(key, unroll_length)
    start = (env_state, tracker, restart_carry)
    (env_state, tracker, restart_carry), (transitions, finished) = jax.lax.scan(step, start, keys)
    stats = jax.tree.map(lambda x: jnp.sum(x, axis=0), finished)
    return RolloutOutput(
        env_state=env_state,
        tracker=tracker,
        transitions=transitions,
        stats=stats,
        restart_carry=restart_carry,
    )
