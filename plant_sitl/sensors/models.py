"""Sensor models: ground truth in, what PX4's simulator interface carries out (no encoding).

One `SensorSuite.sample()` per physics step turns the truth into IMU, magnetometer, barometer,
GPS, odometry and rotor-speed readings. It runs in the plant's hot loop (≈80 µs budget for a
whole 2 ms step), so:
- all arithmetic is one numba kernel writing one flat row of a preallocated ring buffer;
- Gaussian noise comes from blocks pre-drawn by `numpy.random.Generator(PCG64(seed))`, one
  fixed column per channel, so switching one sensor's noise on does not change another's;
- readings are views into the ring (no allocation per step). A `SensorReadings` object is valid
  until the next `sample()`; call `.copy()` to keep it.

Frames (docs/plant.md, "Frames"): NED inertial, FRD body, quaternion (w, x, y, z) body →
NED, L_IB = quat_to_dcm(q) from sitl_common.rotations (compiled here, not re-implemented).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from plant_sitl.sensors.config import SensorConfig
from sitl_common.geodesy import LocalTangentPlane, wgs84_radii_m  # noqa: F401 (re-exported)
from sitl_common.jit import jit
from sitl_common.rotations import quat_multiply, quat_to_dcm

# The project's one numba configuration (sitl_common/jit.py): cached, exact IEEE maths.
_jit = jit
_quat_to_dcm = jit(quat_to_dcm)
_quat_multiply = jit(quat_multiply)

# ---------------------------------------------------------------------------- truth layout
# The first 17 entries are the physics state order (p, v, q, Ω, ω), so the plant can copy its
# state vector in one slice; then specific force and time.
TRUTH_POSITION = slice(0, 3)
TRUTH_VELOCITY = slice(3, 6)
TRUTH_QUATERNION = slice(6, 10)
TRUTH_RATE = slice(10, 13)
TRUTH_ROTOR_SPEED = slice(13, 17)
TRUTH_SPECIFIC_FORCE = slice(17, 20)
TRUTH_TIME = 20
TRUTH_SIZE = 21

# ---------------------------------------------------------------------------- reading row
_R_TIME = 0
_R_ACCEL = 1  # 3
_R_GYRO = 4  # 3
_R_MAG = 7  # 3
_R_PRESSURE = 10
_R_PRESSURE_ALT = 11
_R_TEMPERATURE = 12
_R_LAT = 13
_R_LON = 14
_R_ALT = 15
_R_GPS_VEL = 16  # 3
_R_ODO_POS = 19  # 3
_R_ODO_QUAT = 22  # 4
_R_ODO_VEL = 26  # 3
_R_ODO_RATE = 29  # 3
_R_RPM = 32  # 4
_ROW_SIZE = 36
# The same layout, public: indices into `SensorReadings.tolist()` (the bridge's hot path).
# ODOMETRY's fields follow each other in its wire order: position, quaternion, velocity, rates.
assert (_R_ODO_POS + 3, _R_ODO_QUAT + 4, _R_ODO_VEL + 3) == (_R_ODO_QUAT, _R_ODO_VEL, _R_ODO_RATE)
READING_TIME, READING_ACCEL, READING_GYRO, READING_MAG = _R_TIME, _R_ACCEL, _R_GYRO, _R_MAG
READING_PRESSURE, READING_PRESSURE_ALT, READING_TEMPERATURE = _R_PRESSURE, _R_PRESSURE_ALT, _R_TEMPERATURE
READING_LAT, READING_LON, READING_ALT, READING_GPS_VEL = _R_LAT, _R_LON, _R_ALT, _R_GPS_VEL
READING_ODO_POS, READING_ODO_QUAT, READING_ODO_VEL, READING_ODO_RATE = _R_ODO_POS, _R_ODO_QUAT, _R_ODO_VEL, _R_ODO_RATE
READING_RPM, READING_SIZE = _R_RPM, _ROW_SIZE
# Which parts of HIL_SENSOR a reading updates (`SensorReadings.updated`; the bridge maps them
# to fields_updated bits). A fault-free reading updates all; sensors/faults.py clears some.
UPDATED_ACCEL, UPDATED_GYRO, UPDATED_MAG, UPDATED_BARO = 1, 2, 4, 8
UPDATED_ALL = 15

# ---------------------------------------------------------------------------- noise columns
_N_ACCEL = 0  # 3
_N_GYRO = 3  # 3
_N_MAG = 6  # 3
_N_BARO = 9
_N_GPS_POS = 10  # 3 (north, east: horizontal σ; down: vertical σ)
_N_GPS_VEL = 13  # 3
_N_ODO_POS = 16  # 3
_N_ODO_VEL = 19  # 3
_N_ODO_ATT = 22  # 3
_N_ODO_RATE = 25  # 3
_N_RPM = 28  # 4
_NOISE_SIZE = 32
# 256 steps × 32 normals ≈ 40 µs to draw every 0.5 s of simulated time (≈0.2 µs per step).
_NOISE_BLOCK_STEPS = 256

# ---------------------------------------------------------------------------- parameters
_P_MAG_NED = 0  # 3
_P_ACCEL_BIAS = 3  # 3
_P_GYRO_BIAS = 6  # 3
_P_MAG_BIAS = 9  # 3
_P_BARO_BIAS = 12
_P_HOME_LAT_RAD = 13
_P_HOME_LON_RAD = 14
_P_HOME_ALT = 15
_P_NORTH_RADIUS = 16  # M(φ0) + h0: metres of northing per radian of latitude
_P_EAST_RADIUS = 17  # (N(φ0) + h0) cos φ0: metres of easting per radian of longitude
_P_STD = 18  # _NOISE_SIZE noise standard deviations, one per noise column
_PARAM_SIZE = _P_STD + _NOISE_SIZE

# ISA troposphere (ISO 2533:1975; the form PX4 and most autopilots use for baro altitude).
ISA_SEA_LEVEL_HPA = 1013.25
_ISA_L_OVER_T0_PER_M = 2.25577e-5  # 0.0065 K/m / 288.15 K
_ISA_EXPONENT = 5.25588  # g0 M / (R* L)
_ISA_T0_C = 15.0
_ISA_LAPSE_C_PER_M = 0.0065

# WGS-84 ellipsoid (NIMA TR8350.2).


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure at a geopotential altitude (troposphere)."""
    return ISA_SEA_LEVEL_HPA * (1.0 - _ISA_L_OVER_T0_PER_M * alt_amsl_m) ** _ISA_EXPONENT


