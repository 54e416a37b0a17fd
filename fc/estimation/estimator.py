"""The FC's state estimate, from the plant's sensor messages.

The paper's controllers use the true state (noise-free 500 Hz sensors, §4). The plant sends
motion-capture style ODOMETRY (position, attitude, velocity), HIL_SENSOR (accelerometer, gyro,
magnetometer, barometer) and RAW_RPM (rotor speeds) every step, so the estimate here is a direct
read-out, not a filter: position, attitude and velocity from ODOMETRY, body rates and specific
force from the IMU, rotor speeds from RAW_RPM. An EKF would add its own dynamics to the loop and
blur the comparison with the paper; with sensor noise configured in the plant, the noise reaches
the controllers as it would through a motion-capture system.
"""

from __future__ import annotations

import numpy as np

from fc.state import Estimate
from sitl_common.rotations import quat_to_dcm, quat_to_euler

GRAVITY_NED_M_S2 = np.array([0.0, 0.0, 9.81])


class Estimator:
    def __init__(self) -> None:
        self.estimate = Estimate()
        self._dcm = np.eye(3)

    def update_imu(self, time_us: int, specific_force_body: np.ndarray, rate_body: np.ndarray) -> None:
        e = self.estimate
        e.time_us = time_us
        e.specific_force_body_m_s2[:] = specific_force_body
        e.rate_body_rad_s[:] = rate_body
        e.last_imu_us = time_us

    def update_baro(self, abs_pressure_hpa: float, pressure_alt_m: float, temperature_c: float) -> None:
        e = self.estimate
        e.abs_pressure_hpa = abs_pressure_hpa
        e.pressure_alt_m = pressure_alt_m
        e.temperature_c = temperature_c

    def update_odometry(self, time_us: int, position_ned: np.ndarray, quaternion: np.ndarray,
                        velocity_body: np.ndarray) -> None:
        e = self.estimate
        e.position_ned_m[:] = position_ned
        q = np.asarray(quaternion, dtype=float)
        e.quaternion[:] = q / np.linalg.norm(q)
        self._dcm = quat_to_dcm(e.quaternion)
        # ODOMETRY's child frame is BODY_FRD: its velocity is in body axes.
        e.velocity_ned_m_s[:] = self._dcm @ np.asarray(velocity_body, dtype=float)
        e.euler_rad[:] = quat_to_euler(e.quaternion)
        e.last_odometry_us = time_us

    def update_rotor_speed(self, time_us: int, index: int, speed_rad_s: float) -> None:
        if 0 <= index < 4:
            self.estimate.rotor_speed_rad_s[index] = speed_rad_s
            if index == 3:
                self.estimate.last_rpm_us = time_us

    def update_gps(self, time_us: int, lat_deg: float, lon_deg: float, alt_amsl_m: float, fix_type: int) -> None:
        e = self.estimate
        e.lat_deg, e.lon_deg, e.alt_amsl_m, e.gps_fix_type = lat_deg, lon_deg, alt_amsl_m, fix_type
        e.last_gps_us = time_us

    def finish_step(self) -> Estimate:
        """Derived quantities once all of a step's messages are in: the measured P̈ (NED)."""
        e = self.estimate
        e.accel_ned_m_s2[:] = self._dcm @ e.specific_force_body_m_s2 + GRAVITY_NED_M_S2
        return e

    @property
    def body_to_ned(self) -> np.ndarray:
        return self._dcm
