"""GAE, the PPO loss, the normaliser and the action distribution against hand-worked numbers."""

import math

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from winjax.ppo import (
    ActionDist,
    Batch,
    HParams,
    compute_gae,
    init_obs_stats,
    normalize_advantage,
    normalize_obs,
    update_obs_stats,
)
from winjax.ppo.losses import ppo_terms
from winjax.ppo.normalize import ObsStats, obs_std

# Two columns with the same numbers: column 0 terminates at t = 1, column 1 is truncated at t = 1.
REWARD = [[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]
VALUE = [[0.5, 0.5], [1.0, 1.0], [1.5, 1.5]]
NEXT_VALUE = [[1.0, 1.0], [9.0, 9.0], [4.0, 4.0]]  # row 1: V(terminal_obs); row 2: bootstrap
DONE = [[False, False], [True, True], [False, False]]
TRUNCATED = [[False, False], [False, True], [False, False]]


def _gae(valid=None):
    arr = lambda x, dt=jnp.float32: jnp.asarray(x, dt)  # noqa: E731
    return compute_gae(
        arr(REWARD),
        arr(VALUE),
        arr(NEXT_VALUE),
        arr(DONE, bool),
        arr(TRUNCATED, bool),
        0.5,
        0.5,
        valid=None if valid is None else arr(valid, bool),
    )


def test_gae_truncation_vs_termination():
    gae = _gae()
    # γ = λ = 0.5. δ = (1 + 0.5*1 - 0.5, 2 - 1 [terminated] | 2 + 0.5*9 - 1 [truncated], 3 + 0.5*4 - 1.5)
    # A_2 = 3.5; A_1 = δ_1 (the trace is cut at done); A_0 = δ_0 + 0.25 * A_1.
    np.testing.assert_allclose(gae.advantage, [[1.25, 2.375], [1.0, 5.5], [3.5, 3.5]], rtol=1e-6)
    np.testing.assert_allclose(gae.returns, [[1.75, 2.875], [2.0, 6.5], [5.0, 5.0]], rtol=1e-6)


def test_gae_invalid_row_cuts_the_trace():
    gae = _gae(valid=[[True, True], [False, True], [True, True]])
    np.testing.assert_allclose(gae.advantage[:, 0], [1.0, 0.0, 3.5], rtol=1e-6)


def test_gae_lambda_one_is_monte_carlo():
    reward = jnp.array([[1.0], [2.0], [3.0]])
    value = jnp.array([[0.3], [-0.7], [2.0]])
    next_value = jnp.concatenate([value[1:], jnp.array([[0.0]])])
    done = jnp.array([[False], [False], [True]])
    gae = compute_gae(reward, value, next_value, done, jnp.zeros_like(done), 0.9, 1.0)
    np.testing.assert_allclose(gae.returns[:, 0], [1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3], rtol=1e-6)


def _worked_batch(old_value=(1.0, 2.0, 3.0, 4.0)):
    # Rows 0-2 are agent rows, row 3 a demo row with the paper's stored log p.
    return Batch(
        obs=jnp.zeros((4, 1)),
        action=jnp.zeros((4, 1)),
        log_prob=jnp.array([0.0, 0.0, 0.0, math.log(0.75)]),
        value=jnp.asarray(old_value),
        advantage=jnp.array([1.0, 2.0, -1.0, -0.5]),
        returns=jnp.array([1.5, 2.0, 2.0, 4.0]),
        weight=jnp.ones(4),
        is_demo=jnp.array([False, False, False, True]),
    )


# Current policy: ratios (1.5, 0.5, 1.1, 2.0); current values (1, 2, 3, 4); entropy 1 everywhere.
LOG_PROB = jnp.array([math.log(1.5), math.log(0.5), math.log(1.1), math.log(1.5)])
VALUE_NOW = jnp.array([1.0, 2.0, 3.0, 4.0])
HP = HParams.create(clip_eps=0.2, value_clip_eps=0.2, vf_coef=0.5, ent_coef=0.01)


def test_ppo_loss_worked_example():
    loss, stats = ppo_terms(LOG_PROB, jnp.ones(4), VALUE_NOW, _worked_batch(), HP, clip_value=False)
    # Surrogates min(ρA, clip(ρ)A): (min(1.5, 1.2), min(1.0, 1.6), min(-1.1, -1.1), min(-1.0, -0.6))
    # = (1.2, 1.0, -1.1, -1.0), mean 0.025.
    np.testing.assert_allclose(stats.policy_loss, -0.025, rtol=1e-5)
    # Squared errors (0.25, 0, 1, 0): 0.5 * mean = 0.15625.
    np.testing.assert_allclose(stats.value_loss, 0.15625, rtol=1e-6)
    np.testing.assert_allclose(stats.entropy, 1.0, rtol=1e-6)
    np.testing.assert_allclose(loss, -0.025 + 0.5 * 0.15625 - 0.01, rtol=1e-5)
    # KL and clip fraction over agent rows only: (ρ - 1) - ln ρ for ρ = 1.5, 0.5, 1.1.
    kl = ((0.5 - math.log(1.5)) + (-0.5 - math.log(0.5)) + (0.1 - math.log(1.1))) / 3
    np.testing.assert_allclose(stats.approx_kl, kl, rtol=1e-5)
    np.testing.assert_allclose(stats.clip_frac, 2 / 3, rtol=1e-6)
    # Demo statistics over the demo row: ratio 1.5 / 0.75.
    np.testing.assert_allclose(stats.demo_rows, 1.0)
    np.testing.assert_allclose(stats.demo_ratio, 2.0, rtol=1e-5)
    np.testing.assert_allclose(stats.demo_clip_frac, 1.0)
    np.testing.assert_allclose(stats.demo_abs_adv, 0.5)


def test_clipped_value_loss_worked_example():
    batch = _worked_batch(old_value=(0.5, 2.0, 3.5, 4.0))
    _, stats = ppo_terms(LOG_PROB, jnp.ones(4), VALUE_NOW, batch, HP, clip_value=True)
    # Row 0: clipped V = 0.5 + 0.2 -> (0.7 - 1.5)^2 = 0.64 > 0.25; row 2: 3.5 - 0.2 -> 1.69 > 1.
    np.testing.assert_allclose(stats.value_loss, 0.5 * (0.64 + 1.69) / 4, rtol=1e-5)


def test_zero_weight_rows_do_not_count():
    batch = _worked_batch().replace(weight=jnp.array([1.0, 1.0, 1.0, 0.0]))
    _, stats = ppo_terms(LOG_PROB, jnp.ones(4), VALUE_NOW, batch, HP, clip_value=False)
    np.testing.assert_allclose(stats.policy_loss, -(1.2 + 1.0 - 1.1) / 3, rtol=1e-5)
    assert float(stats.demo_rows) == 0.0 and float(stats.demo_ratio) == 0.0


def test_policy_gradient_sign():
    """Raising the log-prob of a positive-advantage row lowers the loss."""
    batch = _worked_batch().replace(advantage=jnp.array([1.0, 0.0, 0.0, 0.0]))
    grad = jax.grad(lambda lp: ppo_terms(lp, jnp.ones(4), VALUE_NOW, batch, HP, False)[0])(
        jnp.zeros(4).at[3].set(math.log(0.75))
    )
    assert grad[0] < 0 and grad[1] == 0


def test_normalize_advantage_ignores_zero_weight_rows():
    adv = jnp.array([1.0, 3.0, 100.0])
    out = normalize_advantage(adv, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(out[:2], [-1.0, 1.0], rtol=1e-6)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 7))
