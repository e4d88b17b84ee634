"""PPO configuration: static structure (`PPOConfig`) apart from sweepable numbers (`HParams`).

The split answers "what can I sweep?" from the types alone. Every field of `PPOConfig` changes the shape
or the structure of the compiled program, so changing it recompiles and it cannot be vmapped. Every field
of `HParams` is a ``jax.Array`` scalar, so a stacked `HParams` (see `stack_hparams`) can be vmapped
together with the PRNG key: ``jax.jit(jax.vmap(train))(keys, stacked_hparams)`` runs one program for many
seeds and settings.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from winjax.checks import (
    COUNT,
    FINITE,
    FRACTION,
    I32_MAX,
    NONNEGATIVE,
    POSITIVE,
    SIZE,
    Rule,
    check,
    check_elements,
    check_fields,
)

PolicyKind = Literal["gaussian", "tanh"]
_ACTIVATIONS = ("tanh", "relu", "elu", "swish")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static structure of a PPO run (hashable; any change recompiles).

    Attributes:
        num_envs: environments stepped in parallel (vmapped) during the rollout.
        unroll_length: control steps per environment per update; one update's batch has
            ``num_envs * unroll_length`` rows.
        num_minibatches: minibatches per epoch; must divide the batch size.
        num_epochs: passes over the batch per update.
        num_updates: updates in one `make_train` run (the length of its outer ``lax.scan``).
        policy_hidden: hidden layer widths of the policy MLP.
        value_hidden: hidden layer widths of the value MLP.
        activation: hidden activation, one of ``tanh``, ``relu``, ``elu``, ``swish``.
        policy: ``gaussian`` (diagonal Gaussian with state-independent log std, actions clipped to
            [-1, 1] before the env) or ``tanh`` (the Gaussian sample squashed by tanh).
        normalize_obs: normalise observations with running statistics (`winjax.ppo.normalize`).
        normalize_advantage: standardise advantages over each update's whole batch (demo rows included,
            as the paper's buffer does).
        clip_value: clip the value loss around the stored value (``HParams.value_clip_eps``).
        target_kl: if set, stop an update's remaining minibatch steps once the approximate KL of the
            agent rows exceeds ``1.5 * target_kl`` (Spinning Up's rule). ``None`` disables it.
        demo_slot: rows of each update's batch reserved for demonstrations (0: no slot). The slot is the
            tail of the env-major batch; it holds agent rows whenever no demo row is active there.
        demo_strategy: which demonstration strategies run: a name of `winjax.ppo.demo.STRATEGIES`, several
            joined by ``+`` (``"recompute+dapg"``) or a tuple of names. At most one *slot* strategy
            (``paper``, ``recompute``, or ``switch``: either, per run: how demo rows in the batch get
            log p, advantages and targets; without one the slot keeps agent rows); any of the *added*
            ones (``dapg``, ``sil``: loss terms on the demo rows; ``reset``: episodes started from
            demo states). See `demo_strategies` and `winjax.ppo.demo`.
        bc_steps: behaviour-cloning warm start: Adam steps on ``-mean log π(a|s)`` over the run's demo
            before the first update (0: none). Runs only when ``hp.demo_updates > 0``.
        critic_steps: critic warm start: Adam steps regressing V(s) on the demo's discounted
            return-to-go before the first update (0: none). Runs only when ``hp.demo_updates > 0``.
        sil_agent_rows: the ``sil`` term also imitates the agent's own rows whose episode ended in a
            success (a termination with positive reward) within the unroll.
        demo_diagnostics: record the per-update diagnostics of demo rows (ratio quantiles, gradient
            share; one extra forward and backward pass over the batch per update).
        adam_eps: Adam's epsilon.
        obs_clip: normalised observations are clipped to ``[-obs_clip, obs_clip]``.
    """

    num_envs: int = 64
    unroll_length: int = 16
    num_minibatches: int = 4
    num_epochs: int = 4
    num_updates: int = 100
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    policy: PolicyKind = "gaussian"
    normalize_obs: bool = True
    normalize_advantage: bool = True
    clip_value: bool = False
    target_kl: float | None = None
    demo_slot: int = 0
    demo_strategy: str | tuple[str, ...] = "paper"
    bc_steps: int = 0
    critic_steps: int = 0
    sil_agent_rows: bool = False
    demo_diagnostics: bool = True
    adam_eps: float = 1e-5
    obs_clip: float = 10.0

    def __post_init__(self):
        if isinstance(self.demo_strategy, list):
            object.__setattr__(self, "demo_strategy", tuple(self.demo_strategy))
        # Tuples keep the config hashable even when a caller passes lists.
        for name in ("policy_hidden", "value_hidden"):
            if isinstance(getattr(self, name), (list, np.ndarray)):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        check_fields(self, PPO_RULES)
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"PPOConfig.num_minibatches must divide the batch evenly: num_envs * unroll_length = "
                f"{self.batch_size} is not divisible by num_minibatches = {self.num_minibatches}"
            )
        if self.demo_slot > self.batch_size:
            raise ValueError(
                f"PPOConfig.demo_slot must lie in [0, num_envs * unroll_length = {self.batch_size}], "
                f"got {self.demo_slot}"
            )
        if self.policy not in ("gaussian", "tanh"):
            raise ValueError(f"PPOConfig.policy must be 'gaussian' or 'tanh', got {self.policy!r}")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"PPOConfig.activation must be one of {_ACTIVATIONS}, got {self.activation!r}")

    @property
    def batch_size(self) -> int:
        """Rows in one update's batch: ``num_envs * unroll_length``."""
        return self.num_envs * self.unroll_length

    @property
    def demo_strategies(self) -> tuple[str, ...]:
        """``demo_strategy`` as a tuple of names (``"recompute+dapg"`` -> ``("recompute", "dapg")``)."""
        spec = self.demo_strategy
        names = spec.split("+") if isinstance(spec, str) else list(spec)
        return tuple(n.strip() for n in names if n.strip())

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def env_steps_per_update(self) -> int:
        """Environment steps simulated per update (slot rows included: they are simulated either way).

        Host code computes exact totals as ``int(update_idx) * env_steps_per_update``; a device int32
        counter would wrap at 2**31 steps, which a GPU run reaches in under an hour.
        """
        return self.batch_size

    @classmethod
    def paper(cls, **overrides) -> PPOConfig:
        """The paper's batch shape, which follows Spinning Up's PPO defaults.

        One environment, 4000 steps per update ("epoch"), (64, 64) tanh MLPs, full-batch gradient
        steps repeated 80 times with early stopping at a KL of 0.01, advantages standardised, no
        observation normalisation, and a demo slot of 2000 rows (half the buffer; the paper gives no
        number). Unlike Spinning Up, the KL stop also ends the value steps of that update.
        """
        fields = dict(
            num_envs=1,
            unroll_length=4000,
            num_minibatches=1,
            num_epochs=80,
            policy_hidden=(64, 64),
            value_hidden=(64, 64),
            activation="tanh",
            policy="gaussian",
            normalize_obs=False,
            normalize_advantage=True,
            clip_value=False,
            target_kl=0.01,
            demo_slot=2000,
            demo_strategy="paper",
            adam_eps=1e-8,
        )
        fields.update(overrides)
        return cls(**fields)


