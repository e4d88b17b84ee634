"""The validator: is each demonstration usable, and how good is it?

Per episode it replays the stored actions from the stored start state (`winjax.demos.replay`) and
checks that the replay reproduces the logged states, rewards and events, that the window is picked
up at the logged pickup state and installed at the last step, that the arm never touches the window,
and it counts joint-limit and joint-speed violations. A quality score in [0, 100] weighs path
efficiency, smoothness (jerk) and idle time:

    efficiency = straight-line tool travel (bind -> pickup -> installation) / tool path length
    smoothness = 1 / (1 + rms jerk of the tool / 50 m/s³)
    score      = 100 (0.4 efficiency + 0.3 smoothness + 0.3 (1 - idle fraction))

An episode is *unusable* when it does not end in installation, collides, does not replay (states off
by more than ``state_tol`` or events at other steps), or has a scene of another version.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from winjax.demos.io import check_scene
from winjax.demos.replay import replay
from winjax.demos.schema import ARM_Q, DemoError, Demos
from winjax.scene.config import IIWA_JOINT_LIMITS, IIWA_VELOCITY_LIMITS

JERK_SCALE = 50.0  # m/s³: the rms jerk at which smoothness is 1/2
IDLE_ACTION = 0.01  # |action| below this on every joint counts as idle
# MuJoCo's joint ranges are soft: a loaded joint held at its limit sinks about a milliradian past it.
LIMIT_TOL = 2e-3


@dataclasses.dataclass(frozen=True)
class EpisodeReport:
    """The validator's findings for one episode."""

    episode: int
    length: int
    seconds: float
    picked_up: bool
    installed: bool
    collided: bool
    replay_error: float  # max |obs_replay - obs_logged| (nan: not replayed)
    reward_error: float  # max |reward_replay - reward_logged|
    events_match: bool
    joint_limit_steps: int
    velocity_steps: int  # steps with a joint faster than its speed limit
    efficiency: float
    rms_jerk: float
    idle_fraction: float
    score: float
    problems: tuple[str, ...]

    @property
    def usable(self) -> bool:
        return not self.problems


def tool_positions(scene, joint_angles: np.ndarray) -> np.ndarray:
    """f[T, 3]: the tool-face position for each row of joint angles (C kinematics)."""
    m = scene.mj_model
    d = mujoco.MjData(m)
    adr = np.array(scene.ids.arm_qpos)
    out = np.empty((len(joint_angles), 3))
    for i, q in enumerate(joint_angles):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        out[i] = d.site_xpos[scene.ids.ee_site]
    return out


def quality(scene, states: np.ndarray, actions: np.ndarray, key_states, bind_step: int, dt: float) -> dict:
    """Path efficiency, rms jerk [m/s³] and idle fraction of one episode (states f[T+1, 21])."""
    ee = tool_positions(scene, states[:, ARM_Q])
    start = max(int(bind_step), 0)
    _, pick, end = (int(k) for k in key_states)
    path = float(np.sum(np.linalg.norm(np.diff(ee[start : end + 1], axis=0), axis=1)))
    direct = float(np.linalg.norm(ee[pick] - ee[start]) + np.linalg.norm(ee[end] - ee[pick]))
    efficiency = direct / path if path > 1e-9 else 0.0
    jerk = np.diff(ee, n=3, axis=0) / dt**3 if len(ee) > 3 else np.zeros((1, 3))
    rms_jerk = float(np.sqrt(np.mean(np.sum(jerk**2, axis=1))))
    idle = float(np.mean(np.max(np.abs(actions), axis=1) < IDLE_ACTION))
    smooth = 1.0 / (1.0 + rms_jerk / JERK_SCALE)
    score = 100.0 * (0.4 * efficiency + 0.3 * smooth + 0.3 * (1.0 - idle))
    return dict(efficiency=efficiency, rms_jerk=rms_jerk, idle_fraction=idle, score=score)


