"""Demonstrations on device and their injection into the PPO batch (mode M2).

Injection is data, not control flow. Every update's batch has a fixed slot of ``PPOConfig.demo_slot``
rows: the tail of the env-major flattened rollout, i.e. the (last part of the) unrolls of the last
``ceil(demo_slot / unroll_length)`` environments. While ``update_idx < hp.demo_updates`` the first
``round(hp.demo_fraction * demo_slot)`` slot rows are replaced by demo rows; otherwise, and wherever the
demo has no row to give, the slot keeps the agent rows that were collected there anyway. So one compiled
program serves every N, fraction and demo index (all traced), and with N = 0 the batch is the agent's
batch, bit for bit. Replaced agent rows were still simulated: env steps per update do not depend on N,
and GAE of the kept agent rows is computed on whole unrolls.

Strategies say how demo rows get the fields a `Batch` needs; they are chosen statically by name from
`STRATEGIES` (``PPOConfig.demo_strategy``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.config import HParams
from winjax.ppo.losses import Batch, compute_gae
from winjax.ppo.networks import Networks, Params
from winjax.ppo.normalize import ObsStats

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
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    value: jax.Array
    log_prob: jax.Array
    next_obs: jax.Array
    mask: jax.Array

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


@dataclasses.dataclass(frozen=True)
class DemoStrategy:
    """How demo rows become `Batch` rows.

    Attributes:
        prepare: ``(demos, hp, networks) -> Batch[T]``, once per run: the rows of demo
            ``hp.demo_index`` with their advantages and targets (``weight`` = the demo's mask).
        slot_rows: ``(rows, index[S], params, obs_stats, networks) -> Batch[S]``, every update: the rows
            that go into the slot (a strategy may recompute fields with the current networks here).
    """

    prepare: Callable[[DemoSet, HParams, Networks], Batch]
    slot_rows: Callable[[Batch, jax.Array, Params, ObsStats, Networks], Batch]


def _paper_prepare(demos: DemoSet, hp: HParams, networks: Networks) -> Batch:
    """The paper's buffer: stored v and log p; advantages by GAE-λ over the stored rows.

    Each demo is one path through a Spinning Up ``PPOBuffer``: ``A = GAE(r, v_stored)`` with the run's γ
    and λ, a terminal last row (value 0 after it), and value targets the discounted reward-to-go along
    the stored rows. When the rows are every recorded step and ``v`` is the return-to-go, every δ is 0,
    so demo advantages are 0 before normalisation and the demos act mostly through the value targets.
    """
    demo = jax.tree.map(lambda x: x[hp.demo_index], demos)
    done = _terminal_rows(demo.mask)[:, None]
    value = demo.value[:, None]
    next_value = jnp.concatenate([value[1:], jnp.zeros_like(value[:1])])
    reward = demo.reward[:, None]
    not_truncated = jnp.zeros_like(done)
    valid = demo.mask[:, None]
    gae = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, hp.gae_lambda, valid)
    to_go = compute_gae(reward, value, next_value, done, not_truncated, hp.gamma, 1.0, valid)
    return Batch(
        obs=demo.obs,
        action=networks.from_env(demo.action),
        log_prob=demo.log_prob,
        value=demo.value,
        advantage=gae.advantage[:, 0],
        returns=to_go.returns[:, 0],
        weight=demo.mask.astype(jnp.float32),
        is_demo=jnp.ones_like(demo.mask),
    )


def _gather_rows(
    rows: Batch, index: jax.Array, params: Params, obs_stats: ObsStats, networks: Networks
) -> Batch:
    del params, obs_stats, networks  # the paper keeps the stored fields
    return jax.tree.map(lambda x: x[index], rows)


STRATEGIES: dict[str, DemoStrategy] = {
    "paper": DemoStrategy(prepare=_paper_prepare, slot_rows=_gather_rows),
}


def sample_slot(
    key: jax.Array, valid: jax.Array, slot: int, n_active: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Chooses demo rows for the slot: distinct valid rows in random order.

    If the demo has at most ``n_active`` valid rows, all of them go in (the paper: the whole demo sits
    in the buffer); otherwise a uniform random subset of ``n_active`` rows, drawn anew each update.

    Args:
        key: PRNG key.
        valid: bool[T]: the demo's valid rows.
        slot: static slot size S.
        n_active: i32[]: how many leading slot positions may take a demo row.

    Returns:
        ``(index, take)``: i32[S] row indices into the demo, and bool[S] whether position i takes it.
    """
    length = valid.shape[0]
    scores = jnp.where(valid, jax.random.uniform(key, (length,)), -1.0)
    k = min(slot, length)
    _, index = jax.lax.top_k(scores, k)
    position = jnp.arange(slot)
    if k < slot:
        index = jnp.concatenate([index, jnp.zeros((slot - k,), index.dtype)])
    take = (position < k) & valid[index] & (position < n_active)
    return index, take


@struct.dataclass
class DemoSlot:
    """The demo rows offered to one update's slot and where they are taken.

    Attributes:
        rows: `Batch` [S].
        take: bool[S]: slot position i holds ``rows[i]`` (else the agent row collected there).
    """

    rows: Batch
    take: jax.Array


def demo_slot(
    strategy: DemoStrategy,
    prepared: Batch,
    key: jax.Array,
    hp: HParams,
    update_idx: jax.Array,
    slot: int,
    params: Params,
    obs_stats: ObsStats,
    networks: Networks,
) -> DemoSlot:
    """Demo rows for update ``update_idx``: active while ``update_idx < hp.demo_updates``."""
    active = update_idx < hp.demo_updates
    n_active = jnp.round(hp.demo_fraction * slot).astype(jnp.int32)
    index, take = sample_slot(key, prepared.weight > 0, slot, n_active)
    rows = strategy.slot_rows(prepared, index, params, obs_stats, networks)
    return DemoSlot(rows=rows, take=take & active)


def fill_slot(agent: Batch, slot: DemoSlot) -> Batch:
    """Puts the taken demo rows into the last S rows of the agent batch ``[R]``."""
    size = slot.take.shape[0]
    keep = agent.weight.shape[0] - size

    def mix(agent_x, demo_x):
        take = slot.take.reshape(slot.take.shape + (1,) * (agent_x.ndim - 1))
        tail = jnp.where(take, demo_x.astype(agent_x.dtype), agent_x[keep:])
        return jnp.concatenate([agent_x[:keep], tail])

    return jax.tree.map(mix, agent, slot.rows)
