"""Deterministic evaluation on a fixed set of start states: one jitted ``lax.scan`` per call.

Every eval episode starts from ``env.reset(key)`` for keys fixed once per run, so successive evals of a
run (and of a resumed run) see the same start states and differ only by the policy. Each episode counts
until its first end; later steps are masked out. Task rates come from ``EnvState.task`` when it has the
window task's flags (``installed``, ``grasped``, ``collided``); other envs (the probes) report return
and length only, with NaN rates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.train import PPO, LearnerState
from winjax.types import EnvState

TASK_FLAGS = ("installed", "grasped", "collided")


@struct.dataclass
class EvalMetrics:
    """Means over the eval episodes (f32[] each; a leading seed axis when vmapped).

    Attributes:
        episode_return: undiscounted return up to the episode's first end (or ``eval_steps``).
        task_return: the same without the env's shaping terms (the paper's reward: +1 pickup, +2
            installation, -1 collision, the step penalty); equal to ``episode_return`` for envs
            without a shaping potential.
        episode_length: control steps up to that end.
        ended: fraction of episodes that ended within ``eval_steps``.
        success_rate: fraction installed (NaN if the env has no task flags).
        pickup_rate: fraction that picked the window up (NaN likewise).
        collision_rate: fraction that ended in a collision (NaN likewise).
    """

    episode_return: jax.Array
    task_return: jax.Array
    episode_length: jax.Array
    ended: jax.Array
    success_rate: jax.Array
    pickup_rate: jax.Array
    collision_rate: jax.Array


def has_task_flags(env) -> bool:
    """Whether ``env``'s states carry the window task's flags (checked on shapes only, nothing runs)."""
    state = jax.eval_shape(env.reset, jax.random.key(0))
    return all(hasattr(state.task, name) for name in TASK_FLAGS)


def _raw_step(env):
    """The step without auto-reset where the env has one, so an ended episode's flags stay readable.

    The window env's auto-reset replaces ``task`` by the next episode's, and installation and collision
    always end an episode, so their flags would never be seen after an auto-resetting step.
    """
    try:
        from winjax.env import core
    except ImportError:  # pragma: no cover - the env package needs mujoco
        return env.step
    if isinstance(env, core.Env):
        return lambda state, action: core.step(env, state, action)
    return env.step


def evaluate(ppo: PPO, learner: LearnerState, keys: jax.Array, steps: int) -> EvalMetrics:
    """Runs the deterministic policy (the distribution's mode) from ``reset(keys)``.

    Args:
        ppo: the run's `PPO` (its env and networks).
        learner: the policy to evaluate (no seed axis; vmap from outside).
        keys: key[E]: one start state per eval episode, fixed for the run.
        steps: static ``eval_steps``; an episode still running then counts as it stands.

    Returns:
        `EvalMetrics` (means over the E episodes).
    """
    env = ppo.env
    step_env = jax.vmap(_raw_step(env))
    state: EnvState = jax.vmap(env.reset)(keys)
    flags = all(hasattr(state.task, name) for name in TASK_FLAGS)
    shaped = hasattr(state.task, "potential") and hasattr(state.task, "has_potential")
    n = keys.shape[0]
    zeros_b = jnp.zeros((n,), bool)

    def body(carry, _):
        state, alive, ret, task_ret, length, installed, grasped, collided = carry
        obs = jnp.nan_to_num(state.obs, nan=0.0, posinf=0.0, neginf=0.0)
        nxt = step_env(state, ppo.act(learner, obs))
        reward = jnp.where(alive, jnp.nan_to_num(nxt.reward), 0.0)
        ret = ret + reward
        if shaped:
            shaping = jnp.where(state.task.has_potential, nxt.task.potential - state.task.potential, 0.0)
            reward = reward - jnp.where(alive, jnp.nan_to_num(shaping), 0.0)
        task_ret = task_ret + reward
        length = length + alive.astype(jnp.int32)
        if flags:
            # The raw step keeps the ended episode's flags, so the last alive step's flags are final.
            installed = jnp.where(alive, nxt.task.installed, installed)
            grasped = jnp.where(alive, nxt.task.grasped, grasped)
            collided = jnp.where(alive, nxt.task.collided, collided)
        alive = alive & ~nxt.done
        return (nxt, alive, ret, task_ret, length, installed, grasped, collided), None

    start = (
        state,
        jnp.ones((n,), bool),
        jnp.zeros((n,), jnp.float32),
        jnp.zeros((n,), jnp.float32),
        jnp.zeros((n,), jnp.int32),
        zeros_b,
        zeros_b,
        zeros_b,
    )
    with jax.named_scope("ppo/eval"):
        (_, alive, ret, task_ret, length, installed, grasped, collided), _ = jax.lax.scan(
            body, start, None, length=steps
        )
    nan = jnp.full((), jnp.nan, jnp.float32)
    rate = lambda x: jnp.mean(x.astype(jnp.float32)) if flags else nan  # noqa: E731
    return EvalMetrics(
        episode_return=jnp.mean(ret),
        task_return=jnp.mean(task_ret),
        episode_length=jnp.mean(length.astype(jnp.float32)),
        ended=jnp.mean((~alive).astype(jnp.float32)),
        success_rate=rate(installed),
        pickup_rate=rate(grasped),
        collision_rate=rate(collided),
    )
