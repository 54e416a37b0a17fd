"""What the FC tells the world: builders of the telemetry messages PX4 sends, and the per-link
scheduler that decides which are due (message intervals, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE).

Builders are pure functions of a `VehicleStatus` (and the static `VehicleIdentity`) returning
pymavlink message objects; the main loop packs and sends them. Times are FC (simulated) time in
µs, so a run's telemetry is deterministic.

Honesty rules (what is sent when something is not known):
* SYS_STATUS marks a sensor *present* only once its data has been seen, *healthy* only while it
  is fresh (`HealthTimeouts`); MAVSDK's health_all_ok and is_armable read exactly these bits.
* No battery is simulated: SYS_STATUS and BATTERY_STATUS carry MAVLink's "unknown" values
  (voltage UINT16_MAX, current −1, remaining −1), which QGC shows as "--" and MAVSDK as NaN.
* HOME_POSITION and GLOBAL_POSITION_INT are not sent before there is a home / a global origin
  (lat = lon = 0 would be a position in the Gulf of Guinea, and QGC ignores it anyway).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from fc.state import Estimate
from fc.vehicle.modes import FlightMode, PX4MainMode
from sitl_common.geodesy import LocalTangentPlane
from sitl_common.mavlink_frames import FrameEncoder, MessageLayout
from sitl_common.mavlink_io import mavlink
from sitl_common.sim_protocol import FC_COMPONENT_ID, SYSTEM_ID

if TYPE_CHECKING:
    from fc.vehicle.orbit import Orbit

UINT16_UNKNOWN = 65535
INT16_UNKNOWN = 32767
_M = mavlink

# ------------------------------------------------------------------------------------ identity

# AUTOPILOT_VERSION.capabilities: what this FC honours. PX4 (mavlink_main.cpp
# send_autopilot_capabilities) also sets MISSION_FLOAT, PARAM_FLOAT, FTP,
# SET_ACTUATOR_TARGET, FLIGHT_TERMINATION: not honoured here, so not claimed. FTP in
# particular must stay off: QGC and MAVProxy would try to download parameters over MAVLink FTP.
# PARAM_FLOAT is left off too: some tools read it as "C-cast encoding" (it predates the
# BYTEWISE/C_CAST pair). MISSION_FENCE and MISSION_RALLY are honoured (empty, see
# fc/links/mission_protocol.py); QGC only asks for fence and rally points when they are set
# (GeoFenceManager::supported).
CAPABILITIES = (
    _M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | _M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | _M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | _M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | _M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | _M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


def encode_sw_version(major: int, minor: int, patch: int,
                      kind: int = _M.FIRMWARE_VERSION_TYPE_OFFICIAL) -> int:
    """PX4/QGC layout of flight_sw_version: major.minor.patch.type, one byte each, major high."""
    return (major << 24) | (minor << 16) | (patch << 8) | kind


@dataclass(frozen=True)
class VehicleIdentity:
    """What AUTOPILOT_VERSION says about the FC. `flight_sw_version` is the PX4 release whose
    MAVLink interface this FC emulates: QGC warns about PX4 older than 1.4.1 or a 0 version
    (PX4FirmwarePlugin::_handleAutopilotVersion). `uid` is a fixed, made-up board id; PX4 SITL
    adds (sysid − 1) to its own so that several instances differ, and so does this one."""

    system_id: int = SYSTEM_ID
    component_id: int = FC_COMPONENT_ID
    flight_sw_version: int = encode_sw_version(1, 15, 0)
    uid: int = 0x4953_4D43_0000_0001  # "ISMC", board 1
    capabilities: int = CAPABILITIES

    @property
    def instance_uid(self) -> int:
        return self.uid + self.system_id - 1


# ------------------------------------------------------------------------------------ inputs


class Health(Enum):
    """SYS_STATUS state of one sensor: not (yet) seen, fresh, or stale."""

    ABSENT = "absent"
    HEALTHY = "healthy"
    UNHEALTHY = "unhealthy"


@dataclass(frozen=True)
class HealthTimeouts:
    """How old data may be and still count as healthy (µs). The controllers themselves need
    IMU/odometry/rotor speed within 0.1 s (fc.state.Estimate.valid)."""

    imu_us: int = 100_000
    odometry_us: int = 100_000
    rotor_speed_us: int = 100_000
    gps_us: int = 1_000_000  # GPS comes at a few Hz; PX4's EKF tolerates far longer gaps


@dataclass(frozen=True)
class SensorHealth:
    """Per-sensor health for SYS_STATUS. gyro/accel/mag/baro all come in HIL_SENSOR here."""

    gyro: Health = Health.ABSENT
    accel: Health = Health.ABSENT
    mag: Health = Health.ABSENT
    baro: Health = Health.ABSENT
    gps: Health = Health.ABSENT
    odometry: Health = Health.ABSENT  # external odometry (ODOMETRY, MOCAP estimator)
    motors: Health = Health.ABSENT  # rotor-speed feedback (RAW_RPM) while actuators are driven
    ahrs: Health = Health.ABSENT  # the attitude/position estimate the controllers use


def _freshness(last_us: int, now_us: int, max_age_us: int) -> Health:
    if last_us < 0:
        return Health.ABSENT
    return Health.HEALTHY if 0 <= now_us - last_us <= max_age_us else Health.UNHEALTHY


def sensor_health(estimate: Estimate, now_us: int, timeouts: HealthTimeouts = HealthTimeouts()) -> SensorHealth:
    """SensorHealth from the data freshness recorded in the estimate."""
    imu = _freshness(estimate.last_imu_us, now_us, timeouts.imu_us)
    gps = _freshness(estimate.last_gps_us, now_us, timeouts.gps_us)
    if gps is Health.HEALTHY and estimate.gps_fix_type < _M.GPS_FIX_TYPE_3D_FIX:
        gps = Health.UNHEALTHY
    odometry = _freshness(estimate.last_odometry_us, now_us, timeouts.odometry_us)
    motors = _freshness(estimate.last_rpm_us, now_us, timeouts.rotor_speed_us)
    if imu is Health.ABSENT and odometry is Health.ABSENT:
        ahrs = Health.ABSENT
    elif imu is Health.HEALTHY and odometry is Health.HEALTHY:
        ahrs = Health.HEALTHY
    else:
        ahrs = Health.UNHEALTHY
    return SensorHealth(gyro=imu, accel=imu, mag=imu, baro=imu, gps=gps, odometry=odometry, motors=motors,
                        ahrs=ahrs)


# The geodetic position of the local NED origin; the same conversion as the plant's GPS model
# (sitl_common/geodesy.py), so GLOBAL_POSITION_INT agrees with what the simulated GPS reports.
GlobalOrigin = LocalTangentPlane


@dataclass(frozen=True)
class HomePosition:
    """Where the vehicle armed/took off from: geodetic and in the local NED frame."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class GpsReport:
    """The last GPS fix as the simulated receiver reported it (HIL_GPS fields); unknown
    accuracies stay at MAVLink's UINT16_MAX, unknown satellite count at 255."""

    time_us: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    eph_cm: int = UINT16_UNKNOWN
    epv_cm: int = UINT16_UNKNOWN
    vel_cm_s: int = UINT16_UNKNOWN
    cog_cdeg: int = UINT16_UNKNOWN
    satellites: int = 255


