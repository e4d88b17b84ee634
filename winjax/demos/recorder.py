"""Records demonstrations on the real env: a marker source drives the teleop controller, the env steps.

Every state, reward and event comes from ``winjax.env.step`` (the same code as training) on the C
MuJoCo backend, one jitted step per control period. The marker source is a person in the viewer
(`record_interactive`), the scripted expert, or a stored marker trajectory (`marker_source_from_array`,
`load_marker_trajectory`): the last two are the headless mode that CI tests.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from winjax.demos.schema import Demos, concat_episodes, make_metadata
from winjax.demos.teleop import TeleopConfig, TeleopController
from winjax.env import core
from winjax.types import EnvState


@dataclasses.dataclass(frozen=True)
class RecorderView:
    """What a marker source sees at a control step (host numpy)."""

    step: int
    obs: np.ndarray  # f32[21]: s_t
    ctrl: np.ndarray  # f32[7]: joint targets of s_t
    grasped: bool
    installed: bool
    controller: TeleopController


MarkerSource = Callable[[int, RecorderView], tuple[np.ndarray, np.ndarray]]
"""``source(step, view) -> (marker_pos f[3], marker_quat f[4] wxyz)``."""


def marker_source_from_array(poses) -> MarkerSource:
    """A source that plays back ``poses`` f[T, 7] (position, wxyz); it holds the last pose after T."""
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) == 0:
        raise ValueError(f"a marker trajectory must have shape (T, 7) with T >= 1, found {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("a marker trajectory must be finite")

    def source(step: int, view: RecorderView):
        p = poses[min(step, len(poses) - 1)]
        return p[:3], p[3:]

    return source


def load_marker_trajectory(path: str) -> np.ndarray:
    """f[T, 7] from a ``.npy`` (T, 7), a ``.csv`` of 7 columns (x y z qw qx qy qz, one row per 1/60 s)
    or a demonstration ``.npz`` (its first episode's marker poses)."""
    path = str(path)
    if path.endswith(".npy"):
        return np.load(path, allow_pickle=False)
    if path.endswith(".csv"):
        return np.loadtxt(path, delimiter=",", ndmin=2)
    if path.endswith(".npz"):
        from winjax.demos.io import load_demos

        ep = load_demos(path).episode(0)
        return np.concatenate([ep["marker_pos"], ep["marker_quat"]], axis=1)
    raise ValueError(f"{path}: a marker trajectory is a .npy, .csv or demonstration .npz file")


def state_from_arrays(env, qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat) -> EnvState:
    """An `EnvState` at a stored physics state (what ``reset`` builds, from given arrays)."""
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    start = core.StartState(
        qpos=f32(qpos),
        qvel=f32(qvel),
        ctrl=f32(ctrl),
        eq_active=jnp.asarray(eq_active, bool),
        mocap_pos=f32(mocap_pos),
        mocap_quat=f32(mocap_quat),
    )
    return core.state_at(env, start, jax.random.key(0), grasped=bool(np.any(eq_active)))


def initial_state(env, ep: dict) -> EnvState:
    """The stored start state of an episode (as `Demos.episode` returns it)."""
    return state_from_arrays(
        env,
        ep["qpos"][0],
        ep["qvel"][0],
        ep["init_ctrl"],
        ep["init_eq_active"],
        ep["init_mocap_pos"],
        ep["init_mocap_quat"],
    )


@functools.lru_cache(maxsize=8)
def _stepper(env):
    """One compiled program per env: set the marker, take a raw step, return what the log needs."""
    marker = env.scene.ids.marker_mocap

    def run(state: EnvState, action, mpos, mquat):
        p = state.physics
        p = p.replace(
            mocap_pos=p.mocap_pos.at[marker].set(mpos), mocap_quat=p.mocap_quat.at[marker].set(mquat)
        )
        new = core.step(env, state.replace(physics=p), action)
        terminated = new.done & ~new.truncated
        log = (
            new.physics.ctrl,
            new.reward,
            terminated,
            new.truncated,
            new.task.grasped,
            new.task.installed,
            new.task.collided,
        )
        return new, log

    return jax.jit(run)


@dataclasses.dataclass
class Recording:
    """One recorded episode: its arrays (stored fields) and how it ended."""

    episode: dict
    status: str  # "installed", "collided", "truncated", "stopped"
    steps: int
    seconds: float

    @property
    def ok(self) -> bool:
        return self.status == "installed"


def record_episode(
    env,
    source: MarkerSource,
    state: EnvState,
    teleop: TeleopConfig | None = None,
    max_steps: int | None = None,
    seed: int = -1,
    should_stop: Callable[[], bool] | None = None,
    on_step: Callable[[EnvState, np.ndarray, np.ndarray], None] | None = None,
    controller: TeleopController | None = None,
) -> Recording:
    """Runs one episode from ``state`` with the marker from ``source``.

    Args:
        env: a `winjax.env.Env` (C backend advised: one env, host loop).
        source: the marker source.
        state: the start state (``env.reset(key)`` or `initial_state`).
        teleop: controller settings.
        max_steps: stop after this many steps (default: the env's ``max_steps``; the env truncates
            there too).
        seed: stored with the episode.
        should_stop: polled every step (the viewer's save/discard keys).
        on_step: called after every step with (new state, marker pos, marker quat) (the viewer).
        controller: the teleop controller to use (e.g. one bound already); default: a new one of
            ``teleop``'s settings.
    """
    if controller is None:
        controller = TeleopController(env.scene, env.consts.max_delta, teleop)
    stepper = _stepper(env)
    limit = env.config.max_steps if max_steps is None else max_steps
    m = env.scene.mj_model
    init = jax.device_get(state.physics)
    rows = {
        k: []
        for k in (
            "obs",
            "qvel",
            "actions",
            "ctrl",
            "marker_pos",
            "marker_quat",
            "rewards",
            "terminations",
            "truncations",
        )
    }
    obs, qvel, ctrl = np.asarray(state.obs), np.asarray(init.qvel), np.asarray(init.ctrl)
    grasped, installed = bool(state.task.grasped), False
    pickup_state, status, t0 = -1, "stopped", time.perf_counter()
    for t in range(limit):
        view = RecorderView(
            step=t, obs=obs, ctrl=ctrl, grasped=grasped, installed=installed, controller=controller
        )
        mpos, mquat = source(t, view)
        mpos = np.asarray(mpos, np.float32)
        mquat = np.asarray(mquat, np.float64)
        norm = np.linalg.norm(mquat)
        if abs(norm - 1.0) > 1e-6:  # normalise once: a stored (already unit) pose is used as it is
            mquat = mquat / norm
        mquat = mquat.astype(np.float32)
        action = controller.action(t, ctrl, mpos, mquat)
        state, log = stepper(state, action, mpos, mquat)
        new_ctrl, reward, terminated, truncated, grasped_now, installed, collided = jax.device_get(log)
        for k, v in (
            ("obs", obs),
            ("qvel", qvel),
            ("actions", action),
            ("ctrl", new_ctrl),
            ("marker_pos", mpos),
            ("marker_quat", mquat),
            ("rewards", reward),
            ("terminations", terminated),
            ("truncations", truncated),
        ):
            rows[k].append(v)
        if bool(grasped_now) and not grasped and pickup_state < 0:
            pickup_state = t + 1
        grasped = bool(grasped_now)
        obs, qvel, ctrl = jax.device_get((state.obs, state.physics.qvel, state.physics.ctrl))
        if on_step is not None:
            on_step(state, mpos, mquat)
        if terminated or truncated:
            status = "installed" if installed else "collided" if collided else "truncated"
            break
        if should_stop is not None and should_stop():
            break
    final = jax.device_get(state.physics)
    n = len(rows["actions"])
    ep = {
        k: np.stack(v).astype(np.bool_ if k in ("terminations", "truncations") else np.float32)
        for k, v in rows.items()
    }
    if status == "stopped" and n:
        ep["truncations"][-1] = True  # a stopped recording ends like a time limit
    ep.update(
        key_states=np.array([0, pickup_state, n if status == "installed" else -1], np.int64),
        init_ctrl=np.asarray(init.ctrl, np.float32),
        init_eq_active=np.asarray(init.eq_active, bool),
        init_mocap_pos=np.asarray(init.mocap_pos, np.float32).reshape(m.nmocap, 3),
        init_mocap_quat=np.asarray(init.mocap_quat, np.float32).reshape(m.nmocap, 4),
        final_qpos=np.asarray(final.qpos, np.float32),
        final_qvel=np.asarray(final.qvel, np.float32),
        seeds=np.int64(seed),
        bind_steps=np.int64(controller.bind_step),
    )
    return Recording(episode=ep, status=status, steps=n, seconds=time.perf_counter() - t0)


def demos_from_recordings(env, recordings: list[Recording], source: str, **notes) -> Demos:
    """A checked `Demos` of the successful recordings (raises if none installed the window)."""
    good = [r.episode for r in recordings if r.ok]
    if not good:
        raise ValueError(f"no recording installed the window ({[r.status for r in recordings]})")
    return Demos.create(concat_episodes(good), make_metadata(env, source, **notes))


def record_headless(env, source: MarkerSource, key: jax.Array | int = 0, **kwargs) -> Recording:
    """One episode from ``env.reset(key)`` driven by ``source`` (no display needed)."""
    seed = int(key) if isinstance(key, int) else -1
    key = jax.random.key(key) if isinstance(key, int) else key
    return record_episode(env, source, core.reset(env, key), seed=seed, **kwargs)
