"""The `Strategy` protocol: the hook points where a demonstration strategy enters a PPO update.

`winjax.ppo.train.PPO` calls every hook of every strategy of its composition, in the order of
`winjax.ppo.strategies.STRATEGIES`, and never tests a name. A strategy overrides the hooks it needs
and inherits the others, which do nothing. Every hook is traced inside the update; a
strategy acts only while ``update_idx < hp.demo.updates`` and every number of it is traced from
`HParams`, so that one program serves every N and N = 0 is M1 bit for bit.

Hooks, in the order an update calls them:

- ``init``: once, in `PPO.init`: may change the first env states; returns the strategy's part of the
  carry (None: it keeps none).
- ``restart``: before the rollout: the rollout's restart hook (`Restart`), or None.
- ``fill``: after GAE: the batch with the strategy's rows in it (slot strategies).
- ``diagnose``: after advantage normalisation, at the parameters that start the update: metrics.
- ``row_extra``: per-row data its loss needs, shuffled with the batch (None: none).
- ``loss``: every minibatch step: an added loss term on the run's demo rows, and its statistics.
- ``finish``: after the rollout and the epochs: its next carry part and its metrics.

``metrics`` names every metric the strategy records, with the value a run without it records: every
program records the same metric names, so that programs of different compositions compare leaf for
leaf. ``off`` is the `HParams` change that switches it off inside a program compiled for a union of
compositions (`winjax.ppo.strategies.hparams_for`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import jax
from flax import struct

from winjax.ppo.config import PPOConfig
from winjax.ppo.losses import Batch
from winjax.ppo.networks import Params
from winjax.ppo.normalize import ObsStats
from winjax.types import Env, EnvState

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams

Metrics = dict[str, jax.Array]


@struct.dataclass
class Restart:
    """A rollout restart hook: ``hook(carry, next_state[B]) -> (carry, next_state[B])``, its first carry,
    and the metrics known before the rollout."""

    hook: Callable = struct.field(pytree_node=False)
    carry: Any
    metrics: Metrics


class Strategy:
    """One demonstration strategy: the hooks of an update (see the module doc for when each runs).

    This class is the protocol and its neutral implementation at once: every hook here does nothing,
    and a strategy subclasses it and overrides the hooks it needs.

    Attributes:
        kind: ``"slot"`` (fills the batch's demo slot; at most one per composition), ``"start"``
            (starts episodes from demo states; at most one), ``"loss"`` (adds a loss term) or
            ``"added"`` (anything else).
        metrics: its metric names and their values in a run without it.
        hparams: its numbers, a `flax.struct.dataclass` of `winjax.checks.hparam` fields, which
            become the group ``hp.<its name in STRATEGIES>`` of `HParams` (None: it has none).
        off: `HParams` fields (flat names) and values that switch it off in a union program.
    """

    kind = "added"
    hparams: type | None = None
    metrics: Mapping[str, Any] = {}
    off: Mapping[str, float] = {}

    def validate(self, env: Env, config: PPOConfig, demos) -> None:
        """Refuses, with a clear error, a run it cannot serve (called by `make_ppo` with demos)."""
        del env, config, demos

    def init(self, ppo, env_state: EnvState, hp: HParams, key: jax.Array) -> tuple[EnvState, Any]:
        """The first env states and its part of the carry (None: it keeps none)."""
        del ppo, hp, key
        return env_state, None

    def restart(self, ppo, state, hp: HParams, update_idx: jax.Array, key: jax.Array) -> Restart | None:
        """The rollout's restart hook (``kind == "start"``), or None."""
        del ppo, state, hp, update_idx, key
        return None

    def fill(self, ppo, batch: Batch, rows, key, hp: HParams, update_idx, params: Params, obs_stats) -> Batch:
        """The batch with its rows in it (``rows``: the run's `DemoRows`)."""
        del ppo, rows, key, hp, update_idx, params, obs_stats
        return batch

    def diagnose(self, ppo, params: Params, obs_stats: ObsStats, batch: Batch, hp: HParams) -> Metrics:
        """Metrics of the normalised batch at the parameters that start the update."""
        del ppo, params, obs_stats, batch, hp
        return {}

    def row_extra(self, ppo, traj, batch: Batch) -> jax.Array | None:
        """Per-row data ``[R]`` its loss needs, shuffled with the batch (None: none)."""
        del ppo, traj, batch
        return None

    def loss(self, ppo, params, obs_stats, rows, hp, update_idx, minibatch, extra, log_prob):
        """``(term, metrics)``: a term added to the PPO loss of every minibatch step. ``log_prob`` is
        log π(a|s) of the demo rows under ``params`` (shared by the terms); ``extra`` the minibatch's
        part of `row_extra`. Only strategies that override it add a term."""
        raise NotImplementedError(f"{type(self).__name__} adds no loss term")

    def finish(self, ppo, state, restart_carry, hp: HParams, update_idx: jax.Array) -> tuple[Any, Metrics]:
        """Its next carry part and its metrics, after the epochs (``restart_carry``: its restart hook's
        final carry)."""
        del ppo, restart_carry, hp, update_idx
        return state, {}

    @property
    def has_loss(self) -> bool:
        return type(self).loss is not Strategy.loss