@dataclass
class VehicleStatus:
    """Everything the builders need, filled by the FC main loop each step (a plain record, like
    fc.state.Estimate). `landed_state` is a MAV_LANDED_STATE (the commander's land detector)."""

    time_us: int = 0
    armed: bool = False
    mode: FlightMode = FlightMode.HOLD
    landed_state: int = _M.MAV_LANDED_STATE_ON_GROUND
    failsafe: bool = False
    crashed: bool = False
    prearm_ok: bool = False  # the commander's arming checks pass (SYS_STATUS PREARM_CHECK)
    health: SensorHealth = field(default_factory=SensorHealth)
    estimate: Estimate = field(default_factory=Estimate)
    origin: GlobalOrigin | None = None
    home: HomePosition | None = None
    gps: GpsReport | None = None
    throttle_pct: float = 0.0  # collective thrust command, % of the maximum
    load_permille: int = 0  # FC CPU load, SYS_STATUS.load
    booting: bool = False  # no sensor data received yet
    mission: tuple[int, int, int] = (0, 0, _M.MISSION_STATE_NO_MISSION)  # MISSION_CURRENT seq, total, state
    orbit: Orbit | None = None  # the circle flown while in Orbit mode (ORBIT_EXECUTION_STATUS)


def _time_boot_ms(time_us: int) -> int:
    return (int(time_us) // 1000) & 0xFFFFFFFF


def _deg_e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _clamp_int(value: float, low: int, high: int) -> int:
    return int(min(high, max(low, round(value))))


def _yaw_0_360_deg(yaw_rad: float) -> float:
    return math.degrees(yaw_rad) % 360.0


# ------------------------------------------------------------------------------------ heartbeat


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode exactly as PX4 builds it (src/modules/mavlink/streams/HEARTBEAT.hpp):
    CUSTOM_MODE_ENABLED always; SAFETY_ARMED when armed; MANUAL_INPUT when the mode is manually
    controlled (Position); STABILIZE when attitude is controlled (all modes here); AUTO |
    GUIDED | STABILIZE in AUTO modes (Hold, Takeoff, Land). HIL_ENABLED is not set: PX4 sets it
    only in hardware-in-the-loop, not in SITL."""
    flags = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        flags |= _M.MAV_MODE_FLAG_SAFETY_ARMED
    if mode.px4.main == PX4MainMode.POSCTL:
        flags |= _M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode.is_auto:
        flags |= _M.MAV_MODE_FLAG_AUTO_ENABLED | _M.MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


def system_status(status: VehicleStatus) -> int:
    """MAV_STATE as PX4 reports it: BOOT until the first sensor data (PX4 reports it while it
    starts), STANDBY disarmed, ACTIVE armed, CRITICAL armed in failsafe; here also CRITICAL
    after a crash (armed or not), so a GCS keeps showing it."""
    if status.crashed or (status.armed and status.failsafe):
        return _M.MAV_STATE_CRITICAL
    if status.booting:
        return _M.MAV_STATE_BOOT
    return _M.MAV_STATE_ACTIVE if status.armed else _M.MAV_STATE_STANDBY


def heartbeat(status: VehicleStatus) -> mavlink.MAVLink_heartbeat_message:
    return _M.MAVLink_heartbeat_message(
        _M.MAV_TYPE_QUADROTOR, _M.MAV_AUTOPILOT_PX4, base_mode(status.mode, status.armed),
        status.mode.custom_mode, system_status(status), 3)


def autopilot_version(identity: VehicleIdentity = VehicleIdentity()) -> mavlink.MAVLink_autopilot_version_message:
    return _M.MAVLink_autopilot_version_message(
        identity.capabilities, identity.flight_sw_version, identity.flight_sw_version, 0, 0,
        [0] * 8, [0] * 8, [0] * 8, 0, 0, identity.instance_uid, [0] * 18)


# ------------------------------------------------------------------------------------ status

_SENSOR_BITS: tuple[tuple[str, int], ...] = (
    ("gyro", _M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
    ("accel", _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
    ("mag", _M.MAV_SYS_STATUS_SENSOR_3D_MAG),
    ("baro", _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
    ("gps", _M.MAV_SYS_STATUS_SENSOR_GPS),
    # MAVSDK counts local position as OK only with GPS, optical flow or vision position
    # (TelemetryImpl::process_sys_status); the ODOMETRY this FC flies on is the vision kind.
    ("odometry", _M.MAV_SYS_STATUS_SENSOR_VISION_POSITION),
    ("motors", _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS),
    ("ahrs", _M.MAV_SYS_STATUS_AHRS),
)


def sys_status_bits(status: VehicleStatus) -> tuple[int, int, int]:
    """(present, enabled, health) bitmasks. PREARM_CHECK is always present and enabled; it is
    healthy when the commander's arming checks pass (MAVSDK's is_armable reads that bit)."""
    present = enabled = healthy = 0
    for attribute, bit in _SENSOR_BITS:
        state: Health = getattr(status.health, attribute)
        if state is Health.ABSENT:
            continue
        present |= bit
        enabled |= bit
        if state is Health.HEALTHY:
            healthy |= bit
    present |= _M.MAV_SYS_STATUS_PREARM_CHECK
    enabled |= _M.MAV_SYS_STATUS_PREARM_CHECK
    if status.prearm_ok:
        healthy |= _M.MAV_SYS_STATUS_PREARM_CHECK
    return present, enabled, healthy


def sys_status(status: VehicleStatus) -> mavlink.MAVLink_sys_status_message:
    present, enabled, healthy = sys_status_bits(status)
    return _M.MAVLink_sys_status_message(
        present, enabled, healthy, _clamp_int(status.load_permille, 0, 1000),
        UINT16_UNKNOWN, -1, -1,  # no battery is simulated: voltage, current, remaining unknown
        0, 0, 0, 0, 0, 0, 0, 0, 0)


def extended_sys_state(status: VehicleStatus) -> mavlink.MAVLink_extended_sys_state_message:
    if not _M.MAV_LANDED_STATE_UNDEFINED <= status.landed_state <= _M.MAV_LANDED_STATE_LANDING:
        raise ValueError(f"landed_state {status.landed_state} is not a MAV_LANDED_STATE")
    return _M.MAVLink_extended_sys_state_message(_M.MAV_VTOL_STATE_UNDEFINED, status.landed_state)


def home_position(status: VehicleStatus) -> mavlink.MAVLink_home_position_message | None:
    """None until a home is set (PX4 answers a request then with DENIED, and MAVSDK keeps
    asking every 2 s: TelemetryImpl::request_home_position_again)."""
    home = status.home
    if home is None:
        return None
    x, y, z = home.position_ned_m
    return _M.MAVLink_home_position_message(
        _deg_e7(home.lat_deg), _deg_e7(home.lon_deg), int(round(home.alt_amsl_m * 1000.0)),
        float(x), float(y), float(z), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(status.time_us))


def battery_status(status: VehicleStatus) -> mavlink.MAVLink_battery_status_message:
    """No battery is simulated: every value is MAVLink's "unknown"."""
    del status
    return _M.MAVLink_battery_status_message(
        0, _M.MAV_BATTERY_FUNCTION_UNKNOWN, _M.MAV_BATTERY_TYPE_UNKNOWN, INT16_UNKNOWN,
        [UINT16_UNKNOWN] * 10, -1, -1, -1, -1, 0, _M.MAV_BATTERY_CHARGE_STATE_UNDEFINED, [0] * 4, 0, 0)


