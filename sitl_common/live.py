"""The live view: every process's log channels, decimated, on one Foxglove WebSocket server
(docs/foxglove.md; what it exposes: docs/security.md).

One process **hosts** the server (`LiveHub`: foxglove-sdk's WebSocket server, the maintained
one), the others **forward** to it (`LiveForwarder`) over loopback UDP. `open_live(url)` decides:
it hosts if it can bind the URL's port, and forwards to that port if another process already
holds it. So plant, FC and ground can all be started with the same `--live URL` in any order;
`ground scenario --live` hosts the server itself (port 0 allowed: the bound port is passed on to
the plant and the FC). The hub's UDP port is the WebSocket's TCP port number.

What flows is what the logs write (`McapLog.attach_live`): the same topics, schemas and
encodings as the MCAP files, the same payload bytes and simulated log times, so a viewer decodes
a live message exactly as it decodes the file's.

* **State channels** (`Retain.last == 1`: the per-step records, the vehicle scene) are
  decimated to `LiveTap.rate_hz` of wall time (the newest record of each channel when due).
* **History channels** (`Retain.last > 1`: logs, events, commands, status, the path segments)
  are forwarded message by message, at most `HISTORY_RATE_HZ` per channel (burst as many).
* **Late joiners.** The hub keeps each channel's newest message (a history channel its last
  `Retain.last`; `/tf` also its first, the static world → ned) and sends them to a client when
  it subscribes, to that client only (the SDK's per-client sink id).
* **Costs.** A forwarder sends each poll's records as one datagram (`publish_many`: one wake-up
  of the hub per process and poll, not one per channel), with or without a viewer; the hub's
  SDK drops messages for channels nobody subscribed. The hub's thread and the SDK's run at nice
  +`LIVE_NICE`, so serving a viewer waits for the control loop. A viewer that disconnects
  leaves nothing behind: the SDK unsubscribes it. Measured: bench/live_view.py,
  docs/benchmarks.md.
"""

from __future__ import annotations

import collections
import math
import os
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol
from urllib.parse import urlparse

__all__ = [
    "DEFAULT_URL",
    "HISTORY_RATE_HZ",
    "LiveForwarder",
    "LiveHub",
    "LiveSink",
    "LiveTap",
    "Retain",
    "open_live",
    "parse_live_url",
]

DEFAULT_URL = "ws://127.0.0.1:8765"
HISTORY_RATE_HZ = 100.0
# A forwarder repeats its advertisements this often [s] (a hub started later learns them).
READVERTISE_S = 1.0
# Messages the server queues per viewer (the SDK drops the oldest beyond): room for what a late
# viewer is sent at once (every channel's retained messages) on top of the stream.
CLIENT_BACKLOG = 16384
TIME_PERIOD_S = 0.02  # the hub tells viewers the simulated time at most this often [s of wall time]
# The live view's threads (the hub's and the SDK's server threads) run at this much lower a
# scheduling priority [nice steps]: on a machine whose cores the lockstep pair keeps busy, a
# viewer's traffic must wait for the control loop, never the other way round.
LIVE_NICE = 10
_MAX_DATAGRAM = 65000
_MAX_SOURCES = 16  # forwarders a hub keeps channels for
_MAX_CHANNELS_PER_SOURCE = 256
_OP_ADVERTISE, _OP_MESSAGE, _OP_BATCH = b"A", b"M", b"B"
_MESSAGE_HEAD = struct.Struct("<cIQ")  # op, channel key, log time [ns]
_BATCH_ITEM = struct.Struct("<IQI")  # (after op "B", repeated) channel key, log time [ns], payload bytes
_ADVERTISE_HEAD = struct.Struct("<cIHB")  # op, channel key, retain last, keep first
_MCAP_MESSAGE_HEADER_BYTES = 31  # opcode, length, channel, sequence, log and publish time


@dataclass(frozen=True)
class Retain:
    """What the hub keeps of a channel for a viewer that subscribes later: the newest `last`
    messages, and the channel's first message too if `first` (the static /tf)."""

    last: int = 1
    first: bool = False


