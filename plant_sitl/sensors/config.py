"""Configuration of the simulated sensors (frozen dataclasses, SI units + degrees).

Defaults are noise-free with zero latency, as in the paper (§4: "control and sensor sampling
500 Hz", no sensor noise modelled). Every noise figure is the standard deviation of one sample
(discrete white noise at the rate the sensor is sampled), not a spectral density.

Home location — **choice**: PX4's default SITL home (PX4_HOME_LAT/LON/ALT of PX4's Gazebo and
jMAVSim set-ups: 47.397742 °N, 8.545594 °E, 488 m AMSL, Zürich-Irchel). Reasons: (1) the stack
speaks PX4's simulator protocol, and QGroundControl, MAVSDK examples and PX4 logs people compare
with all use this home; (2) a published World Magnetic Model value for this place exists in a
simulator's source (RotorS, below); (3) a non-zero AMSL altitude exercises the AMSL ↔ local
altitude conversions in barometer and GPS — a mix-up would be invisible at Delft's 0 m.

Magnetic field: the WMM value that ETH's RotorS simulator ships for Zürich (47.3667 °N,
8.5500 °E, 500 m, WGS-84; rotors_gazebo_plugins/gazebo_mavlink_interface.h: N 0.21475 G,
E 0.00797 G, D 0.42817 G), 3.5 km from the home above. |B| = 0.479 G, inclination 63.3°,
declination +2.1° (that model's epoch, ~2015; WMM2025 gives about +3.3° today). Only physical
consistency matters here: the magnetometer reads L_IBᵀ B_ned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Sequence

# PX4's default SITL home (see module docstring).
HOME_LAT_DEG: float = 47.397742
HOME_LON_DEG: float = 8.545594
HOME_ALT_AMSL_M: float = 488.0
# WMM field at the home, NED, gauss (RotorS' Zürich reference, see module docstring).
HOME_FIELD_NED_GAUSS: tuple[float, float, float] = (0.21475, 0.00797, 0.42817)

# Thresholds PX4's EKF2 applies before it uses GPS (EKF2_REQ_EPH = 3 m, EKF2_REQ_EPV = 5 m):
# the default reported accuracies sit well inside them so a noise-free receiver is accepted.
_DEFAULT_EPH_M = 0.3
_DEFAULT_EPV_M = 0.4


def _is_real(value: object) -> bool:
    # bool is an Integral in Python; a flag passed as a noise level is a bug, not 1.0.
    return isinstance(value, Real) and not isinstance(value, bool)


def _is_int(value: object) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _check_std(owner: str, name: str, value: float) -> None:
    if not (_is_real(value) and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


def _check_finite(owner: str, name: str, value: float) -> None:
    if not (_is_real(value) and math.isfinite(value)):
        raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")


def _as_vec3(owner: str, name: str, value: Sequence[float]) -> tuple[float, float, float]:
    try:
        items = tuple(float(v) for v in value)
    except TypeError as exc:  # not iterable
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}") from exc
    if len(items) != 3 or not all(math.isfinite(v) for v in items):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    return items  # type: ignore[return-value]


def _check_rate(owner: str, name: str, value: float | None, allow_none: bool) -> None:
    if value is None and allow_none:
        return
    if not (_is_real(value) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{owner}.{name} must be a finite rate > 0 Hz, got {value!r}")


@dataclass(frozen=True)
class ImuConfig:
    """Accelerometer and gyroscope: truth + constant bias + white noise, every step.

    The accelerometer measures the specific force the physics provides, f = L_IBᵀ (V̇ − g).
    """

    accel_noise_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.0
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_std("ImuConfig", "accel_noise_m_s2", self.accel_noise_m_s2)
        _check_std("ImuConfig", "gyro_noise_rad_s", self.gyro_noise_rad_s)
        object.__setattr__(self, "accel_bias_m_s2", _as_vec3("ImuConfig", "accel_bias_m_s2", self.accel_bias_m_s2))
        object.__setattr__(self, "gyro_bias_rad_s", _as_vec3("ImuConfig", "gyro_bias_rad_s", self.gyro_bias_rad_s))


@dataclass(frozen=True)
class MagConfig:
    """Magnetometer: L_IBᵀ B_ned + constant (hard-iron) bias + white noise, every step."""

    field_ned_gauss: tuple[float, float, float] = HOME_FIELD_NED_GAUSS
    noise_gauss: float = 0.0
    bias_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "field_ned_gauss", _as_vec3("MagConfig", "field_ned_gauss", self.field_ned_gauss))
        object.__setattr__(self, "bias_gauss", _as_vec3("MagConfig", "bias_gauss", self.bias_gauss))
        _check_std("MagConfig", "noise_gauss", self.noise_gauss)
        if math.hypot(self.field_ned_gauss[0], self.field_ned_gauss[1]) == 0.0:
            # Without a horizontal component the magnetometer carries no heading information.
            raise ValueError(f"MagConfig.field_ned_gauss needs a horizontal component, got {self.field_ned_gauss}")

    @property
    def declination_rad(self) -> float:
        """Angle from true north to the horizontal field, positive east (what a heading needs)."""
        return math.atan2(self.field_ned_gauss[1], self.field_ned_gauss[0])

    @property
    def inclination_rad(self) -> float:
        """Dip angle below the horizontal, positive down."""
        n, e, d = self.field_ned_gauss
        return math.atan2(d, math.hypot(n, e))


@dataclass(frozen=True)
class BaroConfig:
    """Barometer in the ISA troposphere (ISO 2533 / ICAO Doc 7488), every step.

    h = home_alt_amsl_m − z_down, p = 1013.25 (1 − 2.25577e−5 h)^5.25588 hPa
    (2.25577e−5 = L/T0 = 0.0065 K/m / 288.15 K, 5.25588 = g0 M / (R* L)), temperature
    T = 15 °C − 6.5 K/km · h. Valid in the troposphere (h < 11 km). Pressure noise and bias are
    in hPa; the reported pressure altitude is the ISA inverse of the reported pressure, so the
    two HIL_SENSOR fields stay consistent (PX4 reads abs_pressure hPa, pressure_alt m, °C).
    """

    noise_hpa: float = 0.0
    bias_hpa: float = 0.0
    home_alt_amsl_m: float = HOME_ALT_AMSL_M

    def __post_init__(self) -> None:
        _check_std("BaroConfig", "noise_hpa", self.noise_hpa)
        _check_finite("BaroConfig", "bias_hpa", self.bias_hpa)
        _check_finite("BaroConfig", "home_alt_amsl_m", self.home_alt_amsl_m)


@dataclass(frozen=True)
class GpsConfig:
    """GPS receiver: local-tangent-plane conversion around home, white noise, fix at `rate_hz`.

    Reported eph/epv are max(configured minimum, noise std): the receiver never claims to be
    better than its own noise. The HIL_GPS integer units (1e7 deg, mm, cm/s, cm) are the
    bridge's job; values here are SI and degrees.
    """

    home_lat_deg: float = HOME_LAT_DEG
    home_lon_deg: float = HOME_LON_DEG
    home_alt_amsl_m: float = HOME_ALT_AMSL_M
    rate_hz: float = 10.0
    horizontal_noise_m: float = 0.0
    vertical_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    eph_min_m: float = _DEFAULT_EPH_M
    epv_min_m: float = _DEFAULT_EPV_M
    fix_type: int = 3  # GPS_FIX_TYPE_3D_FIX (MAVLink common.xml)
    satellites: int = 10

    def __post_init__(self) -> None:
        lat = self.home_lat_deg
        if not (_is_real(lat) and math.isfinite(lat) and -90.0 < lat < 90.0):
            # At the poles the east radius (N cos φ) vanishes and longitude is undefined.
            raise ValueError(f"GpsConfig.home_lat_deg must be in (-90, 90), got {lat!r}")
        lon = self.home_lon_deg
        if not (_is_real(lon) and math.isfinite(lon) and -180.0 <= lon <= 180.0):
            raise ValueError(f"GpsConfig.home_lon_deg must be in [-180, 180], got {lon!r}")
        _check_finite("GpsConfig", "home_alt_amsl_m", self.home_alt_amsl_m)
        _check_rate("GpsConfig", "rate_hz", self.rate_hz, allow_none=False)
        for name in ("horizontal_noise_m", "vertical_noise_m", "velocity_noise_m_s", "eph_min_m", "epv_min_m"):
            _check_std("GpsConfig", name, getattr(self, name))
        if not (_is_int(self.fix_type) and 0 <= self.fix_type <= 8):
            raise ValueError(f"GpsConfig.fix_type must be a GPS_FIX_TYPE 0..8, got {self.fix_type!r}")
        if not (_is_int(self.satellites) and 0 <= self.satellites <= 255):
            raise ValueError(f"GpsConfig.satellites must be an integer 0..255, got {self.satellites!r}")


@dataclass(frozen=True)
class OdometryConfig:
    """Ground-truth odometry (ODOMETRY, frame LOCAL_NED, child BODY_FRD, like a motion capture).

    rate_hz None = every step. Attitude noise is a small random rotation about body axes
    (q ⊗ δq), so the quaternion stays unit.
    """

    rate_hz: float | None = None
    position_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    attitude_noise_rad: float = 0.0
    angular_rate_noise_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _check_rate("OdometryConfig", "rate_hz", self.rate_hz, allow_none=True)
        for name in ("position_noise_m", "velocity_noise_m_s", "attitude_noise_rad", "angular_rate_noise_rad_s"):
            _check_std("OdometryConfig", name, getattr(self, name))


@dataclass(frozen=True)
class RpmConfig:
    """Rotor speed sensor (RAW_RPM / ESC telemetry source): truth + white noise, clipped at 0."""

    noise_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _check_std("RpmConfig", "noise_rad_s", self.noise_rad_s)


@dataclass(frozen=True)
class SensorConfig:
    """All sensors. latency_s delays every reading by a whole number of steps (checked against
    the step in `SensorSuite`); seed drives the one noise generator (PCG64)."""

    seed: int = 0
    latency_s: float = 0.0
    imu: ImuConfig = field(default_factory=ImuConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    baro: BaroConfig = field(default_factory=BaroConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    rpm: RpmConfig = field(default_factory=RpmConfig)

    def __post_init__(self) -> None:
        if not _is_int(self.seed) or self.seed < 0:
            raise ValueError(f"SensorConfig.seed must be an integer >= 0, got {self.seed!r}")
        _check_std("SensorConfig", "latency_s", self.latency_s)
        if self.baro.home_alt_amsl_m != self.gps.home_alt_amsl_m:
            # One vehicle, one home: barometric and GPS altitude must agree on the ground.
            raise ValueError(
                "BaroConfig.home_alt_amsl_m and GpsConfig.home_alt_amsl_m must be equal, got "
                f"{self.baro.home_alt_amsl_m} and {self.gps.home_alt_amsl_m}"
            )

    @property
    def noise_free(self) -> bool:
        """True when no sensor draws noise (biases may still be set)."""
        stds = (
            self.imu.accel_noise_m_s2, self.imu.gyro_noise_rad_s, self.mag.noise_gauss, self.baro.noise_hpa,
            self.gps.horizontal_noise_m, self.gps.vertical_noise_m, self.gps.velocity_noise_m_s,
            self.odometry.position_noise_m, self.odometry.velocity_noise_m_s, self.odometry.attitude_noise_rad,
            self.odometry.angular_rate_noise_rad_s, self.rpm.noise_rad_s,
        )
        return all(s == 0.0 for s in stds)
