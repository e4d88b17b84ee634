"""Types shared across winjax: the environment state and the environment protocol.

Arrays carry their shapes in comments; a leading batch axis is added by ``jax.vmap`` from outside.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
from flax import struct


@struct.dataclass
class TaskState:
    """Typed task flags of one environment (all shape ``()``)."""

    grasped: jax.Array  # bool: the window is attached to the tool
    installed: jax.Array  # bool: the window reached the target this episode
    collided: jax.Array  # bool: the arm touched the window this episode
    picked_reward_given: jax.Array  # bool: the +1 pickup reward was paid this episode
    potential: jax.Array  # f32: shaping potential of this state (valid after the first step)
    has_potential: jax.Array  # bool: ``potential`` was computed (a reset has none yet)
    # f32[7]: with ``EnvConfig.grasp="hold"`` the pose (position, wxyz quaternion) in the tool frame at
    # which the grasp weld holds the window; None with ``"snap"``, whose welds have fixed poses.
    grip: jax.Array | None = None


@struct.dataclass
class EnvState:
    """State of one environment after a ``reset`` or ``step``.

    ``done`` marks the end of an episode at this step (terminated or truncated). With auto-reset the
    other fields already describe the next episode's first state, and ``terminal_obs`` keeps the last
    observation of the finished one so that a learner can bootstrap through truncation.
    """

    physics: Any  # backend-specific pytree of arrays (mjx.Data or C MuJoCo state arrays)
    obs: jax.Array  # f32[obs_size]
    reward: jax.Array  # f32[]
    done: jax.Array  # bool[]: terminated or truncated at this step
    truncated: jax.Array  # bool[]: ended by the time limit (bootstrap from terminal_obs)
    terminal_obs: jax.Array  # f32[obs_size]: observation at the end of the episode (== obs if not done)
    step: jax.Array  # i32[]: control steps since the episode began
    task: Any  # TaskState or, for probe environments, any pytree
    key: jax.Array  # PRNG key used for the next auto-reset
    nonfinite: jax.Array  # i32[]: episodes reset because physics produced NaN/Inf


class Env(Protocol):
    """What the learner needs of an environment: pure single-env functions (the caller vmaps)."""

    @property
    def observation_size(self) -> int: ...

    @property
    def action_size(self) -> int: ...

    def reset(self, key: jax.Array) -> EnvState: ...

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Steps one control period and auto-resets a finished episode (see ``EnvState``)."""
        ...
