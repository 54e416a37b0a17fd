"""The ground's MAVLink connection to a flight controller, as a ground station has it; the one
MAVLink client of this repository (the tests drive the FC through it too, tests/support/).

Transport: a UDP port the FC sends to (its GCS link), the FC's address learned from its first
datagram, a heartbeat of our own every second once the FC is known (a GCS sends one; the FC
does not require it). `poll()` receives: either the caller's own loop calls it (the ground's
scripts: one thread, listeners called in it), or a receiver thread does after `start()` (the
tests: waits from any thread, e.g. while another thread streams setpoints).

History: every message received is appended, in arrival order, to one bounded history and
stamped with its position there (`peer_index`) and the newest FC time seen when it arrived
(`fc_time_ms`). A wait scans the history from a cursor and removes nothing, so no reply can be
missed: not one that arrives before the wait starts (take the cursor with `mark()` before
sending the request, as every request/answer helper here does), and not one that someone else
waits for too (each waiter scans from its own cursor; an inbox whose waiters delete what they
take loses a message to every other waiter for it). Every wait has a wall timeout and raises
LinkTimeout (a TimeoutError) saying what it waited for.
"""

from __future__ import annotations

import selectors
import threading
import time
from typing import Callable, TypeVar

import numpy as np

from fc.params.wire import encode_param_value
from sitl_common.mavlink_frames import FrameDecoder, MessageLayout, pack_message
from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint, make_codec, mavlink, parse_datagram
from sitl_common.signing import SigningPolicy
from sitl_common.sim_protocol import FC_COMPONENT_ID, SYSTEM_ID

GROUND_SYSTEM_ID = 255  # what QGroundControl uses
GROUND_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190

Predicate = Callable[[object], bool]
T = TypeVar("T")

# Telemetry decoded by compiled code (no pymavlink object per message): what a scripted session
# streams at 50 Hz. The rows of every kind are handed to `GroundLink.telemetry_listeners` right
# after their datagram, and kept in the history as `TelemetryRow`s.
FAST_TELEMETRY = (
    MessageLayout(mavlink.MAVLink_local_position_ned_message),
    MessageLayout(mavlink.MAVLink_attitude_message),
)
# Messages held (the oldest go first, a tenth at a time). A scripted session adds about 110 per
# second of FC time, a test flight about 150: a quarter of an hour of flight, far more than
# arrive while anyone waits (a cursor that falls behind gets a LookupError, never a gap).
HISTORY_LIMIT = 100_000


class LinkTimeout(TimeoutError):
    """A wait ended without what it waited for (the message says what, and for how long)."""


def param_name(msg) -> str:
    """A PARAM_VALUE's name without its NUL padding."""
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


class TelemetryRow:
    """A FAST_TELEMETRY message in the history: row `row` of `block` (wire-order field values,
    as the compiled decoder left them), turned into a pymavlink message only when someone looks
    at it (`message()`): most rows of a session are never looked at. Attributed to the FC's own
    component: only datagrams from the FC's address are decoded so, and the FC sends these kinds
    only of its own (the plant's state reaches it as HIL_* messages, which it does not route)."""

    __slots__ = ("layout", "block", "row", "peer_index", "fc_time_ms", "_message")

    def __init__(self, layout: MessageLayout, block: np.ndarray, row: int, fc_time_ms: int) -> None:
        self.layout = layout
        self.block = block
        self.row = row
        self.fc_time_ms = fc_time_ms
        self.peer_index = -1
        self._message = None

    def get_type(self) -> str:
        return self.layout.name

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        return SYSTEM_ID

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        return FC_COMPONENT_ID

    def message(self):
        if self._message is None:
            msg = self.layout.message(self.block[self.row])
            msg._header.srcSystem, msg._header.srcComponent = SYSTEM_ID, FC_COMPONENT_ID
            msg.peer_index, msg.fc_time_ms = self.peer_index, self.fc_time_ms
            self._message = msg
        return self._message


def _message(entry):
    """The pymavlink message of a history entry."""
    return entry.message() if type(entry) is TelemetryRow else entry


