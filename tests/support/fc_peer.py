"""The ground station of the FC process tests: the product's GroundLink (ground/link.py, which
receives, keeps the history and waits) with flight-test steps on top.

The peer binds a loopback UDP socket on port 0; the FC is started with `--gcs-port` of that
port, so its telemetry arrives here, and the peer answers to the address of the FC's first
datagram. Unlike the ground's scripts, a receiver thread of its own receives (a test may wait
in one thread while a SetpointStream sends from another), and every message goes through
pymavlink with its header (the tests examine sequence numbers and component ids).

FC time: every message carrying `time_boot_ms` (ATTITUDE at 15 Hz on the GCS link by default)
is FC time; in lockstep it is simulated time, independent of the machine's speed.
"""

from __future__ import annotations

import threading
import time

from ground.link import GroundLink, LinkTimeout
from sitl_common.mavlink_io import mavlink
from sitl_common.sim_protocol import FC_CMD_SCRIPT_HOLD, FC_COMPONENT_ID, SYSTEM_ID


class GcsPeer(GroundLink):
    def __init__(self, signing_key: bytes | None = None) -> None:
        super().__init__(listen_port=0, fast_telemetry=False, signing_key=signing_key)
        self.horizon_ms: int | None = None  # the FC's hold horizon when started with --script-hold
        self.start()

    def __enter__(self) -> "GcsPeer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_mode(self, custom_mode: int, base_mode: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> None:
        """SET_MODE (11), as QGC sends it: no ACK, the heartbeat tells."""
        self.send(mavlink.MAVLink_set_mode_message(SYSTEM_ID, base_mode, custom_mode))

    def wait_mode(self, custom_mode: int, timeout_s: float = 5.0, since: int | None = None):
        """The first HEARTBEAT in `custom_mode` from cursor `since` (default: now) on."""
        return self.wait_for("HEARTBEAT", timeout_s, lambda m: m.custom_mode == custom_mode,
                             since=self.mark() if since is None else since, component=FC_COMPONENT_ID,
                             what=f"HEARTBEAT in custom mode {custom_mode}")

    def heartbeat_now(self, timeout_s: float = 5.0):
        """The next HEARTBEAT from the FC (its state after everything sent so far)."""
        return self.wait_for("HEARTBEAT", timeout_s, since=self.mark(), component=FC_COMPONENT_ID)

    # ------------------------------------------------------------------ held clock
    def advance(self, seconds: float, timeout_s: float = 30.0) -> int:
        """Let `seconds` of FC time pass. With a held clock (FC started with --script-hold,
        `horizon_ms` set) the hold horizon moves on by that much (FC_CMD_SCRIPT_HOLD, see
        docs/scripted-runs.md) and this returns once the FC has answered every step up to it
        (its ACK's result_param2 is the FC's own time); otherwise it waits for the telemetry.
        Returns the FC time (ms) reached."""
        if self.horizon_ms is None:
            return self.wait_fc_seconds(seconds, timeout_s)
        target = int(round(max(self.horizon_ms, 0) + seconds * 1000.0))
        deadline = time.monotonic() + timeout_s
        ack = self.command(FC_CMD_SCRIPT_HOLD, 1, target)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"hold horizon {target} ms refused: {ack}")
        self.horizon_ms = target
        while ack.result_param2 < target:
            if time.monotonic() > deadline:
                raise TimeoutError(f"FC time {ack.result_param2} ms did not reach {target} ms in {timeout_s} s")
            time.sleep(0.01)
            ack = self.command(FC_CMD_SCRIPT_HOLD, 1, target)
        return ack.result_param2

    # ------------------------------------------------------------------ telemetry and setpoints
    def set_message_interval(self, msg_id: int, interval_us: float):
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    def stream_position(self, hz: float = 50.0) -> None:
        ack = self.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / hz)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack

    def position_ned(self, since: int | None = None) -> tuple[float, float, float]:
        """The newest LOCAL_POSITION_NED (x, y, z) in metres from cursor `since` on (waiting
        for one if there is none)."""
        found = self.messages("LOCAL_POSITION_NED", since)
        m = found[-1] if found else self.wait_for("LOCAL_POSITION_NED", since=self.mark() if since is None else since)
        return (m.x, m.y, m.z)

    def position_target(self, x: float, y: float, z: float, yaw: float = 0.0,
                        type_mask: int = 2552, frame: int = mavlink.MAV_FRAME_LOCAL_NED, **fields) -> None:
        """SET_POSITION_TARGET_LOCAL_NED; default mask 2552 = MAVSDK's set_position_ned."""
        values = dict(vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw_rate=0.0)
        values.update(fields)
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            max(self.fc_time_ms, 0), SYSTEM_ID, FC_COMPONENT_ID, frame, type_mask, x, y, z,
            values["vx"], values["vy"], values["vz"], values["afx"], values["afy"], values["afz"],
            yaw, values["yaw_rate"]))


    def attitude_target(self, roll: float, pitch: float, yaw: float, thrust: float, type_mask: int = 7,
                        rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """SET_ATTITUDE_TARGET from ZYX Euler angles (rad); default mask 7 = MAVSDK's set_attitude
        (body rates ignored), 128 = its set_attitude_rate (attitude ignored)."""
        from sitl_common.rotations import euler_to_quat

        q = euler_to_quat(roll, pitch, yaw)
        self.send(mavlink.MAVLink_set_attitude_target_message(
            max(self.fc_time_ms, 0), SYSTEM_ID, FC_COMPONENT_ID, type_mask, [float(v) for v in q], *rates, thrust))


class SetpointStream:
    """Stream SET_POSITION_TARGET_LOCAL_NED position setpoints every `period_ms` of FC time
    (MAVSDK streams at 20 Hz; in lockstep a wall-clock rate would mean a machine-dependent
    FC-time rate). `stop()` returns the FC time (ms, as seen by the peer) of the last one sent."""

    def __init__(self, peer: GcsPeer, target: tuple[float, float, float], yaw: float = 0.0,
                 period_ms: int = 50) -> None:
        self.peer = peer
        self.target = target
        self.yaw = yaw
        self.period_ms = period_ms
        self.sent = 0
        self.last_sent_fc_ms = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoints", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_ms = -1
        while not self._stop.is_set():
            now = self.peer.fc_time_ms
            if now >= next_ms:
                x, y, z = self.target
                self.peer.position_target(x, y, z, self.yaw)
                self.sent += 1
                self.last_sent_fc_ms = now
                next_ms = now + self.period_ms
            try:  # (wakes at each arrival; the short timeout lets stop() in)
                self.peer.wait_fc_time(next_ms, 0.05)
            except LinkTimeout:
                pass

    def wait_sent(self, count: int, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.sent < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"only {self.sent} setpoints sent in {timeout_s} s")
            time.sleep(0.005)

    def stop(self) -> int:
        self._stop.set()
        self._thread.join(timeout=2.0)
        return self.last_sent_fc_ms
