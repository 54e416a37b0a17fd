"""The flight-controller process as a ground station sees it: plant (lockstep) + FC as real
processes, the ground's MAVLink client as GCS peer on the FC's GCS link (tests/support/fc_peer.py).

Expected values come from the PX4 dialect and what QGC/MAVSDK/MAVProxy expect
(docs/connecting.md, "What PX4 tools expect"), from PX4's parameter names and defaults, and from the
physics of a noise-free plant in still air. All timing is FC time (time_boot_ms of the FC's
telemetry = simulated time in lockstep), never wall time; wall timeouts only bound the waits.

Two flights are run once per test run (`once_per_run`, shared by the xdist workers) and
examined by several tests each:
`takeoff_flight` (ground start: takeoff, hover, land, auto-disarm, then SIGTERM) and
`offboard_flight` (start in the air: offboard entry, a 1 m step, setpoint loss). The other
tests share one FC on the ground (`ground`) and leave it as they found it.
"""

from __future__ import annotations

import math
import random
import signal
from dataclasses import dataclass, field

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink import mavutil

from fc.controllers.registry import parameter_table
from fc.params.table import PARAMETERS
from fc.vehicle.command_answers import OTHER_COMMANDS
from fc.params.wire import bytewise_int
from ground.link import Recording, param_name
from sitl_common.mavlink_io import mavlink
from sitl_common.mcap_log import is_finished, read_topic
from sitl_common.sim_protocol import (
    PLANT_COMMANDS,
    PLANT_COMPONENT_ID,
    SIM_CMD_GUST,
    SIM_CMD_RESET,
    SIM_CMD_SENSOR_FAULT,
    SIM_CMD_ROTOR_EFFECTIVENESS,
    SIM_CMD_WIND,
)
from tests.support.fc_peer import SetpointStream
from tests.support.logs import finished_topic
from tests.support.once import once_per_run
from tests.support.processes import IN_AIR_2M, Stack

# PX4 custom_mode = main << 16 | sub << 24 (px4_custom_mode.h; docs/connecting.md, "Vehicle identity
# and modes").
HOLD = 50593792  # AUTO (4) / LOITER (3)
TAKEOFF = 33816576  # AUTO / TAKEOFF (2)
LAND = 100925440  # AUTO / LAND (6)
POSITION = 196608  # POSCTL (3)
OFFBOARD = 393216  # OFFBOARD (6)

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
NAN7 = (math.nan,) * 7  # MAVSDK sends every unused command parameter as NaN
FORCE = 21196

# PX4 defaults that the FC documents under the same names (docs/parameters.md).
MIS_TAKEOFF_ALT_M = 2.5
COM_OF_LOSS_T_S = 1.0
STEP_S = 0.002  # the plant's control period (500 Hz)


def armed(hb) -> bool:
    return bool(hb.base_mode & ARMED)


