"""The paper's preprocessing into 6-tuples, checked by hand on a three-phase episode, and the other rules."""

import math

import numpy as np
import pytest
from test_demos_format import tiny_arrays, tiny_meta

from winjax.demos.preprocess import METHODS, select_states, to_demo_set
from winjax.demos.schema import Demos
from winjax.scene import build_scene

PENALTY = -1 / 3000
MAX_DELTA = np.full(7, 0.025, np.float32)


@pytest.fixture(scope="module")
def three_phase():
    """One episode of 6 steps: pickup on arriving at state 2, installation at state 6; and one of 9."""
    arrays = tiny_arrays(lengths=(6, 9), seed=3)
    r = np.full(15, PENALTY, np.float32)
    r[1], r[5] = 1.0, 2.0  # episode 0: steps 1 (-> state 2) and 5 (-> state 6)
    r[6 + 3], r[6 + 8] = 1.0, 2.0  # episode 1: pickup state 4, installation state 9
    arrays["rewards"] = r
    arrays["key_states"] = np.array([[0, 2, 6], [0, 4, 9]], np.int64)
    arrays["actions"][0] = 1.0  # a saturated action: clipped inside the bounds
    return Demos.create(arrays, tiny_meta(build_scene().config_hash))


def test_paper_tuples_by_hand(three_phase):
    d, info = to_demo_set(three_phase, MAX_DELTA, n_rows=3, method="paper")
    states = three_phase.states(0)
    assert info.kept[0].tolist() == [0, 2, 6]
    np.testing.assert_array_equal(np.asarray(d.obs[0]), states[[0, 2, 6]])
    np.testing.assert_array_equal(np.asarray(d.next_obs[0]), states[[2, 6, 6]])  # last s' = itself
    acts = three_phase.episode(0)["actions"]
    np.testing.assert_allclose(np.asarray(d.action[0, 0]), np.clip(acts[0], -0.999, 0.999))
    np.testing.assert_array_equal(np.asarray(d.action[0, 1]), acts[2])
    np.testing.assert_array_equal(np.asarray(d.action[0, 2]), np.zeros(7))  # the terminal row
    np.testing.assert_allclose(np.asarray(d.reward[0]), [PENALTY, 1.0, 2.0], rtol=1e-6)
    v2 = 2.0
    v1 = 1.0 + 0.99 * v2
    v0 = PENALTY + 0.99 * v1
    np.testing.assert_allclose(np.asarray(d.value[0]), [v0, v1, v2], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(d.log_prob[0]), [math.log(0.75)] * 3, rtol=1e-6)
    assert info.clipped[0] == 7 and info.total_clipped == 7


def test_joint_delta_actions_are_the_papers(three_phase):
    d, _ = to_demo_set(three_phase, MAX_DELTA, n_rows=3, action_source="joint_deltas")
    s = three_phase.states(0)
    want = np.clip((s[3, :7] - s[2, :7]) / MAX_DELTA, -0.999, 0.999)
    np.testing.assert_allclose(np.asarray(d.action[0, 1]), want, rtol=1e-5)


@pytest.mark.parametrize("method", [m for m in METHODS if m != "all"])
def test_every_rule_keeps_the_key_states_and_the_row_count(three_phase, method):
    d, info = to_demo_set(three_phase, MAX_DELTA, n_rows=5, method=method, seed=1)
    assert d.obs.shape == (2, 5, 21)
    for kept, keys in zip(info.kept, ([0, 2, 6], [0, 4, 9]), strict=True):
        assert len(kept) == 5 and len(set(kept.tolist())) == 5
        assert set(keys) <= set(kept.tolist()) and np.all(np.diff(kept) > 0)
    assert np.asarray(d.mask).all()
    # Rewards stay where the events are: +1 and +2 appear once per demo, at the key rows.
    for i, (pick, inst) in enumerate(((2, 6), (4, 9))):
        kept = info.kept[i].tolist()
        r = np.asarray(d.reward[i])
        assert r[kept.index(pick)] == 1.0 and r[kept.index(inst)] == 2.0
        assert np.sum(r > 0) == 2


def test_random_selection_is_seeded_and_spreads_over_the_demo():
    keys = [0, 1000, 5000]
    a = select_states(5001, keys, 300, "paper", np.random.default_rng(7))
    b = select_states(5001, keys, 300, "paper", np.random.default_rng(7))
    c = select_states(5001, keys, 300, "paper", np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # Uniform between the key states: about a fifth of the rows before the pickup.
    assert 35 < np.sum(a < 1000) < 90
    near = select_states(5001, keys, 300, "near_keys", np.random.default_rng(7))
    dist = lambda s: np.min(np.abs(s[:, None] - np.array(keys)[None]), axis=1).mean()  # noqa: E731
    assert dist(near) < 0.6 * dist(a)
    run = select_states(5001, keys, 31, "contiguous")
    assert (
        set(range(1, 11)) <= set(run.tolist())
        and set(range(4991, 5001))
        and set(range(991, 1001)) <= set(run.tolist())
    )
    even = select_states(5001, keys, 300, "even")
    assert np.max(np.diff(even)) < 2 * 5000 / 300


def test_short_demos_are_kept_whole_and_padded(three_phase):
    d, info = to_demo_set(three_phase, MAX_DELTA, n_rows=12, method="paper")
    assert np.asarray(d.mask).sum(axis=1).tolist() == [7, 10]  # T + 1 states each
    assert info.kept[0].tolist() == list(range(7))
    # With every state kept, v is the discounted return-to-go of the recorded rewards.
    r = np.concatenate([[PENALTY], three_phase.episode(0)["rewards"]])
    g = [0.0]
    for x in r[::-1]:
        g.append(x + 0.99 * g[-1])
    np.testing.assert_allclose(np.asarray(d.value[0, :7]), g[::-1][:-1], rtol=1e-5)
    assert float(np.abs(np.asarray(d.value[0, 7:])).max()) == 0.0  # padding
    with pytest.raises(ValueError, match="n_rows"):
        to_demo_set(three_phase, MAX_DELTA, n_rows=5, method="all")
    with pytest.raises(ValueError, match="key states"):
        to_demo_set(three_phase, MAX_DELTA, n_rows=2)
