"""GAE and the PPO loss, as pure functions of arrays.

`ppo_terms` holds all the arithmetic of the loss on per-row log-probs and values, so that it can be
checked against numbers worked out by hand; `ppo_loss` only adds the network calls.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import optax
from flax import struct

from winjax.ppo.networks import Networks, Params
from winjax.ppo.normalize import ObsStats

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams


@struct.dataclass
class Gae:
    """Advantages and value targets, ``[T, B]`` each."""

    advantage: jax.Array
    returns: jax.Array


def compute_gae(
    reward: jax.Array,
    value: jax.Array,
    next_value: jax.Array,
    done: jax.Array,
    truncated: jax.Array,
    gamma: jax.typing.ArrayLike,
    gae_lambda: jax.typing.ArrayLike,
    valid: jax.Array | None = None,
) -> Gae:
    """Generalised advantage estimation over an unroll, per environment column.

    ``δ_t = r_t + γ (1 - terminated_t) V(s'_t) - V(s_t)`` and ``A_t = δ_t + γ λ (1 - done_t) A_{t+1}``,
    where ``terminated = done & ~truncated``: a time limit bootstraps from the value of the terminal
    observation, a termination does not, and either one cuts the trace because row ``t + 1`` already
    belongs to the next episode (auto-reset).

    Args:
        reward: f32[T, B].
        value: f32[T, B]: V(s_t).
        next_value: f32[T, B]: V(s'_t), the value of the observation that followed s_t in the same
            episode (the env's ``terminal_obs``); where not done it equals ``value[t + 1]``, and in the
            last row it is the bootstrap value.
        done: bool[T, B]: the episode ended at step t (terminated or truncated).
        truncated: bool[T, B]: it ended by the time limit.
        gamma: discount γ.
        gae_lambda: GAE λ.
        valid: optional bool[T, B]: rows to leave out (e.g. non-finite data) get advantage 0 and pass
            nothing on to earlier rows, as if the unroll were cut there.

    Returns:
        `Gae` with ``advantage`` and ``returns = advantage + value``, f32[T, B].
    """
    terminated = done & ~truncated
    delta = reward + gamma * jnp.where(terminated, 0.0, next_value) - value
    carry_on = gamma * gae_lambda * (1.0 - done.astype(reward.dtype))
    ok = jnp.ones_like(done) if valid is None else valid

    def backward(next_adv, row):
        delta_t, carry_t, ok_t = row
        adv = jnp.where(ok_t, delta_t + carry_t * next_adv, 0.0)
        return adv, adv

    _, advantage = jax.lax.scan(backward, jnp.zeros_like(reward[0]), (delta, carry_on, ok), reverse=True)
    return Gae(advantage=advantage, returns=advantage + value)


def normalize_advantage(advantage: jax.Array, weight: jax.Array) -> jax.Array:
    """Standardises advantages ``[R]`` with the mean and std of the rows of nonzero weight."""
    n = jnp.maximum(jnp.sum(weight), 1.0)
    mean = jnp.sum(weight * advantage) / n
    var = jnp.sum(weight * jnp.square(advantage - mean)) / n
    return (advantage - mean) / (jnp.sqrt(var) + 1e-8)


@struct.dataclass
class Batch:
    """Rows the loss trains on (``[R]`` leading axis; agent and demo rows mixed).

    Attributes:
        obs: f32[R, obs]: raw observations (normalised inside the networks).
        action: f32[R, act]: raw (pre-squash) actions, see `winjax.ppo.networks.ActionDist`.
        log_prob: f32[R]: log-prob under the behaviour policy (for demo rows: the stored one).
        value: f32[R]: value stored at collection (value clipping centre).
        advantage: f32[R].
        returns: f32[R]: value targets.
        weight: f32[R]: 1 for rows that train, 0 for rows left out (non-finite data, padding).
        is_demo: bool[R]: demonstration rows (left out of KL and clip-fraction statistics).
    """

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    advantage: jax.Array
    returns: jax.Array
    weight: jax.Array
    is_demo: jax.Array


@struct.dataclass
class LossStats:
    """Scalar statistics of one loss evaluation (one minibatch).

    Agent statistics (``approx_kl``, ``clip_frac``) cover agent rows only; ``demo_*`` cover demo rows
    only and are 0 when ``demo_rows`` is 0.
    """

    total: jax.Array
    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_frac: jax.Array
    demo_rows: jax.Array
    demo_ratio: jax.Array
    demo_clip_frac: jax.Array
    demo_abs_adv: jax.Array


def masked_mean(x: jax.Array, w: jax.Array) -> jax.Array:
    """``sum(w * x) / max(sum(w), 1)``: the mean over the rows a 0/1 mask ``w`` keeps; 0, not NaN, for an
    empty mask."""
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1.0)


def ppo_terms(
    log_prob: jax.Array,
    entropy: jax.Array,
    value: jax.Array,
    batch: Batch,
    hp: HParams,
    clip_value: bool,
) -> tuple[jax.Array, LossStats]:
    """The PPO loss from per-row quantities of the current networks.

    ``L = -mean(min(ρ A, clip(ρ, 1-ε, 1+ε) A)) + vf_coef * 0.5 * mean((V - R)^2) - ent_coef * mean(H)``
    with ``ρ = exp(log π(a|s) - log μ(a|s))``; means are weighted by ``batch.weight``. With
    ``clip_value`` the squared error is ``max((V - R)^2, (V_old + clip(V - V_old, ±ε_v) - R)^2)``.
    The approximate KL is the ``(ρ - 1) - log ρ`` estimator (Schulman 2020), on agent rows only.

    Args:
        log_prob: f32[R]: log π(a|s) under the current policy.
        entropy: f32[R]: policy entropy at s.
        value: f32[R]: V(s) under the current value network.
        batch: the rows (advantages already normalised if that is wanted).
        hp: hyperparameters (``clip_eps``, ``value_clip_eps``, ``vf_coef``, ``ent_coef``).
        clip_value: static: use the clipped value loss.

    Returns:
        ``(loss, LossStats)``.
    """
    w = batch.weight
    log_ratio = log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    adv = batch.advantage
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - hp.clip_eps, 1.0 + hp.clip_eps) * adv)
    policy_loss = -masked_mean(surrogate, w)

    sq_err = jnp.square(value - batch.returns)
    if clip_value:
        v_clipped = batch.value + jnp.clip(value - batch.value, -hp.value_clip_eps, hp.value_clip_eps)
        sq_err = jnp.maximum(sq_err, jnp.square(v_clipped - batch.returns))
    value_loss = 0.5 * masked_mean(sq_err, w)
    mean_entropy = masked_mean(entropy, w)
    total = policy_loss + hp.vf_coef * value_loss - hp.ent_coef * mean_entropy

    # Statistics are not differentiated; stop_gradient keeps them out of the backward pass.
    ratio_sg, log_ratio_sg = jax.lax.stop_gradient((ratio, log_ratio))
    clipped = (jnp.abs(ratio_sg - 1.0) > hp.clip_eps).astype(jnp.float32)
    agent_w = w * (1.0 - batch.is_demo.astype(jnp.float32))
    demo_w = w * batch.is_demo.astype(jnp.float32)
    stats = LossStats(
        total=total,
        policy_loss=policy_loss,
        value_loss=value_loss,
        entropy=mean_entropy,
        approx_kl=masked_mean((ratio_sg - 1.0) - log_ratio_sg, agent_w),
        clip_frac=masked_mean(clipped, agent_w),
        demo_rows=jnp.sum(demo_w),
        demo_ratio=masked_mean(ratio_sg, demo_w),
        demo_clip_frac=masked_mean(clipped, demo_w),
        demo_abs_adv=masked_mean(jnp.abs(adv), demo_w),
    )
    return total, stats


def ppo_loss(
    params: Params,
    networks: Networks,
    obs_stats: ObsStats,
    batch: Batch,
    hp: HParams,
    clip_value: bool,
) -> tuple[jax.Array, LossStats]:
    """The PPO loss of ``params`` on a minibatch (see `ppo_terms`); differentiable in ``params``."""
    dist = networks.dist(params.policy, obs_stats, batch.obs)
    value = networks.value(params.value, obs_stats, batch.obs)
    return ppo_terms(dist.log_prob(batch.action), dist.entropy(), value, batch, hp, clip_value)


def optimizer(lr: jax.Array, max_grad_norm: jax.Array, eps: float) -> optax.GradientTransformation:
    """Adam after a global-norm clip. Built inside the traced update from traced hyperparameters; its
    state does not depend on them."""
    return optax.chain(
        optax.clip_by_global_norm(max_grad_norm), optax.scale_by_adam(eps=eps), optax.scale(-lr)
    )