# ------------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    """One FC on the ground, disarmed, shared by the tests that leave it so. Its clock is held
    (--script-hold): the lockstep pair costs no CPU while the other worker flies, and FC time
    passes only when a test asks (`advance`)."""
    with Stack(tmp_path_factory.mktemp("ground"), fc_args=("--script-hold",)) as stack:
        stack.gcs.advance(0.1)
        yield stack.gcs


@dataclass
class Flight:
    rec: Recording  # everything the GCS peer received
    log_path: object = None
    exit_code: int | None = None
    marks: dict[str, int] = field(default_factory=dict)
    times_ms: dict[str, int] = field(default_factory=dict)
    acks: dict[str, object] = field(default_factory=dict)
    values: dict[str, object] = field(default_factory=dict)

    def positions(self, start: str, end: str | None = None) -> list:
        lo = self.marks[start]
        hi = self.marks[end] if end else None
        return [m for m in self.rec.messages("LOCAL_POSITION_NED", lo) if hi is None or m.peer_index < hi]


COM_DISARM_LAND_S = 1.5  # set through PARAM_SET before the flight (PX4 default 2 s)


@pytest.fixture(scope="module")
def takeoff_flight(tmp_path_factory):
    return once_per_run("takeoff", tmp_path_factory, fly_takeoff)


@pytest.fixture(scope="module")
def offboard_flight(tmp_path_factory):
    return once_per_run("offboard", tmp_path_factory, fly_offboard)


def fly_takeoff(tmp) -> Flight:
    """Ground start: MAVSDK-style takeoff while disarmed, arm, climb, hover, land, auto-disarm,
    then SIGTERM. Everything is recorded; the tests below examine it."""
    stack = Stack(tmp)
    g = stack.gcs
    f = Flight(Recording(), stack.fc.log_path)
    hold_point = np.array([0.0, 0.0, -MIS_TAKEOFF_ALT_M])
    try:
        g.stream_position(50.0)
        assert g.set_message_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 20_000).result == 0
        f.values["disarm_param"] = g.param_set("COM_DISARM_LAND", COM_DISARM_LAND_S)
        f.marks["start"] = g.mark()
        f.values["hb_before"] = g.heartbeat_now()
        f.acks["takeoff"] = g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN7)
        f.values["hb_takeoff"] = g.wait_mode(TAKEOFF, 5.0, f.marks["start"])
        f.values["hb_takeoff_next"] = g.heartbeat_now()  # still disarmed: takeoff waits for arming
        f.marks["arm"] = g.mark()
        f.times_ms["arm"] = g.fc_time_ms
        f.acks["arm"] = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        f.values["hb_hold"] = g.wait_for("HEARTBEAT", 30.0, lambda m: m.custom_mode == HOLD and armed(m),
                                         since=f.marks["arm"])
        f.marks["hold"] = f.values["hb_hold"].peer_index
        # Hover until 3 s of FC time after the first sample within 5 cm of the hold point.
        near = g.wait_for("LOCAL_POSITION_NED", 30.0, lambda m: np.linalg.norm([m.x, m.y, m.z] - hold_point) < 0.05,
                          since=f.marks["arm"])
        g.wait_fc_time(max(near.time_boot_ms + 3020, f.values["hb_hold"].fc_time_ms + 2500))
        f.marks["land"] = g.mark()
        f.times_ms["land"] = g.fc_time_ms
        f.acks["land"] = g.command(mavlink.MAV_CMD_NAV_LAND, *NAN7)
        f.values["hb_land"] = g.wait_mode(LAND, 5.0, f.marks["land"])
        f.values["hb_disarmed"] = g.wait_for("HEARTBEAT", 40.0, lambda m: not armed(m), since=f.marks["land"])
        g.wait_fc_seconds(0.2)  # some telemetry after the disarm
        f.marks["end"] = g.mark()
    finally:
        f.exit_code = stack.fc.terminate(signal.SIGTERM)
        stack.close()
        f.rec = g.recording()
    return f


def fly_offboard(tmp) -> Flight:
    """Start in the air at 2 m, arm (forced: PX4 refuses arming in the air otherwise), stream
    position setpoints, enter Offboard, step 1 m north, stop streaming, fall back to Hold."""
    stack = Stack(tmp, plant_args=IN_AIR_2M)
    g = stack.gcs
    f = Flight(Recording(), stack.fc.log_path)
    stream = None
    try:
        g.stream_position(100.0)
        f.acks["arm"] = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE)
        g.wait_fc_seconds(0.3)
        start = g.position_ned()
        f.values["start"] = start
        stream = SetpointStream(g, start)
        stream.wait_sent(3)
        f.marks["offboard"] = g.mark()
        f.acks["offboard"] = g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0)  # MAVSDK: 6/0
        f.values["hb_offboard"] = g.wait_mode(OFFBOARD, 5.0, f.marks["offboard"])
        g.wait_fc_seconds(0.3)
        target = np.array([start[0] + 1.0, start[1], start[2]])
        f.values["target"] = tuple(target)
        f.marks["step"] = g.mark()
        f.times_ms["step"] = g.fc_time_ms
        stream.target = tuple(target)
        near = g.wait_for("LOCAL_POSITION_NED", 30.0, lambda m: np.linalg.norm([m.x, m.y, m.z] - target) < 0.1,
                          since=f.marks["step"])
        g.wait_fc_time(near.time_boot_ms + 1000)  # and stays there
        f.marks["stop"] = g.mark()
        f.times_ms["last_setpoint"] = stream.stop()
        stream = None
        f.values["hb_hold"] = g.wait_for("HEARTBEAT", 10.0, lambda m: m.custom_mode == HOLD, since=f.marks["stop"])
        f.values["lost_text"] = g.wait_statustext("offboard lost", 5.0, since=f.marks["stop"])
        g.wait_fc_seconds(0.3)
        f.marks["end"] = g.mark()
    finally:
        if stream is not None:
            stream.stop()
        f.exit_code = stack.fc.terminate(signal.SIGTERM)
        stack.close()
        f.rec = g.recording()
    return f


# ------------------------------------------------------------------------------ identity


def test_heartbeat_identifies_a_px4_quadrotor(ground):
    hb = ground.heartbeat_now()
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR  # 2
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4  # 12: QGC's PX4 plugin, MAVSDK's PX4 mode table
    assert hb.custom_mode == HOLD  # PX4 layout: main 4 << 16 | sub 3 << 24
    assert (hb.custom_mode >> 16) & 0xFF == 4 and hb.custom_mode >> 24 == 3 and hb.custom_mode & 0xFFFF == 0
    assert mavutil.mode_string_v10(hb) == "LOITER"  # pymavlink decodes it with PX4's table
    assert hb.base_mode & CUSTOM and not armed(hb)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED  # Hold is an AUTO mode (PX4 sets AUTO|GUIDED)
    assert hb.system_status == mavlink.MAV_STATE_STANDBY  # 3: disarmed
    assert hb.mavlink_version == 3


def test_autopilot_version_on_request(ground):
    cursor = ground.mark()
    ack = ground.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.command == mavlink.MAV_CMD_REQUEST_MESSAGE and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    version = ground.wait_for("AUTOPILOT_VERSION", since=cursor)
    caps = version.capabilities
    for bit in (4, 8, 16, 128, 8192):  # MISSION_INT, COMMAND_INT, PARAM_ENCODE_BYTEWISE, SET_POSITION_TARGET_LOCAL_NED, MAVLINK2
        assert caps & bit, f"capability bit {bit} missing from {caps:#x}"
    assert not caps & mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # no FTP: tools must use the parameter protocol
    major, minor = version.flight_sw_version >> 24, (version.flight_sw_version >> 16) & 0xFF
    assert (major, minor) >= (1, 4)  # QGC warns about PX4 older than 1.4.1


def test_unknown_command_is_unsupported(ground):
    ack = ground.command(mavlink.MAV_CMD_DO_SET_SERVO, 5, 1500)
    assert ack.command == mavlink.MAV_CMD_DO_SET_SERVO
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_mission_request_list_gives_zero_items(ground):
    for mission_type in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        cursor = ground.mark()
        ground.send(mavlink.MAVLink_mission_request_list_message(1, 1, mission_type))
        count = ground.wait_for("MISSION_COUNT", since=cursor)
        assert count.count == 0
        assert count.mission_type == mission_type
        assert (count.target_system, count.target_component) == (255, 190)


# ------------------------------------------------------------------------------ parameters


def test_full_parameter_download(ground):
    result = ground.param_download()
    count = result["count"]
    # The FC's whole table (docs/parameters.md), nothing hidden: the built-in parameters at their
    # indices, then the built-in controllers' (fc/controllers/registry.py).
    assert count == len(parameter_table())
    assert [param_name(result["by_index"][i]) for i in range(len(PARAMETERS))] == [s.name for s in PARAMETERS]
    assert sorted(result["by_index"]) == list(range(count))  # contiguous 0-based indices
    assert {m.param_count for m in result["messages"]} == {count}
    names = [param_name(m) for m in result["by_index"].values()]
    assert len(set(names)) == count and all(0 < len(n) <= 16 for n in names)
    by_name = result["by_name"]
    # Ints are bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), floats are floats.
    for name, value in (("MAV_SYS_ID", 1), ("SYS_AUTOSTART", 4001), ("SYS_FAILURE_EN", 1), ("COM_OBL_RC_ACT", 5)):
        assert by_name[name].param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert bytewise_int(by_name[name].param_value) == value
    assert by_name["MIS_TAKEOFF_ALT"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(MIS_TAKEOFF_ALT_M)
    assert by_name["COM_OF_LOSS_T"].param_value == pytest.approx(COM_OF_LOSS_T_S)


def test_param_set_accepted_and_echoed(ground):
    echo = ground.param_set("MIS_TAKEOFF_ALT", 3.25)
    try:
        assert echo.param_value == 3.25 and echo.param_type == mavlink.MAV_PARAM_TYPE_REAL32
        assert ground.param_read("MIS_TAKEOFF_ALT").param_value == 3.25
    finally:
        assert ground.param_set("MIS_TAKEOFF_ALT", MIS_TAKEOFF_ALT_M).param_value == MIS_TAKEOFF_ALT_M
    # An int parameter, bytewise as QGC/MAVSDK send it, and as a plain C-cast float (pymavlink).
    echo = ground.param_set("COM_OBL_RC_ACT", 4, mavlink.MAV_PARAM_TYPE_INT32)
    try:
        assert echo.param_type == mavlink.MAV_PARAM_TYPE_INT32 and bytewise_int(echo.param_value) == 4
    finally:
        echo = ground.param_set("COM_OBL_RC_ACT", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert bytewise_int(echo.param_value) == 5


@pytest.mark.parametrize("name, bad, why", [
    ("RO_GAM_R", 2.0, "(1, 2)"),  # 1 < γ < 2 keeps the surface nonsingular (paper §2.1)
    ("TR_RHO", 1.0, "(0, 1)"),  # 0 < ρ < 1 for finite-time reaching
    ("RO_K1_R", -1.0, "> 0"),  # reaching-law gains are positive
    ("TR_LAM_X", math.nan, "finite"),
])
def test_invalid_param_rejected_with_old_value_and_reason(ground, name, bad, why):
    old = ground.param_read(name).param_value
    cursor = ground.mark()
    echo = ground.param_set(name, bad)
    assert echo.param_value == old  # the set did not take (QGC/MAVSDK compare the echo)
    text, _ = ground.wait_statustext(f"{name} refused", since=cursor)
    assert why in text, text
    assert ground.param_read(name).param_value == old


def test_plant_parameter_through_fc(ground):
    value = ground.param_read("SIM_MOT2_EFF", component=PLANT_COMPONENT_ID)
    assert value.get_srcComponent() == PLANT_COMPONENT_ID and value.param_value == 1.0
    echo = ground.param_set("SIM_MOT2_EFF", 0.5, component=PLANT_COMPONENT_ID)
    try:
        assert echo.param_value == 0.5
        assert ground.param_read("SIM_MOT2_EFF", component=PLANT_COMPONENT_ID).param_value == 0.5
    finally:
        assert ground.param_set("SIM_MOT2_EFF", 1.0, component=PLANT_COMPONENT_ID).param_value == 1.0


# ------------------------------------------------------------------------------ modes


def _do_set_mode_main_sub(g, main, sub):
    ack = g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, main, sub)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack


def _do_set_mode_full(g, custom_mode):
    ack = g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, custom_mode)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack


MODE_PATHS = {
    "SET_MODE": (lambda g: g.set_mode(POSITION), lambda g: g.set_mode(HOLD)),
    "DO_SET_MODE main/sub": (lambda g: _do_set_mode_main_sub(g, 3, 0), lambda g: _do_set_mode_main_sub(g, 4, 3)),
    "DO_SET_MODE custom_mode": (lambda g: _do_set_mode_full(g, POSITION), lambda g: _do_set_mode_full(g, HOLD)),
}


@pytest.mark.parametrize("path", list(MODE_PATHS))
def test_mode_change_reflected_in_heartbeat(ground, path):
    to_position, to_hold = MODE_PATHS[path]
    cursor = ground.mark()
    to_position(ground)
    hb = ground.wait_mode(POSITION, 3.0, cursor)  # the wall-clock heartbeat (the clock is held)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED  # PX4: Position is manual-input
    assert mavutil.mode_string_v10(hb) == "POSCTL"
    cursor = ground.mark()
    to_hold(ground)
    hb = ground.wait_mode(HOLD, 3.0, cursor)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED


def test_unflown_mode_denied(ground):
    # Follow Me (4/8) is a valid PX4 mode this vehicle does not fly: denied with a reason.
    cursor = ground.mark()
    ack = ground.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 4, 8)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    ground.wait_statustext("not supported", since=cursor)
    assert ground.heartbeat_now().custom_mode == HOLD
    # Mission (4/4) is flown, but not without a mission.
    cursor = ground.mark()
    assert ground.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 4, 4).result == mavlink.MAV_RESULT_DENIED
    ground.wait_statustext("Mission denied: no mission", since=cursor)


def test_offboard_refused_without_setpoints(ground):
    cursor = ground.mark()
    ack = ground.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # PX4 needs the setpoint stream before the switch
    ground.wait_statustext("offboard denied", since=cursor)
    assert ground.heartbeat_now().custom_mode == HOLD


# ------------------------------------------------------------------------------ setpoints


BAD_SETPOINTS = {
    # NaN in a used field (x with MAVSDK's position mask 2552)
    "nan position": dict(x=math.nan, type_mask=2552),
    # acceleration-only (MAVSDK's set_acceleration_ned mask): not supported by this FC
    "acceleration only": dict(type_mask=3135),
    # partial position group: x used, y and z ignored
    "partial position": dict(type_mask=2552 | 2 | 4),
}


@pytest.mark.parametrize("case", list(BAD_SETPOINTS))
def test_bad_setpoint_rejected_and_changes_nothing(ground, case):
    spec = dict(BAD_SETPOINTS[case])
    x = spec.pop("x", 0.0)
    # Complaints are limited to one per FC second (a bad 50 Hz stream must not flood); a held
    # FC's time is its horizon or the step after it, hence the 10 ms more.
    ground.advance(1.01)
    cursor = ground.mark()
    ground.position_target(x, 0.0, -1.0, **spec)
    ground.wait_statustext("setpoint rejected", since=cursor)
    # No setpoint was taken: offboard is still refused for the lack of one.
    ack = ground.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert ground.heartbeat_now().custom_mode == HOLD


# ------------------------------------------------------------------------------ telemetry


def test_set_message_interval_changes_stream_rate(ground):
    msg_id = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 1 Hz by default on a GCS link (PX4 "normal")
    assert ground.set_message_interval(msg_id, 50_000).result == mavlink.MAV_RESULT_ACCEPTED  # 20 Hz
    try:
        t0 = ground.advance(0.1)
        cursor = ground.mark()
        ground.advance(2.1)
        stamps = [m.time_boot_ms for m in ground.messages("LOCAL_POSITION_NED", cursor)
                  if t0 < m.time_boot_ms <= t0 + 2000]
        assert len(stamps) == pytest.approx(40, abs=1)  # 2 FC seconds at 20 Hz
        assert max(np.diff(stamps)) == pytest.approx(50, abs=STEP_S * 1000)
        assert ground.set_message_interval(msg_id, -1).result == mavlink.MAV_RESULT_ACCEPTED  # stop
        ground.advance(0.1)
        cursor = ground.mark()
        ground.advance(1.5)
        assert ground.messages("LOCAL_POSITION_NED", cursor) == []
    finally:
        assert ground.set_message_interval(msg_id, 0).result == mavlink.MAV_RESULT_ACCEPTED  # default


def test_garbage_datagrams_do_not_crash_the_fc(ground):
    rng = random.Random(1)
    valid = mavlink.MAVLink_command_long_message(1, 1, 183, 0, 0, 0, 0, 0, 0, 0, 0).pack(ground.codec)
    corrupted_crc = valid[:-2] + bytes([valid[-2] ^ 0xFF, valid[-1]])
    garbage = [
        b"", b"\x00", b"\xfd", valid[: len(valid) // 2], corrupted_crc,
        b"\xfd\xff" + bytes(300),  # a MAVLink 2 header announcing more than it carries
        b"\xfe\x09" + bytes(20),  # a MAVLink 1 start
        bytes(rng.randrange(256) for _ in range(2000)),
        bytes(rng.randrange(256) for _ in range(65000)),  # near the largest UDP datagram
    ] + [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) for _ in range(200)]
    for data in garbage:
        ground.send_datagrams([data])
    # The FC parses its link as a byte stream (as PX4 and MAVSDK do per link), so a frame cut
    # by the last garbage datagram may swallow the start of what follows. A run of zero bytes
    # longer than the largest frame (280 bytes) holds no frame marker: every pending frame ends
    # inside it and the parser is back at a frame boundary. After that, everything works.
    ground.send_datagrams([bytes(600)])
    assert ground.command(mavlink.MAV_CMD_DO_SET_SERVO).result == mavlink.MAV_RESULT_UNSUPPORTED
    cursor = ground.mark()
    assert ground.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    ground.wait_for("AUTOPILOT_VERSION", since=cursor)
    cursor = ground.mark()
    ground.advance(0.5)  # the clock still runs: the lockstep loop survived
    assert ground.messages("ATTITUDE", cursor)
    assert ground.param_read("MIS_TAKEOFF_ALT").param_value == MIS_TAKEOFF_ALT_M


def test_inject_failure_routed_to_plant(ground):
    before = ground.advance(0.01)
    ack = ground.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                              mavlink.FAILURE_TYPE_OFF, 1)
    try:
        assert ack.command == mavlink.MAV_CMD_INJECT_FAILURE
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        # The plant applied it, and the FC answered as the autopilot PX4 is (fc/links/routing.py):
        # MAVSDK matches an ACK by its source component = the command's target (1).
        assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)
        assert (ack.target_system, ack.target_component) == (255, 190)
        # result_param2: the simulated time (ms) at which it takes effect: the next step, a
        # whole step of the plant's 2 ms clock, at or after the FC time when it was sent.
        assert ack.result_param2 >= before and ack.result_param2 % 2 == 0
        assert ack.result_param2 <= ground.advance(0.01)
        # The plant applied it: rotor 1's effectiveness is 0.
        assert ground.param_read("SIM_MOT1_EFF", component=PLANT_COMPONENT_ID).param_value == 0.0
    finally:
        ok = ground.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                 mavlink.FAILURE_TYPE_OK, 1)
    assert ok.result == mavlink.MAV_RESULT_ACCEPTED
    ground.advance(0.01)  # it takes effect at the next step
    assert ground.param_read("SIM_MOT1_EFF", component=PLANT_COMPONENT_ID).param_value == 1.0


ROUTED_HARMLESS = (  # every plant command, with arguments that leave the plant as it is
    (mavlink.MAV_CMD_INJECT_FAILURE, (mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OK, 0)),
    (SIM_CMD_ROTOR_EFFECTIVENESS, (0, 1.0)),
    (SIM_CMD_WIND, (0.0, 0.0, 0.0)),
    (SIM_CMD_GUST, (0,)),
    (SIM_CMD_SENSOR_FAULT, (mavlink.FAILURE_UNIT_SENSOR_GYRO, mavlink.FAILURE_TYPE_OK, 0)),
)  # (SIM_CMD_RESET too, but not on the shared FC: it takes the plant back to its start)


def _acks(ground, command: int, since: int) -> list:
    return ground.messages("COMMAND_ACK", since, lambda a: a.command == command)


def test_every_routed_command_is_answered_as_px4_would(ground):
    """Each routed command (sitl_common.sim_protocol.PLANT_COMMANDS), addressed to the autopilot
    (component 1) or broadcast (0), gets exactly one ACK, from the autopilot (1, 1), aimed at
    the sender; addressed to the plant's component, the plant answers for itself (25)."""
    assert {c for c, _ in ROUTED_HARMLESS} | {SIM_CMD_RESET} == set(PLANT_COMMANDS)
    for command, params in ROUTED_HARMLESS:
        for component, source in ((1, 1), (0, 1), (PLANT_COMPONENT_ID, PLANT_COMPONENT_ID)):
            cursor = ground.mark()
            ack = ground.command(command, *params, component=component)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (command, component, ack)
            assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, source), (command, component)
            assert (ack.target_system, ack.target_component) == (255, 190), (command, component)
            ground.advance(0.01)  # (time for a second answer, which must not come)
            assert len(_acks(ground, command, cursor)) == 1, (command, component)
    # A refusal by the plant travels the same way: a bad rotor index, DENIED from the autopilot.
    ack = ground.command(SIM_CMD_ROTOR_EFFECTIVENESS, 7, 1.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and ack.get_srcComponent() == 1


def test_routed_command_answered_failed_when_the_plant_is_silent(tmp_path):
    """A plant that never answers (here: a socket that reads nothing) does not leave the sender
    waiting: the FC answers MAV_RESULT_FAILED after PLANT_ANSWER_TIMEOUT_S of wall time, once."""
    import socket
    import time

    from fc.links.routing import PLANT_ANSWER_TIMEOUT_S
    from tests.support.fc_peer import GcsPeer
    from tests.support.processes import FcProcess

    deaf = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deaf.bind(("127.0.0.1", 0))
    with deaf, GcsPeer() as gcs:
        fc = FcProcess(tmp_path, deaf.getsockname()[1], gcs.port, 0, log=False)
        try:
            gcs.connect(30.0)
            cursor = gcs.mark()
            sent = time.monotonic()
            ack = gcs.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                              mavlink.FAILURE_TYPE_OFF, 1, timeout_s=5.0 * PLANT_ANSWER_TIMEOUT_S, retries=1)
            waited = time.monotonic() - sent
            assert ack.result == mavlink.MAV_RESULT_FAILED and ack.get_srcComponent() == 1
            assert waited >= PLANT_ANSWER_TIMEOUT_S
            gcs.wait_statustext("the plant did not answer", since=cursor)
            time.sleep(PLANT_ANSWER_TIMEOUT_S)
            assert len(_acks(gcs, mavlink.MAV_CMD_INJECT_FAILURE, cursor)) == 1
        finally:
            fc.terminate()