def isa_altitude_m(pressure_hpa: float) -> float:
    """Inverse of `isa_pressure_hpa`: pressure altitude."""
    return (1.0 - (pressure_hpa / ISA_SEA_LEVEL_HPA) ** (1.0 / _ISA_EXPONENT)) / _ISA_L_OVER_T0_PER_M


@_jit
def compute_row(truth: np.ndarray, noise: np.ndarray, noise_index: int, par: np.ndarray,
                 ring: np.ndarray, slot: int) -> None:
    """Fill ring[slot] with every sensor's reading of `truth` (layouts above)."""
    n = noise[noise_index]
    row = ring[slot]
    std = par[_P_STD:]
    dcm = _quat_to_dcm(truth[6:10])
    row[_R_TIME] = truth[TRUTH_TIME]
    for i in range(3):
        # IMU: the accelerometer senses specific force, the gyro body rates (both in FRD).
        row[_R_ACCEL + i] = truth[17 + i] + par[_P_ACCEL_BIAS + i] + std[_N_ACCEL + i] * n[_N_ACCEL + i]
        row[_R_GYRO + i] = truth[10 + i] + par[_P_GYRO_BIAS + i] + std[_N_GYRO + i] * n[_N_GYRO + i]
        # Magnetometer: (L_IBᵀ B_ned)_i = Σ_j L_IB[j, i] B_j.
        mag = dcm[0, i] * par[_P_MAG_NED] + dcm[1, i] * par[_P_MAG_NED + 1] + dcm[2, i] * par[_P_MAG_NED + 2]
        row[_R_MAG + i] = mag + par[_P_MAG_BIAS + i] + std[_N_MAG + i] * n[_N_MAG + i]
        # Odometry: ODOMETRY with child_frame_id BODY_FRD carries velocity in body axes, L_IBᵀ V.
        vel_body = dcm[0, i] * truth[3] + dcm[1, i] * truth[4] + dcm[2, i] * truth[5]
        row[_R_ODO_VEL + i] = vel_body + std[_N_ODO_VEL + i] * n[_N_ODO_VEL + i]
        row[_R_ODO_POS + i] = truth[i] + std[_N_ODO_POS + i] * n[_N_ODO_POS + i]
        row[_R_ODO_RATE + i] = truth[10 + i] + std[_N_ODO_RATE + i] * n[_N_ODO_RATE + i]
        row[_R_GPS_VEL + i] = truth[3 + i] + std[_N_GPS_VEL + i] * n[_N_GPS_VEL + i]

    # Barometer (ISA troposphere), altitude above mean sea level from the NED down coordinate.
    alt_m = par[_P_HOME_ALT] - truth[2]
    pressure_error = par[_P_BARO_BIAS] + std[_N_BARO] * n[_N_BARO]
    pressure = ISA_SEA_LEVEL_HPA * (1.0 - _ISA_L_OVER_T0_PER_M * alt_m) ** _ISA_EXPONENT + pressure_error
    row[_R_PRESSURE] = pressure
    if pressure_error == 0.0:
        row[_R_PRESSURE_ALT] = alt_m  # exact, not a round trip through two powers
    else:
        row[_R_PRESSURE_ALT] = (1.0 - (pressure / ISA_SEA_LEVEL_HPA) ** (1.0 / _ISA_EXPONENT)) / _ISA_L_OVER_T0_PER_M
    row[_R_TEMPERATURE] = _ISA_T0_C - _ISA_LAPSE_C_PER_M * alt_m

    # GPS: local tangent plane around home with WGS-84 radii of curvature at the home latitude.
    north = truth[0] + std[_N_GPS_POS] * n[_N_GPS_POS]
    east = truth[1] + std[_N_GPS_POS + 1] * n[_N_GPS_POS + 1]
    down = truth[2] + std[_N_GPS_POS + 2] * n[_N_GPS_POS + 2]
    row[_R_LAT] = math.degrees(par[_P_HOME_LAT_RAD] + north / par[_P_NORTH_RADIUS])
    row[_R_LON] = math.degrees(par[_P_HOME_LON_RAD] + east / par[_P_EAST_RADIUS])
    row[_R_ALT] = par[_P_HOME_ALT] - down

    # Odometry attitude: q ⊗ δq, δq a small body-axis rotation (exactly q when noise is off).
    half = np.empty(4)
    hx = 0.5 * std[_N_ODO_ATT] * n[_N_ODO_ATT]
    hy = 0.5 * std[_N_ODO_ATT + 1] * n[_N_ODO_ATT + 1]
    hz = 0.5 * std[_N_ODO_ATT + 2] * n[_N_ODO_ATT + 2]
    inv_norm = 1.0 / math.sqrt(1.0 + hx * hx + hy * hy + hz * hz)
    half[0] = inv_norm
    half[1] = hx * inv_norm
    half[2] = hy * inv_norm
    half[3] = hz * inv_norm
    q_out = _quat_multiply(truth[6:10], half)
    for i in range(4):
        row[_R_ODO_QUAT + i] = q_out[i]
        # A tachometer reports a magnitude: noise cannot make a rotor speed negative.
        row[_R_RPM + i] = max(0.0, truth[13 + i] + std[_N_RPM + i] * n[_N_RPM + i])