def validate(
    env,
    demos: Demos,
    state_tol: float = 1e-4,
    reward_tol: float = 1e-6,
    source: str = "<memory>",
    length_range=(2, 100_000),
) -> list[EpisodeReport]:
    """Checks every episode of ``demos`` on ``env`` (C backend: exact replay). See the module doc.

    Raises `DemoError` if the set was recorded on another scene.
    """
    check_scene(demos, env, source)
    replayable = demos.metadata.get("replayable", True)
    replays = replay(env, demos) if replayable else [None] * demos.num_episodes
    dt = float(demos.metadata["control_dt"])
    vmax = np.array(IIWA_VELOCITY_LIMITS) * 1.05
    qmax = np.array(IIWA_JOINT_LIMITS) + LIMIT_TOL
    arm_dof = np.array(env.scene.ids.arm_dof)
    reports = []
    for e, rep in enumerate(replays):
        ep = demos.episode(e)
        n = len(ep["actions"])
        keys = ep["key_states"]
        states = demos.states(e)
        problems = []
        logged_pick = keys[1] - 1  # the step whose reward was the pickup's
        if rep is not None:
            err = float(np.max(np.abs(rep.obs - ep["next_obs"])))
            rerr = float(np.max(np.abs(rep.rewards - ep["rewards"])))
            picked = bool(rep.grasped[-1])
            pick_step = int(np.argmax(rep.grasped)) if picked else -1
            installed = bool(rep.installed[-1]) and bool(rep.terminated[-1])
            collided = bool(rep.collided.any())
            events = (
                pick_step == logged_pick
                and not rep.terminated[:-1].any()
                and bool(rep.terminated[-1]) == bool(ep["terminations"][-1])
            )
            if err > state_tol:
                problems.append(f"replay differs from the log by {err:.3g} (> {state_tol})")
            if rerr > reward_tol:
                problems.append(f"replayed rewards differ by {rerr:.3g}")
            if not events:
                problems.append(f"events differ: replay picks up at step {pick_step}, log at {logged_pick}")
            qvel = np.concatenate([ep["qvel"][1:], ep["final_qvel"][None]])[:, arm_dof]
        else:
            err = rerr = float("nan")
            picked = keys[1] > 0
            installed = bool(ep["terminations"][-1]) and ep["rewards"][-1] > 1.5
            collided = bool(np.any(ep["rewards"] <= -0.5))
            events = True
            qvel = np.diff(states[:, ARM_Q], axis=0) / dt
        if not picked:
            problems.append("the window is never picked up")
        if not installed:
            problems.append("the episode does not end with installation")
        if collided:
            problems.append("the arm collides with the window")
        if not length_range[0] <= n <= length_range[1]:
            problems.append(f"length {n} outside {length_range}")
        limit_steps = int(np.sum(np.any(np.abs(states[1:, ARM_Q]) > qmax, axis=1)))
        vel_steps = int(np.sum(np.any(np.abs(qvel) > vmax, axis=1)))
        q = quality(env.scene, states, ep["actions"], keys, int(ep["bind_steps"]), dt)
        reports.append(
            EpisodeReport(
                episode=e,
                length=n,
                seconds=n * dt,
                picked_up=picked,
                installed=installed,
                collided=collided,
                replay_error=err,
                reward_error=rerr,
                events_match=events,
                joint_limit_steps=limit_steps,
                velocity_steps=vel_steps,
                problems=tuple(problems),
                **q,
            )
        )
    return reports


def format_report(reports: list[EpisodeReport], title: str = "") -> str:
    """A text table of the reports, one line per episode, and a verdict."""
    head = f"{'ep':>3} {'steps':>6} {'s':>6} {'pick':>4} {'inst':>4} {'coll':>4} {'replay':>8} {'qlim':>4} {'vel':>4} {'eff':>5} {'jerk':>7} {'idle':>5} {'score':>5}  problems"
    lines = [title] if title else []
    lines.append(head)
    for r in reports:
        lines.append(
            f"{r.episode:>3} {r.length:>6} {r.seconds:>6.1f} {'y' if r.picked_up else 'n':>4} "
            f"{'y' if r.installed else 'n':>4} {'y' if r.collided else 'n':>4} {r.replay_error:>8.1e} "
            f"{r.joint_limit_steps:>4} {r.velocity_steps:>4} {r.efficiency:>5.2f} {r.rms_jerk:>7.2f} "
            f"{r.idle_fraction:>5.2f} {r.score:>5.1f}  {'; '.join(r.problems) or 'ok'}"
        )
    bad = [r.episode for r in reports if not r.usable]
    lines.append(
        f"{len(reports) - len(bad)} of {len(reports)} usable" + (f"; unusable: {bad}" if bad else "")
    )
    return "\n".join(lines)


__all__ = ["DemoError", "EpisodeReport", "format_report", "quality", "validate"]