@struct.dataclass
class HParams:
    """Hyperparameters that may be swept in one compiled program (all f32/i32 scalars).

    Build with `HParams.create` (which fixes dtypes, so that no value recompiles) and stack several with
    `stack_hparams` to vmap over them.

    Attributes:
        policy_lr: Adam step size of the policy network.
        value_lr: Adam step size of the value network.
        clip_eps: PPO ratio clip ε.
        value_clip_eps: clip range of the value update when ``PPOConfig.clip_value``.
        gamma: discount factor γ.
        gae_lambda: GAE λ.
        ent_coef: entropy bonus coefficient.
        vf_coef: value loss coefficient (the networks are separate and Adam is scale-free, so it only
            matters through gradient clipping; kept for parity with the usual PPO loss).
        max_grad_norm: global-norm gradient clip, applied per network (``inf`` disables it).
        init_log_std: initial log standard deviation of the Gaussian policy.
        demo_updates: N, the number of first updates whose slot holds demonstrations (0: mode M1).
        demo_fraction: fraction of the demo slot filled with demo rows while active (1: the whole slot).
        demo_index: which demonstration of the `DemoSet` feeds the slot.
        dapg_lambda0, dapg_lambda1: ``dapg``: the demo log-likelihood term's weight is
            ``λ0 · λ1^k`` at update k (defaults 0.01 and 0.95: ``lam_0``/``lam_1`` of the hand_dapg
            configs of mjrl's DAPG).
        sil_coef: ``sil``: weight of the self-imitation loss.
        sil_value_coef: ``sil``: β, weight of its value term ``(β/2) E[((G - V)+)^2]`` (0.01 as in
            junhyukoh/self-imitation-learning).
        reset_fraction: ``reset``: p_0, the fraction of auto-resets that start at the curriculum's
            frontier while it moves back; it falls to 0 over the forward phase, and is 0 once
            ``k >= N``.
        reset_threshold: ``reset``: success rate from the frontier at which it moves
            ``reset_step`` demo steps backwards (or, at the demo's first state, the forward phase
            begins).
        reset_min_episodes: ``reset``: demo-started episodes that must have ended at a frontier
            before its success rate counts.
        reset_step: ``reset``: demo steps the frontier moves back each time.
        reset_window: ``reset``: each demo-started env begins at its own demo step, uniform in
            ``[start, start + reset_window]`` (clipped to the demo), so a rollout's demo starts
            spread over the part of the demo already learned; 0: all begin at the start.
        reset_horizon: ``reset``: a demo-started episode is truncated after this many steps more
            than the demo took from its start state (0: the env's own ``max_steps``).
        reset_forward: ``reset``: updates over which the forward phase widens the starts to the
            task's own.
        warmstart_lr: Adam step size of the behaviour-cloning and critic warm starts.
        demo_recompute: the ``switch`` slot strategy: 1 fills the slot as ``recompute``, 0 as
            ``paper`` (other strategies ignore it).
    """

    policy_lr: jax.Array
    value_lr: jax.Array
    clip_eps: jax.Array
    value_clip_eps: jax.Array
    gamma: jax.Array
    gae_lambda: jax.Array
    ent_coef: jax.Array
    vf_coef: jax.Array
    max_grad_norm: jax.Array
    init_log_std: jax.Array
    demo_updates: jax.Array
    demo_fraction: jax.Array
    demo_index: jax.Array
    dapg_lambda0: jax.Array
    dapg_lambda1: jax.Array
    sil_coef: jax.Array
    sil_value_coef: jax.Array
    reset_fraction: jax.Array
    reset_threshold: jax.Array
    reset_step: jax.Array
    reset_window: jax.Array
    reset_min_episodes: jax.Array
    reset_horizon: jax.Array
    reset_forward: jax.Array
    warmstart_lr: jax.Array
    demo_recompute: jax.Array

    @classmethod
    def create(
        cls,
        *,
        policy_lr: float = 3e-4,
        value_lr: float = 1e-3,
        clip_eps: float = 0.2,
        value_clip_eps: float = 0.2,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        init_log_std: float = -0.5,
        demo_updates: int = 0,
        demo_fraction: float = 1.0,
        demo_index: int = 0,
        dapg_lambda0: float = 0.01,
        dapg_lambda1: float = 0.95,
        sil_coef: float = 1.0,
        sil_value_coef: float = 0.01,
        reset_fraction: float = 0.5,
        reset_threshold: float = 0.5,
        reset_step: int = 10,
        reset_window: int = 0,
        reset_min_episodes: int = 1,
        reset_horizon: int = 0,
        reset_forward: int = 20,
        warmstart_lr: float = 1e-3,
        demo_recompute: int = 0,
    ) -> HParams:
        """Builds `HParams` with fixed dtypes (f32, and i32 for the counts and the index).

        Raises:
            ValueError: a value outside what `HPARAM_RULES` allows; the message names the field.
        """
        values = dict(locals())  # the keyword arguments, by name
        return cls(**{name: _hparam(name, values[name]) for name in _HPARAM_DTYPES})

    @classmethod
    def paper(cls, **overrides) -> HParams:
        """Spinning Up's PPO defaults, which the paper's pseudo-code follows, and N = 20 demo updates.

        The paper reports γ = 0.99 and "the first 20 epochs" with demonstrations; the rest is Spinning
        Up's: policy lr 3e-4, value lr 1e-3, clip 0.2, λ = 0.97, log std -0.5, no entropy bonus and no
        gradient clipping.
        """
        fields = dict(
            policy_lr=3e-4,
            value_lr=1e-3,
            clip_eps=0.2,
            gamma=0.99,
            gae_lambda=0.97,
            ent_coef=0.0,
            vf_coef=1.0,
            max_grad_norm=math.inf,
            init_log_std=-0.5,
            demo_updates=20,
        )
        fields.update(overrides)
        return cls.create(**fields)


