"""Named training set-ups (``quick``, ``paper``, ``gpu``) and ``section.field=value`` overrides.

A `Preset` bundles the four frozen parts of a run: `EnvConfig`, `PPOConfig`, `HParams` and the driver's
`RunConfig`. Overrides such as ``ppo.num_envs=128 env.max_steps=500 hp.policy_lr=1e-4
env.scene.substeps=2 run.eval_every=5`` are parsed against the fields' declared types and applied
with ``dataclasses.replace``, so each config's own checks run on the result.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Sequence

import jax.numpy as jnp

from winjax.env.config import EnvConfig
from winjax.ppo.config import PPOConfig
from winjax.ppo.hparams import HParams, hparam_rules
from winjax.ppo.run_config import RUN_RULES, RunConfig

__all__ = ["RUN_RULES", "Preset", "RunConfig", "apply_overrides", "describe", "preset"]


@dataclasses.dataclass(frozen=True)
class Preset:
    """A complete, frozen training set-up."""

    name: str
    description: str
    env: EnvConfig
    ppo: PPOConfig
    hp: HParams
    run: RunConfig

    def m1(self) -> Preset:
        """The same set-up without demonstrations (the paper's M1): no demo slot, no demo updates.

        Its own program (the batch has no demo rows); to compare M1 and M2 inside one program instead,
        keep the slot and stack ``hp.replace(demo_updates=0)`` beside the M2 hyperparameters.
        """
        return dataclasses.replace(
            self,
            ppo=dataclasses.replace(self.ppo, demo_slot=0),
            hp=self.hp.replace(demo_updates=jnp.zeros((), jnp.int32)),
        )


def _quick() -> Preset:
    # Sized for a 2-core laptop: C MuJoCo, 64 envs, short episodes, and the env's potential-based
    # shaping, so that picking the window up (which ends no episode) is found within minutes.
    env = EnvConfig.shaped(backend="c", observation="rich", max_steps=200)
    ppo = PPOConfig(
        num_envs=64,
        unroll_length=32,
        num_minibatches=4,
        num_epochs=4,
        num_updates=250,
        policy_hidden=(64, 64),
        value_hidden=(64, 64),
        demo_slot=256,
    )
    hp = HParams.create(
        policy_lr=1e-3, value_lr=1e-3, gamma=0.98, gae_lambda=0.95, init_log_std=-0.5, demo_updates=20
    )
    # The time budget keeps the whole command (with about a minute of start-up and compiles) under 10.
    run = RunConfig(eval_every=10, eval_episodes=16, budget_minutes=7.5)
    return Preset("quick", "a 2-core CPU in under 10 minutes: the pickup rate rises", env, ppo, hp, run)


def _paper() -> Preset:
    env = EnvConfig.paper(backend="auto")
    ppo = PPOConfig.paper(num_updates=1000)
    run = RunConfig(eval_every=1, eval_episodes=8)
    return Preset(
        "paper", "the paper's batch shape: one env, 4000 steps per update", env, ppo, HParams.paper(), run
    )


def _gpu() -> Preset:
    env = EnvConfig.shaped(backend="mjx", max_steps=1000)
    ppo = PPOConfig(
        num_envs=4096,
        unroll_length=20,
        num_minibatches=32,
        num_epochs=4,
        num_updates=2000,
        policy_hidden=(256, 256),
        value_hidden=(256, 256),
        activation="swish",
        demo_slot=4096,
    )
    hp = HParams.create(policy_lr=3e-4, value_lr=3e-4, gamma=0.99, gae_lambda=0.95, demo_updates=20)
    run = RunConfig(eval_every=20, eval_episodes=256)
    return Preset("gpu", "thousands of MJX envs on one GPU", env, ppo, hp, run)


PRESETS = {"quick": _quick, "paper": _paper, "gpu": _gpu}


def preset(name: str) -> Preset:
    """The named preset (built on call: no defaults are evaluated at import)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}: choose one of {', '.join(PRESETS)}")
    return PRESETS[name]()


# ---------------------------------------------------------------------------------------------------
# Overrides.

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