# Commands QGroundControl, MAVSDK and PX4 scripts send to the autopilot, with the answer PX4
# gives on a vehicle like this one (fc/vehicle/command_answers.py; docs/connecting.md).
_M = mavlink
DEFINITE_ANSWERS = (
    (_M.MAV_CMD_RUN_PREARM_CHECKS, (), _M.MAV_RESULT_ACCEPTED),
    (_M.MAV_CMD_PREFLIGHT_CALIBRATION, (1,), _M.MAV_RESULT_DENIED),
    (_M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (0,), _M.MAV_RESULT_ACCEPTED),  # "do nothing"
    (_M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), _M.MAV_RESULT_DENIED),
    (_M.MAV_CMD_PREFLIGHT_STORAGE, (1,), _M.MAV_RESULT_ACCEPTED),
    (_M.MAV_CMD_PREFLIGHT_STORAGE, (2,), _M.MAV_RESULT_DENIED),
    (_M.MAV_CMD_DO_FLIGHTTERMINATION, (0,), _M.MAV_RESULT_ACCEPTED),
    (_M.MAV_CMD_DO_MOTOR_TEST, (1, 0, 10, 1), _M.MAV_RESULT_DENIED),
    (_M.MAV_CMD_DO_VTOL_TRANSITION, (3,), _M.MAV_RESULT_DENIED),
    (_M.MAV_CMD_DO_SET_ROI_NONE, (), _M.MAV_RESULT_UNSUPPORTED),
    (_M.MAV_CMD_IMAGE_START_CAPTURE, (0, 1, 1), _M.MAV_RESULT_UNSUPPORTED),
    (_M.MAV_CMD_DO_GRIPPER, (1, 0), _M.MAV_RESULT_UNSUPPORTED),
    (_M.MAV_CMD_LOGGING_START, (0,), _M.MAV_RESULT_UNSUPPORTED),
    (_M.MAV_CMD_START_RX_PAIR, (), _M.MAV_RESULT_UNSUPPORTED),
    (_M.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,), _M.MAV_RESULT_UNSUPPORTED),
    (31999, (), _M.MAV_RESULT_UNSUPPORTED),  # a command no one knows
)


