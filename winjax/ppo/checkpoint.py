"""Orbax checkpoints of a whole run: the carry, the configs, the hyperparameters and the metrics history.

A checkpoint directory holds one numbered step per save (the number is the updates done), each with
three items:

* ``learner``: the leaves of `LearnerState` (params, optimizer states, normaliser, update counter), so
  a policy loads without building the environment (`load_policy`);
* ``rest``: the leaves of the env states (C MuJoCo arrays or ``mjx.Data``), episode trackers, the run's
  PRNG keys and the fixed eval keys;
* ``meta``: JSON: configs, hyperparameters, driver counters and the metrics history.

In a multi-process run (``jax.distributed.initialize``) every process calls `save` and `restore`
with the same arguments: each writes and reads its own shards of the global arrays and process 0 the
metadata (orbax's multi-process handling), so the directory must be on a file system all of them see.

Leaves are saved as a flat dict keyed by their tree paths (``jax.tree_util.keystr``, e.g.
``".params['policy']['Dense_0']['kernel']"``; typed PRNG keys as their ``key_data``), and restored into
the tree structure of a freshly built carry, so any pytree env state works and a structure mismatch
names the arrays that differ. Checkpoints of format 1 keyed them by position (``"00000"``...) and
recorded the env as ``{"kind": ...}``; they still load and resume. Saves are synchronous: the driver donates the
carry to the next chunk, so nothing may still read it in the background. Orbax writes each step into a
temporary directory and renames it when complete, so a save killed midway leaves the previous step the
latest readable one (and the leftover temporary directory is ignored and cleaned up on the next start).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import typing
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from winjax.env import registry
from winjax.ppo.config import PPOConfig
from winjax.ppo.hparams import HParams, hparam_rules
from winjax.ppo.train import PPO, Carry, LearnerState, make_ppo
from winjax.types import EnvState

# 2: leaves keyed by tree path, the env by registry name; 1: leaves by position, the env by "kind".
FORMAT_VERSION = 2
READABLE_FORMATS = (1, 2)
CHECKPOINT_SUBDIR = "checkpoints"
_ITEMS = ("learner", "rest", "meta")
# (tree path now, tree path in checkpoints written before it moved)
_MOVED = (("['strategy_state']['reset']", "['demo_reset']"),)
# Leaves added since earlier checkpoints were written, which restore as zeros when absent: the reset
# curriculum's held flags and its slots of the agent's own pickups (an empty buffer).
_ADDED = ("['strategy_state']['reset'].held", "['strategy_state']['reset'].own")


# ---------------------------------------------------------------------------------------------------
# Configs to and from JSON (exact: float32 values survive a round trip through Python floats).


def _tuplify(x):
    return tuple(_tuplify(v) for v in x) if isinstance(x, list) else x


def config_from_json(cls, d: dict):
    """The frozen dataclass ``cls`` from its ``dataclasses.asdict`` JSON: nested dataclasses rebuilt,
    lists as tuples, fields added since the JSON was written at their defaults."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(
            f"{cls.__name__} has no field(s) {unknown}: the record was written by another version"
        )
    fields = {}
    for name, value in d.items():
        tp = hints[name]
        fields[name] = config_from_json(tp, value) if dataclasses.is_dataclass(tp) else _tuplify(value)
    return cls(**fields)


def ppo_config_to_json(config: PPOConfig) -> dict:
    return dataclasses.asdict(config)


def ppo_config_from_json(d: dict) -> PPOConfig:
    return config_from_json(PPOConfig, d)


def hparams_to_json(hp: HParams) -> dict:
    """``{flat field name: value or [value per seed]}``."""
    return {name: np.asarray(getattr(hp, name)).tolist() for name in hparam_rules()}


def hparams_from_json(d: dict) -> HParams:
    template = HParams.create()
    rules = hparam_rules()
    unknown = sorted(set(d) - set(rules))
    if unknown:
        raise ValueError(
            f"HParams has no field(s) {unknown}: the record was written by another version, or with a "
            "strategy that is not registered (winjax.ppo.strategies.STRATEGIES)"
        )
    shape = np.shape(d["policy_lr"])
    fields = {}
    for name in rules:
        default = getattr(template, name)
        # A field added after the checkpoint was written takes its default (per seed).
        value = d[name] if name in d else np.broadcast_to(np.asarray(default), shape)
        fields[name] = jnp.asarray(value, default.dtype)
    return template.replace(**fields)


