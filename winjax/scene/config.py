"""SceneConfig: every number of the construction site, checked at construction."""

from __future__ import annotations

import dataclasses
import math

from winjax.checks import FINITE, NONNEGATIVE, POSITIVE, Rule, check_fields

Vec3 = tuple[float, float, float]

# KUKA LBR iiwa 14 R820 facts (see the design notes, iiwa.md).
IIWA_PAYLOAD_KG = 14.0
IIWA_JOINT_LIMITS = (2.96706, 2.0944, 2.96706, 2.0944, 2.96706, 2.0944, 3.05433)
IIWA_VELOCITY_LIMITS = (1.483529, 1.483529, 1.745329, 1.308996, 2.268928, 2.356194, 2.356194)
IIWA_TORQUE_LIMITS = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
# Shoulder height and the reach of the flange from it (0.42 + 0.40 + 0.126 m).
IIWA_SHOULDER_Z = 0.36
IIWA_FLANGE_REACH = 0.946


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The construction site: arm, window, target opening, props, servos and solver.

    Lengths in metres, angles in radians, masses in kg, times in seconds. The window lies flat on
    the ground (its local z up); the target opening stands in a wall whose normal is the target
    frame's z axis, so the window is installed standing up.
    """

    # Arm start pose (the paper: joint 4 = 1.57, joint 6 = -1.57, others 0).
    start_qpos: tuple[float, ...] = (0.0, 0.0, 0.0, 1.57, 0.0, -1.57, 0.0)
    # Position servos: stiffness [N m/rad] and damping [N m s/rad] per joint.
    servo_kp: tuple[float, ...] = (4000.0, 4000.0, 2000.0, 2000.0, 1000.0, 500.0, 500.0)
    servo_kv: tuple[float, ...] = (400.0, 400.0, 200.0, 200.0, 100.0, 50.0, 50.0)
    # Reflected motor inertia; it keeps stiff servos on light distal links stable at 240 Hz.
    armature: tuple[float, ...] = (0.4, 0.4, 0.2, 0.2, 0.1, 0.05, 0.05)
    gravity_compensation: bool = True  # body gravcomp on the arm links: servos don't sag
    tool_length: float = 0.10  # flange to suction-plate face

    # Window panel (a box, local z = its thickness).
    window_size: Vec3 = (0.6, 0.5, 0.04)
    window_mass: float = 8.0
    window_pos: Vec3 = (-0.52, 0.0, 0.02)  # centre, on the ground, under the start pose's tool
    window_yaw: float = 0.0

    # Target opening: the installed window's centre and orientation (wxyz). The default stands the
    # window up in a wall facing the robot: local x up, local z (normal) along world +x. It is the
    # pose the welded window takes at q = (0, -0.69, 0, 1.33, 0, 0.44, 0). The window lies clear
    # of the wall's sill and of the arm's base.
    target_pos: Vec3 = (-0.88, 0.0, 0.52)
    target_quat: tuple[float, float, float, float] = (0.0, 0.70710678, 0.0, 0.70710678)
    frame_clearance: float = 0.05  # gap between window and frame on each side
    frame_width: float = 0.08
    frame_depth: float = 0.10

    # Where the teleoperation marker (a mocap body, visual only) waits before a person grabs it.
    start_marker_pos: Vec3 = (-0.15, -0.45, 0.9)

    # Site props (static): traffic cones and wood planks, placed away from the arm's paths.
    cone_positions: tuple[Vec3, ...] = ((-1.15, -0.75, 0.0), (-1.2, 0.75, 0.0), (0.45, 0.9, 0.0))
    plank_positions: tuple[Vec3, ...] = ((-0.35, -0.95, 0.0), (0.65, -0.6, 0.0))

    # Simulation.
    physics_dt: float = 1.0 / 240.0
    control_dt: float = 1.0 / 60.0
    solver_iterations: int = 4
    solver_ls_iterations: int = 8
    weld_solref: tuple[float, float] = (0.02, 1.0)
    # MJX only (C MuJoCo ignores them): narrow-phase the closest pairs of each geom-type group and
    # cap the contacts. 2 pairs per group cut MJX's contact slots from 71 to 23; -1 keeps all.
    mjx_max_geom_pairs: int = 2
    mjx_max_contact_points: int = -1

    def __post_init__(self):
        check_fields(self, FIELD_RULES)
        for j, (q, lim) in enumerate(zip(self.start_qpos, IIWA_JOINT_LIMITS, strict=True)):
            if not abs(q) <= lim:
                raise ValueError(
                    f"SceneConfig.start_qpos[{j}] must lie in joint {j + 1}'s range [-{lim}, {lim}], got {q!r}"
                )
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"SceneConfig.control_dt ({self.control_dt}) must be a whole multiple of physics_dt "
                f"({self.physics_dt}); found ratio {ratio:.4f}"
            )
        if not math.sqrt(sum(v * v for v in self.target_quat)) > 1e-6:
            raise ValueError(
                f"SceneConfig.target_quat must be a non-zero quaternion (w, x, y, z), got {self.target_quat!r}"
            )
        reach = IIWA_FLANGE_REACH + self.tool_length
        for name, pos in (("window_pos", self.window_pos), ("target_pos", self.target_pos)):
            d = math.dist(pos, (0.0, 0.0, IIWA_SHOULDER_Z))
            if d > reach:
                raise ValueError(
                    f"SceneConfig.{name} = {pos} is {d:.3f} m from the shoulder: out of reach; "
                    f"allowed <= {reach:.3f} m"
                )

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_dt / self.physics_dt))

    @property
    def max_joint_delta(self) -> tuple[float, ...]:
        """Largest joint change per control step allowed by the iiwa's velocity limits [rad]."""
        return tuple(v * self.control_dt for v in IIWA_VELOCITY_LIMITS)


