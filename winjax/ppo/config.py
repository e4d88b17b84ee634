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
        demo_strategy: which demonstration strategies run: a name of `winjax.ppo.strategies.STRATEGIES`, several
            joined by ``+`` (``"recompute+dapg"``) or a tuple of names. At most one *slot* strategy
            (``paper``, ``recompute``, or ``switch``: either, per run: how demo rows in the batch get
            log p, advantages and targets; without one the slot keeps agent rows); any of the *added*
            ones (``dapg``, ``sil``: loss terms on the demo rows; ``reset``: episodes started from
            demo states). See `demo_strategies` and `winjax.ppo.strategies`.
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


_I32_SIZE = Rule(integer=True, low=0, high=I32_MAX)


def _hp(default: float, rule: Rule, doc: str) -> jax.Array:
    """A field of `HParams` or of one of its groups: its default, rule and meaning, declared once."""
    return dataclasses.field(metadata={"default": default, "rule": rule, "doc": doc})


@struct.dataclass
class DemoHParams:
    """``hp.demo``: when and how much the demonstrations act (every strategy)."""

    updates: jax.Array = _hp(
        0, _I32_SIZE, "N, the number of first updates whose slot holds demonstrations (0: mode M1)."
    )
    fraction: jax.Array = _hp(
        1.0, FRACTION, "fraction of the demo slot filled with demo rows while active (1: the whole slot)."
    )
    index: jax.Array = _hp(0, _I32_SIZE, "which demonstration of the `DemoSet` feeds the slot.")
    recompute: jax.Array = _hp(
        0,
        Rule(integer=True, low=0, high=1, note="1: as recompute, 0: as paper"),
        "the ``switch`` slot strategy: 1 fills the slot as ``recompute``, 0 as ``paper`` (other "
        "strategies ignore it).",
    )


@struct.dataclass
class DapgHParams:
    """``hp.dapg``: the ``dapg`` strategy's demo log-likelihood term."""

    lambda0: jax.Array = _hp(
        0.01,
        NONNEGATIVE,
        "``dapg``: the demo log-likelihood term's weight is ``λ0 · λ1^k`` at update k (defaults 0.01 and "
        "0.95: ``lam_0``/``lam_1`` of the hand_dapg configs of mjrl's DAPG).",
    )
    lambda1: jax.Array = _hp(0.95, FRACTION, "``dapg``: λ1, the per-update decay of that weight.")


@struct.dataclass
class SilHParams:
    """``hp.sil``: the ``sil`` strategy's self-imitation loss."""

    coef: jax.Array = _hp(1.0, NONNEGATIVE, "``sil``: weight of the self-imitation loss.")
    value_coef: jax.Array = _hp(
        0.01,
        NONNEGATIVE,
        "``sil``: β, weight of its value term ``(β/2) E[((G - V)+)^2]`` (0.01 as in "
        "junhyukoh/self-imitation-learning).",
    )


@struct.dataclass
class ResetHParams:
    """``hp.reset``: the ``reset`` strategy's reverse-then-forward curriculum."""

    fraction: jax.Array = _hp(
        0.5,
        FRACTION,
        "``reset``: p_0, the fraction of auto-resets that start at the curriculum's frontier while it "
        "moves back; it falls to 0 over the forward phase, and is 0 once ``k >= N``.",
    )
    threshold: jax.Array = _hp(
        0.5,
        FRACTION,
        "``reset``: success rate from the frontier at which it moves ``reset_step`` demo steps "
        "backwards (or, at the demo's first state, the forward phase begins).",
    )
    step: jax.Array = _hp(10, _I32_SIZE, "``reset``: demo steps the frontier moves back each time.")
    window: jax.Array = _hp(
        0,
        _I32_SIZE,
        "``reset``: each demo-started env begins at its own demo step, uniform in ``[start, start + "
        "reset_window]`` (clipped to the demo), so a rollout's demo starts spread over the part of the "
        "demo already learned; 0: all begin at the start.",
    )
    min_episodes: jax.Array = _hp(
        1,
        Rule(integer=True, low=1, high=I32_MAX),
        "``reset``: demo-started episodes that must have ended at a frontier before its success rate counts.",
    )
    horizon: jax.Array = _hp(
        0,
        Rule(integer=True, low=0, high=I32_MAX, note="0: the env's own max_steps"),
        "``reset``: a demo-started episode is truncated after this many steps more than the demo took "
        "from its start state (0: the env's own ``max_steps``).",
    )
    forward: jax.Array = _hp(
        20,
        Rule(integer=True, low=1, high=I32_MAX),
        "``reset``: updates over which the forward phase widens the starts to the task's own.",
    )


@struct.dataclass
class WarmstartHParams:
    """``hp.warmstart``: the behaviour-cloning and critic warm starts (``PPOConfig.bc_steps``)."""

    lr: jax.Array = _hp(1e-3, NONNEGATIVE, "Adam step size of the behaviour-cloning and critic warm starts.")


