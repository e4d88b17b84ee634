"""Policy and value networks (flax linen) and the action distribution.

Policy and value are separate MLPs (as in Spinning Up, which the paper's pseudo-code follows). The policy
is a diagonal Gaussian whose log std is a state-independent parameter; with ``PPOConfig.policy = "tanh"``
its sample is squashed by tanh. The distribution works on the *raw* (pre-squash) sample ``u``, which is
what the learner stores: the env gets ``to_env(u)``, and ``log_prob(u)`` is the density of the env action
(the tanh Jacobian included), so stored agent actions never go through ``atanh``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from winjax.ppo.config import PPOConfig
from winjax.ppo.normalize import ObsStats, normalize_obs

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_TANH_DEMO_BOUND = 0.999
ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "elu": nn.elu, "swish": nn.swish}
HIDDEN_INIT_SCALE = math.sqrt(2.0)  # orthogonal init of every hidden layer
# A small output scale starts the mean near 0 for every state (Andrychowicz et al. 2021).
MEAN_INIT_SCALE = 0.01


class MLP(nn.Module):
    """Dense layers with orthogonal initialisation (scale √2 inside, ``out_scale`` at the output)."""

    hidden: Sequence[int]
    out_size: int
    activation: str = "tanh"
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATIONS[self.activation]
        for width in self.hidden:
            x = act(nn.Dense(width, kernel_init=nn.initializers.orthogonal(HIDDEN_INIT_SCALE))(x))
        return nn.Dense(self.out_size, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)


class PolicyNet(nn.Module):
    """Maps observations ``[..., obs]`` to the Gaussian's mean and log std ``[..., act]``."""

    action_size: int
    hidden: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = MLP(self.hidden, self.action_size, self.activation, out_scale=MEAN_INIT_SCALE)(obs)
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_size,))
        return mean, jnp.broadcast_to(log_std, mean.shape)


class ValueNet(nn.Module):
    """Maps observations ``[..., obs]`` to state values ``[...]``."""

    hidden: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden, 1, self.activation, out_scale=1.0)(obs)[..., 0]


@struct.dataclass
class ActionDist:
    """Diagonal Gaussian over the raw action ``u``, optionally tanh-squashed for the env.

    Attributes:
        mean: f32[..., act].
        log_std: f32[..., act].
        squash: static: the env action is ``tanh(u)`` (else ``clip(u, -1, 1)``).
    """

    mean: jax.Array
    log_std: jax.Array
    squash: bool = struct.field(pytree_node=False, default=False)

    def sample(self, key: jax.Array) -> jax.Array:
        """Draws a raw action ``u`` of shape ``mean.shape``."""
        noise = jax.random.normal(key, self.mean.shape, self.mean.dtype)
        return self.mean + jnp.exp(self.log_std) * noise

    def log_prob(self, u: jax.Array) -> jax.Array:
        """Log density of the env action ``to_env(u)``, summed over action dims: ``[...]``."""
        z = (u - self.mean) * jnp.exp(-self.log_std)
        logp = jnp.sum(-0.5 * jnp.square(z) - self.log_std - _LOG_SQRT_2PI, axis=-1)
        if self.squash:
            # log(1 - tanh(u)^2) in a form that is stable for large |u|.
            log_det = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))
            logp = logp - jnp.sum(log_det, axis=-1)
        return logp

    def entropy(self) -> jax.Array:
        """Entropy of the Gaussian over ``u`` (for tanh, the pre-squash entropy, as a bonus)."""
        return jnp.sum(self.log_std + 0.5 + _LOG_SQRT_2PI, axis=-1)

    def to_env(self, u: jax.Array) -> jax.Array:
        """Env action in [-1, 1] for a raw action."""
        return jnp.tanh(u) if self.squash else jnp.clip(u, -1.0, 1.0)

    def mode(self) -> jax.Array:
        """Deterministic env action."""
        return self.to_env(self.mean)

    def from_env(self, action: jax.Array) -> jax.Array:
        """Raw action for an env action, e.g. a demonstration's (kept inside the tanh bounds)."""
        return raw_action(action, self.squash)


def raw_action(action: jax.Array, squash: bool) -> jax.Array:
    """The raw action whose env action is ``action``; under tanh, ``action`` is first clipped to
    ±0.999 because a demo action on the bound would map to ±inf."""
    if squash:
        return jnp.arctanh(jnp.clip(action, -_TANH_DEMO_BOUND, _TANH_DEMO_BOUND))
    return action


@struct.dataclass
class Params:
    """Parameters (or per-network optimizer states) of the two networks."""

    policy: dict
    value: dict


@dataclasses.dataclass(frozen=True)
class Networks:
    """The policy and value networks as pure functions of parameters and observation statistics."""

    policy_net: PolicyNet
    value_net: ValueNet
    obs_size: int
    action_size: int
    normalize: bool
    squash: bool
    obs_clip: float
    obs_std_floor: float

    def init(self, key: jax.Array, init_log_std: jax.Array) -> Params:
        """Initial parameters; the policy's log std is set to ``init_log_std`` (may be traced).

        Vmapped (over seeds), it runs one seed after another: a batched orthogonal init is a batched
        LAPACK QR, and on a 2-core CPU two of those running at once deadlocked XLA:CPU's thread pool
        (each waiting inside ``ParallelBatchMap`` for threads the other held).
        """
        return jax.custom_batching.sequential_vmap(self._init)(key, init_log_std)

    def _init(self, key: jax.Array, init_log_std: jax.Array) -> Params:
        key_policy, key_value = jax.random.split(key)
        dummy = jnp.zeros((self.obs_size,), jnp.float32)
        policy = self.policy_net.init(key_policy, dummy)
        log_std = jnp.full((self.action_size,), init_log_std, jnp.float32)
        policy = {"params": {**policy["params"], "log_std": log_std}}
        return Params(policy=policy, value=self.value_net.init(key_value, dummy))

    def _input(self, stats: ObsStats, obs: jax.Array) -> jax.Array:
        return normalize_obs(stats, obs, self.obs_clip, self.obs_std_floor) if self.normalize else obs

    def dist(self, policy_params: dict, stats: ObsStats, obs: jax.Array) -> ActionDist:
        """Action distribution for observations ``[..., obs]``."""
        mean, log_std = self.policy_net.apply(policy_params, self._input(stats, obs))
        return ActionDist(mean=mean, log_std=log_std, squash=self.squash)

    def value(self, value_params: dict, stats: ObsStats, obs: jax.Array) -> jax.Array:
        """State values ``[...]`` for observations ``[..., obs]``."""
        return self.value_net.apply(value_params, self._input(stats, obs))

    def from_env(self, action: jax.Array) -> jax.Array:
        """Raw action for an env action (see `raw_action`)."""
        return raw_action(action, self.squash)


def make_networks(config: PPOConfig, obs_size: int, action_size: int) -> Networks:
    """Builds the networks that ``config`` describes for the given observation and action sizes."""
    return Networks(
        policy_net=PolicyNet(action_size, config.policy_hidden, config.activation),
        value_net=ValueNet(config.value_hidden, config.activation),
        obs_size=obs_size,
        action_size=action_size,
        normalize=config.normalize_obs,
        squash=config.policy == "tanh",
        obs_clip=config.obs_clip,
        obs_std_floor=config.obs_std_floor,
    )
