"""MJX backend: mjx.step in a lax.scan over substeps."""

from __future__ import annotations

import copy
import dataclasses
import os
import warnings

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx


@dataclasses.dataclass(frozen=True, eq=False)
class MjxPhysics:
    name = "mjx"
    mj_model: mujoco.MjModel
    model: mjx.Model
    data0: mjx.Data
    substeps: int
    impl: str

    @classmethod
    def create(
        cls,
        mj_model: mujoco.MjModel,
        substeps: int,
        impl: str = "jax",
        warp_sizes: dict | None = None,
        warp_graph_mode: str | None = None,
    ) -> MjxPhysics:
        if impl not in ("jax", "warp"):
            raise ValueError(f"MJX impl must be 'jax' or 'warp', got {impl!r}")
        if jax.default_backend() == "cpu" and "xla_cpu_use_fusion_emitters=false" not in os.environ.get(
            "XLA_FLAGS", ""
        ):
            warnings.warn(
                "MJX on a CPU without XLA_FLAGS=--xla_cpu_use_fusion_emitters=false runs ~100x slower "
                "(jax #33761); set it before JAX starts (winjax.runtime.prepare_jax_runtime), or use "
                "the C MuJoCo backend (backend='c'), which is faster still on a CPU.",
                RuntimeWarning,
                stacklevel=3,
            )
        # The scene disables C MuJoCo's silent reset on NaN so winjax's guard sees it; MJX never
        # resets and the Warp implementation refuses the flag, so MJX gets a copy without it.
        mj_model = copy.deepcopy(mj_model)
        mj_model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        graph_mode = None
        if impl == "warp" and warp_graph_mode is not None:
            import warp

            graph_mode = getattr(warp.JaxCallableGraphMode, warp_graph_mode)
        model = mjx.put_model(mj_model, impl=impl, graph_mode=graph_mode)
        if impl == "warp":
            model = _quiet_solver_iterations(model)
        sizes = {k: v for k, v in (warp_sizes or {}).items() if v is not None} if impl == "warp" else {}
        data0 = mjx.make_data(mj_model, impl=impl, **sizes)
        return cls(mj_model=mj_model, model=model, data0=data0, substeps=substeps, impl=impl)

    def init(self, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat) -> mjx.Data:
        f = jnp.float32 if self.data0.qpos.dtype == jnp.float32 else self.data0.qpos.dtype
        return self.data0.replace(
            qpos=jnp.asarray(qpos, f),
            qvel=jnp.asarray(qvel, f),
            ctrl=jnp.asarray(ctrl, f),
            eq_active=jnp.asarray(eq_active, self.data0.eq_active.dtype),
            mocap_pos=jnp.asarray(mocap_pos, f),
            mocap_quat=jnp.asarray(mocap_quat, f),
            qacc_warmstart=jnp.zeros_like(self.data0.qacc_warmstart),
            time=jnp.zeros_like(self.data0.time),
        )

    def step(
        self, state: mjx.Data, ctrl: jax.Array, eq_active: jax.Array, eq_data: jax.Array | None = None
    ) -> mjx.Data:
        state = state.replace(
            ctrl=ctrl.astype(state.ctrl.dtype), eq_active=eq_active.astype(state.eq_active.dtype)
        )
        model = self.model
        if eq_data is not None:
            # A model field batched under vmap: each world steps with its own (MuJoCo Warp batches
            # eq_data per world too).
            model = model.replace(eq_data=eq_data.astype(model.eq_data.dtype))

        def substep(d, _):
            return mjx.step(model, d), None

        with jax.named_scope("physics/mjx_substeps"):
            state, _ = jax.lax.scan(substep, state, None, length=self.substeps)
        return state


def _quiet_solver_iterations(model: mjx.Model) -> mjx.Model:
    """MuJoCo Warp prints a notice each time the solver uses all its iterations, which winjax's small
    fixed ``iterations`` and ``ls_iterations`` do by design (millions of lines in a GPU run); buffer overflows, which drop
    contacts or constraints, still warn."""
    from mujoco_warp import OverflowType

    opt = model.opt._impl
    quiet = int(opt.warn_overflow) & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return model.replace(opt=model.opt.replace(_impl=opt.replace(warn_overflow=quiet)))
