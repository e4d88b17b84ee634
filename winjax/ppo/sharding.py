"""Data parallelism over devices: a one-axis `Mesh` over environments, everything else replicated.

The driver's carry has a leading seed axis ``[S, ...]``; environment states and episode trackers have
the env axis next, ``[S, B, ...]``, and are split over the mesh's ``env`` axis. Parameters, optimizer
states, normaliser, counters and keys are replicated. Inside the update, the rollout and GAE are
elementwise over envs and stay local; the minibatch loss is a mean over a batch spread over devices,
so XLA's partitioner inserts the all-reduce that averages gradients: the update code has no
collectives of its own and runs unchanged on one device.

The mesh is built from ``jax.devices()``, which spans every process after ``jax.distributed.initialize``,
so the same code is meant for several hosts; multi-process input placement is not handled yet (host
arrays are put with ``jax.device_put``, which needs every process to hold the whole array).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from winjax.ppo.train import Carry

ENV_AXIS = "env"


def make_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh named ``env`` over ``devices`` (default: every device of every process)."""
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("no devices to build a mesh on")
    return Mesh(np.asarray(devices), (ENV_AXIS,))


def check_divisible(num_envs: int, mesh: Mesh) -> None:
    """Raises ValueError unless the envs split evenly over the mesh."""
    n = mesh.shape[ENV_AXIS]
    if num_envs % n:
        raise ValueError(f"num_envs = {num_envs} must be divisible by the number of devices ({n})")


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def carry_shardings(carry: Carry, mesh: Mesh) -> Carry:
    """A `Carry`-shaped tree of shardings: env axis (axis 1) of env state and tracker split, rest replicated.

    Args:
        carry: a carry (or its ``jax.eval_shape``) with a leading seed axis.
        mesh: from `make_mesh`.
    """
    split = NamedSharding(mesh, PartitionSpec(None, ENV_AXIS))
    rep = replicated(mesh)
    return Carry(
        learner=jax.tree.map(lambda _: rep, carry.learner),
        env_state=jax.tree.map(lambda x: split if x.ndim >= 2 else rep, carry.env_state),
        tracker=jax.tree.map(lambda _: split, carry.tracker),
        key=rep,
        demo_reset=jax.tree.map(lambda x: split if x.ndim >= 2 else rep, carry.demo_reset),
    )
