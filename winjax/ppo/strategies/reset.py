"""``reset``: episodes started from the demo's stored simulator states, an adaptive
reverse-then-forward curriculum (RFCL, Tao et al. 2024).

A fraction p_k of the training envs' auto-resets start at the curriculum's frontier: it moves backwards
from installation as the episodes started there succeed, and once it has reached the demo's first
state the starts widen to the task's own (`ResetState`, `reset_hook`, `advance_curriculum`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from winjax.checks import FRACTION, I32_MAX, I32_SIZE, Rule, hparam
from winjax.ppo.demo import DemoSet
from winjax.ppo.strategies.base import Restart, Strategy
from winjax.types import EnvState

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams


@struct.dataclass
class ResetHParams:
    """``hp.reset``: the ``reset`` strategy's reverse-then-forward curriculum."""

    fraction: jax.Array = hparam(
        0.5,
        FRACTION,
        "``reset``: p_0, the fraction of auto-resets that start at the curriculum's frontier while it "
        "moves back; it falls to 0 over the forward phase, and is 0 once ``k >= N``.",
    )
    threshold: jax.Array = hparam(
        0.5,
        FRACTION,
        "``reset``: success rate from the frontier at which it moves ``reset_step`` demo steps "
        "backwards (or, at the demo's first state, the forward phase begins).",
    )
    step: jax.Array = hparam(10, I32_SIZE, "``reset``: demo steps the frontier moves back each time.")
    window: jax.Array = hparam(
        0,
        I32_SIZE,
        "``reset``: each demo-started env begins at its own demo step, uniform from the frontier to "
        "``reset_window`` steps after it or the demo's last start, whichever is nearer, so a rollout's "
        "demo starts spread over the part of the demo already learned; 0: all begin at the frontier.",
    )
    judge_window: jax.Array = hparam(
        0,
        I32_SIZE,
        "``reset``: a demo-started episode counts towards the frontier's success rate only if it began "
        "within this many demo steps after the frontier's state (0: every demo-started episode counts), "
        "so that with a wide ``reset_window`` the frontier is still judged by the starts at it.",
    )
    replay: jax.Array = hparam(
        0.0,
        FRACTION,
        "``reset``: the chance that a demo-started env begins anywhere from the frontier to the demo's "
        "last start (uniform) instead of within ``reset_window`` of the frontier, so that the stretch "
        "already learned keeps being started at while the frontier's own starts stay dense; such "
        "starts do not count towards the frontier's success rate (0: none).",
    )
    min_episodes: jax.Array = hparam(
        1,
        Rule(integer=True, low=1, high=I32_MAX),
        "``reset``: demo-started episodes that must have ended at a frontier before its success rate counts.",
    )
    horizon: jax.Array = hparam(
        0,
        Rule(integer=True, low=0, high=I32_MAX, note="0: the env's own max_steps"),
        "``reset``: a demo-started episode is truncated after this many steps more than ``reset_pace`` "
        "times the steps the demo took from its start state (0: the env's own ``max_steps``).",
    )
    by_motion: jax.Array = hparam(
        0,
        Rule(integer=True, low=0, high=1, note="1: by motion, 0: by steps"),
        "``reset``: 1 measures the frontier's ``reset_step`` moves along the demo's motion "
        "(``DemoSet.start_progress``: a stretch where the person holds still costs no move), 0 in demo steps.",
    )
    pace: jax.Array = hparam(
        1.0,
        Rule(low=0.0, high=1.0),
        "``reset``: the share of the demo's own remaining steps a demo-started episode is given on top "
        "of ``reset_horizon`` (1: all of them; a person's demonstration is many times slower than the "
        "task needs, and an episode that fails runs to its horizon).",
    )
    forward: jax.Array = hparam(
        20,
        Rule(integer=True, low=1, high=I32_MAX),
        "``reset``: updates over which the forward phase widens the starts to the task's own.",
    )
    own: jax.Array = hparam(
        0.0,
        FRACTION,
        "``reset``: the chance that a training env's curriculum starts of an update are at one of the "
        "agent's own recent pickups instead of the frontier: the state of a training env where it "
        "picked the window up, with its episode's clock, so that the carry is trained from the grips "
        "the agent makes. They do not count towards the frontier's success rate.",
    )
    target_range: jax.Array = hparam(
        0.0,
        Rule(low=0.0),
        "``reset``: demo-started episodes draw the target's pose around the demonstration's, within "
        "this multiple of the task's own ranges (the env's ``vary_target``; 0: the demonstration's "
        "pose). Every demonstration has one target pose, which the policy otherwise never sees vary "
        "until the forward phase.",
    )
    panel_range: jax.Array = hparam(
        0.0,
        Rule(low=0.0),
        "``reset``: demo starts before the pickup draw the window panel's pose around the "
        "demonstration's, within this multiple of the task's own ranges (the env's ``vary_window``; 0: "
        "the demonstration's pose), so that the approach is learned for more than one place of it.",
    )
    task_horizon: jax.Array = hparam(
        0,
        Rule(integer=True, low=0, high=I32_MAX, note="0: the env's own max_steps"),
        "``reset``: while the curriculum restarts episodes (p_k > 0), an episode from the task's own "
        "start is truncated (and bootstrapped) after this many steps, so that in the forward phase the "
        "task's failing 3000-step episodes do not fill the batch (0: the env's own ``max_steps``).",
    )
    forward_threshold: jax.Array = hparam(
        0.0,
        FRACTION,
        "``reset``: the forward phase widens the starts only while the task's own episodes that ended "
        "recently (counted as the frontier's are, with ``reset_memory``) succeed at this rate or more, "
        "or fewer than ``reset_min_episodes`` of them have ended; otherwise it holds the mix of starts "
        "where it is (0: it widens every update). With ``reset_widen`` it judges the widened demo "
        "starts instead, by the frontier's counts.",
    )
    widen: jax.Array = hparam(
        0,
        Rule(integer=True, low=0, high=1, note="1: from the demo's start, 0: by mixing"),
        "``reset``: how the forward phase widens the starts to the task's own. 0: a growing share of "
        "the auto-resets goes to the task's own start (p falls to 0 over ``reset_forward`` updates). "
        "1: the demo starts themselves move from the demonstration's first states towards fresh draws "
        "of the task's own start (``Env.toward_task``), a width that grows to 1 over ``reset_forward`` "
        "updates while p stays; with ``reset_forward_threshold`` the width grows only while the "
        "episodes from those starts succeed at that rate (judged as the frontier is). At width 1 the "
        "curriculum's starts are the task's own, and the curriculum ends.",
    )
    memory: jax.Array = hparam(
        0,
        I32_SIZE,
        "``reset``: the frontier is judged by its recent episodes: the counts of those that ended "
        "there fade by ``1 - 1/reset_memory`` an update, as RFCL judges by the last few (0: every "
        "episode since the frontier last moved counts alike). At most about ``reset_memory`` updates' "
        "episodes then count, which must reach ``reset_min_episodes`` for the frontier to move.",
    )