def _parse(text: str, tp, where: str):
    """``text`` as a value of type ``tp`` (bool, int, float, str, Literal, X | None, tuple[...])."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if text.lower() in ("none", "null") and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        return _parse(text, rest[0], where) if len(rest) == 1 else text
    if origin is typing.Literal:
        if text not in args:
            raise ValueError(f"{where}: expected one of {', '.join(map(str, args))}, got {text!r}")
        return text
    if origin is tuple:
        parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_parse(p.strip(), args[0], where) for p in parts)
        if any(typing.get_origin(a) is not None for a in args):
            raise ValueError(f"{where}: nested tuples cannot be set from the command line")
        if len(parts) != len(args):
            raise ValueError(f"{where}: expected {len(args)} comma-separated numbers, got {text!r}")
        return tuple(_parse(p.strip(), a, where) for p, a in zip(parts, args, strict=True))
    if tp is bool:
        if text.lower() in _TRUE:
            return True
        if text.lower() in _FALSE:
            return False
        raise ValueError(f"{where}: expected true or false, got {text!r}")
    if tp is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"{where}: expected an integer, got {text!r}") from None
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{where}: expected a number, got {text!r}") from None
    if tp is str:
        return text
    raise ValueError(f"{where}: fields of type {tp} cannot be set from the command line")


def _unknown(name: str, choices: Sequence[str], where: str) -> ValueError:
    close = difflib.get_close_matches(name, choices, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ValueError(f"unknown setting {where}{hint}")


def _build_dataclass(obj, settings: dict, prefix: str):
    """``obj`` with ``settings`` ({field: text or nested dict}) replaced all at once.

    All of a config's fields are replaced in one ``dataclasses.replace``, so its checks see the final
    combination whatever the order of the overrides (``ppo.num_envs=4 ppo.demo_slot=0``).
    """
    hints = typing.get_type_hints(type(obj))
    names = [f.name for f in dataclasses.fields(obj)]
    changes = {}
    for name, value in settings.items():
        where = f"{prefix}.{name}"
        if name not in names:
            raise _unknown(name, names, where)
        current = getattr(obj, name)
        if isinstance(value, dict):
            if not dataclasses.is_dataclass(current):
                raise _unknown(f"{name}.{next(iter(value))}", names, f"{where}.{next(iter(value))}")
            changes[name] = _build_dataclass(current, value, where)
        elif dataclasses.is_dataclass(current):
            raise ValueError(f"{where} is a group of settings: set one of its fields, e.g. {where}.<field>")
        else:
            changes[name] = _parse(value, hints[name], where)
    return dataclasses.replace(obj, **changes)


def _build_hparams(hp: HParams, settings: dict) -> HParams:
    names = list(hparam_rules())
    changes = {}
    for name, text in settings.items():
        where = f"hp.{name}"
        if name not in names or isinstance(text, dict):
            raise _unknown(name, names, where)
        dtype = getattr(hp, name).dtype
        changes[name] = _parse(text, int if jnp.issubdtype(dtype, jnp.integer) else float, where)
    return hp.replace(**changes)  # which checks the values (`winjax.ppo.hparams.hparam_rules`)


SECTIONS = ("env", "ppo", "hp", "run")


def apply_overrides(p: Preset, overrides: Sequence[str]) -> Preset:
    """Applies ``section.field[.field]=value`` overrides (sections: env, ppo, hp, run); later ones win.

    Raises:
        ValueError: a malformed override, an unknown setting, a value of the wrong type, or a value the
            config's own checks reject; the message names the setting.
    """
    tree: dict[str, dict] = {}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not of the form section.field=value")
        key, text = item.split("=", 1)
        path = key.strip().split(".")
        if path[0] not in SECTIONS or len(path) < 2 or not all(path):
            raise ValueError(
                f"override {item!r}: the setting must start with one of {', '.join(s + '.' for s in SECTIONS)}"
            )
        node = tree
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"override {item!r}: {part} is set both as a value and as a group")
            node = child
        if isinstance(node.get(path[-1]), dict):
            raise ValueError(f"{key.strip()} is a group of settings: set one of its fields")
        node[path[-1]] = text.strip()
    changes = {}
    try:
        for section, settings in tree.items():
            if section == "hp":
                changes["hp"] = _build_hparams(p.hp, settings)
            else:
                changes[section] = _build_dataclass(getattr(p, section), settings, section)
    except TypeError as e:  # a config's checks comparing a value of the wrong kind
        raise ValueError(f"--set: {e}") from None
    return dataclasses.replace(p, **changes)


def describe(p: Preset) -> str:
    """A short human-readable summary of the settings that shape a run."""
    c, e = p.ppo, p.env
    return (
        f"preset {p.name}: {c.num_envs} envs x {c.unroll_length} steps per update "
        f"({c.batch_size} rows, {c.num_minibatches} minibatches x {c.num_epochs} epochs), "
        f"backend {e.backend}, obs {e.observation}, max_steps {e.max_steps}, "
        f"policy {c.policy_hidden} {c.activation}"
    )