@dataclass(frozen=True)
class GroundTruth:
    """One step of truth from the physics (convenience form; the hot path passes the
    `TRUTH_SIZE` vector directly). Fields become read-only views into `vector`."""

    time_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    quaternion: np.ndarray  # (w, x, y, z), body → NED
    angular_rate_body_rad_s: np.ndarray
    specific_force_body_m_s2: np.ndarray  # f = L_IBᵀ (V̇ − g); level at rest: (0, 0, −g)
    rotor_speeds_rad_s: np.ndarray
    vector: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        vec = np.empty(TRUTH_SIZE)
        for name, where, size in (
            ("position_ned_m", TRUTH_POSITION, 3),
            ("velocity_ned_m_s", TRUTH_VELOCITY, 3),
            ("quaternion", TRUTH_QUATERNION, 4),
            ("angular_rate_body_rad_s", TRUTH_RATE, 3),
            ("specific_force_body_m_s2", TRUTH_SPECIFIC_FORCE, 3),
            ("rotor_speeds_rad_s", TRUTH_ROTOR_SPEED, 4),
        ):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (size,):
                raise ValueError(f"GroundTruth.{name} must have shape ({size},), got {value.shape}")
            vec[where] = value
        vec[TRUTH_TIME] = self.time_s
        vec.flags.writeable = False
        object.__setattr__(self, "vector", vec)
        for name, where in (
            ("position_ned_m", TRUTH_POSITION), ("velocity_ned_m_s", TRUTH_VELOCITY),
            ("quaternion", TRUTH_QUATERNION), ("angular_rate_body_rad_s", TRUTH_RATE),
            ("specific_force_body_m_s2", TRUTH_SPECIFIC_FORCE), ("rotor_speeds_rad_s", TRUTH_ROTOR_SPEED),
        ):
            object.__setattr__(self, name, vec[where])

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> "GroundTruth":
        v = np.asarray(vector, dtype=float)
        if v.shape != (TRUTH_SIZE,):
            raise ValueError(f"truth vector must have shape ({TRUTH_SIZE},), got {v.shape}")
        return cls(float(v[TRUTH_TIME]), v[TRUTH_POSITION], v[TRUTH_VELOCITY], v[TRUTH_QUATERNION],
                   v[TRUTH_RATE], v[TRUTH_SPECIFIC_FORCE], v[TRUTH_ROTOR_SPEED])