@struct.dataclass
class OwnStarts:
    """The agent's own pickups the curriculum can start episodes at (``reset_own``): one slot per
    training env, holding the state of its latest pickup (its env's ``start_of``).

    Attributes:
        start: the env's start form of each slot's state, leading axis ``[B]``.
        step: i32[B]: the episode step at which it picked the window up (an episode restarted there
            keeps the time it had left).
        valid: bool[B]: the slot holds a pickup.
        active: bool[B]: env b's current episode started at one of them.
    """

    start: Any
    step: jax.Array
    valid: jax.Array
    active: jax.Array


@struct.dataclass
class ResetState:
    """The ``reset`` strategy's part of the carry: an adaptive reverse-then-forward curriculum.

    Episodes start at a frontier state of the run's demonstration, ``back`` demo steps before its end.
    The frontier moves back once the episodes started from it succeed often enough; once it has
    reached the demo's first state and succeeds from there, the start distribution widens to the
    task's own over ``reset_forward`` updates (the forward phase), as in RFCL (Tao et al. 2024).

    Attributes:
        back: i32[]: demo steps back from the demo's last start; the frontier's index is
            ``max(L - 1 - back, 0)`` for a demo of L starts.
        from_demo: bool[B]: env b's current episode started from a demo state.
        ended: f32[]: demo-started episodes that ended since the frontier last moved (each weighted
            by ``1 - 1/reset_memory`` an update since it ended, with a ``reset_memory``).
        successes: f32[]: those of them that succeeded, weighted alike.
        forward: i32[]: updates into the forward phase (-1: still moving back).
        held: bool[B]: env b's episode held the window at the last step the rollout's hook saw.
        own: the agent's own pickups (`OwnStarts`; None for an env without ``start_of``).
        from_task: bool[B]: env b's current episode started from the task's own start.
        task_ended: f32[]: episodes from the task's own start that ended, faded as ``ended`` is.
        task_successes: f32[]: those of them that succeeded.
    """

    back: jax.Array
    from_demo: jax.Array
    ended: jax.Array
    successes: jax.Array
    forward: jax.Array
    held: jax.Array | None = None
    own: OwnStarts | None = None
    from_task: jax.Array | None = None
    task_ended: jax.Array | None = None
    task_successes: jax.Array | None = None

    @classmethod
    def zeros(cls, num_envs: int, own_start=None) -> ResetState:
        """The state before the first update; ``own_start``: a start form with a leading ``[B]`` axis
        to shape the slots of the agent's own pickups (None: the curriculum keeps none)."""
        zero = jnp.zeros((), jnp.int32)
        none = jnp.zeros((num_envs,), bool)
        own = None
        if own_start is not None:
            own = OwnStarts(own_start, jnp.zeros((num_envs,), jnp.int32), none, none)
        return cls(
            back=zero,
            from_demo=none,
            ended=jnp.zeros((), jnp.float32),
            successes=jnp.zeros((), jnp.float32),
            forward=jnp.full((), -1, jnp.int32),
            held=none,
            own=own,
            from_task=none,
            task_ended=jnp.zeros((), jnp.float32),
            task_successes=jnp.zeros((), jnp.float32),
        )

    @property
    def frontier_rate(self) -> jax.Array:
        """f32[]: success rate from the frontier since it last moved (0 before any episode ended)."""
        return self.successes / jnp.maximum(self.ended, 1.0)


