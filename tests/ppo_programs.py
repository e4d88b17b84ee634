"""Compiled PPO programs shared by the tests in ``test_ppo_*.py`` (each built once per pytest run).

Compiles dominate test time on a small CPU, so the probes train as one vmapped program over a
`ProbeBank` (one lane per probe and seed), and the M2 program reuses the M1 program's config and lanes.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from winjax.ppo import HParams, PPOConfig, demo_set_from_episodes, make_ppo, stack_hparams
from winjax.ppo import probes as P

GAMMA = 0.8
SEEDS = 2

PROBES = (
    P.ConstantRewardProbe(),
    P.ObsRewardProbe(),
    P.TwoStepProbe(),
    P.TruncationProbe(time_limit=4),
    P.ActionRewardProbe(target=0.5),
    P.ObsActionProbe(scale=0.5),
    P.DelayedActionProbe(target=-0.5),
    P.NonFiniteProbe(base=P.TruncationProbe(time_limit=4), reward_at=1, obs_at=2),
)
NONFINITE_LANE_PROBE = len(PROBES) - 1

CONFIG = PPOConfig(
    num_envs=8,
    unroll_length=8,
    num_minibatches=2,
    num_epochs=4,
    num_updates=200,
    policy_hidden=(16, 16),
    value_hidden=(16, 16),
    demo_slot=16,
)
HP = HParams.create(gamma=GAMMA, gae_lambda=0.95, policy_lr=3e-3, value_lr=1e-2)

# Demonstrations for the M2 program (random data of the bank's sizes: the slot mechanics do not care
# what the rows mean). Demo 0 has 12 valid rows, demo 1 has 5; the slot has 16.
DEMO_LENGTHS = (12, 5)


def bank(index=0) -> P.ProbeBank:
    return P.ProbeBank(PROBES, index)


def lanes() -> tuple[jax.Array, jax.Array]:
    """Probe index and PRNG key of each lane: ``SEEDS`` lanes per probe."""
    index = jnp.repeat(jnp.arange(len(PROBES)), SEEDS)
    return index, jax.random.split(jax.random.key(0), index.shape[0])


@functools.cache
def demos():
    rng = np.random.default_rng(0)
    size = bank().observation_size
    t_max = max(DEMO_LENGTHS)
    mask = np.arange(t_max)[None] < np.array(DEMO_LENGTHS)[:, None]
    shape = (len(DEMO_LENGTHS), t_max)
    return demo_set_from_episodes(
        rng.normal(size=shape + (size,)),
        rng.uniform(-0.9, 0.9, size=shape + (1,)),
        rng.normal(size=shape),
        mask,
        gamma=GAMMA,
    )


def _train_m1(index, key, hp):
    return make_ppo(bank(index), CONFIG).train(key, hp)


def _train_m2(index, key, hp):
    return make_ppo(bank(index), CONFIG, demos()).train(key, hp)


@functools.cache
def m1_program():
    return jax.jit(jax.vmap(_train_m1))


@functools.cache
def m2_program():
    return jax.jit(jax.vmap(_train_m2))


def stacked(hp: HParams = HP, **per_lane) -> HParams:
    """``hp`` for every lane, with optional per-lane overrides (lists of lane values)."""
    n = lanes()[0].shape[0]
    hps = [hp] * n
    for name, values in per_lane.items():
        hps = [
            h.replace(**{name: jnp.asarray(v, getattr(h, name).dtype)})
            for h, v in zip(hps, values, strict=True)
        ]
    return stack_hparams(hps)


@functools.cache
def m1_result():
    index, keys = lanes()
    return jax.block_until_ready(m1_program()(index, keys, stacked()))
