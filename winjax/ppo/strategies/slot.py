"""Slot strategies: how the demo rows in each update's batch get log p, advantages and targets.

Every update's batch has a fixed slot of ``PPOConfig.demo_slot`` rows: the tail of the env-major
flattened rollout. While ``update_idx < hp.demo.updates`` the first ``round(hp.demo.fraction *
demo_slot)`` slot rows are replaced by demo rows; otherwise, and wherever the demo has no row to give,
the slot keeps the agent rows that were collected there anyway (so N = 0 is the agent's batch, bit
for bit).

- ``paper``: the stored fields, as the paper.
- ``recompute``: log p = log π_old(a|s) from the policy that starts the update, so the ratio is 1 at the
  first epoch and PPO's clip is a trust region around the demo action; advantages and targets by GAE
  with the current critic over the demo's rows in order (`recompute_fields`).
- ``switch``: either, per run (``HParams.demo_recompute``): lets one program hold runs of both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from winjax.ppo.demo import DemoRows
from winjax.ppo.losses import Batch, compute_gae, masked_mean
from winjax.ppo.networks import Networks, Params
from winjax.ppo.normalize import ObsStats
from winjax.ppo.strategies.base import Strategy

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams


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


def fill_slot(agent: Batch, slot: DemoSlot) -> Batch:
    """Puts the taken demo rows into the last S rows of the agent batch ``[R]``."""
    size = slot.take.shape[0]
    keep = agent.weight.shape[0] - size

    def mix(agent_x, demo_x):
        take = slot.take.reshape(slot.take.shape + (1,) * (agent_x.ndim - 1))
        tail = jnp.where(take, demo_x.astype(agent_x.dtype), agent_x[keep:])
        return jnp.concatenate([agent_x[:keep], tail])

    return jax.tree.map(mix, agent, slot.rows)


def recompute_fields(
    rows: DemoRows, params: Params, obs_stats: ObsStats, networks: Networks, hp: HParams
) -> Batch:
    """The ``recompute`` strategy's fields of every row, from the networks that start the update.

    ``log p = log π(a|s)`` (ratio 1 at the first epoch); ``value = V(s)``; advantages by GAE-λ with
    ``δ_t = r_t + γ V(s'_t) - V(s_t)`` over the rows in order, no bootstrap after the terminal row, and
    the trace cut (bootstrapping from V(s'_t)) where the next row is not the successor; value targets
    ``A + V``.
    """
    sg = jax.lax.stop_gradient
    log_prob = sg(networks.dist(params.policy, obs_stats, rows.obs).log_prob(rows.action))
    value = sg(networks.value(params.value, obs_stats, rows.obs))
    next_value = sg(networks.value(params.value, obs_stats, rows.next_obs))
    done = rows.terminal | rows.cut
    col = lambda x: x[:, None]  # noqa: E731
    gae = compute_gae(
        col(rows.reward),
        col(value),
        col(next_value),
        col(done),
        col(rows.cut),
        hp.gamma,
        hp.gae_lambda,
        col(rows.weight > 0),
    )
    valid = rows.weight > 0
    return _batch_of(rows).replace(
        log_prob=jnp.where(valid, log_prob, 0.0),
        value=jnp.where(valid, value, 0.0),
        advantage=gae.advantage[:, 0],
        returns=jnp.where(valid, gae.returns[:, 0], 0.0),
    )


def masked_quantile(x: jax.Array, w: jax.Array, q: float) -> jax.Array:
    """Nearest-rank quantile of the rows of positive weight (0 when there are none)."""
    n = jnp.sum((w > 0).astype(jnp.int32))
    ordered = jnp.sort(jnp.where(w > 0, x, jnp.inf))
    index = jnp.clip(jnp.round(q * (n - 1)).astype(jnp.int32), 0, x.shape[0] - 1)
    return jnp.where(n > 0, ordered[index], 0.0)


def demo_diagnostics(networks: Networks, params: Params, obs_stats: ObsStats, batch: Batch, hp: HParams):
    """Demo ratios and the demo rows' share of the surrogate's gradient, at the update's start."""
    w = batch.weight
    is_demo = batch.is_demo.astype(jnp.float32)
    demo_w = w * is_demo

    def surrogate(policy, part):
        lp = networks.dist(policy, obs_stats, batch.obs).log_prob(batch.action)
        ratio = jnp.exp(lp - batch.log_prob)
        clipped = jnp.clip(ratio, 1.0 - hp.clip_eps, 1.0 + hp.clip_eps)
        s = jnp.minimum(ratio * batch.advantage, clipped * batch.advantage)
        return -jnp.sum(part * w * s) / jnp.maximum(jnp.sum(w), 1.0), lp

    parts = jnp.stack([is_demo, 1.0 - is_demo])
    grads, lp = jax.vmap(jax.grad(surrogate, has_aux=True), (None, 0))(params.policy, parts)
    g_demo = jax.tree.map(lambda g: g[0], grads)
    g_full = jax.tree.map(lambda g: g[0] + g[1], grads)
    full_norm = optax.tree.norm(g_full)
    share = optax.tree.norm(g_demo) / jnp.maximum(full_norm, 1e-30)
    log_ratio = lp[0] - batch.log_prob
    mean = masked_mean(log_ratio, demo_w)
    std = jnp.sqrt(masked_mean(jnp.square(log_ratio - mean), demo_w))
    ratio = jnp.exp(log_ratio)
    outside = (jnp.abs(ratio - 1.0) > hp.clip_eps).astype(jnp.float32)
    return {
        "demo/log_ratio_mean": mean,
        "demo/log_ratio_std": std,
        "demo/ratio_q10": masked_quantile(ratio, demo_w, 0.1),
        "demo/ratio_q50": masked_quantile(ratio, demo_w, 0.5),
        "demo/ratio_q90": masked_quantile(ratio, demo_w, 0.9),
        "demo/clip_frac_start": masked_mean(outside, demo_w),
        "demo/grad_share": jnp.where(jnp.sum(demo_w) > 0, share, 0.0),
    }


_DIAGNOSTICS = (
    "log_ratio_mean",
    "log_ratio_std",
    "ratio_q10",
    "ratio_q50",
    "ratio_q90",
    "clip_frac_start",
    "grad_share",
)


def demo_slot(
    strategy: Slot,
    rows: Batch,
    key: jax.Array,
    hp: HParams,
    update_idx: jax.Array,
    slot: int,
    params: Params,
    obs_stats: ObsStats,
    networks: Networks,
) -> DemoSlot:
    """Demo rows for update ``update_idx``: active while ``update_idx < hp.demo.updates``."""
    active = update_idx < hp.demo.updates
    n_active = jnp.round(hp.demo.fraction * slot).astype(jnp.int32)
    index, take = sample_slot(key, rows.weight > 0, slot, n_active)
    offered = strategy.slot_rows(rows, index, params, obs_stats, networks, hp)
    return DemoSlot(rows=offered, take=take & active)


def _batch_of(rows: Batch) -> Batch:
    return rows.as_batch() if isinstance(rows, DemoRows) else rows


class Slot(Strategy):
    """A slot strategy: `slot_rows` gives the rows that go into the slot."""

    kind = "slot"
    metrics = {f"demo/{name}": np.float32(0.0) for name in _DIAGNOSTICS}
    off = {"demo_fraction": 0.0}

    def slot_rows(self, rows: DemoRows, index, params, obs_stats, networks, hp) -> Batch:
        raise NotImplementedError

    def validate(self, env, config, demos) -> None:
        if demos is not None and config.demo_slot == 0:
            raise ValueError("demos were given but PPOConfig.demo_slot is 0")

    def fill(self, ppo, batch, rows, key, hp, update_idx, params, obs_stats):
        slot = demo_slot(
            self, rows, key, hp, update_idx, ppo.config.demo_slot, params, obs_stats, ppo.networks
        )
        return fill_slot(batch, slot)

    def diagnose(self, ppo, params, obs_stats, batch, hp):
        if not ppo.config.demo_diagnostics:
            return {}
        with jax.named_scope("ppo/demo_diagnostics"):
            return demo_diagnostics(ppo.networks, params, obs_stats, batch, hp)


class Paper(Slot):
    """The stored fields, as the paper."""

    def slot_rows(self, rows, index, params, obs_stats, networks, hp):
        del params, obs_stats, networks, hp
        return jax.tree.map(lambda x: x[index], _batch_of(rows))


class Recompute(Slot):
    """log p, values, advantages and targets recomputed by the networks that start the update."""

    def slot_rows(self, rows, index, params, obs_stats, networks, hp):
        full = recompute_fields(rows, params, obs_stats, networks, hp)
        return jax.tree.map(lambda x: x[index], full)


class Switch(Slot):
    """``recompute`` where ``hp.demo.recompute`` is 1, ``paper`` where it is 0."""

    def slot_rows(self, rows, index, params, obs_stats, networks, hp):
        paper = Paper().slot_rows(rows, index, params, obs_stats, networks, hp)
        recomputed = Recompute().slot_rows(rows, index, params, obs_stats, networks, hp)
        use = hp.demo.recompute > 0
        return jax.tree.map(lambda a, b: jnp.where(use, a, b), recomputed, paper)