def test_every_command_gets_one_definite_answer(ground):
    for command, params, result in DEFINITE_ANSWERS:
        cursor = ground.mark()
        ack = ground.command(command, *params)
        assert ack.result == result, (command, params, ack)
        assert (ack.get_srcComponent(), ack.target_system, ack.target_component) == (1, 255, 190)
        ground.advance(0.005)
        assert len(_acks(ground, command, cursor)) == 1, command
        if result == mavlink.MAV_RESULT_DENIED or command in OTHER_COMMANDS:
            assert ground.statustexts(cursor, component=1), f"no reason given for {command}"
    assert ground.find_text("Preflight checks pass") is not None


def test_tunes_are_played_or_refused(ground):
    """PLAY_TUNE (QGC, MAVSDK's tune plugin) has no ACK: a tune is taken quietly (PX4 plays it,
    it is in /fc/mavlink/in), an empty one is refused with a STATUSTEXT."""
    cursor = ground.mark()
    ground.send(mavlink.MAVLink_play_tune_message(1, 1, b"MFT240L8 O4aO5dc O4aO5dc", b""))
    ground.advance(0.005)
    assert ground.statustexts(cursor, component=1) == []
    ground.send(mavlink.MAVLink_play_tune_message(1, 1, b"", b""))
    ground.wait_statustext("Tune refused: empty", since=cursor)


