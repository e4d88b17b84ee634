"""A demonstration replayed at the arm's speed: the same joint-target path in fewer control steps.

A person moves the arm a few hundredths of its speed limit a step and holds still for long stretches:
the bundled demonstrations take 6,000-8,000 control steps, more than the paper's 3000-step episode,
for a path the arm can follow in a few hundred. A learner that imitates those actions moves at the
person's pace and cannot finish within the task's own episode, and a reverse curriculum along them
walks back thousands of steps of holding still.

`retime` merges consecutive actions while their sum stays within ``max_action`` of the speed limit in
every joint (a held stretch merges into the move after it), so the joint targets pass through a
subsequence of the person's, and replays the merged actions on C MuJoCo to record the new states,
with the marker at the pose of each group's last step. After the last action the targets hold for up
to ``settle`` steps while the arm catches up, and so they do at the person's pickup until the
window is picked up. An episode whose replay does not install the window is
retimed again at half the cap, down to ``min_action``; if none installs, `retime` raises.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from winjax.demos.schema import DemoError, Demos, concat_episodes


def merge_actions(actions: np.ndarray, max_action: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy merge of consecutive actions: ``(merged [K, 7], last [K])``, ``last[k]`` the index of
    the last original step of group k. Each group's sum stays within ``max_action`` in every joint
    (a single step larger than that is its own group, unchanged)."""
    if not max_action > 0:
        raise ValueError(f"max_action must be > 0, got {max_action}")
    merged, last = [], []
    acc = np.zeros(actions.shape[1], np.float64)
    for t, a in enumerate(np.asarray(actions, np.float64)):
        if t and np.abs(acc + a).max() > max_action:
            merged.append(acc)
            last.append(t - 1)
            acc = a.copy()
        else:
            acc = acc + a
    if len(actions):
        merged.append(acc)
        last.append(len(actions) - 1)
    return np.asarray(merged, np.float32).reshape(-1, actions.shape[1]), np.asarray(last, np.int64)


class _Playback:
    """The marker source and teleop controller stand-in for `record_episode`: the merged actions up
    to the person's pickup, then still targets until the window is picked up, then the rest, then
    still targets until it is installed (a fast arm lags its targets, and the pickup needs the tool
    within reach of the window, not only its targets)."""

    def __init__(self, before, after, pose_before, pose_after, bind_step: int, wait: int):
        self.parts = ((before, pose_before), (after, pose_after))
        self.bind_step, self.wait = bind_step, wait
        self.part, self.i, self.waited, self.pose = 0, 0, 0, pose_before[0]
        self.zero = np.zeros(before.shape[1], np.float32)

    def source(self, t, view):
        actions, poses = self.parts[self.part]
        if self.part == 0 and self.i >= len(actions) and (view.grasped or self.waited >= self.wait):
            self.part, self.i = 1, 0
            actions, poses = self.parts[1]
        if self.i < len(actions):
            self._next = actions[self.i]
            self.pose = poses[self.i]
            self.i += 1
        else:
            self._next = self.zero
            self.waited += self.part == 0
        return self.pose[:3], self.pose[3:]

    def action(self, t, ctrl, mpos, mquat):
        return self._next


def retime_episode(env, ep: dict, max_action: float, settle: int):
    """One episode (a `Demos.episode`) retimed at ``max_action``: the `Recording` of its replay."""
    from winjax.demos.recorder import initial_state, record_episode

    actions = ep["actions"]
    pose = np.concatenate([ep["marker_pos"], ep["marker_quat"]], axis=1)
    pick = int(ep["key_states"][1])
    pick = len(actions) if pick < 0 else pick
    before, last_b = merge_actions(actions[:pick], max_action) if pick else (actions[:0], np.zeros(0, int))
    after, last_a = merge_actions(actions[pick:], max_action)
    bind = int(ep["bind_steps"])
    bind = -1 if bind < 0 else int(np.searchsorted(np.concatenate([last_b, last_a + pick]), bind))
    play = _Playback(before, after, pose[last_b] if pick else pose[:1], pose[pick:][last_a], bind, settle)
    return record_episode(
        env,
        play.source,
        initial_state(env, ep),
        max_steps=len(before) + len(after) + 2 * settle,
        seed=int(ep["seeds"]),
        controller=play,
    )


@dataclasses.dataclass(frozen=True)
class RetimeInfo:
    """Per episode: its length before and after, and the cap that installed."""

    lengths_before: tuple[int, ...]
    lengths_after: tuple[int, ...]
    max_action: tuple[float, ...]


def retime(
    env, demos: Demos, max_action: float = 1.0, *, settle: int = 300, min_action: float = 0.05
) -> tuple[Demos, RetimeInfo]:
    """``demos`` replayed at up to ``max_action`` of the arm's speed limit (see the module doc).

    Args:
        env: the C-backend env the set replays on (`winjax.demos.loading.replay_env`).
        demos: a checked set, recorded on ``env``'s scene.
        max_action: the largest merged action in any joint, a fraction of the speed limit (<= 1).
        settle: steps the targets hold after the last action for the installation to happen.
        min_action: the smallest cap tried before giving up on an episode.
    """
    if not 0 < max_action <= 1:
        raise ValueError(f"max_action must be in (0, 1], got {max_action}")
    episodes, caps = [], []
    for e in range(demos.num_episodes):
        ep, cap = demos.episode(e), max_action
        while True:
            rec = retime_episode(env, ep, cap, settle)
            if rec.ok:
                break
            cap /= 2
            if cap < min_action:
                raise DemoError(
                    f"episode {e}",
                    "actions",
                    f"a retimed replay that installs the window (caps {max_action} down to {min_action})",
                    f"{rec.status} at {cap * 2:g}",
                )
        episodes.append(rec.episode)
        caps.append(cap)
    meta = dict(demos.metadata)
    meta["retimed"] = {"max_action": float(max_action), "settle": int(settle), "caps": caps}
    out = Demos.create(concat_episodes(episodes), meta)
    info = RetimeInfo(
        lengths_before=tuple(int(n) for n in demos.lengths),
        lengths_after=tuple(int(n) for n in out.lengths),
        max_action=tuple(float(c) for c in caps),
    )
    return out, info