def _view(row: np.ndarray, start: int, size: int) -> np.ndarray:
    v = row[start:start + size]
    v.flags.writeable = False  # consumers read; only the kernel writes (through the ring)
    return v


class GpsReading:
    """One GPS fix (SI + degrees; HIL_GPS integer scaling is the bridge's job)."""

    __slots__ = ("_row", "vel_ned_m_s", "fix_type", "eph_m", "epv_m", "satellites")

    def __init__(self, row: np.ndarray, fix_type: int, eph_m: float, epv_m: float, satellites: int) -> None:
        self._row = row
        self.vel_ned_m_s = _view(row, _R_GPS_VEL, 3)
        self.fix_type = fix_type
        self.eph_m = eph_m
        self.epv_m = epv_m
        self.satellites = satellites

    @property
    def lat_deg(self) -> float:
        return float(self._row[_R_LAT])

    @property
    def lon_deg(self) -> float:
        return float(self._row[_R_LON])

    @property
    def alt_amsl_m(self) -> float:
        return float(self._row[_R_ALT])


class OdometryReading:
    """ODOMETRY content: frame LOCAL_NED, child BODY_FRD (velocity in body axes)."""

    __slots__ = ("position_ned_m", "quaternion", "velocity_body_frd_m_s", "angular_rate_body_rad_s")

    def __init__(self, row: np.ndarray) -> None:
        self.position_ned_m = _view(row, _R_ODO_POS, 3)
        self.quaternion = _view(row, _R_ODO_QUAT, 4)
        self.velocity_body_frd_m_s = _view(row, _R_ODO_VEL, 3)
        self.angular_rate_body_rad_s = _view(row, _R_ODO_RATE, 3)


