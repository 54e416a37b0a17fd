"""Reference trajectories the ground streams as SET_POSITION_TARGET_LOCAL_NED: analytic position,
velocity, acceleration and heading (with its rate and acceleration), in NED.

The paper's "spiral" has no published formula (docs/controller.md, "Reference trajectory"): a
horizontal circle of radius 2 m and period 20 s climbing at 0.1 m/s from 2 m above ground, heading
rising smoothly by 30° between 5 s and 10 s and back between 20 s and 25 s (sums of logistic
functions).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


# Columns of `sample_rows`: P, V, A (NED), ψ, ψ̇, ψ̈ (the FC's REFERENCE layout).
ROW_WIDTH = 12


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


def _sample_from_row(row: np.ndarray) -> TrajectorySample:
    return TrajectorySample(row[0:3].copy(), row[3:6].copy(), row[6:9].copy(), float(row[9]), float(row[10]), float(row[11]))


def sample_rows(trajectory: Trajectory, times_s: np.ndarray) -> np.ndarray:
    """`trajectory.sample(t)` for every time, as rows (ROW_WIDTH columns: P, V, A, ψ, ψ̇, ψ̈).
    A trajectory with a compiled `rows(times, out)` (the spiral, the circle) fills them in one
    call with the same bits as `sample`; any other is sampled one time at a time."""
    times = np.ascontiguousarray(times_s, dtype=np.float64)
    out = np.empty((times.size, ROW_WIDTH))
    rows = getattr(trajectory, "rows", None)
    if rows is not None:
        rows(times, out)
        return out
    for row, t in zip(out, times.tolist()):
        s = trajectory.sample(t)
        row[0:3], row[3:6], row[6:9] = s.position_ned_m, s.velocity_ned_m_s, s.accel_ned_m_s2
        row[9], row[10], row[11] = s.yaw_rad, s.yaw_rate_rad_s, s.yaw_accel_rad_s2
    return out


# The spiral's formulas live once, in the plain functions below: `Spiral.sample` runs them in
# Python (one time, no compiler needed: the launcher computes the start point with it before numba
# is even imported), and `Spiral.rows` runs the same source compiled, for a whole timeline at once.


def _logistic(x: float) -> float:
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    z = math.exp(x)
    return z / (1.0 + z)


def _smooth_step_values(height, centre_s, width_s, t_s):
    """A logistic step of `height` centred at `centre_s` (98 % within `width_s`) and its first
    two time derivatives at t_s."""
    w = width_s / 8.0  # σ goes from 1.8 % to 98.2 % over ±4 w
    s = _logistic((t_s - centre_s) / w)
    ds = s * (1.0 - s) / w
    dds = ds * (1.0 - 2.0 * s) / w
    return height * s, height * ds, height * dds


def _spiral_row(t_s, r, w, x0, y0, z0, climb, steps, out, k):
    """Row k of `out` ← the spiral at t_s (P, V, A, ψ, ψ̇, ψ̈; steps: rows height, centre,
    width of the heading steps)."""
    s, c = math.sin(w * t_s), math.cos(w * t_s)
    out[k, 0], out[k, 1], out[k, 2] = x0 + r * s, y0 + r * (1.0 - c), z0 - climb * t_s
    out[k, 3], out[k, 4], out[k, 5] = r * w * c, r * w * s, -climb
    out[k, 6], out[k, 7], out[k, 8] = -r * w * w * s, r * w * w * c, 0.0
    yaw = yaw_rate = yaw_accel = 0.0
    for j in range(steps.shape[0]):
        y, dy, ddy = _smooth_step_values(steps[j, 0], steps[j, 1], steps[j, 2], t_s)
        yaw += y
        yaw_rate += dy
        yaw_accel += ddy
    out[k, 9], out[k, 10], out[k, 11] = yaw, yaw_rate, yaw_accel


def _spiral_rows(times, r, w, x0, y0, z0, climb, steps, out):
    for k in range(times.size):
        _spiral_row(times[k], r, w, x0, y0, z0, climb, steps, out, k)


@functools.cache
def _compiled_spiral_rows():
    """`_spiral_rows` compiled (numba imported here, on first use, not with this module)."""
    from numba.extending import register_jitable

    from sitl_common.jit import jit

    for helper in (_logistic, _smooth_step_values, _spiral_row):
        register_jitable(helper)
    return jit(_spiral_rows)


@dataclass(frozen=True)
class SmoothStep:
    """A logistic step of height `height` centred at `centre_s`; 98 % of it within `width_s`."""

    height: float
    centre_s: float
    width_s: float

    def values(self, t_s: float) -> tuple[float, float, float]:
        """The step and its first two derivatives at t_s."""
        return _smooth_step_values(self.height, self.centre_s, self.width_s, t_s)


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
        row = np.empty((1, ROW_WIDTH))
        _spiral_row(t_s, *self._kernel_args(), row, 0)
        return _sample_from_row(row[0])

    def rows(self, times_s: np.ndarray, out: np.ndarray) -> None:
        """`sample` at every time into rows (see `sample_rows`), compiled."""
        _compiled_spiral_rows()(times_s, *self._kernel_args(), out)

    def _kernel_args(self) -> tuple:
        x0, y0, z0 = self.start_ned_m
        steps = np.array([(st.height, st.centre_s, st.width_s) for st in self.yaw_steps], dtype=float).reshape(-1, 3)
        return (self.radius_m, 2.0 * math.pi / self.period_s, x0, y0, z0, self.climb_rate_m_s, steps)


@dataclass(frozen=True)
class Hover:
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, -2.0)
    yaw_rad: float = 0.0
    duration_s: float = 10.0

    def sample(self, t_s: float) -> TrajectorySample:
        return TrajectorySample(np.array(self.position_ned_m, dtype=float), np.zeros(3), np.zeros(3), self.yaw_rad, 0.0, 0.0)


@dataclass(frozen=True)
class Circle:
    """Horizontal circle at constant height, starting at `start_ned_m` heading north."""

    radius_m: float = 2.0
    period_s: float = 20.0
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, -2.0)
    duration_s: float = 20.0

    def sample(self, t_s: float) -> TrajectorySample:
        return self._spiral().sample(t_s)

    def rows(self, times_s: np.ndarray, out: np.ndarray) -> None:
        self._spiral().rows(times_s, out)

    def _spiral(self) -> Spiral:
        return Spiral(self.radius_m, self.period_s, 0.0, self.start_ned_m, (), self.duration_s)


@dataclass(frozen=True)
class FigureEight:
    """Lemniscate of Gerono in the horizontal plane: x = A sin(ωt), y = (A/2) sin(2ωt)."""

    size_m: float = 2.0
    period_s: float = 20.0
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, -2.0)
    duration_s: float = 20.0

    def sample(self, t_s: float) -> TrajectorySample:
        w = 2.0 * math.pi / self.period_s
        a = self.size_m
        x0, y0, z0 = self.start_ned_m
        p = np.array([x0 + a * math.sin(w * t_s), y0 + 0.5 * a * math.sin(2 * w * t_s), z0])
        v = np.array([a * w * math.cos(w * t_s), a * w * math.cos(2 * w * t_s), 0.0])
        acc = np.array([-a * w * w * math.sin(w * t_s), -2.0 * a * w * w * math.sin(2 * w * t_s), 0.0])
        return TrajectorySample(p, v, acc, 0.0, 0.0, 0.0)


def _quintic(s: float) -> tuple[float, float, float]:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ and its first two derivatives (in s)."""
    s2 = s * s
    s3 = s2 * s
    return 10 * s3 - 15 * s3 * s + 6 * s3 * s2, 30 * s2 - 60 * s3 + 30 * s3 * s, 60 * s - 180 * s2 + 120 * s3