_TRIPLE = Rule(shape=(3,))
_PER_JOINT_POSITIVE = Rule(low=0.0, low_open=True, shape=(7,))
_PER_JOINT_NONNEGATIVE = Rule(low=0.0, shape=(7,))
_MJX_LIMIT = Rule(integer=True, low=-1, note="-1: all")

# What each numeric field may hold (`winjax.checks`); every numeric field has a rule.
FIELD_RULES = {
    "start_qpos": Rule(shape=(7,)),  # and each joint within its limits (checked after)
    "servo_kp": _PER_JOINT_POSITIVE,
    "servo_kv": _PER_JOINT_NONNEGATIVE,
    "armature": _PER_JOINT_NONNEGATIVE,
    "tool_length": POSITIVE,
    "window_size": Rule(low=0.0, low_open=True, shape=(3,)),
    "window_mass": Rule(low=0.0, low_open=True, high=IIWA_PAYLOAD_KG, note="the iiwa 14's payload [kg]"),
    "window_pos": _TRIPLE,
    "window_yaw": FINITE,
    "target_pos": _TRIPLE,
    "target_quat": Rule(shape=(4,)),
    "frame_clearance": NONNEGATIVE,
    "frame_width": POSITIVE,
    "frame_depth": POSITIVE,
    "start_marker_pos": _TRIPLE,
    "cone_positions": Rule(shape=(None, 3)),
    "plank_positions": Rule(shape=(None, 3)),
    "physics_dt": POSITIVE,
    "control_dt": POSITIVE,
    "solver_iterations": Rule(integer=True, low=1),
    "solver_ls_iterations": Rule(integer=True, low=1),
    "weld_solref": Rule(shape=(2,)),  # MuJoCo's (timeconst, dampratio), or negative (stiffness, damping)
    "mjx_max_geom_pairs": _MJX_LIMIT,
    "mjx_max_contact_points": _MJX_LIMIT,
}
