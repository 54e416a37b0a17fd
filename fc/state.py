"""Data passed between the FC's parts: what the vehicle knows (estimate) and what it should do
(reference). Units in the names; NED inertial frame, FRD body frame.

Both live in float64 signal buses (`sitl_common.records`): their vectors are views of one
contiguous array that the compiled kernels write in place and the log encodes as it is, so a
step allocates nothing and gathers nothing. The declarations below (`ESTIMATE`, `REFERENCE`) are
the one place their fields are listed: the log record /fc/control includes them unchanged.
"""

from __future__ import annotations

import numpy as np

from sitl_common.records import Bus, Field, Group, Record

ESTIMATE = Group("estimate", "intsmc_sitl/Estimate", (
    Field("position_ned_m", "float32", 3, "m", "P, from ODOMETRY"),
    Field("velocity_ned_m_s", "float32", 3, "m/s", "V = L_IB v_body"),
    Field("euler_rad", "float32", 3, "rad", "roll φ, pitch θ, yaw ψ (ZYX)"),
    Field("rate_body_rad_s", "float32", 3, "rad/s", "Ω, gyro"),
    Field("specific_force_body_m_s2", "float32", 3, "m/s^2", "f, accelerometer"),
    Field("accel_ned_m_s2", "float32", 3, "m/s^2", "measured P̈ = L_IB f + g"),
    Field("rotor_speed_rad_s", "float32", 4, "rad/s", "ω, RAW_RPM"),
), doc="The state the controllers use, read out of the plant's sensor messages each step.")

# Not logged (the attitude is in euler_rad; L_IB is derived): the estimator's other outputs.
_ESTIMATE_INTERNAL = Group("estimate_internal", "intsmc_sitl/EstimateInternal", (
    Field("quaternion", "float64", 4, "", "w, x, y, z"),
    Field("body_to_ned", "float64", 9, "", "L_IB, row-major"),
    Field("abs_pressure_hpa", "float64", 1, "hPa"),
    Field("pressure_alt_m", "float64", 1, "m"),
    Field("temperature_c", "float64", 1, "degC"),
))

REFERENCE = Group("reference", "intsmc_sitl/Reference", (
    Field("position_ned_m", "float32", 3, "m", "P_r"),
    Field("velocity_ned_m_s", "float32", 3, "m/s", "V_r = Ṗ_r"),
    Field("accel_ned_m_s2", "float32", 3, "m/s^2", "A_r = P̈_r (NTSMC's ÿ_r)"),
    Field("yaw_rad", "float32", 1, "rad", "ψ_r"),
    Field("yaw_rate_rad_s", "float32", 1, "rad/s", "ψ̇_r"),
    Field("yaw_accel_rad_s2", "float32", 1, "rad/s^2", "ψ̈_r"),
    Field("attitude_mode", "uint8", 1, "", "what the cascade's outer loop does (ATTITUDE_MODE_*): 0 tracks "
          "P_r; 1 is bypassed by an attitude-and-thrust setpoint; 2 holds altitude only under a commanded attitude"),
    Field("roll_rad", "float32", 1, "rad", "φ of an attitude setpoint (modes 1, 2)"),
    Field("pitch_rad", "float32", 1, "rad", "θ of an attitude setpoint (modes 1, 2)"),
    Field("thrust_per_mass_m_s2", "float32", 1, "m/s^2", "T/m of an attitude setpoint (mode 1)"),
), doc="What the cascade tracks: P, V, A (continuous) and ψ, or an attitude setpoint with its thrust.")

# Reference.attitude_mode: who makes the inner loop's attitude and thrust command.
ATTITUDE_MODE_POSITION = 0  # the outer loop, from P_r, V_r, A_r (Eq. (7)/(14) then Eq. (34))
ATTITUDE_MODE_ATTITUDE = 1  # an attitude setpoint (φ, θ; ψ_r) with its thrust T/m: no outer loop
ATTITUDE_MODE_ALTITUDE = 2  # φ, θ commanded, T/m from the outer loop's vertical channel (Altitude mode)

_ESTIMATE_RECORD = Record("intsmc_sitl/EstimateBus", [ESTIMATE, _ESTIMATE_INTERNAL])
ESTIMATE_GROUPS = (ESTIMATE, _ESTIMATE_INTERNAL)  # the bus, in order (for a composed signal vector)
_PRESSURE = _ESTIMATE_RECORD.span("estimate_internal.abs_pressure_hpa").start
_PRESSURE_ALT = _ESTIMATE_RECORD.span("estimate_internal.pressure_alt_m").start
_TEMPERATURE = _ESTIMATE_RECORD.span("estimate_internal.temperature_c").start
_REFERENCE_RECORD = Record("intsmc_sitl/ReferenceBus", [REFERENCE])
_ESTIMATE_VECTORS = ("position_ned_m", "velocity_ned_m_s", "euler_rad", "rate_body_rad_s",
                     "specific_force_body_m_s2", "accel_ned_m_s2", "rotor_speed_rad_s")


