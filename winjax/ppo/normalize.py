"""Running mean and variance of observations: the one normaliser used by rollout, loss and evaluation.

Batches are merged with the parallel form of Welford's update (Chan, Golub and LeVeque 1979), which
stays accurate when one merged batch is much smaller or larger than the running count.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# The default floor of the scale `normalize_obs` divides by (sqrt(var + floor^2)): 1e-4, as var + 1e-8.
STD_FLOOR = 1e-4


@struct.dataclass
class ObsStats:
    """Running statistics of observations.

    Attributes:
        count: f32[]: number of observations merged so far.
        mean: f32[obs_size].
        m2: f32[obs_size]: sum of squared deviations from the mean.
    """

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @property
    def var(self) -> jax.Array:
        """Population variance; 1 before any data so that normalising starts as the identity."""
        return jnp.where(self.count > 0, self.m2 / jnp.maximum(self.count, 1.0), 1.0)


def init_obs_stats(obs_size: int) -> ObsStats:
    """Empty statistics: normalising with them is the identity."""
    zeros = jnp.zeros((obs_size,), jnp.float32)
    return ObsStats(count=jnp.zeros((), jnp.float32), mean=zeros, m2=zeros)


def update_obs_stats(stats: ObsStats, obs: jax.Array, weight: jax.Array | None = None) -> ObsStats:
    """Merges a batch of observations into the running statistics.

    Args:
        stats: statistics so far.
        obs: f32[N, obs_size].
        weight: optional f32/bool[N]; rows with weight 0 are left out (the learner passes 0 for rows
            with non-finite values, so one NaN cannot poison the statistics).

    Returns:
        The merged statistics.
    """
    w = jnp.ones(obs.shape[:1], jnp.float32) if weight is None else weight.astype(jnp.float32)
    # NaN * 0 is NaN, so excluded rows must be zeroed, not just weighted by 0.
    x = jnp.where(w[:, None] > 0, obs, 0.0)
    n_b = jnp.sum(w)
    mean_b = jnp.sum(w[:, None] * x, axis=0) / jnp.maximum(n_b, 1.0)
    m2_b = jnp.sum(w[:, None] * jnp.square(x - mean_b), axis=0)
    n = stats.count + n_b
    delta = mean_b - stats.mean
    frac_b = n_b / jnp.maximum(n, 1.0)
    mean = stats.mean + delta * frac_b
    m2 = stats.m2 + m2_b + jnp.square(delta) * stats.count * frac_b
    return ObsStats(count=n, mean=mean, m2=m2)


def obs_std(stats: ObsStats, floor: float = STD_FLOOR) -> jax.Array:
    """f32[obs_size]: the scale `normalize_obs` divides by, ``sqrt(var + floor^2)`` (an exported policy's)."""
    return jnp.sqrt(stats.var + floor * floor)


def normalize_obs(stats: ObsStats, obs: jax.Array, clip: float = 10.0, floor: float = STD_FLOOR) -> jax.Array:
    """Standardises observations (any leading shape) by ``sqrt(var + floor^2)`` and clips them to
    ``[-clip, clip]``. The floor keeps a feature that has not varied yet (the target's pose while every
    episode starts from one demonstration's states) from turning a change of millimetres into ``clip``."""
    z = (obs - stats.mean) * jax.lax.rsqrt(stats.var + floor * floor)
    return jnp.clip(z, -clip, clip)
