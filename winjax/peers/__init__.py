"""Peers: other stacks trained on the same task, for the benchmarks to compare winjax with.

* `winjax.peers.brax`: brax's PPO on the window env (extra ``brax``);
* `winjax.peers.pybullet`: the paper's own stack, the task rebuilt in PyBullet and trained by
  Stable-Baselines3's PPO on a CPU (extra ``peers``);
* `winjax.peers.sb3`: the same SB3 PPO on winjax's own physics through `winjax.env.gym` (extra
  ``peers``), which separates the simulator from the learner.

Nothing else in winjax imports them at module level: a benchmark loads one with `load` when that peer
runs, so a missing extra costs one clear line then and nothing before.
"""

from __future__ import annotations

import importlib

# peer -> (the extra that installs it, the top-level modules it needs from that extra)
EXTRAS = {
    "brax": ("brax", ("brax",)),
    "pybullet": ("peers", ("pybullet", "pybullet_data", "gymnasium", "stable_baselines3", "torch")),
    "sb3": ("peers", ("gymnasium", "stable_baselines3", "torch")),
}


def load(name: str):
    """The module ``winjax.peers.<name>``; ImportError in one line naming the extra where it is missing."""
    extra, needs = EXTRAS[name]
    try:
        for module in needs:  # all of them now: a peer that imports one late must not fail mid-run
            importlib.import_module(module)
        return importlib.import_module(f"winjax.peers.{name}")
    except ImportError as e:
        missing = (e.name or "").split(".")[0]
        if missing not in needs:
            raise
        raise ImportError(
            f"the {name} peer needs the '{extra}' extra (pip install 'winjax[{extra}]'): "
            f"no module named {missing!r}"
        ) from e
