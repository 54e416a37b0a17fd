"""Manual control (MANUAL_CONTROL, a joystick: QGroundControl's virtual joystick, MAVSDK's
manual_control plugin): the sticks as PX4 reads them, and what Position mode makes of them.

PX4's chain (src/modules/mavlink/mavlink_receiver.cpp, flight_mode_manager/tasks/Utility/
Sticks.cpp, StickYaw.cpp, FlightTaskManualAltitude.cpp, lib/mathlib expo_deadzone):

* MANUAL_CONTROL x (pitch, forward +), y (roll, right +), r (yaw, clockwise +) ∈ [−1000, 1000],
  z (throttle) ∈ [0, 1000] with 500 centred; INT16_MAX marks an axis as unused (centred here).
  Each becomes a stick in [−1, 1] (z: 2·(z/1000) − 1, up +), clamped.
* Shaping: expo_deadzone(x, e, dz) = expo(deadzone(x, dz), e), deadzone(x, dz) =
  (x − sign(x)·dz)/(1 − dz) beyond ±dz and 0 within, expo(x, e) = (1 − e)·x + e·x³, with
  dz = MPC_HOLD_DZ and e = MPC_XY_MAN_EXPO (roll, pitch), MPC_Z_MAN_EXPO (throttle),
  MPC_YAW_EXPO (yaw).
* Altitude mode (FlightTaskManualAltitude with StickTiltXY): the horizontal stick vector (expo,
  deadzone, its length limited to 1) times g·tan(MPC_MAN_TILT_MAX) is a horizontal acceleration
  in the heading frame, i.e. a tilt of up to MPC_MAN_TILT_MAX at full deflection; the throttle
  and yaw sticks are Position mode's climb rate and heading rate; the altitude is held when the
  throttle is centred, the horizontal position is not controlled (the vehicle drifts with the
  wind, as PX4's Altitude mode does). Here the tilt is the cascade's attitude setpoint
  (Reference.attitude_mode 2: the outer loop keeps only its vertical channel).
* Position mode: the horizontal stick vector (its length limited to 1) in the heading frame
  times MPC_VEL_MANUAL is the velocity PX4 settles at (its acceleration-based stick mapping
  MPC_POS_MODE 4 drags toward exactly that speed; the older smoothed-velocity one, 3, commands
  it); the throttle times MPC_Z_VEL_MAX_UP (up) or MPC_Z_VEL_MAX_DN (down) is the vertical
  velocity; the yaw stick times MPC_MAN_Y_MAX is the heading rate. Centred sticks brake to a
  stop and hold the point reached (PX4 locks the position when the velocity setpoint is zero).

Here those velocities are the targets of the jerk-limited reference generator
(fc/vehicle/reference.py: MPC_ACC_HOR, MPC_JERK_MAX horizontally, MPC_ACC_UP_MAX /
MPC_ACC_DOWN_MAX vertically), so P_r, V_r, A_r stay continuous for the paper's controllers; the
reference holds still when the sticks are centred, and the position loop holds the vehicle
on it.

Loss: sticks older than COM_RC_LOSS_T are lost (`ManualControlLoss`, fc/vehicle/failsafe.py),
counted only once a MANUAL_CONTROL has arrived (a vehicle flown without a joystick never loses
one, as PX4 with COM_RC_IN_MODE = joystick); until then, and after a loss, the sticks read
centred.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INT16_MAX = 32767  # MANUAL_CONTROL: "this axis is not used"


@dataclass(frozen=True)
class StickShaping:
    """PX4's stick parameters (units: the speeds in m/s, the yaw rate in rad/s)."""

    deadzone: float = 0.1  # MPC_HOLD_DZ
    xy_expo: float = 0.6  # MPC_XY_MAN_EXPO
    z_expo: float = 0.6  # MPC_Z_MAN_EXPO
    yaw_expo: float = 0.6  # MPC_YAW_EXPO
    speed_xy_m_s: float = 10.0  # MPC_VEL_MANUAL
    speed_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    speed_down_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    yaw_rate_rad_s: float = math.radians(150.0)  # MPC_MAN_Y_MAX
    tilt_max_rad: float = math.radians(35.0)  # MPC_MAN_TILT_MAX (Altitude mode)


def deadzone(x: float, dz: float) -> float:
    if abs(x) <= dz:
        return 0.0
    return (x - math.copysign(dz, x)) / (1.0 - dz)


