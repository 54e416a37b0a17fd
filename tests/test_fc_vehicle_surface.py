"""The FC's MAVLink vehicle surface (fc/params/, fc/links/{param,mission}_protocol.py,
fc/vehicle/{modes,telemetry}.py), checked as a peer sees it: every message is encoded with one
codec and decoded with another."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from fc.links.param_protocol import ParamProtocol
from fc.params.doc import PARAMETERS_DOC, parameters_markdown
from fc.params.spec import INT_PARAM_MAX, INT_PARAM_MIN
from fc.params.store import ParameterStore
from fc.params.table import PARAMETERS
from fc.quadrotor.cascade_config import CascadeConfig, LoopGains
from fc.state import Estimate
from fc.vehicle import (
    CAPABILITIES,
    NORMAL_PROFILE,
    FlightMode,
    GlobalOrigin,
    GpsReport,
    Health,
    HomePosition,
    PX4Mode,
    SensorHealth,
    TelemetryScheduler,
    VehicleIdentity,
    VehicleStatus,
    build_message,
    decode_custom_mode,
    encode_custom_mode,
    mode_from_do_set_mode,
    mode_from_set_mode,
    sensor_health,
)
from pymavlink import mavutil
from sitl_common.mavlink_io import make_codec, mavlink
from sitl_common.sim_protocol import FC_COMPONENT_ID, PLANT_COMPONENT_ID, SYSTEM_ID

GCS_SYS, GCS_COMP = 255, 190  # QGC's ids


def fc_codec():
    return make_codec(SYSTEM_ID, FC_COMPONENT_ID)


def gcs_codec():
    return make_codec(GCS_SYS, GCS_COMP)


def over_the_wire(msg, sender, receiver):
    """Encode with one codec, decode with the other: what the peer sees."""
    decoded = receiver.parse_buffer(msg.pack(sender))
    assert decoded and len(decoded) == 1, decoded
    assert decoded[0].get_type() == msg.get_type()
    return decoded[0]


def from_gcs(msg):
    return over_the_wire(msg, gcs_codec(), fc_codec())


def to_gcs(messages):
    gcs, fc = gcs_codec(), fc_codec()
    return [over_the_wire(m, fc, gcs) for m in messages]


def joined(statustexts) -> str:
    """The text of a (possibly chunked) STATUSTEXT."""
    assert statustexts and all(t.get_type() == "STATUSTEXT" for t in statustexts)
    return "".join(t.text for t in statustexts)


def as_int(wire_value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", wire_value))[0]


def as_bytewise_float(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


# ------------------------------------------------------------------------------------ modes

REFERENCE_VALUES = {  # docs/connecting.md, "Vehicle identity and modes"
    FlightMode.POSCTL: 196608, FlightMode.OFFBOARD: 393216, FlightMode.HOLD: 50593792,
    FlightMode.TAKEOFF: 33816576, FlightMode.LAND: 100925440, FlightMode.ORBIT: 16973824, FlightMode.ALTCTL: 131072,
}


@pytest.mark.parametrize("mode, value", REFERENCE_VALUES.items(), ids=lambda x: str(x))
def test_flight_mode_custom_mode_values(mode, value):
    assert mode.custom_mode == value
    assert FlightMode.from_custom_mode(value) is mode


def test_every_px4_mode_encodes_as_main_shl16_or_sub_shl24():
    expected = {
        "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "ACRO": (5, 0), "OFFBOARD": (6, 0),
        "STABILIZED": (7, 0), "AUTO_READY": (4, 1), "AUTO_TAKEOFF": (4, 2), "AUTO_LOITER": (4, 3),
        "AUTO_MISSION": (4, 4), "AUTO_RTL": (4, 5), "AUTO_LAND": (4, 6),
    }
    for name, (main, sub) in expected.items():
        mode = PX4Mode[name]
        assert (mode.main, mode.sub) == (main, sub)
        assert mode.custom_mode == main << 16 | sub << 24 == encode_custom_mode(main, sub)
        assert decode_custom_mode(mode.custom_mode) == (main, sub)
        assert PX4Mode.from_main_sub(main, sub) is mode
    assert [m.display_name for m in FlightMode] == [
        "Position", "Altitude", "Hold", "Takeoff", "Land", "Offboard", "Orbit", "Mission", "Return"]
    with pytest.raises(ValueError):
        encode_custom_mode(256, 0)


def test_do_set_mode_main_and_sub_form_as_mavsdk_sends():
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_from_do_set_mode(custom, 6, 0) is FlightMode.OFFBOARD
    assert mode_from_do_set_mode(custom, 4, 3) is FlightMode.HOLD
    assert mode_from_do_set_mode(custom, 4, 2) is FlightMode.TAKEOFF
    assert mode_from_do_set_mode(custom, 4, 6) is FlightMode.LAND
    assert mode_from_do_set_mode(custom, 3, 0) is FlightMode.POSCTL
    assert mode_from_do_set_mode(custom, 2, 0) is FlightMode.ALTCTL
    assert mode_from_do_set_mode(custom | 128, 6, float("nan")) is FlightMode.OFFBOARD  # armed bit, NaN sub


def test_do_set_mode_full_custom_mode_form():
    for mode, value in REFERENCE_VALUES.items():
        as_float32 = struct.unpack("<f", struct.pack("<f", float(value)))[0]  # COMMAND_LONG params are float32
        assert mode_from_do_set_mode(1, as_float32, 0) is mode
        assert mode_from_do_set_mode(1, as_float32, 99) is mode  # param3 ignored in this form


def test_do_set_mode_refusals_give_reasons():
    for main, sub, word in ((1, 0, "Manual"), (5, 0, "Acro"), (4, 8, "Follow Me"), (4, 9, "Precision Land"),
                            (7, 0, "Stabilized")):
        reason = mode_from_do_set_mode(1, main, sub)
        assert isinstance(reason, str) and word in reason and "not supported by this vehicle" in reason
    for args in ((1, 4, 0), (1, 42, 0)):
        assert "unknown PX4 mode" in mode_from_do_set_mode(*args)
    assert "CUSTOM_MODE_ENABLED" in mode_from_do_set_mode(0, 6, 0)
    assert "missing" in mode_from_do_set_mode(1, float("nan"), 0)
    assert "integer" in mode_from_do_set_mode(1, 2.5, 0)


def test_do_set_mode_as_pymavlink_set_mode_px4_sends_it():
    """pymavlink's px4_map (used by MAVProxy's `mode` command) names our modes so."""
    for name, mode in (("POSCTL", FlightMode.POSCTL), ("LOITER", FlightMode.HOLD), ("TAKEOFF", FlightMode.TAKEOFF),
                       ("LAND", FlightMode.LAND), ("OFFBOARD", FlightMode.OFFBOARD)):
        base, main, sub = mavutil.px4_map[name]
        msg = from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, base, main, sub,
                                                            0, 0, 0, 0))
        assert mode_from_do_set_mode(msg.param1, msg.param2, msg.param3) is mode


def test_set_mode_message_as_qgc_sends_it():
    for mode in FlightMode:
        msg = from_gcs(mavlink.MAVLink_set_mode_message(SYSTEM_ID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                        mode.custom_mode))
        assert mode_from_set_mode(msg.base_mode, msg.custom_mode) is mode
    armed_bits = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert mode_from_set_mode(armed_bits, FlightMode.HOLD.custom_mode) is FlightMode.HOLD
    assert "not supported" in mode_from_set_mode(1, PX4Mode.MANUAL.custom_mode)
    assert "CUSTOM_MODE_ENABLED" in mode_from_set_mode(mavlink.MAV_MODE_MANUAL_ARMED & ~1, 0)


# ------------------------------------------------------------------------------------ heartbeat


def fresh_status(now_us: int = 5_000_000, **changes) -> VehicleStatus:
    est = Estimate(time_us=now_us, last_imu_us=now_us, last_odometry_us=now_us, last_rpm_us=now_us,
                   last_gps_us=now_us, gps_fix_type=3, lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)
    status = VehicleStatus(time_us=now_us, estimate=est, health=sensor_health(est, now_us), prearm_ok=True,
                           origin=GlobalOrigin(47.397742, 8.545594, 488.0),
                           home=HomePosition(47.397742, 8.545594, 488.0))
    return dataclasses.replace(status, **changes)


@pytest.mark.parametrize("mode, disarmed, pymavlink_name", [
    (FlightMode.POSCTL, 1 | 16 | 64, "POSCTL"),
    (FlightMode.HOLD, 1 | 4 | 8 | 16, "LOITER"),
    (FlightMode.TAKEOFF, 1 | 4 | 8 | 16, "TAKEOFF"),
    (FlightMode.LAND, 1 | 4 | 8 | 16, "LAND"),
    (FlightMode.OFFBOARD, 1 | 16, "OFFBOARD"),
])
def test_heartbeat_per_mode_armed_and_disarmed(mode, disarmed, pymavlink_name):
    for armed in (False, True):
        (hb,) = to_gcs([build_message(0, fresh_status(mode=mode, armed=armed))])
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYSTEM_ID, FC_COMPONENT_ID)
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.base_mode == disarmed | (128 if armed else 0)
        assert hb.custom_mode == mode.custom_mode
        assert hb.system_status == (mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY)
        assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == pymavlink_name


def test_heartbeat_system_status_critical_on_failsafe_or_crash():
    assert build_message(0, fresh_status(armed=True, failsafe=True)).system_status == mavlink.MAV_STATE_CRITICAL
    assert build_message(0, fresh_status(armed=False, failsafe=True)).system_status == mavlink.MAV_STATE_STANDBY
    assert build_message(0, fresh_status(crashed=True)).system_status == mavlink.MAV_STATE_CRITICAL


# ------------------------------------------------------------------------------------ SYS_STATUS

GYRO, ACCEL, MAG, BARO, GPS = 1, 2, 4, 8, 32
VISION, MOTORS, AHRS, PREARM = 128, 0x8000, 0x200000, 0x10000000


def test_sys_status_fresh_data_is_present_enabled_healthy():
    (msg,) = to_gcs([build_message(1, fresh_status())])
    every = GYRO | ACCEL | MAG | BARO | GPS | VISION | MOTORS | AHRS | PREARM
    assert msg.onboard_control_sensors_present == every
    assert msg.onboard_control_sensors_enabled == every
    assert msg.onboard_control_sensors_health == every
    # MAVSDK health_all_ok: gyro, accel, mag healthy; GPS present and healthy; is_armable
    assert msg.onboard_control_sensors_health & (GYRO | ACCEL | MAG | GPS | PREARM) == GYRO | ACCEL | MAG | GPS | PREARM
    # no battery is simulated
    assert (msg.voltage_battery, msg.current_battery, msg.battery_remaining) == (65535, -1, -1)
    assert msg.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY == 0


def test_sys_status_stale_data_is_present_but_unhealthy():
    status = fresh_status()
    later = status.time_us + 150_000  # IMU/odometry/rpm older than 0.1 s; GPS still within 1 s
    (msg,) = to_gcs([build_message(1, dataclasses.replace(status, time_us=later, prearm_ok=False,
                                                          health=sensor_health(status.estimate, later)))])
    assert msg.onboard_control_sensors_present & (GYRO | ACCEL | MAG | BARO | VISION) == GYRO | ACCEL | MAG | BARO | VISION
    assert msg.onboard_control_sensors_health & (GYRO | ACCEL | MAG | BARO | VISION | MOTORS | AHRS | PREARM) == 0
    assert msg.onboard_control_sensors_health & GPS == GPS
    much_later = status.time_us + 1_500_000
    health = sensor_health(status.estimate, much_later)
    assert health.gps is Health.UNHEALTHY


def test_sys_status_nothing_seen_is_absent_and_gps_needs_3d_fix():
    msg = build_message(1, VehicleStatus())
    assert msg.onboard_control_sensors_present == PREARM and msg.onboard_control_sensors_health == 0
    est = fresh_status().estimate
    est.gps_fix_type = 2
    assert sensor_health(est, est.time_us).gps is Health.UNHEALTHY
    assert SensorHealth().gyro is Health.ABSENT


# ------------------------------------------------------------------------------------ telemetry


def test_position_attitude_and_hud_fields():
    status = fresh_status()
    est = status.estimate
    est.position_ned_m[:] = (100.0, -50.0, -10.0)
    est.velocity_ned_m_s[:] = (3.0, -4.0, -1.5)
    est.euler_rad[:] = (0.1, -0.2, math.radians(-0.5))  # west of north: heading wraps to 359.5°
    est.rate_body_rad_s[:] = (0.01, 0.02, 0.03)
    est.quaternion[:] = (0.5, 0.5, 0.5, 0.5)
    status.throttle_pct = 42.4
    gp, lp, att, q, hud = to_gcs([build_message(i, status) for i in (33, 32, 30, 31, 74)])
    # The global position is the plant GPS model's tangent plane around the origin.
    from plant_sitl.sensors import SensorConfig, SensorSuite
    lat, lon, alt = SensorSuite(SensorConfig(), 0.002).geodetic_from_ned(np.array([100.0, -50.0, -10.0]))
    assert (gp.lat, gp.lon, gp.alt) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
    assert gp.relative_alt == 10_000 and (gp.vx, gp.vy, gp.vz) == (300, -400, -150) and gp.hdg == 35950
    assert gp.time_boot_ms == status.time_us // 1000
    assert (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz) == pytest.approx((100, -50, -10, 3, -4, -1.5))
    assert (att.roll, att.pitch, att.rollspeed, att.yawspeed) == pytest.approx((0.1, -0.2, 0.01, 0.03))
    assert (q.q1, q.q2, q.q3, q.q4) == (0.5, 0.5, 0.5, 0.5)
    assert hud.groundspeed == pytest.approx(5.0) and hud.airspeed == hud.groundspeed
    assert (hud.heading, hud.throttle, hud.alt, hud.climb) == (359, 42, pytest.approx(498.0), pytest.approx(1.5))
    assert GlobalOrigin(47.4, 8.5, 488.0).ned_from_geodetic(*GlobalOrigin(47.4, 8.5, 488.0).geodetic_from_ned(
        (12.0, 34.0, -5.0))) == pytest.approx((12.0, 34.0, -5.0))


def test_home_extended_state_gps_and_battery():
    status = fresh_status(home=HomePosition(47.3, 8.5, 490.5, (1.0, 2.0, -0.5)),
                          landed_state=mavlink.MAV_LANDED_STATE_TAKEOFF,
                          gps=GpsReport(4_900_000, 3, 47.3, 8.5, 490.0, eph_cm=80, epv_cm=120, satellites=12))
    home, ext, gps, bat = to_gcs([build_message(i, status) for i in (242, 245, 24, 147)])
    assert (home.latitude, home.longitude, home.altitude) == (473_000_000, 85_000_000, 490_500)
    assert (home.x, home.y, home.z, list(home.q)) == (1.0, 2.0, -0.5, [1.0, 0.0, 0.0, 0.0])
    assert (ext.landed_state, ext.vtol_state) == (mavlink.MAV_LANDED_STATE_TAKEOFF, 0)
    assert (gps.fix_type, gps.eph, gps.epv, gps.satellites_visible, gps.alt) == (3, 80, 120, 12, 490_000)
    assert bat.battery_remaining == -1 and bat.current_battery == -1 and bat.voltages[0] == 65535
    for landed in range(1, 5):
        assert build_message(245, fresh_status(landed_state=landed)).landed_state == landed
    bare = VehicleStatus()
    assert build_message(242, bare) is None and build_message(33, bare) is None and build_message(24, bare) is None


# ------------------------------------------------------------------------------------ scheduler


def count_due(scheduler, msg_id, start_us, end_us, step_us=2_000):
    return sum(msg_id in scheduler.due(t) for t in range(start_us, end_us, step_us))


def test_scheduler_default_rates_like_px4_normal_link():
    sched = TelemetryScheduler(NORMAL_PROFILE)
    first = sched.due(0)
    assert first[0] == mavlink.MAVLINK_MSG_ID_HEARTBEAT and set(first) == set(NORMAL_PROFILE.intervals_us)
    sched = TelemetryScheduler(NORMAL_PROFILE)
    counts = {m: 0 for m in NORMAL_PROFILE.intervals_us}
    for t in range(0, 10_000_000, 2_000):
        for m in sched.due(t):
            counts[m] += 1
    assert counts[0] == 10 and counts[30] == 150 and counts[33] == 50 and counts[74] == 40 and counts[242] == 5


def test_set_message_interval_changes_the_schedule_deterministically():
    def run():
        sched = TelemetryScheduler(NORMAL_PROFILE)
        log = []
        build = lambda mid: None  # noqa: E731
        for t in range(0, 3_000_000, 2_000):
            if t == 1_000_000:
                out = sched.handle_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [30, 10_000], t, build)
                assert out.result == mavlink.MAV_RESULT_ACCEPTED
            if t == 2_000_000:
                assert sched.handle_command(511, [30, -1], t, build).result == mavlink.MAV_RESULT_ACCEPTED
            log.append(tuple(sched.due(t)))
        return sched, log

    sched, log = run()
    assert log == run()[1]  # same inputs, same schedule
    per_second = [sum(30 in due for due in log[i * 500:(i + 1) * 500]) for i in range(3)]
    assert per_second == [15, 100, 0]
    assert sched.interval_us(30) is None
    assert sched.set_message_interval(30, 0, 3_000_000) == mavlink.MAV_RESULT_ACCEPTED  # 0 = default
    assert sched.interval_us(30) == NORMAL_PROFILE.intervals_us[30]
    assert sched.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20_000, 0) == mavlink.MAV_RESULT_ACCEPTED
    assert sched.set_message_interval(0, 500_000, 0) == mavlink.MAV_RESULT_DENIED  # heartbeat stays 1 Hz
    assert sched.set_message_interval(30, -2, 0) == mavlink.MAV_RESULT_DENIED
    assert sched.set_message_interval(9999, 1000, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    out = sched.handle_command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [30], 0, lambda m: None)
    (reply,) = to_gcs(out.messages)
    assert (reply.message_id, reply.interval_us) == (30, NORMAL_PROFILE.intervals_us[30])


def test_request_message_autopilot_version_and_home():
    sched = TelemetryScheduler()
    status = fresh_status()
    build = lambda mid: build_message(mid, status, VehicleIdentity())  # noqa: E731
    cmd = from_gcs(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    out = sched.handle_command(cmd.command, [cmd.param1, cmd.param2], status.time_us, build)
    assert out.result == mavlink.MAV_RESULT_ACCEPTED
    (version,) = to_gcs(out.messages)
    required = 4 | 8 | 16 | 128 | 8192
    assert version.capabilities & required == required and version.capabilities == CAPABILITIES
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP == 0
    assert (version.flight_sw_version >> 24, version.flight_sw_version >> 16 & 0xFF) == (1, 15)
    assert version.uid != 0
    legacy = sched.handle_command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, [1], 0, build)
    assert legacy.result == mavlink.MAV_RESULT_ACCEPTED and legacy.messages[0].get_type() == "AUTOPILOT_VERSION"
    home = sched.handle_command(512, [242], 0, build)
    assert home.result == mavlink.MAV_RESULT_ACCEPTED and home.messages[0].get_type() == "HOME_POSITION"
    no_home = dataclasses.replace(status, home=None)
    assert sched.handle_command(512, [242], 0, lambda m: build_message(m, no_home)).result == mavlink.MAV_RESULT_DENIED
    assert sched.handle_command(512, [300], 0, build).result == mavlink.MAV_RESULT_UNSUPPORTED  # PROTOCOL_VERSION
    assert sched.handle_command(512, [float("nan")], 0, build).result == mavlink.MAV_RESULT_DENIED
    assert sched.handle_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], 0, build) is None


# ------------------------------------------------------------------------------------ parameters


def test_parameter_table_is_well_formed():
    names = [s.name for s in PARAMETERS]
    assert len(names) == len(set(names))
    assert all(len(n) <= 16 and n == n.upper() for n in names)
    for required in ("TR_LAM_X", "TR_GAM_Z", "TR_K1_Y", "TR_K2_X", "TR_RHO", "RO_LAM_T", "RO_GAM_R", "RO_K1_Y",
                     "RO_K2_T", "RO_RHO", "RO_K1_MULT", "RO_K2_MULT", "FC_CONTROLLER", "FC_ALLOC", "FC_SENS_FILT_T",
                     "FC_ATT_CF_W", "FC_ATT_CF_Z", "FC_TILT_MAX", "UNC_IXX", "UNC_IYY", "UNC_IZZ", "UNC_B", "UNC_L",
                     "UNC_MASS", "UNC_LAMBDA", "UNC_K", "MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_SPEED",
                     "MPC_XY_CRUISE", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
                     "SYS_FAILURE_EN", "MAV_SYS_ID", "SYS_AUTOSTART"):
        assert required in names
    store = ParameterStore()
    assert (store.get("RO_K1_Y"), store.get("RO_K2_Y"), store.get("RO_GAM_P")) == (7.5, 2.5, 5 / 3)
    assert (store.get("MIS_TAKEOFF_ALT"), store.get("SYS_FAILURE_EN"), store.get("COM_OF_LOSS_T")) == (2.5, 1, 1.0)
    for spec in PARAMETERS:
        if spec.kind == "int":
            assert spec.mav_param_type == mavlink.MAV_PARAM_TYPE_INT32
            assert INT_PARAM_MIN <= spec.default <= INT_PARAM_MAX


def test_full_parameter_download_in_bounded_bursts():
    store = ParameterStore()
    protocol = ParamProtocol(store, fc_codec())
    assert protocol.handle(from_gcs(mavlink.MAVLink_param_request_list_message(SYSTEM_ID, 0))) == []
    received = []
    while protocol.pending:
        burst = protocol.next_burst(7)
        assert 0 < len(burst) <= 7
        received += to_gcs(burst)
    n = store.count
    assert [m.param_index for m in received] == list(range(n))
    assert {m.param_count for m in received} == {n}
    for msg, spec in zip(received, PARAMETERS):
        assert msg.param_id == spec.name and len(msg.param_id) <= 16
        if spec.kind == "int":
            assert msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
            assert as_int(msg.param_value) == store.get(spec.name)  # bytewise
        else:
            assert msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32
            assert msg.param_value == pytest.approx(store.get(spec.name), rel=1e-7)
    assert len(protocol.list_messages()) == n
    # A second request restarts from index 0 (PX4 does the same).
    protocol.start_list()
    protocol.next_burst(3)
    protocol.handle(from_gcs(mavlink.MAVLink_param_request_list_message(SYSTEM_ID, FC_COMPONENT_ID)))
    assert protocol.next_burst(1)[0].param_index == 0
    # The plant's parameters are not ours: no answer.
    other = ParamProtocol(ParameterStore(), fc_codec())
    other.handle(from_gcs(mavlink.MAVLink_param_request_list_message(SYSTEM_ID, PLANT_COMPONENT_ID)))
    assert not other.pending


def param_set(protocol, name, value, param_type=mavlink.MAV_PARAM_TYPE_REAL32, component=FC_COMPONENT_ID):
    msg = from_gcs(mavlink.MAVLink_param_set_message(SYSTEM_ID, component, name.encode(), value, param_type))
    return to_gcs(protocol.handle(msg))


@pytest.mark.parametrize("name, value, why", [
    ("TR_GAM_X", 2.0, "(1, 2)"), ("TR_GAM_X", 1.0, "(1, 2)"), ("TR_RHO", 1.0, "(0, 1)"), ("RO_RHO", 0.0, "(0, 1)"),
    ("TR_K1_X", 0.0, "> 0"), ("RO_K2_Y", -1.0, "> 0"), ("TR_LAM_Z", float("nan"), "finite"),
    ("FC_TILT_MAX", 90.0, "(0, 89]"), ("MAV_SYS_ID", as_bytewise_float(2), "read-only"),
])
def test_param_set_refused_echoes_old_value_and_says_why(name, value, why):
    store = ParameterStore()
    before = store.get(name)
    ptype = mavlink.MAV_PARAM_TYPE_INT32 if store.spec(name).kind == "int" else mavlink.MAV_PARAM_TYPE_REAL32
    echo, *texts = param_set(ParamProtocol(store, fc_codec()), name, value, ptype)
    assert echo.get_type() == "PARAM_VALUE" and echo.param_id == name
    decoded = as_int(echo.param_value) if store.spec(name).kind == "int" else echo.param_value
    assert decoded == pytest.approx(before) and store.get(name) == before
    assert texts and all(t.get_type() == "STATUSTEXT" for t in texts)
    assert texts[0].severity == mavlink.MAV_SEVERITY_WARNING and why in joined(texts)


def test_param_set_int_given_2_5_is_refused():
    store = ParameterStore()
    echo, *texts = param_set(ParamProtocol(store, fc_codec()), "FC_CONTROLLER", 2.5)
    assert as_int(echo.param_value) == 0 and echo.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert "integer" in joined(texts) and store.get("FC_CONTROLLER") == 0


def test_param_set_accepted_echoes_new_value():
    store = ParameterStore()
    protocol = ParamProtocol(store, fc_codec())
    (echo,) = param_set(protocol, "TR_GAM_Y", 1.5)
    assert echo.param_value == 1.5 and store.get("TR_GAM_Y") == 1.5
    # int, bytewise as QGC/MAVSDK send it
    (echo,) = param_set(protocol, "FC_CONTROLLER", as_bytewise_float(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert as_int(echo.param_value) == 1 and store.get("FC_CONTROLLER") == 1
    # int, bytewise as MAVProxy packs it ('>i' → '>f')
    mavproxy_value = struct.unpack(">f", struct.pack(">i", 1))[0]
    (echo,) = param_set(protocol, "FC_ALLOC", mavproxy_value, mavlink.MAV_PARAM_TYPE_INT32)
    assert store.get("FC_ALLOC") == 1
    # int, C cast as plain pymavlink param_set_send sends it (REAL32, 0.0)
    (echo,) = param_set(protocol, "FC_ALLOC", 0.0)
    assert store.get("FC_ALLOC") == 0 and as_int(echo.param_value) == 0
    (echo,) = param_set(protocol, "COM_OBL_RC_ACT", 4.0)
    assert store.get("COM_OBL_RC_ACT") == 4
    # int with C cast but INT32 type (ArduPilot-style sender): 1.0's bytes are no small int
    (echo,) = param_set(protocol, "SYS_FAILURE_EN", 0.0, mavlink.MAV_PARAM_TYPE_INT32)
    (echo,) = param_set(protocol, "SYS_FAILURE_EN", 1.0, mavlink.MAV_PARAM_TYPE_INT32)
    assert store.get("SYS_FAILURE_EN") == 1


def test_param_set_unknown_and_foreign_targets():
    store = ParameterStore()
    protocol = ParamProtocol(store, fc_codec())
    assert "NO_SUCH_PARAM" in joined(param_set(protocol, "NO_SUCH_PARAM", 1.0))
    assert param_set(protocol, "SIM_MOT1_EFF", 0.5, component=0) == []  # broadcast: the plant may own it
    assert param_set(protocol, "TR_GAM_X", 1.5, component=PLANT_COMPONENT_ID) == []  # router forwards it
    assert store.get("TR_GAM_X") == 1.4


def test_param_request_read_by_name_and_index():
    store = ParameterStore()
    protocol = ParamProtocol(store, fc_codec())
    read = lambda name, index: to_gcs(protocol.handle(from_gcs(  # noqa: E731
        mavlink.MAVLink_param_request_read_message(SYSTEM_ID, FC_COMPONENT_ID, name.encode(), index))))
    (by_name,) = read("MIS_TAKEOFF_ALT", -1)
    assert by_name.param_value == 2.5 and by_name.param_index == store.index_of("MIS_TAKEOFF_ALT")
    (by_index,) = read("", 3)
    assert by_index.param_id == store.spec_at(3).name
    assert read("NOPE", -1) == []  # PX4 stays silent
    assert "unknown param ID" in joined(read("", store.count))


def test_changes_from_elsewhere_are_announced_on_every_link():
    store = ParameterStore()
    gcs, api = ParamProtocol(store, fc_codec()), ParamProtocol(store, fc_codec())
    (echo,) = param_set(api, "MPC_XY_CRUISE", 7.0)
    assert not api.pending  # the setter got its echo
    (announce,) = to_gcs(gcs.next_burst(5))
    assert announce.param_id == "MPC_XY_CRUISE" and announce.param_value == 7.0
    gcs.close()
    store.set("MPC_XY_CRUISE", 8.0)
    assert not gcs.pending and api.pending


def test_unchanged_float32_echo_keeps_exact_value():
    store = ParameterStore()
    seen = []
    store.on_change.append(lambda name, value: seen.append((name, value)))
    f32 = struct.unpack("<f", struct.pack("<f", 5 / 3))[0]
    assert store.set("RO_GAM_R", f32).accepted and store.get("RO_GAM_R") == 5 / 3 and seen == []
    assert store.set("RO_GAM_R", 1.5).value_now == 1.5 and seen == [("RO_GAM_R", 1.5)]


def test_cascade_config_round_trip_and_presets():
    store = ParameterStore()
    assert store.to_cascade_config() == CascadeConfig()
    for name in ("intsmc", "ntsmc", "vhg-ntsmc"):
        store.apply_preset(name)
        assert store.to_cascade_config() == CascadeConfig.preset(name)
    assert (store.get("RO_K1_MULT"), store.get("RO_K2_MULT"), store.get("FC_CONTROLLER")) == (12.0, 20.0, 1)
    custom = dataclasses.replace(CascadeConfig(), controller="ntsmc", allocation="axis_priority",
                                 sensor_filter_time_constant_s=0.0, max_tilt_rad=math.radians(35.0),
                                 translational=LoopGains(lambda_=(1.0, 2.0, 3.0), gamma=(1.2, 1.3, 1.9),
                                                         k1=(1.0,) * 3, k2=(0.5,) * 3, rho=(0.7,) * 3))
    fresh = ParameterStore()
    seen = []
    fresh.on_change.append(lambda name, value: seen.append(name))
    fresh.from_cascade_config(custom)
    assert fresh.to_cascade_config() == custom
    assert set(seen) == {"FC_CONTROLLER", "FC_ALLOC", "FC_SENS_FILT_T", "FC_TILT_MAX", "TR_LAM_X", "TR_LAM_Z",
                         "TR_GAM_X", "TR_GAM_Y", "TR_GAM_Z", "TR_K2_X", "TR_K2_Y", "TR_K2_Z", "TR_RHO"}
    mixed_rho = dataclasses.replace(custom, translational=dataclasses.replace(custom.translational, rho=(0.5, 0.6, 0.7)))
    with pytest.raises(ValueError, match="TR_RHO"):
        fresh.from_cascade_config(mixed_rho)
    assert fresh.to_cascade_config() == custom  # all or nothing


def test_group_consistency_rejects_what_cascade_config_rejects():
    """A table whose range is looser than the controller's still cannot produce a bad config."""
    loose = tuple(dataclasses.replace(s, maximum=3.0, max_exclusive=False) if s.name == "TR_GAM_X" else s
                  for s in PARAMETERS)
    store = ParameterStore(loose)
    result = store.set("TR_GAM_X", 2.5)
    assert not result.accepted and result.value_now == 1.4 and "controller configuration" in result.reason


def test_parameters_doc_is_up_to_date():
    assert PARAMETERS_DOC.read_text(encoding="utf-8") == parameters_markdown(), \
        "docs/parameters.md is stale: run python -m fc.params.doc"
    for spec in PARAMETERS:
        assert f"`{spec.name}`" in parameters_markdown()


# (the mission protocol: tests/test_mission_protocol.py)
