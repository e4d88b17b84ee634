"""Rendering frames and videos of environment states (headless: set MUJOCO_GL=egl or osmesa)."""

from __future__ import annotations

import mujoco
import numpy as np


def _to_mjdata(env, phys, index: int | None = None) -> mujoco.MjData:
    m = env.scene.mj_model
    d = mujoco.MjData(m)
    take = (lambda a: np.asarray(a)) if index is None else (lambda a: np.asarray(a)[index])
    d.qpos[:] = take(phys.qpos)
    d.qvel[:] = take(phys.qvel)
    d.ctrl[:] = take(phys.ctrl)
    d.eq_active[:] = take(phys.eq_active)
    d.mocap_pos[:] = take(phys.mocap_pos)
    d.mocap_quat[:] = take(phys.mocap_quat)
    mujoco.mj_forward(m, d)
    return d


class Renderer:
    """Renders states of an env (any backend) from a named camera; reuse one for many frames."""

    def __init__(self, env, height: int = 480, width: int = 640):
        self.env = env
        self._r = mujoco.Renderer(env.scene.mj_model, height, width)

    def frame(self, state, camera: str = "overview", index: int | None = None) -> np.ndarray:
        """An RGB frame [H, W, 3] of ``state`` (an EnvState; ``index`` picks one env of a batch)."""
        d = _to_mjdata(self.env, state.physics, index)
        self._r.update_scene(d, camera=camera)
        return self._r.render().copy()

    def close(self):
        self._r.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def render(
    env, state, camera: str = "overview", index: int | None = None, height: int = 480, width: int = 640
):
    """One frame of ``state``; see ``Renderer`` for many."""
    with Renderer(env, height, width) as r:
        return r.frame(state, camera, index)


def save_video(path: str, frames, fps: int = 30) -> None:
    """Writes frames as a GIF or video; the format follows the file's extension."""
    import imageio.v2 as imageio

    imageio.mimsave(path, list(frames), fps=fps)