def _matches(entry, kind: str, component: int | None) -> bool:
    return entry.get_type() == kind and (component is None or entry.get_srcComponent() == component)


class Recording:
    """Messages in arrival order, the first at index `first` (a cursor, like `peer_index`),
    each stamped with `peer_index` and `fc_time_ms` (the newest FC time seen when it arrived).
    Picklable: a flight recorded once can be examined by tests in another process."""

    def __init__(self, history: list | None = None, first: int = 0) -> None:
        self.history: list = [] if history is None else history
        self.first = first

    def _entries(self, since: int) -> list:
        if since < self.first:
            raise LookupError(f"messages from index {since} on were asked for, but those before "
                              f"{self.first} are no longer held (history limit)")
        return self.history[since - self.first:]

    def messages(self, kind: str, since: int | None = None, predicate: Predicate | None = None,
                 component: int | None = None) -> list:
        """Every `kind` message (from `component`; None: any) from cursor `since` (default: the
        oldest held) on that satisfies `predicate`."""
        found = [_message(e) for e in self._entries(self.first if since is None else since) if _matches(e, kind, component)]
        return found if predicate is None else [m for m in found if predicate(m)]

    def statustexts(self, since: int | None = None, component: int | None = None) -> list[tuple[str, int]]:
        """(text, FC time ms) of every STATUSTEXT from the cursor on, chunks joined (MAVLink 2:
        the chunks of one text share a non-zero `id` and are ordered by `chunk_seq`)."""
        out: list[tuple[str, int]] = []
        open_chunks: dict[tuple[int, int], tuple[int, list]] = {}
        for m in self.messages("STATUSTEXT", since, component=component):
            fc_time_ms = getattr(m, "fc_time_ms", -1)  # (-1: received by a history that knows no FC time)
            if m.id == 0:
                out.append((m.text, fc_time_ms))
                continue
            key = (m.get_srcComponent(), m.id)
            if key not in open_chunks:
                open_chunks[key] = (len(out), [])
                out.append(("", fc_time_ms))
            slot, parts = open_chunks[key]
            parts.append((m.chunk_seq, m.text))
            out[slot] = ("".join(t for _, t in sorted(parts)), out[slot][1])
        return out

    def texts(self, since: int | None = None) -> list[str]:
        return [t for t, _ in self.statustexts(since)]

    def find_text(self, contains: str, since: int | None = None) -> tuple[str, int] | None:
        """The first (text, FC time ms) whose text contains `contains` (any case), or None."""
        for text, t in self.statustexts(since):
            if contains.lower() in text.lower():
                return text, t
        return None