class Estimate:
    """The state the controllers use, built from HIL_SENSOR, ODOMETRY and RAW_RPM each step.

    `values` is the bus (ESTIMATE's fields, then the quaternion and L_IB); every vector attribute
    is a view of it. The health times say when each source was last received (µs, −1 = never).
    """

    __slots__ = ("values", "position_ned_m", "velocity_ned_m_s", "euler_rad", "rate_body_rad_s",
                 "specific_force_body_m_s2", "accel_ned_m_s2", "rotor_speed_rad_s", "quaternion", "body_to_ned",
                 "time_us", "last_imu_us", "last_odometry_us", "last_rpm_us", "last_gps_us", "gps_fix_type",
                 "lat_deg", "lon_deg", "alt_amsl_m")

    RECORD = _ESTIMATE_RECORD

    def __init__(self, values: np.ndarray | None = None, *, time_us: int = 0, last_imu_us: int = -1,
                 last_odometry_us: int = -1, last_rpm_us: int = -1, last_gps_us: int = -1,
                 gps_fix_type: int = 0, lat_deg: float = 0.0, lon_deg: float = 0.0, alt_amsl_m: float = 0.0,
                 abs_pressure_hpa: float = 0.0, pressure_alt_m: float = 0.0, temperature_c: float = 15.0,
                 **vectors: np.ndarray) -> None:
        """`values`: the bus vector to view (default: a fresh one), initialised here; `vectors`:
        initial values of the vector fields by name (position_ned_m=..., quaternion=...)."""
        bus = Bus(_ESTIMATE_RECORD, np.zeros(_ESTIMATE_RECORD.slots) if values is None else values)
        self.values = bus.values
        for name in _ESTIMATE_VECTORS:
            setattr(self, name, bus.view(f"estimate.{name}"))
        self.quaternion = bus.view("estimate_internal.quaternion")
        self.body_to_ned = bus.view("estimate_internal.body_to_ned").reshape(3, 3)
        self.quaternion[:] = (1.0, 0.0, 0.0, 0.0)
        self.body_to_ned[:] = np.eye(3)
        self.values[_PRESSURE] = abs_pressure_hpa
        self.values[_PRESSURE_ALT] = pressure_alt_m
        self.values[_TEMPERATURE] = temperature_c
        for name, vector in vectors.items():
            if name not in _ESTIMATE_VECTORS + ("quaternion", "body_to_ned"):
                raise TypeError(f"Estimate has no vector field {name!r}")
            getattr(self, name)[...] = vector
        self.time_us = time_us
        self.last_imu_us = last_imu_us
        self.last_odometry_us = last_odometry_us
        self.last_rpm_us = last_rpm_us
        self.last_gps_us = last_gps_us
        self.gps_fix_type = gps_fix_type
        self.lat_deg = lat_deg
        self.lon_deg = lon_deg
        self.alt_amsl_m = alt_amsl_m

    @property
    def abs_pressure_hpa(self) -> float:
        return float(self.values[_PRESSURE])

    @property
    def pressure_alt_m(self) -> float:
        return float(self.values[_PRESSURE_ALT])

    @property
    def temperature_c(self) -> float:
        return float(self.values[_TEMPERATURE])

    @property
    def logged(self) -> np.ndarray:
        """The slots of the ESTIMATE group (what /fc/control records)."""
        return self.values[_ESTIMATE_RECORD.span("estimate")]

    def valid(self, now_us: int, max_age_us: int = 100_000) -> bool:
        """IMU, odometry and rotor speeds all fresh: the controllers can run."""
        return (0 <= self.last_imu_us and now_us - self.last_imu_us <= max_age_us
                and 0 <= self.last_odometry_us and now_us - self.last_odometry_us <= max_age_us
                and 0 <= self.last_rpm_us and now_us - self.last_rpm_us <= max_age_us)


_YAW = _REFERENCE_RECORD.span("reference.yaw_rad").start
_YAW_RATE = _REFERENCE_RECORD.span("reference.yaw_rate_rad_s").start
_YAW_ACCEL = _REFERENCE_RECORD.span("reference.yaw_accel_rad_s2").start
_ATT_MODE = _REFERENCE_RECORD.span("reference.attitude_mode").start
assert _REFERENCE_RECORD.span("reference.thrust_per_mass_m_s2").stop == _ATT_MODE + 4  # mode, φ, θ, T/m


