"""A pymavlink ground station for the FC process: what QGroundControl does, as small helpers.

The peer binds a UDP socket on a free loopback port; the FC is started with `--gcs-port` of
that port, so its telemetry arrives here, and the peer answers to the address of the first
datagram (the FC's GCS link). A background thread receives and parses everything into one
ordered history and sends a HEARTBEAT every wall second once the FC is known (a GCS does; the
FC does not require it). Waits scan the history from a cursor (`mark()`), so a reply that
arrives before the wait starts is not missed; every wait has a wall timeout.

FC time: every message carrying `time_boot_ms` (ATTITUDE at 15 Hz on the GCS link by default)
is FC time; in lockstep it is simulated time, independent of the machine's speed.
"""

from __future__ import annotations

import selectors
import struct
import threading
import time
from collections.abc import Callable

from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint, make_codec, mavlink
from sitl_common.sim_protocol import FC_CMD_SCRIPT_HOLD

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, what QGC uses
FC_SYSTEM_ID = 1
FC_COMPONENT_ID = 1

Predicate = Callable[[object], bool]


def bytewise_int(value: float) -> int:
    """The int32 carried in a PARAM_VALUE float's bytes (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def bytewise_float(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def param_name(msg) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


class Recording:
    """Messages in arrival order, each stamped with `peer_index` (its position) and `fc_time_ms`
    (the newest FC time seen when it arrived). Picklable: a flight recorded once can be examined
    by tests in another process."""

    def __init__(self, history: list | None = None) -> None:
        self.history: list = [] if history is None else history

    def _items(self, since: int) -> list:
        return self.history[since:]

    def messages(self, kind: str, since: int = 0, predicate: Predicate | None = None,
                 component: int | None = FC_COMPONENT_ID) -> list:
        return [m for m in self._items(since) if m.get_type() == kind
                and (component is None or m.get_srcComponent() == component) and (predicate is None or predicate(m))]

    def statustexts(self, since: int = 0, component: int | None = None) -> list[tuple[str, int]]:
        """(text, FC time ms) of every STATUSTEXT since the cursor, chunks joined (MAVLink 2:
        chunks share a non-zero `id` and are ordered by `chunk_seq`)."""
        out: list[tuple[str, int]] = []
        open_chunks: dict[tuple[int, int], tuple[int, list]] = {}
        for m in self.messages("STATUSTEXT", since, component=component):
            if m.id == 0:
                out.append((m.text, m.fc_time_ms))
                continue
            key = (m.get_srcComponent(), m.id)
            if key not in open_chunks:
                open_chunks[key] = (len(out), [])
                out.append(("", m.fc_time_ms))
            slot, parts = open_chunks[key]
            parts.append((m.chunk_seq, m.text))
            out[slot] = ("".join(t for _, t in sorted(parts)), out[slot][1])
        return out

    def texts(self, since: int = 0) -> list[str]:
        return [t for t, _ in self.statustexts(since)]

    def find_text(self, contains: str, since: int = 0) -> tuple[str, int] | None:
        for text, t in self.statustexts(since):
            if contains.lower() in text.lower():
                return text, t
        return None


class GcsPeer(Recording):
    def __init__(self, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID,
                 heartbeat_period_s: float | None = 1.0) -> None:
        self.endpoint = UdpEndpoint(LOOPBACK, 0)
        self.port = self.endpoint.address[1]
        self.codec = make_codec(system_id, component_id)
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        super().__init__()  # self.history: every parsed message, in arrival order
        self.fc_address: tuple[str, int] | None = None
        self.fc_time_ms = -1  # newest time_boot_ms from the FC's own component
        self.heartbeat_period_s = heartbeat_period_s
        self.horizon_ms: int | None = None  # the FC's hold horizon when started with --script-hold
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-peer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ transport
    def _run(self) -> None:
        selector = selectors.DefaultSelector()
        selector.register(self.endpoint.sock, selectors.EVENT_READ)
        last_heartbeat = 0.0
        while not self._stop.is_set():
            ready = selector.select(timeout=0.05)
            got = []
            if ready:
                while (d := self.endpoint.receive()) is not None:
                    if self.fc_address is None:
                        self.fc_address = d.sender
                    try:
                        got.extend(m for m in (self.codec.parse_buffer(d.data) or []) if m.get_type() != "BAD_DATA")
                    except Exception:  # noqa: BLE001 - a peer must survive anything on the wire
                        continue
            if got:
                with self._cond:
                    for m in got:
                        t = getattr(m, "time_boot_ms", None)
                        if t is not None and m.get_srcComponent() == FC_COMPONENT_ID and t > self.fc_time_ms:
                            self.fc_time_ms = t
                        # FC time of the newest telemetry before (or in) this message: the FC
                        # sends a step's telemetry and then that step's STATUSTEXTs.
                        m.fc_time_ms = self.fc_time_ms
                        m.peer_index = len(self.history)
                        self.history.append(m)
                    self._cond.notify_all()
            now = time.monotonic()
            if (self.heartbeat_period_s is not None and self.fc_address is not None
                    and now - last_heartbeat >= self.heartbeat_period_s):
                self.heartbeat()
                last_heartbeat = now
        selector.close()

    def wait_connected(self, timeout_s: float = 30.0) -> tuple[str, int]:
        self.wait_for("HEARTBEAT", timeout_s=timeout_s, since=0)
        assert self.fc_address is not None
        return self.fc_address

    def send(self, msg) -> None:
        if self.fc_address is None:
            self.wait_connected()
        with self._send_lock:  # the heartbeat thread shares the codec (sequence numbers)
            self.endpoint.send(msg.pack(self.codec), self.fc_address)

    def send_raw(self, data: bytes) -> None:
        with self._send_lock:
            self.endpoint.send(data, self.fc_address)

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.endpoint.close()

    def __enter__(self) -> "GcsPeer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ history
    def mark(self) -> int:
        """A cursor: waits with `since=mark()` see only messages that arrive after this call."""
        with self._cond:
            return len(self.history)

    def _items(self, since: int) -> list:
        with self._cond:
            return self.history[since:]

    def recording(self) -> Recording:
        """A snapshot of everything received so far."""
        with self._cond:
            return Recording(list(self.history))

    def wait_for(self, kind: str, predicate: Predicate | None = None, timeout_s: float = 5.0,
                 since: int | None = None, component: int | None = FC_COMPONENT_ID):
        """The first `kind` message (from `component`; None = any) at or after cursor `since`
        (default: now) that satisfies `predicate`; TimeoutError after `timeout_s` wall seconds."""
        cursor = self.mark() if since is None else since
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                while cursor < len(self.history):
                    m = self.history[cursor]
                    cursor += 1
                    if m.get_type() == kind and (component is None or m.get_srcComponent() == component) and (
                            predicate is None or predicate(m)):
                        return m
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no matching {kind} within {timeout_s} s (FC time {self.fc_time_ms} ms)")
                self._cond.wait(remaining)

    def wait_statustext(self, contains: str, timeout_s: float = 5.0, since: int | None = None) -> tuple[str, int]:
        """The first (text, FC time ms) since the cursor whose joined text contains `contains`."""
        cursor = self.mark() if since is None else since
        deadline = time.monotonic() + timeout_s
        while True:
            found = self.find_text(contains, cursor)
            if found is not None:
                return found
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no STATUSTEXT containing {contains!r} within {timeout_s} s; "
                                   f"got {self.texts(cursor)}")
            with self._cond:
                self._cond.wait(min(remaining, 0.1))

    # ------------------------------------------------------------------ FC time
    def wait_fc_time(self, time_ms: float, timeout_s: float = 30.0) -> int:
        """Block until telemetry shows FC time ≥ time_ms; returns the FC time seen."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.fc_time_ms < time_ms:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"FC time {self.fc_time_ms} ms did not reach {time_ms} ms in {timeout_s} s")
                self._cond.wait(remaining)
            return self.fc_time_ms

    def wait_fc_seconds(self, seconds: float, timeout_s: float = 30.0) -> int:
        """Let `seconds` of FC time pass (from the newest FC time seen)."""
        return self.wait_fc_time(self.fc_time_ms + seconds * 1000.0, timeout_s)

    # ------------------------------------------------------------------ commands
    def command_long(self, command: int, *params: float, target_component: int = FC_COMPONENT_ID,
                     timeout_s: float = 2.0, confirmation: int = 0):
        """Send a COMMAND_LONG and return its COMMAND_ACK (from any component: the FC routes
        the plant's). MAVSDK's bound is 0.5 s (docs/connecting.md, "Commands"); the default
        timeout leaves slack for a loaded test machine but the FC answers from its socket loop
        in milliseconds."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        cursor = self.mark()
        self.send(mavlink.MAVLink_command_long_message(FC_SYSTEM_ID, target_component, command, confirmation, *p))
        return self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s, cursor, component=None)

    def set_mode(self, custom_mode: int, base_mode: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) -> None:
        """SET_MODE (11), as QGC sends it: no ACK, the heartbeat tells."""
        self.send(mavlink.MAVLink_set_mode_message(FC_SYSTEM_ID, base_mode, custom_mode))

    def wait_mode(self, custom_mode: int, timeout_s: float = 5.0, since: int | None = None):
        return self.wait_for("HEARTBEAT", lambda m: m.custom_mode == custom_mode, timeout_s, since)

    def heartbeat_now(self, timeout_s: float = 5.0):
        """The next HEARTBEAT from the FC (its state after everything sent so far)."""
        return self.wait_for("HEARTBEAT", timeout_s=timeout_s)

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
        ack = self.command_long(FC_CMD_SCRIPT_HOLD, 1, target)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"hold horizon {target} ms refused: {ack}")
        self.horizon_ms = target
        while ack.result_param2 < target:
            if time.monotonic() > deadline:
                raise TimeoutError(f"FC time {ack.result_param2} ms did not reach {target} ms in {timeout_s} s")
            time.sleep(0.01)
            ack = self.command_long(FC_CMD_SCRIPT_HOLD, 1, target)
        return ack.result_param2

    def set_message_interval(self, msg_id: int, interval_us: float):
        return self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    def stream_position(self, hz: float = 50.0) -> None:
        ack = self.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / hz)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack

    def position_ned(self, since: int = 0) -> tuple[float, float, float]:
        """The newest LOCAL_POSITION_NED (x, y, z) in metres."""
        found = self.messages("LOCAL_POSITION_NED", since)
        if not found:
            m = self.wait_for("LOCAL_POSITION_NED", since=since)
        else:
            m = found[-1]
        return (m.x, m.y, m.z)

    def position_target(self, x: float, y: float, z: float, yaw: float = 0.0,
                        type_mask: int = 2552, frame: int = mavlink.MAV_FRAME_LOCAL_NED, **fields) -> None:
        """SET_POSITION_TARGET_LOCAL_NED; default mask 2552 = MAVSDK's set_position_ned."""
        values = dict(vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw_rate=0.0)
        values.update(fields)
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            max(self.fc_time_ms, 0), FC_SYSTEM_ID, FC_COMPONENT_ID, frame, type_mask, x, y, z,
            values["vx"], values["vy"], values["vz"], values["afx"], values["afy"], values["afz"],
            yaw, values["yaw_rate"]))

    # ------------------------------------------------------------------ parameters
    def param_download(self, component: int = FC_COMPONENT_ID, timeout_s: float = 20.0) -> dict[str, object]:
        """PARAM_REQUEST_LIST, then (like QGC) PARAM_REQUEST_READ of any missing index.
        Returns {"count": n, "by_index": {i: msg}, "by_name": {name: msg}, "messages": [...]}."""
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_request_list_message(FC_SYSTEM_ID, component))
        deadline = time.monotonic() + timeout_s
        first = self.wait_for("PARAM_VALUE", timeout_s=timeout_s, since=cursor, component=component)
        count = first.param_count
        by_index: dict[int, object] = {}
        last_progress = time.monotonic()
        while time.monotonic() < deadline:
            received = self.messages("PARAM_VALUE", cursor, component=component)
            for m in received:
                by_index.setdefault(m.param_index, m)
            if len(by_index) >= count and all(i in by_index for i in range(count)):
                break
            if time.monotonic() - last_progress > 1.0:  # QGC re-requests what is missing
                for i in range(count):
                    if i not in by_index:
                        self.send(mavlink.MAVLink_param_request_read_message(FC_SYSTEM_ID, component, b"", i))
                last_progress = time.monotonic()
            time.sleep(0.02)
        messages = self.messages("PARAM_VALUE", cursor, component=component)
        return {"count": count, "by_index": by_index,
                "by_name": {param_name(m): m for m in by_index.values()}, "messages": messages}

    def param_read(self, name: str, component: int = FC_COMPONENT_ID, timeout_s: float = 2.0):
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_request_read_message(FC_SYSTEM_ID, component, name.encode(), -1))
        return self.wait_for("PARAM_VALUE", lambda m: param_name(m) == name, timeout_s, cursor, component)

    def param_set(self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
                  component: int = FC_COMPONENT_ID, timeout_s: float = 2.0):
        """PARAM_SET; returns the PARAM_VALUE echo. An INT32 value is sent bytewise (PX4, QGC)."""
        wire = bytewise_float(int(value)) if param_type == mavlink.MAV_PARAM_TYPE_INT32 else float(value)
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_set_message(FC_SYSTEM_ID, component, name.encode(), wire, param_type))
        return self.wait_for("PARAM_VALUE", lambda m: param_name(m) == name, timeout_s, cursor, component)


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
            with self.peer._cond:
                self.peer._cond.wait(0.01)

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
