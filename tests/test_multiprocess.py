"""Multi-process training: two processes on localhost (``jax.distributed`` over a loopback address,
one CPU device each, the mesh spanning both) give the metrics of one process with two devices.

The first run stops after 8 updates and a second resumes from the shared orbax checkpoint (each
process writing and reading its own shards); only process 0 writes the records.
"""

import json
import os

import driver_runs as runs
import pytest
import spmd_runs
from test_sharding import assert_same_history

from winjax.ppo import records


@pytest.mark.timeout(300)
def test_two_processes_match_two_devices():
    results, out_dir = spmd_runs.two_processes()
    assert [r["process"] for r in results] == [0, 1]
    for r in results:
        assert r["first_updates"] == 8 and r["stop_reason"] == "budget"
        assert r["env_devices"] == 2  # the env axis spans both processes' devices ...
        assert r["global_env_shape"][:2] == [runs.SEEDS, runs.CONFIG.num_envs]
        assert r["local_env_shard_shape"][:2] == [runs.SEEDS, runs.CONFIG.num_envs // 2]  # ... half each
    two_devices = spmd_runs.two_devices()["env"]["history"]
    for r in results:  # both processes saw the whole (replicated) metrics
        assert_same_history(two_devices, r["history"])
    # Process 0 wrote the records once (the resumed run appended to them).
    with open(os.path.join(out_dir, records.METRICS_JSON)) as f:
        saved = json.load(f)
    assert len(saved["history"]["updates"]) == 12 * runs.SEEDS
    with open(os.path.join(out_dir, records.UPDATES_CSV)) as f:
        assert len(f.readlines()) == 1 + 12 * runs.SEEDS
    steps = [int(s) for s in os.listdir(os.path.join(out_dir, "checkpoints")) if s.isdigit()]
    assert max(steps) == 12
