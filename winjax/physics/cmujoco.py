"""C MuJoCo backend: threaded ``mujoco.rollout`` over the batch, reached through a host callback.

One host call per control step advances every environment of the (possibly nested) vmap batch by
``substeps`` physics steps, so the rest of the program (environment, learner) stays one jitted JAX
program on either backend. The call is JAX's ``buffer_callback`` (XLA's buffers handed over as arrays and
the results written into XLA's output buffers, no copies on either side) where this JAX has it, else
``jax.pure_callback``; ``CPhysics.callback`` picks one.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import rollout

try:
    from jax.experimental.buffer_callback import buffer_callback
except ImportError:  # an older JAX: pure_callback only
    buffer_callback = None

_CONTROL_SPEC = (
    mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_EQ_ACTIVE
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@struct.dataclass
class CState:
    """The C backend's physics state of one environment (same field names as ``mjx.Data``)."""

    time: jax.Array  # f64[] or f32[]
    qpos: jax.Array  # [nq]
    qvel: jax.Array  # [nv]
    ctrl: jax.Array  # [nu]
    eq_active: jax.Array  # bool[neq]
    mocap_pos: jax.Array  # [nmocap, 3]
    mocap_quat: jax.Array  # [nmocap, 4]
    sensordata: jax.Array  # [nsensordata], computed inside the last substep (before its integration)


