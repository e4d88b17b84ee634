"""The construction site as viser scene nodes, built from the MuJoCo model's geoms.

Every body with visible geoms becomes one frame node, its geoms meshes inside it at their body-local
poses, so a physics state moves the scene by one pose per body (and only the bodies that moved are
sent). Visible means what MuJoCo's viewer shows by default: geom groups 0-2, not fully transparent.
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

VISIBLE_GROUPS = 3  # MuJoCo's viewer shows groups 0, 1 and 2 by default
SPHERE_SUBDIVISIONS = 2
CYLINDER_SECTIONS = 24
POSE_TOL = 1e-6  # a body that moved less than this (m, quaternion units) is not re-sent
# Where the pages' camera starts: the arm, the window on the ground and the frame in one view (between
# the scene's "overview" and "closeup" cameras).
VIEW_POSITION, VIEW_LOOK_AT, VIEW_FOV_DEG = (0.75, -1.75, 1.3), (-0.45, 0.0, 0.4), 50.0


def geom_mesh(kind: int, size: np.ndarray) -> trimesh.Trimesh:
    """A triangle mesh of a MuJoCo primitive (``mjtGeom``) of ``size``, centred in its own frame."""
    g = mujoco.mjtGeom
    if kind == g.mjGEOM_PLANE:
        sx, sy = (size[0] or 50.0), (size[1] or 50.0)  # a size of 0 is MuJoCo's infinite plane
        mesh = trimesh.creation.box(extents=(2 * sx, 2 * sy, 0.002))
        mesh.apply_translation((0.0, 0.0, -0.001))
        return mesh
    if kind == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(SPHERE_SUBDIVISIONS, radius=size[0])
    if kind == g.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(SPHERE_SUBDIVISIONS, radius=1.0)
        mesh.apply_scale(size[:3])
        return mesh
    if kind == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=(CYLINDER_SECTIONS, 12))
    if kind == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=CYLINDER_SECTIONS)
    if kind == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * np.asarray(size[:3]))
    raise ValueError(f"geom type {kind} ({mujoco.mjtGeom(kind).name}) has no web mesh")


def geom_rgba(m: mujoco.MjModel, i: int) -> np.ndarray:
    """The colour MuJoCo draws geom ``i`` in: its material's (a textured one: the texture's mean)."""
    mat = m.geom_matid[i]
    if mat < 0:
        return np.array(m.geom_rgba[i])
    rgba = np.array(m.mat_rgba[mat])
    tex = m.mat_texid[mat][mujoco.mjtTextureRole.mjTEXROLE_RGB]
    if tex >= 0 and m.tex_nchannel[tex] >= 3:
        n, adr = m.tex_height[tex] * m.tex_width[tex], m.tex_adr[tex]
        pixels = m.tex_data[adr : adr + n * m.tex_nchannel[tex]].reshape(n, m.tex_nchannel[tex])
        rgba[:3] *= pixels[:, :3].mean(axis=0) / 255.0
    return rgba


def visible_geoms(m: mujoco.MjModel) -> list[int]:
    return [
        i
        for i in range(m.ngeom)
        if m.geom_group[i] < VISIBLE_GROUPS
        and geom_rgba(m, i)[3] > 0
        and m.geom_type[i] != mujoco.mjtGeom.mjGEOM_MESH  # the scene has none (primitives only)
    ]


class SceneNodes:
    """The model's bodies in a viser scene; `show` poses them for a physics state.

    Args:
        server: a ``viser.ViserServer``.
        mj_model: the scene's compiled C model.
        root: the scene-tree name everything is put under.
    """

    def __init__(self, server, mj_model: mujoco.MjModel, root: str = "/site"):
        self.model = mj_model
        self._d = mujoco.MjData(mj_model)
        mujoco.mj_resetDataKeyframe(mj_model, self._d, 0)
        mujoco.mj_kinematics(mj_model, self._d)
        self._server = server
        self.frames: dict[int, object] = {}
        self._sent: dict[int, np.ndarray] = {}
        m = mj_model
        for i in visible_geoms(m):
            body = int(m.geom_bodyid[i])
            if body not in self.frames:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}"
                self.frames[body] = server.scene.add_frame(f"{root}/{name}", show_axes=False)
            mesh = geom_mesh(int(m.geom_type[i]), m.geom_size[i])
            rgba = geom_rgba(m, i)
            server.scene.add_mesh_simple(
                f"{self.frames[body].name}/geom{i}",
                vertices=mesh.vertices.astype(np.float32),
                faces=mesh.faces.astype(np.uint32),
                color=tuple(int(round(255 * c)) for c in rgba[:3]),
                opacity=float(rgba[3]) if rgba[3] < 1 else None,
                position=tuple(m.geom_pos[i]),
                wxyz=tuple(m.geom_quat[i]),
                cast_shadow=False,
                receive_shadow=False,
            )
        self._place(force=True)

    def show(self, qpos, mocap_pos=None, mocap_quat=None) -> None:
        """Poses the bodies for this state (mocap arrays [nmocap, 3] and [nmocap, 4], or None: kept)."""
        d = self._d
        d.qpos[:] = qpos
        if mocap_pos is not None:
            d.mocap_pos[:] = np.reshape(mocap_pos, (-1, 3))
        if mocap_quat is not None:
            d.mocap_quat[:] = np.reshape(mocap_quat, (-1, 4))
        mujoco.mj_kinematics(self.model, d)
        self._place()

    def _place(self, force: bool = False) -> None:
        with self._server.atomic():
            for body, frame in self.frames.items():
                pose = np.concatenate([self._d.xpos[body], self._d.xquat[body]])
                last = self._sent.get(body)
                if force or last is None or np.max(np.abs(pose - last)) > POSE_TOL:
                    frame.position, frame.wxyz = pose[:3], pose[3:]
                    self._sent[body] = pose


def set_view(server) -> None:
    """Points the page's camera (and its "reset view") at the site."""
    server.initial_camera.position, server.initial_camera.look_at = VIEW_POSITION, VIEW_LOOK_AT
    server.initial_camera.fov = float(np.radians(VIEW_FOV_DEG))