# ------------------------------------------------------------------------------------ state


# The streamed messages made of nothing but the estimate's slots and the time, field by field in
# wire order: a bus path (its slots in order), "time_boot_ms", or a constant. The builders below
# and `EstimateStreams` (the compiled encoding of the hot telemetry) both read this map, so they
# give the same frames (tests/test_fast_paths.py).
ESTIMATE_STREAMS: Mapping[int, tuple[MessageLayout, tuple[str | float, ...]]] = {
    _M.MAVLINK_MSG_ID_ATTITUDE: (MessageLayout(_M.MAVLink_attitude_message), (
        "time_boot_ms", "estimate.euler_rad", "estimate.rate_body_rad_s")),
    _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (MessageLayout(_M.MAVLink_attitude_quaternion_message), (
        "time_boot_ms", "estimate_internal.quaternion", "estimate.rate_body_rad_s", 0.0, 0.0, 0.0, 0.0)),
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (MessageLayout(_M.MAVLink_local_position_ned_message), (
        "time_boot_ms", "estimate.position_ned_m", "estimate.velocity_ned_m_s")),
}
_BUS = Estimate.RECORD
_TIME_SLOT, _ZERO_SLOT = _BUS.slots, _BUS.slots + 1  # after the bus in the encoders' source vector


def _stream_sources(fields: tuple[str | float, ...]) -> list[int]:
    """Source-vector slots of a stream's wire slots (bus slots, then time and zero)."""
    out: list[int] = []
    for f in fields:
        if f == "time_boot_ms":
            out.append(_TIME_SLOT)
        elif isinstance(f, float):
            if f != 0.0:
                raise ValueError("stream constants are zeros")
            out.append(_ZERO_SLOT)
        else:
            span = _BUS.span(f)
            out += list(range(span.start, span.stop))
    return out


