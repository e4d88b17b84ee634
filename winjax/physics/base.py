"""The physics interface and its factory."""

from __future__ import annotations

from typing import Any, Protocol

import jax


class Physics(Protocol):
    """A physics backend: pure functions of its state, usable under jit and vmap."""

    name: str
    substeps: int

    def init(self, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat) -> Any:
        """A state from generalised positions/velocities and user inputs (single env).

        ``sensordata`` is zero until the first step: nothing reads it at a reset.
        """
        ...

    def step(
        self, state: Any, ctrl: jax.Array, eq_active: jax.Array, eq_data: jax.Array | None = None
    ) -> Any:
        """Applies ``ctrl``/``eq_active`` and advances ``substeps`` physics steps.

        ``eq_data`` [neq, mjNEQDATA], if given, replaces the model's equality data for this env's
        step (a grasp weld's pose); batched under vmap, each env steps with its own.
        """
        ...


def make_physics(
    mj_model,
    substeps: int,
    backend: str = "auto",
    impl: str = "jax",
    nthread: int | None = None,
    warp_sizes: dict | None = None,
    warp_graph_mode: str | None = None,
):
    """Builds a backend for ``mj_model``.

    Args:
      mj_model: the compiled ``mujoco.MjModel``.
      substeps: physics steps per control step.
      backend: ``"mjx"``, ``"c"`` (C MuJoCo through ``mujoco.rollout``) or ``"auto"`` (MJX when JAX's
        default device is a GPU, else C MuJoCo, which is 40-90x faster than MJX on a CPU).
      impl: MJX implementation, ``"jax"`` or ``"warp"`` (GPU only).
      nthread: C backend threads (default: the CPU count).
      warp_sizes: ``naconmax``/``njmax`` for MJX Warp's ``make_data`` (None entries: Warp's defaults).
      warp_graph_mode: a ``warp.JaxCallableGraphMode`` name for MJX Warp (None: MJX's default).
    """
    if backend == "auto":
        backend = "mjx" if jax.default_backend() == "gpu" else "c"
    if backend == "mjx":
        from winjax.physics.mjx_backend import MjxPhysics

        return MjxPhysics.create(mj_model, substeps, impl, warp_sizes, warp_graph_mode)
    if backend == "c":
        from winjax.physics.cmujoco import CPhysics

        return CPhysics.create(mj_model, substeps, nthread)
    raise ValueError(f"physics backend must be 'auto', 'mjx' or 'c', got {backend!r}")