@struct.dataclass
class ResetStats:
    """Counts of one rollout: demo starts made, demo-started episodes that ended, and how they ended:
    installed (successes), terminated otherwise (collisions) or cut at their horizon or at a
    non-finite state (timeouts); and how many of those that ended had picked the window up (picked:
    the task's ``picked_reward_given`` flag; always 0 for an env without it). Of the starts at the
    agent's own pickups: how many were made, ended and succeeded (own_*), and the pickups kept
    (own_kept). Of the episodes from the task's own start: how many ended and succeeded (task_*)."""

    starts: jax.Array
    ended: jax.Array
    successes: jax.Array
    collisions: jax.Array
    timeouts: jax.Array
    picked: jax.Array
    own_starts: jax.Array
    own_ended: jax.Array
    own_successes: jax.Array
    own_kept: jax.Array
    task_ended: jax.Array
    task_successes: jax.Array

    @classmethod
    def zeros(cls) -> ResetStats:
        return cls(*[jnp.zeros((), jnp.int32)] * len(dataclasses.fields(cls)))


def reset_probability(hp: HParams, update_idx: jax.Array, state: ResetState) -> jax.Array:
    """p_k, the chance that an auto-reset starts at the curriculum instead of the task's own start.

    ``reset_fraction`` while the frontier moves back; in the forward phase it falls linearly to 0
    over ``reset_forward`` updates; 0 once ``k >= N``.
    """
    p0 = jnp.clip(hp.reset.fraction, 0.0, 1.0)
    done = _forward_done(hp, state)
    # With reset_widen the starts themselves widen, at p_0, until they are the task's own.
    fading = jnp.where(hp.reset.widen > 0, (done < 1.0).astype(jnp.float32), 1.0 - done)
    p = jnp.where(state.forward < 0, p0, p0 * fading)
    return jnp.where(update_idx < hp.demo.updates, p, 0.0)


def _forward_done(hp: HParams, state: ResetState) -> jax.Array:
    """f32[]: the share of the forward phase's ``reset_forward`` updates done, in [0, 1]."""
    span = jnp.maximum(hp.reset.forward, 1).astype(jnp.float32)
    return jnp.clip(state.forward.astype(jnp.float32) / span, 0.0, 1.0)


