"""EnvConfig: the task on top of the scene (observations, actions, rewards, endings, randomisation)."""

from __future__ import annotations

import dataclasses
import math

from winjax.checks import FINITE, I32_MAX, NONNEGATIVE, POSITIVE, Rule, check_fields
from winjax.scene.config import SceneConfig

WARP_GRAPH_MODES = ("NONE", "JAX", "WARP", "WARP_STAGED", "WARP_STAGED_EX")
GRASPS = ("snap", "hold")  # EnvConfig.grasp


# MJX Warp contacts set aside per world when a batch's buffer is sized (`warp_sized_for`).
WARP_CONTACTS_PER_ENV = 24
WARP_NJMAX = 256  # MJX Warp constraint rows per world when EnvConfig.warp_njmax is None


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The window pickup-and-installation task (the paper, section 4.1).

    Rewards follow the paper exactly: +1 when the window is picked up, +2 when it is installed, -1 when
    the arm collides with it, and ``step_penalty`` (-1/3000) on every other step. Dense shaping is
    off by default and in the ``paper`` preset.
    """

    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)  # the site (see SceneConfig)
    backend: str = "auto"  # "mjx", "c" (C MuJoCo via mujoco.rollout) or "auto" (GPU: mjx, else c)
    mjx_impl: str = "jax"  # "jax" or "warp" (GPU)
    nthread: int = 0  # C backend threads; 0: all CPUs
    # MJX Warp allocates contacts for all worlds of a batch at once: size it (e.g. 24 x num_envs).
    # None keeps Warp's default for one world (48), which overflows, dropping contacts, on batches.
    warp_naconmax: int | None = None
    # Constraint rows per world; None: WARP_NJMAX. Warp's own default (64) overflowed (dropping rows,
    # with a warning) once learners pressed the held window into its frame (a box against four boxes:
    # up to 32 contacts x 4 rows); C MuJoCo allocates as it goes, so only Warp needs room set aside.
    warp_njmax: int | None = None
    # Who captures MJX Warp's CUDA graphs (warp.JaxCallableGraphMode): None keeps MJX's choice (WARP
    # on a GPU: Warp re-captures whenever JAX hands it new buffer addresses); "WARP_STAGED" and
    # "WARP_STAGED_EX" copy through stable buffers instead; "JAX" and "NONE" as Warp documents them.
    warp_graph_mode: str | None = None
    # "paper" (21 numbers), "targets" (adds the 7 servo targets the actions move) or "rich" (adds
    # velocities and relative vectors)
    observation: str = "paper"

    max_steps: int = 3000  # episodes are truncated (bootstrapped) here
    action_scale: float = 1.0  # an action of 1 moves a joint at this fraction of its speed limit

    pickup_threshold: float = 0.10  # tool face to the window's grasp point [m]
    # How a pickup holds the window. "snap": a weld pulls it onto the tool face at one of two built-in
    # poses (window normal along the tool axis), turning it through the tool's angle to that pose.
    # "hold": a weld keeps it at the pose relative to the tool where the tool met it (up to
    # pickup_threshold from the tool face), so a pickup moves nothing.
    # The paper says only that the arm "automatically picks up the window" within a distance.
    grasp: str = "snap"
    install_pos_tol: float = 0.05  # window centre to target centre [m]
    install_rot_tol: float = math.radians(15.0)  # window to target, up to the panel's symmetry [rad]
    collision_margin: float = 0.0  # arm-window distance that counts as touching [m]

    pickup_reward: float = 1.0  # once, when the tool first comes within pickup_threshold
    install_reward: float = 2.0  # when the held window is within both install tolerances (ends it)
    collision_reward: float = -1.0  # when the arm touches the window (ends the episode)
    step_penalty: float = -1.0 / 3000.0  # every other step
    # Optional potential-based shaping (off by default and in the paper preset): each step adds
    # phi(s') - phi(s) with phi = -w_ee * |tool - grasp point| (before pickup) - w_target *
    # |window - target| - w_rot * angle(window, target), so it rewards progress without changing which
    # policies are optimal (Ng et al. 1999, with gamma = 1).
    shaping_ee_to_window: float = 0.0  # w_ee [reward per metre]
    shaping_window_to_target: float = 0.0  # w_target [reward per metre]
    # The install test wants the window's angle to the target within install_rot_tol, which the distance
    # term alone does not point to. The angle counts from the start, not from pickup: counted from
    # pickup, phi dropped by w_rot * ~pi/2 (the lying window) the moment the tool reached the window,
    # outweighing the pickup reward, and half the learners learned not to pick up
    # (docs/findings.md, "The learner stumbles on the installation").
    shaping_window_rotation: float = 0.0  # w_rot [reward per radian]

    # Start-state randomisation (uniform in +-range).
    window_xy_range: float = 0.025
    window_yaw_range: float = 0.05
    target_xyz_range: float = 0.02
    target_yaw_range: float = 0.05
    joint_noise: float = 0.02

    def __post_init__(self):
        check_fields(self, FIELD_RULES)
        if self.warp_graph_mode is not None and self.warp_graph_mode not in WARP_GRAPH_MODES:
            raise ValueError(
                f"EnvConfig.warp_graph_mode must be None or one of {', '.join(WARP_GRAPH_MODES)}, "
                f"got {self.warp_graph_mode!r}"
            )
        if self.backend not in ("auto", "mjx", "c"):
            raise ValueError(f"EnvConfig.backend must be 'auto', 'mjx' or 'c', got {self.backend!r}")
        if self.mjx_impl not in ("jax", "warp"):
            raise ValueError(f"EnvConfig.mjx_impl must be 'jax' or 'warp', got {self.mjx_impl!r}")
        if self.grasp not in GRASPS:
            raise ValueError(f"EnvConfig.grasp must be 'snap' or 'hold', got {self.grasp!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"EnvConfig.observation must be one of {', '.join(map(repr, OBSERVATIONS))}, got {self.observation!r}"
            )
        if not isinstance(self.scene, SceneConfig):
            raise ValueError(f"EnvConfig.scene must be a SceneConfig, got {self.scene!r}")

    @classmethod
    def shaped(cls, **overrides) -> EnvConfig:
        """The default task with potential-based shaping: learnable by PPO alone on a laptop.

        Shaping: towards the window (1 per metre), then the window towards the target (3 per metre) and
        its orientation towards the target's (1 per radian). Without the orientation term learners held
        the window at the opening and found the 15-degree install test by chance: on MJX Warp 13 of 32
        seeds within 400 updates (H100); with it, 5 of 6 on the CPU (median 160 updates). The seed
        that still failed aligned the window (0.3 degrees) but held it 14 cm short of the opening in
        another arm posture, though a contact-free joint path to the install pose exists from there; at
        3 per metre all 6 seeds reached it (median 140; docs/findings.md)."""
        base = dict(shaping_ee_to_window=1.0, shaping_window_to_target=3.0, shaping_window_rotation=1.0)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def paper(cls, **overrides) -> EnvConfig:
        """The paper's task as closely as its text allows: 21-number state, sparse rewards, 3000 steps."""
        base = dict(
            observation="paper", max_steps=3000, shaping_ee_to_window=0.0, shaping_window_to_target=0.0
        )
        base.update(overrides)
        return cls(**base)