def test_inject_failure_denied_when_disabled(ground):
    assert bytewise_int(ground.param_set("SYS_FAILURE_EN", 0, mavlink.MAV_PARAM_TYPE_INT32).param_value) == 0
    try:
        cursor = ground.mark()
        ack = ground.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                                  mavlink.FAILURE_TYPE_OFF, 1)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert ack.get_srcComponent() == 1  # the FC refused it; the plant never saw it
        ground.wait_statustext("SYS_FAILURE_EN", since=cursor)
        assert ground.param_read("SIM_MOT1_EFF", component=PLANT_COMPONENT_ID).param_value == 1.0
    finally:
        assert bytewise_int(ground.param_set("SYS_FAILURE_EN", 1, mavlink.MAV_PARAM_TYPE_INT32).param_value) == 1


# ------------------------------------------------------------------------------ takeoff, hover, land


def test_takeoff_accepted_while_disarmed(takeoff_flight):
    f = takeoff_flight
    assert not armed(f.values["hb_before"]) and f.values["hb_before"].custom_mode == HOLD
    assert f.acks["takeoff"].result == mavlink.MAV_RESULT_ACCEPTED  # QGC arms only after this
    assert not armed(f.values["hb_takeoff"])
    assert f.values["hb_takeoff_next"].custom_mode == TAKEOFF and not armed(f.values["hb_takeoff_next"])
    assert f.acks["arm"].result == mavlink.MAV_RESULT_ACCEPTED


