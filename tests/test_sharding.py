"""Data parallelism: training with envs split over 2 (forced host) devices matches 1 device.

``--xla_force_host_platform_device_count`` must be set before JAX starts, so the comparison runs in a
subprocess.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    from winjax.runtime import prepare_jax_runtime
    prepare_jax_runtime()
    import jax
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    from winjax.ppo import HParams, PPOConfig, probes as P
    from winjax.ppo.driver import train

    assert jax.device_count() == 2, jax.devices()
    env = P.ObsActionProbe(scale=0.5)
    cfg = PPOConfig(num_envs=4, unroll_length=4, num_minibatches=2, num_epochs=2, num_updates=6,
                    policy_hidden=(8, 8), value_hidden=(8, 8))
    hp = HParams.create(policy_lr=3e-3, value_lr=1e-2, gamma=0.8)
    out = {}
    for n in (1, 2):
        r = train(env, cfg, hp, key=jax.random.key(3), devices=jax.devices()[:n], eval_every=3,
                  eval_episodes=4, eval_steps=2, progress=False)
        out[n] = {"history": r.history,
                  "env_devices": len(r.carry.env_state.obs.sharding.device_set),
                  "param_devices": len(jax.tree.leaves(r.carry.learner.params)[0].sharding.device_set)}
    print("RESULT" + json.dumps(out))
    """
)


def test_two_devices_match_one():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    cache = os.path.join(os.path.dirname(__file__), "..", ".jax_cache")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, cache], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(s for s in proc.stdout.splitlines() if s.startswith("RESULT"))
    out = json.loads(line[len("RESULT") :])
    one, two = out["1"], out["2"]
    assert one["env_devices"] == 1 and two["env_devices"] == 2  # envs split over both devices
    assert two["param_devices"] == 2  # parameters replicated on both
    for kind in ("updates", "evals"):
        rows1, rows2 = one["history"][kind], two["history"][kind]
        assert len(rows1) == len(rows2) > 0
        for a, b in zip(rows1, rows2, strict=True):
            for k, v in a.items():
                if isinstance(v, float):
                    np.testing.assert_allclose(b[k], v, rtol=1e-4, atol=1e-5, err_msg=f"{kind} {k}")
                else:
                    assert b[k] == v, (kind, k)
