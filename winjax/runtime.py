"""Process set-up that must happen before JAX starts, called by entry points, never on import; and the
command lines' help format."""

from __future__ import annotations

import argparse
import importlib.metadata
import os

CPU_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"
# On 2-core machines two XLA:CPU pool threads were seen deadlocked inside batched LAPACK QR kernels (the
# networks' orthogonal init, vmapped over agents) while the C backend's threads ran: single-threaded
# Eigen ops avoid the shared pool. Costs little where the physics has threads of its own.
CPU_EIGEN_FLAG = "--xla_cpu_multi_thread_eigen=false"
# JAX's persistent compilation cache: a second run of the same program skips most of its compile.
JAX_CACHE_VAR = "WINJAX_JAX_CACHE"
JAX_CACHE_DEFAULT = os.path.join("~", ".cache", "winjax", "jax")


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


def compilation_cache_dir(choice: str | None = None) -> str | None:
    """The folder of JAX's persistent compilation cache: ``choice`` (a command's flag) if given, else
    ``$WINJAX_JAX_CACHE``, else ``~/.cache/winjax/jax``; None (no cache) where that one says ``none``."""
    path = choice if choice is not None else os.environ.get(JAX_CACHE_VAR) or JAX_CACHE_DEFAULT
    return None if path.strip().lower() in ("", "none", "off") else os.path.expanduser(path)


def enable_compilation_cache(choice: str | None = None) -> str | None:
    """Turns JAX's persistent compilation cache on in `compilation_cache_dir` (unless that is None);
    returns the folder."""
    path = compilation_cache_dir(choice)
    if path is not None:
        import jax

        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's help with each option's default, except where the default is None: those options
    say in their own help what they fall back on (``default: the preset's``)."""

    def _get_help_string(self, action):
        if action.default is None:
            return action.help
        return super()._get_help_string(action)
