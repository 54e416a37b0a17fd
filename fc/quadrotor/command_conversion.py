"""Command conversion, paper Eq. (34): the translational loop's u_tr into (φ_r, θ_r, T_r).

The translational loop (paper §3.2) commands u_tr = L_IB F_c / m, an acceleration in NED (m/s²)
with F_c = [0, 0, −T]ᵀ in body FRD and gravity kept separate (u_tr = v_eq + v_s − g for NTSMC).
With L_IB = Rz(ψ) Ry(θ) Rx(φ), only its third column matters:

    u_tr = −(T/m) [cφ sθ cψ + sφ sψ,  cφ sθ sψ − sφ cψ,  cφ cθ]ᵀ.

**Singularity-free equivalent used here.** Rotating into the heading frame removes ψ:
w = Rz(ψ)ᵀ u_tr = Ry(θ) Rx(φ) [0, 0, −T/m]ᵀ = −(T/m) [cφ sθ, −sφ, cφ cθ]ᵀ, so

    T/m = ‖w‖,   θ = atan2(−w1, −w3),   φ = atan2(w2, √(w1² + w3²))

which satisfies L_IB(φ, θ, ψ) [0, 0, −T/m]ᵀ = u_tr exactly for every ψ (no division by cos ψ)
whenever the vehicle's thrust has an upward part (−w3 > 0, so |θ| < 90° and |φ| < 90°).

**What the printed Eq. (34) gets right and wrong** (checked numerically by the tests):
- φ_r: arcsin(−(m/T_r)(u1 sψ − u2 cψ)) is exact if T_r is read as a force, T_r = m‖u_tr‖
  (then m/T_r = 1/‖u_tr‖, and u1 sψ − u2 cψ = −(T/m) sφ from the column above).
- T_r = ‖u_tr‖ as printed is an acceleration; combined with m/T_r it multiplies both arcsin
  arguments' u-terms by m (φ_r becomes arcsin(m sφ): wrong for any m ≠ 1, e.g. 0.389 sφ for the
  Bebop; undefined for m sφ > 1). It must be T_r = m‖u_tr‖ (N), equivalently T_r/m = ‖u_tr‖.
- θ_r: arcsin((−(m u1)/T_r − sψ sφ_r)/(cφ_r cψ)) is exact under the same reading, but (i) it
  divides by cos ψ: undefined at ψ = ±90° and ill-conditioned near it; (ii) arcsin returns
  |θ| ≤ 90° only, so it cannot represent cθ < 0 (thrust pointing down), and it is ill-conditioned
  near |θ| = 90°. Where cos ψ is not small and |θ| < 90° it agrees with the heading-frame form.
  `print_eq34` implements it literally (T_r in newtons) for the comparison.

**Choices where the paper is silent** (`CommandConversionConfig`):
- Tilt limit, default 60° (PX4's MPC_TILTMAX_AIR default is 45°). The inner loop needs
  |θ| < 90° (G1 = diag(E(η), 1) is singular at θ = ±90°, §3.2); 60° leaves E(η) well conditioned
  (sec 60° = 2), a nominal Bebop 2 can still hold altitude at 60° (needs 2 × weight, thrust-to-weight
  ≈ 2.87), and the paper's trajectory (0.2 m/s² centripetal) and 6 m/s gusts never come near it,
  so the limit does not alter the paper's law in its scenarios.
- Minimum upward thrust per mass, default 1.0 m/s² (≈ 0.1 g). A vehicle can only push along
  −body z, so a u_tr with no upward part is unreachable. Below the 1.76 m/s² floor that
  ω_min = 300 rad/s already imposes (nominal k, m), the minimum never changes a thrust the rotors
  could produce; its job is to keep −w3 > 0 so the attitude stays defined and continuous.
- Limiting order (PX4's position controller does the same): the vertical (upward) part is kept
  and floored at the minimum first, then the horizontal part is shortened to what the tilt limit
  leaves, keeping its direction. Altitude has priority over horizontal acceleration, the map is
  continuous in u_tr, and it never produces |φ|, |θ| ≥ 90°. When either limit acts the inverse is
  NOT exact (the result says which limit acted and by how much the acceleration differs).
- u_tr = 0 exactly (e.g. before the first outer-loop step): level attitude, zero thrust.

NaN policy as in `fc.smc`: nothing is checked per call; a NaN or ±inf in u_tr gives NaN angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from fc.jit import jit, py_hypot
from fc.state import ATTITUDE_MODE_ATTITUDE, ATTITUDE_MODE_POSITION

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CommandConversionConfig:
    """Limits applied when u_tr cannot (or should not) be reproduced exactly."""

    max_tilt_rad: float = math.radians(60.0)  # angle between body −z and inertial up
    min_thrust_per_mass_m_s2: float = 1.0  # floor on the upward part of u_tr

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_tilt_rad) and 0.0 < self.max_tilt_rad < 0.5 * math.pi):
            raise ValueError(f"max_tilt_rad must be in (0, π/2), got {self.max_tilt_rad!r}")
        if not (math.isfinite(self.min_thrust_per_mass_m_s2) and self.min_thrust_per_mass_m_s2 > 0.0):
            raise ValueError(
                f"min_thrust_per_mass_m_s2 must be finite and > 0, got {self.min_thrust_per_mass_m_s2!r}"
            )


class AttitudeThrustCommand(NamedTuple):
    """Output of the conversion: the inner loop's references and what the limits did.

    A NamedTuple: immutable and much cheaper to build than a frozen dataclass at 500 Hz.
    """

    roll_rad: float  # φ_r
    pitch_rad: float  # θ_r
    yaw_rad: float  # ψ_r, passed through
    thrust_per_mass_m_s2: float  # T_r/m (the 4th channel of the inner loop tracks ∫∫T_r/m)
    thrust_n: float  # T_r = mass · T_r/m, with the mass the caller passed
    tilt_limited: bool  # horizontal part shortened by the tilt limit
    thrust_floored: bool  # upward part raised to the minimum (u_tr not pointing up enough)
    acceleration_error_m_s2: float  # ‖L_IB [0,0,−T_r/m]ᵀ − u_tr‖, 0 up to rounding if no limit


# Slots of a conversion result vector (what `convert_kernel` writes; the cascade's
# diagnostics bus holds the same vector in its "conversion" group, in this order).
ROLL, PITCH, YAW, THRUST_PER_MASS, THRUST, TILT_LIMITED, THRUST_FLOORED, ACCELERATION_ERROR = range(8)


@jit
def convert_kernel(u1, u2, u3, psi, mass_kg, tan_max_tilt, min_up, out):
    """Eq. (34), heading-frame form with the configured limits (module docstring): writes
    φ_r, θ_r, ψ_r, T_r/m, T_r, tilt_limited, thrust_floored, the acceleration error into out."""
    if u1 == 0.0 and u2 == 0.0 and u3 == 0.0:
        out[ROLL], out[PITCH], out[YAW], out[THRUST_PER_MASS], out[THRUST] = 0.0, 0.0, psi, 0.0, 0.0
        out[TILT_LIMITED], out[THRUST_FLOORED], out[ACCELERATION_ERROR] = 0.0, 0.0, 0.0
        return
    c, s = math.cos(psi), math.sin(psi)
    # w = Rz(ψ)ᵀ u_tr: the acceleration in the heading frame (x forward-level, y right-level).
    w1 = c * u1 + s * u2
    w2 = -s * u1 + c * u2
    up = -u3  # upward part (NED z is down)
    thrust_floored = up < min_up
    if thrust_floored:
        up = min_up
    horizontal = py_hypot(w1, w2)
    horizontal_max = up * tan_max_tilt  # tan(tilt) = |horizontal| / up
    tilt_limited = horizontal > horizontal_max
    if tilt_limited:
        shrink = horizontal_max / horizontal
        w1 *= shrink
        w2 *= shrink
    # Closed-form inverse of w = −(T/m)[cφ sθ, −sφ, cφ cθ] with up = (T/m) cφ cθ > 0.
    pitch = math.atan2(-w1, up)
    roll = math.atan2(w2, py_hypot(w1, up))
    thrust_per_mass = math.sqrt(w1 * w1 + w2 * w2 + up * up)
    error = 0.0
    if tilt_limited or thrust_floored:
        # Achieved minus wanted, in the heading frame (a rotation keeps the norm).
        e1 = w1 - (c * u1 + s * u2)
        e2 = w2 - (-s * u1 + c * u2)
        e3 = -up - u3
        error = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    out[ROLL], out[PITCH], out[YAW] = roll, pitch, psi
    out[THRUST_PER_MASS], out[THRUST] = thrust_per_mass, thrust_per_mass * mass_kg
    out[TILT_LIMITED] = 1.0 if tilt_limited else 0.0
    out[THRUST_FLOORED] = 1.0 if thrust_floored else 0.0
    out[ACCELERATION_ERROR] = error


@jit
def attitude_acceleration_kernel(roll, pitch, psi, thrust_per_mass, tan_max_tilt, u_tr):
    """The acceleration u_tr (NED) that an attitude setpoint means, so Eq. (34) above turns it back
    into (φ, θ, T/m) with the same limits as the outer loop's commands (tilt, minimum upward thrust).

    From w = −(T/m)[cφ sθ, −sφ, cφ cθ] in the heading frame (module docstring), rotated by ψ into
    NED. `thrust_per_mass` finite: that thrust (an attitude-and-thrust setpoint). NaN: the upward
    part of the u_tr already in `u_tr` is kept (the outer loop's vertical channel, Altitude mode)
    and the thrust is what holds it at this tilt, T/m = up / (cφ cθ), the tilt taken at most the
    tilt limit so the thrust stays bounded. Where nothing limits, convert_kernel(u_tr, ψ) returns
    exactly (φ, θ) and this T/m."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    if math.isnan(thrust_per_mass):
        cos_tilt = cr * cp
        cos_min = 1.0 / math.sqrt(1.0 + tan_max_tilt * tan_max_tilt)  # cos of the tilt limit
        thrust_per_mass = -u_tr[2] / (cos_tilt if cos_tilt > cos_min else cos_min)
    if not thrust_per_mass > 0.0:  # (a rotor pushes one way only: no thrust, no attitude)
        thrust_per_mass = 0.0
    w1 = -thrust_per_mass * cr * sp
    w2 = thrust_per_mass * sr
    c, s = math.cos(psi), math.sin(psi)
    u_tr[0] = c * w1 - s * w2
    u_tr[1] = s * w1 + c * w2
    u_tr[2] = -thrust_per_mass * cr * cp



@jit
def setpoint_acceleration_kernel(attitude_setpoint, psi, tan_max_tilt, u_tr):
    """What an attitude setpoint does to an outer loop's command u_tr (NED thrust per mass), for
    every controller that makes one (the cascade, INDI, PX4's thrust vector): `attitude_setpoint`
    is `Reference.attitude_vector` (mode, φ, θ, T/m). Mode 1 replaces u_tr by the setpoint's,
    mode 2 (Altitude) keeps its upward part at the commanded tilt, mode 0 leaves it
    (`attitude_acceleration_kernel`)."""
    mode = attitude_setpoint[0]
    if mode != ATTITUDE_MODE_POSITION:
        attitude_acceleration_kernel(attitude_setpoint[1], attitude_setpoint[2], psi,
                                     attitude_setpoint[3] if mode == ATTITUDE_MODE_ATTITUDE else math.nan,
                                     tan_max_tilt, u_tr)

class CommandConverter:
    """Eq. (34) in the singularity-free heading-frame form, with the limits of the config."""

    def __init__(self, config: CommandConversionConfig | None = None) -> None:
        self.config = CommandConversionConfig() if config is None else config
        self.tan_max_tilt = math.tan(self.config.max_tilt_rad)
        self.min_up = self.config.min_thrust_per_mass_m_s2
        self._out = np.zeros(8)

    def convert(self, u_tr_m_s2: FloatArray, yaw_rad: float, mass_kg: float) -> AttitudeThrustCommand:
        """(φ_r, θ_r, T_r) such that L_IB(φ_r, θ_r, ψ_r) [0, 0, −T_r/m]ᵀ = u_tr (NED, m/s²).

        `mass_kg` only scales thrust_per_mass into newtons: pass the controller's m̄ to get the
        thrust the controller believes it commands.
        """
        out = self._out
        convert_kernel(float(u_tr_m_s2[0]), float(u_tr_m_s2[1]), float(u_tr_m_s2[2]), float(yaw_rad),
                       float(mass_kg), self.tan_max_tilt, self.min_up, out)
        return command_from_vector(out)


def command_from_vector(v) -> AttitudeThrustCommand:
    """The named result of a conversion vector (`convert_kernel`'s layout)."""
    r = v.tolist()
    return AttitudeThrustCommand(r[ROLL], r[PITCH], r[YAW], r[THRUST_PER_MASS], r[THRUST], r[TILT_LIMITED] != 0.0,
                                 r[THRUST_FLOORED] != 0.0, r[ACCELERATION_ERROR])


def convert_acceleration_command(
    u_tr_m_s2: FloatArray,
    yaw_rad: float,
    mass_kg: float,
    config: CommandConversionConfig | None = None,
) -> AttitudeThrustCommand:
    """One-shot convenience wrapper around `CommandConverter.convert` (builds a converter)."""
    return CommandConverter(config).convert(u_tr_m_s2, yaw_rad, mass_kg)


def print_eq34(
    u_tr_m_s2: FloatArray, yaw_rad: float, mass_kg: float, *, thrust_as_printed: bool = False
) -> tuple[float, float, float]:
    """The paper's printed Eq. (34), literally, with T_r read as a force: T_r = m‖u_tr‖ (N).

    `thrust_as_printed=True` uses T_r = ‖u_tr‖ (m/s²) as typeset, to show that reading is
    inconsistent. Returns (φ_r, θ_r, T_r). Defined only where cos ψ ≠ 0 and the arcsin arguments lie in
    [−1, 1]; elsewhere it returns NaN or ±inf as the formula does (no guarding — it exists to be
    compared against). Valid only for |θ| < 90°.
    """
    u1, u2, u3 = (np.float64(v) for v in u_tr_m_s2[:3])
    m = np.float64(mass_kg)
    s, c = np.sin(np.float64(yaw_rad)), np.cos(np.float64(yaw_rad))
    with np.errstate(all="ignore"):  # numpy floats: 0/0 → NaN instead of ZeroDivisionError
        thrust_n = (1.0 if thrust_as_printed else m) * np.sqrt(u1 * u1 + u2 * u2 + u3 * u3)
        roll = np.arcsin(-(m / thrust_n) * (u1 * s - u2 * c))
        pitch = np.arcsin((-(m * u1) / thrust_n - s * np.sin(roll)) / (np.cos(roll) * c))
    return float(roll), float(pitch), float(thrust_n)
