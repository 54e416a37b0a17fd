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

import math

import numpy as np

from fc.jit import jit, quat_to_dcm, quat_to_euler
from fc.state import Estimate

GRAVITY_NED_M_S2 = np.array([0.0, 0.0, 9.81])


@jit
def odometry_kernel(w, x, y, z, vx, vy, vz, quaternion, dcm, velocity_ned, euler):
    """The normalised quaternion, L_IB, the NED velocity L_IB v_body and the ZYX Euler angles."""
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    quaternion[0], quaternion[1], quaternion[2], quaternion[3] = w / norm, x / norm, y / norm, z / norm
    dcm[:, :] = quat_to_dcm(quaternion)
    for i in range(3):
        velocity_ned[i] = dcm[i, 0] * vx + dcm[i, 1] * vy + dcm[i, 2] * vz
    euler[:] = quat_to_euler(quaternion)


@jit
def accel_ned_kernel(dcm, specific_force, gravity, accel_ned):
    """P̈ = L_IB f + g."""
    for i in range(3):
        accel_ned[i] = dcm[i, 0] * specific_force[0] + dcm[i, 1] * specific_force[1] + dcm[i, 2] * specific_force[2]
        accel_ned[i] += gravity[i]


_kernels_ready = False


class Estimator:
    def __init__(self) -> None:
        self.estimate = Estimate()
        self._dcm = np.eye(3)  # L_IB, updated in place by each odometry message
        global _kernels_ready
        if not _kernels_ready:  # load the kernels from numba's cache (or compile them) now, once
            _kernels_ready = True
            Estimator().update_odometry(0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
            Estimator().finish_step()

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
        w, x, y, z = quaternion
        # ODOMETRY's child frame is BODY_FRD: its velocity is in body axes.
        vx, vy, vz = velocity_body
        odometry_kernel(float(w), float(x), float(y), float(z), float(vx), float(vy), float(vz),
                        e.quaternion, self._dcm, e.velocity_ned_m_s, e.euler_rad)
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
        accel_ned_kernel(self._dcm, e.specific_force_body_m_s2, GRAVITY_NED_M_S2, e.accel_ned_m_s2)
        return e

    @property
    def body_to_ned(self) -> np.ndarray:
        return self._dcm