@struct.dataclass
class HParams:
    """Hyperparameters that may be swept in one compiled program (all f32/i32 scalars): PPO's own
    fields, and one group per strategy (``hp.demo``, ``hp.dapg``, ``hp.sil``, ``hp.reset``,
    ``hp.warmstart``).

    Build with `HParams.create` (which fixes dtypes, so that no value recompiles) and stack several with
    `stack_hparams` to vmap over them. A group's field also goes by its flat name, group and field
    joined by ``_`` (``hp.reset.fraction`` is ``reset_fraction``, ``hp.demo.updates`` is
    ``demo_updates``): `create`, `replace` and attribute reads take it. `HPARAM_RULES` lists the flat
    names with their rules, and each field's meaning is its ``doc`` (`hparam_docs`).
    """

    policy_lr: jax.Array = _hp(3e-4, NONNEGATIVE, "Adam step size of the policy network.")
    value_lr: jax.Array = _hp(1e-3, NONNEGATIVE, "Adam step size of the value network.")
    clip_eps: jax.Array = _hp(0.2, POSITIVE, "PPO ratio clip ε.")
    value_clip_eps: jax.Array = _hp(
        0.2, POSITIVE, "clip range of the value update when ``PPOConfig.clip_value``."
    )
    gamma: jax.Array = _hp(0.99, FRACTION, "discount factor γ.")
    gae_lambda: jax.Array = _hp(0.95, FRACTION, "GAE λ.")
    ent_coef: jax.Array = _hp(0.0, NONNEGATIVE, "entropy bonus coefficient.")
    vf_coef: jax.Array = _hp(
        0.5,
        NONNEGATIVE,
        "value loss coefficient (the networks are separate and Adam is scale-free, so it only matters "
        "through gradient clipping; kept for parity with the usual PPO loss).",
    )
    max_grad_norm: jax.Array = _hp(
        0.5,
        Rule(low=0.0, low_open=True, infinite=True, note="inf: no clipping"),
        "global-norm gradient clip, applied per network (``inf`` disables it).",
    )
    init_log_std: jax.Array = _hp(-0.5, FINITE, "initial log standard deviation of the Gaussian policy.")
    demo: DemoHParams
    dapg: DapgHParams
    sil: SilHParams
    reset: ResetHParams
    warmstart: WarmstartHParams

    @classmethod
    def create(cls, **values) -> HParams:
        """Builds `HParams` with fixed dtypes (f32, and i32 for the counts and the index) from flat
        names (``reset_fraction=0.9``); every field not given takes its default.

        Raises:
            ValueError: an unknown name, or a value outside what `HPARAM_RULES` allows; the message
                names the field.
        """
        return _DEFAULT.replace(**values)

    def __getattr__(self, name: str):
        # Flat names of group fields (hp.reset_fraction): what presets, sweeps and notebooks use.
        if name in _GROUP_OF:
            group, field = _GROUP_OF[name]
            return getattr(object.__getattribute__(self, group), field)
        raise AttributeError(f"HParams has no field {name!r}")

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
    """``HParams`` with ``changes`` (flat names, or whole groups): concrete values are checked and
    given the field's dtype, as `create` does; traced ones (inside ``jit`` or ``vmap``) pass
    unchanged."""
    own, groups = {}, {}
    for name, value in changes.items():
        if name in _GROUPS:
            own[name] = value
        elif name in _GROUP_OF:
            group, field = _GROUP_OF[name]
            groups.setdefault(group, {})[field] = _hparam(name, value)
        elif name in HPARAM_RULES:
            own[name] = _hparam(name, value)
        else:
            raise ValueError(f"HParams has no field {name!r}")
    for group, fields in groups.items():
        own[group] = dataclasses.replace(own.get(group, getattr(self, group)), **fields)
    return dataclasses.replace(self, **own)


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

_GROUPS = {
    "demo": DemoHParams,
    "dapg": DapgHParams,
    "sil": SilHParams,
    "reset": ResetHParams,
    "warmstart": WarmstartHParams,
}
_GROUP_OF = {f"{g}_{f.name}": (g, f.name) for g, t in _GROUPS.items() for f in dataclasses.fields(t)}
_FIELDS = {f.name: f for f in dataclasses.fields(HParams) if f.name not in _GROUPS}
_FIELDS.update(
    {flat: {f.name: f for f in dataclasses.fields(_GROUPS[g])}[name] for flat, (g, name) in _GROUP_OF.items()}
)

# What each numeric field may hold (`winjax.checks`), by flat name; every field has a rule.
HPARAM_RULES = {name: f.metadata["rule"] for name, f in _FIELDS.items()}
_HPARAM_DTYPES = {name: jnp.int32 if rule.integer else jnp.float32 for name, rule in HPARAM_RULES.items()}


def hparam_path(name: str) -> tuple[str, ...]:
    """Where flat name ``name`` sits in `HParams`: ``("reset", "fraction")``, or ``("gamma",)``."""
    return _GROUP_OF.get(name, (name,))


def hparam_defaults() -> dict[str, float]:
    """Each field's default, by flat name."""
    return {name: f.metadata["default"] for name, f in _FIELDS.items()}


def hparam_docs() -> dict[str, str]:
    """Each field's meaning, by flat name."""
    return {name: f.metadata["doc"] for name, f in _FIELDS.items()}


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


_DEFAULT = HParams(
    **{
        name: _hparam(name, _FIELDS[name].metadata["default"])
        for name in HPARAM_RULES
        if name not in _GROUP_OF
    },
    **{
        g: t(**{f.name: _hparam(f"{g}_{f.name}", f.metadata["default"]) for f in dataclasses.fields(t)})
        for g, t in _GROUPS.items()
    },
)
