"""The sweepable numbers of a PPO run (`HParams`): PPO's own, and one group per demonstration strategy.

Every field is a ``jax.Array`` scalar, so a stacked `HParams` (`stack_hparams`) can be vmapped together
with the PRNG key: ``jax.jit(jax.vmap(train))(keys, stacked_hparams)`` runs one program for many seeds
and settings. The static structure that recompiles is `winjax.ppo.config.PPOConfig`.

A strategy's numbers are declared in the strategy's own module, as a `flax.struct.dataclass` of
`winjax.checks.hparam` fields named by its ``hparams`` attribute (`winjax.ppo.strategies.reset.ResetHParams`
is ``hp.reset``). The groups are read from `winjax.ppo.strategies.STRATEGIES` when an `HParams` is
built, so registering a strategy is all it takes for its numbers to be settings, flags and sweep axes.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from winjax.checks import (
    FINITE,
    FRACTION,
    I32_SIZE,
    NONNEGATIVE,
    POSITIVE,
    Rule,
    check,
    check_elements,
    hparam,
)
from winjax.ppo.strategies import STRATEGIES


@struct.dataclass
class DemoHParams:
    """``hp.demo``: when and how much the demonstrations act (every strategy)."""

    updates: jax.Array = hparam(
        0, I32_SIZE, "N, the number of first updates whose slot holds demonstrations (0: mode M1)."
    )
    fraction: jax.Array = hparam(
        1.0, FRACTION, "fraction of the demo slot filled with demo rows while active (1: the whole slot)."
    )
    index: jax.Array = hparam(0, I32_SIZE, "which demonstration of the `DemoSet` feeds the slot.")
    recompute: jax.Array = hparam(
        0,
        Rule(integer=True, low=0, high=1, note="1: as recompute, 0: as paper"),
        "the ``switch`` slot strategy: 1 fills the slot as ``recompute``, 0 as ``paper`` (other "
        "strategies ignore it).",
    )


@struct.dataclass
class WarmstartHParams:
    """``hp.warmstart``: the behaviour-cloning and critic warm starts (``PPOConfig.bc_steps``)."""

    lr: jax.Array = hparam(
        1e-3, NONNEGATIVE, "Adam step size of the behaviour-cloning and critic warm starts."
    )


@struct.dataclass
class HParams:
    """Hyperparameters that may be swept in one compiled program (all f32/i32 scalars): PPO's own
    fields, ``hp.demo``, ``hp.warmstart``, and one group per registered strategy that declares one
    (``hp.dapg``, ``hp.sil``, ``hp.reset``), held in ``strategies``.

    Build with `HParams.create` (which fixes dtypes, so that no value recompiles) and stack several with
    `stack_hparams` to vmap over them. A group's field also goes by its flat name, group and field
    joined by ``_`` (``hp.reset.fraction`` is ``reset_fraction``, ``hp.demo.updates`` is
    ``demo_updates``): `create`, `replace` and attribute reads take it. `hparam_rules` lists the flat
    names with their rules, and each field's meaning is its ``doc`` (`hparam_docs`).
    """

    policy_lr: jax.Array = hparam(3e-4, NONNEGATIVE, "Adam step size of the policy network.")
    value_lr: jax.Array = hparam(1e-3, NONNEGATIVE, "Adam step size of the value network.")
    clip_eps: jax.Array = hparam(0.2, POSITIVE, "PPO ratio clip ε.")
    value_clip_eps: jax.Array = hparam(
        0.2, POSITIVE, "clip range of the value update when ``PPOConfig.clip_value``."
    )
    gamma: jax.Array = hparam(0.99, FRACTION, "discount factor γ.")
    gae_lambda: jax.Array = hparam(0.95, FRACTION, "GAE λ.")
    ent_coef: jax.Array = hparam(0.0, NONNEGATIVE, "entropy bonus coefficient.")
    vf_coef: jax.Array = hparam(
        0.5,
        NONNEGATIVE,
        "value loss coefficient (the networks are separate and Adam is scale-free, so it only matters "
        "through gradient clipping; kept for parity with the usual PPO loss).",
    )
    max_grad_norm: jax.Array = hparam(
        0.5,
        Rule(low=0.0, low_open=True, infinite=True, note="inf: no clipping"),
        "global-norm gradient clip, applied per network (``inf`` disables it).",
    )
    init_log_std: jax.Array = hparam(-0.5, FINITE, "initial log standard deviation of the Gaussian policy.")
    demo: DemoHParams
    warmstart: WarmstartHParams
    # Each registered strategy's group, by its name in `STRATEGIES` (``hp.reset`` reads ``strategies["reset"]``).
    strategies: dict[str, Any]

    @classmethod
    def create(cls, **values) -> HParams:
        """Builds `HParams` with fixed dtypes (f32, and i32 for the counts and the index) from flat
        names (``reset_fraction=0.9``); every field not given takes its default.

        Raises:
            ValueError: an unknown name, or a value outside what `hparam_rules` allows; the message
                names the field.
        """
        return _schema().default.replace(**values)

    def __getattr__(self, name: str):
        # Strategy groups (hp.reset) and flat names of group fields (hp.reset_fraction): what the
        # strategies, presets, sweeps and notebooks use.
        groups = self.__dict__.get("strategies")
        if groups is None:
            raise AttributeError(name)
        if name in groups:
            return groups[name]
        schema = _schema()
        where = schema.group_of.get(name)
        if where is not None:
            return getattr(getattr(self, where[0]), where[1])
        if name in schema.groups:
            raise AttributeError(
                f"HParams has no group {name!r}: it was built before strategy {name!r} was registered"
            )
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
    schema = _schema()
    own, groups, strategies = {}, {}, dict(self.strategies)
    for name, value in changes.items():
        if name in _OWN_GROUPS:
            own[name] = value
        elif name in schema.groups:
            strategies[name] = value
        elif name in schema.group_of:
            group, field = schema.group_of[name]
            groups.setdefault(group, {})[field] = _hparam(schema, name, value)
        elif name in schema.rules:
            own[name] = _hparam(schema, name, value)
        else:
            raise ValueError(f"HParams has no field {name!r}")
    for group, fields in groups.items():
        if group in _OWN_GROUPS:
            own[group] = dataclasses.replace(own.get(group, getattr(self, group)), **fields)
        else:
            base = strategies.get(group, schema.default.strategies[group])
            strategies[group] = dataclasses.replace(base, **fields)
    return dataclasses.replace(self, **own, strategies=strategies)


HParams.replace = _replace_hparams  # flax's own replace (set by the decorator) does no checks


def stack_hparams(hparams: list[HParams]) -> HParams:
    """Stacks several `HParams` along a new leading axis, to vmap over settings."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *hparams)


