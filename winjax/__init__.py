"""winjax: a KUKA iiwa learns to pick up and install a window (MuJoCo MJX + pure-JAX PPO with demos).

The notebook API::

    import jax, winjax
    env = winjax.make_env(winjax.EnvConfig(backend="c"))
    result = winjax.train(env, winjax.PPOConfig(), winjax.HParams.create(), winjax.RunConfig(seed=0))
    policy = winjax.load_policy("out/train-quick")

and with demonstrations (checked and validated, then preprocessed as the paper does)::

    p = winjax.get_config("quick")
    env = winjax.make_env(p.env)
    demos = winjax.load_demos("demos", env, p.ppo, p.hp)

Names are imported on first use (module ``__getattr__``), so ``import winjax`` and
``import winjax.runtime`` start no JAX: entry points set XLA flags before JAX starts.
"""

from __future__ import annotations

import importlib

# name -> module that defines it
_EXPORTS = {
    "make_env": "winjax.env",
    "EnvConfig": "winjax.env",
    "SceneConfig": "winjax.scene.config",
    "PPOConfig": "winjax.ppo.config",
    "HParams": "winjax.ppo.hparams",
    "stack_hparams": "winjax.ppo.hparams",
    "make_train": "winjax.ppo.train",
    "make_ppo": "winjax.ppo.train",
    "DemoSet": "winjax.ppo.demo",
    "demo_set_from_episodes": "winjax.ppo.demo",
    "load_demos": "winjax.demos.loading",
    "train": "winjax.ppo.driver",
    "RunResult": "winjax.ppo.driver",
    "RunConfig": "winjax.ppo.run_config",
    "Callback": "winjax.ppo.callbacks",
    "evaluate": "winjax.ppo.evaluation",
    "evaluate_seeds": "winjax.ppo.evaluation",
    "EvalMetrics": "winjax.ppo.evaluation",
    "load_checkpoint": "winjax.ppo.checkpoint",
    "load_policy": "winjax.ppo.checkpoint",
    "Checkpoint": "winjax.ppo.checkpoint",
    "preset": "winjax.ppo.presets",
    "get_config": "winjax.configs",
    "apply_overrides": "winjax.ppo.presets",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'winjax' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
