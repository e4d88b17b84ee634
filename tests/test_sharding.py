"""Data parallelism: training with envs split over 2 (forced host) devices matches 1 device.

``--xla_force_host_platform_device_count`` must be set before JAX starts, so the comparison runs in a
subprocess.
"""

import json
import os
import subprocess
import sys
import textwrap

import driver_runs as runs
import numpy as np

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from winjax.runtime import prepare_jax_runtime
    prepare_jax_runtime()
    import jax
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    sys.path.insert(0, sys.argv[2])
    import driver_runs as runs

    assert jax.device_count() == 2, jax.devices()
    r = runs.train(runs.ENV, runs.CONFIG, runs.HP, devices=jax.devices(), **runs.KW)
    out = {"history": r.history,
           "env_devices": len(r.carry.env_state.obs.sharding.device_set),
           "param_devices": len(jax.tree.leaves(r.carry.learner.params)[0].sharding.device_set)}
    print("RESULT" + json.dumps(out))
    """
)


def test_two_devices_match_one():
    """The shared 1-device run of ``driver_runs`` (2 seeds, 12 updates), repeated on 2 devices."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    here = os.path.dirname(os.path.abspath(__file__))
    cache = os.path.join(here, "..", ".jax_cache")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, cache, here], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(s for s in proc.stdout.splitlines() if s.startswith("RESULT"))
    two = json.loads(line[len("RESULT") :])
    assert two["env_devices"] == 2  # envs split over both devices
    assert two["param_devices"] == 2  # parameters replicated on both
    one = runs.straight().history
    for kind in ("updates", "evals"):
        rows1, rows2 = one[kind], two["history"][kind]
        assert len(rows1) == len(rows2) > 0
        for a, b in zip(rows1, rows2, strict=True):
            for k, v in a.items():
                if isinstance(v, float):
                    np.testing.assert_allclose(b[k], v, rtol=1e-4, atol=1e-5, err_msg=f"{kind} {k}")
                else:
                    assert b[k] == v, (kind, k)