class MessageHistory(Recording):
    """A Recording that grows as messages arrive (`append`, by whoever receives them) and can
    be waited on. A subclass says in `_pump` how a wait gets more messages: by receiving them
    itself, or by waiting for the thread that does."""

    def __init__(self, limit: int = HISTORY_LIMIT) -> None:
        super().__init__()
        self.limit = limit
        # Re-entrant: a wait holds it while its own thread receives (`_pump` → `append`).
        self._cond = threading.Condition(threading.RLock())
        # Per kind: where a wait without a cursor starts (see `wait_for`).
        self._queue: dict[str, int] = {}
        self.failure: BaseException | None = None  # what stopped the receiver, if anything did

    def _pump(self, timeout_s: float) -> None:
        raise NotImplementedError

    def _context(self) -> str:
        """What a timeout message adds about the state of the link."""
        return ""

    # ------------------------------------------------------------------ growing
    def append(self, entries: list) -> None:
        """Entries (pymavlink messages or TelemetryRows), in arrival order."""
        with self._cond:
            history = self.history
            index = self.first + len(history)
            for entry in entries:
                entry.peer_index = index
                index += 1
            history.extend(entries)
            if len(history) > self.limit + self.limit // 10:
                drop = len(history) - self.limit
                del history[:drop]
                self.first += drop
            self._cond.notify_all()

    def _entries(self, since: int) -> list:
        with self._cond:
            return super()._entries(since)

    def mark(self) -> int:
        """A cursor: waits with `since=mark()` see only what arrives after this call."""
        with self._cond:
            return self.first + len(self.history)

    def recording(self) -> Recording:
        """A snapshot of everything held so far."""
        with self._cond:
            return Recording(list(self.history), self.first)

    # ------------------------------------------------------------------ waiting
    def _poll_until(self, found: Callable[[], T | None], timeout_s: float) -> T | None:
        """found() (called with the history locked, again after every arrival) until it gives
        something other than None; None after timeout_s."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (result := found()) is None:
                if self.failure is not None:
                    raise RuntimeError(f"the link stopped receiving: {self.failure!r}") from self.failure
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._pump(min(remaining, 0.05))
            return result

    def _wait(self, found: Callable[[], T | None], what: str, timeout_s: float) -> T:
        result = self._poll_until(found, timeout_s)
        if result is None:
            raise LinkTimeout(f"no {what} within {timeout_s:g} s{self._context()}")
        return result

    def wait_for(self, kind: str, timeout_s: float = 5.0, predicate: Predicate | None = None, *,
                 since: int | None = None, component: int | None = None, keep: bool = False,
                 what: str | None = None):
        """The first `kind` message (from `component`; None: any, the FC routes the plant's)
        that satisfies `predicate`, at or after cursor `since`, waiting up to timeout_s.

        since: a cursor from `mark()`. Take it before sending a request and the answer cannot
        be missed, however early it comes and whoever else waits for the same kind.
        Without one, `kind` is read as a queue: the wait starts after the message of that kind
        that the last wait without a cursor returned (from the oldest held, at first) and, unless
        `keep`, moves the queue past what it returns. That is how a script reads state and
        telemetry: each call a newer message, and none skipped for arriving before the call (an
        FC that says something at once, e.g. a heartbeat on leaving MAV_STATE_BOOT, is heard).
        Nothing is removed: the queue moves for waits without a cursor only.
        what: the condition in words, for the timeout's message (default: the kind, the component)."""
        queued = since is None
        cursor = [self._queue.get(kind, 0) if queued else since]

        def found():
            if queued:  # (a queue older than the history starts at the oldest held)
                cursor[0] = max(cursor[0], self.first)
            entries = self._entries(cursor[0])
            cursor[0] += len(entries)
            for entry in entries:
                if _matches(entry, kind, component):
                    msg = _message(entry)
                    if predicate is None or predicate(msg):
                        return msg
            return None

        if what is None:
            what = kind + ("" if component is None else f" from component {component}") + (
                "" if predicate is None else " that satisfies the condition")
        msg = self._wait(found, what, timeout_s)
        if queued and not keep:
            with self._cond:
                self._queue[kind] = max(self._queue.get(kind, 0), msg.peer_index + 1)
        return msg

    def wait_for_any(self, kinds: tuple[str, ...], timeout_s: float, predicate: Predicate | None = None, *,
                     since: int, what: str):
        """The first message of any of `kinds` from cursor `since` on that satisfies `predicate`
        (a protocol's next step, whichever answer the other side chose)."""
        def found():
            for entry in self._entries(since):
                if entry.get_type() in kinds:
                    msg = _message(entry)
                    if predicate is None or predicate(msg):
                        return msg
            return None

        return self._wait(found, what, timeout_s)

    def wait_statustext(self, contains: str, timeout_s: float = 5.0, *, since: int) -> tuple[str, int]:
        """The first (text, FC time ms) from cursor `since` on whose joined text contains
        `contains` (any case)."""
        try:
            return self._wait(lambda: self.find_text(contains, since), f"STATUSTEXT containing {contains!r}", timeout_s)
        except LinkTimeout as exc:
            raise LinkTimeout(f"{exc}; got {self.texts(since)}") from None


class GroundLink(MessageHistory):
    """The ground station's end of the FC's GCS link (see the module docstring)."""

    def __init__(self, listen_port: int = 14550, host: str = LOOPBACK, fc_address: tuple[str, int] | None = None,
                 endpoint: UdpEndpoint | None = None, *, fast_telemetry: bool = True,
                 heartbeat_period_s: float | None = 1.0, history_limit: int = HISTORY_LIMIT,
                 signing_key: bytes | None = None) -> None:
        """endpoint: a socket bound already (the launcher binds one, to port 0, before it starts
        the FC that sends to it); otherwise one bound to (host, listen_port), 0 = any free port.
        fast_telemetry: decode FAST_TELEMETRY in compiled code (a session's 50 Hz streams);
        False: every message through pymavlink, with its header (sequence numbers, ids), as
        the tests examine them. heartbeat_period_s: None sends none. signing_key: sign every
        frame sent with this key (sitl_common.signing: the SHA-256 of a passphrase) and accept
        from the FC only frames signed with it (and unsigned HEARTBEAT, RADIO_STATUS)."""
        super().__init__(history_limit)
        self.endpoint = endpoint if endpoint is not None else UdpEndpoint(host, listen_port)
        self.codec = make_codec(GROUND_SYSTEM_ID, GROUND_COMPONENT_ID)
        # (no store: the ground keeps the FC's streams for its own lifetime only)
        self.signing = SigningPolicy(signing_key)
        self.signing.attach(self.codec, 0)
        self.fc_address = fc_address
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.endpoint.sock, selectors.EVENT_READ)
        self.listeners: list[Callable] = []  # called with every pymavlink message received
        # Called as listener(layout, rows) with the rows (wire-order field values) of each
        # FAST_TELEMETRY kind a datagram from the FC carried.
        self.telemetry_listeners: list[Callable[[MessageLayout, np.ndarray], None]] = []
        self._fast = fast_telemetry and signing_key is None  # (the compiled decoder checks no signature)
        self.decoder = FrameDecoder(FAST_TELEMETRY, [4] * len(FAST_TELEMETRY))
        self._time_slots = [layout.slot("time_boot_ms") for layout in FAST_TELEMETRY]
        self._newest: dict[str, object] = {}  # the newest history entry of each kind
        self.heartbeat_period_s = heartbeat_period_s
        self._last_heartbeat = 0.0
        self._send_lock = threading.Lock()  # the receiver thread's heartbeat shares the codec (sequence)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.fc_time_us = -1  # latest FC time seen in telemetry (time_boot_ms)

    @property
    def port(self) -> int:
        return self.endpoint.address[1]

    @property
    def fc_time_ms(self) -> int:
        """The newest FC time seen [ms] (-1 before any)."""
        return self.fc_time_us // 1000 if self.fc_time_us >= 0 else -1

    def _context(self) -> str:
        refused = self.signing.counters
        signing = (f"; signing refused {refused.unsigned} unsigned and {refused.bad_signature} badly signed frames"
                   if refused.total else "")
        return f" (FC time {self.fc_time_ms} ms{signing})"

    # ------------------------------------------------------------------ receive
    def start(self) -> "GroundLink":
        """Receive in a thread of our own from now on: waits then wait for it (from any
        thread), and listeners are called in it. Nobody else may call `poll`."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._receive_forever, name="ground-link", daemon=True)
            self._thread.start()
        return self

    def _receive_forever(self) -> None:
        try:
            while not self._stop.is_set():
                self.poll(0.05)
        except BaseException as exc:  # noqa: BLE001 - reported to every wait (a silent thread would look like a quiet FC)
            if not self._stop.is_set():
                with self._cond:
                    self.failure = exc
                    self._cond.notify_all()

    def _pump(self, timeout_s: float) -> None:
        if self._thread is not None:
            self._cond.wait(timeout_s)
        else:
            self.poll(timeout_s)

    def poll(self, timeout_s: float = 0.0) -> int:
        """Receive what is pending (waiting up to timeout_s for the first datagram); the number
        of messages received. Sends our heartbeat when it is due."""
        self._heartbeat_if_due()
        if timeout_s > 0.0 and not self.selector.select(timeout=timeout_s):
            return 0
        received: list = []
        while (datagram := self.endpoint.receive_raw()) is not None:
            data, sender = datagram
            if self._fast and sender == self.fc_address and data[:1] == b"\xfd":
                self._fast_telemetry(data, received)
                data = self.decoder.others
                if not data:
                    continue
            for msg in parse_datagram(self.codec, data):
                if msg.get_type() != "BAD_DATA":
                    self._received(msg, sender)
                    received.append(msg)
        if received:
            self.append(received)
        return len(received)

    def _fast_telemetry(self, data: bytes, received: list) -> None:
        d = self.decoder
        if d.decode(data) == 0:
            return
        for layout, base, rows, t_slot in zip(FAST_TELEMETRY, d.bases, d.counts.tolist(), self._time_slots):
            if not rows:
                continue
            block = d.values[base:base + rows * layout.slots].reshape(rows, layout.slots).copy()
            fc_ms = self.fc_time_ms
            for row, t in enumerate(block[:, t_slot].tolist()):
                fc_ms = max(fc_ms, int(t))
                received.append(entry := TelemetryRow(layout, block, row, fc_ms))
            self._newest[layout.name] = entry
            self.fc_time_us = fc_ms * 1000
            for listener in self.telemetry_listeners:
                listener(layout, block)

    def _received(self, msg, sender: tuple[str, int]) -> None:
        if msg.get_srcSystem() == SYSTEM_ID and self.fc_address is None:
            self.fc_address = sender
        t = getattr(msg, "time_boot_ms", None)
        if t is not None and msg.get_srcComponent() == FC_COMPONENT_ID:
            self.fc_time_us = max(self.fc_time_us, t * 1000)
        # FC time of the newest telemetry before (or in) this message: the FC sends a step's
        # telemetry and then that step's STATUSTEXTs.
        msg.fc_time_ms = self.fc_time_ms
        self._newest[msg.get_type()] = msg
        for listener in self.listeners:
            listener(msg)

    def latest(self, kind: str):
        """The newest message of a type received (pymavlink object), or None."""
        entry = self._newest.get(kind)
        return None if entry is None else _message(entry)

    def connect(self, timeout_s: float):
        """Wait for the FC's heartbeat (the FC sends to our port first, as PX4 does); returns it."""
        return self.wait_for("HEARTBEAT", timeout_s, lambda m: m.get_srcSystem() == SYSTEM_ID, component=FC_COMPONENT_ID)

    def wait_fc_time(self, time_ms: float, timeout_s: float = 30.0) -> int:
        """Block until telemetry shows FC time ≥ time_ms; returns the FC time seen [ms]."""
        return self._wait(lambda: self.fc_time_ms if self.fc_time_ms >= time_ms else None,
                          f"FC time of {time_ms:g} ms", timeout_s)

    def wait_fc_seconds(self, seconds: float, timeout_s: float = 30.0) -> int:
        """Let `seconds` of FC time pass (from the newest FC time seen)."""
        return self.wait_fc_time(self.fc_time_ms + seconds * 1000.0, timeout_s)

    # ------------------------------------------------------------------ send
    def _destination(self) -> tuple[str, int]:
        if self.fc_address is None:
            raise LinkTimeout("the flight controller has not been heard yet")
        return self.fc_address

    def send(self, msg) -> None:
        address = self._destination()
        with self._send_lock:
            self.endpoint.send(pack_message(msg, self.codec), address)

    def send_datagrams(self, datagrams) -> None:
        """Already encoded datagrams (a SetpointStream's, or any bytes), each sent as it is."""
        address = self._destination()
        with self._send_lock:
            for data in datagrams:
                self.endpoint.send(data, address)

    def _heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if (self.heartbeat_period_s is not None and self.fc_address is not None
                and now - self._last_heartbeat >= self.heartbeat_period_s):
            self._last_heartbeat = now
            self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                        mavlink.MAV_STATE_ACTIVE, 3))

    def command(self, command: int, *params: float, component: int = FC_COMPONENT_ID, timeout_s: float = 2.0,
                retries: int = 3, while_waiting: Callable[[], None] | None = None):
        """COMMAND_LONG and its COMMAND_ACK, from whichever component answers (the FC routes the
        plant's), re-sent like MAVSDK's: `retries` tries spread over timeout_s, each re-send with
        the next `confirmation` (MAVLink's mark of a retransmission: the FC answers it without
        executing the command twice). An ACK to an earlier try counts. `while_waiting` is called
        every 20 ms while the ACK is awaited (a setpoint stream that must not pause)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        tries = max(1, retries)
        cursor = self.mark()
        for attempt in range(tries):
            self.send(mavlink.MAVLink_command_long_message(SYSTEM_ID, component, command, min(attempt, 255), *p))
            deadline = time.monotonic() + timeout_s / tries
            while (remaining := deadline - time.monotonic()) > 0.0:
                try:
                    return self.wait_for("COMMAND_ACK", remaining if while_waiting is None else min(remaining, 0.02),
                                         lambda a: a.command == command, since=cursor,
                                         what=f"COMMAND_ACK for command {command}")
                except LinkTimeout:
                    if while_waiting is not None:
                        while_waiting()
        raise LinkTimeout(f"no COMMAND_ACK for command {command} after {tries} tries in {timeout_s:g} s{self._context()}")

    # ------------------------------------------------------------------ parameters
    def param_read(self, name: str, component: int = FC_COMPONENT_ID, timeout_s: float = 2.0):
        """PARAM_REQUEST_READ by name; returns the PARAM_VALUE."""
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_request_read_message(SYSTEM_ID, component, name.encode(), -1))
        return self.wait_for("PARAM_VALUE", timeout_s, lambda m: param_name(m) == name, since=cursor,
                             component=component, what=f"PARAM_VALUE of {name} from component {component}")

    def param_set(self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
                  component: int = FC_COMPONENT_ID, timeout_s: float = 2.0):
        """PARAM_SET; returns the PARAM_VALUE echo. An INT32 value is sent bytewise (PX4, QGC;
        fc/params/wire.py)."""
        wire = encode_param_value(value, "int" if param_type == mavlink.MAV_PARAM_TYPE_INT32 else "float")
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_set_message(SYSTEM_ID, component, name.encode(), wire, param_type))
        return self.wait_for("PARAM_VALUE", timeout_s, lambda m: param_name(m) == name, since=cursor,
                             component=component, what=f"PARAM_VALUE echo of {name} from component {component}")

    def param_download(self, component: int = FC_COMPONENT_ID, timeout_s: float = 20.0) -> dict[str, object]:
        """PARAM_REQUEST_LIST, then (like QGC) PARAM_REQUEST_READ of every index still missing
        each second. Returns {"count": n, "by_index": {i: msg}, "by_name": {name: msg},
        "messages": every PARAM_VALUE received}; LinkTimeout names the missing indices."""
        deadline = time.monotonic() + timeout_s
        cursor = self.mark()
        self.send(mavlink.MAVLink_param_request_list_message(SYSTEM_ID, component))
        count = self.wait_for("PARAM_VALUE", timeout_s, since=cursor, component=component).param_count
        by_index: dict[int, object] = {}
        scanned = [cursor]

        def complete() -> bool | None:
            for m in self.messages("PARAM_VALUE", scanned[0], component=component):
                by_index.setdefault(m.param_index, m)
            scanned[0] = self.mark()
            return True if all(i in by_index for i in range(count)) else None

        while self._poll_until(complete, min(1.0, max(0.0, deadline - time.monotonic()))) is None:
            missing = [i for i in range(count) if i not in by_index]
            if time.monotonic() >= deadline:
                raise LinkTimeout(f"no PARAM_VALUE for indices {missing} of {count} within {timeout_s:g} s")
            for i in missing:
                self.send(mavlink.MAVLink_param_request_read_message(SYSTEM_ID, component, b"", i))
        return {"count": count, "by_index": by_index, "by_name": {param_name(m): m for m in by_index.values()},
                "messages": self.messages("PARAM_VALUE", cursor, component=component)}

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.selector.close()
        self.endpoint.close()