def _estimate_message(msg_id: int, status: VehicleStatus):
    layout, fields = ESTIMATE_STREAMS[msg_id]
    source = [*status.estimate.values.tolist(), float(_time_boot_ms(status.time_us)), 0.0]
    return layout.message([source[i] for i in _stream_sources(fields)])


def attitude(status: VehicleStatus) -> mavlink.MAVLink_attitude_message:
    return _estimate_message(_M.MAVLINK_MSG_ID_ATTITUDE, status)


def attitude_quaternion(status: VehicleStatus) -> mavlink.MAVLink_attitude_quaternion_message:
    return _estimate_message(_M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, status)


def local_position_ned(status: VehicleStatus) -> mavlink.MAVLink_local_position_ned_message:
    return _estimate_message(_M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, status)


class EstimateStreams:
    """The ESTIMATE_STREAMS messages encoded straight from an estimate bus (one compiled call a
    message; no VehicleStatus, no pymavlink object): `frame(msg_id, codec, time_us)`."""

    def __init__(self, estimate: Estimate) -> None:
        self._estimate = estimate
        self._source = np.zeros(_BUS.slots + 2)
        self._encoders = {msg_id: FrameEncoder([layout], [_stream_sources(fields)])
                          for msg_id, (layout, fields) in ESTIMATE_STREAMS.items()}

    def __contains__(self, msg_id: int) -> bool:
        return msg_id in self._encoders

    def frame(self, msg_id: int, codec, time_us: int) -> bytes:
        source = self._source
        source[:_BUS.slots] = self._estimate.values
        source[_TIME_SLOT] = _time_boot_ms(time_us)
        return self._encoders[msg_id].encode(codec, source)


