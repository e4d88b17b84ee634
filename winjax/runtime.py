"""Process set-up that must happen before JAX starts; called by entry points, never on import."""

from __future__ import annotations

import importlib.metadata
import os

CPU_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"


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
    if "xla_cpu_use_fusion_emitters" not in flags and not has_gpu_jax():
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_XLA_FLAG}".strip()
    os.environ.setdefault("MUJOCO_GL", "egl")