def start_width(hp: HParams, state: ResetState) -> jax.Array:
    """f32[]: how far the demo starts move towards the task's own (``reset_widen``; `Env.toward_task`):
    0 while the frontier moves back, then ``forward / reset_forward``, up to 1; always 0 without it."""
    return jnp.where((hp.reset.widen > 0) & (state.forward >= 0), _forward_done(hp, state), 0.0)


def last_start(demos: DemoSet, hp: HParams) -> jax.Array:
    """i32[]: the index of demo ``hp.demo.index``'s last start state (0 for an empty demo)."""
    return jnp.maximum(jnp.sum(demos.start_mask[hp.demo.index].astype(jnp.int32)) - 1, 0)


def reset_start_index(demos: DemoSet, hp: HParams, back: jax.Array) -> jax.Array:
    """i32[]: the start state of demo ``hp.demo.index`` that ``back`` steps back from its end is: in
    demo steps, or with ``reset_by_motion`` (and ``DemoSet.start_progress``) the first start whose
    progress is at least the last start's less ``back``."""
    last = last_start(demos, hp)
    by_steps = jnp.clip(last - back, 0, last)
    if demos.start_progress is None:
        return by_steps
    progress = demos.start_progress[hp.demo.index]
    target = progress[last] - back.astype(progress.dtype)
    by_motion = jnp.clip(jnp.searchsorted(progress, target, side="left").astype(last.dtype), 0, last)
    return jnp.where(hp.reset.by_motion > 0, by_motion, by_steps)


def demo_start_indices(
    demos: DemoSet, hp: HParams, back: jax.Array, key: jax.Array, num_envs: int
) -> jax.Array:
    """i32[num_envs]: the demo steps episodes start from: each ``U{0..w}`` demo steps after the
    frontier, ``w`` the smaller of ``reset_window`` and the steps left to the demo's last start.

    Uniform over what is left rather than clipped to the last start: a window wider than the rest of
    the demo would otherwise put nearly every start at the last state. Where the window fits, the
    draws are those of ``U{0..reset_window}``, key for key."""
    frontier, last = reset_start_index(demos, hp, back), last_start(demos, hp)
    span = jnp.minimum(jnp.maximum(hp.reset.window, 0), last - frontier)
    return frontier + jax.random.randint(key, (num_envs,), 0, span + 1)


def demo_start_state(
    env, demos: DemoSet, hp: HParams, back: jax.Array, key: jax.Array, num_envs: int
) -> EnvState:
    """One first `EnvState` per env (leading axis ``[num_envs]``) of episodes started from the
    curriculum's demo states (`demo_start_indices`).

    With ``hp.reset.horizon > 0`` such an episode is truncated (and bootstrapped) after
    ``reset_horizon`` steps more than ``reset_pace`` times the steps the demo took from its start
    state: an episode from near the end of a demo is short, so the envs come back to the frontier
    often even when the task's own episodes are long (the paper's 3000 steps)."""
    return demo_starts(env, demos, hp, back, key, num_envs)[0]


def _max_steps(env) -> int | None:
    """The env's episode step limit; None for an env without one (the probes)."""
    return getattr(getattr(env, "config", None), "max_steps", None)


