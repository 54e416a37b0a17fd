"""Killed processes, issue 10 item 5 (docs/security.md, "Killed processes"): kill -9 of the plant
and of the FC in a realtime hover at 2.5 m, real processes on loopback UDP.

The plant killed: the FC says so within 1 s (STATUSTEXT "simulator lost", HEARTBEAT in
MAV_STATE_EMERGENCY: it is armed and has no sensors), stays up and answers the GCS (a
COMMAND_LONG; an arming is refused while the plant is gone), and when a plant is started again
(it writes its port to the same port file, which the FC re-reads) its clock beginning at t = 0
is taken as a new session: the FC says so, is disarmed, and takes off again to 2.5 m.

The FC killed: the realtime plant holds the last command for its 0.2 s (clock.command_hold_s),
then stops the rotors and logs it; the vehicle falls (and crashes: a real quadrotor would). A
new FC is accepted as the plant's peer once the old one has been silent for peer.release_s
(1 s), resets the simulation (MAV_CMD_USER_4, routed) and takes off again.

In every case the killed process's MCAP file reads back, with its per-step records up to at
most 0.3 s before the kill (the issue's bar; the writers close a chunk every 0.25 s of log time,
sitl_common/mcap_log.py), and the survivor's file is complete.
"""

from __future__ import annotations

import math
import re
import signal
import time

import numpy as np
import pytest

from sitl_common.mavlink_io import mavlink
from sitl_common.mcap_log import LogFile
from sitl_common.sim_protocol import FC_COMPONENT_ID, SIM_CMD_RESET
from tests.support.fc_peer import GcsPeer
from tests.support.once import once_per_run
from tests.support.processes import FcProcess, PlantProcess

# One realtime stack serves the module (a minute of flights, more on a loaded machine).
pytestmark = pytest.mark.timeout(900)

HOLD = 50593792  # PX4 AUTO / LOITER
NAN7 = (math.nan,) * 7
TAKEOFF_ALT_M = 2.5
NOTICE_BAR_S = 1.0  # the FC notices a killed plant within this (issue 10)
LOG_BAR_MS = 300  # each killed process's log reads back up to this before the kill
COMMAND_HOLD_MS = 200  # the plant's clock.command_hold_s
REALTIME = ("--mode", "realtime")


def armed(hb) -> bool:
    return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def take_off(g: GcsPeer, timeout_s: float = 60.0) -> int:
    """QGC-style takeoff to 2.5 m and a second settled in Hold; the FC time (ms) then. (Commands
    re-sent for up to 10 s: a loaded machine may not run the FC for seconds.)"""
    assert g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN7, timeout_s=10.0, retries=10).result == mavlink.MAV_RESULT_ACCEPTED
    arm = g.mark()
    assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=10.0, retries=10).result == mavlink.MAV_RESULT_ACCEPTED
    g.wait_for("HEARTBEAT", timeout_s, lambda m: m.custom_mode == HOLD and armed(m), since=arm)
    near = g.wait_for("LOCAL_POSITION_NED", timeout_s, lambda m: abs(m.z + TAKEOFF_ALT_M) < 0.05, since=arm)
    return g.wait_fc_time(near.time_boot_ms + 1000, timeout_s=timeout_s)


def last_step_ms(path, topic: str) -> float:
    """The newest log time [ms] of `topic` in the MCAP file at `path` (read as it is on disk)."""
    return float(LogFile(path).log_times(topic).max()) / 1e6


@pytest.fixture(scope="module")
def plant_killed(tmp_path_factory):
    seen = once_per_run("plant-killed", tmp_path_factory, kill_the_plant)
    return {**seen, "fc_log": LogFile(seen["fc_log"]), "plant2_log": LogFile(seen["plant2_log"])}


