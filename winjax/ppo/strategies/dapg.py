"""``dapg``: DAPG's demo log-likelihood term ``-λ0 λ1^k E_D[log π(a|s)]`` (Rajeswaran et al. 2018)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from winjax.ppo.config import HParams
from winjax.ppo.losses import masked_mean
from winjax.ppo.strategies.base import Strategy


def dapg_weight(hp: HParams, update_idx: jax.Array) -> jax.Array:
    """``λ0 · λ1^k`` while ``k < N``, else 0."""
    k = update_idx.astype(jnp.float32)
    weight = hp.dapg.lambda0 * jnp.power(hp.dapg.lambda1, k)
    return jnp.where(update_idx < hp.demo.updates, weight, 0.0)


def dapg_term(log_prob: jax.Array, weight: jax.Array, coef: jax.Array) -> jax.Array:
    """DAPG's demo term ``-coef · mean_D[log π(a|s)]`` over the rows of nonzero ``weight``."""
    return -coef * masked_mean(log_prob, weight)


class Dapg(Strategy):
    """Adds `dapg_term` on all the run's valid demo rows, every minibatch step."""

    kind = "loss"
    metrics = {"dapg/loss": np.float32(0.0), "dapg/weight": np.float32(0.0)}
    off = {"dapg_lambda0": 0.0}

    def loss(self, ppo, params, obs_stats, rows, hp, update_idx, minibatch, extra, log_prob):
        term = dapg_term(log_prob, rows.weight, dapg_weight(hp, update_idx))
        return term, {"dapg/loss": term}

    def finish(self, ppo, state, restart_carry, hp, update_idx):
        return state, {"dapg/weight": dapg_weight(hp, update_idx)}
