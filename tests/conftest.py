"""Shared test set-up: XLA flags and the persistent compilation cache before JAX starts."""

import os

from winjax.runtime import prepare_jax_runtime  # noqa: E402  (imports no JAX)

# XLA:CPU's newer fusion emitters make MJX's kinematics ~100x slower (jax #33761, mujoco #2957).
prepare_jax_runtime()

import jax  # noqa: E402

CACHE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".jax_cache")
os.environ["WINJAX_JAX_CACHE"] = CACHE  # where `winjax train` and `bench` look: the tests' own cache
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
