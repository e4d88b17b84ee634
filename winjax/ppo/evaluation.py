"""Deterministic evaluation on a fixed set of start states: one jitted loop over control steps per call.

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


def _raw_step_and_park(env):
    """The step without auto-reset where the env has one, so an ended episode's flags stay readable,
    and how an ended episode is parked (None: it goes on with the env's own step).

    The window env's auto-reset replaces ``task`` by the next episode's, and installation and collision
    always end an episode, so their flags would never be seen after an auto-resetting step. Once its
    flags are read, an ended window episode is put back at its start state each step: it is masked out
    anyway, and left where it ended (a welded window pressed into its frame, an arm against the
    window) it would keep the contact solver busy for the rest of a fixed-length eval.
    """
    try:
        from winjax.env import core
    except ImportError:  # pragma: no cover - the env package needs mujoco
        return env.step, None
    if isinstance(env, core.Env):
        return (lambda state, action: core.step(env, state, action)), (
            lambda state, first, ended: core.restart_where(env, state, first.physics, ended)
        )
    return env.step, None


def evaluate(ppo: PPO, learner: LearnerState, keys: jax.Array, steps: int) -> EvalMetrics:
    """Runs the deterministic policy (the distribution's mode) from ``reset(keys)``.

    A fixed ``steps``-long ``lax.scan``, so it can be vmapped over seeds from outside; `evaluate_seeds`
    evaluates a seed axis itself and stops stepping once every episode has ended.

    Args:
        ppo: the run's `PPO` (its env and networks).
        learner: the policy to evaluate (no seed axis; vmap from outside).
        keys: key[E]: one start state per eval episode, fixed for the run.
        steps: static ``eval_steps``; an episode still running then counts as it stands.

    Returns:
        `EvalMetrics` (means over the E episodes).
    """
    one = jax.tree.map(lambda x: x[None], learner)
    return jax.tree.map(lambda x: x[0], _evaluate(ppo, one, keys, steps, early_exit=False))


def evaluate_seeds(
    ppo: PPO, learners: LearnerState, keys: jax.Array, steps: int, early_exit: bool | None = None
) -> EvalMetrics:
    """`evaluate` for ``S`` policies at once (``learners`` with a leading seed axis), every one from the
    same ``E`` start states, in a ``lax.while_loop`` that ends once all ``S x E`` episodes have ended.

    The loop's condition looks at every seed, so it is not batched: inside a ``jax.vmap`` over seeds a
    batched condition would give every loop variable a seed axis, MJX Warp's shared contact buffer
    included, which Warp refuses. Results equal `evaluate`'s, vmapped.

    Args:
        early_exit: ``None`` (default) stops early except for MJX Warp on a GPU (see
            `early_exit_default`); ``False`` always steps ``steps`` times (a ``lax.scan``).

    Returns:
        `EvalMetrics` with ``[S]`` fields.
    """
    if early_exit is None:
        early_exit = early_exit_default(ppo.env)
    return _evaluate(ppo, learners, keys, steps, early_exit=early_exit)


def early_exit_default(env) -> bool:
    """Whether evals may stop early (a data-dependent ``lax.while_loop``) on this env and device.

    Not for MJX Warp on a GPU, as a precaution: GPU runs whose evals were ``while_loop`` loops around
    Warp's step did not finish, while the same runs with fixed-length scans of that step did. The
    cause is not pinned down (a CUDA-graph conditional around Warp's FFI call is one suspect); results
    are equal either way.
    """
    # The built physics, not the config: ``backend="auto"`` becomes MJX on a GPU.
    warp = getattr(getattr(env, "physics", None), "impl", None) == "warp"
    return not (warp and jax.default_backend() == "gpu")


def _evaluate(
    ppo: PPO, learners: LearnerState, keys: jax.Array, steps: int, early_exit: bool, park_ended: bool = True
) -> EvalMetrics:
    env = ppo.env
    n_seeds = jax.tree.leaves(learners)[0].shape[0]
    raw_step, park = _raw_step_and_park(env)
    step_env = jax.vmap(jax.vmap(raw_step))
    state: EnvState = jax.vmap(jax.vmap(env.reset))(jnp.stack([keys] * n_seeds))
    first = state
    flags = all(hasattr(state.task, name) for name in TASK_FLAGS)
    shaped = hasattr(state.task, "potential") and hasattr(state.task, "has_potential")
    zeros_b = jnp.zeros((n_seeds, keys.shape[0]), bool)
    act = jax.vmap(ppo.act)

    def body(carry):
        t, state, alive, ret, task_ret, length, installed, grasped, collided = carry
        obs = jnp.nan_to_num(state.obs, nan=0.0, posinf=0.0, neginf=0.0)
        nxt = step_env(state, act(learners, obs))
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
        if park is not None and park_ended:
            nxt = jax.vmap(jax.vmap(park))(nxt, first, ~alive)
        return (t + 1, nxt, alive, ret, task_ret, length, installed, grasped, collided)

    start = (
        jnp.zeros((), jnp.int32),
        state,
        ~zeros_b,
        jnp.zeros(zeros_b.shape, jnp.float32),
        jnp.zeros(zeros_b.shape, jnp.float32),
        jnp.zeros(zeros_b.shape, jnp.int32),
        zeros_b,
        zeros_b,
        zeros_b,
    )
    with jax.named_scope("ppo/eval"):
        if early_exit:
            # Ended episodes are masked out, so once all have ended the remaining steps change
            # nothing: a policy that installs in 80 steps evaluates in 80 steps, not ``steps``.
            final = jax.lax.while_loop(lambda c: (c[0] < steps) & jnp.any(c[2]), body, start)
        else:
            final, _ = jax.lax.scan(lambda c, _: (body(c), None), start, None, length=steps)
    _, _, alive, ret, task_ret, length, installed, grasped, collided = final
    nan = jnp.full((n_seeds,), jnp.nan, jnp.float32)
    mean = lambda x: jnp.mean(x.astype(jnp.float32), axis=-1)  # noqa: E731
    rate = lambda x: mean(x) if flags else nan  # noqa: E731
    return EvalMetrics(
        episode_return=mean(ret),
        task_return=mean(task_ret),
        episode_length=mean(length),
        ended=mean(~alive),
        success_rate=rate(installed),
        pickup_rate=rate(grasped),
        collision_rate=rate(collided),
    )
