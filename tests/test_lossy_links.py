"""Lossy links, issue 10 item 4 (docs/security.md, "Lossy links"): one realtime stack whose
plant link loses 10 % of the datagrams each way and whose GCS link loses 30 % each way, both
through the seeded impairment proxy (`python -m sitl_common.impair`, real processes, real UDP).

In that stack, one after the other:
1. `ground fly` (a subprocess, as a user runs it) on the 30 % GCS link takes off, flies 6 s of
   a circle and lands until disarmed: every command it needs is re-sent until acknowledged,
   and a re-sent command is executed once (the FC's log has one arming, one takeoff);
2. a hover at 2.5 m with 10 % loss on the plant link stays within 0.1 m (the bar) for 4 s, and
   the logs show what each side does with a lost frame: the plant logs every step (it never
   waits: a missing actuator frame means the last command is held), the FC computes only the
   steps whose sensors arrived (a missing sensor frame is a step it does not see);
3. a 2 s blackout of offboard setpoints makes the FC take the offboard-loss action, Hold by
   default, COM_OF_LOSS_T (1 s) after the last setpoint it got, and stay in it.
The observer (the test's own GCS peer) talks to the FC's API link, unimpaired.

Bounds: the 0.1 m and COM_OF_LOSS_T are the issue's bars; the loss fractions the proxy counted
are binomial (n > 1000), so 10 % ± 5 % and 30 % ± 8 % hold for any run; the offboard-loss time
is bounded below by COM_OF_LOSS_T minus the telemetry's 10 ms resolution, above by the time a
setpoint takes to arrive and the telemetry to show it, 0.3 s on a loaded machine.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from sitl_common.mavlink_io import mavlink
from sitl_common.mcap_log import LogFile
from sitl_common.sim_protocol import FC_COMPONENT_ID
from tests.support.fc_peer import GcsPeer, SetpointStream
from tests.support.once import once_per_run
from tests.support.processes import REPO, FcProcess, ImpairProcess, PlantProcess

# One realtime stack serves the module (a minute of flights, more on a loaded machine).
pytestmark = pytest.mark.timeout(900)

HOLD = 50593792  # PX4 AUTO / LOITER
OFFBOARD = 6 << 16
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
NAN7 = (math.nan,) * 7
TAKEOFF_ALT_M = 2.5  # MIS_TAKEOFF_ALT
COM_OF_LOSS_T_S = 1.0
PLANT_LOSS, GCS_LOSS = 0.1, 0.3
STEP_NS = 2_000_000
PATIENT = {"timeout_s": 10.0, "retries": 10}  # (a loaded machine may not run the FC for a second or more)


def armed(hb) -> bool:
    return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


@pytest.fixture(scope="module")
def lossy_stack(tmp_path_factory):
    seen = once_per_run("lossy", tmp_path_factory, fly_lossy)
    return {**seen, "fc_log": LogFile(seen["fc_log"]), "plant_log": LogFile(seen["plant_log"])}


def fly_lossy(tmp) -> dict:
    """The stack of the module docstring, its three flights; what was seen, the log paths."""
    seen: dict = {}
    plant = PlantProcess(tmp / "plant", "--mode", "realtime")
    plant_proxy = ImpairProcess(tmp / "impair-plant", "--to", f"127.0.0.1:{plant.port}", "--loss", str(PLANT_LOSS),
                                "--seed", "4")
    gcs_proxy = ImpairProcess(tmp / "impair-gcs", "--loss", str(GCS_LOSS), "--seed", "5")
    observer = GcsPeer()
    fc = None
    try:
        # The FC's GCS link sends to the proxy's upstream side; its API link to the observer.
        fc = FcProcess(tmp / "fc", plant_proxy.ports["listen"], gcs_proxy.ports["upstream"], observer.port)
        observer.connect(30.0)
        observer.wait_for("ATTITUDE", 30.0, since=0)

        # 1. `ground fly` through the 30 % link.
        fly = subprocess.run(
            [sys.executable, "-m", "ground", "fly", "--fc", f"127.0.0.1:{gcs_proxy.ports['listen']}", "--listen-port", "0",
             "--trajectory", "circle", "--duration", "6", "--takeoff-alt", "2", "--land", "--timeout", "30"],
            cwd=REPO, capture_output=True, text=True, timeout=240)
        seen["fly"] = fly
        seen["after_fly_hb"] = observer.heartbeat_now()
        seen["fly_end_ms"] = observer.fc_time_ms

        # 2. A hover at 2.5 m through the 10 % plant link.
        g = observer
        g.stream_position(50.0)
        assert g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN7, **PATIENT).result == mavlink.MAV_RESULT_ACCEPTED
        arm = g.mark()
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, **PATIENT).result == mavlink.MAV_RESULT_ACCEPTED
        g.wait_for("HEARTBEAT", 60.0, lambda m: m.custom_mode == HOLD and armed(m), since=arm)
        # (it climbs where `ground fly` landed: the hold point is that, at 2.5 m)
        near = g.wait_for("LOCAL_POSITION_NED", 60.0, lambda m: abs(m.z + TAKEOFF_ALT_M) < 0.05, since=arm)
        g.wait_fc_time(near.time_boot_ms + 2000, timeout_s=60.0)  # settled in Hold
        seen["hover_ms"] = (g.fc_time_ms, g.wait_fc_time(g.fc_time_ms + 4000, timeout_s=60.0))

        # 3. Offboard, then a 2 s blackout of its setpoints.
        start = g.position_ned()
        stream = SetpointStream(g, start)
        try:
            stream.wait_sent(5)
            mark = g.mark()
            seen["offboard_ack"] = g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0, **PATIENT).result
            g.wait_mode(OFFBOARD, 5.0, mark)
            g.wait_fc_seconds(1.0)
        finally:
            stopped = g.mark()
            seen["last_setpoint_ms"] = stream.stop()
        seen["hold_hb"] = g.wait_for("HEARTBEAT", 10.0, lambda m: m.custom_mode == HOLD, since=stopped)
        seen["lost_text"] = g.wait_statustext("offboard lost", 5.0, since=stopped)
        g.wait_fc_time(seen["last_setpoint_ms"] + 2000, timeout_s=30.0)  # the blackout's 2 s
        resumed = g.mark()
        stream = SetpointStream(g, start)  # setpoints again: PX4 does not return to Offboard by itself
        try:
            g.wait_fc_seconds(1.0)
        finally:
            stream.stop()
        seen["after_blackout"] = g.messages("HEARTBEAT", resumed, lambda m: m.get_srcComponent() == FC_COMPONENT_ID)
        seen["alive"] = (plant.proc.poll() is None, fc.alive())
    finally:
        seen["fc_exit"] = fc.terminate(signal.SIGTERM) if fc is not None else None
        seen["plant_exit"] = plant.terminate(signal.SIGTERM)
        seen["plant_proxy"], seen["gcs_proxy"] = plant_proxy.stats(), gcs_proxy.stats()
        observer.close()
    seen["fc_log"], seen["plant_log"] = fc.log_path, plant.log_path
    return seen


def test_the_proxies_lost_what_they_were_told_to(lossy_stack):
    for name, loss in (("plant_proxy", PLANT_LOSS), ("gcs_proxy", GCS_LOSS)):
        for direction in ("up", "down"):
            c = lossy_stack[name][direction]
            n = c["heard"]
            assert n > 200, (name, direction, c)
            # Binomial(n, loss), within 5 standard deviations.
            assert abs(c["dropped"] - n * loss) <= 5 * math.sqrt(n * loss * (1 - loss)) + 1, (name, direction, c)
            assert c["strangers"] == 0 and c["sent"] == n - c["dropped"]


def test_ground_flies_a_trajectory_and_lands_through_30_percent_loss(lossy_stack):
    fly = lossy_stack["fly"]
    assert fly.returncode == 0, fly.stdout + fly.stderr
    assert "done: landed and disarmed" in fly.stdout
    # It flew the circle (radius 2 m, 6 s of it: ~3 m from the start) and followed it: the
    # ground's own |e_p| lines, once a second of FC time, stay within half the radius. (The
    # error includes the lag of setpoints streamed by wall time against the FC's clock: a few
    # centimetres on an idle machine, up to 0.75 m measured at load 35.)
    errors = [float(e) for e in re.findall(r"\|e_p\| = +([0-9.]+) m", fly.stdout)]
    assert len(errors) >= 5 and max(errors) < 1.0, fly.stdout
    state = lossy_stack["plant_log"].table("/plant/state")
    position = state["position_ned_m"]
    flight = state.t_ns <= lossy_stack["fly_end_ms"] * 1e6
    assert -position[flight, 2].min() > 1.6  # took off to 2 m
    assert np.hypot(position[flight, 0], position[flight, 1]).max() > 2.5  # flew the circle
    assert not lossy_stack["after_fly_hb"].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    crashes = [t for t, m in lossy_stack["plant_log"].topic_messages("/plant/log") if "CRASH" in m["message"]]
    assert not [t for t in crashes if t <= lossy_stack["fly_end_ms"] * 1e6], crashes


def test_a_resent_command_is_executed_once(lossy_stack):
    """The ground re-sent its commands (30 % of them or of their ACKs were lost), yet the FC
    executed each once: one arming and one takeoff by the ground in /fc/commands."""
    commands = [m for _, m in lossy_stack["fc_log"].topic_messages("/fc/commands") if m.get("link") == "gcs"]
    by_command: dict[int, int] = {}
    for m in commands:
        if "command" in m:
            by_command[m["command"]["command"]] = by_command.get(m["command"]["command"], 0) + 1
    assert by_command.get(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == 1, by_command
    assert by_command.get(mavlink.MAV_CMD_NAV_TAKEOFF) == 1, by_command
    assert by_command.get(mavlink.MAV_CMD_NAV_LAND) == 1, by_command
    # ... while the proxy did lose some of them or their ACKs (a lossless run proves nothing).
    assert lossy_stack["gcs_proxy"]["up"]["dropped"] > 0 and lossy_stack["gcs_proxy"]["down"]["dropped"] > 0


def test_hover_holds_within_a_decimetre_with_10_percent_plant_loss(lossy_stack):
    state = lossy_stack["plant_log"].table("/plant/state")
    start, end = lossy_stack["hover_ms"]
    t_ms = state.t_ns / 1e6
    position = state["position_ned_m"]
    hold_point = position[(t_ms >= start - 500) & (t_ms < start)].mean(axis=0)  # where it settled
    assert abs(hold_point[2] + TAKEOFF_ALT_M) < 0.05
    during = position[(t_ms >= start) & (t_ms <= end)]
    assert during.shape[0] >= (end - start) / 2 - 1  # every plant step of the window is logged
    moved = np.linalg.norm(during - hold_point, axis=1).max()
    assert moved < 0.1, f"{moved:.3f} m from the hold point"


def test_lost_frames_are_held_by_the_plant_and_skipped_by_the_fc(lossy_stack):
    """A lost actuator frame: the plant steps anyway, holding the last command (it applied
    fewer commands than it took steps, and never stopped the rotors); a lost sensor frame: a
    step the FC does not compute (fewer /fc/control steps than plant steps, by about the loss)."""
    plant, fc = lossy_stack["plant_log"], lossy_stack["fc_log"]
    start, end = (t * 1e6 for t in lossy_stack["hover_ms"])
    steps = np.sort(plant.log_times("/plant/state"))
    steps = steps[(steps >= start) & (steps <= end)]
    assert np.all(np.diff(steps) == STEP_NS)  # the plant never waits
    # /plant/actuators has the command applied at every 10th step (the default log profile):
    # a step that held the last one has none.
    applied = plant.log_times("/plant/actuators")
    applied = applied[(applied >= start) & (applied <= end)]
    tenth = steps[(steps // STEP_NS) % 10 == 0]
    assert 0 < applied.size < 0.97 * tenth.size, (applied.size, tenth.size)
    # The FC computed some of the steps, never one it did not get: at most those that came
    # through the 10 % loss (fewer on a loaded machine, which skips stale steps: item 1).
    control = fc.log_times("/fc/control")
    control = control[(control >= start) & (control <= end)]
    assert 0 < control.size < 0.95 * steps.size, (control.size, steps.size)
    assert set(control.tolist()) <= set(steps.tolist())
    stops = [t for t, m in plant.topic_messages("/plant/log") if "rotors stopped" in m["message"]]
    assert not [t for t in stops if start <= t <= end], stops


def test_offboard_blackout_takes_the_offboard_loss_action_at_com_of_loss_t(lossy_stack):
    assert lossy_stack["offboard_ack"] == mavlink.MAV_RESULT_ACCEPTED
    text, t_lost_ms = lossy_stack["lost_text"]
    assert "Hold" in text
    hb = lossy_stack["hold_hb"]
    assert hb.custom_mode == HOLD and armed(hb)
    elapsed_s = (t_lost_ms - lossy_stack["last_setpoint_ms"]) / 1000
    assert COM_OF_LOSS_T_S - 0.010 < elapsed_s <= COM_OF_LOSS_T_S + 0.3, elapsed_s
    # Setpoints again after the blackout: it stays in Hold (armed), as PX4 does.
    after = lossy_stack["after_blackout"]
    assert after and all(m.custom_mode == HOLD and armed(m) for m in after)


def test_every_process_survived(lossy_stack):
    assert lossy_stack["alive"] == (True, True)
    assert lossy_stack["fc_exit"] == lossy_stack["plant_exit"] == 128 + signal.SIGTERM