def demo_starts(
    env,
    demos: DemoSet,
    hp: HParams,
    back: jax.Array,
    key: jax.Array,
    num_envs: int,
    width: jax.Array | float = 0.0,
) -> tuple[EnvState, jax.Array]:
    """`demo_start_state`, and bool[num_envs]: the starts the frontier is judged by, those within
    ``reset_judge_window`` demo steps after it (all where it is 0) and not replayed (``reset_replay``).
    ``width``: how far the starts move towards the task's own (`start_width`; 0: not at all)."""
    key_index, key_env = jax.random.split(key)
    indices = demo_start_indices(demos, hp, back, key_index, num_envs)
    frontier = reset_start_index(demos, hp, back)
    window = hp.reset.judge_window
    judged = (window <= 0) | (indices - frontier <= window)
    # Its own fold, so that at reset_replay 0 the starts are those without it, key for key.
    key_pick, key_spread = jax.random.split(jax.random.fold_in(key, 5))
    replayed = jax.random.uniform(key_pick, (num_envs,)) < hp.reset.replay
    spread = frontier + jax.random.randint(key_spread, (num_envs,), 0, last_start(demos, hp) - frontier + 1)
    indices = jnp.where(replayed, spread, indices)
    judged = judged & ~replayed
    starts = jax.tree.map(lambda x: x[hp.demo.index][indices], demos.starts)
    if hasattr(env, "vary_target"):
        # Its own fold, so that the starts' other keys stay as they are; at range 0 it is the identity.
        keys = jax.random.split(jax.random.fold_in(key, 3), num_envs)
        starts = jax.vmap(env.vary_target, in_axes=(0, 0, None))(starts, keys, hp.reset.target_range)
    if hasattr(env, "vary_window"):
        keys = jax.random.split(jax.random.fold_in(key, 4), num_envs)
        starts = jax.vmap(env.vary_window, in_axes=(0, 0, None))(starts, keys, hp.reset.panel_range)
    if hasattr(env, "toward_task"):
        keys = jax.random.split(jax.random.fold_in(key, 6), num_envs)
        starts = jax.vmap(env.toward_task, in_axes=(0, 0, None))(starts, keys, width)
    state = jax.vmap(env.start_from)(starts, jax.random.split(key_env, num_envs))
    # Envs without a step limit of their own (the probes) keep their episodes as they are.
    max_steps = _max_steps(env)
    if max_steps is None:
        return state, judged
    remaining = (last_start(demos, hp) - indices).astype(jnp.float32)
    paced = jnp.floor(hp.reset.pace * remaining).astype(jnp.int32)
    horizon = jnp.minimum(hp.reset.horizon + paced, max_steps)
    step = jnp.where(hp.reset.horizon > 0, max_steps - horizon, state.step).astype(state.step.dtype)
    return state.replace(step=step), judged


def own_starts(env, own: OwnStarts, hp: HParams, key: jax.Array, num_envs: int) -> tuple[EnvState, jax.Array]:
    """One first `EnvState` per env at one of the agent's own pickups (uniform over the kept ones),
    each with the episode step it had there, and bool[num_envs]: the curriculum starts to make there
    instead of at the frontier (each with chance ``reset_own``, none while no pickup is kept)."""
    key_index, key_use, key_env = jax.random.split(key, 3)
    logits = jnp.where(own.valid, 0.0, -jnp.inf)
    indices = jax.random.categorical(key_index, logits, shape=(num_envs,))
    starts = jax.tree.map(lambda x: x[indices], own.start)
    state = jax.vmap(env.start_from)(starts, jax.random.split(key_env, num_envs))
    state = state.replace(step=own.step[indices].astype(state.step.dtype))
    use = jnp.any(own.valid) & jax.random.bernoulli(key_use, hp.reset.own, (num_envs,))
    return state, use


def _per_env(chosen: jax.Array, fresh: jax.Array, old: jax.Array) -> jax.Array:
    """``fresh`` where ``chosen`` (bool[B]), else ``old``, for a leaf with a leading ``[B]`` axis."""
    if old.ndim == 0 or old.shape[0] != chosen.shape[0]:
        # Not per env: MJX Warp shares some buffers (contacts, empty fields) across worlds.
        return old
    mask = chosen.reshape(chosen.shape + (1,) * (old.ndim - 1))
    fresh = fresh if fresh.ndim == old.ndim else fresh[None]
    return jnp.where(mask, fresh.astype(old.dtype), old)


def task_start_step(env, hp: HParams, p: jax.Array) -> jax.Array | None:
    """i32[]: the episode step an auto-reset to the task's own start begins at, ``max_steps -
    reset_task_horizon`` while the curriculum restarts episodes (``p > 0``), else 0; None for an env
    without a step limit (the probes)."""
    max_steps = _max_steps(env)
    if max_steps is None:
        return None
    horizon = jnp.minimum(hp.reset.task_horizon, max_steps)
    return jnp.where((p > 0) & (horizon > 0), max_steps - horizon, 0).astype(jnp.int32)