def test_obs_stats_parallel_update_matches_numpy(seed, split):
    rng = np.random.default_rng(seed)
    data = rng.normal(3.0, 2.0, size=(8, 3)).astype(np.float32)
    # Two batches given as weights over the same rows, so that every example reuses one compile.
    first = jnp.arange(8) < split
    stats = update_obs_stats(init_obs_stats(3), jnp.asarray(data), first)
    stats = update_obs_stats(stats, jnp.asarray(data), ~first)
    np.testing.assert_allclose(stats.count, 8)
    np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-4, atol=1e-5)


def test_obs_stats_leave_out_nonfinite_rows():
    data = jnp.array([[1.0, 2.0], [jnp.nan, 5.0], [3.0, 6.0]])
    stats = update_obs_stats(init_obs_stats(2), data, weight=jnp.array([1.0, 0.0, 1.0]))
    np.testing.assert_allclose(stats.mean, [2.0, 4.0])
    np.testing.assert_allclose(stats.var, [1.0, 4.0])
    z = normalize_obs(stats, jnp.array([4.0, 4.0]))
    np.testing.assert_allclose(z, [2.0, 0.0], rtol=1e-4)


def test_std_floor_scales_a_feature_that_never_varied():
    """A feature constant so far (the target's pose under one demonstration's starts): by default a
    change of 2 cm is clipped at 10 standard deviations; with a floor of 0.01 it is 2."""
    data = jnp.array([[0.5, 1.0], [0.5, 3.0]])
    stats = update_obs_stats(init_obs_stats(2), data)
    x = jnp.array([0.52, 2.0])
    np.testing.assert_allclose(normalize_obs(stats, x), [10.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(normalize_obs(stats, x, floor=0.01), [2.0, 0.0], rtol=1e-3, atol=1e-6)
    # The default divides by sqrt(var + 1e-8), bit for bit.
    var = jnp.array([0.0, 1e-9, 0.3, 2.0], jnp.float32)
    stats = ObsStats(count=jnp.float32(4.0), mean=jnp.zeros(4), m2=4.0 * var)
    assert np.array_equal(np.asarray(obs_std(stats)), np.asarray(jnp.sqrt(stats.var + 1e-8)))


def test_empty_stats_normalise_as_identity():
    x = jnp.array([0.3, -2.0])
    np.testing.assert_allclose(normalize_obs(init_obs_stats(2), x), x, rtol=1e-6)


def test_gaussian_log_prob_and_entropy():
    dist = ActionDist(mean=jnp.array([0.2, -0.1]), log_std=jnp.log(jnp.array([0.5, 2.0])))
    u = jnp.array([0.7, 1.0])
    expected = sum(
        -0.5 * ((x - m) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
        for x, m, s in [(0.7, 0.2, 0.5), (1.0, -0.1, 2.0)]
    )
    np.testing.assert_allclose(dist.log_prob(u), expected, rtol=1e-6)
    h = sum(0.5 * math.log(2 * math.pi * math.e * s**2) for s in (0.5, 2.0))
    np.testing.assert_allclose(dist.entropy(), h, rtol=1e-6)
    np.testing.assert_allclose(dist.mode(), [0.2, -0.1])


def test_tanh_log_prob_is_a_density_on_the_action_interval():
    """exp(log_prob) of the squashed action integrates to 1 over (-1, 1) (change of variables)."""
    dist = ActionDist(mean=jnp.array([0.4]), log_std=jnp.array([math.log(0.8)]), squash=True)
    a = jnp.linspace(-1 + 1e-6, 1 - 1e-6, 200001)
    density = jnp.exp(dist.log_prob(jnp.arctanh(a)[:, None]))
    np.testing.assert_allclose(jnp.trapezoid(density, a), 1.0, atol=2e-3)
    # Stable far in the tail, where tanh(u) rounds to ±1.
    assert np.isfinite(dist.log_prob(jnp.array([30.0])))
    np.testing.assert_allclose(dist.to_env(dist.from_env(jnp.array([0.5]))), 0.5, rtol=1e-6)
