"""``dapg``: DAPG's demo log-likelihood term ``-λ0 λ1^k E_D[log π(a|s)]`` (Rajeswaran et al. 2018)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from winjax.checks import FRACTION, NONNEGATIVE, hparam
from winjax.ppo.losses import masked_mean
from winjax.ppo.strategies.base import Strategy

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams


@struct.dataclass
class DapgHParams:
    """``hp.dapg``: the ``dapg`` strategy's demo log-likelihood term."""

    lambda0: jax.Array = hparam(
        0.01,
        NONNEGATIVE,
        "``dapg``: the demo log-likelihood term's weight is ``λ0 · λ1^k`` at update k (defaults 0.01 and "
        "0.95: ``lam_0``/``lam_1`` of the hand_dapg configs of mjrl's DAPG).",
    )
    lambda1: jax.Array = hparam(0.95, FRACTION, "``dapg``: λ1, the per-update decay of that weight.")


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
    hparams = DapgHParams
    metrics = {"dapg/loss": np.float32(0.0), "dapg/weight": np.float32(0.0)}
    off = {"dapg_lambda0": 0.0}

    def loss(self, ppo, params, obs_stats, rows, hp, update_idx, minibatch, extra, log_prob):
        term = dapg_term(log_prob, rows.weight, dapg_weight(hp, update_idx))
        return term, {"dapg/loss": term}

    def finish(self, ppo, state, restart_carry, hp, update_idx):
        return state, {"dapg/weight": dapg_weight(hp, update_idx)}