def test_takeoff_climbs_to_mis_takeoff_alt_and_reports_hold(takeoff_flight):
    f = takeoff_flight
    hb = f.values["hb_hold"]
    assert hb.custom_mode == HOLD and armed(hb) and hb.system_status == mavlink.MAV_STATE_ACTIVE
    # After settling (2 s after Hold is reported), z = −MIS_TAKEOFF_ALT above home (z = 0).
    settled = [m for m in f.positions("hold", "land") if m.time_boot_ms >= hb.fc_time_ms + 2000]
    assert settled
    for m in settled:
        assert m.z == pytest.approx(-MIS_TAKEOFF_ALT_M, abs=0.3)
        assert math.hypot(m.x, m.y) < 0.3
    states = {m.landed_state for m in f.rec.messages("EXTENDED_SYS_STATE", f.marks["arm"]) if m.peer_index < f.marks["land"]}
    assert mavlink.MAV_LANDED_STATE_TAKEOFF in states and mavlink.MAV_LANDED_STATE_IN_AIR in states


def test_takeoff_and_hover_hold_within_5cm(takeoff_flight):
    """INTSMC holds the takeoff point: in still air with noise-free sensors, once settled the
    position stays within 5 cm for 3 s of FC time."""
    f = takeoff_flight
    hold_point = np.array([0.0, 0.0, -MIS_TAKEOFF_ALT_M])  # above home (the plant starts at the origin)
    samples = [(m.time_boot_ms, np.array([m.x, m.y, m.z])) for m in f.positions("arm", "land")]
    errors = [(t, float(np.linalg.norm(p - hold_point))) for t, p in samples]
    t_arm = f.times_ms["arm"]
    settle = next((t for t, e in errors if e < 0.05), None)
    assert settle is not None, "never within 5 cm of the hold point"
    assert settle - t_arm <= 6000  # 2.5 m at MPC_TKO_SPEED 1.5 m/s, jerk-limited, plus settling
    window = [(t, e) for t, e in errors if settle <= t <= settle + 3000]
    assert window[-1][0] - window[0][0] >= 2900
    worst = max(e for _, e in window)
    assert worst < 0.05, f"left the 5 cm ball: {worst:.3f} m"
    # Still air, exact sensors: nothing leaves a steady error; it keeps converging.
    assert window[-1][1] < 0.01