def parse_live_url(text: str) -> tuple[str, int]:
    """(host, port) of ``ws://HOST:PORT`` (also ``HOST:PORT`` or ``PORT``); ValueError otherwise."""
    raw = text.strip()
    if raw.isdigit():
        raw = f"ws://127.0.0.1:{raw}"
    elif "://" not in raw:
        raw = "ws://" + raw
    url = urlparse(raw)
    if url.scheme != "ws":
        raise ValueError(f"live URL must be ws://HOST:PORT, got {text!r}")
    try:
        port = url.port
    except ValueError:
        raise ValueError(f"live URL has a bad port: {text!r}") from None
    if not url.hostname or port is None or url.path not in ("", "/"):
        raise ValueError(f"live URL must be ws://HOST:PORT, got {text!r}")
    return url.hostname, port


class LiveSink(Protocol):
    """Where a process's `LiveTap` puts its channels: a hub (in-process) or a forwarder."""

    url: str

    def advertise(self, key: int, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str, retain: Retain) -> None: ...

    def publish(self, key: int, log_time_ns: int, payload: bytes) -> None: ...

    def publish_many(self, messages: list[tuple[int, int, bytes]]) -> None: ...

    def tick(self) -> None: ...

    def close(self) -> None: ...


# ------------------------------------------------------------------------------------ hub
@dataclass
class _HubChannel:
    channel: object  # foxglove.Channel
    retain: Retain
    first: tuple[int, bytes] | None
    kept: collections.deque