def reset_hook(
    start: EnvState,
    p: jax.Array,
    judged: jax.Array | None = None,
    own=None,
    keep=None,
    task_step: jax.Array | None = None,
):
    """The rollout's restart hook: each auto-reset becomes ``start`` with probability ``p``.

    ``start`` is one state for every env, or one per env (a leading ``[B]`` axis). ``judged``
    (bool[B]): the starts the frontier is judged by (None: all); ``own`` (bool[B]): the starts that are
    at the agent's own pickups (`own_starts`; never judged); ``keep``: the env's ``start_of`` over a
    batch, with which the hook keeps each env's latest pickup in the carry's `OwnStarts`;
    ``task_step``: the episode step the other auto-resets, those to the task's own start, begin at
    (`task_start_step`; None: as the env reset them).

    Returns ``hook(carry, next_state[B]) -> (carry, next_state[B])`` with ``carry = (from_demo[B],
    ResetStats, key, held[B], OwnStarts or None, from_task[B])``; ``held``: the env's episode had
    picked the window up at the last step the hook saw; ``from_task``: it started from the task's own
    start. A demo start keeps the step's reward, done, truncated,
    terminal_obs, key and nonfinite (they describe the finished episode and the env's own random
    stream) and takes the physics, observation, episode step and task flags of ``start``.
    """

    def hook(carry, nxt: EnvState):
        from_demo, stats, key, held, slots, from_task = carry
        key, key_pick = jax.random.split(key)
        done = nxt.done
        chosen = done & jax.random.bernoulli(key_pick, p, done.shape)
        success = done & ~nxt.truncated & (nxt.reward > 0)
        # Terminated without the install's reward: a collision (the paper's task ends on no other event).
        collision = done & ~nxt.truncated & (nxt.reward <= 0)
        ended = done & from_demo
        task_ended = done & from_task
        at_own = jnp.zeros_like(chosen) if own is None else chosen & own
        own_ended = jnp.zeros_like(chosen) if slots is None else done & slots.active

        replaced = jax.tree.map(
            lambda fresh, old: _per_env(chosen, fresh, old),
            (start.physics, start.obs, start.step, start.task),
            (nxt.physics, nxt.obs, nxt.step, nxt.task),
        )
        physics, obs, step, task = replaced
        if task_step is not None:
            step = jnp.where(done & ~chosen, task_step.astype(step.dtype), step)
        nxt = nxt.replace(physics=physics, obs=obs, step=step, task=task)
        # After the replacement: a demo start past the pickup begins its episode holding the window.
        flag = getattr(nxt.task, "picked_reward_given", None)
        now_held = jnp.zeros_like(held) if flag is None else flag.astype(bool)
        # Picked up by the agent within an episode that goes on.
        kept = now_held & ~held & ~done if keep is not None and slots is not None else jnp.zeros_like(held)
        count = lambda x: jnp.sum(x.astype(jnp.int32))  # noqa: E731
        stats = ResetStats(
            starts=stats.starts + count(chosen),
            ended=stats.ended + count(ended),
            successes=stats.successes + count(ended & success),
            collisions=stats.collisions + count(ended & collision),
            timeouts=stats.timeouts + count(ended & nxt.truncated),
            picked=stats.picked + count(ended & (held | success)),
            own_starts=stats.own_starts + count(at_own),
            own_ended=stats.own_ended + count(own_ended),
            own_successes=stats.own_successes + count(own_ended & success),
            own_kept=stats.own_kept + count(kept),
            task_ended=stats.task_ended + count(task_ended),
            task_successes=stats.task_successes + count(task_ended & success),
        )
        if slots is not None:
            if keep is not None:
                fresh = keep(nxt)
                slots = slots.replace(
                    start=jax.tree.map(lambda f, o: _per_env(kept, f, o), fresh, slots.start),
                    step=jnp.where(kept, nxt.step, slots.step),
                    valid=slots.valid | kept,
                )
            slots = slots.replace(active=jnp.where(done, at_own, slots.active))
        # Only starts the frontier is judged by count as demo-started in its success rate.
        counted = chosen if judged is None else chosen & judged
        counted = counted & ~at_own
        from_demo = jnp.where(done, counted, from_demo)
        from_task = jnp.where(done, ~chosen, from_task)
        return (from_demo, stats, key, now_held, slots, from_task), nxt

    return hook


