"""Rotor-speed limits for the inner loop's command u = ω² (rad²/s²), paper §3.2 and §4.

The rotational loop inverts Ḡ2 = diag(Ī_v⁻¹, 1/m̄) Ḡ_m itself (Eq. (7)/(14) with u = ω²), so
the desired ω² arrives here already allocated; this module only enforces ω ∈ [300, 1200] rad/s,
i.e. ω² ∈ [9e4, 1.44e6] rad²/s². The paper does not discuss saturation. Two strategies:

- ``"clip"`` — the plain law: clip each ω²_i to the limits. Simple, but a clipped rotor changes
  all four virtual channels [Mx, My, Mz, T] = Ḡ_m ω² (Eq. (33)) at once, so a yaw or thrust
  demand that saturates one rotor also disturbs roll and pitch.
- ``"axis_priority"`` — express the demand as v = Ḡ_m ω² = [Mx, My, Mz, T] with the controller's
  Ḡ_m and make it feasible axis by axis with the priority roll/pitch > thrust > yaw (yaw is given up first, as in PX4's multirotor mixer and Paparazzi's
  WLS INDI allocation; yaw has by far the smallest effectiveness, so its demands saturate first,
  and losing yaw costs only heading). Closed form (no iterative solver), scalar arithmetic; with
  Ḡ_m⁻¹ = [b_x b_y b_z b_T] (columns) and r = b_x Mx + b_y My:
    1. ω² already within limits → returned unchanged (exactly Ḡ_m⁻¹ v).
    2. r + b_T T within limits → roll, pitch and thrust exact; yaw kept as α Mz with the largest
       α ∈ [0, 1] that fits (a 1-D interval, per-rotor ratios).
    3. else, with yaw removed, the thrusts T' keeping r feasible form an interval; if it is not
       empty, T' = the point of it nearest T (roll/pitch exact, thrust shifted up or down —
       like PX4's airmode, thrust is raised without bound if a low-thrust demand would clip
       roll/pitch at the lower limit); then yaw as in 2 at the new thrust.
    4. else (roll/pitch alone span more than the limits) r is scaled by the largest β ∈ [0, 1]
       for which some T' fits (direction of [Mx, My] kept), T' nearest T, then yaw as in 2.
  Yaw is only ever scaled toward zero (α ∈ [0, 1]), never reversed. Steps 3–4 size thrust and
  roll/pitch with the yaw removed and only then add back as much yaw as fits — the order
  PX4's mixer uses. So roll/pitch are exact whenever any thrust can carry them with
  zero yaw, thrust is the nearest feasible with zero yaw, and yaw is the largest fraction that
  fits at that thrust. **Not** a full lexicographic optimum: when the demanded yaw would itself
  relieve the saturated rotor, a solver that let yaw help would keep more thrust (for random,
  strongly infeasible demands, 2 in 3 thrust-shifted cases, median 5 % of maximum thrust).
  A final clip only removes rounding (≤ 1e-12 of the range).

Both strategies: output always within limits and finite for any input (non-finite inputs are
mapped first, NaN → lower limit, ±inf → nearest limit, and flagged: a NaN from the inner loop
is a fault the flight controller must handle). The report says which rotors sit at which limit
and how much of each axis was lost (desired − achieved, through the controller's Ḡ_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from fc.quadrotor.controller_model import ControllerModel
from sitl_common.airframe import Airframe

FloatArray = npt.NDArray[np.float64]

# Finite inputs beyond this are clamped first so sums of four terms cannot overflow; 1e150 rad²/s²
# is absurd for any rotor, and below it the algorithm is applied unchanged.
_INPUT_BOUND_RAD2_S2 = 1e150
# Relative (to the ω² range) distance from a limit below which a rotor counts as "at" the limit.
_AT_LIMIT_TOL = 1e-12


class AllocationStrategy(str, Enum):
    CLIP = "clip"
    AXIS_PRIORITY = "axis_priority"


class AllocationStage(IntEnum):
    """How the command was made feasible (the priority step that produced the output)."""

    UNSATURATED = 0  # within limits, returned unchanged
    YAW_REDUCED = 1  # axis_priority: roll, pitch, thrust exact; yaw scaled by yaw_scale
    THRUST_CHANGED = 2  # axis_priority: roll, pitch exact; thrust moved; yaw scaled
    ROLL_PITCH_SCALED = 3  # axis_priority: roll/pitch scaled by roll_pitch_scale
    CLIPPED = 4  # clip: each rotor clipped independently


@dataclass(frozen=True)
class AllocationConfig:
    strategy: AllocationStrategy = AllocationStrategy.AXIS_PRIORITY
    rotor_speed_min_rad_s: float = 300.0  # paper §4
    rotor_speed_max_rad_s: float = 1200.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategy", AllocationStrategy(self.strategy))  # accept "clip"
        lo, hi = self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
            raise ValueError(f"need 0 <= rotor_speed_min < rotor_speed_max, got {lo!r}, {hi!r}")

    @classmethod
    def from_airframe(cls, airframe: Airframe, strategy: AllocationStrategy | str = "axis_priority") -> AllocationConfig:
        return cls(AllocationStrategy(strategy), airframe.rotor_speed_min_rad_s, airframe.rotor_speed_max_rad_s)


class AllocationReport(NamedTuple):
    """What the allocation did, for logging. Rotor i (1-based) is bit i−1 of the masks.

    A NamedTuple (immutable, and ~8× cheaper to build than a frozen dataclass at 500 Hz).
    """

    strategy: AllocationStrategy
    stage: AllocationStage
    rotors_at_min_mask: int
    rotors_at_max_mask: int
    # Desired − achieved virtual command through the controller's Ḡ_m (Eq. (33)).
    lost_roll_nm: float
    lost_pitch_nm: float
    lost_yaw_nm: float
    lost_thrust_n: float
    yaw_scale: float  # α: fraction of the yaw moment kept (axis_priority; 1.0 for clip)
    roll_pitch_scale: float  # β: fraction of [Mx, My] kept (axis_priority; 1.0 for clip)
    nonfinite_input: bool

    @property
    def saturated(self) -> bool:
        return self.stage != AllocationStage.UNSATURATED

    def rotors_at_min(self) -> tuple[bool, bool, bool, bool]:
        m = self.rotors_at_min_mask
        return (bool(m & 1), bool(m & 2), bool(m & 4), bool(m & 8))

    def rotors_at_max(self) -> tuple[bool, bool, bool, bool]:
        m = self.rotors_at_max_mask
        return (bool(m & 1), bool(m & 2), bool(m & 4), bool(m & 8))


def rotor_speeds_from_squares(
    rotor_speed_sq_rad2_s2: FloatArray,
    rotor_speed_min_rad_s: float = 0.0,
    rotor_speed_max_rad_s: float = math.inf,
    out: FloatArray | None = None,
) -> FloatArray:
    """ω = √ω², with ω² first clamped to [ω_min², ω_max²] (so negative ω² gives ω_min, not NaN;
    NaN gives ω_min)."""
    result = np.empty(4) if out is None else out
    lo_sq = rotor_speed_min_rad_s * rotor_speed_min_rad_s
    hi_sq = rotor_speed_max_rad_s * rotor_speed_max_rad_s
    for i in range(len(rotor_speed_sq_rad2_s2)):
        w = float(rotor_speed_sq_rad2_s2[i])
        w = lo_sq if not w >= lo_sq else (hi_sq if w > hi_sq else w)  # `not >=` catches NaN
        result[i] = math.sqrt(w)
    return result


def _yaw_scale(base: list[float], yaw_dir: list[float], lo: float, hi: float) -> float:
    """Largest α ∈ [0, 1] with lo ≤ base_i + α yaw_dir_i ≤ hi for all i (base feasible)."""
    alpha = 1.0
    for b, d in zip(base, yaw_dir):
        if d > 0.0:
            alpha = min(alpha, (hi - b) / d)
        elif d < 0.0:
            alpha = min(alpha, (lo - b) / d)
    return alpha if alpha > 0.0 else 0.0


class ControlAllocator:
    """Limits ω² by the configured strategy, using the controller's Ḡ_m (never the true one).

    Not re-entrant only in the sense that `out` arrays are the caller's; no internal state
    changes per call.
    """

    def __init__(self, g_m: FloatArray, config: AllocationConfig | None = None) -> None:
        self.config = AllocationConfig() if config is None else config
        g = np.array(g_m, dtype=np.float64)
        if g.shape != (4, 4):
            raise ValueError(f"Ḡ_m must be 4 × 4, got {g.shape}")
        g_inv = np.linalg.inv(g)
        self._lo = self.config.rotor_speed_min_rad_s**2
        self._hi = self.config.rotor_speed_max_rad_s**2
        self._tol = _AT_LIMIT_TOL * (self._hi - self._lo)
        # Scalars as tuples: 4-element numpy ops cost ~1 µs each, scalar arithmetic far less.
        self._g_rows = tuple(tuple(float(x) for x in row) for row in g)
        self._b_roll = tuple(float(x) for x in g_inv[:, 0])
        self._b_pitch = tuple(float(x) for x in g_inv[:, 1])
        self._b_yaw = tuple(float(x) for x in g_inv[:, 2])
        self._b_thrust = tuple(float(x) for x in g_inv[:, 3])
        if min(self._b_thrust) <= 0.0:
            raise ValueError("pure thrust must need positive ω² on every rotor (thrust column of Ḡ_m⁻¹)")
        # Pure thrust must fit somewhere between the limits for step 4 (β = 0) to be feasible.
        if max(self._lo / b for b in self._b_thrust) > min(self._hi / b for b in self._b_thrust):
            raise ValueError("no thrust puts every rotor within the limits with zero moments")
        self._clean_report = AllocationReport(
            self.config.strategy, AllocationStage.UNSATURATED, 0, 0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, False
        )
        self._allocate = (
            self._allocate_clip if self.config.strategy is AllocationStrategy.CLIP else self._allocate_priority
        )

    @classmethod
    def from_model(cls, model: ControllerModel, config: AllocationConfig | None = None) -> ControlAllocator:
        return cls(model.g_m, config)

    @property
    def clean_report(self) -> AllocationReport:
        """The report of a command that needed no limiting."""
        return self._clean_report

    @property
    def rotor_speed_sq_limits_rad2_s2(self) -> tuple[float, float]:
        return self._lo, self._hi

    def virtual_command(self, rotor_speed_sq_rad2_s2: FloatArray) -> tuple[float, float, float, float]:
        """[Mx, My, Mz, T] = Ḡ_m ω² (Eq. (33)), in N·m and N."""
        w = [float(x) for x in rotor_speed_sq_rad2_s2]
        return tuple(r[0] * w[0] + r[1] * w[1] + r[2] * w[2] + r[3] * w[3] for r in self._g_rows)  # type: ignore[return-value]

    def allocate(
        self, rotor_speed_sq_rad2_s2: FloatArray, out: FloatArray | None = None
    ) -> tuple[FloatArray, AllocationReport]:
        """ω² within [ω_min², ω_max²] from the desired ω² (4-vector, rad²/s²).

        Fills `out` if given (may be the input array itself) and returns it with the report.
        """
        lo, hi, tol = self._lo, self._hi, self._tol
        u = (
            rotor_speed_sq_rad2_s2.tolist()
            if isinstance(rotor_speed_sq_rad2_s2, np.ndarray)
            else [float(x) for x in rotor_speed_sq_rad2_s2]
        )
        if len(u) != 4:
            raise ValueError(f"need 4 rotor speeds squared, got {len(u)}")
        result = np.empty(4) if out is None else out
        inner_lo, inner_hi = lo + tol, hi - tol
        x0, x1, x2, x3 = u
        # Fast path (the usual case at 500 Hz): strictly inside the limits, NaN fails every test.
        if (inner_lo < x0 < inner_hi and inner_lo < x1 < inner_hi
                and inner_lo < x2 < inner_hi and inner_lo < x3 < inner_hi):
            result[0], result[1], result[2], result[3] = x0, x1, x2, x3
            return result, self._clean_report
        nonfinite = False
        for i in range(4):
            x = u[i]
            if not (-_INPUT_BOUND_RAD2_S2 <= x <= _INPUT_BOUND_RAD2_S2):
                if x != x:  # NaN
                    nonfinite = True
                    u[i] = lo
                else:
                    nonfinite = nonfinite or math.isinf(x)
                    u[i] = hi if x > 0.0 else lo
        if lo <= min(u) and max(u) <= hi:
            # Feasible but touching a limit: unchanged, with the rotors at a limit reported.
            for i in range(4):
                result[i] = u[i]
            at_min = sum(1 << i for i in range(4) if u[i] <= inner_lo)
            at_max = sum(1 << i for i in range(4) if u[i] >= inner_hi)
            return result, AllocationReport(
                self.config.strategy, AllocationStage.UNSATURATED, at_min, at_max,
                0.0, 0.0, 0.0, 0.0, 1.0, 1.0, nonfinite,
            )
        return self._allocate(u, result, nonfinite)

    def _finish(
        self, u: list[float], w: list[float], result: FloatArray, stage: AllocationStage,
        alpha: float, beta: float, nonfinite: bool,
    ) -> tuple[FloatArray, AllocationReport]:
        lo, hi, tol = self._lo, self._hi, self._tol
        at_min = at_max = 0
        for i in range(4):
            x = w[i]
            # Snap rounding-level excursions (and values within tol of a limit) onto the limit.
            if x <= lo + tol:
                x = lo
                at_min |= 1 << i
            elif x >= hi - tol:
                x = hi
                at_max |= 1 << i
            w[i] = x
            result[i] = x
        d0, d1, d2, d3 = u[0] - w[0], u[1] - w[1], u[2] - w[2], u[3] - w[3]
        g0, g1, g2, g3 = self._g_rows
        return result, AllocationReport(
            self.config.strategy, stage, at_min, at_max,
            g0[0] * d0 + g0[1] * d1 + g0[2] * d2 + g0[3] * d3,
            g1[0] * d0 + g1[1] * d1 + g1[2] * d2 + g1[3] * d3,
            g2[0] * d0 + g2[1] * d1 + g2[2] * d2 + g2[3] * d3,
            g3[0] * d0 + g3[1] * d1 + g3[2] * d2 + g3[3] * d3,
            alpha, beta, nonfinite,
        )

    def _allocate_clip(self, u: list[float], result: FloatArray, nonfinite: bool) -> tuple[FloatArray, AllocationReport]:
        lo, hi = self._lo, self._hi
        w = [lo if x < lo else (hi if x > hi else x) for x in u]
        return self._finish(u, w, result, AllocationStage.CLIPPED, 1.0, 1.0, nonfinite)

    def _allocate_priority(
        self, u: list[float], result: FloatArray, nonfinite: bool
    ) -> tuple[FloatArray, AllocationReport]:
        lo, hi = self._lo, self._hi
        u0, u1, u2, u3 = u
        g0, g1, g2, g3 = self._g_rows
        mx = g0[0] * u0 + g0[1] * u1 + g0[2] * u2 + g0[3] * u3  # v = Ḡ_m ω², Eq. (33)
        my = g1[0] * u0 + g1[1] * u1 + g1[2] * u2 + g1[3] * u3
        mz = g2[0] * u0 + g2[1] * u1 + g2[2] * u2 + g2[3] * u3
        thrust = g3[0] * u0 + g3[1] * u1 + g3[2] * u2 + g3[3] * u3
        bx, by, bz, bt = self._b_roll, self._b_pitch, self._b_yaw, self._b_thrust
        r = [bx[i] * mx + by[i] * my for i in range(4)]  # roll/pitch part of ω²
        yaw_dir = [bz[i] * mz for i in range(4)]
        beta = 1.0
        base = [r[i] + bt[i] * thrust for i in range(4)]
        if lo <= min(base) and max(base) <= hi:
            # Step 2: roll, pitch, thrust exact; give up yaw only as far as needed.
            stage = AllocationStage.YAW_REDUCED
        else:
            # Step 3: thrusts t with lo ≤ r_i + bt_i t ≤ hi for all i (bt_i > 0).
            t_lo = max([(lo - r[i]) / bt[i] for i in range(4)])
            t_hi = min([(hi - r[i]) / bt[i] for i in range(4)])
            if t_lo <= t_hi:
                stage = AllocationStage.THRUST_CHANGED
            else:
                # Step 4: largest β with max_i (lo − β r_i)/bt_i ≤ min_j (hi − β r_j)/bt_j, i.e. for
                # every pair β (ρ_j − ρ_i) ≤ hi/bt_j − lo/bt_i with ρ = r/bt (right side ≥ 0,
                # checked at construction).
                stage = AllocationStage.ROLL_PITCH_SCALED
                rho = [r[i] / bt[i] for i in range(4)]
                for i in range(4):
                    for j in range(4):
                        slope = rho[j] - rho[i]
                        if slope > 0.0:
                            beta = min(beta, (hi / bt[j] - lo / bt[i]) / slope)
                beta = max(beta, 0.0)
                r = [beta * x for x in r]
                t_lo = max([(lo - r[i]) / bt[i] for i in range(4)])
                t_hi = min([(hi - r[i]) / bt[i] for i in range(4)])
                if t_lo > t_hi:  # rounding only: the interval is a single point
                    t_lo = t_hi = 0.5 * (t_lo + t_hi)
            new_thrust = t_lo if thrust < t_lo else (t_hi if thrust > t_hi else thrust)
            base = [r[i] + bt[i] * new_thrust for i in range(4)]
        alpha = _yaw_scale(base, yaw_dir, lo, hi)
        w = [base[i] + alpha * yaw_dir[i] for i in range(4)]
        return self._finish(u, w, result, stage, alpha, beta, nonfinite)