def env_to_json(env) -> dict:
    """How to rebuild ``env``: its registry name and config (`winjax.env.registry`), or, for an env
    the registry does not know, ``name`` None and its type."""
    name = registry.env_name(env)
    if name is not None:
        return {"name": name, "config": dataclasses.asdict(env.config)}
    return {"name": None, "type": f"{type(env).__module__}.{type(env).__qualname__}"}


def env_from_json(d: dict):
    """Rebuilds the env of `env_to_json`'s record (an unregistered env must be passed in by the caller)."""
    d = _upgrade_env_record(d)
    if d.get("name") not in registry.ENVS:
        raise ValueError(
            f"this checkpoint's env ({d.get('type') or d.get('name')}) cannot be rebuilt from the "
            "checkpoint: pass env="
        )
    spec = registry.ENVS[d["name"]]
    return spec.make(config_from_json(spec.config_type, d["config"]))


def _json(d: dict) -> dict:
    return json.loads(json.dumps(d))


def _upgrade_env_record(d: dict) -> dict:
    """A format-1 env record (``{"kind": "window" | "custom", ...}``) in format 2's form."""
    if "kind" not in d:
        return d
    d = dict(d)
    kind = d.pop("kind")
    return {"name": kind if kind != "custom" else None, **d}


# ---------------------------------------------------------------------------------------------------
# Leaves.


def _is_key(x) -> bool:
    return jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _stored(x) -> bool:
    # Zero-size leaves (MJX Warp's unused fields) are left out: orbax refuses them, and their shape
    # alone restores them (`_unflat`).
    return _is_key(x) or math.prod(x.shape) > 0


def _named_leaves(tree, fmt: int = FORMAT_VERSION) -> list[tuple[str, Any]]:
    """``(name, leaf)`` of every leaf: its tree path (format 2) or its position (format 1)."""
    pairs = jax.tree_util.tree_flatten_with_path(tree)[0]
    if fmt == 1:
        return [(f"{i:05d}", x) for i, (_, x) in enumerate(pairs)]
    return [(jax.tree_util.keystr(path), x) for path, x in pairs]


def _flat(tree, fmt: int = FORMAT_VERSION) -> dict[str, jax.Array]:
    return {
        name: (jax.random.key_data(x) if _is_key(x) else x)
        for name, x in _named_leaves(tree, fmt)
        if _stored(x)
    }


def _abstract_flat(
    abstract_tree, shardings=None, fmt: int = FORMAT_VERSION
) -> dict[str, jax.ShapeDtypeStruct]:
    named = _named_leaves(abstract_tree, fmt)
    shards = [None] * len(named) if shardings is None else jax.tree.leaves(shardings)
    out = {}
    for (name, x), s in zip(named, shards, strict=True):
        if not _stored(x):
            continue
        data = jax.eval_shape(jax.random.key_data, x) if _is_key(x) else x
        out[name] = jax.ShapeDtypeStruct(data.shape, data.dtype, sharding=s)
    return out


def _unflat(abstract_tree, flat: dict[str, Any], fmt: int = FORMAT_VERSION):
    named = _named_leaves(abstract_tree, fmt)
    stored = {name for name, x in named if _stored(x)}
    if set(flat) != stored:
        missing, unexpected = sorted(stored - set(flat)), sorted(set(flat) - stored)
        raise ValueError(
            f"checkpoint has {len(flat)} arrays where this run's state has {len(stored)} (missing "
            f"{missing[:3]}, unexpected {unexpected[:3]}): it was written by a different env or config"
        )
    out = []
    for name, x in named:
        if not _stored(x):
            out.append(jnp.zeros(x.shape, x.dtype))
            continue
        v = flat[name]
        out.append(jax.random.wrap_key_data(v) if _is_key(x) else v)
    return jax.tree.unflatten(jax.tree.structure(abstract_tree), out)


