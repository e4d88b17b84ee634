"""What every committed benchmark result records about where it ran: package versions and the device."""

from __future__ import annotations

import importlib.metadata as md
import os
import platform

# The packages whose versions decide winjax's speed and results.
STACK = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "warp-lang", "mujoco-warp")


def versions(packages: tuple[str, ...] = STACK) -> dict:
    """``{"python": ..., package: version}`` for the installed ones of ``packages`` (others left out)."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


def device_name() -> str:
    """The first JAX device in words, e.g. ``"NVIDIA H100 80GB HBM3 x1"`` or ``"CPU (2 cores, x86_64)"``."""
    import jax

    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU ({os.cpu_count()} cores, {platform.processor() or platform.machine()})"
    return f"{d.device_kind} x{jax.device_count()}"
