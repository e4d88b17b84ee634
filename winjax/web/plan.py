"""The scripted expert's plan as tool-face waypoints: what a script types into the recorder page.

The expert (`winjax.demos.expert`) plans in tool-face poses. Run once headless from a start state, its
poses from the binding on, taken every few steps, are the targets a person would give the recorder
page's gizmo; the pickup splits them, since a person waits to see the window held before lifting it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from winjax.demos.expert import ExpertStyle, ScriptedExpert
from winjax.demos.recorder import record_headless

# A quick, skilled demonstrator (about 550 steps, 9 s): what the browser test and the media use.
QUICK = ExpertStyle(
    skill=1.0, target_steps=600, hover=0.15, lift=0.40, standoff=0.15, detour=0.1, tremor=0.0005
)


@dataclasses.dataclass(frozen=True)
class Plan:
    """Tool-face targets f[N, 3] and wxyz f[N, 4], the expert's step of each, and the split at pickup.

    ``targets[:pickup]`` bring the tool down onto the window; ``targets[pickup:]`` lift, carry and
    insert it.
    """

    positions: np.ndarray
    quats: np.ndarray
    steps: np.ndarray
    pickup: int
    expert_steps: int  # the headless demonstration's length


def expert_plan(env, seed: int = 0, style: ExpertStyle | None = QUICK, every: int = 6) -> Plan:
    """Runs the expert headless from ``env.reset(seed)`` and takes its tool pose every ``every`` steps."""
    expert = ScriptedExpert(env.scene, seed, style=style)
    poses = []  # (step, pos, quat, phase) from the binding on

    def source(step, view):
        out = expert(step, view)
        if expert.tool is not None:
            poses.append((step, *expert.tool, expert.phase))
        return out

    rec = record_headless(env, source, seed)
    if not rec.ok:
        raise ValueError(f"the expert of seed {seed} did not install the window ({rec.status})")
    lifted = next(i for i, p in enumerate(poses) if p[3] not in ("reach", "approach", "descend"))
    keep = sorted(set(range(0, len(poses), every)) | {lifted - 1, lifted, len(poses) - 1})
    pickup = keep.index(lifted)
    return Plan(
        positions=np.array([poses[i][1] for i in keep], float),
        quats=np.array([poses[i][2] for i in keep], float),
        steps=np.array([poses[i][0] for i in keep]),
        pickup=pickup,
        expert_steps=rec.steps,
    )
