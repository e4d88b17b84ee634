"""Warm starts on the run's demo before the first update (``PPOConfig.bc_steps``, ``critic_steps``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from winjax.ppo.losses import masked_mean, optimizer
from winjax.ppo.normalize import update_obs_stats


def warm_start(ppo, learner, hp):
    """Behaviour cloning and critic regression on the run's demo before the first update.

    The normaliser is seeded with the demo's observations, so that the warm-started networks see
    the inputs they were fitted on. Adam at ``hp.warmstart.lr`` on all valid rows, full batch.
    Applied only when ``hp.demo.updates > 0``: with N = 0 the initial learner is M1's.
    """
    cfg, nets = ppo.config, ppo.networks
    rows = ppo.prepare_demos(hp)
    stats = learner.obs_stats
    if cfg.normalize_obs:
        stats = update_obs_stats(stats, rows.obs, rows.weight)
    opt = optimizer(hp.warmstart.lr, jnp.float32(jnp.inf), cfg.adam_eps)

    def fit(params, loss, steps):
        def body(carry, _):
            p, s = carry
            grads = jax.grad(loss)(p)
            upd, s = opt.update(grads, s, p)
            return (optax.apply_updates(p, upd), s), None

        (params, _), _ = jax.lax.scan(body, (params, opt.init(params)), None, length=steps)
        return params

    params = learner.params
    w = rows.weight
    if cfg.bc_steps:
        bc = lambda p: -masked_mean(nets.dist(p, stats, rows.obs).log_prob(rows.action), w)  # noqa: E731
        params = params.replace(policy=fit(params.policy, bc, cfg.bc_steps))
    if cfg.critic_steps:
        mse = lambda p: 0.5 * masked_mean(jnp.square(nets.value(p, stats, rows.obs) - rows.to_go), w)  # noqa: E731
        params = params.replace(value=fit(params.value, mse, cfg.critic_steps))
    warm = learner.replace(params=params, obs_stats=stats)
    use = hp.demo.updates > 0
    return jax.tree.map(lambda a, b: jnp.where(use, a, b), warm, learner)
