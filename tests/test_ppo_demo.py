"""Demonstration injection: slot contents and fraction, the paper strategy, and N = 0 == M1."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import ppo_programs as prog
import pytest

from winjax.ppo import (
    LOG_PROB_PAPER,
    STRATEGIES,
    Batch,
    HParams,
    demo_set_from_episodes,
    fill_slot,
    make_ppo,
)
from winjax.ppo.strategies.slot import demo_slot


def _rows(n, start, is_demo, valid=None):
    """A Batch whose every field encodes the row: obs = start + i, etc."""
    i = jnp.arange(n, dtype=jnp.float32) + start
    weight = jnp.ones(n) if valid is None else jnp.asarray(valid, jnp.float32)
    return Batch(
        obs=jnp.stack([i, -i], axis=1),
        action=i[:, None] / 100.0,
        log_prob=i + 0.1,
        value=i + 0.2,
        advantage=i + 0.3,
        returns=i + 0.4,
        weight=weight,
        is_demo=jnp.full(n, is_demo),
    )


def _slot(rows, hp, update_idx, size, key=0):
    return demo_slot(
        STRATEGIES["paper"], rows, jax.random.key(key), hp, jnp.int32(update_idx), size, None, None, None
    )


def test_slot_takes_whole_short_demo_while_active():
    agent = _rows(10, 0.0, False)
    demo = _rows(6, 100.0, True, valid=[1, 1, 1, 1, 0, 0])
    hp = HParams.create(demo_updates=3)
    batch = fill_slot(agent, _slot(demo, hp, update_idx=2, size=5))
    is_demo = np.asarray(batch.is_demo)
    # The slot is the last 5 rows; its first 4 positions take the 4 valid demo rows, each once.
    np.testing.assert_array_equal(is_demo, [0, 0, 0, 0, 0, 1, 1, 1, 1, 0])
    assert sorted(np.asarray(batch.obs[5:9, 0]).tolist()) == [100.0, 101.0, 102.0, 103.0]
    # Every field of a demo row comes from the same demo row.
    picked = np.asarray(batch.obs[5:9, 0]) - 100.0
    np.testing.assert_allclose(batch.returns[5:9], picked + 100.4, rtol=1e-6)
    np.testing.assert_allclose(batch.action[5:9, 0], (picked + 100.0) / 100.0, rtol=1e-6)
    # Agent rows outside the slot, and the slot position the demo could not fill, are untouched.
    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(agent), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[:5], np.asarray(b)[:5])
        np.testing.assert_array_equal(np.asarray(a)[9:], np.asarray(b)[9:])


def test_slot_holds_agent_rows_after_n_updates():
    agent = _rows(10, 0.0, False)
    demo = _rows(6, 100.0, True)
    hp = HParams.create(demo_updates=3)
    for k in (3, 4, 50):
        batch = fill_slot(agent, _slot(demo, hp, update_idx=k, size=5))
        for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(agent), strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fraction, expected", [(1.0, 5), (0.6, 3), (0.0, 0)])
def test_slot_fraction_of_long_demo(fraction, expected):
    agent = _rows(10, 0.0, False)
    demo = _rows(8, 100.0, True)
    hp = HParams.create(demo_updates=1, demo_fraction=fraction)
    batch = fill_slot(agent, _slot(demo, hp, update_idx=0, size=5))
    is_demo = np.asarray(batch.is_demo)
    assert is_demo.sum() == expected
    assert np.all(is_demo[5 : 5 + expected]) and not np.any(is_demo[:5])
    picked = np.asarray(batch.obs[5 : 5 + expected, 0])
    assert len(set(picked.tolist())) == expected and np.all(picked >= 100.0)


def test_long_demo_subset_changes_between_updates():
    demo = _rows(40, 100.0, True)
    hp = HParams.create(demo_updates=1)
    a = _slot(demo, hp, update_idx=0, size=5, key=1)
    b = _slot(demo, hp, update_idx=0, size=5, key=2)
    assert not np.array_equal(a.rows.obs, b.rows.obs)


def test_demo_set_from_episodes_is_the_papers_complement():
    reward = [[-0.1, 1.0, 2.0, 7.0]]
    mask = [[True, True, True, False]]
    obs = np.arange(8, dtype=np.float32).reshape(1, 4, 2)
    demos = demo_set_from_episodes(obs, np.zeros((1, 4, 1)), reward, mask, gamma=0.9)
    # V(s) = r + 0.9 V(s'), from the last valid row: 2, 1 + 1.8, -0.1 + 0.9 * 2.8.
    np.testing.assert_allclose(demos.value[0], [2.42, 2.8, 2.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(demos.log_prob[0, :3], math.log(0.75))
    # s' is the next row's s; the terminal row's s' is its own s.
    np.testing.assert_array_equal(demos.next_obs[0, :3], obs[0, [1, 2, 2]])


def test_paper_strategy_advantages_from_stored_fields():
    """A subsampled demo (stored v not consistent with its rows): GAE over the stored rows by hand."""
    reward = np.array([[0.0, 0.0, 0.0, 0.0], [-0.1, 1.0, 2.0, 0.0]], np.float32)
    value = np.array([[0.0] * 4, [2.0, 2.5, 2.0, 0.0]], np.float32)
    mask = np.array([[1, 1, 1, 1], [1, 1, 1, 0]], bool)
    base = demo_set_from_episodes(np.zeros((2, 4, 2)), np.full((2, 4, 1), 0.5), reward, mask)
    demos = base.replace(value=jnp.asarray(value))
    hp = HParams.create(gamma=0.9, gae_lambda=0.5, demo_index=1)
    ppo = make_ppo(prog.bank(0), prog.CONFIG, demos)
    rows = ppo.prepare_demos(hp)
    # δ = (-0.1 + 0.9*2.5 - 2, 1 + 0.9*2 - 2.5, 2 - 2) = (0.15, 0.3, 0); A = (0.15 + 0.45*0.3, 0.3, 0).
    np.testing.assert_allclose(rows.advantage, [0.285, 0.3, 0.0, 0.0], atol=1e-6)
    # Value targets: discounted reward-to-go along the stored rows.
    np.testing.assert_allclose(rows.returns[:3], [2.42, 2.8, 2.0], rtol=1e-6)
    np.testing.assert_allclose(rows.log_prob[:3], LOG_PROB_PAPER)
    np.testing.assert_array_equal(rows.weight, [1, 1, 1, 0])
    np.testing.assert_array_equal(rows.value, value[1])


def test_tanh_policy_demo_actions_stay_inside_bounds():
    cfg = dataclasses.replace(prog.CONFIG, policy="tanh")
    demos = demo_set_from_episodes(
        np.zeros((1, 2, 2)), np.array([[[1.0], [-1.0]]]), np.zeros((1, 2)), np.ones((1, 2), bool)
    )
    rows = make_ppo(prog.bank(0), cfg, demos).prepare_demos(HParams.create())
    assert np.all(np.isfinite(rows.action))


# --- the M2 program: same config and lanes as the M1 probe program ---------------------------------


@pytest.fixture(scope="package")
def m1():
    return prog.m1_result()


@pytest.fixture(scope="package")
def m2_n0():
    index, keys = prog.lanes()
    return jax.block_until_ready(prog.m2_program()(index, keys, prog.stacked()))


N_DEMO = 3
LANE_SETTINGS = [(1.0, 0), (0.5, 0), (1.0, 1), (0.25, 1)]  # (demo_fraction, demo_index), cycled


@pytest.fixture(scope="package")
def m2_active():
    index, keys = prog.lanes()
    n = index.shape[0]
    settings = [LANE_SETTINGS[i % len(LANE_SETTINGS)] for i in range(n)]
    hp = prog.stacked(
        prog.HP.replace(demo_updates=jnp.int32(N_DEMO)),
        demo_fraction=[f for f, _ in settings],
        demo_index=[d for _, d in settings],
    )
    return settings, jax.block_until_ready(prog.m2_program()(index, keys, hp))


def _leaves(tree):
    return [
        jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x
        for x in jax.tree.leaves(tree)
    ]


def test_n0_is_bit_identical_to_m1(m1, m2_n0):
    a, b = _leaves(m1), _leaves(m2_n0)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_demo_rows_per_update(m2_active):
    settings, result = m2_active
    rows = np.asarray(result.metrics["demo/rows"])
    active = np.asarray(result.metrics["demo/active"])
    slot = prog.CONFIG.demo_slot
    for lane, (fraction, demo_index) in enumerate(settings):
        expected = min(round(fraction * slot), prog.DEMO_LENGTHS[demo_index])
        np.testing.assert_array_equal(rows[lane, :N_DEMO], expected)
        np.testing.assert_array_equal(rows[lane, N_DEMO:], 0)
        np.testing.assert_array_equal(active[lane], np.arange(prog.CONFIG.num_updates) < N_DEMO)


def test_demo_statistics_recorded(m2_active):
    _, result = m2_active
    m = result.metrics
    ratio, clip = np.asarray(m["demo/ratio"]), np.asarray(m["demo/clip_frac"])
    assert np.all(ratio[:, :N_DEMO] > 0) and np.all(ratio[:, N_DEMO:] == 0)
    assert np.all((clip >= 0) & (clip <= 1))
    # Dense demos whose stored v is the return-to-go at the run's γ: every δ is 0, so the paper's
    # buffer gives them zero advantage; normalisation then shifts them to -mean/std of the batch.
    np.testing.assert_allclose(m["demo/abs_adv_raw"][:, :N_DEMO], 0.0, atol=1e-5)
    assert np.all(np.asarray(m["demo/abs_adv"])[:, :N_DEMO] > 0)


def test_demo_run_differs_from_m1_while_active(m1, m2_active):
    _, result = m2_active
    assert not np.array_equal(m1.metrics["ppo/value_loss"][:, 0], result.metrics["ppo/value_loss"][:, 0])
