"""Demonstration strategies as plug-ins of the PPO update (see `winjax.ppo.strategies.base`).

Strategies are chosen statically by name from `STRATEGIES` (``PPOConfig.demo_strategy``) and compose:
``"recompute+dapg+reset"`` or ``("recompute", "dapg", "reset")``, with at most one *slot* strategy
(``paper``, ``recompute``, ``switch``: `winjax.ppo.strategies.slot`) and at most one *start* strategy
(``reset``: `winjax.ppo.strategies.reset`); any of the *loss* ones (``dapg``, ``sil``) add a term.

Every strategy acts only while ``update_idx < hp.demo.updates`` (N) and every number of it is traced
from `HParams`: one compiled program serves every N, and with N = 0 a run is M1's bit for bit. Every
strategy can also be switched off by its weights, so one program compiled for the union of several
compositions (`union_strategy`) runs each of them (`hparams_for`).

A new strategy is one module with a subclass of `Strategy` and one line in `STRATEGIES`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from winjax.ppo.strategies.base import Restart, Strategy
from winjax.ppo.strategies.dapg import Dapg, dapg_term, dapg_weight
from winjax.ppo.strategies.reset import (
    OwnStarts,
    Reset,
    ResetState,
    ResetStats,
    advance_curriculum,
    demo_start_indices,
    demo_start_state,
    demo_starts,
    last_start,
    own_starts,
    reset_hook,
    reset_probability,
    reset_start_index,
    start_width,
    task_start_step,
)
from winjax.ppo.strategies.sil import Sil, episode_success, sil_terms
from winjax.ppo.strategies.slot import (
    DemoSlot,
    Paper,
    Recompute,
    Switch,
    fill_slot,
    masked_quantile,
    recompute_fields,
    sample_slot,
)

if TYPE_CHECKING:
    from winjax.ppo.hparams import HParams

# The order hooks run in (and loss terms add up in) within an update.
STRATEGIES: dict[str, Strategy] = {
    "paper": Paper(),
    "recompute": Recompute(),
    "switch": Switch(),
    "dapg": Dapg(),
    "sil": Sil(),
    "reset": Reset(),
}

_AT_MOST_ONE = {"slot": "paper or recompute", "start": "reset"}


def check_strategies(names: tuple[str, ...]) -> tuple[str, ...]:
    """Validates a composition of strategy names; returns it. At most one slot strategy, no repeats."""
    unknown = [n for n in names if n not in STRATEGIES]
    if unknown:
        raise ValueError(f"unknown demo strategy {unknown[0]!r}; choose from {sorted(STRATEGIES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"demo strategy named twice in {names}")
    for kind, example in _AT_MOST_ONE.items():
        same = [n for n in names if STRATEGIES[n].kind == kind]
        if len(same) > 1:
            raise ValueError(f"at most one {kind} strategy ({example}), got {same}")
    return names


def in_order(names: Sequence[str]) -> tuple[tuple[str, Strategy], ...]:
    """The strategies of a composition, in the order of `STRATEGIES`."""
    return tuple((n, s) for n, s in STRATEGIES.items() if n in names)


def _slots(names: Sequence[str]) -> list[str]:
    return [n for n in names if STRATEGIES[n].kind == "slot"]


def union_strategy(compositions: Sequence[tuple[str, ...]]) -> tuple[str, ...]:
    """One composition that can run every one of ``compositions``, each as its runs' `HParams`
    (`hparams_for`) switch off what that composition lacks: one compiled program for all of them.

    The added strategies are united; the slot is ``paper`` or ``recompute`` if that is the only one
    named, and ``switch`` if both are.
    """
    names: list[str] = []
    for comp in compositions:
        for n in check_strategies(tuple(comp)):
            if n not in names:
                names.append(n)
    slots = _slots(names)
    if len(slots) > 1:
        names = ["switch"] + [n for n in names if n not in slots]
    return check_strategies(tuple(names))


def hparams_for(hp: HParams, own: tuple[str, ...], union: tuple[str, ...]) -> HParams:
    """``hp`` for a run of composition ``own`` inside a program compiled for ``union``
    (`union_strategy`): every strategy of the union that ``own`` lacks is switched off by its weight
    (its ``off``: no demo rows in the slot, λ0 = 0, no self-imitation, no demo starts), and ``switch``
    picks ``own``'s slot. The run then computes what a program of ``own`` alone computes."""
    own, union = check_strategies(tuple(own)), check_strategies(tuple(union))
    own_slot, union_slot = _slots(own), _slots(union)
    fits = all(n in union for n in own if STRATEGIES[n].kind != "slot") and (
        not own_slot or own_slot == union_slot or union_slot == ["switch"]
    )
    if not fits:
        raise ValueError(f"a program of strategies {union} cannot run {own}: build it with union_strategy")
    changes = {"demo_recompute": int(own_slot == ["recompute"])}
    if union_slot and not own_slot:
        changes.update(STRATEGIES[union_slot[0]].off)
    for n in union:
        if STRATEGIES[n].kind != "slot" and n not in own:
            changes.update(STRATEGIES[n].off)
    return hp.replace(**changes)


__all__ = [
    "STRATEGIES",
    "Dapg",
    "DemoSlot",
    "OwnStarts",
    "Paper",
    "Recompute",
    "Reset",
    "ResetState",
    "ResetStats",
    "Restart",
    "Sil",
    "Strategy",
    "Switch",
    "advance_curriculum",
    "check_strategies",
    "dapg_term",
    "dapg_weight",
    "demo_start_indices",
    "demo_start_state",
    "demo_starts",
    "episode_success",
    "fill_slot",
    "hparams_for",
    "in_order",
    "last_start",
    "masked_quantile",
    "own_starts",
    "recompute_fields",
    "reset_hook",
    "reset_probability",
    "reset_start_index",
    "sample_slot",
    "sil_terms",
    "start_width",
    "task_start_step",
    "union_strategy",
]