class LiveHub:
    """The WebSocket server and the UDP port forwarders send to (same port number).

    Messages from forwarders are read by a thread; the process's own tap publishes directly
    (`source()`). Thread-safe."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, name: str = "intsmc-sitl") -> None:
        import foxglove
        from foxglove.websocket import Capability

        self._foxglove = foxglove
        self._lock = threading.Lock()
        self._channels: dict[tuple, _HubChannel] = {}
        self._by_id: dict[int, _HubChannel] = {}
        self._subscriptions: collections.deque = collections.deque()
        self._latest_time_ns = 0
        self._time_sent_ns = -1
        self._next_time_s = 0.0
        self.refused = 0  # datagrams from too many sources or channels, malformed or oversized
        self._context = foxglove.Context()
        attempts = 5 if port == 0 else 1
        for attempt in range(attempts):
            try:
                self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                                     server_listener=self, capabilities=[Capability.Time],
                                                     message_backlog_size=CLIENT_BACKLOG)
            except RuntimeError as exc:
                if "in use" in str(exc):
                    raise OSError(98, f"live server: {host}:{port} is in use") from None
                raise
            self.port = int(self._server.port)
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._udp.bind((host, self.port))
                break
            except OSError:
                self._udp.close()
                self._server.stop()
                if attempt == attempts - 1:
                    raise
        self.host = host
        self.url = f"ws://{host}:{self.port}"
        self._udp.settimeout(0.05)
        self._udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._running = True
        self._lowered: set[str] = set()
        self._thread = threading.Thread(target=self._serve, name="live-hub", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- the SDK's callbacks
    def on_subscribe(self, client, channel) -> None:
        # (Called on the server's thread: the retained messages go out from ours.)
        self._subscriptions.append((client.id, channel.id))

    def on_unsubscribe(self, client, channel) -> None:
        return None

    # ---------------------------------------------------------------- channels, messages
    def source(self, name: str) -> _LocalSource:
        """A sink for this process's own tap, its channels kept apart from forwarded ones."""
        return _LocalSource(self, name)

    def advertise(self, source: object, key: int, topic: str, schema_name: str, schema_encoding: str,
                  schema_data: bytes, message_encoding: str, retain: Retain) -> None:
        ident = (source, key)
        with self._lock:
            known = self._channels.get(ident)
            if known is not None:
                return
            if len(self._channels) >= _MAX_SOURCES * _MAX_CHANNELS_PER_SOURCE or \
                    len({s for s, _ in self._channels}) >= _MAX_SOURCES and all(s != source for s, _ in self._channels):
                self.refused += 1
                return
            schema = self._foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            channel = self._foxglove.Channel(topic, schema=schema, message_encoding=message_encoding,
                                             context=self._context)
            entry = _HubChannel(channel, retain, None, collections.deque(maxlen=max(1, retain.last)))
            self._channels[ident] = entry
            self._by_id[channel.id()] = entry

    def publish(self, source: object, key: int, log_time_ns: int, payload: bytes) -> None:
        with self._lock:
            entry = self._channels.get((source, key))
            if entry is None:
                return  # not advertised (yet): a forwarder re-advertises within READVERTISE_S
            if entry.retain.first and entry.first is None:
                entry.first = (log_time_ns, payload)
            else:
                entry.kept.append((log_time_ns, payload))
            entry.channel.log(payload, log_time=log_time_ns)
            if log_time_ns > self._latest_time_ns:
                self._latest_time_ns = log_time_ns

    def tick(self) -> None:
        """Retained messages to new subscribers, the server's time to everyone (a viewer's clock
        follows simulated time). Called by the hub's thread; safe from any."""
        while self._subscriptions:
            client_id, channel_id = self._subscriptions.popleft()
            with self._lock:
                entry = self._by_id.get(channel_id)
                if entry is None:
                    continue
                backlog = ([entry.first] if entry.first is not None else []) + list(entry.kept)
                for t_ns, payload in backlog:
                    entry.channel.log(payload, log_time=t_ns, sink_id=client_id)
        now = time.monotonic()
        if now < self._next_time_s:
            return
        self._next_time_s = now + TIME_PERIOD_S
        with self._lock:
            latest = self._latest_time_ns
        if latest != self._time_sent_ns:
            self._time_sent_ns = latest
            self._server.broadcast_time(latest)

    def _lower_priority(self) -> None:
        """This thread and the SDK's server threads (tokio's workers) to nice +LIVE_NICE, once
        each (Linux; elsewhere they keep the process's priority)."""
        try:
            tasks = os.listdir("/proc/self/task")
        except OSError:
            return
        for tid in tasks:
            if tid in self._lowered:
                continue
            try:
                with open(f"/proc/self/task/{tid}/comm") as f:
                    name = f.read().strip()
                if int(tid) == threading.get_native_id() or name.startswith("tokio-"):
                    os.setpriority(os.PRIO_PROCESS, int(tid), os.getpriority(os.PRIO_PROCESS, int(tid)) + LIVE_NICE)
                    self._lowered.add(tid)
            except (OSError, ValueError):  # (a thread that ended meanwhile)
                continue

    def _serve(self) -> None:
        self._lower_priority()
        next_check = time.monotonic() + READVERTISE_S
        recv = self._udp.recvfrom
        while self._running:
            try:
                data, sender = recv(_MAX_DATAGRAM + 64)
            except TimeoutError:
                self.tick()
                continue
            except OSError:
                if not self._running:
                    return
                continue
            try:
                self._datagram(data, sender)
            except (ValueError, struct.error, UnicodeDecodeError):
                self.refused += 1
            self.tick()
            if time.monotonic() >= next_check:  # (the SDK may start threads later)
                next_check = time.monotonic() + READVERTISE_S
                self._lower_priority()

    def _datagram(self, data: bytes, sender: tuple[str, int]) -> None:
        op = data[:1]
        if op == _OP_BATCH:
            pos, end = 1, len(data)
            while pos < end:
                key, t_ns, n = _BATCH_ITEM.unpack_from(data, pos)
                pos += _BATCH_ITEM.size
                if pos + n > end:
                    raise ValueError("truncated live batch")
                self.publish(sender, key, t_ns, data[pos:pos + n])
                pos += n
        elif op == _OP_MESSAGE:
            _, key, t_ns = _MESSAGE_HEAD.unpack_from(data, 0)
            self.publish(sender, key, t_ns, data[_MESSAGE_HEAD.size:])
        elif op == _OP_ADVERTISE:
            _, key, last, first = _ADVERTISE_HEAD.unpack_from(data, 0)
            if key >= _MAX_CHANNELS_PER_SOURCE:
                raise ValueError("channel key out of range")
            pos = _ADVERTISE_HEAD.size
            texts = []
            for _ in range(4):
                (n,) = struct.unpack_from("<I", data, pos)
                texts.append(data[pos + 4:pos + 4 + n].decode())
                pos += 4 + n
            topic, schema_name, schema_encoding, message_encoding = texts
            self.advertise(sender, key, topic, schema_name, schema_encoding, data[pos:], message_encoding,
                           Retain(max(1, last), bool(first)))
        else:
            raise ValueError("unknown live datagram")

    def topics(self) -> list[str]:
        with self._lock:
            return sorted(e.channel.topic() for e in self._channels.values())

    def close(self) -> None:
        if not self._running:
            return
        self._running = False
        self._thread.join(timeout=2.0)
        self._udp.close()
        self._server.stop()


