"""`RunConfig`: one frozen record of how a run is evaluated, when it stops and what it may spend.

`winjax.ppo.driver.train` takes it directly; `winjax train`, the benchmarks and the notebooks build it
from a named preset (`winjax.ppo.presets.get_config`). Imports no JAX.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from winjax.checks import COUNT, Rule, check_fields


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Evaluation, stopping and budget of a run (`winjax.ppo.driver.train`).

    Attributes:
        seed: the run's base PRNG seed.
        seeds: seeds trained side by side (vmapped) in one program.
        eval_every: updates per chunk; an eval follows each chunk.
        eval_episodes: fixed eval start states.
        eval_steps: eval horizon (None: the env's ``max_steps``).
        success_threshold: stop once every seed's success rate reaches this (None: never) ...
        return_threshold: ... or, for envs without task flags, every seed's eval return (None: never) ...
        patience: ... for this many consecutive evals.
        budget_updates: most updates (None: ``ppo.num_updates``).
        budget_env_steps: most env steps per seed (None: no limit).
        budget_minutes: most minutes of training and eval, summed over resumed runs (None: no limit).
        checkpoint_every: chunks between checkpoints (the last chunk is always saved).
    """

    seed: int = 0
    seeds: int = 1
    eval_every: int = 10
    eval_episodes: int = 16
    eval_steps: int | None = None
    success_threshold: float | None = 0.9
    return_threshold: float | None = None
    patience: int = 3
    budget_updates: int | None = None
    budget_env_steps: int | None = None
    budget_minutes: float | None = None
    checkpoint_every: int = 1

    def __post_init__(self):
        check_fields(self, RUN_RULES)

    def replace(self, **changes) -> RunConfig:
        return dataclasses.replace(self, **changes)

    def met(self, evals: Sequence[dict]) -> bool:
        """Whether one eval (its rows, one per seed) meets the stopping threshold."""
        checks = []
        if self.success_threshold is not None:
            checks.append(all((r["success_rate"] or 0.0) >= self.success_threshold for r in evals))
        if self.return_threshold is not None:
            checks.append(all((r["episode_return"] or -math.inf) >= self.return_threshold for r in evals))
        return bool(checks) and any(checks)

    def max_updates(self, num_updates: int, env_steps_per_update: int) -> int:
        """The updates the budget allows (``num_updates``: the learner's own count)."""
        most = num_updates if self.budget_updates is None else int(self.budget_updates)
        if self.budget_env_steps is not None:
            most = min(most, math.ceil(self.budget_env_steps / env_steps_per_update))
        return most

    def worlds(self, num_envs: int, seeds: int | None = None) -> int:
        """The worlds one program steps at once: every seed's training batch of ``num_envs`` or its
        ``eval_episodes``, whichever is larger (``seeds``: the stacked hyperparameters' count, where it
        is not ``self.seeds``). What MJX Warp's buffers are sized for."""
        return (self.seeds if seeds is None else seeds) * max(num_envs, self.eval_episodes)

    @property
    def budget_seconds(self) -> float | None:
        return None if self.budget_minutes is None else 60.0 * self.budget_minutes


_OPTIONAL_COUNT = Rule(integer=True, low=1, optional=True)
# What each numeric field of `RunConfig` may hold (`winjax.checks`).
RUN_RULES = {
    "seed": Rule(integer=True),
    "seeds": COUNT,
    "eval_every": COUNT,
    "eval_episodes": COUNT,
    "eval_steps": _OPTIONAL_COUNT,
    "success_threshold": Rule(low=0.0, high=1.0, optional=True),
    "return_threshold": Rule(optional=True),
    "patience": COUNT,
    "budget_updates": Rule(integer=True, low=0, optional=True),
    "budget_env_steps": Rule(integer=True, low=0, optional=True),
    "budget_minutes": Rule(low=0.0, optional=True),
    "checkpoint_every": COUNT,
}
