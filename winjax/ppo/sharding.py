"""Data parallelism over devices and processes: a one-axis `Mesh`, split over envs (or seeds).

The driver's carry has a leading seed axis ``[S, ...]``; environment states and episode trackers have
the env axis next, ``[S, B, ...]``, and are split over the mesh's ``env`` axis. Parameters, optimizer
states, normaliser, counters and keys are replicated. Inside the update, the rollout and GAE are
elementwise over envs and stay local; the minibatch loss is a mean over a batch spread over devices,
so XLA's partitioner inserts the all-reduce that averages gradients: the update code has no
collectives of its own and runs unchanged on one device.

A mesh whose axis is named ``seed`` (``make_mesh(devices, SEED_AXIS)``) splits the seed axis instead:
every leaf of the carry is split on axis 0, each device trains its own seeds with all their envs, and
nothing is communicated inside a chunk (only the small per-update metrics are gathered at its end).
That is how a multi-seed experiment spreads over GPUs.

Several processes (``jax.distributed.initialize``, one per host): ``jax.devices()`` then lists every
process's devices and the mesh spans them all, so each process holds only its own shards. Nothing
is transferred as a whole array from a host: `put_global` builds a global array from a host value
that every process computes identically (the same key and hyperparameters), each process filling
only its addressable shards (``jax.make_array_from_callback``), and the carry itself is created by a
jitted function with ``out_shardings``. Results come back with `to_host`: replicated arrays are read
from a local shard, split ones gathered with ``multihost_utils.process_allgather``. Every process runs
the same sequence of programs; only the primary process (`is_primary`) writes files.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from winjax.ppo.train import Carry

ENV_AXIS = "env"
SEED_AXIS = "seed"


def make_mesh(devices: Sequence[jax.Device] | None = None, axis: str = ENV_AXIS) -> Mesh:
    """A 1-D mesh over ``devices`` (default: every device of every process), its axis named ``axis``.

    ``axis`` is `ENV_AXIS` (envs split, the default) or `SEED_AXIS` (seeds split).
    """
    if axis not in (ENV_AXIS, SEED_AXIS):
        raise ValueError(f"mesh axis must be {ENV_AXIS!r} or {SEED_AXIS!r}, got {axis!r}")
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("no devices to build a mesh on")
    return Mesh(np.asarray(devices), (axis,))


def mesh_axis(mesh: Mesh) -> str:
    (name,) = mesh.axis_names
    return name


def check_divisible(num_envs: int, mesh: Mesh, seeds: int | None = None) -> None:
    """Raises ValueError unless the split axis (envs, or seeds on a seed mesh) divides over the mesh."""
    name = mesh_axis(mesh)
    n = mesh.shape[name]
    if name == SEED_AXIS:
        if seeds is None or seeds % n:
            raise ValueError(
                f"seeds must be divisible by the number of devices ({n}) when seeds are split over "
                f"them, got {seeds}"
            )
    elif num_envs % n:
        raise ValueError(
            f"PPOConfig.num_envs must be divisible by the number of devices ({n}) when envs are split "
            f"over them, got {num_envs}"
        )


def mesh_processes(mesh: Mesh) -> set[int]:
    """The process indices that own the mesh's devices."""
    return {d.process_index for d in mesh.devices.flat}


def check_processes(mesh: Mesh) -> None:
    """In a multi-process run the mesh must span every process (all of them run every program)."""
    procs = mesh_processes(mesh)
    if jax.process_count() > 1 and procs != set(range(jax.process_count())):
        raise ValueError(
            f"the mesh's devices belong to processes {sorted(procs)} of {jax.process_count()}: a "
            "multi-process run needs a mesh over every process's devices (devices=None)"
        )


def is_primary() -> bool:
    """Whether this process writes files, checkpoint metadata aside (process 0; True without multi-process)."""
    return jax.process_index() == 0


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def carry_shardings(carry: Carry, mesh: Mesh) -> Carry:
    """A `Carry`-shaped tree of shardings for ``mesh``'s axis.

    On an `ENV_AXIS` mesh: the env axis (axis 1) of env state and tracker split, the rest replicated.
    On a `SEED_AXIS` mesh: axis 0 (seeds) of every leaf split.

    Args:
        carry: a carry (or its ``jax.eval_shape``) with a leading seed axis.
        mesh: from `make_mesh`.
    """
    name = mesh_axis(mesh)
    if name == SEED_AXIS:
        seed = NamedSharding(mesh, PartitionSpec(SEED_AXIS))
        return jax.tree.map(lambda _: seed, carry)
    split = NamedSharding(mesh, PartitionSpec(None, ENV_AXIS))
    rep = replicated(mesh)
    return Carry(
        learner=jax.tree.map(lambda _: rep, carry.learner),
        env_state=jax.tree.map(lambda x: split if x.ndim >= 2 else rep, carry.env_state),
        tracker=jax.tree.map(lambda _: split, carry.tracker),
        key=rep,
        strategy_state=jax.tree.map(lambda x: split if x.ndim >= 2 else rep, carry.strategy_state),
    )


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _put_leaf(x, sharding: NamedSharding):
    if isinstance(x, jax.Array) and x.sharding == sharding:
        return x
    if _is_key(x):
        data = _put_leaf(jax.random.key_data(x), sharding)
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
    if jax.process_count() == 1:
        # One process holds every shard: a plain transfer, no host round trip. Waiting on the host for
        # a value here was seen to deadlock XLA:CPU while a C-backend callback was pending.
        return jax.device_put(x, sharding)
    jax.block_until_ready(x)  # waits with the GIL released, so pending host callbacks can run
    host = np.asarray(jax.device_get(x))
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def put_global(tree, shardings):
    """Places host values (the same in every process) as global arrays, each process its own shards.

    Args:
        tree: a pytree of arrays (NumPy, single-device JAX arrays or typed PRNG keys).
        shardings: one `NamedSharding` for every leaf, or a tree of them shaped like ``tree``.
    """
    if isinstance(shardings, jax.sharding.Sharding):
        return jax.tree.map(lambda x: _put_leaf(x, shardings), tree)
    return jax.tree.map(_put_leaf, tree, shardings)


def _leaf_to_host(x):
    if not isinstance(x, jax.Array) or x.is_fully_addressable or x.is_fully_replicated:
        return np.asarray(jax.device_get(x))
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def to_host(tree):
    """NumPy values of a tree of (possibly multi-process) arrays; every process must call it alike."""
    # Wait with the GIL released first: the C backend's host callbacks need it to finish the program,
    # and converting a pending array to NumPy waits while holding it (a deadlock seen on XLA:CPU).
    jax.block_until_ready(tree)
    return jax.tree.map(_leaf_to_host, tree)