class _LocalSource:
    """The hub's own process as a `LiveSink`."""

    def __init__(self, hub: LiveHub, name: str) -> None:
        self.hub = hub
        self.url = hub.url
        self._name = ("local", name)

    def advertise(self, key: int, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str, retain: Retain) -> None:
        self.hub.advertise(self._name, key, topic, schema_name, schema_encoding, schema_data, message_encoding, retain)

    def publish(self, key: int, log_time_ns: int, payload: bytes) -> None:
        self.hub.publish(self._name, key, log_time_ns, payload)

    def publish_many(self, messages: list[tuple[int, int, bytes]]) -> None:
        for key, log_time_ns, payload in messages:
            self.hub.publish(self._name, key, log_time_ns, payload)

    def tick(self) -> None:
        return None

    def close(self) -> None:
        self.hub.close()


# ------------------------------------------------------------------------------ forwarder
class LiveForwarder:
    """Sends a process's channels to the hub at (host, port) over UDP. A hub that is not there
    (yet) costs a datagram the kernel discards; advertisements are repeated every READVERTISE_S."""

    def __init__(self, host: str, port: int) -> None:
        self.url = f"ws://{host}:{port}"
        self._address = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._adverts: list[bytes] = []
        self._next_advertise = 0.0
        self.dropped = 0  # datagrams the kernel refused (hub gone, buffer full) or too large

    def advertise(self, key: int, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str, retain: Retain) -> None:
        head = _ADVERTISE_HEAD.pack(_OP_ADVERTISE, key, min(retain.last, 0xFFFF), retain.first)
        texts = b"".join(struct.pack("<I", len(t.encode())) + t.encode()
                         for t in (topic, schema_name, schema_encoding, message_encoding))
        datagram = head + texts + schema_data
        if len(datagram) > _MAX_DATAGRAM:
            self.dropped += 1
            return
        self._adverts.append(datagram)
        self._send(datagram)

    def publish(self, key: int, log_time_ns: int, payload: bytes) -> None:
        if len(payload) > _MAX_DATAGRAM:
            self.dropped += 1
            return
        self._send(_MESSAGE_HEAD.pack(_OP_MESSAGE, key, log_time_ns) + payload)

    def publish_many(self, messages: list[tuple[int, int, bytes]]) -> None:
        """A poll's records in as few datagrams as hold them: one wake-up of the hub's thread
        instead of one per channel (the hub shares the machine with the control loop)."""
        parts, size = [_OP_BATCH], 1
        for key, log_time_ns, payload in messages:
            n = _BATCH_ITEM.size + len(payload)
            if 1 + n > _MAX_DATAGRAM:
                self.dropped += 1
                continue
            if size + n > _MAX_DATAGRAM:
                self._send(b"".join(parts))
                parts, size = [_OP_BATCH], 1
            parts += (_BATCH_ITEM.pack(key, log_time_ns, len(payload)), payload)
            size += n
        if size > 1:
            self._send(b"".join(parts))

    def tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_advertise:
            self._next_advertise = now + READVERTISE_S
            for datagram in self._adverts:
                self._send(datagram)

    def _send(self, datagram: bytes) -> None:
        try:
            self._sock.sendto(datagram, self._address)
        except OSError:  # no hub (ICMP refused), buffer full: the live view is best effort
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()


