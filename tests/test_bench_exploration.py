"""The exploration probe: its interval, its scripted plan's accounting, and its random-policy counts."""

import pytest

from winjax.bench import exploration


def test_scripted_plan_installs_and_its_return_counts_every_step(demo_env):
    row = exploration.scripted_plan(demo_env)
    assert not row["collided"]
    assert 0 < row["pickup_step"] < row["install_step"] < row["limit"]
    # +1 and +2 on their steps, -1/3000 on every other one.
    expected = 3.0 - (row["install_step"] - 2) / 3000.0
    assert row["task_return"] == pytest.approx(expected, abs=1e-5)


def test_random_policy_counts_no_pickup_before_the_arm_can_reach(demo_env):
    # The tool starts more than 10 cm from the grasp point: no policy picks up in 3 steps.
    row = exploration.random_policy(demo_env, episodes=3, steps=3, log_std=0.0)
    assert row["picked"] == 0.0 and row["first_pickup_median"] is None
    assert row["picked_ci95"][0] == 0.0 and 0.0 < row["picked_ci95"][1] < 1.0
    assert row["collided"] == 0.0 and row["installed"] == 0.0


def test_variants_are_valid_env_configs():
    from winjax.env import EnvConfig

    for name, changes in exploration.VARIANTS.items():
        cfg = EnvConfig.paper(**changes)
        assert all(getattr(cfg, k) == v for k, v in changes.items()), name
