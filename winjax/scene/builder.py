"""Builds the construction-site MJCF from a SceneConfig and resolves every name to an index once."""

from __future__ import annotations

import dataclasses
import hashlib
import math

import mujoco
import numpy as np

from winjax.scene.config import IIWA_JOINT_LIMITS, IIWA_TORQUE_LIMITS, SceneConfig

# Collision bits. A pair collides when (contype_a & conaffinity_b) | (contype_b & conaffinity_a).
# Kept pairs: window-ground, window-props/frame, window-arm, arm-ground. The arm never touches
# itself or the props, and static geoms never pair with each other.
GROUND_BITS = (1, 0)
STATIC_BITS = (8, 0)
ARM_BITS = (2, 1)
WINDOW_BITS = (4, 1 | 2 | 8)

Vec3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class Link:
    """One link of the iiwa arm: its frame in its parent, its inertia and its collision geom (iiwa.md).

    Attributes:
        name: the body's name.
        pos: position in the parent body [m].
        quat: orientation in the parent body (wxyz; MuJoCo normalises it).
        mass: [kg].
        inertial_pos: the centre of mass in the link's frame [m].
        inertia: the inertia tensor's diagonal [kg m^2].
        geom: the collision geom's type, ``capsule`` or ``sphere``.
        radius: its radius [m].
        segment: the capsule's axis end points in the link's frame [m] (a sphere: its centre, twice).
    """

    name: str
    pos: Vec3
    quat: tuple[float, float, float, float]
    mass: float
    inertial_pos: Vec3
    inertia: Vec3
    geom: str
    radius: float
    segment: tuple[Vec3, Vec3]


def _capsule(a: Vec3, b: Vec3) -> tuple[Vec3, Vec3]:
    return (a, b)


def _sphere(centre: Vec3) -> tuple[Vec3, Vec3]:
    return (centre, centre)


# link1 ... link7, each the child of the one before (link1 of the base).
LINKS = (
    Link(
        "link1", (0, 0, 0.1575), (1, 0, 0, 0), 5.76, (0, -0.03, 0.12), (0.0333, 0.033, 0.0123),
        "capsule", 0.09, _capsule((0, 0, 0.025), (0, -0.03, 0.205)),
    ),
    Link(
        "link2", (0, 0, 0.2025), (0, 0, 1, 1), 6.35, (0.0003, 0.059, 0.042), (0.0305, 0.0304, 0.011),
        "capsule", 0.09, _capsule((0, 0, 0.045), (0, 0.145, 0)),
    ),
    Link(
        "link3", (0, 0.2045, 0), (0, 0, 1, 1), 3.5, (0, 0.03, 0.13), (0.025, 0.0238, 0.0076),
        "capsule", 0.075, _capsule((0, 0, 0.03), (0, 0.045, 0.22)),
    ),
    Link(
        "link4", (0, 0, 0.2155), (1, 1, 0, 0), 3.5, (0, 0.067, 0.034), (0.017, 0.0164, 0.006),
        "capsule", 0.08, _capsule((0, 0, 0.04), (0, 0.147, 0)),
    ),
    Link(
        "link5", (0, 0.1845, 0), (0, 0, 1, 1), 3.5, (0.0001, 0.021, 0.076), (0.01, 0.0087, 0.00449),
        "capsule", 0.07, _capsule((0, 0, 0.021), (0, 0.04, 0.205)),
    ),
    Link(
        "link6", (0, 0, 0.2155), (1, 1, 0, 0), 1.8, (0, 0.0006, 0.0004), (0.0049, 0.0047, 0.0036),
        "capsule", 0.075, _capsule((0, -0.026, 0), (0, 0.03, 0)),
    ),
    Link(
        "link7", (0, 0.081, 0), (0, 0, 1, 1), 1.2, (0, 0, 0.02), (0.001, 0.001, 0.001),
        "sphere", 0.052, _sphere((0, 0, 0.007)),
    ),
)  # fmt: skip
# The base's collision sphere, in the base's frame.
BASE_RADIUS = 0.135
BASE_CENTRE = (-0.02, 0.0, 0.06)
ARM_BODIES = ("base",) + tuple(link.name for link in LINKS)
FLANGE_Z = 0.045
TOOL_RADIUS = 0.06
TOOL_PLATE = 0.012


