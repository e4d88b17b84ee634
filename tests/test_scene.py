"""The scene: config validation, collision pairs, rendering."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from winjax.scene import SceneConfig, build_scene


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(window_mass=20.0), "window_mass"),
        (dict(window_size=(0.6, -0.5, 0.04)), "window_size[1]"),
        (dict(target_pos=(3.0, 0.0, 0.5)), "target_pos"),
        (dict(physics_dt=0.0), "physics_dt"),
        (dict(control_dt=1 / 60, physics_dt=1 / 100), "control_dt"),
        (dict(start_qpos=(0, 0, 0, 3.0, 0, 0, 0)), "start_qpos[3]"),
        (dict(servo_kp=(1.0,) * 6), "servo_kp"),
    ],
)
def test_impossible_values_are_refused_with_the_field_named(kwargs, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        SceneConfig(**kwargs)


@settings(max_examples=40, deadline=None)
@given(mass=st.floats(allow_nan=True, allow_infinity=True), dt=st.floats(allow_nan=True, allow_infinity=True))
def test_fuzzed_numbers_either_build_or_fail_clearly(mass, dt):
    try:
        cfg = SceneConfig(window_mass=mass, physics_dt=dt, control_dt=dt * 4 if np.isfinite(dt) else dt)
    except ValueError as e:
        assert "SceneConfig." in str(e)
        return
    assert 0 < cfg.window_mass <= 14 and cfg.physics_dt > 0


def test_model_has_only_the_intended_collision_pairs():
    scene = build_scene()
    m = scene.mj_model
    names = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"  # noqa: E731
    pairs = set()
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            if m.geom_bodyid[a] == m.geom_bodyid[b]:
                continue
            ok = (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
            if ok:
                pairs.add(tuple(sorted((names(a), names(b)))))
    kinds = set()
    for a, b in pairs:
        kind = lambda n: (
            "window"
            if n.startswith("window")
            else "ground"
            if n == "ground"
            # noqa: E731
            else (
                "arm"
                if n.endswith("_col")
                and (n.startswith("link") or n.startswith("base") or n.startswith("tool"))
                else "static"
            )
        )
        kinds.add(tuple(sorted((kind(a), kind(b)))))
    assert kinds == {("arm", "window"), ("ground", "window"), ("static", "window"), ("arm", "ground")}, kinds
    # No cylinder collides (MJX's JAX backend has no cylinder-box pairs).
    assert not any(
        m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER and (m.geom_contype[g] or m.geom_conaffinity[g])
        for g in range(m.ngeom)
    )


def test_window_mass_and_start_pose():
    scene = build_scene()
    m = scene.mj_model
    assert m.body_mass[scene.ids.window_body] == pytest.approx(8.0)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    np.testing.assert_allclose(d.qpos[:7], [0, 0, 0, 1.57, 0, -1.57, 0])


def test_render_two_cameras_shows_the_site():
    from winjax.env import EnvConfig, make_env
    from winjax.viz import Renderer

    env = make_env(EnvConfig(backend="c"))
    import jax

    state = env.reset(jax.random.key(0))
    with Renderer(env, 120, 160) as r:
        frames = [r.frame(state, cam) for cam in ("overview", "closeup")]
    for f in frames:
        assert f.shape == (120, 160, 3) and f.std() > 10
    # Blue window pixels are visible from the close-up camera.
    blue = (frames[1][..., 2] > frames[1][..., 0] + 40).mean()
    assert blue > 0.01
