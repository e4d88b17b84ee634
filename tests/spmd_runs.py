"""The tiny run of ``driver_runs`` in subprocesses with other device layouts (each run once per pytest run).

Device counts and ``jax.distributed`` must be set before JAX starts, hence subprocesses:

* `two_devices`: one process, two forced host devices, envs split (``split="env"``) and seeds split
  (``split="seed"``);
* `two_processes`: two processes on localhost (``jax.distributed.initialize`` through a loopback
  coordinator), one CPU device each, the mesh spanning both; a first run stops after 8 updates and
  a second resumes it from the shared checkpoint to 12.

Each result is ``{"history": ..., ...}`` as JSON, to compare with ``driver_runs.straight()``.
"""

from __future__ import annotations

import atexit
import functools
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, "..", ".jax_cache")

PRELUDE = """
import json, sys
from winjax.runtime import prepare_jax_runtime
prepare_jax_runtime()
import jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
sys.path.insert(0, sys.argv[2])
"""

TWO_DEVICES = PRELUDE + textwrap.dedent(
    """
    import driver_runs as runs

    assert jax.device_count() == 2, jax.devices()
    out = {}
    for split in ("env", "seed"):
        r = runs.train(runs.ENV, runs.CONFIG, runs.HP, runs.RUN, devices=jax.devices(), split=split, **runs.KW)
        out[split] = {
            "history": r.history,
            "env_devices": len(r.carry.env_state.obs.sharding.device_set),
            "env_shard_shape": list(r.carry.env_state.obs.addressable_shards[0].data.shape),
            "param_devices": len(jax.tree.leaves(r.carry.learner.params)[0].sharding.device_set),
        }
    # Settings that do not split over the devices are refused before anything compiles.
    import dataclasses
    odd = dataclasses.replace(runs.CONFIG, num_envs=3, unroll_length=4)
    out["refused"] = []
    for config, split, seeds in ((odd, "env", runs.SEEDS), (runs.CONFIG, "seed", 3)):
        try:
            runs.train(runs.ENV, config, runs.HP, runs.RUN.replace(seeds=seeds), devices=jax.devices(), split=split, **runs.KW)
        except ValueError as e:
            out["refused"].append(str(e))
    print("RESULT" + json.dumps(out))
    """
)

TWO_PROCESSES = PRELUDE + textwrap.dedent(
    """
    coordinator, pid, out_dir = sys.argv[3], int(sys.argv[4]), sys.argv[5]
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU collectives across processes
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=2, process_id=pid)
    assert jax.process_count() == 2 and jax.local_device_count() == 1 and jax.device_count() == 2
    import driver_runs as runs

    first = runs.train(runs.ENV, runs.CONFIG, runs.HP, runs.RUN.replace(budget_updates=8), out_dir=out_dir, **runs.KW)
    r = runs.train(runs.ENV, runs.CONFIG, runs.HP, runs.RUN, out_dir=out_dir, resume=True, **runs.KW)
    obs = r.carry.env_state.obs
    out = {
        "process": jax.process_index(),
        "first_updates": first.updates,
        "history": r.history,
        "stop_reason": r.stop_reason,
        "env_devices": len(obs.sharding.device_set),
        "local_env_shard_shape": list(obs.addressable_shards[0].data.shape),
        "global_env_shape": list(obs.shape),
    }
    print("RESULT" + json.dumps(out))
    """
)


def _env(device_count: int) -> dict:
    env = dict(os.environ)
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    env["XLA_FLAGS"] = " ".join([*flags, f"--xla_force_host_platform_device_count={device_count}"])
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _result(stdout: str) -> dict:
    line = next(s for s in stdout.splitlines() if s.startswith("RESULT"))
    return json.loads(line[len("RESULT") :])


@functools.cache
def two_devices() -> dict:
    """``{"env": result, "seed": result}`` of one process with two forced host devices."""
    proc = subprocess.run(
        [sys.executable, "-c", TWO_DEVICES, CACHE, HERE],
        env=_env(2),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return _result(proc.stdout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@functools.cache
def two_processes() -> tuple[list[dict], str]:
    """(one result per process, the shared output directory) of the two-process run."""
    out_dir = tempfile.mkdtemp(prefix="winjax-mp-")
    atexit.register(shutil.rmtree, out_dir, ignore_errors=True)
    coordinator = f"127.0.0.1:{free_port()}"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                TWO_PROCESSES,
                CACHE,
                HERE,
                coordinator,
                str(i),
                os.path.join(out_dir, "run"),
            ],
            env=_env(1),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=300)
            outs.append((p.returncode, stdout, stderr))
    finally:
        for p in procs:  # one that failed leaves the other waiting at a barrier
            if p.poll() is None:
                p.kill()
                p.communicate()
    for i, (rc, _, stderr) in enumerate(outs):
        assert rc == 0, f"process {i}:\n{stderr[-3000:]}"
    return [_result(stdout) for _, stdout, _ in outs], os.path.join(out_dir, "run")