def kill_the_plant(tmp) -> dict:
    port_file = tmp / "plant.port"
    seen: dict = {}
    plant = PlantProcess(tmp / "plant1", *REALTIME, port_file=port_file)
    g = GcsPeer()
    fc = restarted = None
    try:
        fc = FcProcess(tmp / "fc", port_file, g.port, 0)
        g.connect(30.0)
        g.wait_for("ATTITUDE", 30.0, since=0)
        g.stream_position(50.0)
        take_off(g)
        seen["kill_ms"] = g.fc_time_ms
        mark = g.mark()
        plant.proc.kill()
        killed = time.monotonic()
        seen["lost_text"] = g.wait_statustext("simulator lost", 5.0, since=mark)
        seen["text_s"] = time.monotonic() - killed
        seen["lost_hb"] = g.wait_for("HEARTBEAT", 5.0, lambda m: m.system_status == mavlink.MAV_STATE_EMERGENCY,
                                     since=mark, component=FC_COMPONENT_ID)
        seen["hb_s"] = time.monotonic() - killed
        # Up and answering: a request, and an arming refused (no sensors).
        seen["request_ack"] = g.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
        seen["arm_ack"] = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result
        seen["fc_alive"] = fc.alive()
        plant.terminate()  # (reaped: it is dead already)
        # The files as they are now: the killed plant's, and the running FC's.
        seen["plant1_state_ms"] = last_step_ms(plant.log_path, "/plant/state")
        seen["fc_control_ms"] = last_step_ms(fc.log_path, "/fc/control")
        # A plant again, its clock from t = 0: a new session.
        mark = g.mark()
        restarted = PlantProcess(tmp / "plant2", *REALTIME, port_file=port_file)
        seen["session_text"] = g.wait_statustext("new simulator session", 20.0, since=mark)
        seen["session_hb"] = g.wait_for("HEARTBEAT", 5.0, lambda m: m.system_status == mavlink.MAV_STATE_STANDBY,
                                        since=mark, component=FC_COMPONENT_ID)
        g.wait_for("ATTITUDE", 10.0, since=g.mark())
        g.stream_position(50.0)
        seen["second_flight_ms"] = take_off(g)
        seen["fc_alive_end"] = fc.alive()
    finally:
        seen["fc_exit"] = fc.terminate(signal.SIGTERM) if fc is not None else None
        if restarted is not None:
            restarted.terminate()
        plant.terminate()
        g.close()
    seen["fc_log"], seen["plant2_log"] = fc.log_path, restarted.log_path
    return seen


def test_fc_notices_a_killed_plant_within_a_second(plant_killed):
    s = plant_killed
    assert s["text_s"] < NOTICE_BAR_S and s["hb_s"] < NOTICE_BAR_S, (s["text_s"], s["hb_s"])
    assert armed(s["lost_hb"])  # (still armed: EMERGENCY, nothing flies the vehicle any more)


def test_fc_answers_the_gcs_without_a_plant(plant_killed):
    s = plant_killed
    assert s["fc_alive"] and s["fc_alive_end"]
    assert s["request_ack"] == mavlink.MAV_RESULT_ACCEPTED
    assert s["arm_ack"] == mavlink.MAV_RESULT_DENIED


def test_a_restarted_plant_is_a_new_session_and_flies(plant_killed):
    s = plant_killed
    text, _ = s["session_text"]
    began = float(re.search(r"began again at t = ([0-9.]+) s", text)[1])
    ended = float(re.search(r"ended at ([0-9.]+) s", text)[1])
    # (a realtime plant's clock runs from its start; its first datagram goes out once the FC's
    # hello, sent every 0.5 s, has made it the peer)
    assert began < 1.0 and abs(ended * 1000 - s["kill_ms"]) < LOG_BAR_MS, text
    assert not armed(s["session_hb"])
    # The new plant's log: it flew from the ground to 2.5 m, its clock from 0.
    state = s["plant2_log"].table("/plant/state")
    assert state.t_ns[0] == 0
    assert -state["position_ned_m"][:, 2].max() < 0.01 and -state["position_ned_m"][:, 2].min() > TAKEOFF_ALT_M - 0.05
    assert s["fc_exit"] == 128 + signal.SIGTERM


def test_killed_plant_log_reads_back_to_the_kill(plant_killed):
    s = plant_killed
    assert s["plant1_state_ms"] >= s["kill_ms"] - LOG_BAR_MS, (s["plant1_state_ms"], s["kill_ms"])
    # The FC flushed its log when it lost the plant: its file, read while it ran, has every step.
    assert s["fc_control_ms"] >= s["kill_ms"] - 20, (s["fc_control_ms"], s["kill_ms"])


def test_fc_log_has_both_sessions(plant_killed):
    log = s = plant_killed["fc_log"]
    sessions = [m for _, m in log.topic_messages("/fc/status") if "session" in m]
    assert [m["session"] for m in sessions] == [2]
    texts = " | ".join(m["message"] for _, m in s.topic_messages("/fc/log"))
    assert "simulator lost" in texts and "new simulator session 2" in texts


