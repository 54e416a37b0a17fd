"""Data passed between the FC's parts: what the vehicle knows (estimate), what it should do
(reference), and the operator-facing status. Plain mutable records, reused every step (no
allocation on the hot path); units in the names; NED inertial frame, FRD body frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _vec(n: int):
    return field(default_factory=lambda: np.zeros(n))


@dataclass
class Estimate:
    """The state the controllers use, built from HIL_SENSOR, ODOMETRY and RAW_RPM each step."""

    time_us: int = 0
    position_ned_m: np.ndarray = _vec(3)
    velocity_ned_m_s: np.ndarray = _vec(3)
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    euler_rad: np.ndarray = _vec(3)  # roll φ, pitch θ, yaw ψ
    rate_body_rad_s: np.ndarray = _vec(3)  # gyro Ω
    specific_force_body_m_s2: np.ndarray = _vec(3)  # accelerometer
    accel_ned_m_s2: np.ndarray = _vec(3)  # L_IB f + g: the measured P̈
    rotor_speed_rad_s: np.ndarray = _vec(4)  # RAW_RPM
    # Health: time (µs) each source was last received; -1 = never.
    last_imu_us: int = -1
    last_odometry_us: int = -1
    last_rpm_us: int = -1
    last_gps_us: int = -1
    gps_fix_type: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_amsl_m: float = 0.0
    abs_pressure_hpa: float = 0.0
    pressure_alt_m: float = 0.0
    temperature_c: float = 15.0

    def valid(self, now_us: int, max_age_us: int = 100_000) -> bool:
        """IMU, odometry and rotor speeds all fresh: the controllers can run."""
        return all(
            t >= 0 and now_us - t <= max_age_us
            for t in (self.last_imu_us, self.last_odometry_us, self.last_rpm_us)
        )


@dataclass
class Reference:
    """What the outer loop tracks: P_r, V_r = Ṗ_r, A_r = P̈_r (NTSMC needs ÿ_r) and the
    heading ψ_r with its first two derivatives (the inner loop needs η̇_r, η̈_r). Always
    continuous in P, V and A (each flight mode's reference generator guarantees it)."""

    position_ned_m: np.ndarray = _vec(3)
    velocity_ned_m_s: np.ndarray = _vec(3)
    accel_ned_m_s2: np.ndarray = _vec(3)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_accel_rad_s2: float = 0.0

    def copy_from(self, other: "Reference") -> None:
        self.position_ned_m[:] = other.position_ned_m
        self.velocity_ned_m_s[:] = other.velocity_ned_m_s
        self.accel_ned_m_s2[:] = other.accel_ned_m_s2
        self.yaw_rad = other.yaw_rad
        self.yaw_rate_rad_s = other.yaw_rate_rad_s
        self.yaw_accel_rad_s2 = other.yaw_accel_rad_s2