class SensorReadings:
    """Every sensor's reading for one step. Arrays are read-only views into the suite's ring
    buffer: valid until the next `SensorSuite.sample()`; `.copy()` keeps one.

    `step_index` is the output step (the bridge's step count); `time_s` is the truth time the
    data belongs to (earlier than the current step by the latency). `gps` / `odometry` are None
    on steps where they are not due (or not sent: a GPS or VIO fault); `updated` says which
    HIL_SENSOR parts carry new data (UPDATED_* bits; all unless a fault is set).
    """

    __slots__ = ("_row", "step_index", "gps_due", "odometry_due", "updated", "accel_body_m_s2", "gyro_body_rad_s",
                 "mag_body_gauss", "rotor_speeds_rad_s", "_gps", "_odometry")

    def __init__(self, row: np.ndarray, gps_constants: tuple[int, float, float, int]) -> None:
        self._row = row
        self.step_index = 0
        self.gps_due = False
        self.odometry_due = False
        self.updated = UPDATED_ALL  # the HIL_SENSOR parts sent as new data (UPDATED_* bits)
        self.accel_body_m_s2 = _view(row, _R_ACCEL, 3)
        self.gyro_body_rad_s = _view(row, _R_GYRO, 3)
        self.mag_body_gauss = _view(row, _R_MAG, 3)
        self.rotor_speeds_rad_s = _view(row, _R_RPM, 4)
        self._gps = GpsReading(row, *gps_constants)
        self._odometry = OdometryReading(row)

    @property
    def row(self) -> np.ndarray:
        """The reading row itself (READING_* layout; valid until the next sample)."""
        return self._row

    @property
    def time_s(self) -> float:
        return float(self._row[_R_TIME])

    @property
    def abs_pressure_hpa(self) -> float:
        return float(self._row[_R_PRESSURE])

    @property
    def pressure_alt_m(self) -> float:
        return float(self._row[_R_PRESSURE_ALT])

    @property
    def temperature_c(self) -> float:
        return float(self._row[_R_TEMPERATURE])

    @property
    def gps(self) -> GpsReading | None:
        return self._gps if self.gps_due else None

    @property
    def odometry(self) -> OdometryReading | None:
        return self._odometry if self.odometry_due else None

    def to_vector(self) -> np.ndarray:
        """A copy of the whole reading as one flat row (for logging or comparison)."""
        return self._row.copy()

    def tolist(self) -> list[float]:
        """The whole reading row as Python floats, indexed by the READING_* constants (one call
        instead of a numpy scalar per field: what the MAVLink bridge encodes from)."""
        return self._row.tolist()

    def copy(self) -> "SensorReadings":
        g = self._gps
        out = SensorReadings(self._row.copy(), (g.fix_type, g.eph_m, g.epv_m, g.satellites))
        out.step_index = self.step_index
        out.gps_due = self.gps_due
        out.odometry_due = self.odometry_due
        out.updated = self.updated
        return out


def _whole_steps(value_s: float, step_s: float, what: str) -> int:
    """value_s as a whole number of steps; reject what is not one (no silent rounding)."""
    steps = value_s / step_s
    rounded = round(steps)
    if abs(steps - rounded) > 1e-6 * max(1.0, steps):
        raise ValueError(
            f"{what} = {value_s} s is {steps:.4g} steps of {step_s} s; it must be a whole number of "
            f"steps (e.g. {max(rounded, 1) * step_s:.6g} s)"
        )
    return int(rounded)