def test_land_touchdown_and_auto_disarm(takeoff_flight):
    f = takeoff_flight
    g = f.rec
    assert f.values["disarm_param"].param_value == COM_DISARM_LAND_S
    assert f.acks["land"].result == mavlink.MAV_RESULT_ACCEPTED
    assert f.values["hb_land"].custom_mode == LAND and armed(f.values["hb_land"])
    states = [m for m in g.messages("EXTENDED_SYS_STATE", f.marks["land"])]
    assert mavlink.MAV_LANDED_STATE_LANDING in {m.landed_state for m in states}
    assert states[-1].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    final = g.messages("LOCAL_POSITION_NED", f.marks["land"])[-1]
    assert final.z == pytest.approx(0.0, abs=0.05)  # on the ground at home
    hb = f.values["hb_disarmed"]
    assert not armed(hb) and hb.system_status == mavlink.MAV_STATE_STANDBY
    _, t_landed = g.find_text("landing detected", f.marks["land"])
    _, t_disarmed = g.find_text("disarmed by landing", f.marks["land"])
    # COM_DISARM_LAND after the touchdown was detected, to within the 20 ms telemetry period.
    assert (t_disarmed - t_landed) / 1000 == pytest.approx(COM_DISARM_LAND_S, abs=0.025)
    # The log has the exact times: the status record of the disarm vs. that of the touchdown.
    status = finished_topic(f.log_path, "/fc/status")
    t_ground = next(t for t, r in status if r["landed_state"] == 1 and r["mode"] == "LAND")
    t_off = next(t for t, r in status if t >= t_ground and not r["armed"])
    assert (t_off - t_ground) / 1e9 == pytest.approx(COM_DISARM_LAND_S, abs=STEP_S)


# ------------------------------------------------------------------------------ offboard


def test_offboard_accepted_after_streaming_setpoints(offboard_flight):
    f = offboard_flight
    assert f.acks["arm"].result == mavlink.MAV_RESULT_ACCEPTED
    assert f.acks["offboard"].result == mavlink.MAV_RESULT_ACCEPTED
    assert f.values["hb_offboard"].custom_mode == OFFBOARD and armed(f.values["hb_offboard"])
    assert mavutil.mode_string_v10(f.values["hb_offboard"]) == "OFFBOARD"


