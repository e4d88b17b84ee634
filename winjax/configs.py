"""One namespace of named set-ups: `get_config(name)` for `winjax train`, the benchmarks and the notebooks.

Training presets (`winjax.ppo.presets`: a `Preset` of env, PPO, hyperparameters and run) and experiment
presets (`winjax.experiments.spec`: a `ConvergencePreset`, a training set-up with its axes of seeds,
demonstrations, N values and strategies) share it, and no name means two things. Set-ups on the
shaped task say ``shaped`` in their names; ``paper`` is the paper's batch shape, ``paper-task*`` the
paper's own task.
"""

from __future__ import annotations


def _registries() -> dict[str, dict]:
    from winjax.experiments import spec
    from winjax.ppo import presets

    return {"training": presets.PRESETS, "experiment": spec.PRESETS}


def names() -> dict[str, str]:
    """Every name and its kind (``training`` or ``experiment``).

    Raises:
        ValueError: a name in two registries (the namespace would be ambiguous).
    """
    out: dict[str, str] = {}
    for kind, registry in _registries().items():
        for name in registry:
            if name in out:
                raise ValueError(f"preset name {name!r} is both a {out[name]} and an {kind} preset")
            out[name] = kind
    return out


def get_config(name: str):
    """The named set-up, built on call: a `Preset` (training) or a `ConvergencePreset` (experiment)."""
    kind = names().get(name)
    if kind is None:
        raise ValueError(f"unknown preset {name!r}: choose one of {', '.join(names())}")
    return _registries()[kind][name]()