def global_position_int(status: VehicleStatus) -> mavlink.MAVLink_global_position_int_message | None:
    """The local estimate expressed in the global frame of the origin (like PX4's EKF global
    position); None without an origin. relative_alt is above home (above the origin before a
    home exists); hdg in cdeg 0…35999."""
    if status.origin is None:
        return None
    e = status.estimate
    lat, lon, alt = status.origin.geodetic_from_ned(e.position_ned_m)
    reference_alt = status.home.alt_amsl_m if status.home is not None else status.origin.alt_amsl_m
    vel = e.velocity_ned_m_s
    heading_cdeg = int(round(_yaw_0_360_deg(float(e.euler_rad[2])) * 100.0)) % 36000
    return _M.MAVLink_global_position_int_message(
        _time_boot_ms(status.time_us), _deg_e7(lat), _deg_e7(lon), int(round(alt * 1000.0)),
        int(round((alt - reference_alt) * 1000.0)),
        _clamp_int(vel[0] * 100.0, -32768, 32767), _clamp_int(vel[1] * 100.0, -32768, 32767),
        _clamp_int(vel[2] * 100.0, -32768, 32767), heading_cdeg)


def gps_raw_int(status: VehicleStatus) -> mavlink.MAVLink_gps_raw_int_message | None:
    """The receiver's own report (not the estimate); None before any GPS data."""
    gps = status.gps
    if gps is None:
        e = status.estimate
        if e.last_gps_us < 0:
            return None
        gps = GpsReport(e.last_gps_us, e.gps_fix_type, e.lat_deg, e.lon_deg, e.alt_amsl_m)
    return _M.MAVLink_gps_raw_int_message(
        int(gps.time_us), int(gps.fix_type), _deg_e7(gps.lat_deg), _deg_e7(gps.lon_deg),
        int(round(gps.alt_amsl_m * 1000.0)), int(gps.eph_cm), int(gps.epv_cm), int(gps.vel_cm_s),
        int(gps.cog_cdeg), int(gps.satellites), 0, 0, 0, 0, 0, 0)


def vfr_hud(status: VehicleStatus) -> mavlink.MAVLink_vfr_hud_message:
    """There is no airspeed sensor: airspeed = ground speed (still air is all the FC knows).
    alt is AMSL when an origin is known, else −z (metres above the local origin)."""
    e = status.estimate
    vel = e.velocity_ned_m_s
    ground_speed = math.hypot(float(vel[0]), float(vel[1]))
    z = float(e.position_ned_m[2])
    alt = status.origin.alt_amsl_m - z if status.origin is not None else -z
    heading = int(_yaw_0_360_deg(float(e.euler_rad[2]))) % 360
    return _M.MAVLink_vfr_hud_message(ground_speed, ground_speed, heading,
                                      _clamp_int(status.throttle_pct, 0, 100), alt, -float(vel[2]))