def _f(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def window_start_quat(cfg: SceneConfig) -> np.ndarray:
    """The window lies flat: its local z (thickness) along world z, turned by its yaw."""
    return _yaw_quat(cfg.window_yaw)


def target_quat(cfg: SceneConfig) -> np.ndarray:
    """Orientation of the installed window (unit wxyz)."""
    q = np.asarray(cfg.target_quat, dtype=float)
    return q / np.linalg.norm(q)


def _lookat(pos, target) -> str:
    """Camera xyaxes for a camera at ``pos`` looking at ``target`` with world z up."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return _f(np.concatenate([right, up]))


def _arm_xml(cfg: SceneConfig) -> str:
    contype, conaff = ARM_BITS
    gc = ' gravcomp="1"' if cfg.gravity_compensation else ""
    closing = []
    parts = [
        f'<body name="base" pos="0 0 0"{gc}>'
        '<inertial pos="-0.1 0 0.07" mass="5" diaginertia="0.05 0.06 0.03"/>'
        f'<geom name="base_col" type="sphere" size="{BASE_RADIUS}" pos="{_f(BASE_CENTRE)}" contype="{contype}" '
        'conaffinity="0" material="kuka_orange"/>'
        '<geom type="cylinder" size="0.16 0.02" pos="0 0 0.02" contype="0" conaffinity="0" '
        'material="kuka_grey"/>'
    ]
    closing.append("</body>")
    for j, link in enumerate(LINKS):
        lim = IIWA_JOINT_LIMITS[j]
        mat = "kuka_orange" if j % 2 == 0 else "kuka_grey"
        a, b = link.segment
        if link.geom == "capsule":
            geom = f'type="capsule" size="{link.radius}" fromto="{_f(a + b)}"'
        else:
            geom = f'type="sphere" size="{link.radius}" pos="{_f(a)}"'
        parts.append(
            f'<body name="{link.name}" pos="{_f(link.pos)}" quat="{_f(link.quat)}"{gc}>'
            f'<inertial pos="{_f(link.inertial_pos)}" mass="{link.mass}" diaginertia="{_f(link.inertia)}"/>'
            f'<joint name="joint{j + 1}" type="hinge" axis="0 0 1" range="{-lim} {lim}" '
            f'armature="{cfg.armature[j]}"/>'
            f'<geom name="{link.name}_col" {geom} contype="{contype}" conaffinity="{conaff}" material="{mat}"/>'
        )
        closing.append("</body>")
    # The tool: a short shaft and a suction plate whose face carries the grasp site.
    tl = cfg.tool_length
    parts.append(
        f'<body name="tool" pos="0 0 {FLANGE_Z}"{gc}>'
        f'<inertial pos="0 0 {tl / 2:.4f}" mass="0.5" diaginertia="0.002 0.002 0.001"/>'
        f'<geom name="tool_col" type="capsule" size="0.025" fromto="0 0 0 0 0 {tl - TOOL_PLATE - 0.025:.4f}" '
        f'contype="{contype}" conaffinity="{conaff}" material="tool_dark"/>'
        f'<geom name="tool_plate" type="cylinder" size="{TOOL_RADIUS} {TOOL_PLATE / 2}" '
        f'pos="0 0 {tl - TOOL_PLATE / 2:.4f}" contype="0" conaffinity="0" material="tool_dark"/>'
        f'<site name="ee" pos="0 0 {tl:.4f}" size="0.015" rgba="1 0.2 0.2 1"/>'
        '<camera name="wrist" pos="0.12 0 0.02" xyaxes="0 1 0 -0.6 0 0.8" fovy="80"/>'
        "</body>"
    )
    return "".join(parts) + "".join(reversed(closing))


def _props_xml(cfg: SceneConfig) -> str:
    contype, conaff = STATIC_BITS
    parts = []
    for i, (x, y, z) in enumerate(cfg.cone_positions):
        # Visual cone from stacked cylinders (visual only: no cylinder collision pairs in MJX).
        parts.append(
            f'<body name="cone{i}" pos="{x} {y} {z}">'
            f'<geom name="cone{i}_col" type="capsule" size="0.09" fromto="0 0 0.09 0 0 0.35" '
            f'contype="{contype}" conaffinity="{conaff}" rgba="0 0 0 0" group="3"/>'
            '<geom type="box" size="0.19 0.19 0.015" pos="0 0 0.015" contype="0" conaffinity="0" material="cone_orange"/>'
            '<geom type="cylinder" size="0.15 0.06" pos="0 0 0.09" contype="0" conaffinity="0" material="cone_orange"/>'
            '<geom type="cylinder" size="0.12 0.05" pos="0 0 0.2" contype="0" conaffinity="0" material="cone_white"/>'
            '<geom type="cylinder" size="0.09 0.05" pos="0 0 0.3" contype="0" conaffinity="0" material="cone_orange"/>'
            '<geom type="cylinder" size="0.06 0.05" pos="0 0 0.4" contype="0" conaffinity="0" material="cone_white"/>'
            '<geom type="cylinder" size="0.03 0.05" pos="0 0 0.5" contype="0" conaffinity="0" material="cone_orange"/>'
            "</body>"
        )
    for i, (x, y, z) in enumerate(cfg.plank_positions):
        yaw = 0.4 * (i + 1)
        parts.append(
            f'<body name="plank{i}" pos="{x} {y} {z}" euler="0 0 {yaw}">'
            f'<geom name="plank{i}_a" type="box" size="0.6 0.1 0.025" pos="0 0 0.025" contype="{contype}" '
            f'conaffinity="{conaff}" material="wood"/>'
            f'<geom name="plank{i}_b" type="box" size="0.55 0.1 0.025" pos="0.05 0.02 0.075" contype="{contype}" '
            f'conaffinity="{conaff}" material="wood"/>'
            "</body>"
        )
    return "".join(parts)


def _target_xml(cfg: SceneConfig) -> str:
    """A mocap body at the target pose: the green cuboid and the wall frame around the opening."""
    contype, conaff = STATIC_BITS
    wx, wy, wz = (s / 2 for s in cfg.window_size)
    c, fw, fd = cfg.frame_clearance, cfg.frame_width / 2, cfg.frame_depth / 2
    # Frame bars in the target frame (window x across, window y up the wall, z the wall normal).
    ox, oy = wx + c + fw, wy + c + fw
    # Posts run along local x (up in the default pose) down to the ground; top and bottom bars
    # close the opening.
    post_low = -max(cfg.target_pos[2], ox + fw)
    post_mid, post_half = (post_low + ox + fw) / 2, (ox + fw - post_low) / 2
    bars = (
        (post_mid, oy, post_half, fw),
        (post_mid, -oy, post_half, fw),
        (ox, 0.0, fw, wy + c),
        (-ox, 0.0, fw, wy + c),
    )
    z_back = -(fd - wz)  # the wall sits mostly behind the window's installed face
    geoms = "".join(
        f'<geom name="frame{i}" type="box" size="{hx:.4f} {hy:.4f} {fd:.4f}" pos="{x:.4f} {y:.4f} {z_back:.4f}" '
        f'contype="{contype}" conaffinity="{conaff}" material="concrete"/>'
        for i, (x, y, hx, hy) in enumerate(bars)
    )
    return (
        f'<body name="target" mocap="true" pos="{_f(cfg.target_pos)}" quat="{_f(target_quat(cfg))}">'
        f'<geom name="target_vis" type="box" size="{wx} {wy} {wz}" contype="0" conaffinity="0" '
        'rgba="0.1 0.9 0.2 0.35"/>'
        f"{geoms}"
        '<site name="target_site" size="0.02" rgba="0.1 0.9 0.2 1"/>'
        "</body>"
    )


def _window_xml(cfg: SceneConfig) -> str:
    contype, conaff = WINDOW_BITS
    wx, wy, wz = (s / 2 for s in cfg.window_size)
    m = cfg.window_mass
    ixx, iyy, izz = (m / 3 * (b * b + c * c) for b, c in ((wy, wz), (wx, wz), (wx, wy)))
    return (
        f'<body name="window" pos="{_f(cfg.window_pos)}" quat="{_f(window_start_quat(cfg))}">'
        '<freejoint name="window_free"/>'
        f'<inertial pos="0 0 0" mass="{m}" diaginertia="{ixx:.5f} {iyy:.5f} {izz:.5f}"/>'
        f'<geom name="window_col" type="box" size="{wx} {wy} {wz}" contype="{contype}" '
        f'conaffinity="{conaff}" rgba="0.15 0.4 0.95 0.45"/>'
        f'<geom type="box" size="{wx - 0.02:.4f} {wy - 0.02:.4f} {wz + 0.001:.4f}" contype="0" conaffinity="0" '
        'rgba="0.6 0.8 1 0.25"/>'
        f'<site name="grasp" pos="0 0 {wz}" size="0.015" rgba="1 1 0 1"/>'
        '<site name="window_x" pos="0.08 0 0.021" size="0.08 0.004 0.004" type="box" rgba="1 0 0 1"/>'
        '<site name="window_y" pos="0 0.08 0.021" size="0.004 0.08 0.004" type="box" rgba="0 1 0 1"/>'
        "</body>"
    )


def _sensors_xml() -> str:
    frames = "".join(
        f'<framepos name="{b}_pos" objtype="xbody" objname="{b}"/>'
        f'<framequat name="{b}_quat" objtype="xbody" objname="{b}"/>'
        for b in ARM_BODIES[1:]
    )
    return (
        "<sensor>"
        '<framepos name="ee_pos" objtype="site" objname="ee"/>'
        '<framequat name="ee_quat" objtype="site" objname="ee"/>'
        f"{frames}"
        "</sensor>"
    )


def build_mjcf(cfg: SceneConfig) -> str:
    """Returns the MJCF text of the construction site described by ``cfg``."""
    kp, kv = cfg.servo_kp, cfg.servo_kv
    actuators = "".join(
        f'<general name="act{j + 1}" joint="joint{j + 1}" gaintype="fixed" biastype="affine" gainprm="{kp[j]}" biasprm="0 {-kp[j]} {-kv[j]}" '
        f'ctrlrange="{-IIWA_JOINT_LIMITS[j]} {IIWA_JOINT_LIMITS[j]}" '
        f'forcerange="{-IIWA_TORQUE_LIMITS[j]} {IIWA_TORQUE_LIMITS[j]}"/>'
        for j in range(7)
    )
    g_ct, g_ca = GROUND_BITS
    # Two welds place the window's grasp site on the tool face, window normal against the tool axis:
    # the window's x along the tool's x or against it (the panel looks the same either way). The
    # environment switches on the one nearer the window's pose at pickup, so the snap is <= 90 deg.
    wz = cfg.window_size[2] / 2
    weld = "".join(
        f'<weld name="grasp_weld{i}" body1="tool" body2="window" active="false" '
        f'relpose="0 0 {cfg.tool_length + wz:.5f} {quat}" solref="{_f(cfg.weld_solref)}"/>'
        for i, quat in enumerate(("0 1 0 0", "0 0 1 0"))
    )
    return f"""<mujoco model="winjax_construction_site">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.physics_dt:.8f}" iterations="{cfg.solver_iterations}"
          ls_iterations="{cfg.solver_ls_iterations}" integrator="implicitfast" jacobian="dense">
    <flag eulerdamp="disable" autoreset="disable"/>
  </option>
  <size memory="4M"/>
  <custom>
    <numeric name="max_geom_pairs" data="{cfg.mjx_max_geom_pairs}"/>
    <numeric name="max_contact_points" data="{cfg.mjx_max_contact_points}"/>
  </custom>
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="960" azimuth="-120" elevation="-25"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.95 1" width="256" height="256"/>
    <texture name="dirt" type="2d" builtin="checker" rgb1="0.55 0.5 0.42" rgb2="0.5 0.45 0.38" width="512" height="512"/>
    <material name="ground" texture="dirt" texrepeat="8 8" reflectance="0"/>
    <material name="kuka_orange" rgba="0.95 0.45 0.05 1" specular="0.4"/>
    <material name="kuka_grey" rgba="0.75 0.75 0.78 1" specular="0.4"/>
    <material name="tool_dark" rgba="0.15 0.15 0.17 1"/>
    <material name="cone_orange" rgba="1 0.35 0 1" specular="0.9" shininess="0.9" reflectance="0.3"/>
    <material name="cone_white" rgba="0.97 0.97 0.97 1" specular="1" shininess="1" reflectance="0.5"/>
    <material name="wood" rgba="0.72 0.52 0.3 1" specular="0.1"/>
    <material name="concrete" rgba="0.62 0.62 0.6 1"/>
  </asset>
  <worldbody>
    <light name="sun" pos="1 -1 4" dir="-0.25 0.25 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="-2 2 3" dir="0.5 -0.5 -1" directional="true" diffuse="0.25 0.25 0.25" castshadow="false"/>
    <camera name="overview" pos="1.2 -2.0 1.5" xyaxes="{_lookat((1.2, -2.0, 1.5), (-0.4, 0.0, 0.35))}" fovy="50"/>
    <camera name="closeup" pos="0.05 -1.05 0.75" xyaxes="{_lookat((0.05, -1.05, 0.75), (-0.55, 0.0, 0.3))}" fovy="55"/>
    <geom name="ground" type="plane" size="5 5 0.1" material="ground" contype="{g_ct}" conaffinity="{g_ca}"/>
    {_arm_xml(cfg)}
    {_window_xml(cfg)}
    {_target_xml(cfg)}
    {_props_xml(cfg)}
    <body name="marker" mocap="true" pos="{_f(cfg.start_marker_pos)}">
      <geom name="marker_vis" type="sphere" size="0.03" contype="0" conaffinity="0" rgba="1 0.9 0.1 0.5"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="base" body2="link1"/>
    <exclude body1="tool" body2="window"/>
  </contact>
  <equality>{weld}</equality>
  <actuator>{actuators}</actuator>
  {_sensors_xml()}
  <keyframe>
    <key name="start" qpos="{_f(cfg.start_qpos)} {_f(cfg.window_pos)} {_f(window_start_quat(cfg))}"
         ctrl="{_f(cfg.start_qpos)}" mpos="{_f(cfg.target_pos)} {_f(cfg.start_marker_pos)}"
         mquat="{_f(target_quat(cfg))} 1 0 0 0"/>
  </keyframe>
