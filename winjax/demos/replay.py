"""Replays demonstrations on the env from their stored start states with their stored actions.

All episodes of a set run together: one batched, jitted scan of the raw ``winjax.env.step`` (a
vmap over episodes), padded to the longest episode. On the C MuJoCo backend this is the recording's
own arithmetic, so a faithful file replays bit for bit; on MJX it agrees to within the backends'
differences.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from winjax.demos.recorder import initial_state, state_from_arrays
from winjax.demos.schema import Demos
from winjax.env import core


@dataclasses.dataclass(frozen=True)
class Replay:
    """What the env did with one episode's actions (host arrays, the episode's T steps).

    Attributes:
        obs: f32[T, 21]: s_{t+1} after each step.
        qvel: f32[T, nv].
        rewards: f32[T].
        terminated, truncated, grasped, installed, collided: bool[T], after each step.
        qpos, ctrl, eq_active, mocap_pos, mocap_quat: the rest of the physics state after each step,
            so that `state` can rebuild it.
    """

    obs: np.ndarray
    qvel: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    grasped: np.ndarray
    installed: np.ndarray
    collided: np.ndarray
    qpos: np.ndarray
    ctrl: np.ndarray
    eq_active: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray

    def state(self, env, t: int):
        """The `EnvState` after replayed step ``t`` (welds included), e.g. to render or to start from."""
        if not -len(self.obs) <= t < len(self.obs):
            raise IndexError(f"step {t} of a replay of {len(self.obs)} steps")
        return state_from_arrays(
            env,
            self.qpos[t],
            self.qvel[t],
            self.ctrl[t],
            self.eq_active[t],
            self.mocap_pos[t],
            self.mocap_quat[t],
        )


@functools.lru_cache(maxsize=4)
def _scan(env):
    def run(state, actions):
        def body(s, a):
            s = jax.vmap(lambda x, u: core.step(env, x, u))(s, a)
            t = s.task
            return s, (
                s.obs,
                s.physics.qvel,
                s.reward,
                s.done & ~s.truncated,
                s.truncated,
                t.grasped,
                t.installed,
                t.collided,
                s.physics.qpos,
                s.physics.ctrl,
                s.physics.eq_active,
                s.physics.mocap_pos,
                s.physics.mocap_quat,
            )

        return jax.lax.scan(body, state, actions)[1]

    return jax.jit(run)


def replay(env, demos: Demos, episodes=None) -> list[Replay]:
    """Replays the given episodes (default: all) in one batch; returns one `Replay` per episode."""
    episodes = list(range(demos.num_episodes)) if episodes is None else list(episodes)
    eps = [demos.episode(e) for e in episodes]
    t_max = max(len(ep["actions"]) for ep in eps)
    actions = np.zeros((t_max, len(eps), 7), np.float32)
    for i, ep in enumerate(eps):
        actions[: len(ep["actions"]), i] = ep["actions"]
    # C MuJoCo steps on the host: its callbacks read their buffers there, also where a GPU is the default.
    on_host = getattr(getattr(env, "config", None), "backend", None) == "c"
    with jax.default_device(jax.devices("cpu")[0] if on_host else None):
        state = jax.tree.map(lambda *xs: jnp.stack(xs), *[initial_state(env, ep) for ep in eps])
        out = jax.device_get(_scan(env)(state, jnp.asarray(actions)))
    results = []
    for i, ep in enumerate(eps):
        n = len(ep["actions"])
        results.append(Replay(*(np.asarray(x[:n, i]) for x in out)))
    return results