def mission_current_message(seq: int, total: int, state: int) -> mavlink.MAVLink_mission_current_message:
    """MISSION_CURRENT (PX4 streams it at 1 Hz and sends it on every change; total UINT16_MAX:
    no mission)."""
    return _M.MAVLink_mission_current_message(seq, total if total > 0 else UINT16_UNKNOWN, state, 0)


def mission_current(status: VehicleStatus) -> mavlink.MAVLink_mission_current_message:
    return mission_current_message(*status.mission)


def orbit_execution_status(status: VehicleStatus) -> mavlink.MAVLink_orbit_execution_status_message | None:
    """ORBIT_EXECUTION_STATUS while an orbit is flown (PX4 streams it then only): the radius signed
    as MAVLink has it (> 0 clockwise), the centre in MAV_FRAME_GLOBAL as PX4's orbit task reports
    it (x, y: latitude, longitude in 1e-7 degrees; z: altitude AMSL, m). None otherwise or
    without a global origin."""
    orbit = status.orbit
    if orbit is None or status.origin is None:
        return None
    lat, lon, alt = status.origin.geodetic_from_ned(orbit.centre_ned_m)
    return _M.MAVLink_orbit_execution_status_message(
        int(status.time_us), math.copysign(orbit.radius_m, orbit.speed_m_s), _M.MAV_FRAME_GLOBAL,
        _deg_e7(lat), _deg_e7(lon), float(alt))


# ------------------------------------------------------------------------------------ dispatch

Builder = Callable[[VehicleStatus, VehicleIdentity], "mavlink.MAVLink_message | None"]

BUILDERS: Mapping[int, Builder] = {
    _M.MAVLINK_MSG_ID_HEARTBEAT: lambda s, i: heartbeat(s),
    _M.MAVLINK_MSG_ID_SYS_STATUS: lambda s, i: sys_status(s),
    _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda s, i: autopilot_version(i),
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda s, i: extended_sys_state(s),
    _M.MAVLINK_MSG_ID_HOME_POSITION: lambda s, i: home_position(s),
    _M.MAVLINK_MSG_ID_ATTITUDE: lambda s, i: attitude(s),
    _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda s, i: attitude_quaternion(s),
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda s, i: local_position_ned(s),
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda s, i: global_position_int(s),
    _M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda s, i: gps_raw_int(s),
    _M.MAVLINK_MSG_ID_VFR_HUD: lambda s, i: vfr_hud(s),
    _M.MAVLINK_MSG_ID_BATTERY_STATUS: lambda s, i: battery_status(s),
    _M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda s, i: mission_current(s),
    _M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: lambda s, i: orbit_execution_status(s),
}
SUPPORTED_MESSAGES: frozenset[int] = frozenset(BUILDERS)


def build_message(msg_id: int, status: VehicleStatus,
                  identity: VehicleIdentity = VehicleIdentity()) -> mavlink.MAVLink_message | None:
    """The message `msg_id` now, or None if it is not available (no home yet, …) or not one
    this FC builds."""
    builder = BUILDERS.get(msg_id)
    return builder(status, identity) if builder is not None else None


# ------------------------------------------------------------------------------------ schedule


def _hz(rate: float) -> int:
    return int(round(1_000_000 / rate))


@dataclass(frozen=True)
class StreamProfile:
    """Default interval (µs) of every streamed message on a link; absent = not streamed."""

    name: str
    intervals_us: Mapping[int, int]