</mujoco>
"""


@dataclasses.dataclass(frozen=True)
class SceneIds:
    """Indices resolved once from names, so that reset/step only index arrays."""

    arm_qpos: tuple  # qpos addresses of joints 1..7
    arm_dof: tuple  # dof addresses of joints 1..7
    window_qpos: int  # first qpos address of the window's free joint (pos 3, quat 4)
    window_dof: int
    window_body: int
    tool_body: int
    target_mocap: int
    marker_mocap: int  # the teleoperation marker (a person's controller; visual only)
    weld_eqs: tuple  # the two grasp welds (window x along / against the tool x)
    ee_site: int
    grasp_site: int
    sensor_ee_pos: int  # sensordata address of the tool-face position
    sensor_ee_quat: int  # ... and its orientation
    sensor_link_pos: tuple  # sensordata addresses of link1..7 positions
    sensor_link_quat: tuple  # ... and orientations
    window_geom: int
    arm_geoms: tuple  # collision geoms of the arm that count as a collision with the window


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A compiled construction site: its config, MJCF text, C model and resolved indices."""

    config: SceneConfig
    mjcf: str
    mj_model: mujoco.MjModel
    ids: SceneIds

    @property
    def config_hash(self) -> str:
        """A short hash of the MJCF: demonstrations record it to detect a changed scene."""
        return hashlib.sha256(self.mjcf.encode()).hexdigest()[:16]