class _Host:
    """Host-side resources: per-thread MjData and the rollout thread pool."""

    def __init__(self, mj_model: mujoco.MjModel, substeps: int, nthread: int):
        self.model = mj_model
        self.substeps = substeps
        self.nthread = nthread
        self.datas = [mujoco.MjData(mj_model) for _ in range(nthread)]
        self.pool = rollout.Rollout(nthread=nthread) if nthread > 1 else None
        self.lock = threading.Lock()
        self._out: tuple[np.ndarray, np.ndarray] | None = None
        self._copies: list[mujoco.MjModel] = []
        nstate = mujoco.mj_stateSize(mj_model, _STATE_SPEC)
        if nstate != 1 + mj_model.nq + mj_model.nv:
            raise NotImplementedError(
                f"C backend expects a full physics state of time, qpos, qvel; model has {nstate} entries"
            )

    def __call__(self, time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat, eq_data=None):
        """``pure_callback``'s form: returns new (time, qpos, qvel, sensordata) arrays."""
        time, qpos = np.asarray(time), np.asarray(qpos)
        batch = qpos.shape[:-1]
        # XLA:CPU may run two callbacks of one program at once (independent ops run concurrently); the
        # rollout pool and the MjData are not reentrant, and sharing them unguarded was seen to hang.
        with self.lock:
            parts = self._rollout(time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat, eq_data)
            dtypes = (time.dtype, qpos.dtype, qpos.dtype, qpos.dtype)
            return tuple(
                np.reshape(v, batch + v.shape[1:]).astype(d) for v, d in zip(parts, dtypes, strict=True)
            )

    def into(self, ctx, out, time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat, eq_data=None):
        """``buffer_callback``'s form: reads XLA's input buffers in place and writes the results into
        its output buffers ``out`` = (time, qpos, qvel, sensordata)."""
        del ctx
        args = [np.asarray(a) for a in (time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat)]
        if eq_data is not None:
            args.append(np.asarray(eq_data))
        with self.lock:
            parts = self._rollout(*args)
            for buffer, value in zip(out, parts, strict=True):
                # Setting .shape never copies (it raises instead), so the write lands in XLA's buffer.
                target = np.asarray(buffer).view()
                target.shape = value.shape
                np.copyto(target, value, casting="same_kind")

    def pack(self, time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat):
        """Rollout's inputs for a (nested) batch: f64 states [n, 1+nq+nv] and controls [n, 1, nctrl]."""
        m = self.model
        time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat = map(
            np.asarray, (time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat)
        )
        n = int(np.prod(qpos.shape[:-1]))  # 1 for a single env (an empty product)
        state = np.concatenate(
            [np.reshape(time, (n, 1)), np.reshape(qpos, (n, m.nq)), np.reshape(qvel, (n, m.nv))], axis=1
        ).astype(np.float64)
        control = np.concatenate(
            [
                np.reshape(ctrl, (n, m.nu)),
                np.reshape(eq_active, (n, m.neq)).astype(np.float64),
                np.reshape(mocap_pos, (n, 3 * m.nmocap)),
                np.reshape(mocap_quat, (n, 4 * m.nmocap)),
            ],
            axis=1,
        ).astype(np.float64)[:, None, :]
        return state, control

    def _rollout(self, time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat, eq_data=None):
        """f64 views of the batch's final time [n], qpos [n, nq], qvel [n, nv] and sensordata
        [n, nsensordata], valid until the next call. ``eq_data`` [..., neq, mjNEQDATA]: each env's own
        equality data, set on a model copy per env."""
        m = self.model
        state, control = self.pack(time, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat)
        n = state.shape[0]
        models = [m] * n
        if eq_data is not None:
            models = self._models(n)
            for model, data in zip(models, np.reshape(eq_data, (n,) + m.eq_data.shape), strict=True):
                model.eq_data[:] = data
        if self.pool is not None:
            # Shapes and types are right by construction: skip rollout's Python-side checks and output
            # allocation (about a tenth of a 64-env control step).
            out_state, out_sensor = self._outputs(n)
            self.pool.rollout(
                models,
                self.datas,
                state,
                np.repeat(control, self.substeps, axis=1),
                control_spec=_CONTROL_SPEC,
                nstep=self.substeps,
                state=out_state,
                sensordata=out_sensor,
                skip_checks=True,
            )
        else:
            out_state, out_sensor = rollout.rollout(
                models, self.datas[0], state, control, control_spec=_CONTROL_SPEC, nstep=self.substeps
            )
        last = out_state[:, -1]
        return last[:, 0], last[:, 1 : 1 + m.nq], last[:, 1 + m.nq :], out_sensor[:, -1]

    def _models(self, n: int) -> list[mujoco.MjModel]:
        # One copy per env, kept across calls: a host call only rewrites their eq_data.
        if len(self._copies) < n:
            self._copies += [copy.deepcopy(self.model) for _ in range(n - len(self._copies))]
        return self._copies[:n]

    def _outputs(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        # Reused across calls of one batch size: the results are copied out before the call returns.
        if self._out is None or self._out[0].shape[0] != n:
            m = self.model
            self._out = (
                np.zeros((n, self.substeps, 1 + m.nq + m.nv)),
                np.zeros((n, self.substeps, m.nsensordata)),
            )
        return self._out

    def close(self):
        if self.pool is not None:
            self.pool.close()
            self.pool = None


@dataclasses.dataclass(frozen=True, eq=False)
class CPhysics:
    name = "c"
    mj_model: mujoco.MjModel
    substeps: int
    host: _Host
    callback: str = "buffer"  # "buffer" (jax.experimental.buffer_callback) or "pure" (jax.pure_callback)

    @classmethod
    def create(
        cls, mj_model: mujoco.MjModel, substeps: int, nthread: int | None = None, callback: str | None = None
    ) -> CPhysics:
        """``callback`` None: ``"buffer"`` where this JAX has ``buffer_callback``, else ``"pure"``."""
        if callback is None:
            callback = "pure" if buffer_callback is None else "buffer"
        if callback not in ("buffer", "pure"):
            raise ValueError(f"C backend callback must be 'buffer' or 'pure', got {callback!r}")
        if callback == "buffer" and buffer_callback is None:
            raise ValueError(
                f"callback='buffer' needs jax.experimental.buffer_callback (jax {jax.__version__})"
            )
        nthread = nthread or os.cpu_count() or 1
        host = _Host(mj_model, substeps, nthread)
        return cls(mj_model=mj_model, substeps=substeps, host=host, callback=callback)

    def init(self, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat) -> CState:
        f = jnp.asarray(qpos).dtype if jnp.issubdtype(jnp.asarray(qpos).dtype, jnp.floating) else jnp.float32
        return CState(
            time=jnp.zeros((), f),
            qpos=jnp.asarray(qpos, f),
            qvel=jnp.asarray(qvel, f),
            ctrl=jnp.asarray(ctrl, f),
            eq_active=jnp.asarray(eq_active, bool),
            mocap_pos=jnp.asarray(mocap_pos, f),
            mocap_quat=jnp.asarray(mocap_quat, f),
            sensordata=jnp.zeros((self.mj_model.nsensordata,), f),
        )

    def step(
        self, state: CState, ctrl: jax.Array, eq_active: jax.Array, eq_data: jax.Array | None = None
    ) -> CState:
        ctrl = ctrl.astype(state.ctrl.dtype)
        eq_active = eq_active.astype(bool)
        shapes = (
            jax.ShapeDtypeStruct(state.time.shape, state.time.dtype),
            jax.ShapeDtypeStruct(state.qpos.shape, state.qpos.dtype),
            jax.ShapeDtypeStruct(state.qvel.shape, state.qvel.dtype),
            jax.ShapeDtypeStruct(state.sensordata.shape, state.sensordata.dtype),
        )
        args = (state.time, state.qpos, state.qvel, ctrl, eq_active, state.mocap_pos, state.mocap_quat)
        if eq_data is not None:
            args = (*args, jnp.asarray(eq_data, state.qpos.dtype))
        with jax.named_scope("physics/c_rollout"):
            if self.callback == "buffer":
                call = buffer_callback(self.host.into, shapes, vmap_method="broadcast_all")
            else:
                call = functools.partial(jax.pure_callback, self.host, shapes, vmap_method="broadcast_all")
            time, qpos, qvel, sensordata = call(*args)
        return state.replace(
            time=time, qpos=qpos, qvel=qvel, ctrl=ctrl, eq_active=eq_active, sensordata=sensordata
        )
