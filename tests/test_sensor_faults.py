"""Sensor faults (docs/sensor-faults.md): the plant process sends what each failure unit × type
says, logs it, refuses what it does not simulate, and repeats itself under the same seed; the
FC sees each fault (SYS_STATUS health, STATUSTEXT, arming) and acts on it in flight (the
incremental terms on a gyro fault, the position-loss failsafe on an odometry loss).

Plant runs are lockstep against a pymavlink peer (tests/support/sim_peer.py); FC runs are the
real plant + FC with the product's ground link. Every bound comes from the fault's definition,
the sensor models or the protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sitl.sensors.faults import GYRO_RANGE_RAD_S, PRESSURE_RANGE_HPA, FaultMagnitudes
from sitl_common.mavlink_io import mavlink
from sitl_common.mcap_log import read_topic
from sitl_common.sim_protocol import PLANT_COMPONENT_ID, SIM_CMD_SENSOR_FAULT, rotor_speed_to_control
from tests.support.processes import PlantProcess
from tests.support.sim_peer import SimPeer

HOVER_RAD_S = 708.4846323202252
STEP_US = 2000
IN_AIR = ("--set", "start.in_air=true", "--set", "start.position_ned_m=[0.0, 0.0, -4.0]")
M = FaultMagnitudes()
U, T = mavlink, mavlink  # (FAILURE_UNIT_*, FAILURE_TYPE_* names)

# One lockstep run, faults at set times (s): (time, unit, type). Rotor 1 a little faster than
# the others, so the vehicle rolls, pitches and yaws slowly: the gyro and the odometry move.
SCHEDULE = (
    (0.100, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_STUCK),
    (0.200, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_OK),
    (0.100, U.FAILURE_UNIT_SENSOR_ACCEL, T.FAILURE_TYPE_OFF),
    (0.150, U.FAILURE_UNIT_SENSOR_ACCEL, T.FAILURE_TYPE_OK),
    (0.100, U.FAILURE_UNIT_SENSOR_MAG, T.FAILURE_TYPE_WRONG),
    (0.100, U.FAILURE_UNIT_SENSOR_BARO, T.FAILURE_TYPE_GARBAGE),
    (0.200, U.FAILURE_UNIT_SENSOR_GPS, T.FAILURE_TYPE_OFF),
    (0.100, U.FAILURE_UNIT_SENSOR_VIO, T.FAILURE_TYPE_SLOW),
    (0.300, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_DELAYED),
    (0.300, U.FAILURE_UNIT_SENSOR_VIO, T.FAILURE_TYPE_INTERMITTENT),
)
RUN_STEPS = 320  # to t = 0.64 s


def _command(peer: SimPeer, cmd: int, *params: float) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    peer.send(mavlink.MAVLink_command_long_message(1, PLANT_COMPONENT_ID, cmd, 0, *p))


def _acks(peer: SimPeer, n: int) -> list:
    return [peer.wait_for("COMMAND_ACK") for _ in range(n)]


def _faulted_run(tmp_path, name: str) -> tuple[list, list, list]:
    """The scheduled run: (steps, the ACKs of the schedule and of the bad requests, events)."""
    (tmp_path / name).mkdir()
    controls = [rotor_speed_to_control(HOVER_RAD_S * 1.01)] + [rotor_speed_to_control(HOVER_RAD_S)] * 3
    with PlantProcess(tmp_path / name, *IN_AIR) as plant:
        peer = SimPeer(plant.address)
        try:
            peer.hello()
            for t, unit, kind in SCHEDULE:
                _command(peer, SIM_CMD_SENSOR_FAULT, unit, kind, 0, t)
            # Refused, each with nothing applied: a unit not simulated, a second instance, a type
            # MAVLink does not define, a unit that is not a whole number.
            _command(peer, mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_AIRSPEED, T.FAILURE_TYPE_OFF, 0)
            _command(peer, mavlink.MAV_CMD_INJECT_FAILURE, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_OFF, 2)
            _command(peer, mavlink.MAV_CMD_INJECT_FAILURE, U.FAILURE_UNIT_SENSOR_GYRO, 8, 0)
            _command(peer, mavlink.MAV_CMD_INJECT_FAILURE, 0.5, T.FAILURE_TYPE_OFF, 0)
            acks = _acks(peer, len(SCHEDULE) + 4)
            steps = []
            for _ in range(RUN_STEPS):
                step = peer.next_step()
                peer.actuate(step.time_usec, controls)
                steps.append(step)
            texts = peer.texts()
        finally:
            peer.close()
    events = [m for _, m in read_topic(plant.log_path, "/plant/events")]
    return steps, acks, events + [{"texts": texts}]


@pytest.fixture(scope="module")
def faulted(tmp_path_factory):
    return _faulted_run(tmp_path_factory.mktemp("sensor_faults"), "a")


def _by_time(steps, kind):
    return {st.time_usec: st.one(kind) for st in steps if kind in st.messages}


def test_each_fault_is_acknowledged_at_its_time_and_logged(faulted):
    steps, acks, events = faulted
    scheduled = [a for a in acks if a.command == SIM_CMD_SENSOR_FAULT]
    assert [a.result for a in scheduled] == [mavlink.MAV_RESULT_ACCEPTED] * len(SCHEDULE)
    assert sorted(a.result_param2 for a in scheduled) == sorted(round(t * 1000) for t, _, _ in SCHEDULE)
    faults = [e for e in events if e.get("kind") == "SensorFaultEvent"]
    logged = sorted((round(e["t_s"], 6), e["event"]["unit"], e["event"]["kind"]) for e in faults)
    assert logged == sorted((t, u, k) for t, u, k in SCHEDULE)
    names = {(e["sensor_fault"]["unit"], e["sensor_fault"]["type"]) for e in faults}
    assert ("gyro", "STUCK") in names and ("vio", "INTERMITTENT") in names
    last = faults[-1]["sensor_fault"]["in_force"]  # (log order: the last applied)
    assert last == {"mag": "WRONG", "baro": "GARBAGE", "gps": "OFF", "gyro": "DELAYED", "vio": "INTERMITTENT"}
    assert all(e["description"] for e in faults)


def test_bad_unit_type_and_instance_are_refused_and_change_nothing(faulted):
    steps, acks, events = faulted
    refused = [(a.result) for a in acks if a.command == mavlink.MAV_CMD_INJECT_FAILURE]
    # Not simulated (PX4's simulator answers UNSUPPORTED): airspeed, a second gyro; malformed:
    # type 8, unit 0.5 (DENIED).
    assert sorted(refused) == sorted([mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_UNSUPPORTED,
                                      mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_DENIED])
    texts = " | ".join(events[-1]["texts"])  # the plant's STATUSTEXTs: each refusal says why
    assert "AIRSPEED" in texts and "instance 2" in texts and "FAILURE_TYPE" in texts and "whole number" in texts
    assert len([e for e in events if e.get("kind") == "SensorFaultEvent"]) == len(SCHEDULE)


def test_gyro_stuck_holds_the_first_faulted_sample_then_ok_clears(faulted):
    steps = faulted[0]
    sensor = _by_time(steps, "HIL_SENSOR")
    gyro = {t: (m.xgyro, m.ygyro, m.zgyro) for t, m in sensor.items()}
    stuck = [gyro[t] for t in range(100_000, 200_000, STEP_US)]
    assert len(set(stuck)) == 1 and stuck[0] != (0.0, 0.0, 0.0)
    # the true rate moved on meanwhile (the ground truth, every 10th step)
    truth = _by_time(steps, "HIL_STATE_QUATERNION")
    assert truth[180_000].rollspeed != pytest.approx(stuck[0][0], abs=1e-6)
    # cleared at 0.2 s: the reading is the truth again (noise-free gyro = true rate, float32)
    assert gyro[200_000][0] == truth[200_000].rollspeed


def test_accel_off_clears_its_fields_updated_bits_only(faulted):
    sensor = _by_time(faulted[0], "HIL_SENSOR")
    assert sensor[98_000].fields_updated == 0x1BFF
    off = sensor[120_000]
    assert off.fields_updated == 0x1BFF & ~0x7  # gyro, mag, baro still updated
    assert (off.xacc, off.yacc, off.zacc) == (0.0, 0.0, 0.0)
    assert sensor[150_000].fields_updated & 0x7 == 0x7  # OK at 0.15 s


def test_mag_wrong_is_the_stated_offset_and_baro_garbage_in_range(faulted):
    sensor = _by_time(faulted[0], "HIL_SENSOR")
    jump = sensor[100_000].xmag - sensor[98_000].xmag
    trend = sensor[98_000].xmag - sensor[96_000].xmag  # the field turning with the vehicle, per step
    assert jump - trend == pytest.approx(M.mag_offset_gauss, abs=1e-5)
    pressures = [sensor[t].abs_pressure for t in range(100_000, 200_000, STEP_US)]
    assert all(PRESSURE_RANGE_HPA[0] <= p <= PRESSURE_RANGE_HPA[1] for p in pressures)
    assert len(set(pressures)) == len(pressures)  # a new draw every sample
    assert np.std(pressures) > 100.0  # uniform over 800 hPa: σ ≈ 231 hPa


def test_gps_off_and_vio_slow_and_intermittent_change_what_is_sent(faulted):
    steps = faulted[0]
    gps_times = [st.time_usec for st in steps if "HIL_GPS" in st.messages]
    assert [t for t in gps_times if t < 200_000] == [0, 100_000]  # 10 Hz until off at 0.2 s
    assert not [t for t in gps_times if t >= 200_000]
    odometry = [st.time_usec for st in steps if "ODOMETRY" in st.messages]
    slow = [t for t in odometry if 100_000 <= t < 300_000]
    assert slow == list(range(100_000, 300_000, M.slow_factor * STEP_US))  # one in ten from the fault on
    spells = [t for t in odometry if t >= 300_000]
    sent = len(spells) / ((steps[-1].time_usec - 300_000) / STEP_US + 1)
    assert 0.0 < sent < 1.0  # on and off spells (mean 0.25 s each)


def test_gyro_delayed_is_the_reading_of_delay_s_earlier(faulted):
    steps = faulted[0]
    sensor = _by_time(steps, "HIL_SENSOR")
    truth = _by_time(steps, "HIL_STATE_QUATERNION")
    delay_us = round(M.delay_s * 1e6)
    # From 0.3 s + delay on, the gyro sent at t is the true rate of t − delay (truth every 20 ms).
    for t in range(300_000 + delay_us, steps[-1].time_usec + 1, 20_000):
        if t - delay_us in truth:
            assert sensor[t].xgyro == truth[t - delay_us].rollspeed
    # before the delay's worth of history existed, the first faulted sample was held
    assert sensor[300_000 + 10 * STEP_US].xgyro == sensor[300_000].xgyro


def test_same_seed_same_faulted_datagrams(tmp_path, faulted):
    again = _faulted_run(tmp_path, "b")[0]
    first = faulted[0]

    def payload(steps):
        return [(st.time_usec, tuple(sorted((k, tuple(str(m.to_dict()) for m in v)) for k, v in st.messages.items())))
                for st in steps]

    assert payload(again) == payload(first)


def test_garbage_gyro_draws_from_the_sensor_range():
    from plant_sitl.sensors.faults import FailureType, FailureUnit, SensorFaults

    faults = SensorFaults(3, 0.002, {u: 1 for u in FailureUnit})
    faults.set(FailureUnit.GYRO, FailureType.GARBAGE)
    draws = np.array([faults._garbage(FailureUnit.GYRO, faults._units[FailureUnit.GYRO].rng, np.zeros(3))
                      for _ in range(2000)])
    assert np.all(np.abs(draws) <= GYRO_RANGE_RAD_S)
    assert draws.max() > 0.9 * GYRO_RANGE_RAD_S and draws.min() < -0.9 * GYRO_RANGE_RAD_S
    assert math.isclose(GYRO_RANGE_RAD_S, math.radians(2000.0))


# ------------------------------------------------------------------------------ the FC's view

from fc.params.wire import bytewise_int  # noqa: E402
from tests.support.processes import IN_AIR_2M, Stack  # noqa: E402

FORCE = 21196
HOLD, LAND = (4 << 16) | (3 << 24), (4 << 16) | (6 << 24)  # PX4 custom modes AUTO.LOITER, AUTO.LAND
SYS_STATUS_BITS = {"gyro": mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, "accel": mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                   "mag": mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG, "baro": mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                   "gps": mavlink.MAV_SYS_STATUS_SENSOR_GPS, "vio": mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION}


def _inject(g, unit: int, kind: int, instance: int = 0):
    ack = g.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, kind, instance)
    assert ack.get_srcComponent() == 1 and ack.result == mavlink.MAV_RESULT_ACCEPTED, ack
    return ack


def _healthy(g, name: str, since: int, want: bool, timeout_s: float = 10.0):
    bit = SYS_STATUS_BITS[name]
    return g.wait_for("SYS_STATUS", timeout_s, lambda m: m.onboard_control_sensors_present & bit
                      and bool(m.onboard_control_sensors_health & bit) == want, since=since,
                      what=f"SYS_STATUS with {name} {'healthy' if want else 'unhealthy'}")


# On the ground (PX4: the preflight checks): each fault the FC can see makes the sensor unhealthy
# in SYS_STATUS with PX4's text, refuses arming where PX4 does, and recovers on OK.
GROUND_CASES = (  # unit name, failure unit, type, the reason in the text, arming refused
    ("gyro", U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_OFF, "TIMEOUT", True),
    ("accel", U.FAILURE_UNIT_SENSOR_ACCEL, T.FAILURE_TYPE_GARBAGE, "RANGE", True),
    ("mag", U.FAILURE_UNIT_SENSOR_MAG, T.FAILURE_TYPE_GARBAGE, "RANGE", True),
    ("baro", U.FAILURE_UNIT_SENSOR_BARO, T.FAILURE_TYPE_WRONG, "INCONSISTENT", True),
    ("gps", U.FAILURE_UNIT_SENSOR_GPS, T.FAILURE_TYPE_WRONG, "INCONSISTENT", False),
    ("gps", U.FAILURE_UNIT_SENSOR_GPS, T.FAILURE_TYPE_OFF, "TIMEOUT", False),
    ("vio", U.FAILURE_UNIT_SENSOR_VIO, T.FAILURE_TYPE_OFF, "TIMEOUT", True),
)
DISPLAY = {"gyro": "Gyro", "accel": "Accel", "mag": "Compass", "baro": "Baro", "gps": "GPS", "vio": "Vision position"}


def test_faults_show_in_sys_status_texts_and_arming(tmp_path):
    with Stack(tmp_path) as stack:
        g = stack.gcs
        assert bytewise_int(g.param_set("SYS_FAILURE_EN", 1, mavlink.MAV_PARAM_TYPE_INT32).param_value) == 1
        assert g.set_message_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 50_000).result == mavlink.MAV_RESULT_ACCEPTED
        for name in SYS_STATUS_BITS:
            _healthy(g, name, g.mark(), True)
        for name, unit, kind, reason, refuses_arming in GROUND_CASES:
            cursor = g.mark()
            _inject(g, unit, kind)
            _healthy(g, name, cursor, False)
            g.wait_statustext(f"{DISPLAY[name]} #0 fail: {reason}", 5.0, since=cursor)
            arm = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if refuses_arming:
                assert arm.result == mavlink.MAV_RESULT_DENIED, (name, arm)
                g.wait_statustext(f"Preflight Fail: {DISPLAY[name]} #0 {reason}", 5.0, since=cursor)
            else:  # PX4's COM_ARM_WO_GPS 1: arming without GPS
                assert arm.result == mavlink.MAV_RESULT_ACCEPTED, (name, arm)
                assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
            cursor = g.mark()
            _inject(g, unit, T.FAILURE_TYPE_OK)
            _healthy(g, name, cursor, True)
            g.wait_statustext(f"{DISPLAY[name]} #0 ok", 5.0, since=cursor)
        # A stuck sensor at rest is the truth (the plant's sensors are noise-free): not flagged.
        cursor = g.mark()
        _inject(g, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_STUCK)
        g.wait_fc_seconds(0.5)
        assert all(m.onboard_control_sensors_health & SYS_STATUS_BITS["gyro"] for m in g.messages("SYS_STATUS", cursor))
    events = [m for _, m in read_topic(stack.plant.log_path, "/plant/events") if m["kind"] == "SensorFaultEvent"]
    assert [(e["sensor_fault"]["unit"], e["sensor_fault"]["type"]) for e in events] == [
        pair for name, _, kind, _, _ in GROUND_CASES
        for pair in ((name, T.enums["FAILURE_TYPE"][kind].name.removeprefix("FAILURE_TYPE_")), (name, "OK"))
    ] + [("gyro", "STUCK")]


def _terms(log_path, field: str) -> list[tuple[float, np.ndarray]]:
    """(t [s], the rotational loop's `field`) from /fc/control/terms."""
    from tests.support.logs import finished_topic

    return [(t * 1e-9, np.asarray(m["inner"][field], dtype=float)) for t, m in finished_topic(log_path, "/fc/control/terms")]


def test_in_flight_gyro_garbage_reaches_the_incremental_terms_and_odometry_loss_lands(tmp_path):
    """Hold at 2 m: a 0.25 s gyro GARBAGE burst goes straight into INTSMC's measured angular
    acceleration η̈0 (its incremental term) and is flagged; then the odometry goes OFF: the
    position-loss failsafe lands the vehicle on inertial dead reckoning and disarms it."""
    with Stack(tmp_path, plant_args=IN_AIR_2M, fc_args=("--script-hold",)) as stack:
        g = stack.gcs  # (the FC's clock held: every fault at an exact FC time, the run repeatable)
        bytewise_int(g.param_set("SYS_FAILURE_EN", 1, mavlink.MAV_PARAM_TYPE_INT32).param_value)
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
        g.advance(1.0)
        cursor = g.mark()
        t_on = _inject(g, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_GARBAGE).result_param2 / 1000
        g.advance(0.25)
        t_off = _inject(g, U.FAILURE_UNIT_SENSOR_GYRO, T.FAILURE_TYPE_OK).result_param2 / 1000
        g.advance(0.05)
        g.wait_statustext("Gyro #0 fail: INCONSISTENT", 5.0, since=cursor)
        g.advance(4.0)  # recovered and settled in Hold
        cursor = g.mark()
        t_loss = _inject(g, U.FAILURE_UNIT_SENSOR_VIO, T.FAILURE_TYPE_OFF).result_param2 / 1000
        g.advance(0.3)
        g.wait_statustext("Vision position #0 fail: TIMEOUT", 5.0, since=cursor)
        g.wait_statustext("Local position lost: switching to Land", 5.0, since=cursor)
        g.advance(15.0, timeout_s=120.0)  # 2 m at MPC_LAND_SPEED 0.7 m/s, the land detector, the disarm
        hb = g.heartbeat_now()
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    texts = g.texts(cursor)
    assert "Disarmed by landing" in " | ".join(texts), texts
    # Land held the point where the position was lost, on dead reckoning (the plant's truth).
    state = [(t * 1e-9, m) for t, m in read_topic(stack.plant.log_path, "/plant/state")]
    loss = next(m for t, m in state if t >= t_loss)
    final = state[-1][1]
    assert final["on_ground"] and not final["crashed"]
    drift = math.dist(final["position_ned_m"][:2], loss["position_ned_m"][:2])
    # (dead reckoning starts from the last odometry, 0.1 s old when the timeout trips, propagated
    # across that gap with the IMU of its end; the noise-free IMU adds little over the landing)
    assert drift < 0.5
    ydd = _terms(stack.fc.log_path, "y_ddot_0")
    quiet = max(float(np.abs(v).max()) for t, v in ydd if t_on - 0.5 <= t < t_on)
    burst = max(float(np.abs(v).max()) for t, v in ydd if t_on <= t < t_off + 0.02)
    # The largest angular acceleration the rotors can give (roll: two rotors at ω_max, two at
    # ω_min, on the lateral arm): what a true η̈0 can never exceed; the garbage's (±35 rad/s every
    # 2 ms) does, several times over.
    from sitl_common.airframe import BEBOP2 as b

    roll_max = (2 * b.thrust_coeff_n_per_rad2_s2 * (b.rotor_speed_max_rad_s ** 2 - b.rotor_speed_min_rad_s ** 2)
                * b.arm_lateral_m / b.ixx_kg_m2)  # ≈ 440 rad/s²
    assert quiet < 0.1 * roll_max
    assert burst > 2 * roll_max


# ------------------------------------------------------------------------------ scenario files


def test_scenario_file_times_sensor_faults(tmp_path):
    """[[sensor_faults]] in a scenario file: checked at load, sent with their effect time, applied
    by the plant at that step and recorded in run.json."""
    import json
    import subprocess
    import sys

    from ground.scenario import load_scenario
    from sitl_common.config_io import ConfigError
    from tests.support.processes import REPO

    path = REPO / "tests" / "scenarios" / "short_gyro_fault.toml"
    scenario = load_scenario(str(path))
    assert [(f.time_s, f.unit, f.type) for f in scenario.sensor_faults] == [(1.0, "gyro", "delayed"), (2.0, "gyro", "ok")]
    bad = tmp_path / "bad.toml"
    bad.write_text(f'extends = "{path}"\n[[sensor_faults]]\ntime_s = 1.0\nunit = "lidar"\ntype = "off"\n')
    with pytest.raises((ConfigError, ValueError), match="unit must be one of"):
        load_scenario(str(bad))
    result = subprocess.run([sys.executable, "-m", "ground", "scenario", str(path), "--log-dir", str(tmp_path),
                             "--run-name", "run", "--quiet", "--no-figures", "--spin", "0"], cwd=REPO,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr + result.stdout
    run = tmp_path / "run" / "intsmc"
    events = [m for _, m in read_topic(run / "plant.mcap", "/plant/events") if m["kind"] == "SensorFaultEvent"]
    assert [(round(e["t_s"], 6), e["sensor_fault"]["unit"], e["sensor_fault"]["type"]) for e in events] == [
        (1.0, "gyro", "DELAYED"), (2.0, "gyro", "OK")]
    assert json.loads((run / "run.json").read_text())["sensor_faults"][0]["type"] == "delayed"
