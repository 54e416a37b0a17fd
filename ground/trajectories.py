"""Reference trajectories the ground streams as SET_POSITION_TARGET_LOCAL_NED: analytic position,
velocity, acceleration and heading (with its rate and acceleration), in NED.

The paper's "spiral" has no published formula (plant-model.md, **choice**): a horizontal circle of
radius 2 m and period 20 s climbing at 0.1 m/s from 2 m above ground, heading rising smoothly by
30° between 5 s and 10 s and back between 20 s and 25 s (sums of logistic functions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class TrajectorySample:
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    accel_ned_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float
    yaw_accel_rad_s2: float


class Trajectory(Protocol):
    duration_s: float

    def sample(self, t_s: float) -> TrajectorySample: ...


def _logistic(x: float) -> float:
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    z = math.exp(x)
    return z / (1.0 + z)


@dataclass(frozen=True)
class SmoothStep:
    """A logistic step of height `height` centred at `centre_s`; 98 % of it within `width_s`."""

    height: float
    centre_s: float
    width_s: float

    def values(self, t_s: float) -> tuple[float, float, float]:
        w = self.width_s / 8.0  # σ goes from 1.8 % to 98.2 % over ±4 w
        s = _logistic((t_s - self.centre_s) / w)
        ds = s * (1.0 - s) / w
        dds = ds * (1.0 - 2.0 * s) / w
        return self.height * s, self.height * ds, self.height * dds


@dataclass(frozen=True)
class Spiral:
    """The paper's spiral reconstruction (see module docstring)."""

    radius_m: float = 2.0
    period_s: float = 20.0
    climb_rate_m_s: float = 0.1
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, -2.0)
    yaw_steps: tuple[SmoothStep, ...] = (
        SmoothStep(math.radians(30.0), 7.5, 5.0),
        SmoothStep(-math.radians(30.0), 22.5, 5.0),
    )
    duration_s: float = 30.0

    def sample(self, t_s: float) -> TrajectorySample:
        w = 2.0 * math.pi / self.period_s
        r = self.radius_m
        x0, y0, z0 = self.start_ned_m
        s, c = math.sin(w * t_s), math.cos(w * t_s)
        p = np.array([x0 + r * s, y0 + r * (1.0 - c), z0 - self.climb_rate_m_s * t_s])
        v = np.array([r * w * c, r * w * s, -self.climb_rate_m_s])
        a = np.array([-r * w * w * s, r * w * w * c, 0.0])
        yaw = yaw_rate = yaw_accel = 0.0
        for step in self.yaw_steps:
            y, dy, ddy = step.values(t_s)
            yaw += y
            yaw_rate += dy
            yaw_accel += ddy
        return TrajectorySample(p, v, a, yaw, yaw_rate, yaw_accel)


@dataclass(frozen=True)
class Hover:
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, -2.0)
    yaw_rad: float = 0.0
    duration_s: float = 10.0

    def sample(self, t_s: float) -> TrajectorySample:
        return TrajectorySample(np.array(self.position_ned_m, dtype=float), np.zeros(3), np.zeros(3), self.yaw_rad, 0.0, 0.0)
