"""Demonstrations on device: the paper's 6-tuples (`DemoSet`) and the rows strategies use (`DemoRows`).

How the demonstrations enter training is up to the strategies of `winjax.ppo.strategies` (the slot
strategies put `prepare_rows`' rows into each update's batch; the others add loss terms or start
episodes from the demos' stored simulator states).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.losses import Batch, compute_gae
from winjax.ppo.networks import Networks

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams

LOG_PROB_PAPER = math.log(0.75)
"""The paper's stored log-probability of every demonstrated action."""


@struct.dataclass
class DemoSet:
    """Demonstrations as padded arrays: the paper's 6-tuples (s, a, r, v, log p, s') per row.

    Rows of one demonstration are in time order, valid rows first (``mask`` is a prefix), and the last
    valid row is the terminal one. The rows may be a subsequence of the recorded steps (the paper keeps
    the key states and samples steps between them); ``value`` is whatever the converter stored (the
    paper: the discounted return-to-go of the recorded trajectory).

    Attributes:
        obs: f32[D, T, obs].
        action: f32[D, T, act]: env actions in [-1, 1].
        reward: f32[D, T].
        value: f32[D, T].
        log_prob: f32[D, T].
        next_obs: f32[D, T, obs].
        mask: bool[D, T]: valid rows.
        starts: optional pytree of ``[D, S, ...]`` arrays: the simulator state at each recorded step of
            each demo, in the form the env's ``start_from(start, key)`` takes (for the window env a
            `winjax.env.core.StartState`); needed by the ``reset`` strategy.
        start_mask: optional bool[D, S]: valid starts (a prefix per demo).
        start_progress: optional f32[D, S]: how far along its motion each start is, in demo steps
            (0 at the first start, the last start's index at the last; padding repeats the last): the
            arm's and the window's path so far, scaled to the demo's length, so that a stretch where
            nothing moves adds nothing. ``reset_by_motion`` moves the curriculum's frontier on it.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    value: jax.Array
    log_prob: jax.Array
    next_obs: jax.Array
    mask: jax.Array
    starts: Any = None
    start_mask: jax.Array | None = None
    start_progress: jax.Array | None = None

    @property
    def num_demos(self) -> int:
        return self.mask.shape[0]

    @property
    def max_length(self) -> int:
        return self.mask.shape[1]


def _terminal_rows(mask: jax.Array) -> jax.Array:
    """bool[..., T]: the last valid row of each demo, and every padding row (so nothing leaks)."""
    next_mask = jnp.concatenate([mask[..., 1:], jnp.zeros_like(mask[..., :1])], axis=-1)
    return ~mask | ~next_mask


def demo_set_from_episodes(
    obs: jax.typing.ArrayLike,
    action: jax.typing.ArrayLike,
    reward: jax.typing.ArrayLike,
    mask: jax.typing.ArrayLike,
    gamma: float = 0.99,
    next_obs: jax.typing.ArrayLike | None = None,
    log_prob: float = LOG_PROB_PAPER,
) -> DemoSet:
    """Completes (s, a, r) rows into the paper's 6-tuples.

    ``v`` is the return-to-go ``V(s) = r + γ V(s')`` over the given rows, ending at 0 after the last
    valid row; ``log p`` is the constant ``log_prob`` (the paper: ln 0.75); ``s'`` defaults to the next
    row's ``s``, and the terminal row's ``s'`` is its own ``s``, as in the paper.

    Args:
        obs: [D, T, obs]. action: [D, T, act]. reward: [D, T]. mask: bool[D, T] (a prefix per demo).
        gamma: discount of the return-to-go.
        next_obs: optional [D, T, obs].
        log_prob: stored log-probability of every action.
    """
    obs = jnp.asarray(obs, jnp.float32)
    reward = jnp.asarray(reward, jnp.float32)
    mask = jnp.asarray(mask, bool)
    reward = jnp.where(mask, reward, 0.0)
    done = _terminal_rows(mask)
    zeros = jnp.zeros_like(reward)
    # With V = 0, GAE at λ = 1 is exactly the discounted reward-to-go.
    rtg = compute_gae(reward.T, zeros.T, zeros.T, done.T, zeros.T > 0, gamma, 1.0).returns.T
    if next_obs is None:
        shifted = jnp.concatenate([obs[:, 1:], obs[:, -1:]], axis=1)
        next_obs = jnp.where(done[..., None], obs, shifted)
    return DemoSet(
        obs=obs,
        action=jnp.asarray(action, jnp.float32),
        reward=reward,
        value=jnp.where(mask, rtg, 0.0),
        log_prob=jnp.full(mask.shape, log_prob, jnp.float32),
        next_obs=jnp.asarray(next_obs, jnp.float32),
        mask=mask,
    )


@struct.dataclass
class DemoRows(Batch):
    """One demo's rows as the strategies use them: a `Batch` ``[T]`` and what recomputing needs.

    Attributes:
        reward: f32[T]: the reward of the transition from this row to ``next_obs``, i.e. the next
            row's stored reward (the demo set stores the reward of arriving at each state, as the
            paper does); 0 at the terminal row. What ``recompute``'s δ and the returns ``to_go``
            sum, so they mean what the agent's own rewards and values mean.
        next_obs: f32[T, obs].
        terminal: bool[T]: the demo's last valid row (and padding): no bootstrap after it.
        cut: bool[T]: the next row is not this row's successor (``next_obs != obs[t + 1]``), so a GAE
            trace stops here and bootstraps from V(next_obs).
        to_go: f32[T]: discounted reward-to-go along the rows at the run's γ (G of ``sil`` and the
            critic warm start).
    """

    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array
    cut: jax.Array
    to_go: jax.Array

    def as_batch(self) -> Batch:
        return Batch(**{f.name: getattr(self, f.name) for f in dataclasses.fields(Batch)})


def _terminal_and_cut(demo: DemoSet) -> tuple[jax.Array, jax.Array]:
    terminal = _terminal_rows(demo.mask)
    successor = jnp.concatenate([demo.obs[1:], demo.obs[-1:]])
    cut = ~terminal & jnp.any(demo.next_obs != successor, axis=-1)
    return terminal, cut


def prepare_rows(demos: DemoSet, hp: HParams, networks: Networks) -> DemoRows:
    """The paper's buffer: stored v and log p; advantages by GAE-λ over the stored rows.

    Each demo is one path through a Spinning Up ``PPOBuffer``: ``A = GAE(r, v_stored)`` with the run's γ
    and λ, a terminal last row (value 0 after it), and value targets the discounted reward-to-go along
    the stored rows. When the rows are every recorded step and ``v`` is the return-to-go, every δ is 0,
    so demo advantages are 0 before normalisation and the demos act mostly through the value targets.
    Every strategy starts from these rows.
    """
    demo = jax.tree.map(lambda x: x[hp.demo.index], demos)
    terminal, cut = _terminal_and_cut(demo)
    done = terminal[:, None]
    value = demo.value[:, None]
    next_value = jnp.concatenate([value[1:], jnp.zeros_like(value[:1])])
    reward = demo.reward[:, None]
    not_truncated = jnp.zeros_like(done)
    valid = demo.mask[:, None]
    gae = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, hp.gae_lambda, valid)
    to_go = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, 1.0, valid)
    # The stored reward of row t is the reward of arriving at s_t (V_stored(s_t) includes it); the
    # agent's V(s_t) counts only the rewards after s_t, so recomputed advantages and the returns G
    # use the reward of leaving s_t: the next row's.
    leave = jnp.where(terminal | ~demo.mask, 0.0, jnp.concatenate([demo.reward[1:], jnp.zeros((1,))]))
    zeros = jnp.zeros_like(value)
    rtg = compute_gae(leave[:, None], zeros, zeros, done, not_truncated, hp.gamma, 1.0, valid).returns[:, 0]
    return DemoRows(
        obs=demo.obs,
        action=networks.from_env(demo.action),
        log_prob=demo.log_prob,
        value=demo.value,
        advantage=gae.advantage[:, 0],
        returns=to_go.returns[:, 0],
        weight=demo.mask.astype(jnp.float32),
        is_demo=jnp.ones_like(demo.mask),
        reward=leave,
        next_obs=demo.next_obs,
        terminal=terminal,
        cut=cut,
        to_go=jnp.where(demo.mask, rtg, 0.0),
    )


_MOVED = set(
    "STRATEGIES ResetState ResetStats DemoSlot check_strategies union_strategy hparams_for dapg_weight "
    "dapg_term sil_terms episode_success recompute_fields sample_slot fill_slot reset_probability "
    "reset_hook reset_start_index demo_start_indices demo_start_state demo_starts advance_curriculum last_start".split()
)


def __getattr__(name: str):
    # The strategies moved to winjax.ppo.strategies; their old import path keeps working. Looked up
    # lazily, since the strategies import this module.
    if name in _MOVED:
        from winjax.ppo import strategies

        return getattr(strategies, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