# PX4's stream sets (mavlink_main.cpp configure_streams_to_default), restricted to the messages
# this FC builds. NORMAL is PX4's GCS link (UDP 14550), ONBOARD its API link (UDP 14540, where
# MAVSDK connects). PX4 sends GPS_RAW_INT on the onboard link at every GPS update ("unlimited");
# 10 Hz here. HEARTBEAT is always 1 Hz.
NORMAL_PROFILE = StreamProfile("normal", {
    _M.MAVLINK_MSG_ID_HEARTBEAT: _hz(1.0),
    _M.MAVLINK_MSG_ID_SYS_STATUS: _hz(1.0),
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _hz(1.0),
    _M.MAVLINK_MSG_ID_ATTITUDE: _hz(15.0),
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _hz(1.0),
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _hz(5.0),
    _M.MAVLINK_MSG_ID_GPS_RAW_INT: _hz(1.0),
    _M.MAVLINK_MSG_ID_VFR_HUD: _hz(4.0),
    _M.MAVLINK_MSG_ID_HOME_POSITION: _hz(0.5),
    _M.MAVLINK_MSG_ID_BATTERY_STATUS: _hz(0.5),
    _M.MAVLINK_MSG_ID_MISSION_CURRENT: _hz(1.0),
    _M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: _hz(2.0),
})
ONBOARD_PROFILE = StreamProfile("onboard", {
    _M.MAVLINK_MSG_ID_HEARTBEAT: _hz(1.0),
    _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _hz(30.0),
    _M.MAVLINK_MSG_ID_ATTITUDE: _hz(100.0),
    _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _hz(50.0),
    _M.MAVLINK_MSG_ID_SYS_STATUS: _hz(5.0),
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _hz(5.0),
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _hz(50.0),
    _M.MAVLINK_MSG_ID_GPS_RAW_INT: _hz(10.0),
    _M.MAVLINK_MSG_ID_VFR_HUD: _hz(10.0),
    _M.MAVLINK_MSG_ID_HOME_POSITION: _hz(0.5),
    _M.MAVLINK_MSG_ID_BATTERY_STATUS: _hz(0.5),
    _M.MAVLINK_MSG_ID_MISSION_CURRENT: _hz(1.0),
    _M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: _hz(5.0),
})

# Commands that ask for one message, from before MAV_CMD_REQUEST_MESSAGE (PX4 maps them the
# same way: MavlinkReceiver::handle_message_command_both).
LEGACY_REQUEST_COMMANDS: Mapping[int, int] = {
    _M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    _M.MAV_CMD_GET_HOME_POSITION: _M.MAVLINK_MSG_ID_HOME_POSITION,
    _M.MAV_CMD_REQUEST_PROTOCOL_VERSION: 300,  # PROTOCOL_VERSION: not in pymavlink's dialect
}
TELEMETRY_COMMANDS: frozenset[int] = frozenset(
    {_M.MAV_CMD_SET_MESSAGE_INTERVAL, _M.MAV_CMD_GET_MESSAGE_INTERVAL, _M.MAV_CMD_REQUEST_MESSAGE}
    | set(LEGACY_REQUEST_COMMANDS)
)


@dataclass(frozen=True)
class CommandOutcome:
    """COMMAND_ACK result of a telemetry command, and the messages to send with it."""

    result: int
    messages: tuple[mavlink.MAVLink_message, ...] = ()


