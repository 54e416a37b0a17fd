"""The FC's state estimate, from the plant's sensor messages.

The paper's controllers use the true state (noise-free 500 Hz sensors, §4). The plant sends
motion-capture style ODOMETRY (position, attitude, velocity), HIL_SENSOR (accelerometer, gyro,
magnetometer, barometer) and RAW_RPM (rotor speeds) every step, so the estimate here is a direct
read-out, not a filter: position, attitude and velocity from ODOMETRY, body rates and specific
force from the IMU, rotor speeds from RAW_RPM. An EKF would add its own dynamics to the loop and
blur the comparison with the paper; with sensor noise configured in the plant, the noise reaches
the controllers as it would through a motion-capture system.

Two ways in, one set of kernels: the per-message methods (`update_imu`, `update_odometry`, …,
then `finish_step`) for in-process use and tests, and `ingest`, which takes a whole decoded
sensor datagram (`fc.links.plant_link`) in one compiled call. tests/test_mavlink_frames.py checks
that both give the same estimate bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from fc.jit import jit, quat_to_dcm, quat_to_euler
from fc.state import Estimate
from sitl_common.sim_protocol import FIELDS_ACCEL, FIELDS_ALL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG

GRAVITY_NED_M_S2 = np.array([0.0, 0.0, 9.81])
TWO_PI = 2.0 * 3.141592653589793  # as sitl_common.sim_protocol.rad_s_from_rpm computes it

_R = Estimate.RECORD
_POS = _R.span("estimate.position_ned_m").start
_VEL = _R.span("estimate.velocity_ned_m_s").start
_EULER = _R.span("estimate.euler_rad").start
_RATE = _R.span("estimate.rate_body_rad_s").start
_FORCE = _R.span("estimate.specific_force_body_m_s2").start
_ACCEL = _R.span("estimate.accel_ned_m_s2").start
_ROTOR = _R.span("estimate.rotor_speed_rad_s").start
_QUAT = _R.span("estimate_internal.quaternion").start
_DCM = _R.span("estimate_internal.body_to_ned").start
_BARO = _R.span("estimate_internal.abs_pressure_hpa").start  # then pressure altitude, temperature

# HIL_SENSOR.fields_updated: a part not updated keeps its last value in the estimate (PX4's
# simulator bridge publishes only the updated parts).
FIELDS_IMU = FIELDS_ACCEL | FIELDS_GYRO  # what the controllers need every step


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


@jit
def ingest_kernel(raw, fields, have_odometry, rpm_rows, est, gravity):
    """One sensor datagram's HIL_SENSOR, ODOMETRY and RAW_RPM frames (decoded into `raw`; the
    positions of their fields in `fields`, see `SensorFields`) into the estimate bus `est`, then
    P̈. Returns 8 if RAW_RPM of rotor index 3 was among them (the rotor-speed health stamp,
    as `update_rotor_speed` sets it), else 0."""
    imu, sensor_gyro, baro, odo, odo_q, odo_v, rpm, rpm_stride = (
        fields[0], fields[1], fields[2], fields[3], fields[4], fields[5], fields[6], fields[7])
    updated = int(raw[fields[8]])
    if updated & FIELDS_ACCEL == FIELDS_ACCEL:
        for i in range(3):
            est[_FORCE + i] = raw[imu + i]
    if updated & FIELDS_GYRO == FIELDS_GYRO:
        for i in range(3):
            est[_RATE + i] = raw[sensor_gyro + i]
    if updated & FIELDS_BARO == FIELDS_BARO:
        est[_BARO] = raw[baro]
        est[_BARO + 1] = raw[baro + 2]  # pressure_alt (diff_pressure sits between)
        est[_BARO + 2] = raw[baro + 3]
    if have_odometry:
        for i in range(3):
            est[_POS + i] = raw[odo + i]
        odometry_kernel(raw[odo_q], raw[odo_q + 1], raw[odo_q + 2], raw[odo_q + 3],
                        raw[odo_v], raw[odo_v + 1], raw[odo_v + 2],
                        est[_QUAT:_QUAT + 4], est[_DCM:_DCM + 9].reshape((3, 3)), est[_VEL:_VEL + 3],
                        est[_EULER:_EULER + 3])
    stamp = 0
    for r in range(rpm_rows):
        index = raw[rpm + r * rpm_stride + 1]
        if 0 <= index < 4:
            est[_ROTOR + int(index)] = raw[rpm + r * rpm_stride] * TWO_PI / 60.0
            if index == 3:
                stamp = 8
    dcm = est[_DCM:_DCM + 9].reshape((3, 3))
    accel_ned_kernel(dcm, est[_FORCE:_FORCE + 3], gravity, est[_ACCEL:_ACCEL + 3])
    return stamp


class SensorFields:
    """Where `ingest_kernel` finds each quantity in a decoded datagram (positions in the decoder's
    value vector), built from the decoder's message layouts."""

    def __init__(self, hil_sensor_base: int, hil_sensor, odometry_base: int, odometry, raw_rpm_base: int,
                 raw_rpm) -> None:
        self.array = np.array([
            hil_sensor_base + hil_sensor.slot("xacc"),
            hil_sensor_base + hil_sensor.slot("xgyro"),
            hil_sensor_base + hil_sensor.slot("abs_pressure"),
            odometry_base + odometry.slot("x"),
            odometry_base + odometry.slot("q"),
            odometry_base + odometry.slot("vx"),
            raw_rpm_base + raw_rpm.slot("frequency"),
            raw_rpm.slots,
            hil_sensor_base + hil_sensor.slot("fields_updated"),
        ], dtype=np.int64)
        assert raw_rpm.slot("index") == raw_rpm.slot("frequency") + 1
        assert hil_sensor.slot("pressure_alt") == hil_sensor.slot("abs_pressure") + 2
        assert hil_sensor.slot("temperature") == hil_sensor.slot("abs_pressure") + 3