@dataclass(frozen=True)
class Waypoints:
    """Rest-to-rest minimum-jerk segments through (time s, north, east, down, yaw deg) points:
    position, velocity and acceleration are continuous (zero at every waypoint)."""

    points: tuple[tuple[float, float, float, float, float], ...]

    def __post_init__(self) -> None:
        if len(self.points) < 2:
            raise ValueError("a waypoint trajectory needs at least two points")
        times = [p[0] for p in self.points]
        if any(b <= a for a, b in zip(times, times[1:])) or times[0] != 0.0:
            raise ValueError("waypoint times must start at 0 and increase strictly")
        if not all(math.isfinite(v) for p in self.points for v in p) or any(len(p) != 5 for p in self.points):
            raise ValueError("each waypoint is [t_s, north_m, east_m, down_m, yaw_deg], all finite")

    @property
    def duration_s(self) -> float:
        return self.points[-1][0]

    def sample(self, t_s: float) -> TrajectorySample:
        pts = self.points
        if t_s >= pts[-1][0]:
            last = pts[-1]
            return TrajectorySample(np.array(last[1:4], float), np.zeros(3), np.zeros(3), math.radians(last[4]), 0.0, 0.0)
        i = max(0, max(k for k in range(len(pts) - 1) if pts[k][0] <= t_s))
        a, b = pts[i], pts[i + 1]
        dt = b[0] - a[0]
        s, ds, dds = _quintic((t_s - a[0]) / dt)
        pa, pb = np.array(a[1:5], float), np.array(b[1:5], float)
        d = pb - pa
        p = pa + d * s
        v = d * ds / dt
        acc = d * dds / (dt * dt)
        return TrajectorySample(p[:3], v[:3], acc[:3], math.radians(p[3]), math.radians(v[3]), math.radians(acc[3]))


