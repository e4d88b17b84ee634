"""Shared test set-up: XLA flags and the persistent compilation cache before JAX starts."""

import os

# XLA:CPU's newer fusion emitters make MJX's kinematics ~100x slower (jax #33761, mujoco #2957).
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