@pytest.fixture(scope="module")
def fc_killed(tmp_path_factory):
    seen = once_per_run("fc-killed", tmp_path_factory, kill_the_fc)
    return {**seen, "plant_log": LogFile(seen["plant_log"])}


def kill_the_fc(tmp) -> dict:
    seen: dict = {}
    plant = PlantProcess(tmp / "plant", *REALTIME)
    g1, g2 = GcsPeer(), GcsPeer()
    fc1 = fc2 = None
    try:
        fc1 = FcProcess(tmp / "fc1", plant.port, g1.port, 0)
        g1.connect(30.0)
        g1.wait_for("ATTITUDE", 30.0, since=0)
        g1.stream_position(50.0)
        take_off(g1)
        seen["kill_ms"] = g1.fc_time_ms
        fc1.proc.kill()
        fc1.terminate()
        seen["fc1_control_ms"] = last_step_ms(fc1.log_path, "/fc/control")
        # A new FC: the plant takes it as its peer once the old one was silent for 1 s.
        fc2 = FcProcess(tmp / "fc2", plant.port, g2.port, 0)
        g2.connect(30.0)
        g2.wait_for("ATTITUDE", 30.0, since=0)
        g2.stream_position(50.0)
        seen["reset_ack"] = g2.command(SIM_CMD_RESET, 0).result  # (the vehicle fell: back to the start)
        g2.wait_for("LOCAL_POSITION_NED", 10.0, lambda m: abs(m.z) < 0.05, since=g2.mark())
        g2.wait_fc_seconds(0.5)
        seen["second_flight_ms"] = take_off(g2)
        seen["alive"] = plant.proc.poll() is None
    finally:
        for fc in (fc2, fc1):
            if fc is not None:
                fc.terminate()
        seen["plant_exit"] = plant.terminate(signal.SIGTERM)
        g1.close()
        g2.close()
    seen["plant_log"] = plant.log_path
    return seen


def test_plant_stops_the_rotors_after_its_hold_and_reports_it(fc_killed):
    s = fc_killed
    log = s["plant_log"]
    stops = [(t / 1e6, m["message"]) for t, m in log.topic_messages("/plant/log") if "rotors stopped" in m["message"]]
    assert stops, "no 'rotors stopped' in /plant/log"
    t_stop_ms = stops[0][0]
    # After the hold from the FC's last answer (no earlier than the last telemetry the GCS saw).
    assert s["kill_ms"] + COMMAND_HOLD_MS - 5 <= t_stop_ms <= s["kill_ms"] + COMMAND_HOLD_MS + 500, (t_stop_ms, s["kill_ms"])
    # The rotors did stop: the commanded speeds after it are 0 until the new FC flew it again.
    state = log.table("/plant/state")
    t_ms = state.t_ns / 1e6
    fell = state["position_ned_m"][(t_ms > t_stop_ms) & (t_ms < t_stop_ms + 1500), 2]
    assert fell.max() > -1.0  # it came down (from 2.5 m: a free fall, ~0.7 s)
    texts = " | ".join(m["message"] for _, m in log.topic_messages("/plant/log"))
    assert "simulator peer changed" in texts


def test_a_new_fc_takes_over_and_flies(fc_killed):
    s = fc_killed
    assert s["alive"] and s["plant_exit"] == 128 + signal.SIGTERM
    assert s["reset_ack"] == mavlink.MAV_RESULT_ACCEPTED
    state = s["plant_log"].table("/plant/state")
    t_ms = state.t_ns / 1e6
    z = state["position_ned_m"][(t_ms >= s["second_flight_ms"] - 500) & (t_ms <= s["second_flight_ms"]), 2]
    assert z.size > 200
    assert np.all(np.abs(z + TAKEOFF_ALT_M) < 0.1)
    # The plant's log is whole: every 2 ms step from start to end, through the kill.
    assert np.all(np.diff(np.sort(state.t_ns)) == 2_000_000)


def test_killed_fc_log_reads_back_to_the_kill(fc_killed):
    s = fc_killed
    assert s["fc1_control_ms"] >= s["kill_ms"] - LOG_BAR_MS, (s["fc1_control_ms"], s["kill_ms"])
