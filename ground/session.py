"""A scripted, deterministic flight through a flight controller (docs/scripted-runs.md).

The FC starts with its clock held (`--script-hold`). The ground sends, for each slice of FC time,
the trajectory's setpoints stamped with the FC time at which they apply (time_boot_ms) and any
timed command, and only then moves the hold horizon past that slice. The FC never steps beyond
what the ground has committed, and in lockstep the plant never steps beyond the FC, so the run
is the same on any machine and at any speed.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ground.link import GroundLink, LinkTimeout
from ground.log import REFERENCE, GroundLog
from ground.trajectories import ROW_WIDTH, Trajectory, sample_rows
from sitl_common.mavlink_frames import FrameEncoder, MessageLayout, pack_message
from sitl_common.mavlink_io import mavlink
from sitl_common.sim_protocol import FC_CMD_SCRIPT_HOLD, FC_COMPONENT_ID, SIM_CMD_ROTOR_EFFECTIVENESS, SIM_CMD_SENSOR_FAULT, SYSTEM_ID

assert REFERENCE.slots == ROW_WIDTH  # a trajectory row is one /ground/reference record

# The schedule of a session (docs/scripted-runs.md). The horizon always ends where the setpoints
# sent so far end; the next CHUNK of setpoints, and the horizon with it, goes out once the FC's
# telemetry shows it within TRIGGER of the horizon. A chunk therefore arrives when the FC is at
# most TRIGGER before the horizon (its telemetry lags, never leads), and the next one at the
# latest when the FC reaches the next horizon and waits there: setpoints arrive at most
# CHUNK + TRIGGER of FC time apart however late the ground is. That stays below the FC's
# offboard-loss timeout COM_OF_LOSS_T, which judges the stream by arrivals (as PX4 does), so a
# slow or busy ground makes a run slower, never different.
CHUNK_S = 0.5  # [s] setpoints per horizon extension, at COM_OF_LOSS_T = 1 s
TRIGGER_FRACTION = 0.7  # TRIGGER = 0.7 · CHUNK: arrivals ≤ 1.7 · CHUNK = 0.85 · COM_OF_LOSS_T apart
PROGRESS_PERIOD_S = 0.25  # simulated time between progress reports

# progress(simulated time s, position error m, crashed so far): called from the session's loop.
ProgressCallback = Callable[[float, float, bool], None]
POLL_PERIOD_S = 0.003  # the ground's wake-up period while the FC flies
FORCE_ARM = 21196
SETPOINT = MessageLayout(mavlink.MAVLink_set_position_target_local_ned_message)
SETPOINTS_PER_DATAGRAM = 100  # ≤ 77 bytes each: well under the loopback MTU


@dataclass(frozen=True)
class TimedFault:
    time_s: float
    rotor: int
    effectiveness: float


@dataclass
class SessionReport:
    end_time_s: float = 0.0
    setpoints_sent: int = 0
    statustexts: list[str] = field(default_factory=list)
    crashed: bool = False
    wall_s: float = 0.0


class SetpointStream:
    """Full-state SET_POSITION_TARGET_LOCAL_NED (type_mask 0, LOCAL_NED) for a batch of trajectory
    samples, encoded in one compiled call per datagram: the same bytes as packing each
    `setpoint_message` with pymavlink (tests/test_mavlink_frames.py)."""

    def __init__(self) -> None:
        n, width = SETPOINTS_PER_DATAGRAM, SETPOINT.slots
        self.values = np.zeros((n, width))
        self.values[:, SETPOINT.slot("target_system")] = SYSTEM_ID
        self.values[:, SETPOINT.slot("target_component")] = FC_COMPONENT_ID
        self.values[:, SETPOINT.slot("coordinate_frame")] = mavlink.MAV_FRAME_LOCAL_NED
        self._encoder = FrameEncoder([SETPOINT] * n, [range(k * width, (k + 1) * width) for k in range(n)])
        self._x = SETPOINT.slot("x")
        assert [SETPOINT.slot(f) for f in ("vx", "afx", "yaw", "yaw_rate")] == [self._x + 3, self._x + 6, self._x + 9,
                                                                              self._x + 10]

    def datagrams(self, codec, times_s: list[float], references: np.ndarray) -> list[bytes]:
        """Datagrams of setpoints for the rows of `references` (REFERENCE's slots: P, V, A, ψ, ψ̇,
        ψ̈), applying at `times_s`."""
        out = []
        n = SETPOINTS_PER_DATAGRAM
        values = self.values
        for start in range(0, len(times_s), n):
            count = min(n, len(times_s) - start)
            values[:count, 0] = [round(t * 1000) for t in times_s[start:start + count]]
            values[:count, self._x:self._x + 11] = references[start:start + count, :11]
            if codec.signing.sign_outgoing:  # (the compiled encoder does not sign)
                out.append(b"".join(pack_message(SETPOINT.message(row), codec) for row in values[:count]))
                continue
            plan = None if count == n else self._encoder.plan([k < count for k in range(n)])
            out.append(self._encoder.encode(codec, values.reshape(-1), plan))
        return out


def setpoint_message(t_s: float, sample) -> mavlink.MAVLink_set_position_target_local_ned_message:
    p, v, a = sample.position_ned_m, sample.velocity_ned_m_s, sample.accel_ned_m_s2
    return mavlink.MAVLink_set_position_target_local_ned_message(
        round(t_s * 1000), SYSTEM_ID, FC_COMPONENT_ID, mavlink.MAV_FRAME_LOCAL_NED, 0,  # type_mask 0: all fields used
        p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], sample.yaw_rad, sample.yaw_rate_rad_s,
    )


class ScriptedSession:
    def __init__(self, link: GroundLink, trajectory: Trajectory, duration_s: float, period_s: float,
                 log: GroundLog | None, progress: ProgressCallback | None = None,
                 offboard_loss_timeout_s: float = 1.0) -> None:
        """offboard_loss_timeout_s: the FC's COM_OF_LOSS_T [s]; the chunks shrink with it (see
        CHUNK_S) so that no lateness of the ground can make the FC see the stream lost."""
        if not (math.isfinite(offboard_loss_timeout_s) and offboard_loss_timeout_s >= 20 * period_s):
            raise ValueError(f"a scripted session needs COM_OF_LOSS_T ≥ {20 * period_s:g} s "
                             f"(20 control steps), got {offboard_loss_timeout_s!r}")
        self.link = link
        self.trajectory = trajectory
        self.duration_s = duration_s
        self.period_s = period_s
        self.log = log
        self.progress = progress
        self.report = SessionReport()
        self._sent_until_step = -1
        self._horizon_ms = -1
        self._stream = SetpointStream()
        self.chunk_s = min(CHUNK_S, 0.5 * offboard_loss_timeout_s)
        self.trigger_s = TRIGGER_FRACTION * self.chunk_s
        # The whole reference timeline, every step to the stream's end (one chunk past the run,
        # so the last chunk is whole), sampled once now (one compiled call; the launcher builds
        # the session while the plant and FC start).
        self._last_step = round((duration_s + self.chunk_s) / period_s)
        self._times_s = [k * period_s for k in range(self._last_step + 1)]
        self._references = sample_rows(trajectory, np.array(self._times_s))
        link.listeners.append(self._heard)
        if log is not None:
            link.telemetry_listeners.append(log.telemetry)

    # ------------------------------------------------------------------ logging what we hear
    def _heard(self, msg) -> None:
        if msg.get_type() == "STATUSTEXT":
            self.report.statustexts.append(msg.text)
            if "CRASH" in msg.text:
                self.report.crashed = True
            if self.log is not None:
                self.log.write(self.log.statustext, self.link.fc_time_us, {"severity": msg.severity, "text": msg.text,
                                                                           "src": [msg.get_srcSystem(), msg.get_srcComponent()]})

    def _command(self, command: int, *params: float, component: int = FC_COMPONENT_ID, at_s: float = 0.0):
        ack = self.link.command(command, *params, component=component, timeout_s=3.0)
        if self.log is not None:
            self.log.write(self.log.commands, round(at_s * 1e6), {
                "command": command, "params": list(params), "component": component,
                "result": ack.result, "result_param2": ack.result_param2,
            })
        return ack

    # ------------------------------------------------------------------ the script
    def _send_setpoints_until(self, t_end_s: float) -> None:
        last_step = min(round(t_end_s / self.period_s), self._last_step)
        first = self._sent_until_step + 1
        if last_step < first:
            return
        times = self._times_s[first:last_step + 1]
        references = self._references[first:last_step + 1]
        if self.log is not None:
            self.log.references(np.array([round(t * 1e6) for t in times], dtype=np.int64), references)
        self.link.send_datagrams(self._stream.datagrams(self.link.codec, times, references))
        self.report.setpoints_sent += len(times)
        self._sent_until_step = last_step

    def _hold_until(self, t_s: float) -> None:
        ms = round(t_s * 1000)
        ack = self._command(FC_CMD_SCRIPT_HOLD, 1, ms, at_s=max(0.0, self._horizon_ms / 1000))
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"the FC refused the script horizon {ms} ms (result {ack.result})")
        self._horizon_ms = ms

    def start(self, faults: tuple[TimedFault, ...] = (), sensor_faults: tuple = (), arm_timeout_s: float = 20.0) -> None:
        """Everything at t = 0, while the clock is held before the first step. `sensor_faults`:
        ground.scenario.SensorFault entries (SIM_CMD_SENSOR_FAULT with their effect time)."""
        link = self.link
        self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
        self._send_setpoints_until(self.chunk_s)
        # Arming needs the FC to have read the plant's first sensors: its heartbeat leaves
        # MAV_STATE_BOOT when it has (so the arming is accepted the first time, every run).
        try:
            link.wait_for("HEARTBEAT", arm_timeout_s, lambda m: m.get_srcSystem() == SYSTEM_ID
                          and m.get_srcComponent() == FC_COMPONENT_ID and m.system_status != mavlink.MAV_STATE_BOOT)
        except LinkTimeout:
            raise RuntimeError("the FC reports no sensor data from the plant (MAV_STATE_BOOT)") from None
        ack = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"the FC refused arming (result {ack.result}); see its log")
        ack = self._command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError("the FC refused Offboard")
        for fault in faults:
            ack = self._command(SIM_CMD_ROTOR_EFFECTIVENESS, fault.rotor, fault.effectiveness, fault.time_s, at_s=0.0)
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"the plant refused the fault {fault} (result {ack.result})")
        for sensor_fault in sensor_faults:
            ack = self._command(SIM_CMD_SENSOR_FAULT, *sensor_fault.command_params, at_s=0.0)
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"the plant refused the sensor fault {sensor_fault} (result {ack.result})")
        self._hold_until(min(self.chunk_s, self.duration_s))

    def run(self, finished: Callable[[], bool] | None = None) -> SessionReport:
        """Pace the FC's clock to the end of the run. The run is over when the FC's telemetry
        reaches the last step or, sooner, when `finished()` says so (the runner's: the plant,
        started for exactly the run's steps, has exited)."""
        wall0 = time.monotonic()
        gc.freeze()  # (see fc/app.py: no full garbage collection over the permanent objects)
        try:
            self._run(finished, wall0)
        finally:
            gc.unfreeze()  # (a batch flies many runs in one process: let their garbage go)
        self.report.end_time_s = self.link.fc_time_us / 1e6
        self.report.wall_s = time.monotonic() - wall0
        return self.report

    def _run(self, finished: Callable[[], bool] | None, wall0: float) -> None:
        link = self.link
        last_print = -1.0
        end_ms = round(self.duration_s * 1000)
        while True:
            # Drain what arrived, then sleep a little: one wake-up per POLL_PERIOD_S instead of
            # one per telemetry datagram keeps the ground off the two cores the lockstep pair uses.
            if not link.poll(0.0):
                time.sleep(POLL_PERIOD_S)
            fc_s = link.fc_time_us / 1e6
            if self._horizon_ms < end_ms and fc_s >= self._horizon_ms / 1000 - self.trigger_s:
                target = self._sent_until_step * self.period_s + self.chunk_s
                self._send_setpoints_until(target)
                self._hold_until(min(self.duration_s, target))
            if self.progress is not None and fc_s - last_print >= PROGRESS_PERIOD_S:
                last_print = fc_s
                self.progress(fc_s, self._position_error_m(), self.report.crashed)
            if self._horizon_ms >= end_ms and (link.fc_time_us >= end_ms * 1000 or (finished is not None and finished())):
                break
            if time.monotonic() - wall0 > 60.0 + 20.0 * self.duration_s:
                raise LinkTimeout(f"the run did not reach {self.duration_s} s (FC at {fc_s:.2f} s)")

    def _position_error_m(self) -> float:
        """|P − P_r| at the newest LOCAL_POSITION_NED (NaN before the first)."""
        pos = self.link.latest("LOCAL_POSITION_NED")
        if pos is None:
            return math.nan
        ref = self.trajectory.sample(pos.time_boot_ms / 1000).position_ned_m
        return math.dist((pos.x, pos.y, pos.z), ref)
