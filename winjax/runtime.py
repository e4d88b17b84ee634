"""Process set-up that must happen before JAX starts; called by entry points, never on import."""

from __future__ import annotations

import importlib.metadata
import os

CPU_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"
# On 2-core machines two XLA:CPU pool threads were seen deadlocked inside batched LAPACK QR kernels (the
# networks' orthogonal init, vmapped over agents) while the C backend's threads ran: single-threaded
# Eigen ops avoid the shared pool. Costs little where the physics has threads of its own.
CPU_EIGEN_FLAG = "--xla_cpu_multi_thread_eigen=false"


def has_gpu_jax() -> bool:
    """Whether a CUDA/ROCm plugin for jaxlib is installed (checked without starting JAX)."""
    for dist in importlib.metadata.distributions():
        name = (dist.metadata["Name"] or "").lower().replace("_", "-")
        if name.startswith(("jax-cuda", "jaxlib-cuda", "jax-rocm")):
            return True
    return os.environ.get("JAX_PLATFORMS", "").startswith(("cuda", "gpu", "rocm"))


def prepare_jax_runtime() -> None:
    """Selects XLA:CPU's legacy fusion route, without which MJX is ~100x slower on a CPU.

    XLA's newer CPU fusion emitters recompute shared subexpressions inside MJX's kinematics (jax
    #33761, mujoco #2957). The flag is unknown to GPU builds of jaxlib, which abort on it, so it is set
    only where no GPU plugin is installed, and only if the user has not set XLA_FLAGS's choice already.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if not has_gpu_jax():
        if "xla_cpu_use_fusion_emitters" not in flags:
            flags = f"{flags} {CPU_XLA_FLAG}".strip()
        if "xla_cpu_multi_thread_eigen" not in flags:
            flags = f"{flags} {CPU_EIGEN_FLAG}".strip()
        os.environ["XLA_FLAGS"] = flags
    os.environ.setdefault("MUJOCO_GL", "egl")