OBSERVATIONS = ("paper", "targets", "rich")

_OPTIONAL_COUNT = Rule(integer=True, low=1, optional=True)

# What each numeric field may hold (`winjax.checks`); every numeric field has a rule.
FIELD_RULES = {
    "nthread": Rule(integer=True, low=0, note="0: all CPUs"),
    "warp_naconmax": _OPTIONAL_COUNT,
    "warp_njmax": _OPTIONAL_COUNT,
    "max_steps": Rule(integer=True, low=1, high=I32_MAX),  # compared with the int32 step counter
    "action_scale": POSITIVE,
    "pickup_threshold": POSITIVE,
    "install_pos_tol": POSITIVE,
    "install_rot_tol": Rule(low=0.0, low_open=True, high=math.pi),
    "collision_margin": NONNEGATIVE,
    "pickup_reward": FINITE,
    "install_reward": FINITE,
    "collision_reward": FINITE,
    "step_penalty": FINITE,
    "shaping_ee_to_window": NONNEGATIVE,
    "shaping_window_to_target": NONNEGATIVE,
    "shaping_window_rotation": NONNEGATIVE,
    "window_xy_range": NONNEGATIVE,
    "window_yaw_range": NONNEGATIVE,
    "target_xyz_range": NONNEGATIVE,
    "target_yaw_range": NONNEGATIVE,
    "joint_noise": NONNEGATIVE,
}


def warp_sized_for(e: EnvConfig, worlds: int) -> EnvConfig:
    """``e`` with MJX Warp's contact buffer sized for ``worlds`` worlds stepped in one call (other
    backends, and a buffer already sized, unchanged)."""
    if e.backend != "mjx" or e.mjx_impl != "warp" or e.warp_naconmax is not None:
        return e
    return dataclasses.replace(e, warp_naconmax=WARP_CONTACTS_PER_ENV * worlds)


def check_warp_sized(e: EnvConfig, worlds: int, where: str = "train") -> None:
    """Refuses an MJX Warp env whose contact buffer is Warp's one-world default for a batch of
    ``worlds``: Warp would drop contacts, and the window pass through the arm, with only a printed
    warning."""
    if worlds > 1 and warp_sized_for(e, worlds) != e:
        raise ValueError(
            f"{where}: EnvConfig.warp_naconmax is None for {worlds} MJX Warp worlds: Warp's default "
            f"(48 contacts for all worlds together) drops contacts; build the env from "
            f"warp_sized_for(config, {worlds}) (winjax.env.config), or set warp_naconmax"
        )