@dataclasses.dataclass(frozen=True)
class RunState:
    """What `CheckpointStore.restore` gives back: the carry, the eval keys and the metadata."""

    carry: Carry
    eval_keys: jax.Array
    meta: dict


class CheckpointStore:
    """A run's checkpoint directory (orbax `CheckpointManager`; keeps the latest ``max_to_keep`` steps)."""

    def __init__(self, directory: str, max_to_keep: int = 2, read_only: bool = False):
        self.directory = os.path.abspath(directory)
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep,
            create=not read_only,
            read_only=read_only,
            enable_async_checkpointing=False,
            cleanup_tmp_directories=not read_only,
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options, item_names=_ITEMS)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return list(self._manager.all_steps())

    def save(self, step: int, carry: Carry, eval_keys: jax.Array, meta: dict) -> None:
        """Writes step ``step`` atomically and waits until it is on disk."""
        rest = {"env_state": carry.env_state, "tracker": carry.tracker, "key": carry.key, "eval": eval_keys}
        if carry.strategy_state is not None:
            rest["strategy_state"] = carry.strategy_state
        learner, rest = _flat(carry.learner, FORMAT_VERSION), _flat(rest, FORMAT_VERSION)
        meta = dict(meta, format=FORMAT_VERSION, leaves={"learner": len(learner), "rest": len(rest)})
        self._manager.save(
            step,
            args=ocp.args.Composite(
                learner=ocp.args.StandardSave(learner),
                rest=ocp.args.StandardSave(rest),
                meta=ocp.args.JsonSave(meta),
            ),
            force=True,
        )
        self._manager.wait_until_finished()

    def restore_meta(self, step: int | None = None) -> dict:
        """The step's metadata (a format-1 env record in format 2's form, so an old run resumes)."""
        step = self._step(step)
        meta = self._manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
        if meta.get("format") not in READABLE_FORMATS:
            raise ValueError(
                f"{self.directory} step {step}: checkpoint format {meta.get('format')} is not one this "
                f"winjax reads ({', '.join(map(str, READABLE_FORMATS))})"
            )
        if isinstance(meta.get("env"), dict):
            meta["env"] = _upgrade_env_record(meta["env"])
        # Fields added since the checkpoint was written take their defaults, which compute what the
        # saved run did, so the record compares equal to a resumed run's.
        if isinstance(meta.get("ppo"), dict):
            meta["ppo"] = _json(ppo_config_to_json(ppo_config_from_json(meta["ppo"])))
        if isinstance(meta.get("hparams"), dict):
            meta["hparams"] = _json(hparams_to_json(hparams_from_json(meta["hparams"])))
        return meta

    def restore(
        self,
        abstract_carry: Carry,
        abstract_eval_keys: jax.ShapeDtypeStruct,
        shardings: Carry | None = None,
        step: int | None = None,
    ) -> RunState:
        """Restores the carry into ``abstract_carry``'s structure (placed with ``shardings``)."""
        step = self._step(step)
        rest_abstract = {
            "env_state": abstract_carry.env_state,
            "tracker": abstract_carry.tracker,
            "key": abstract_carry.key,
            "eval": abstract_eval_keys,
        }
        if abstract_carry.strategy_state is not None:
            rest_abstract["strategy_state"] = abstract_carry.strategy_state
        rest_shardings = None
        if shardings is not None:
            # Replicated over the carry's mesh (the key's own sharding may split seeds).
            rep = jax.sharding.NamedSharding(shardings.key.mesh, jax.sharding.PartitionSpec())
            rest_shardings = {
                "env_state": shardings.env_state,
                "tracker": shardings.tracker,
                "key": rep,
                "eval": rep,
            }
            if abstract_carry.strategy_state is not None:
                rest_shardings["strategy_state"] = shardings.strategy_state
        got, meta = self._restore_items(
            step,
            learner=(abstract_carry.learner, None if shardings is None else shardings.learner),
            rest=(rest_abstract, rest_shardings),
        )
        learner = _unflat(abstract_carry.learner, got.learner, meta["format"])
        rest = _unflat(rest_abstract, got.rest, meta["format"])
        carry = Carry(
            learner=learner,
            env_state=rest["env_state"],
            tracker=rest["tracker"],
            key=rest["key"],
            strategy_state=rest.get("strategy_state"),
        )
        return RunState(carry=carry, eval_keys=rest["eval"], meta=meta)

    def restore_learner(self, abstract_learner: LearnerState, step: int | None = None):
        step = self._step(step)
        got, meta = self._restore_items(step, learner=(abstract_learner, None))
        return _unflat(abstract_learner, got.learner, meta["format"]), meta

    def _restore_items(self, step: int, **trees):
        """Orbax's restore of the items ``trees`` names (``(abstract tree, shardings)`` each), and the
        step's metadata (`restore_meta`)."""
        meta = self.restore_meta(step)
        fmt = meta["format"]
        targets = {name: _abstract_flat(tree, sh, fmt) for name, (tree, sh) in trees.items()}
        counts = meta.get("leaves", {})
        renamed = {name: self._renamed_leaves(step, name, target) for name, target in targets.items()}
        absent = {name: {} for name in targets}
        for name, target in targets.items():
            if counts.get(name) != len(target) and any(k.startswith(_ADDED) for k in target):
                stored = self._stored_names(step, name)
                absent[name] = {
                    k: v
                    for k, v in target.items()
                    if k.startswith(_ADDED) and k not in stored and k not in renamed[name]
                }
                targets[name] = {k: v for k, v in target.items() if k not in absent[name]}
            if counts.get(name) != len(targets[name]):
                raise ValueError(
                    f"{self.directory} step {step}: item {name!r} has {counts.get(name)} arrays, this "
                    f"run's state has {len(target)}: the checkpoint was written by a different env or config"
                )
        args = {
            name: ocp.args.StandardRestore({renamed[name].get(k, k): v for k, v in target.items()})
            for name, target in targets.items()
        }
        got = self._manager.restore(step, args=ocp.args.Composite(**args))
        items = {}
        for name in targets:
            back = {old: new for new, old in renamed[name].items()}
            items[name] = {back.get(k, k): v for k, v in got[name].items()}
            items[name] |= {k: jnp.zeros(v.shape, v.dtype) for k, v in absent[name].items()}
        return ocp.args.Composite(**items), meta

    def _stored_names(self, step: int, item: str) -> set[str]:
        path = os.path.join(self.directory, str(step), item)
        return set(ocp.StandardCheckpointer().metadata(path).item_metadata.keys())

    def _renamed_leaves(self, step: int, item: str, target: dict) -> dict[str, str]:
        """``{name in this version: name in the checkpoint}`` for leaves whose path has changed since
        the checkpoint was written (the reset curriculum's state moved from ``demo_reset`` to
        ``strategy_state['reset']``)."""
        moves = {
            name: name.replace(new, old, 1) for name in target for new, old in _MOVED if name.startswith(new)
        }
        if not moves:
            return {}
        stored = self._stored_names(step, item)
        return {name: old for name, old in moves.items() if name not in stored and old in stored}

    def _step(self, step: int | None) -> int:
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        return step

    def close(self) -> None:
        self._manager.close()

    def __enter__(self) -> CheckpointStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def resolve_checkpoint_dir(path: str) -> str:
    """Accepts a run's ``--out`` directory or its ``checkpoints`` subdirectory."""
    path = os.path.abspath(os.path.expanduser(str(path)))
    if not os.path.isdir(path):
        raise FileNotFoundError(f"no such checkpoint directory: {path}")
    sub = os.path.join(path, CHECKPOINT_SUBDIR)
    return sub if os.path.isdir(sub) else path