_OWN_GROUPS = {"demo": DemoHParams, "warmstart": WarmstartHParams}


@dataclasses.dataclass(frozen=True)
class _Schema:
    """Every group and field of `HParams` for the strategies registered now."""

    groups: dict[str, type]  # group name -> its dataclass: demo, the strategies' own, warmstart
    group_of: dict[str, tuple[str, str]]  # flat name -> (group, field)
    fields: dict[str, dataclasses.Field]  # flat name -> its field (rule, default, doc in its metadata)
    rules: dict[str, Rule]
    default: HParams


_SCHEMAS: dict[tuple, _Schema] = {}


def _schema() -> _Schema:
    registered = tuple((n, s.hparams) for n, s in STRATEGIES.items() if s.hparams is not None)
    schema = _SCHEMAS.get(registered)
    if schema is None:
        schema = _SCHEMAS[registered] = _build_schema(registered)
    return schema


def _build_schema(registered: tuple[tuple[str, type], ...]) -> _Schema:
    # Flat names in the order of the reference and the flags: PPO's own, demo, the strategies', warmstart.
    groups = {"demo": DemoHParams, **dict(registered), "warmstart": WarmstartHParams}
    fields = {f.name: f for f in dataclasses.fields(HParams) if f.name not in (*_OWN_GROUPS, "strategies")}
    group_of = {}
    for g, cls in groups.items():
        for f in dataclasses.fields(cls):
            group_of[f"{g}_{f.name}"] = (g, f.name)
            fields[f"{g}_{f.name}"] = f
    rules = {name: f.metadata["rule"] for name, f in fields.items()}
    schema = _Schema(groups, group_of, fields, rules, default=None)

    def group(g, cls):
        return cls(
            **{
                f.name: _hparam(schema, f"{g}_{f.name}", f.metadata["default"])
                for f in dataclasses.fields(cls)
            }
        )

    default = HParams(
        **{
            name: _hparam(schema, name, fields[name].metadata["default"])
            for name in rules
            if name not in group_of
        },
        **{g: group(g, cls) for g, cls in _OWN_GROUPS.items()},
        strategies={g: group(g, cls) for g, cls in registered},
    )
    return dataclasses.replace(schema, default=default)


def hparam_rules() -> dict[str, Rule]:
    """What each numeric field may hold (`winjax.checks`), by flat name; every field has a rule."""
    return dict(_schema().rules)


def hparam_path(name: str) -> tuple[str, ...]:
    """Where flat name ``name`` sits in `HParams`: ``("reset", "fraction")``, or ``("gamma",)``."""
    return _schema().group_of.get(name, (name,))


def hparam_defaults() -> dict[str, float]:
    """Each field's default, by flat name."""
    return {name: f.metadata["default"] for name, f in _schema().fields.items()}


def hparam_docs() -> dict[str, str]:
    """Each field's meaning, by flat name."""
    return {name: f.metadata["doc"] for name, f in _schema().fields.items()}


def _hparam(schema: _Schema, name: str, value) -> jax.Array:
    """``value`` as field ``name``'s array (f32 or i32), checked unless it is traced."""
    if isinstance(value, jax.core.Tracer):
        return value
    rule, where = schema.rules[name], f"HParams.{name}"
    if np.ndim(value) == 0 and not isinstance(value, (np.ndarray, jax.Array)):
        check(where, value, rule)  # Python and numpy scalars: types too (2.5 is no count)
    else:
        check_elements(where, value, rule)
    with np.errstate(over="ignore"):
        array = jnp.asarray(value, jnp.int32 if rule.integer else jnp.float32)
    if not (rule.integer or rule.infinite or np.all(np.isfinite(array))):  # finite before, so overflow
        raise ValueError(f"{where} must be {rule.allowed(())}, got {value!r}, which float32 holds as inf")
    return array


def check_hparams(hp: HParams) -> HParams:
    """Checks every concrete field of ``hp`` (scalar or stacked per seed) against `hparam_rules`.

    Traced fields are skipped: call it where the values are known (`winjax.ppo.driver.train` does).
    """
    for name, rule in _schema().rules.items():
        value = getattr(hp, name)
        if not isinstance(value, jax.core.Tracer):
            check_elements(f"HParams.{name}", value, rule)
    return hp