class SensorSuite:
    """All sensors of the vehicle, sampled once per physics step of `step_s` seconds."""

    SENSOR_NAMES = ("imu", "mag", "baro", "rpm", "gps", "odometry")

    def __init__(self, config: SensorConfig, step_s: float) -> None:
        if not (isinstance(step_s, (int, float)) and math.isfinite(step_s) and step_s > 0.0):
            raise ValueError(f"step_s must be a finite number > 0, got {step_s!r}")
        self.config = config
        self.step_s = float(step_s)
        self.latency_steps = _whole_steps(config.latency_s, step_s, "SensorConfig.latency_s")
        periods = {name: 1 for name in self.SENSOR_NAMES}
        periods["gps"] = self._period_steps(config.gps.rate_hz, "GpsConfig.rate_hz")
        if config.odometry.rate_hz is not None:
            periods["odometry"] = self._period_steps(config.odometry.rate_hz, "OdometryConfig.rate_hz")
        self._periods = periods
        self._gps_period = periods["gps"]
        self._odometry_period = periods["odometry"]

        self._params = self._build_params(config)
        gps = config.gps
        # The GPS model's tangent plane (the kernel uses its radii from the params array).
        self.home_plane = LocalTangentPlane(gps.home_lat_deg, gps.home_lon_deg, gps.home_alt_amsl_m)
        self._noise_on = not config.noise_free
        # Noise off: one row of zeros stands in for the block (the kernel then adds exact zeros).
        self._noise = np.zeros((_NOISE_BLOCK_STEPS if self._noise_on else 1, _NOISE_SIZE))
        self._n_slots = self.latency_steps + 1
        self._ring = np.zeros((self._n_slots, _ROW_SIZE))
        gps = config.gps
        gps_constants = (gps.fix_type, max(gps.eph_min_m, gps.horizontal_noise_m),
                         max(gps.epv_min_m, gps.vertical_noise_m), gps.satellites)
        self._slots = [SensorReadings(self._ring[i], gps_constants) for i in range(self._n_slots)]
        self._truth_buffer = np.zeros(TRUTH_SIZE)
        self._rng = np.random.Generator(np.random.PCG64(config.seed))
        # The step the next sample gets and the noise row it uses (an array: the plant's
        # compiled step advances them too).
        self.counters = np.zeros(2, np.int64)
        self.reset()

    def _period_steps(self, rate_hz: float, what: str) -> int:
        if rate_hz * self.step_s > 1.0 + 1e-9:
            raise ValueError(f"{what} = {rate_hz} Hz is faster than the step rate {1.0 / self.step_s:g} Hz")
        return _whole_steps(1.0 / rate_hz, self.step_s, f"1 / {what} ({rate_hz} Hz)")

    @staticmethod
    def _build_params(config: SensorConfig) -> np.ndarray:
        p = np.zeros(_PARAM_SIZE)
        p[_P_MAG_NED:_P_MAG_NED + 3] = config.mag.field_ned_gauss
        p[_P_ACCEL_BIAS:_P_ACCEL_BIAS + 3] = config.imu.accel_bias_m_s2
        p[_P_GYRO_BIAS:_P_GYRO_BIAS + 3] = config.imu.gyro_bias_rad_s
        p[_P_MAG_BIAS:_P_MAG_BIAS + 3] = config.mag.bias_gauss
        p[_P_BARO_BIAS] = config.baro.bias_hpa
        gps = config.gps
        plane = LocalTangentPlane(gps.home_lat_deg, gps.home_lon_deg, gps.home_alt_amsl_m)
        p[_P_HOME_LAT_RAD] = math.radians(gps.home_lat_deg)
        p[_P_HOME_LON_RAD] = math.radians(gps.home_lon_deg)
        p[_P_HOME_ALT] = gps.home_alt_amsl_m  # == baro home (SensorConfig checks)
        p[_P_NORTH_RADIUS] = plane.north_radius_m
        p[_P_EAST_RADIUS] = plane.east_radius_m
        std = p[_P_STD:]
        std[_N_ACCEL:_N_ACCEL + 3] = config.imu.accel_noise_m_s2
        std[_N_GYRO:_N_GYRO + 3] = config.imu.gyro_noise_rad_s
        std[_N_MAG:_N_MAG + 3] = config.mag.noise_gauss
        std[_N_BARO] = config.baro.noise_hpa
        std[_N_GPS_POS:_N_GPS_POS + 2] = gps.horizontal_noise_m
        std[_N_GPS_POS + 2] = gps.vertical_noise_m
        std[_N_GPS_VEL:_N_GPS_VEL + 3] = gps.velocity_noise_m_s
        odo = config.odometry
        std[_N_ODO_POS:_N_ODO_POS + 3] = odo.position_noise_m
        std[_N_ODO_VEL:_N_ODO_VEL + 3] = odo.velocity_noise_m_s
        std[_N_ODO_ATT:_N_ODO_ATT + 3] = odo.attitude_noise_rad
        std[_N_ODO_RATE:_N_ODO_RATE + 3] = odo.angular_rate_noise_rad_s
        std[_N_RPM:_N_RPM + 4] = config.rpm.noise_rad_s
        return p

    def geodetic_from_ned(self, position_ned_m: np.ndarray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a NED position, noise-free, with the GPS model's
        tangent-plane conversion (for ground truth such as HIL_STATE_QUATERNION)."""
        return self.home_plane.geodetic_from_ned(position_ned_m)

    def ned_from_geodetic(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> np.ndarray:
        """Inverse of `geodetic_from_ned` (exact up to rounding)."""
        return np.array(self.home_plane.ned_from_geodetic(lat_deg, lon_deg, alt_amsl_m))

    def reset(self) -> None:
        """Back to step 0 with the seed's first noise sample: a rerun repeats exactly."""
        self._rng = np.random.Generator(np.random.PCG64(self.config.seed))
        self._noise_index = self._noise.shape[0] if self._noise_on else 0  # refill on first sample
        self._step = 0
        self._ring[:] = 0.0

    @property
    def step_index(self) -> int:
        """Index the next `sample()` will get."""
        return self._step

    def period_steps(self, name: str) -> int:
        """Steps between two readings of sensor `name` (1 = every step)."""
        try:
            return self._periods[name]
        except KeyError:
            raise ValueError(f"unknown sensor {name!r}; known: {', '.join(self.SENSOR_NAMES)}") from None

    def due(self, name: str, step_index: int) -> bool:
        """Whether sensor `name` publishes at output step `step_index` (first at step 0)."""
        if step_index < 0:
            raise ValueError(f"step_index must be >= 0, got {step_index}")
        return step_index % self.period_steps(name) == 0

    def sample(self, truth: GroundTruth | np.ndarray) -> SensorReadings:
        """Readings of this step: the sensors' view of the truth `latency_steps` steps ago (before
        that much truth exists, of the first truth). Pass a `GroundTruth` or a float64 vector in
        the TRUTH_* layout (the hot path)."""
        if isinstance(truth, GroundTruth):
            # Copy into a writable buffer: numba compiles read-only arrays as a separate type.
            vec = self._truth_buffer
            vec[:] = truth.vector
        else:
            vec = truth
        if vec.shape != (TRUTH_SIZE,):
            raise ValueError(f"truth vector must have shape ({TRUTH_SIZE},), got {vec.shape}")
        j = self.next_noise_row()
        compute_row(vec, self._noise, j, self._params, self._ring, self._step % self._n_slots)
        return self.finish_sample()

    def next_noise_row(self) -> int:
        """The noise row the next sample uses (0 without noise), drawing a new block first when
        the current one is used up. `sample` calls it; so does the plant's compiled step, which
        then computes the row itself and calls `finish_sample`."""
        if not self._noise_on:
            return 0
        j = self._noise_index
        if j == _NOISE_BLOCK_STEPS:
            self._rng.standard_normal(out=self._noise)
            self._noise_index = j = 0
        return j

    def finish_sample(self) -> SensorReadings:
        """Once the row of step `step_index` is in the ring (from `next_noise_row`'s row): on to
        the next step; returns this step's readings (latency applied)."""
        if self._noise_on:
            self._noise_index += 1
        self._step += 1
        return self.readings()

    def readings(self) -> SensorReadings:
        """The readings of the last sample (latency applied)."""
        k = self._step - 1
        n_slots = self._n_slots
        delayed = k - self.latency_steps
        out = self._slots[delayed % n_slots if delayed > 0 else 0]
        out.step_index = k
        out.gps_due = k % self._gps_period == 0
        out.odometry_due = k % self._odometry_period == 0
        return out

    @property
    def _step(self) -> int:
        return int(self.counters[0])

    @_step.setter
    def _step(self, value: int) -> None:
        self.counters[0] = value

    @property
    def _noise_index(self) -> int:
        return int(self.counters[1])

    @_noise_index.setter
    def _noise_index(self, value: int) -> None:
        self.counters[1] = value

    @property
    def noise_on(self) -> bool:
        return self._noise_on

    # The arrays the compiled step reads (views, never rebound).
    @property
    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(noise block, parameters, ring) as `compute_row` takes them."""
        return self._noise, self._params, self._ring

    @property
    def ring_slots(self) -> int:
        return self._n_slots
