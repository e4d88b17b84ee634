"""What the viewer plays: the states of a demonstration, or of a policy's deterministic rollout.

A `Playback` holds the states s_0..s_T as the scene needs them (qpos and mocap poses), the rewards
of the T steps and the steps where the window was picked up, installed or collided with.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from winjax.env import core


@dataclasses.dataclass(frozen=True)
class Playback:
    """States s_0..s_T of one episode, its rewards and its events.

    Attributes:
        title: what it is (a file and episode, a checkpoint and seed).
        qpos: f[T + 1, nq].
        mocap_pos, mocap_quat: f[T + 1, nmocap, 3] and f[T + 1, nmocap, 4].
        rewards: f[T]: the reward of step t (s_t -> s_{t+1}).
        events: (state index, name) of "pickup", "installation" and "collision", in order.
        dt: control period [s].
        marker: whether the teleop marker means anything (a demonstration) or not (a policy).
    """

    title: str
    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    rewards: np.ndarray
    events: tuple[tuple[int, str], ...]
    dt: float
    marker: bool = True

    @property
    def steps(self) -> int:
        return len(self.rewards)

    @property
    def returns(self) -> np.ndarray:
        """f[T + 1]: the return up to each state."""
        return np.concatenate([[0.0], np.cumsum(self.rewards, dtype=np.float64)])


def playback_from_demo(scene, demos, episode: int = 0, title: str = "") -> Playback:
    """Episode ``episode`` of a `Demos` set on ``scene`` (its states hold every body's pose)."""
    if not 0 <= episode < demos.num_episodes:
        raise ValueError(f"{title or 'the set'}: no episode {episode} (it has {demos.num_episodes})")
    ep = demos.episode(episode)
    states = demos.states(episode)
    m, ids = scene.mj_model, scene.ids
    n = len(states)
    qpos = np.tile(np.asarray(m.key_qpos[0], np.float64), (n, 1))
    qpos[:, list(ids.arm_qpos)] = states[:, 0:7]
    qpos[:, ids.window_qpos : ids.window_qpos + 7] = states[:, 7:14]
    mocap_pos = np.tile(np.asarray(ep["init_mocap_pos"], np.float64), (n, 1, 1))
    mocap_quat = np.tile(np.asarray(ep["init_mocap_quat"], np.float64), (n, 1, 1))
    mocap_pos[:, ids.target_mocap], mocap_quat[:, ids.target_mocap] = states[:, 14:17], states[:, 17:21]
    mocap_pos[1:, ids.marker_mocap], mocap_quat[1:, ids.marker_mocap] = ep["marker_pos"], ep["marker_quat"]
    _, pickup, installation = (int(k) for k in ep["key_states"])
    events = [(pickup, "pickup")] if pickup > 0 else []
    if installation > 0:
        events.append((installation, "installation"))
    return Playback(
        title=title or f"episode {episode}",
        qpos=qpos,
        mocap_pos=mocap_pos,
        mocap_quat=mocap_quat,
        rewards=np.asarray(ep["rewards"], np.float64),
        events=tuple(events),
        dt=float(demos.metadata["control_dt"]),
    )


def playback_from_rollout(
    env, policy, seed: int = 0, max_steps: int | None = None, title: str = ""
) -> Playback:
    """A deterministic rollout of ``policy`` (``policy(obs) -> action``) from ``env.reset(seed)``, until
    the episode ends or ``max_steps`` (default: the env's limit)."""
    step = jax.jit(lambda s, a: core.step(env, s, a))
    state = core.reset(env, jax.random.key(seed))
    limit = env.config.max_steps if max_steps is None else max_steps
    phys = jax.device_get(state.physics)
    qpos, mpos, mquat = [np.asarray(phys.qpos)], [np.asarray(phys.mocap_pos)], [np.asarray(phys.mocap_quat)]
    rewards, events = [], []
    grasped = bool(state.task.grasped)
    for t in range(limit):
        state = step(state, policy(state.obs))
        phys, task, reward, done = jax.device_get((state.physics, state.task, state.reward, state.done))
        qpos.append(np.asarray(phys.qpos))
        mpos.append(np.asarray(phys.mocap_pos))
        mquat.append(np.asarray(phys.mocap_quat))
        rewards.append(float(reward))
        if bool(task.grasped) and not grasped:
            events.append((t + 1, "pickup"))
        grasped = bool(task.grasped)
        if bool(task.installed):
            events.append((t + 1, "installation"))
        if bool(task.collided):
            events.append((t + 1, "collision"))
        if bool(done):
            break
    return Playback(
        title=title or f"rollout from seed {seed}",
        qpos=np.stack(qpos),
        mocap_pos=np.stack(mpos).reshape(len(qpos), -1, 3),
        mocap_quat=np.stack(mquat).reshape(len(qpos), -1, 4),
        rewards=np.asarray(rewards),
        events=tuple(events),
        dt=float(env.config.scene.control_dt),
        marker=False,
    )


def checkpoint_playback(path: str, seed: int = 0, policy_seed: int = 0, max_steps: int | None = None):
    """A checkpoint's deterministic rollout on the C backend: (its env, the `Playback`).

    Raises FileNotFoundError for a missing checkpoint and ValueError (one line) for one of another env
    or of another observation size, or a ``policy_seed`` the run does not have.
    """
    from winjax.env import make_env
    from winjax.ppo.checkpoint import load_checkpoint

    ck = load_checkpoint(path)
    record = ck.meta.get("env", {})
    name = record.get("name", record.get("kind"))
    if name != "window":
        raise ValueError(
            f"{ck.path}: trained on the env {record.get('type') or name!r}, not the window task that "
            "winjax view shows"
        )
    env = ck.make_env()
    if env.backend != "c":  # the same task on the host: one env, deterministic, no accelerator needed
        env = make_env(dataclasses.replace(env.config, backend="c", nthread=1))
    sizes = ck.meta["sizes"]
    if sizes["obs"] != env.observation_size or sizes["act"] != env.action_size:
        raise ValueError(
            f"{ck.path}: its policy takes {sizes['obs']} observations and gives {sizes['act']} actions; "
            f"the env has {env.observation_size} and {env.action_size}"
        )
    if not 0 <= policy_seed < ck.seeds:
        raise ValueError(f"{ck.path}: --policy-seed {policy_seed}: the run trained seeds 0..{ck.seeds - 1}")
    title = f"{ck.path} (update {ck.step}, policy seed {policy_seed}), start seed {seed}"
    return env, playback_from_rollout(env, ck.policy(policy_seed), seed, max_steps, title)