class Reference:
    """What the outer loop tracks: P_r, V_r = Ṗ_r, A_r = P̈_r (NTSMC needs ÿ_r) and the
    heading ψ_r with its first two derivatives (the inner loop needs η̇_r, η̈_r). Always
    continuous in P, V and A (each flight mode's reference generator guarantees it).
    `attitude_mode` says whether the outer loop makes the inner loop's attitude and thrust
    command from them (0, the paper's cascade) or an attitude setpoint does (1: offboard attitude
    and body-rate setpoints; 2: Altitude mode, the outer loop keeping only the vertical channel).

    `values` is the REFERENCE bus; the vectors are views of it and the heading terms are slots.
    """

    __slots__ = ("values", "position_ned_m", "velocity_ned_m_s", "accel_ned_m_s2")

    RECORD = _REFERENCE_RECORD

    def __init__(self, values: np.ndarray | None = None, *, position_ned_m: np.ndarray | None = None,
                 velocity_ned_m_s: np.ndarray | None = None, accel_ned_m_s2: np.ndarray | None = None,
                 yaw_rad: float = 0.0, yaw_rate_rad_s: float = 0.0, yaw_accel_rad_s2: float = 0.0) -> None:
        bus = Bus(_REFERENCE_RECORD, np.zeros(_REFERENCE_RECORD.slots) if values is None else values)
        self.values = bus.values
        self.position_ned_m = bus.view("reference.position_ned_m")
        self.velocity_ned_m_s = bus.view("reference.velocity_ned_m_s")
        self.accel_ned_m_s2 = bus.view("reference.accel_ned_m_s2")
        for view, given in ((self.position_ned_m, position_ned_m), (self.velocity_ned_m_s, velocity_ned_m_s),
                            (self.accel_ned_m_s2, accel_ned_m_s2)):
            if given is not None:
                view[:] = given
        self.set_yaw(yaw_rad, yaw_rate_rad_s, yaw_accel_rad_s2)

    @property
    def yaw_rad(self) -> float:
        return float(self.values[_YAW])

    @yaw_rad.setter
    def yaw_rad(self, value: float) -> None:
        self.values[_YAW] = value

    @property
    def yaw_rate_rad_s(self) -> float:
        return float(self.values[_YAW_RATE])

    @yaw_rate_rad_s.setter
    def yaw_rate_rad_s(self, value: float) -> None:
        self.values[_YAW_RATE] = value

    @property
    def yaw_accel_rad_s2(self) -> float:
        return float(self.values[_YAW_ACCEL])

    @yaw_accel_rad_s2.setter
    def yaw_accel_rad_s2(self, value: float) -> None:
        self.values[_YAW_ACCEL] = value

    def set_yaw(self, yaw_rad: float, yaw_rate_rad_s: float, yaw_accel_rad_s2: float) -> None:
        values = self.values
        values[_YAW] = yaw_rad
        values[_YAW_RATE] = yaw_rate_rad_s
        values[_YAW_ACCEL] = yaw_accel_rad_s2

    @property
    def attitude_mode(self) -> int:
        return int(self.values[_ATT_MODE])

    def set_attitude(self, mode: int, roll_rad: float = 0.0, pitch_rad: float = 0.0,
                     thrust_per_mass_m_s2: float = 0.0) -> None:
        """An attitude setpoint for the cascade (ATTITUDE_MODE_*); ATTITUDE_MODE_POSITION with
        no angles gives the outer loop back its job."""
        values = self.values
        values[_ATT_MODE] = mode
        values[_ATT_MODE + 1] = roll_rad
        values[_ATT_MODE + 2] = pitch_rad
        values[_ATT_MODE + 3] = thrust_per_mass_m_s2

    @property
    def attitude_vector(self) -> np.ndarray:
        """The setpoint as the kernels read it: a view of (mode, φ, θ, T/m)."""
        return self.values[_ATT_MODE:_ATT_MODE + 4]

    @property
    def attitude_setpoint(self) -> tuple[float, float, float]:
        """(φ, θ, T/m) of the attitude setpoint in force (meaningful in modes 1 and 2)."""
        values = self.values
        return float(values[_ATT_MODE + 1]), float(values[_ATT_MODE + 2]), float(values[_ATT_MODE + 3])

    def copy_from(self, other: Reference) -> None:
        self.values[:] = other.values