def expo(x: float, e: float) -> float:
    x = max(-1.0, min(1.0, x))
    return (1.0 - e) * x + e * x * x * x


def expo_deadzone(x: float, e: float, dz: float) -> float:
    """PX4's math::expo_deadzone."""
    return expo(deadzone(x, dz), e)


def _axis(value: int, centre: float = 0.0) -> float:
    if value == INT16_MAX:
        return centre
    return max(-1.0, min(1.0, value / 1000.0))


@dataclass(frozen=True)
class Sticks:
    """One MANUAL_CONTROL in [−1, 1] per axis: pitch forward +, roll right +, throttle up +,
    yaw clockwise +."""

    pitch: float = 0.0
    roll: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0

    @classmethod
    def from_manual_control(cls, x: int, y: int, z: int, r: int) -> Sticks:
        throttle = 0.0 if z == INT16_MAX else 2.0 * max(0.0, min(1.0, z / 1000.0)) - 1.0
        return cls(_axis(x), _axis(y), throttle, _axis(r))

    def _horizontal(self, s: StickShaping) -> tuple[float, float]:
        forward = expo_deadzone(self.pitch, s.xy_expo, s.deadzone)
        right = expo_deadzone(self.roll, s.xy_expo, s.deadzone)
        length = math.hypot(forward, right)
        if length > 1.0:  # Sticks::limitStickUnitLengthXY
            forward, right = forward / length, right / length
        return forward, right

    def _vertical_and_yaw(self, s: StickShaping) -> tuple[float, float]:
        up = expo_deadzone(self.throttle, s.z_expo, s.deadzone)
        v_d = -up * (s.speed_up_m_s if up > 0.0 else s.speed_down_m_s)
        return v_d, expo_deadzone(self.yaw, s.yaw_expo, s.deadzone) * s.yaw_rate_rad_s

    def tilt_targets(self, shaping: StickShaping, gravity_m_s2: float = 9.81) -> tuple[float, float, float, float]:
        """(φ, θ) [rad], v_D [m/s] and the heading rate [rad/s] Altitude mode makes of these sticks
        (module docstring): the acceleration a = stick·g·tan(tilt_max) (forward, right) held with
        the weight's thrust gives θ = atan2(−a_fwd, g), φ = atan2(a_right, √(a_fwd² + g²)), so the
        tilt at full deflection is MPC_MAN_TILT_MAX (`shaping.tilt_max_rad`)."""
        forward, right = self._horizontal(shaping)
        scale = gravity_m_s2 * math.tan(shaping.tilt_max_rad)
        a_fwd, a_right = forward * scale, right * scale
        pitch = math.atan2(-a_fwd, gravity_m_s2)
        roll = math.atan2(a_right, math.hypot(a_fwd, gravity_m_s2))
        v_d, yaw_rate = self._vertical_and_yaw(shaping)
        return roll, pitch, v_d, yaw_rate

    def velocity_targets(self, shaping: StickShaping, heading_rad: float) -> tuple[tuple[float, float, float], float]:
        """(v_N, v_E, v_D) [m/s] and the heading rate [rad/s] Position mode makes of these
        sticks at this heading (module docstring)."""
        s = shaping
        forward, right = self._horizontal(s)
        c, sn = math.cos(heading_rad), math.sin(heading_rad)
        v_n = (c * forward - sn * right) * s.speed_xy_m_s
        v_e = (sn * forward + c * right) * s.speed_xy_m_s
        v_d, yaw_rate = self._vertical_and_yaw(s)
        return (v_n, v_e, v_d), yaw_rate


CENTRED = Sticks()


class StickInput:
    """The latest sticks and when they arrived (FC time); `seen` once any has."""

    def __init__(self) -> None:
        self.sticks = CENTRED
        self.last_us = -1
        self.seen = False

    def push(self, sticks: Sticks, now_us: int) -> None:
        self.sticks, self.last_us, self.seen = sticks, now_us, True

    def fresh(self, now_us: int, timeout_us: int) -> bool:
        """Not lost: never seen (nothing to lose), or the last within the timeout."""
        return not self.seen or now_us - self.last_us <= timeout_us

    def current(self, now_us: int, timeout_us: int) -> Sticks:
        """The sticks in force: centred when none is fresh."""
        return self.sticks if self.seen and now_us - self.last_us <= timeout_us else CENTRED