def open_live(url: str, name: str) -> LiveSink:
    """Host the live server at `url` if its port is free (port 0: any), else forward to the
    process that holds it. `name` tells this process's channels apart in the hub."""
    host, port = parse_live_url(url)
    try:
        return LiveHub(host, port).source(name)
    except OSError as exc:
        if port == 0 or exc.errno != 98:
            raise
    return LiveForwarder(host, port)


# ------------------------------------------------------------------------------------ tap
class LiveTap:
    """A log's channels on a `LiveSink` (see `McapLog.attach_live`): JSON and other directly
    written messages as they are written, queued records (`RecordQueue`) at `poll`, the newest
    of each channel, at most `rate_hz` per second of wall time."""

    def __init__(self, sink: LiveSink, rate_hz: float = 50.0, clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0:
            raise ValueError(f"live rate must be positive, got {rate_hz!r}")
        self.sink = sink
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._next_poll = 0.0
        self._retain: dict[int, Retain] = {}
        self._next_due: dict[int, float] = {}
        self._tokens: dict[int, float] = {}
        self._token_time: dict[int, float] = {}
        self.suppressed = 0  # history messages over HISTORY_RATE_HZ
        self._seen = 0  # queued records already looked at (the queue restarts at 0 when drained)
        self._sent_at: dict[int, float] = {}  # per queued channel: when its newest record went

    def advertise(self, key: int, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str, retain: Retain) -> None:
        self._retain[key] = retain
        self.sink.advertise(key, topic, schema_name, schema_encoding, schema_data, message_encoding, retain)

    def message(self, key: int, log_time_ns: int, payload: bytes) -> None:
        """A message written directly: history channels each (rate-limited), state channels
        when due."""
        retain = self._retain.get(key)
        if retain is None:
            return
        now = self._clock()
        if retain.last > 1 or retain.first:
            tokens = min(HISTORY_RATE_HZ, self._tokens.get(key, HISTORY_RATE_HZ)
                         + (now - self._token_time.get(key, now)) * HISTORY_RATE_HZ)
            self._token_time[key] = now
            if tokens < 1.0:
                self._tokens[key] = tokens
                self.suppressed += 1
                return
            self._tokens[key] = tokens - 1.0
        elif now < self._next_due.get(key, 0.0):
            return
        else:
            self._next_due[key] = now + self.period_s
        self.sink.publish(key, log_time_ns, bytes(payload))

    def poll(self, queue, draining: bool = False) -> None:
        """The newest queued record of each channel, if the tap is due (called at the owner's
        idle moment). `draining`: the log is about to move its queue into the file, so this is
        the last look at those records: channels not sent within the period go now."""
        now = self._clock()
        if not draining:
            if now < self._next_poll:
                return
            self._next_poll = now + self.period_s
            self.sink.tick()
        n = int(queue.counts[0])
        seen = self._seen
        self._seen = n
        if n <= seen:
            return
        import numpy as np  # (here: the CLIs import this module's constants without numpy)

        meta = queue.meta
        newest = n - 1 - np.unique(meta[seen:n, 0][::-1], return_index=True)[1]
        buf = queue.buf
        sent = self._sent_at
        batch = []
        for row in newest.tolist():
            channel = int(meta[row, 0])
            if draining and now - sent.get(channel, -math.inf) < self.period_s:
                continue
            sent[channel] = now
            start = int(meta[row - 1, 2]) if row > 0 else 0
            batch.append((channel, int(meta[row, 1]), buf[start + _MCAP_MESSAGE_HEADER_BYTES:int(meta[row, 2])].tobytes()))
        if batch:
            self.sink.publish_many(batch)

    @property
    def serving_port(self) -> int | None:
        """The port of the live view this process serves, or None if it forwards."""
        return self.sink.hub.port if isinstance(self.sink, _LocalSource) else None

    def describe(self) -> str:
        """Where a viewer connects, and this process's part."""
        serving = self.serving_port is not None
        return f"{self.sink.url} ({'serving' if serving else 'forwarding to the process serving it'})"

    def queue_drained(self) -> None:
        """The log moved its queue into the file: the next records start at row 0 again."""
        self._seen = 0

    def close(self) -> None:
        self.sink.close()