def advance_curriculum(
    state: ResetState,
    stats: ResetStats,
    hp: HParams,
    active: jax.Array,
    from_demo: jax.Array,
    last: jax.Array,
) -> ResetState:
    """One update of the curriculum (only while ``active``).

    The rollout's demo-started episodes that ended add to the frontier's counts. Once at least
    ``reset_min_episodes`` have ended there and their success rate is at least ``reset_threshold``,
    the frontier moves ``reset_step`` demo steps back and its counts start again, or, if it already
    stood at the demo's first state (``back >= last``), the forward phase begins. In the forward
    phase ``forward`` counts updates, each one only while the gate of ``reset_forward_threshold``
    is open. With ``reset_memory`` the earlier counts fade first, so that a frontier that failed for
    long is judged by what the policy does now.
    """
    memory = hp.reset.memory.astype(jnp.float32)
    # Exactly 1 without a memory: the counts then add up as integers do.
    fade = jnp.where(memory > 0, 1.0 - 1.0 / jnp.maximum(memory, 1.0), 1.0)
    # Once the curriculum stops (k >= N) its counts stand as they were, rather than fade to nothing.
    fade = jnp.where(active, fade, 1.0)
    add = lambda old, new: old * fade + new.astype(jnp.float32)  # noqa: E731
    ended = add(state.ended, stats.ended)
    successes = add(state.successes, stats.successes)
    rate = successes / jnp.maximum(ended, 1.0)
    reverse = state.forward < 0
    passed = (
        active & reverse & (ended >= jnp.maximum(hp.reset.min_episodes, 1)) & (rate >= hp.reset.threshold)
    )
    at_start = state.back >= last
    move = passed & ~at_start
    begin_forward = passed & at_start
    # The task's own episodes count afresh from the forward phase's start, as the frontier's do.
    task_ended = jnp.where(begin_forward, 0.0, add(state.task_ended, stats.task_ended))
    task_successes = jnp.where(begin_forward, 0.0, add(state.task_successes, stats.task_successes))
    gate = hp.reset.forward_threshold
    # reset_widen judges the widened demo starts, which the frontier's counts hold in the forward
    # phase; otherwise the gate judges the task's own starts.
    by_frontier = hp.reset.widen > 0
    gate_ended = jnp.where(by_frontier, ended, task_ended)
    gate_successes = jnp.where(by_frontier, successes, task_successes)
    few = gate_ended < jnp.maximum(hp.reset.min_episodes, 1)
    widen = (gate <= 0) | few | (gate_successes / jnp.maximum(gate_ended, 1.0) >= gate)
    grown = jnp.where(~reverse & active & widen, state.forward + 1, state.forward)
    forward = jnp.where(begin_forward, 0, grown)
    return state.replace(
        back=state.back + jnp.where(move, hp.reset.step, 0),
        from_demo=from_demo,
        ended=jnp.where(passed, 0.0, ended),
        successes=jnp.where(passed, 0.0, successes),
        forward=forward.astype(jnp.int32),
        task_ended=task_ended,
        task_successes=task_successes,
    )


