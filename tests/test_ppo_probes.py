"""Probe environments learned to their known optimum (one vmapped program for all probes and seeds)."""

import jax
import jax.numpy as jnp
import numpy as np
import ppo_programs as prog
import pytest

from winjax.ppo import make_ppo

VALUE_PROBES = [i for i, p in enumerate(prog.PROBES) if hasattr(p, "optimal_value")]
ACTION_PROBES = [i for i, p in enumerate(prog.PROBES) if hasattr(p, "optimal_action")]


@pytest.fixture(scope="package")
def result():
    return prog.m1_result()


@pytest.fixture(scope="package")
def ppo():
    # Only used to evaluate learners: the networks do not depend on the bank's index.
    return make_ppo(prog.bank(0), prog.CONFIG)


def _lane_learners(result, probe_index):
    lanes = np.flatnonzero(np.asarray(prog.lanes()[0]) == probe_index)
    return [jax.tree.map(lambda x, i=i: x[i], result.learner) for i in lanes]


@pytest.mark.parametrize("probe_index", VALUE_PROBES, ids=lambda i: type(prog.PROBES[i]).__name__)
def test_value_probe_learned(result, ppo, probe_index):
    probe = prog.PROBES[probe_index]
    target = probe.optimal_value(prog.GAMMA)
    for learner in _lane_learners(result, probe_index):
        value = ppo.value(learner, ppo.env.pad(probe.test_obs))
        np.testing.assert_allclose(value, target, rtol=0.03, atol=0.03)


def test_truncation_probe_needs_bootstrap(result, ppo):
    """The learned value is 1/(1-γ), far from what treating the time limit as terminal would give."""
    probe_index = next(i for i, p in enumerate(prog.PROBES) if type(p).__name__ == "TruncationProbe")
    probe = prog.PROBES[probe_index]
    wrong = probe.value_if_truncation_terminates(prog.GAMMA)
    right = float(probe.optimal_value(prog.GAMMA)[0])
    assert right - wrong > 2.0
    for learner in _lane_learners(result, probe_index):
        value = float(ppo.value(learner, ppo.env.pad(probe.test_obs))[0])
        assert abs(value - right) < 0.1 * (right - wrong)


@pytest.mark.parametrize("probe_index", ACTION_PROBES, ids=lambda i: type(prog.PROBES[i]).__name__)
def test_action_probe_learned(result, ppo, probe_index):
    probe = prog.PROBES[probe_index]
    for learner in _lane_learners(result, probe_index):
        action = ppo.act(learner, ppo.env.pad(probe.test_obs))
        np.testing.assert_allclose(action, probe.optimal_action(), atol=0.1)


def test_learning_improves_return(result):
    """Action probes: the training return of the last updates beats the first ones."""
    index = np.asarray(prog.lanes()[0])
    for probe_index in ACTION_PROBES:
        ret = np.asarray(result.metrics["train/episode_return"])[index == probe_index]
        assert np.all(ret[:, -20:].mean(1) > ret[:, :5].mean(1) + 0.1)


def test_nonfinite_rows_detected_and_left_out(result):
    """A NaN reward (episode step 1) and a NaN observation (made by step 2) are counted exactly."""
    index = np.asarray(prog.lanes()[0])
    counts = np.asarray(result.metrics["health/nonfinite_rows"])
    cfg = prog.CONFIG
    # Per 4-step episode: step 1's reward, step 2's terminal obs, and step 3's obs are non-finite.
    expected = cfg.num_envs * cfg.unroll_length * 3 // 4
    assert np.all(counts[index == prog.NONFINITE_LANE_PROBE] == expected)
    assert np.all(counts[index != prog.NONFINITE_LANE_PROBE] == 0)
    # Nothing non-finite reached the parameters or the statistics.
    lanes = index == prog.NONFINITE_LANE_PROBE
    for leaf in jax.tree.leaves((result.learner.params, result.learner.obs_stats)):
        assert np.all(np.isfinite(np.asarray(leaf)[lanes]))
    for name in ("ppo/policy_loss", "ppo/value_loss", "ppo/approx_kl", "ppo/grad_norm", "train/reward_mean"):
        assert np.all(np.isfinite(np.asarray(result.metrics[name])[lanes])), name
    assert int(np.sum(result.metrics["health/nonfinite_grads"])) == 0
    # The policy never saw the NaN observations (zeroed first), so it gave no NaN action.
    assert int(np.sum(result.metrics["health/nonfinite_actions"])) == 0


def test_metrics_shapes_and_counters(result):
    n_lanes = prog.lanes()[0].shape[0]
    assert result.metrics["ppo/policy_loss"].shape == (n_lanes, prog.CONFIG.num_updates)
    np.testing.assert_array_equal(result.metrics["train/update_idx"][0], np.arange(prog.CONFIG.num_updates))
    assert np.all(np.asarray(result.learner.update_idx) == prog.CONFIG.num_updates)
    steps = prog.CONFIG.num_epochs * prog.CONFIG.num_minibatches
    assert np.all(np.asarray(result.metrics["ppo/sgd_steps"]) == steps)  # no target KL in this config
    assert np.all(np.asarray(result.metrics["demo/rows"]) == 0)
    # The normaliser saw every finite observation of every update.
    total = prog.CONFIG.num_updates * prog.CONFIG.batch_size
    counts = np.asarray(result.learner.obs_stats.count)
    index = np.asarray(prog.lanes()[0])
    assert np.all(counts[index != prog.NONFINITE_LANE_PROBE] == total)
    assert np.all(counts[index == prog.NONFINITE_LANE_PROBE] == total // 4)


def test_seeds_differ(result):
    a, b = _lane_learners(result, 0)
    leaves = zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True)
    assert any(not jnp.array_equal(x, y) for x, y in leaves)
