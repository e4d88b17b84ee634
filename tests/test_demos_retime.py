"""Demonstrations retimed to the arm's speed: the merge keeps the joint-target path, the replay installs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from winjax.demos.bundled import bundled_env_config, load_bundled
from winjax.demos.retime import merge_actions, retime
from winjax.demos.schema import DemoError
from winjax.demos.validate import validate
from winjax.env import make_env


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float32, st.tuples(st.integers(1, 60), st.just(7)), elements=st.floats(-1, 1, width=32)),
    st.sampled_from([0.1, 0.5, 1.0]),
)
def test_merged_actions_pass_through_the_same_targets_within_the_cap(actions, cap):
    merged, last = merge_actions(actions, cap)
    assert len(merged) == len(last) and last[-1] == len(actions) - 1 and np.all(np.diff(last) > 0)
    # Each group's sum is the targets' change over it: the merged targets are a subsequence of the
    # original ones.
    np.testing.assert_allclose(
        np.cumsum(merged, 0, dtype=np.float64), np.cumsum(actions, 0, dtype=np.float64)[last], atol=1e-4
    )
    sizes = np.diff(np.concatenate([[-1], last]))
    within = np.abs(merged).max(1) <= cap + 1e-6
    assert np.all(within | (sizes == 1))  # only a lone step beyond the cap is left as it was
    # Greedy: adding the next group's first step would have broken the cap.
    for k in range(len(merged) - 1):
        assert np.abs(merged[k] + actions[last[k] + 1]).max() > cap - 1e-6


def test_merge_refuses_a_cap_that_is_not_positive():
    with pytest.raises(ValueError, match="max_action"):
        merge_actions(np.zeros((3, 7), np.float32), 0.0)


@pytest.fixture(scope="module")
def env():
    return make_env(bundled_env_config())


@pytest.fixture(scope="module")
def bundled(env):
    return load_bundled(env).select([0, 1])


def test_retimed_demos_install_in_a_few_hundred_steps_and_replay_exactly(env, bundled):
    out, info = retime(env, bundled, 1.0)
    assert info.lengths_before == tuple(int(n) for n in bundled.lengths)
    assert all(n < 400 for n in info.lengths_after) and info.max_action == (1.0, 1.0)
    assert out.metadata["retimed"]["max_action"] == 1.0
    keys = out.key_states
    assert np.all(keys[:, 0] == 0) and np.all((0 < keys[:, 1]) & (keys[:, 1] < keys[:, 2]))
    np.testing.assert_array_equal(keys[:, 2], out.lengths)
    reports = validate(env, out, length_range=(1, 400))
    assert all(r.usable and r.replay_error == 0.0 and r.installed and not r.collided for r in reports)
    assert np.abs(out.actions).max() <= 1.0


def test_a_demo_no_cap_can_install_names_the_episode(env, bundled):
    # Actions cut after the pickup: no retiming can install it.
    ep = bundled.select([0])
    arrays = dict(ep.arrays)
    pick = int(ep.key_states[0, 1])
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"][pick + 10 :] = 0.0
    from winjax.demos.schema import Demos

    broken = Demos.create(arrays, ep.metadata)
    with pytest.raises(DemoError, match="episode 0.*retimed replay that installs"):
        retime(env, broken, 1.0, min_action=0.5)


def test_the_retime_command_writes_a_checked_set_and_refuses_another_suffix(tmp_path, capsys):
    from winjax import cli
    from winjax.demos.bundled import BUNDLED_DIR
    from winjax.demos.io import load_demos

    src = f"{BUNDLED_DIR}/demo_05.npz"
    assert cli.main(["demos", "retime", src, "--out", str(tmp_path / "a.txt")]) != 0
    assert "ending in .npz" in capsys.readouterr().err and not list(tmp_path.iterdir())
    assert cli.main(["demos", "retime", src, "--out", str(tmp_path / "fast.npz")]) == 0
    printed = capsys.readouterr().out
    out = load_demos(str(tmp_path / "fast.npz"))
    assert out.num_episodes == 1 and 100 < out.lengths[0] < 400
    assert f"6287 -> {out.lengths[0]} steps" in printed