def _replace_hparams(self: HParams, **changes) -> HParams:
    """``HParams`` with ``changes``: concrete values are checked and given the field's dtype, as
    `HParams.create` does; traced ones (inside ``jit`` or ``vmap``) pass unchanged."""
    for name in changes:
        if name not in _HPARAM_DTYPES:
            raise ValueError(f"HParams has no field {name!r}")
    return dataclasses.replace(self, **{k: _hparam(k, v) for k, v in changes.items()})


HParams.replace = _replace_hparams  # flax's own replace (set by the decorator) does no checks


def stack_hparams(hparams: list[HParams]) -> HParams:
    """Stacks several `HParams` along a new leading axis, to vmap over settings."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *hparams)


# What each numeric field may hold (`winjax.checks`); every numeric field has a rule.
PPO_RULES = {
    "num_envs": COUNT,
    "unroll_length": COUNT,
    "num_minibatches": COUNT,
    "num_epochs": COUNT,
    "num_updates": COUNT,
    "policy_hidden": Rule(integer=True, low=1, shape=(None,)),
    "value_hidden": Rule(integer=True, low=1, shape=(None,)),
    "target_kl": Rule(low=0.0, low_open=True, optional=True),
    "demo_slot": SIZE,
    "bc_steps": SIZE,
    "critic_steps": SIZE,
    "adam_eps": POSITIVE,
    "obs_clip": POSITIVE,
}

_I32_SIZE = Rule(integer=True, low=0, high=I32_MAX)
HPARAM_RULES = {
    "policy_lr": NONNEGATIVE,
    "value_lr": NONNEGATIVE,
    "clip_eps": POSITIVE,
    "value_clip_eps": POSITIVE,
    "gamma": FRACTION,
    "gae_lambda": FRACTION,
    "ent_coef": NONNEGATIVE,
    "vf_coef": NONNEGATIVE,
    "max_grad_norm": Rule(low=0.0, low_open=True, infinite=True, note="inf: no clipping"),
    "init_log_std": FINITE,
    "demo_updates": _I32_SIZE,
    "demo_fraction": FRACTION,
    "demo_index": _I32_SIZE,
    "dapg_lambda0": NONNEGATIVE,
    "dapg_lambda1": FRACTION,
    "sil_coef": NONNEGATIVE,
    "sil_value_coef": NONNEGATIVE,
    "reset_fraction": FRACTION,
    "reset_threshold": FRACTION,
    "reset_step": _I32_SIZE,
    "reset_window": _I32_SIZE,
    "reset_min_episodes": Rule(integer=True, low=1, high=I32_MAX),
    "reset_horizon": Rule(integer=True, low=0, high=I32_MAX, note="0: the env's own max_steps"),
    "reset_forward": Rule(integer=True, low=1, high=I32_MAX),
    "warmstart_lr": NONNEGATIVE,
    "demo_recompute": Rule(integer=True, low=0, high=1, note="1: as recompute, 0: as paper"),
}
_HPARAM_DTYPES = {name: jnp.int32 if rule.integer else jnp.float32 for name, rule in HPARAM_RULES.items()}


def _hparam(name: str, value) -> jax.Array:
    """``value`` as field ``name``'s array (f32 or i32), checked unless it is traced."""
    if isinstance(value, jax.core.Tracer):
        return value
    rule, where = HPARAM_RULES[name], f"HParams.{name}"
    if np.ndim(value) == 0 and not isinstance(value, (np.ndarray, jax.Array)):
        check(where, value, rule)  # Python and numpy scalars: types too (2.5 is no count)
    else:
        check_elements(where, value, rule)
    with np.errstate(over="ignore"):
        array = jnp.asarray(value, _HPARAM_DTYPES[name])
    if not (rule.integer or rule.infinite or np.all(np.isfinite(array))):  # finite before, so overflow
        raise ValueError(f"{where} must be {rule.allowed(())}, got {value!r}, which float32 holds as inf")
    return array


def check_hparams(hp: HParams) -> HParams:
    """Checks every concrete field of ``hp`` (scalar or stacked per seed) against `HPARAM_RULES`.

    Traced fields are skipped: call it where the values are known (`winjax.ppo.driver.train` does).
    """
    for name, rule in HPARAM_RULES.items():
        value = getattr(hp, name)
        if not isinstance(value, jax.core.Tracer):
            check_elements(f"HParams.{name}", value, rule)
    return hp
