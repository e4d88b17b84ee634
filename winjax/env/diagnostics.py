"""Where a policy's episodes end up: the held window's closest approach to the opening.

A learner that never installs shows only ``success_rate == 0``; this says which of the installation's
tests it misses (position or angle, by how much) and in which arm posture, for each episode of a fixed
set of start states. Used by `winjax.bench.tune_learner` to explain the lanes that never reach the
threshold.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from winjax.env import core
from winjax.types import EnvState


@struct.dataclass
class Approach:
    """One episode's closest approach (a leading axis per episode, and per lane when vmapped).

    Attributes:
        grasped: bool: the window was picked up at some step.
        installed: bool: it was installed.
        collided: bool: the episode ended in an arm-window collision.
        pos_err: f32: the smallest window-target distance [m] while held (inf if never held).
        angle_at_closest: f32: the window-target angle [rad] at that step.
        min_angle: f32: the smallest angle [rad] while held (inf if never held).
        offset: f32[3]: window minus target position [m] at the closest step (world frame).
        qpos: f32[7]: the arm's joint angles at the closest step.
    """

    grasped: jax.Array
    installed: jax.Array
    collided: jax.Array
    pos_err: jax.Array
    angle_at_closest: jax.Array
    min_angle: jax.Array
    offset: jax.Array
    qpos: jax.Array


def closest_approach(
    env: core.Env, act: Callable[[EnvState], jax.Array], key: jax.Array, steps: int
) -> Approach:
    """Runs ``act`` (state -> action; a policy reads ``state.obs``) for ``steps`` control steps from
    ``env.reset(key)``.

    The episode is followed without auto-reset and only up to its first end; vmap it over keys (and
    over a learner's lanes) from outside.
    """
    ids = env.scene.ids
    inf = jnp.float32(jnp.inf)

    def body(carry, _):
        s, best, ended = carry
        s2 = core.step(env, s, act(s))
        offset, angle = core.window_target_error(env, s2.physics)
        live = ~ended & s2.task.grasped
        err = jnp.where(live, jnp.linalg.norm(offset), inf)
        angle = jnp.where(live, angle, inf)
        closer = err < best.pos_err
        keep = lambda new, old: jnp.where(closer, new, old)  # noqa: E731
        best = Approach(
            grasped=best.grasped | live,
            installed=best.installed | (~ended & s2.task.installed),
            collided=best.collided | (~ended & s2.task.collided),
            pos_err=jnp.minimum(err, best.pos_err),
            angle_at_closest=keep(angle, best.angle_at_closest),
            min_angle=jnp.minimum(angle, best.min_angle),
            offset=keep(offset, best.offset),
            qpos=keep(s2.physics.qpos[jnp.array(ids.arm_qpos)], best.qpos),
        )
        return (s2, best, ended | s2.done), None

    s0 = env.reset(key)
    false = jnp.zeros((), bool)
    best0 = Approach(
        grasped=false,
        installed=false,
        collided=false,
        pos_err=inf,
        angle_at_closest=inf,
        min_angle=inf,
        offset=jnp.zeros(3, jnp.float32),
        qpos=jnp.zeros(len(ids.arm_qpos), jnp.float32),
    )
    (_, best, _), _ = jax.lax.scan(body, (s0, best0, false), None, length=steps)
    return best


def summary(a: Approach) -> dict:
    """Means and medians over the episodes of one lane (host numbers, for a report or JSON).

    ``pos_err`` and the angles are medians over the episodes that picked the window up (None if none
    did, so the dict goes into strict JSON); the angles are in degrees.
    """
    import numpy as np

    a = jax.tree.map(np.asarray, a)
    held = a.grasped
    med = lambda x: float(np.median(x[held])) if held.any() else None  # noqa: E731
    return dict(
        pickup_rate=float(held.mean()),
        success_rate=float(a.installed.mean()),
        collision_rate=float(a.collided.mean()),
        closest_pos_err_m=med(a.pos_err),
        angle_at_closest_deg=med(np.degrees(a.angle_at_closest)),
        min_angle_deg=med(np.degrees(a.min_angle)),
        offset_at_closest_m=(np.median(a.offset[held], axis=0).round(4).tolist() if held.any() else None),
        qpos_at_closest=(np.median(a.qpos[held], axis=0).round(3).tolist() if held.any() else None),
    )