class Estimator:
    def __init__(self, estimate: Estimate | None = None) -> None:
        self.estimate = Estimate() if estimate is None else estimate
        # When each HIL_SENSOR part last carried new data (µs; −1 never), as `note_fields` keeps
        # them: the time of the last datagram with every part updated, and of each part
        # updated alone (accel, gyro, mag, baro). `sensor_part_us` combines the two.
        self.all_parts_us = -1
        self.part_us = [-1, -1, -1, -1]

    def note_fields(self, time_us: int, fields_updated: int) -> None:
        """A new step's HIL_SENSOR with these fields_updated: the IMU stamp (`Estimate.valid`)
        moves only when accelerometer and gyro both carry new data."""
        if fields_updated == FIELDS_ALL:
            self.all_parts_us = time_us
            self.estimate.last_imu_us = time_us
            return
        for i, bits in enumerate((FIELDS_ACCEL, FIELDS_GYRO, FIELDS_MAG, FIELDS_BARO)):
            if fields_updated & bits == bits:
                self.part_us[i] = time_us
        if fields_updated & FIELDS_IMU == FIELDS_IMU:
            self.estimate.last_imu_us = time_us

    def sensor_part_us(self, index: int) -> int:
        """When part `index` (0 accel, 1 gyro, 2 mag, 3 baro) last carried new data."""
        return max(self.all_parts_us, self.part_us[index])

    def update_imu(self, time_us: int, specific_force_body: np.ndarray, rate_body: np.ndarray,
                   fields_updated: int = FIELDS_ALL) -> None:
        e = self.estimate
        e.time_us = time_us
        if fields_updated & FIELDS_ACCEL == FIELDS_ACCEL:
            e.specific_force_body_m_s2[:] = specific_force_body
        if fields_updated & FIELDS_GYRO == FIELDS_GYRO:
            e.rate_body_rad_s[:] = rate_body
        self.note_fields(time_us, fields_updated)

    def update_baro(self, abs_pressure_hpa: float, pressure_alt_m: float, temperature_c: float,
                    fields_updated: int = FIELDS_ALL) -> None:
        if fields_updated & FIELDS_BARO != FIELDS_BARO:
            return
        v = self.estimate.values
        v[_BARO], v[_BARO + 1], v[_BARO + 2] = abs_pressure_hpa, pressure_alt_m, temperature_c

    def update_odometry(self, time_us: int, position_ned: np.ndarray, quaternion: np.ndarray,
                        velocity_body: np.ndarray) -> None:
        e = self.estimate
        e.position_ned_m[:] = position_ned
        w, x, y, z = quaternion
        # ODOMETRY's child frame is BODY_FRD: its velocity is in body axes.
        vx, vy, vz = velocity_body
        odometry_kernel(float(w), float(x), float(y), float(z), float(vx), float(vy), float(vz),
                        e.quaternion, e.body_to_ned, e.velocity_ned_m_s, e.euler_rad)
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
        accel_ned_kernel(e.body_to_ned, e.specific_force_body_m_s2, GRAVITY_NED_M_S2, e.accel_ned_m_s2)
        return e

    def ingest(self, time_us: int, raw: np.ndarray, fields: SensorFields, have_odometry: bool, rpm_rows: int) -> None:
        """A decoded datagram with HIL_SENSOR (and ODOMETRY, RAW_RPM) for a new step, in one call:
        the same estimate as update_imu, update_baro, update_odometry, update_rotor_speed and
        finish_step in turn."""
        e = self.estimate
        stamp = ingest_kernel(raw, fields.array, have_odometry, rpm_rows, e.values, GRAVITY_NED_M_S2)
        e.time_us = time_us
        self.note_fields(time_us, int(raw[fields.array[8]]))
        if have_odometry:
            e.last_odometry_us = time_us
        if stamp:
            e.last_rpm_us = time_us

    @property
    def body_to_ned(self) -> np.ndarray:
        return self.estimate.body_to_ned


def warm_up() -> None:
    """Load the estimator's kernels (numba cache, or compile) before the first control step."""
    est = Estimator()
    est.update_odometry(0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    est.finish_step()
    raw = np.zeros(64)
    raw[14] = 1.0  # a unit quaternion where the fake layout below puts ODOMETRY's q
    raw[40] = FIELDS_ALL
    ingest_kernel(raw, np.array([0, 3, 6, 10, 14, 18, 30, 2, 40], dtype=np.int64), True, 1, est.estimate.values,
                  GRAVITY_NED_M_S2)
