"""``sil``: self-imitation (Oh et al. 2018) on the demo rows, and with ``PPOConfig.sil_agent_rows`` on
the agent's own rows whose episode ended in a success within the unroll."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from winjax.checks import NONNEGATIVE, hparam
from winjax.ppo.losses import masked_mean
from winjax.ppo.strategies.base import Strategy


@struct.dataclass
class SilHParams:
    """``hp.sil``: the ``sil`` strategy's self-imitation loss."""

    coef: jax.Array = hparam(1.0, NONNEGATIVE, "``sil``: weight of the self-imitation loss.")
    value_coef: jax.Array = hparam(
        0.01,
        NONNEGATIVE,
        "``sil``: β, weight of its value term ``(β/2) E[((G - V)+)^2]`` (0.01 as in "
        "junhyukoh/self-imitation-learning).",
    )


def sil_terms(
    log_prob: jax.Array, value: jax.Array, returns: jax.Array, weight: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Self-imitation: ``(E[-log π(a|s) (G - V)+], E[((G - V)+)^2] / 2)``.

    The clipped advantage is a constant for the policy term (no gradient into the critic from it);
    the value term trains the critic towards G where G beats V. Means are over rows of nonzero weight.
    """
    adv = jnp.maximum(returns - value, 0.0)
    policy = masked_mean(-log_prob * jax.lax.stop_gradient(adv), weight)
    value_term = 0.5 * masked_mean(jnp.square(adv), weight)
    return policy, value_term


def episode_success(reward: jax.Array, done: jax.Array, truncated: jax.Array) -> jax.Array:
    """bool[T, B]: the row's episode ends within the unroll in a success (a termination with positive
    reward: the window task's installation; its collision reward is negative)."""
    success = done & ~truncated & (reward > 0)

    def backward(nxt, row):
        s, d = row
        out = jnp.where(d, s, nxt)
        return out, out

    _, out = jax.lax.scan(backward, jnp.zeros_like(done[0]), (success, done), reverse=True)
    return out


def _flatten_env_major(x: jax.Array) -> jax.Array:
    return jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])


class Sil(Strategy):
    """``sil_coef · (policy term + sil_value_coef · value term)`` of `sil_terms` while ``k < N``."""

    kind = "loss"
    hparams = SilHParams
    metrics = {"sil/loss": np.float32(0.0), "sil/rows": np.float32(0.0)}
    off = {"sil_coef": 0.0}

    def row_extra(self, ppo, traj, batch):
        if not ppo.config.sil_agent_rows:
            return None
        ok = episode_success(traj.reward, traj.done, traj.truncated) & traj.finite
        return _flatten_env_major(ok).astype(jnp.float32) * (1.0 - batch.is_demo.astype(jnp.float32))

    def loss(self, ppo, params, obs_stats, rows, hp, update_idx, minibatch, extra, log_prob):
        nets = ppo.networks
        active = update_idx < hp.demo.updates
        value = nets.value(params.value, obs_stats, rows.obs)
        lp, v, g, sw = log_prob, value, rows.to_go, rows.weight
        if extra is not None:
            agent_lp = nets.dist(params.policy, obs_stats, minibatch.obs).log_prob(minibatch.action)
            agent_v = nets.value(params.value, obs_stats, minibatch.obs)
            lp = jnp.concatenate([lp, agent_lp])
            v = jnp.concatenate([v, agent_v])
            g = jnp.concatenate([g, minibatch.returns])
            sw = jnp.concatenate([sw, extra * minibatch.weight])
        policy_term, value_term = sil_terms(lp, v, g, sw)
        sil = jnp.where(active, hp.sil.coef * (policy_term + hp.sil.value_coef * value_term), 0.0)
        return sil, {"sil/loss": sil, "sil/rows": jnp.where(active, jnp.sum(sw), 0.0)}
