"""Pose segments for marker plans: minimum-jerk position, slerped orientation, hand tremor."""

from __future__ import annotations

import dataclasses

import numpy as np


def min_jerk(tau):
    """The minimum-jerk profile 10τ³ - 15τ⁴ + 6τ⁵ on [0, 1] (zero velocity and acceleration at both ends)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def slerp(q0, q1, s: float) -> np.ndarray:
    """Spherical interpolation of wxyz quaternions (shorter arc)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        theta = np.arccos(np.clip(dot, -1.0, 1.0))
        q = (np.sin((1 - s) * theta) * q0 + np.sin(s * theta) * q1) / np.sin(theta)
    return q / np.linalg.norm(q)


@dataclasses.dataclass(frozen=True)
class Segment:
    """A minimum-jerk move (or a pause, when start == end) of ``steps`` control steps.

    Attributes:
        pos0, pos1: f[3] start and end positions.
        quat0, quat1: f[4] start and end orientations (wxyz).
        steps: duration in control steps (>= 1).
        label: the plan phase it belongs to (for reports).
    """

    pos0: np.ndarray
    quat0: np.ndarray
    pos1: np.ndarray
    quat1: np.ndarray
    steps: int
    label: str = ""

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The pose after ``k`` of its steps (k = steps: the end pose)."""
        s = float(min_jerk((k + 1) / self.steps))
        return self.pos0 + s * (self.pos1 - self.pos0), slerp(self.quat0, self.quat1, s)


class Tremor:
    """A smooth, small hand tremor: a sum of a few sinusoids per axis (seeded)."""

    def __init__(self, rng: np.random.Generator, amplitude: float, dt: float):
        self.amplitude = amplitude
        self.dt = dt
        self.freq = rng.uniform(0.3, 2.5, (3, 3))  # [axis, component] Hz
        self.phase = rng.uniform(0.0, 2 * np.pi, (3, 3))
        self.weight = rng.dirichlet(np.ones(3), 3)  # [axis, component], sums to 1

    def __call__(self, step: int) -> np.ndarray:
        t = step * self.dt
        return self.amplitude * np.sum(self.weight * np.sin(2 * np.pi * self.freq * t + self.phase), axis=1)
