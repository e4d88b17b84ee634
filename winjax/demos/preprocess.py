"""Demonstrations into the learner's 6-tuples (s, a, r, v, log p, s'): the paper's rule and others.

The paper (section 4.1) keeps three key states of each demonstration, the initial state, the pickup
state and the installation (termination) state, and samples the other rows at random between them so
the demonstration fits its share of the batch. Each kept state s_k becomes a row:

- ``s``: the observation s_k; ``s'``: the next *kept* state (the last row's is itself);
- ``a``: the action taken in s_k, zeros at the last (terminal) row. ``action_source="env"`` (default)
  gives the env action that was applied (joint-target change / max_delta: the demo replays exactly
  with it); ``"joint_deltas"`` gives the paper's literal one, the measured joint change q_{k+1} - q_k
  over the next control step, in the same units (/ max_delta). They differ by the servos' lag.
  Either is clipped into ``[-action_clip, action_clip]`` (a tanh-squashed policy has infinite
  log-density at ±1) and the clipped entries are counted;
- ``r``: the task reward received on arriving at s_k (the paper fills 1 at the pickup state, 2 at
  the installation state, -1/3000 elsewhere, the initial state included);
- ``v = r + γ v'`` backwards from the last row, ``log p = ln 0.75`` (both by
  `winjax.ppo.demo.demo_set_from_episodes`).

Row selection rules (``method``): ``"paper"`` (key states + uniform random others), ``"even"``
(key states + evenly spaced others), ``"near_keys"`` (random, denser close to the key states, the
handcrafted alternative the paper suggests), ``"contiguous"`` (a run of consecutive states ending at
each later key state and one starting at the initial state: true one-step transitions for
strategies that need them) and ``"all"`` (every state; ``n_rows`` must cover the longest demo).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from winjax.demos.schema import ARM_Q, Demos

METHODS = ("paper", "even", "near_keys", "contiguous", "all")


@dataclasses.dataclass(frozen=True)
class PreprocessInfo:
    """What the preprocessing kept: per demo the kept state numbers and the number of clipped actions."""

    kept: tuple[np.ndarray, ...]
    clipped: tuple[int, ...]
    method: str
    action_source: str

    @property
    def total_clipped(self) -> int:
        return int(sum(self.clipped))


def select_states(n_states: int, key_states, n_rows: int, method: str = "paper", rng=None) -> np.ndarray:
    """Sorted state numbers (of 0..n_states-1) to keep: the key states and ``n_rows`` in all.

    If the demo has at most ``n_rows`` states every state is kept.
    """
    if method not in METHODS:
        raise ValueError(f"row selection method must be one of {METHODS}, got {method!r}")
    keys = np.unique(np.asarray(key_states, np.int64))
    if keys.min() < 0 or keys.max() >= n_states:
        raise ValueError(f"key states {keys.tolist()} outside the demo's {n_states} states")
    if n_rows < len(keys):
        raise ValueError(f"n_rows = {n_rows} cannot hold the {len(keys)} key states")
    if method == "all" or n_states <= n_rows:
        if n_states > n_rows:
            raise ValueError(f"method 'all' needs n_rows >= {n_states}, got {n_rows}")
        return np.arange(n_states)
    rng = np.random.default_rng(0) if rng is None else rng
    others = np.setdiff1d(np.arange(n_states), keys)
    k = n_rows - len(keys)
    if method == "paper":
        extra = rng.choice(others, size=k, replace=False)
    elif method == "even":
        extra = others[np.round(np.linspace(0, len(others) - 1, k)).astype(np.int64)] if k else others[:0]
        extra = np.unique(extra)
        if len(extra) < k:  # rounding collisions: fill from the rest at random
            rest = np.setdiff1d(others, extra)
            extra = np.concatenate([extra, rng.choice(rest, size=k - len(extra), replace=False)])
    elif method == "near_keys":
        dist = np.min(np.abs(others[:, None] - keys[None, :]), axis=1).astype(float)
        scale = max(n_states / (4.0 * len(keys)), 1.0)
        w = np.exp(-dist / scale)
        extra = rng.choice(others, size=k, replace=False, p=w / w.sum())
    else:  # contiguous
        later = keys[keys > 0]
        first = keys[0]
        runs = np.array_split(np.arange(k), len(later) + 1)
        chosen = [np.arange(first + 1, first + 1 + len(runs[0]))]
        for key, run in zip(later, runs[1:], strict=True):
            chosen.append(np.arange(key - len(run), key))
        extra = np.setdiff1d(np.unique(np.concatenate(chosen)), keys)
        if len(extra) < k:  # runs overlapped: top up with the states before the earliest run
            rest = np.setdiff1d(others, extra)
            extra = np.concatenate([extra, rest[: k - len(extra)]])
    return np.sort(np.concatenate([keys, extra]).astype(np.int64))


def episode_rows(
    demos: Demos,
    e: int,
    kept: np.ndarray,
    max_delta,
    step_penalty: float,
    action_source: str = "env",
    action_clip: float = 0.999,
):
    """(s, a, r, s', n_clipped) of episode ``e`` at the kept state numbers (numpy, before v and log p)."""
    ep = demos.episode(e)
    states = demos.states(e)
    n = len(ep["actions"])  # T; states 0..T
    kept = np.asarray(kept, np.int64)
    obs = states[kept]
    nxt = states[np.concatenate([kept[1:], kept[-1:]])]
    if action_source == "env":
        per_step = ep["actions"]
    elif action_source == "joint_deltas":
        per_step = ep["joint_deltas"] / np.asarray(max_delta, np.float32)
    else:
        raise ValueError(f"action_source must be 'env' or 'joint_deltas', got {action_source!r}")
    actions = np.zeros((len(kept), per_step.shape[1]), np.float32)
    inside = kept < n
    actions[inside] = per_step[kept[inside]]
    n_clipped = int(np.sum(np.abs(actions) > action_clip))
    actions = np.clip(actions, -action_clip, action_clip)
    arrival = np.concatenate([[np.float32(step_penalty)], ep["rewards"]]).astype(np.float32)
    return obs, actions, arrival[kept], nxt, n_clipped


def observations_for(env, demos: Demos, e: int, kept: np.ndarray) -> np.ndarray:
    """f32[K, env.observation_size]: the env's own observation of episode ``e``'s kept states.

    For ``observation="paper"`` these are the stored 21 numbers, for ``"targets"`` those and the servo
    targets in force (the stored ``init_ctrl`` and ``ctrl``). For ``"rich"`` the stored qpos,
    qvel and grasp state go through the env's own ``observe``, so demos and rollouts share one
    definition (the tool position is forward kinematics of the stored joint angles).
    """
    states = demos.states(e)
    kept = np.asarray(kept, np.int64)
    if env.config.observation == "paper":
        return states[kept]
    ep = demos.episode(e)
    if env.config.observation == "targets":
        # The servo targets in force at state t are those commanded at step t - 1.
        targets = np.concatenate([ep["init_ctrl"][None], ep["ctrl"]])[:, :7]
        return np.concatenate([states[kept], targets[kept]], axis=1).astype(np.float32)
    from winjax.env.core import observe
    from winjax.physics import CState

    m, ids = env.scene.mj_model, env.scene.ids
    qvel = np.concatenate([ep["qvel"], ep["final_qvel"][None]])
    pickup = int(ep["key_states"][1])
    key_mpos = m.key_mpos[0].reshape(m.nmocap, 3).astype(np.float32)
    key_mquat = m.key_mquat[0].reshape(m.nmocap, 4).astype(np.float32)
    rows = []
    for t in kept:
        qpos = np.zeros(m.nq, np.float32)
        qpos[:14] = states[t, :14]
        mocap_pos, mocap_quat = key_mpos.copy(), key_mquat.copy()
        mocap_pos[ids.target_mocap] = states[t, 14:17]
        mocap_quat[ids.target_mocap] = states[t, 17:21]
        eq = np.zeros(m.neq, bool)
        eq[list(ids.weld_eqs)] = t >= pickup  # which weld does not change the observation
        phys = CState(
            time=np.float32(0),
            qpos=qpos,
            qvel=qvel[t].astype(np.float32),
            ctrl=np.zeros(m.nu, np.float32),
            eq_active=eq,
            mocap_pos=mocap_pos,
            mocap_quat=mocap_quat,
            sensordata=np.zeros(m.nsensordata, np.float32),
        )
        rows.append(np.asarray(observe(env, phys)))
    return np.stack(rows).astype(np.float32)


def weld_at_pickup(env, demos: Demos, e: int) -> np.ndarray:
    """bool[neq]: the equality constraints episode ``e`` has on after its pickup (the env's rule).

    The env switches on the weld nearer the window's pose relative to the tool at pickup; this applies
    the same rule to the stored pickup state (tool orientation from C MuJoCo's kinematics).
    """
    import mujoco

    from winjax.env import geometry

    ep = demos.episode(e)
    m, ids = env.scene.mj_model, env.scene.ids
    pickup = int(ep["key_states"][1])
    states = demos.states(e)
    d = mujoco.MjData(m)
    d.qpos[:14] = states[pickup, :14]
    mujoco.mj_forward(m, d)
    tool = d.sensordata[ids.sensor_ee_quat : ids.sensor_ee_quat + 4]
    wquat = states[pickup, 10:14]
    rel = np.asarray(geometry.quat_mul(geometry.quat_conj(np.asarray(tool, np.float32)), wquat))
    along = abs(rel[1]) >= abs(rel[2])
    eq = np.zeros(m.neq, bool)
    eq[ids.weld_eqs[0 if along else 1]] = True
    return eq


def start_states(env, demos: Demos, e: int) -> dict[str, np.ndarray]:
    """The simulator state at each step s_0..s_{T-1} of episode ``e``: `winjax.env.core.StartState`
    fields with a leading [T] axis (what the ``reset`` demo strategy starts episodes from).

    qpos and qvel are the stored ones; ctrl is the joint targets in force at s_t (``init_ctrl``, then
    the targets commanded at step t - 1); the grasp weld is on from the pickup state on (the env's
    choice of weld, `weld_at_pickup`); mocap bodies are the episode's initial ones (the target does
    not move; the marker is visual only).
    """
    ep = demos.episode(e)
    n = len(ep["actions"])
    pickup = int(ep["key_states"][1])
    ctrl = np.concatenate([ep["init_ctrl"][None], ep["ctrl"][:-1]]).astype(np.float32)
    held = weld_at_pickup(env, demos, e)
    eq = np.where((np.arange(n) >= pickup)[:, None], held[None], ep["init_eq_active"][None])
    rep = lambda x: np.repeat(np.asarray(x, np.float32)[None], n, axis=0)  # noqa: E731
    return {
        "qpos": np.asarray(ep["qpos"], np.float32),
        "qvel": np.asarray(ep["qvel"], np.float32),
        "ctrl": ctrl,
        "eq_active": eq.astype(bool),
        "mocap_pos": rep(ep["init_mocap_pos"]),
        "mocap_quat": rep(ep["init_mocap_quat"]),
    }


def motion_progress(qpos: np.ndarray) -> np.ndarray:
    """f32[T]: how far along its motion each of T states is, in steps: the path length so far of the
    arm's joints (rad) and the window's position (m) (``qpos[:, :10]``), scaled to run from 0 to T - 1.
    A stretch where nothing moves adds nothing; a demo that never moves counts its steps."""
    q = np.asarray(qpos, np.float64)[:, :10]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    n = len(q)
    if n < 2 or path[-1] <= 0.0:
        return np.arange(n, dtype=np.float32)
    return (path / path[-1] * (n - 1)).astype(np.float32)


def to_demo_set(
    demos: Demos,
    max_delta,
    n_rows: int,
    method: str = "paper",
    seed: int = 0,
    gamma: float = 0.99,
    step_penalty: float = -1.0 / 3000.0,
    action_source: str = "env",
    action_clip: float = 0.999,
    episodes=None,
    env=None,
    with_starts: bool = True,
):
    """The learner's `winjax.ppo.demo.DemoSet` [D, n_rows] (padded, masked) and a `PreprocessInfo`.

    Args:
        demos: the set.
        max_delta: f[7] joint-target change per step at action 1 (``env.consts.max_delta``).
        n_rows: rows per demonstration (its share of the batch).
        method: row selection rule (see the module doc).
        seed: the random selection's seed (demo i uses ``seed + i``).
        gamma: discount of the stored values (the paper: 0.99).
        step_penalty: the reward of the initial state's row (the env's ``step_penalty``).
        action_source: "env" or "joint_deltas" (see the module doc).
        action_clip: actions are clipped into [-action_clip, action_clip].
        episodes: which episodes (default all).
        env: when given, observations are the env's own (``observations_for``): needed for
            ``EnvConfig(observation="rich")``; default: the stored 21 numbers.
        with_starts: with ``env``, also fill ``DemoSet.starts`` / ``start_mask`` with the simulator
            state of every recorded step (`start_states`), for the ``reset`` demo strategy.
    """
    from winjax.ppo.demo import demo_set_from_episodes

    episodes = list(range(demos.num_episodes)) if episodes is None else list(episodes)
    d = len(episodes)
    obs_size = 21 if env is None else env.observation_size
    obs = np.zeros((d, n_rows, obs_size), np.float32)
    act = np.zeros((d, n_rows, 7), np.float32)
    rew = np.zeros((d, n_rows), np.float32)
    nxt = np.zeros((d, n_rows, obs_size), np.float32)
    mask = np.zeros((d, n_rows), bool)
    kept_all, clipped = [], []
    for i, e in enumerate(episodes):
        ep = demos.episode(e)
        kept = select_states(
            len(ep["actions"]) + 1, ep["key_states"], n_rows, method, np.random.default_rng(seed + i)
        )
        o, a, r, s2, c = episode_rows(demos, e, kept, max_delta, step_penalty, action_source, action_clip)
        if env is not None:
            o = observations_for(env, demos, e, kept)
            s2 = np.concatenate([o[1:], o[-1:]])
        k = len(kept)
        obs[i, :k], act[i, :k], rew[i, :k], nxt[i, :k], mask[i, :k] = o, a, r, s2, True
        kept_all.append(kept)
        clipped.append(c)
    demo_set = demo_set_from_episodes(obs, act, rew, mask, gamma=gamma, next_obs=nxt)
    if env is not None and with_starts:
        import jax.numpy as jnp

        from winjax.env.core import StartState

        per_ep = [start_states(env, demos, e) for e in episodes]
        s_max = max(len(p["qpos"]) for p in per_ep)
        start_mask = np.zeros((d, s_max), bool)
        fields = {}
        for name in per_ep[0]:
            tail = per_ep[0][name].shape[1:]
            out = np.zeros((d, s_max) + tail, per_ep[0][name].dtype)
            for i, p in enumerate(per_ep):
                out[i, : len(p[name])] = p[name]
                out[i, len(p[name]) :] = p[name][-1]  # padding repeats the last valid start
                start_mask[i, : len(p[name])] = True
            fields[name] = jnp.asarray(out)
        progress = np.zeros((d, s_max), np.float32)
        for i, p in enumerate(per_ep):
            n = len(p["qpos"])
            progress[i, :n] = motion_progress(p["qpos"])
            progress[i, n:] = progress[i, n - 1]
        demo_set = demo_set.replace(
            starts=StartState(**fields),
            start_mask=jnp.asarray(start_mask),
            start_progress=jnp.asarray(progress),
        )
    return demo_set, PreprocessInfo(
        kept=tuple(kept_all), clipped=tuple(clipped), method=method, action_source=action_source
    )


def joint_angles(demos: Demos, e: int) -> np.ndarray:
    """f32[T+1, 7]: the measured joint angles of episode ``e``'s states."""
    return demos.states(e)[:, ARM_Q]
