"""Data parallelism: training with envs (or seeds) split over 2 (forced host) devices matches 1 device.

``--xla_force_host_platform_device_count`` must be set before JAX starts, so the runs are in a
subprocess (`spmd_runs.two_devices`, shared with ``test_multiprocess.py``).
"""

import driver_runs as runs
import numpy as np
import spmd_runs


def assert_same_history(one: dict, two: dict) -> None:
    """Every update and eval row equal: floats allclose, the rest exactly."""
    for kind in ("updates", "evals"):
        rows1, rows2 = one[kind], two[kind]
        assert len(rows1) == len(rows2) > 0
        for a, b in zip(rows1, rows2, strict=True):
            for k, v in a.items():
                if isinstance(v, float):
                    np.testing.assert_allclose(b[k], v, rtol=1e-4, atol=1e-5, err_msg=f"{kind} {k}")
                else:
                    assert b[k] == v, (kind, k)


def test_two_devices_match_one():
    """The shared 1-device run of ``driver_runs`` (2 seeds, 12 updates), repeated on 2 devices."""
    two = spmd_runs.two_devices()["env"]
    assert two["env_devices"] == 2  # envs split over both devices
    assert two["env_shard_shape"][:2] == [runs.SEEDS, runs.CONFIG.num_envs // 2]
    assert two["param_devices"] == 2  # parameters replicated on both
    assert_same_history(runs.straight().history, two["history"])


def test_seeds_split_over_two_devices_match_one():
    """``split="seed"``: each device trains one of the two seeds with all its envs."""
    two = spmd_runs.two_devices()["seed"]
    assert two["env_devices"] == 2
    assert two["env_shard_shape"][:2] == [1, runs.CONFIG.num_envs]
    assert_same_history(runs.straight().history, two["history"])


def test_settings_that_do_not_split_over_the_devices_are_refused_naming_the_field():
    refused = spmd_runs.two_devices()["refused"]
    assert refused == [
        "PPOConfig.num_envs must be divisible by the number of devices (2) when envs are split over them, "
        "got 3",
        "seeds must be divisible by the number of devices (2) when seeds are split over them, got 3",
    ]