class Reset(Strategy):
    """The curriculum: its carry part is a `ResetState`; it restarts episodes in the rollout."""

    kind = "start"
    hparams = ResetHParams
    metrics = {
        "reset/starts": np.int32(0),
        "reset/ended": np.int32(0),
        "reset/successes": np.int32(0),
        "reset/collisions": np.int32(0),
        "reset/timeouts": np.int32(0),
        "reset/picked": np.int32(0),
        "reset/own_starts": np.int32(0),
        "reset/own_ended": np.int32(0),
        "reset/own_successes": np.int32(0),
        "reset/own_kept": np.int32(0),
        "reset/task_ended": np.int32(0),
        "reset/task_successes": np.int32(0),
        "reset/own_slots": np.int32(0),
        "reset/frontier": np.int32(0),
        "reset/frontier_steps": np.int32(0),
        "reset/frontier_rate": np.float32(0.0),
        "reset/forward": np.int32(-1),
        "reset/probability": np.float32(0.0),
        "reset/width": np.float32(0.0),
    }
    off = {"reset_fraction": 0.0}

    def validate(self, env, config, demos) -> None:
        if demos is None:
            return
        if demos.starts is None or demos.start_mask is None:
            raise ValueError("the reset strategy needs DemoSet.starts (the demos' simulator states)")
        if not hasattr(env, "start_from"):
            raise ValueError("the reset strategy needs an env with start_from(start, key)")

    def init(self, ppo, env_state, hp, key):
        """The first episodes start at the curriculum's frontier with its probability, as later
        auto-resets do: otherwise every env would first run a whole episode of the task's own (3000
        steps on the paper's task) before the curriculum saw any. With N = 0 the probability is 0
        and the states are M1's; the keys are M1's too (a fold of the env key, not a new split)."""
        num_envs = ppo.config.num_envs
        own = jax.vmap(ppo.env.start_of)(env_state) if hasattr(ppo.env, "start_of") else None
        reset = ResetState.zeros(num_envs, own)
        key_state, key_hook = jax.random.split(jax.random.fold_in(key, 1))
        start, judged = demo_starts(ppo.env, ppo.demos, hp, reset.back, key_state, num_envs)
        p = reset_probability(hp, jnp.zeros((), jnp.int32), reset)
        everyone = env_state.replace(done=jnp.ones_like(env_state.done))
        hook = reset_hook(start, p, judged, task_step=task_start_step(ppo.env, hp, p))
        carry = (reset.from_demo, ResetStats.zeros(), key_hook, reset.held, reset.own, reset.from_task)
        (from_demo, _, _, held, _, from_task), started = hook(carry, everyone)
        started = started.replace(done=env_state.done)
        return started, reset.replace(from_demo=from_demo, held=held, from_task=from_task)

    def restart(self, ppo, state, hp, update_idx, key):
        with jax.named_scope("ppo/demo_reset"):
            num_envs = ppo.config.num_envs
            key_state, key_hook = jax.random.split(jax.random.fold_in(key, 1))
            width = start_width(hp, state)
            start, judged = demo_starts(ppo.env, ppo.demos, hp, state.back, key_state, num_envs, width)
            own, keep = None, None
            if state.own is not None:
                # Its own fold: the frontier's keys stay as they are without reset_own.
                at_own, own = own_starts(ppo.env, state.own, hp, jax.random.fold_in(key, 2), num_envs)
                start = jax.tree.map(lambda fresh, old: _per_env(own, fresh, old), at_own, start)
                keep = jax.vmap(ppo.env.start_of)
            p = reset_probability(hp, update_idx, state)
            return Restart(
                hook=reset_hook(start, p, judged, own, keep, task_start_step(ppo.env, hp, p)),
                carry=(state.from_demo, ResetStats.zeros(), key_hook, state.held, state.own, state.from_task),
                metrics={"reset/probability": p, "reset/width": width},
            )

    def finish(self, ppo, state, restart_carry, hp, update_idx):
        from_demo, stats, _, held, own, from_task = restart_carry
        active = update_idx < hp.demo.updates
        # The task's own episodes count only while the curriculum acts: with N = 0 the metrics are M1's.
        stats = stats.replace(
            task_ended=jnp.where(active, stats.task_ended, 0),
            task_successes=jnp.where(active, stats.task_successes, 0),
        )
        last = last_start(ppo.demos, hp)
        state = advance_curriculum(state, stats, hp, active, from_demo, last)
        state = state.replace(held=held, own=own, from_task=from_task)
        return state, {
            "reset/starts": stats.starts,
            "reset/ended": stats.ended,
            "reset/successes": stats.successes,
            "reset/collisions": stats.collisions,
            "reset/timeouts": stats.timeouts,
            "reset/picked": stats.picked,
            "reset/own_starts": stats.own_starts,
            "reset/own_ended": stats.own_ended,
            "reset/own_successes": stats.own_successes,
            "reset/own_kept": stats.own_kept,
            "reset/task_ended": stats.task_ended,
            "reset/task_successes": stats.task_successes,
            "reset/own_slots": jnp.zeros((), jnp.int32)
            if own is None
            else jnp.sum(own.valid.astype(jnp.int32)),
            "reset/frontier": state.back,
            # Demo steps back from the last start, whether ``back`` counts steps or motion.
            "reset/frontier_steps": last - reset_start_index(ppo.demos, hp, state.back),
            "reset/frontier_rate": state.frontier_rate,
            "reset/forward": state.forward,
        }
