"""Quaternion helpers and the arm-window collision test (pure JAX, backend independent)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of wxyz quaternions, [..., 4]."""
    w1, x1, y1, z1 = jnp.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conj(q: jax.Array) -> jax.Array:
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """Rotates vectors ``v`` [..., 3] by unit quaternions ``q`` [..., 4]."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def yaw_quat(yaw: jax.Array) -> jax.Array:
    return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)], -1)


def panel_angle(q_window: jax.Array, q_target: jax.Array) -> jax.Array:
    """Rotation angle between two box poses, up to the box's symmetry (half turns about its axes).

    Right-multiplying the relative rotation by a half turn about x, y or z turns its w into -x, -y or
    -z, so the smallest angle over the four symmetric poses is 2 acos(max |component|).
    """
    rel = quat_mul(quat_conj(q_target), q_window)
    rel = rel / jnp.linalg.norm(rel, axis=-1, keepdims=True)
    c = jnp.clip(jnp.max(jnp.abs(rel), axis=-1), 0.0, 1.0)
    return 2.0 * jnp.arccos(c)


def point_box_distance(p: jax.Array, half: jax.Array) -> jax.Array:
    """Signed distance from points [..., 3] (in the box frame) to a box of half sizes [3]."""
    q = jnp.abs(p) - half
    outside = jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1)
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside


def capsules_box_distance(
    seg_a: jax.Array,
    seg_b: jax.Array,
    radius: jax.Array,
    box_pos: jax.Array,
    box_quat: jax.Array,
    half: jax.Array,
    samples: int = 6,
) -> jax.Array:
    """Smallest signed distance between capsules and a box.

    Args:
      seg_a, seg_b: world segment end points of the capsules, [C, 3] (spheres: a == b).
      radius: [C].
      box_pos, box_quat: the box's world pose, [3] and [4].
      half: the box's half sizes, [3].
      samples: points per segment; the capsule is the union of spheres at those points, which
        under-reports overlap by at most r - sqrt(r^2 - (L / 2 (samples - 1))^2) (5 mm here).

    Returns:
      The distance, shape ``()``: negative when they overlap.
    """
    t = jnp.linspace(0.0, 1.0, samples)[None, :, None]
    pts = seg_a[:, None, :] + t * (seg_b - seg_a)[:, None, :]  # [C, S, 3]
    local = quat_rotate(quat_conj(box_quat), pts - box_pos)
    d = point_box_distance(local, half) - radius[:, None]
    return jnp.min(d)
