"""Shared test set-up: XLA flags and the persistent compilation cache before JAX starts."""

import os

from winjax.runtime import prepare_jax_runtime  # noqa: E402  (imports no JAX)

# XLA:CPU's newer fusion emitters make MJX's kinematics ~100x slower (jax #33761, mujoco #2957).
prepare_jax_runtime()

import jax  # noqa: E402
import pytest  # noqa: E402

CACHE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".jax_cache")
os.environ["WINJAX_JAX_CACHE"] = CACHE  # where `winjax train` and `bench` look: the tests' own cache
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.hookimpl(trylast=True)
def pytest_configure(config):
    """The machine and the versions at the top of the run (also under ``-q``, which hides pytest's own
    header), so a failure names where it happened."""
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        for line in _machine_and_versions():
            reporter.write_line(line)


def _machine_and_versions() -> list[str]:
    import platform
    import subprocess
    from importlib import metadata

    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        lscpu = ""
    wanted = ("Architecture", "Model name", "Vendor ID", "CPU(s)", "Flags")
    cpu = [" ".join(line.split()) for line in lscpu.splitlines() if line.split(":")[0].strip() in wanted]
    cpu = [line if not line.startswith("Flags") else f"Flags: {len(line.split()) - 1} flags" for line in cpu]
    names = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "scipy", "flax", "optax", "orbax-checkpoint")
    versions = []
    for name in names:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} -")
    return [f"machine: {platform.platform()}; " + "; ".join(cpu), "versions: " + ", ".join(versions)]


# Fixtures shared across test files are scoped to the package: tests/ is one folder, so each is built
# once per pytest run.
@pytest.fixture(scope="package")
def demo_env():
    """The C MuJoCo env short demonstrations are recorded and validated on."""
    from winjax.env import EnvConfig, make_env

    return make_env(EnvConfig(backend="c", max_steps=3000, nthread=1))


@pytest.fixture(scope="package")
def short_demo(demo_env):
    """One real demonstration of about 550 control steps (a quick, skilled scripted expert), recorded
    once per pytest run, and its expert: cheap to replay, so the validator can run on it in tests."""
    from winjax.demos.expert import ExpertStyle, ScriptedExpert
    from winjax.demos.recorder import demos_from_recordings, record_headless

    quick = ExpertStyle(
        skill=1.0, target_steps=600, hover=0.15, lift=0.40, standoff=0.15, detour=0.1, tremor=0.0005
    )
    expert = ScriptedExpert(demo_env.scene, 0, style=quick)
    rec = record_headless(demo_env, expert, 0)
    assert rec.ok, rec.status
    return demos_from_recordings(demo_env, [rec], "scripted", expert_seed=0), expert
