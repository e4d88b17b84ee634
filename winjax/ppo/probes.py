"""Probe environments whose optimal values or actions are known in closed form.

Each probe isolates one part of the learner (after the probes of rejax's tests and Andy Jones's "Debugging
RL"): value fitting, observation dependence, discounting, action dependence, credit assignment across a
step, and bootstrapping through truncation. All satisfy `winjax.types.Env` with pure single-env
``reset`` and ``step`` that auto-reset like the real env. ``test_obs`` lists the distinct observations,
``optimal_value(gamma)`` the true values there, and ``optimal_action()`` the optimal deterministic
actions (for probes where the action matters).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from winjax.types import EnvState


@struct.dataclass
class ProbeState:
    """Internal state of a probe (``EnvState.physics``).

    Attributes:
        context: f32[]: a per-episode random sign, or the first action (delayed probe).
    """

    context: jax.Array


def _state(obs, context, key, step=0) -> EnvState:
    obs = jnp.asarray(obs, jnp.float32)
    return EnvState(
        physics=ProbeState(context=jnp.asarray(context, jnp.float32)),
        obs=obs,
        reward=jnp.zeros((), jnp.float32),
        done=jnp.zeros((), bool),
        truncated=jnp.zeros((), bool),
        terminal_obs=obs,
        step=jnp.asarray(step, jnp.int32),
        task=None,
        key=key,
        nonfinite=jnp.zeros((), jnp.int32),
    )


def _advance(env, state: EnvState, obs, context, reward, terminated, time_limit=None) -> EnvState:
    """The stepped state, auto-reset if the episode ended (``terminal_obs`` keeps its last obs)."""
    step = state.step + 1
    terminated = jnp.asarray(terminated, bool)
    truncated = jnp.zeros((), bool) if time_limit is None else (step >= time_limit) & ~terminated
    done = terminated | truncated
    key_reset, key_next = jax.random.split(state.key)
    fresh = env.reset(key_reset)
    obs = jnp.asarray(obs, jnp.float32)
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    return EnvState(
        physics=ProbeState(context=pick(fresh.physics.context, jnp.asarray(context, jnp.float32))),
        obs=pick(fresh.obs, obs),
        reward=jnp.asarray(reward, jnp.float32),
        done=done,
        truncated=truncated,
        terminal_obs=obs,
        step=jnp.where(done, 0, step),
        task=None,
        key=key_next,
        nonfinite=state.nonfinite,
    )


def _sign_state(key: jax.Array) -> EnvState:
    """A one-number state whose obs and context are the same random sign."""
    key_sign, key_state = jax.random.split(key)
    sign = _random_sign(key_sign)
    return _state(sign[None], sign, key_state)


def _random_sign(key: jax.Array) -> jax.Array:
    return jnp.where(jax.random.bernoulli(key), 1.0, -1.0)


@dataclasses.dataclass(frozen=True)
class _Probe:
    """What the probes share: a one-number action and, unless a probe says otherwise, a one-number
    observation, with episodes that start at a constant obs of ones (context 0)."""

    observation_size: int = 1
    action_size: int = 1

    def reset(self, key: jax.Array) -> EnvState:
        return _state(jnp.ones(self.observation_size), 0.0, key)


@dataclasses.dataclass(frozen=True)
class ConstantRewardProbe(_Probe):
    """One step, constant obs, reward 1: V = 1 (tests value fitting)."""

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return _advance(self, state, jnp.ones(1), 0.0, 1.0, True)

    test_obs = property(lambda self: jnp.ones((1, 1)))

    def optimal_value(self, gamma: float) -> jax.Array:
        return jnp.ones(1)


@dataclasses.dataclass(frozen=True)
class ObsRewardProbe(_Probe):
    """One step, obs ±1 at random, reward = obs: V(o) = o (tests that the critic reads the obs)."""

    def reset(self, key: jax.Array) -> EnvState:
        return _sign_state(key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        sign = state.physics.context
        return _advance(self, state, sign[None], sign, sign, True)

    test_obs = property(lambda self: jnp.array([[-1.0], [1.0]]))

    def optimal_value(self, gamma: float) -> jax.Array:
        return jnp.array([-1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class TwoStepProbe(_Probe):
    """Two steps, obs = one-hot step, reward 1 only at the second: V = (γ, 1) (tests discounting)."""

    observation_size: int = 2

    def reset(self, key: jax.Array) -> EnvState:
        return _state(jnp.array([1.0, 0.0]), 0.0, key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        second = state.step == 1
        return _advance(self, state, jnp.array([0.0, 1.0]), 0.0, second.astype(jnp.float32), second)

    test_obs = property(lambda self: jnp.eye(2))

    def optimal_value(self, gamma: float) -> jax.Array:
        return jnp.array([gamma, 1.0])


@dataclasses.dataclass(frozen=True)
class ActionRewardProbe(_Probe):
    """One step, constant obs, reward ``1 - (a - target)^2``: the optimal action is ``target``."""

    target: float = 0.5

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        reward = 1.0 - jnp.sum(jnp.square(action - self.target))
        return _advance(self, state, jnp.ones(1), 0.0, reward, True)

    test_obs = property(lambda self: jnp.ones((1, 1)))

    def optimal_action(self) -> jax.Array:
        return jnp.full((1, 1), self.target)


@dataclasses.dataclass(frozen=True)
class ObsActionProbe(_Probe):
    """One step, obs ±1, reward ``1 - (a - scale * o)^2``: the optimal action is ``scale * o``."""

    scale: float = 0.5

    def reset(self, key: jax.Array) -> EnvState:
        return _sign_state(key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        sign = state.physics.context
        reward = 1.0 - jnp.sum(jnp.square(action - self.scale * sign))
        return _advance(self, state, sign[None], sign, reward, True)

    test_obs = property(lambda self: jnp.array([[-1.0], [1.0]]))

    def optimal_action(self) -> jax.Array:
        return self.scale * self.test_obs


@dataclasses.dataclass(frozen=True)
class DelayedActionProbe(_Probe):
    """Two steps; the first action is paid for one step later, ``1 - (a_0 - target)^2``.

    The obs is the one-hot step; the second action does not matter. Tests credit assignment through
    the value of the intermediate state.
    """

    target: float = -0.5
    observation_size: int = 2

    def reset(self, key: jax.Array) -> EnvState:
        return _state(jnp.array([1.0, 0.0]), 0.0, key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        second = state.step == 1
        first_action = jnp.where(second, state.physics.context, action[0])
        reward = jnp.where(second, 1.0 - jnp.square(first_action - self.target), 0.0)
        return _advance(self, state, jnp.array([0.0, 1.0]), first_action, reward, second)

    test_obs = property(lambda self: jnp.array([[1.0, 0.0]]))

    def optimal_action(self) -> jax.Array:
        return jnp.full((1, 1), self.target)


@dataclasses.dataclass(frozen=True)
class TruncationProbe(_Probe):
    """Constant obs, reward 1, never terminates, truncated after ``time_limit`` steps: V = 1/(1-γ).

    The obs does not show the time, so only bootstrapping through the truncation from
    V(terminal_obs) gives this value; a learner that treats the time limit as a termination learns
    the mean over steps of ``(1 - γ^(L-t)) / (1 - γ)`` instead.
    """

    time_limit: int = 4

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        return _advance(self, state, jnp.ones(1), 0.0, 1.0, False, self.time_limit)

    test_obs = property(lambda self: jnp.ones((1, 1)))

    def optimal_value(self, gamma: float) -> jax.Array:
        return jnp.full((1,), 1.0 / (1.0 - gamma))

    def value_if_truncation_terminates(self, gamma: float) -> float:
        """What a learner that does not bootstrap through truncation converges to (for contrast)."""
        steps = range(self.time_limit)
        return sum((1.0 - gamma ** (self.time_limit - t)) / (1.0 - gamma) for t in steps) / len(steps)


@dataclasses.dataclass(frozen=True)
class NonFiniteProbe:
    """Wraps a probe and injects NaN: into the reward of steps taken at episode step
    ``reward_at``, and into the observation produced by the step taken at ``obs_at`` (``-1``: never).
    """

    base: TruncationProbe = TruncationProbe()
    reward_at: int = 1
    obs_at: int = -1

    @property
    def observation_size(self) -> int:
        return self.base.observation_size

    @property
    def action_size(self) -> int:
        return self.base.action_size

    def reset(self, key: jax.Array) -> EnvState:
        return self.base.reset(key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        nxt = self.base.step(state, action)
        reward = jnp.where(state.step == self.reward_at, jnp.nan, nxt.reward)
        poison = state.step == self.obs_at
        terminal_obs = jnp.where(poison, jnp.nan, nxt.terminal_obs)
        obs = jnp.where(poison & ~nxt.done, jnp.nan, nxt.obs)
        return nxt.replace(reward=reward, obs=obs, terminal_obs=terminal_obs)


@struct.dataclass
class ProbeStart:
    """A stored probe state (what ``ProbeBank.start_from`` starts an episode at).

    Attributes:
        obs: f32[obs]: the bank's (padded) observation.
        context: f32[]: the probe's context (its random sign, or the delayed probe's first action).
        step: i32[]: the episode step.
    """

    obs: jax.Array
    context: jax.Array
    step: jax.Array


def _pad_obs(state: EnvState, size: int) -> EnvState:
    pad = lambda x: jnp.pad(x, (0, size - x.shape[-1]))  # noqa: E731
    return state.replace(obs=pad(state.obs), terminal_obs=pad(state.terminal_obs))


@dataclasses.dataclass(frozen=True)
class ChainProbe(_Probe):
    """A sparse-reward line: x starts at 0, an action moves it by ``speed * clip(a, -1, 1)``, and
    reaching ``x >= 1`` pays 1 and ends the episode; ``time_limit`` steps truncate it.

    From the start the goal takes ``ceil(1 / speed)`` steps of the largest action, which a zero-mean
    random policy almost never strings together; from a state near the goal one step does. So a
    reverse curriculum over a demonstration's states (``start_from`` takes a stored x) is what makes
    it learnable, and its known answer is the frontier walking back to x = 0. Optimal action: +1.
    """

    speed: float = 0.1
    time_limit: int = 15

    def reset(self, key: jax.Array) -> EnvState:
        return _state(jnp.zeros(1), 0.0, key)

    def start_from(self, start: jax.Array, key: jax.Array) -> EnvState:
        return _state(jnp.reshape(start, (1,)), 0.0, key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        x = state.obs[0] + self.speed * jnp.clip(action[0], -1.0, 1.0)
        x = jnp.maximum(x, 0.0)
        goal = x >= 1.0 - 1e-6
        return _advance(self, state, x[None], 0.0, goal.astype(jnp.float32), goal, self.time_limit)

    def optimal_action(self) -> jax.Array:
        return jnp.ones(1)


@dataclasses.dataclass(frozen=True)
class ProbeBank:
    """Several probes behind one env; ``index`` (an int or a traced i32) chooses the one that runs.

    Observations are zero-padded to the largest probe's size. Building the bank inside a vmapped
    function with a batched ``index`` trains every probe in one compiled program, which is how the
    tests keep compile time down: ``jax.vmap(lambda i, k: make_train(ProbeBank(probes, i), cfg)(k, hp))``.
    All probes must have the same action size.
    """

    probes: tuple
    index: jax.typing.ArrayLike = 0

    @property
    def observation_size(self) -> int:
        return max(p.observation_size for p in self.probes)

    @property
    def action_size(self) -> int:
        return self.probes[0].action_size

    def pad(self, obs: jax.Array) -> jax.Array:
        """Pads probe observations ``[..., n]`` to the bank's size."""
        width = [(0, 0)] * (obs.ndim - 1) + [(0, self.observation_size - obs.shape[-1])]
        return jnp.pad(obs, width)

    def reset(self, key: jax.Array) -> EnvState:
        size = self.observation_size
        branches = [lambda k, p=p: _pad_obs(p.reset(k), size) for p in self.probes]
        return jax.lax.switch(self.index, branches, key)

    def start_from(self, start: ProbeStart, key: jax.Array) -> EnvState:
        """An episode's first state at a stored `ProbeStart` (what the ``reset`` demo strategy uses)."""
        return _state(start.obs, start.context, key, start.step)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        size = self.observation_size

        def branch(probe):
            def run(s, a):
                n = probe.observation_size
                inner = s.replace(obs=s.obs[:n], terminal_obs=s.terminal_obs[:n])
                return _pad_obs(probe.step(inner, a), size)

            return run

        return jax.lax.switch(self.index, [branch(p) for p in self.probes], state, action)
