"""gymnasium faces of the window task: `WindowEnv` (one env) and `WindowVectorEnv` (a batch).

Both run winjax's own jitted functions (C MuJoCo, or MJX where ``EnvConfig.backend`` says so) and hand
out numpy arrays, so SB3, CleanRL and the rest of the gymnasium ecosystem can use the task.

- `WindowEnv` follows ``gymnasium.Env``: ``step`` returns the episode's last observation with
  ``terminated`` (installation or collision) and ``truncated`` (the time limit, or a non-finite
  physics state cut short) kept apart; after either, call ``reset``.
- `WindowVectorEnv` resets finished episodes itself, in the same step (gymnasium's
  ``AutoresetMode.SAME_STEP``, as winjax's own ``env.step`` does): the returned observation starts
  the next episode, and the finished one's last observation and info are in
  ``info["final_obs"]`` and ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``).

Needs gymnasium (``pip install "winjax[gym]"``).

Seeding follows gymnasium: ``reset(seed=s)`` makes the start state of a `WindowEnv`, and sub-env
``i`` of a `WindowVectorEnv` starts as a `WindowEnv` reset with seed ``s + i`` does.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from winjax.env import core
from winjax.env.config import EnvConfig

INFO_KEYS = ("grasped", "installed", "collided")


def _spaces(env: core.Env) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
    act = spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
    return obs, act


def _key(rng: np.random.Generator) -> jax.Array:
    """A JAX key drawn from a gymnasium generator (so seeding goes through ``np_random``)."""
    return jax.random.key(int(rng.integers(0, 2**31 - 1)))


def _info(task) -> dict[str, Any]:
    return {k: bool(getattr(task, k)) for k in INFO_KEYS}


def _batched_info(task) -> dict[str, np.ndarray]:
    """Per-key bool[n] arrays with their all-true masks, as gymnasium's vector envs lay out infos."""
    out = {}
    for k in INFO_KEYS:
        v = np.asarray(getattr(task, k), bool)
        out[k], out[f"_{k}"] = v, np.ones(v.shape, bool)
    return out


@functools.lru_cache(maxsize=8)
def _programs(env: core.Env):
    """The jitted reset and step of ``env``: compiled once, shared by every `WindowEnv` over it (an
    SB3 run makes several: its vectorised copies and the eval env)."""
    return jax.jit(functools.partial(core.reset, env)), jax.jit(functools.partial(core.step, env))


class WindowEnv(gymnasium.Env):
    """One window env as a ``gymnasium.Env`` (see the module doc).

    Args:
        config: the task (default: ``EnvConfig()``), unless ``env`` is given.
        env: an env made by `winjax.env.make_env`.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, *, env: core.Env | None = None):
        self.env = core.make_env(config) if env is None else env
        self.observation_space, self.action_space = _spaces(self.env)
        self._reset, self._step = _programs(self.env)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = self._reset(_key(self.np_random))
        return np.asarray(self._state.obs), _info(self._state.task)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("WindowEnv.step before reset")
        s = self._state = self._step(self._state, jnp.asarray(action, jnp.float32))
        s = jax.device_get(s)
        truncated = bool(s.truncated)
        terminated = bool(s.done) and not truncated
        return np.asarray(s.obs), float(s.reward), terminated, truncated, _info(s.task)


def _autoreset_step(env: core.Env, state, action):
    """``core.step_autoreset``, also returning the finished episodes' task flags (its final info)."""
    nxt = core.step(env, state, action)
    key_start, key_next = jax.random.split(nxt.key)
    restarted = core.restart_where(env, nxt, core.draw_start(env, key_start), nxt.done)
    return restarted.replace(key=key_next), nxt.task


class WindowVectorEnv(VectorEnv):
    """``num_envs`` window envs as one ``gymnasium.vector.VectorEnv``: one jitted, vmapped step.

    Args:
        num_envs: the batch.
        config: the task (default: ``EnvConfig()``), unless ``env`` is given.
        env: an env made by `winjax.env.make_env`.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, config: EnvConfig | None = None, *, env: core.Env | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"WindowVectorEnv: num_envs must be a positive integer, got {num_envs!r}")
        self.env = core.make_env(config) if env is None else env
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.env)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._reset = jax.jit(jax.vmap(lambda key: core.reset(self.env, key)))
        self._step = jax.jit(jax.vmap(lambda s, a: _autoreset_step(self.env, s, a)))
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
            rngs = [seeding.np_random(seed + i)[0] for i in range(self.num_envs)]
        else:
            rngs = [self.np_random] * self.num_envs
        self._state = self._reset(jnp.stack([_key(r) for r in rngs]))
        return np.asarray(self._state.obs), _batched_info(self._state.task)

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("WindowVectorEnv.step before reset")
        actions = jnp.asarray(actions, jnp.float32).reshape(self.action_space.shape)
        self._state, finished = self._step(self._state, actions)
        s, finished = jax.device_get((self._state, finished))
        done, truncated = np.asarray(s.done, bool), np.asarray(s.truncated, bool)
        info = _batched_info(s.task)
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = np.asarray(s.terminal_obs[i])
            final_info = {}
            for k in INFO_KEYS:
                final_info[k] = np.where(done, np.asarray(getattr(finished, k), bool), False)
                final_info[f"_{k}"] = done.copy()
            info.update(final_obs=final_obs, _final_obs=done, final_info=final_info, _final_info=done.copy())
        return (
            np.asarray(s.obs),
            np.asarray(s.reward, np.float64),
            done & ~truncated,
            truncated,
            info,
        )


__all__ = ["WindowEnv", "WindowVectorEnv"]