class CsvTrajectory:
    """A trajectory from a CSV file with columns t_s, north_m, east_m, down_m [, yaw_deg]
    (header row optional). Interpolated with a C² cubic spline, so velocity and acceleration are
    continuous; held at the last point after the end."""

    def __init__(self, path) -> None:
        from scipy.interpolate import CubicSpline

        rows = []
        with open(path, newline="") as f:
            for line_no, line in enumerate(f, 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                fields = [x.strip() for x in line.split(",")]
                try:
                    values = [float(x) for x in fields]
                except ValueError:
                    if not rows:
                        continue  # a header
                    raise ValueError(f"{path}:{line_no}: not a number in {line!r}") from None
                if len(values) not in (4, 5):
                    raise ValueError(f"{path}:{line_no}: expected 4 or 5 columns (t, n, e, d[, yaw_deg])")
                rows.append(values if len(values) == 5 else values + [0.0])
        if len(rows) < 2:
            raise ValueError(f"{path}: need at least two rows")
        data = np.array(rows)
        if not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
            raise ValueError(f"{path}: times must increase strictly and all values be finite")
        data[:, 0] -= data[0, 0]
        self._t_end = float(data[-1, 0])
        self.duration_s = self._t_end
        self._spline = CubicSpline(data[:, 0], np.column_stack([data[:, 1:4], np.radians(data[:, 4])]), bc_type="clamped")

    def sample(self, t_s: float) -> TrajectorySample:
        t = min(max(t_s, 0.0), self._t_end)
        p = self._spline(t)
        v = self._spline(t, 1) if t_s < self._t_end else np.zeros(4)
        a = self._spline(t, 2) if t_s < self._t_end else np.zeros(4)
        return TrajectorySample(p[:3].copy(), v[:3].copy(), a[:3].copy(), float(p[3]), float(v[3]), float(a[3]))


def make_trajectory(kind: str, **options) -> Trajectory:
    """A trajectory by name (the scenario files' [trajectory] table and `ground fly`)."""
    factories = {"spiral": Spiral, "hover": Hover, "circle": Circle, "figure8": FigureEight}
    if kind in factories:
        cls = factories[kind]
        try:
            return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in options.items()})
        except TypeError as exc:
            raise ValueError(f"trajectory {kind}: {exc}") from None
    if kind == "waypoints":
        points = options.get("points")
        if not isinstance(points, (list, tuple)):
            raise ValueError("trajectory waypoints needs points = [[t_s, n, e, d, yaw_deg], ...]")
        return Waypoints(tuple(tuple(float(x) for x in p) for p in points))
    if kind == "csv":
        if "path" not in options:
            raise ValueError("trajectory csv needs path = 'file.csv'")
        return CsvTrajectory(options["path"])
    raise ValueError(f"unknown trajectory {kind!r}: choose spiral, hover, circle, figure8, waypoints or csv")