def test_offboard_position_step_reached(offboard_flight):
    """A 1 m step: the reference is jerk-limited (MPC_JERK_AUTO 4 m/s³, MPC_ACC_HOR 3 m/s²),
    which alone needs 2 s for 1 m; within 0.1 m by 3.5 s and it stays there."""
    f = offboard_flight
    target = np.array(f.values["target"])
    t_step = f.times_ms["step"]
    samples = [(m.time_boot_ms, float(np.linalg.norm(np.array([m.x, m.y, m.z]) - target)))
               for m in f.positions("step", "stop")]
    reached = next((t for t, e in samples if e < 0.1), None)
    assert reached is not None, f"closest {min(e for _, e in samples):.3f} m"
    assert reached - t_step <= 3500
    assert max(e for t, e in samples if t >= reached) < 0.1
    # Before the step it held the start point.
    start = np.array(f.values["start"])
    before = [np.linalg.norm(np.array([m.x, m.y, m.z]) - start) for m in f.positions("offboard", "step")]
    assert max(before) < 0.05


def test_offboard_loss_switches_to_hold(offboard_flight):
    f = offboard_flight
    text, t_lost = f.values["lost_text"]
    assert "Hold" in text
    assert f.values["hb_hold"].custom_mode == HOLD and armed(f.values["hb_hold"])
    # FC time from the last setpoint to the switch (as the newest telemetry before the
    # STATUSTEXT tells, 10 ms resolution): more than COM_OF_LOSS_T, as the setpoint applied no
    # earlier than the peer last saw; at most the transport lag of one setpoint more.
    elapsed_s = (t_lost - f.times_ms["last_setpoint"]) / 1000
    assert COM_OF_LOSS_T_S - 0.010 < elapsed_s <= COM_OF_LOSS_T_S + 0.25
    # And it holds where it was (no jump): within 5 cm of the target afterwards.
    after = f.rec.messages("LOCAL_POSITION_NED", f.values["hb_hold"].peer_index)
    target = np.array(f.values["target"])
    assert max(np.linalg.norm(np.array([m.x, m.y, m.z]) - target) for m in after) < 0.05


# ------------------------------------------------------------------------------ log


FC_CHANNELS = ("/fc/control", "/fc/status", "/fc/commands", "/fc/params", "/fc/log")


def test_every_message_on_a_link_takes_the_next_sequence_number(takeoff_flight):
    # MAVLink: seq counts the messages a system's component sends on a link (QGC and MAVProxy
    # compute link loss from its gaps). Telemetry, heartbeats, texts, ACKs: one count.
    seqs = [m.get_seq() for m in takeoff_flight.rec.history
            if m.get_srcSystem() == 1 and m.get_srcComponent() == 1 and m.get_type() != "BAD_DATA"]
    assert len(seqs) > 500
    gaps = [(b - a) % 256 for a, b in zip(seqs, seqs[1:])]
    assert gaps.count(1) == len(gaps)  # (loopback UDP loses nothing)


def test_sigterm_finishes_the_log(takeoff_flight):
    assert takeoff_flight.exit_code == 128 + signal.SIGTERM
    assert is_finished(takeoff_flight.log_path)


def test_log_channels_and_command_results(takeoff_flight):
    path = takeoff_flight.log_path
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: counts.get(cid, 0) for cid, c in summary.channels.items()}
    for topic in FC_CHANNELS:
        assert by_topic.get(topic, 0) > 0, f"{topic} is empty: {by_topic}"
    # One /fc/control record per 2 ms control step.
    control = finished_topic(path, "/fc/control")
    span_s = (control[-1][0] - control[0][0]) / 1e9
    assert len(control) == pytest.approx(span_s / STEP_S + 1, abs=1)
    assert {"status", "estimate", "reference", "outer", "inner", "allocation"} <= set(control[-1][1])
    commands = [r for _, r in finished_topic(path, "/fc/commands") if "command" in r]
    by_command = {r["command"]["command"]: r for r in commands}
    for cmd in (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_LAND,
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL):
        assert by_command[cmd]["results"][0]["result"] == mavlink.MAV_RESULT_ACCEPTED
    params = [r for _, r in finished_topic(path, "/fc/params") if r.get("name") == "COM_DISARM_LAND"]
    assert params and params[-1]["value"] == COM_DISARM_LAND_S
    texts = [r["message"] for _, r in finished_topic(path, "/fc/log")]
    assert "Takeoff complete" in texts and "Disarmed by landing" in texts


def test_sigkill_leaves_a_readable_prefix(tmp_path):
    with Stack(tmp_path, fc_args=("--script-hold",)) as stack:
        g = stack.gcs
        g.advance(0.2)
        assert g.command(mavlink.MAV_CMD_DO_SET_SERVO).result == mavlink.MAV_RESULT_UNSUPPORTED
        g.advance(1.0)  # the log closes a chunk every 0.25 s of FC time
        path = stack.fc.log_path
        assert stack.fc.terminate(signal.SIGKILL) == -signal.SIGKILL
        assert not is_finished(path)
        commands = [r for _, r in read_topic(path, "/fc/commands") if "command" in r]
        assert any(r["command"]["command"] == mavlink.MAV_CMD_DO_SET_SERVO
                   and r["results"][0]["result"] == mavlink.MAV_RESULT_UNSUPPORTED for r in commands)
        # At most the last 0.25 s of the 1.2 s of 500 Hz control steps are lost.
        assert len(read_topic(path, "/fc/control")) >= (1.2 - 0.25) / STEP_S