def _resolve(m: mujoco.MjModel) -> SceneIds:
    def sensor_adr(name: str) -> int:
        return int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)])

    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{j + 1}") for j in range(7)]
    wj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "window_free")
    target_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
    links = ARM_BODIES[1:]
    arm_geoms = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{b}_col") for b in ("base",) + links)
    return SceneIds(
        arm_qpos=tuple(int(m.jnt_qposadr[j]) for j in jids),
        arm_dof=tuple(int(m.jnt_dofadr[j]) for j in jids),
        window_qpos=int(m.jnt_qposadr[wj]),
        window_dof=int(m.jnt_dofadr[wj]),
        window_body=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "window"),
        tool_body=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tool"),
        target_mocap=int(m.body_mocapid[target_body]),
        marker_mocap=int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "marker")]),
        weld_eqs=tuple(
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp_weld{i}") for i in range(2)
        ),
        ee_site=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee"),
        grasp_site=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "grasp"),
        sensor_ee_pos=sensor_adr("ee_pos"),
        sensor_ee_quat=sensor_adr("ee_quat"),
        sensor_link_pos=tuple(sensor_adr(f"{b}_pos") for b in links),
        sensor_link_quat=tuple(sensor_adr(f"{b}_quat") for b in links),
        window_geom=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "window_col"),
        arm_geoms=arm_geoms,
    )


def build_scene(cfg: SceneConfig | None = None) -> Scene:
    """Compiles the construction site. ``cfg`` defaults to ``SceneConfig()``."""
    cfg = SceneConfig() if cfg is None else cfg
    mjcf = build_mjcf(cfg)
    model = mujoco.MjModel.from_xml_string(mjcf)
    return Scene(config=cfg, mjcf=mjcf, mj_model=model, ids=_resolve(model))