# ---------------------------------------------------------------------------------------------------
# Loading for evaluation.


@dataclasses.dataclass(frozen=True)
class _ShapeEnv:
    """Stands in for an env where only the observation and action sizes matter (building a learner)."""

    observation_size: int
    action_size: int

    def reset(self, key: jax.Array) -> EnvState:
        obs = jnp.zeros((self.observation_size,), jnp.float32)
        false = jnp.zeros((), bool)
        zero = jnp.zeros((), jnp.int32)
        return EnvState(None, obs, jnp.zeros(()), false, false, obs, zero, None, key, zero)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:  # pragma: no cover
        return state


def abstract_learner(config: PPOConfig, hp: HParams, obs_size: int, act_size: int) -> LearnerState:
    """The shapes of a `LearnerState` (with hp's leading seed axis, if any), without an environment."""
    ppo = make_ppo(_ShapeEnv(obs_size, act_size), config)
    seeds = np.shape(hp.policy_lr)
    init = lambda k, h: ppo.init(k, h).learner  # noqa: E731
    if seeds:
        return jax.eval_shape(jax.vmap(init), jax.random.split(jax.random.key(0), seeds[0]), hp)
    return jax.eval_shape(init, jax.random.key(0), hp)


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """A saved run, loaded for evaluation: `load_checkpoint`'s result.

    Attributes:
        path: the checkpoint directory.
        step: updates done at this checkpoint.
        config: the run's `PPOConfig`.
        hparams: its `HParams` (a leading seed axis of size ``seeds``).
        learner: `LearnerState` with a leading seed axis ``[S, ...]``.
        meta: the JSON metadata (env record, driver state, metrics history under ``history``).
    """

    path: str
    step: int
    config: PPOConfig
    hparams: HParams
    learner: LearnerState
    meta: dict

    @property
    def seeds(self) -> int:
        return int(self.meta["seeds"])

    @property
    def history(self) -> dict:
        return self.meta["history"]

    @property
    def eval_keys(self) -> jax.Array | None:
        """key[E]: the run's eval start states' keys (None for checkpoints written before they were
        recorded)."""
        data = self.meta.get("eval_keys")
        return None if data is None else jax.random.wrap_key_data(jnp.asarray(data, jnp.uint32))

    def seed_learner(self, seed: int = 0) -> LearnerState:
        if not 0 <= seed < self.seeds:
            raise ValueError(f"seed {seed} out of range: the checkpoint has {self.seeds} seed(s)")
        return jax.tree.map(lambda x: x[seed], self.learner)

    def make_env(self):
        """Rebuilds the run's environment from its registry name and config (`winjax.env.registry`)."""
        return env_from_json(self.meta["env"])

    def ppo(self, env=None) -> PPO:
        return make_ppo(self.make_env() if env is None else env, self.config)

    def policy(self, seed: int = 0) -> Callable[..., jax.Array]:
        """``policy(obs[..., obs], key=None) -> action[..., act]`` in [-1, 1]; deterministic without a key."""
        sizes = self.meta["sizes"]
        ppo = make_ppo(_ShapeEnv(sizes["obs"], sizes["act"]), self.config)
        learner = self.seed_learner(seed)

        @jax.jit
        def act(obs, key=None):
            return ppo.act(learner, jnp.asarray(obs, jnp.float32), key)

        return act