class TelemetryScheduler:
    """Which messages are due on one link at a given FC time (deterministic: a function of the
    times `due` is called with and the interval commands received).

    A message with interval T is due at its next deadline; after it is sent the deadline moves
    on by T, or to now + T if the link fell more than a period behind (no catch-up bursts).
    Each message is sent at most once per `due` call, so an interval shorter than the FC step
    means "every step".
    """

    def __init__(self, profile: StreamProfile = NORMAL_PROFILE, supported: frozenset[int] = SUPPORTED_MESSAGES) -> None:
        unknown = set(profile.intervals_us) - supported
        if unknown:
            raise ValueError(f"profile {profile.name} streams messages nobody builds: {sorted(unknown)}")
        self.profile = profile
        self.supported = supported
        self._interval_us: dict[int, int] = dict(profile.intervals_us)
        self._next_due_us: dict[int, int] = {msg_id: 0 for msg_id in self._interval_us}
        self._earliest_us = 0  # no message is due before this (saves the loop on most steps)

    @property
    def earliest_us(self) -> int:
        """No message is due before this FC time (until an interval changes)."""
        return self._earliest_us

    def interval_us(self, msg_id: int) -> int | None:
        """Current interval of a message, None if it is not streamed."""
        return self._interval_us.get(msg_id)

    def due(self, now_us: int) -> list[int]:
        """Message ids due at `now_us`, in profile order (HEARTBEAT first)."""
        if now_us < self._earliest_us:
            return []
        out = []
        next_due = self._next_due_us
        for msg_id, interval in self._interval_us.items():
            deadline = next_due[msg_id]
            if now_us < deadline:
                continue
            out.append(msg_id)
            deadline += interval
            next_due[msg_id] = deadline if deadline > now_us else now_us + interval
        self._earliest_us = min(next_due.values(), default=now_us + 1_000_000)
        return out

    def set_message_interval(self, msg_id: int, interval_us: float, now_us: int) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: interval_us −1 = stop, 0 = back to the profile
        default, > 0 = that interval (first one sent at the next `due`). Returns a MAV_RESULT.
        HEARTBEAT cannot be changed: every peer times the link out without it."""
        if msg_id not in self.supported:
            return _M.MAV_RESULT_UNSUPPORTED
        if interval_us is None or not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return _M.MAV_RESULT_DENIED  # (between -1 and 0 means nothing: not "stop", not an interval)
        if msg_id == _M.MAVLINK_MSG_ID_HEARTBEAT:
            return _M.MAV_RESULT_DENIED
        if interval_us == -1:
            self._interval_us.pop(msg_id, None)
            self._next_due_us.pop(msg_id, None)
            return _M.MAV_RESULT_ACCEPTED
        if interval_us == 0:
            default = self.profile.intervals_us.get(msg_id)
            if default is None:
                self._interval_us.pop(msg_id, None)
                self._next_due_us.pop(msg_id, None)
                return _M.MAV_RESULT_ACCEPTED
            interval = default
        else:
            interval = max(1, int(round(interval_us)))
        # An existing entry keeps its place in the order; a new one goes last.
        self._interval_us[msg_id] = interval
        self._next_due_us[msg_id] = int(now_us)
        self._earliest_us = min(self._earliest_us, int(now_us))
        return _M.MAV_RESULT_ACCEPTED

    def message_interval(self, msg_id: int) -> mavlink.MAVLink_message_interval_message:
        """MESSAGE_INTERVAL reply: interval µs, −1 if not streamed, 0 if not available at all."""
        if msg_id not in self.supported:
            interval = 0
        else:
            interval = self._interval_us.get(msg_id, -1)
        return _M.MAVLink_message_interval_message(msg_id, interval)

    def handle_command(self, command: int, params: Sequence[float], now_us: int,
                       build: Callable[[int], "mavlink.MAVLink_message | None"]) -> CommandOutcome | None:
        """Answer a telemetry command (TELEMETRY_COMMANDS), or None if `command` is not one.

        `params` are param1…param7; `build(msg_id)` makes a message now (None = not available).
        REQUEST_MESSAGE for a message this FC never sends: UNSUPPORTED (PX4 says DENIED; both
        are failures to QGC and MAVSDK); for one it sends but cannot now (HOME_POSITION before
        home is set): DENIED, as PX4 (handle_request_message_command).
        """
        p = list(params) + [0.0] * (7 - len(params))
        if command == _M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = _message_id(p[0])
            if msg_id is None:
                return CommandOutcome(_M.MAV_RESULT_DENIED)
            return CommandOutcome(self.set_message_interval(msg_id, p[1], now_us))
        if command == _M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _message_id(p[0])
            if msg_id is None:
                return CommandOutcome(_M.MAV_RESULT_DENIED)
            return CommandOutcome(_M.MAV_RESULT_ACCEPTED, (self.message_interval(msg_id),))
        if command == _M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _message_id(p[0])
        elif command in LEGACY_REQUEST_COMMANDS:
            msg_id = LEGACY_REQUEST_COMMANDS[command]
        else:
            return None
        if msg_id is None:
            return CommandOutcome(_M.MAV_RESULT_DENIED)
        if msg_id not in self.supported:
            return CommandOutcome(_M.MAV_RESULT_UNSUPPORTED)
        message = build(msg_id)
        if message is None:
            return CommandOutcome(_M.MAV_RESULT_DENIED)
        return CommandOutcome(_M.MAV_RESULT_ACCEPTED, (message,))


def _message_id(value: float) -> int | None:
    """A message id from a float command parameter (PX4 rounds: (int)(param1 + 0.5))."""
    if value is None or not math.isfinite(value) or value < 0 or value > 0xFFFFFF:
        return None
    return int(value + 0.5)