def load_checkpoint(path: str, step: int | None = None) -> Checkpoint:
    """Loads a run's checkpoint for evaluation in one call (no env is built until asked).

    Args:
        path: the run's ``out`` directory or its ``checkpoints`` subdirectory.
        step: which step (default: the latest).
    """
    directory = resolve_checkpoint_dir(path)
    with CheckpointStore(directory, read_only=True) as store:
        meta = store.restore_meta(step)
        config = ppo_config_from_json(meta["ppo"])
        hp = hparams_from_json(meta["hparams"])
        abstract = abstract_learner(config, hp, meta["sizes"]["obs"], meta["sizes"]["act"])
        learner, _ = store.restore_learner(abstract, step)
        step = store._step(step)
    return Checkpoint(path=directory, step=step, config=config, hparams=hp, learner=learner, meta=meta)


def load_policy(path: str, seed: int = 0, step: int | None = None) -> Callable[..., jax.Array]:
    """The deterministic policy of a checkpoint: ``policy(obs, key=None) -> action`` (see `Checkpoint.policy`)."""
    return load_checkpoint(path, step).policy(seed)


__all__ = [
    "CHECKPOINT_SUBDIR",
    "Checkpoint",
    "CheckpointStore",
    "RunState",
    "abstract_learner",
    "config_from_json",
    "env_from_json",
    "env_to_json",
    "hparams_from_json",
    "hparams_to_json",
    "load_checkpoint",
    "load_policy",
    "ppo_config_from_json",
    "ppo_config_to_json",
    "resolve_checkpoint_dir",
]
