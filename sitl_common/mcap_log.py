"""MCAP logging shared by the plant, the flight controller and the ground script (docs/logs.md).

Every process writes one MCAP file that Foxglove opens directly. Two kinds of channel:

* **ROS 1 records** (`McapLog.record_channel`, message encoding ``ros1``, schema ``ros1msg``):
  the per-step channels. A `sitl_common.records.Record` declares the fields; its payload is the
  fields' little-endian bytes, encoded by one compiled call. Readers get numpy columns back.
* **JSON** (`McapLog.channel`, ``json`` with a ``jsonschema``): the irregular, low-rate ones
  (commands, events, parameters, notices), whose shape varies from message to message.

Log times are *simulated* time in nanoseconds; ``publish_time`` equals ``log_time``. The file's
``log_format`` metadata record carries `LOG_FORMAT_VERSION`; files without it are version 1
(every channel JSON), which `LogFile` still reads.

The writer is this module's own chunker on top of the mcap library's public record classes
(`mcap.records`, `mcap.data_stream.RecordBuilder`): Message records are packed straight into
the open chunk with one `struct` call, because `mcap.writer.Writer.add_message` costs ~10 µs
per message in Python and a step logs several. tests/test_mcap_log.py checks that mcap's own
reader reads every file (messages, summary, indexes) as mcap's Writer would have written it.

Determinism
    Two runs that log the same message sequence produce byte-identical files: chunk boundaries
    depend only on log time and byte counts, schemas are serialised with fixed separators, and
    the header carries only the library name. (zstd output is the same for the same input,
    level and zstandard version.)

Crash safety
    Messages collect in an in-memory chunk. The chunk is compressed, written and the file object
    flushed to the OS whenever log time has advanced by ``flush_period_ns`` since the previous
    flush, or when the chunk holds about ``chunk_size_bytes``. So:

    * SIGKILL (or a hard crash) loses at most the last ``flush_period_ns`` of log time, and
      never corrupts what is on disk: the file is a clean prefix of the full stream, which
      `LogFile` and `read_messages` read up to the cut.
    * SIGINT / SIGTERM: call ``close_on_signals()`` once at start-up; it turns both signals into
      ``SystemExit(128 + signum)`` in the main thread. Processes **must** wrap their main loop in
      ``try: ... finally: log.close()`` (or ``with McapLog(...)``) so the summary and footer get
      written. A signal that arrives while the writer is in the middle of a record is deferred
      until that record is complete and then raised from the same call.
    * The OS page cache survives a killed process; the logger does not ``fsync``.

NaN policy
    ROS 1 float fields carry NaN and infinities as they are. JSON has neither: non-finite floats
    (also inside numpy arrays and nested containers) are written as ``null``; readers of either
    kind get None back in dicts, NaN in numpy columns.

A ``McapLog`` is used from one thread only (the process's main loop).
"""

from __future__ import annotations

import json
import math
import operator
import signal
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, BinaryIO

import numpy as np

from sitl_common.jit import jit
from sitl_common.live import LiveTap, Retain
from sitl_common.records import ROS1_MESSAGE_ENCODING, ROS1_SCHEMA_ENCODING, Record, pack_runs

__all__ = [
    "LOG_FORMAT_VERSION",
    "MCAP_MAGIC",
    "LogFile",
    "McapLog",
    "RecordQueue",
    "RecordSet",
    "Table",
    "close_on_signals",
    "is_finished",
    "read_messages",
    "read_topic",
]

# The 8-byte magic that starts and ends every MCAP file; a finished file ends with it.
MCAP_MAGIC = b"\x89MCAP0\r\n"
# 1: every channel JSON (the first stack). 2: per-step channels as ROS 1 records.
LOG_FORMAT_VERSION = 2
LIBRARY = "intsmc-sitl"

_UINT64_LIMIT = 1 << 64
# What the live view keeps of a JSON channel (commands, events, notices) for a late viewer.
JSON_RETAIN = Retain(last=200)
_JSON_SCHEMA_ENCODING = "jsonschema"
_JSON_MESSAGE_ENCODING = "json"

# Opcodes (MCAP specification).
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_METADATA, _OP_METADATA_INDEX = 0x07, 0x08, 0x0C, 0x0D
_OP_STATISTICS, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0B, 0x0E, 0x0F

# Message record: opcode, record length, channel id, sequence (0), log time, publish time.
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED_BYTES = 2 + 4 + 8 + 8
_RECORD_HEADER = struct.Struct("<BQ")


# zstd level 1: the per-step records are mostly float32 and compress about as well at level 1 as
# at 3 (1.21 vs 1.23 for the FC's, 1.89 for the plant's) in half the time (a chunk every 0.25 s
# of log time, written on the step that closes it).
ZSTD_LEVEL = 1


def _compressor() -> tuple[str, Any]:
    """zstd when the ``zstandard`` module is there (mcap depends on it), else no compression."""
    try:
        import zstandard
    except ImportError:  # pragma: no cover - mcap installs zstandard
        return "", None
    return "zstd", zstandard.ZstdCompressor(level=ZSTD_LEVEL)


def _json_fallback(value: Any) -> Any:
    """``default=`` hook of the encoder: numpy arrays and scalars become lists / Python numbers."""
    to_list = getattr(value, "tolist", None)
    if to_list is not None:
        return to_list()
    raise TypeError(f"object of type {type(value).__name__} is not JSON serialisable")


def _replace_non_finite(value: Any) -> Any:
    """Copy of ``value`` with every non-finite float replaced by ``None`` (rare messages only)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _replace_non_finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_replace_non_finite(item) for item in value]
    if not isinstance(value, (str, int, bool)) and hasattr(value, "tolist"):
        return _replace_non_finite(value.tolist())
    return value


def _encode_schema(schema: Mapping[str, Any]) -> bytes:
    # Fixed separators and insertion order: the schema bytes are part of the deterministic file.
    return json.dumps(schema, separators=(",", ":"), allow_nan=False).encode()


def _prefixed(text: str | bytes) -> bytes:
    data = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(data)) + data


def _string_map(data: Mapping[str, str]) -> bytes:
    body = b"".join(_prefixed(k) + _prefixed(v) for k, v in data.items())
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEADER.pack(opcode, len(body)) + body


@dataclass
class _Channel:
    channel_id: int
    topic: str
    schema_id: int
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    live_retain: Retain


@dataclass
class _ChunkIndexEntry:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    index_offsets: dict[int, int]
    index_length: int
    compressed_size: int
    uncompressed_size: int


@dataclass
class _Summary:
    schemas: list[bytes] = field(default_factory=list)
    channels: list[bytes] = field(default_factory=list)
    chunk_indexes: list[_ChunkIndexEntry] = field(default_factory=list)
    metadata_indexes: list[tuple[int, int, str]] = field(default_factory=list)
    message_count: int = 0
    message_start_ns: int = 0
    message_end_ns: int = 0
    channel_counts: dict[int, int] = field(default_factory=dict)


# ----------------------------------------------------------------------------- record sets
# A record set's plan rows: channel id, payload size, first index entry, first run, run count,
# scratch offset (see RecordSet).
_PLAN_CHANNEL, _PLAN_SIZE, _PLAN_INDEX, _PLAN_RUN, _PLAN_NRUNS, _PLAN_SCRATCH = range(6)
_MESSAGE_HEADER_BYTES = _MESSAGE_HEADER.size  # 31


@jit
def _put_u64(buf, pos, x):
    for k in range(8):
        buf[pos + k] = (x >> (8 * k)) & 0xFF


@jit
def queue_records(buf, meta, counts, log_time_ns, values, plan, mask, index, runs, scratch):
    """Queue the records of `plan` whose bit is set in `mask` (bit k: row k) as complete MCAP
    Message records at log_time_ns: header, then the payload `Record.pack` gives for `values`.
    Returns False, queuing nothing, if the queue has no room for all of them."""
    n, pos = counts[0], counts[1]
    need_bytes = 0
    need = 0
    for r in range(plan.shape[0]):
        if (mask >> r) & 1:
            need += 1
            need_bytes += _MESSAGE_HEADER_BYTES + plan[r, _PLAN_SIZE]
    if n + need > meta.shape[0] or pos + need_bytes > buf.size:
        return False
    for r in range(plan.shape[0]):
        if not (mask >> r) & 1:
            continue
        size, s0 = plan[r, _PLAN_SIZE], plan[r, _PLAN_SCRATCH]
        out = scratch[s0:s0 + size]
        run0 = plan[r, _PLAN_RUN]
        pack_runs(values, index[plan[r, _PLAN_INDEX]:], runs[run0:run0 + plan[r, _PLAN_NRUNS]], out)
        channel = plan[r, _PLAN_CHANNEL]
        buf[pos] = _OP_MESSAGE
        _put_u64(buf, pos + 1, _MESSAGE_FIXED_BYTES + size)
        buf[pos + 9] = channel & 0xFF
        buf[pos + 10] = (channel >> 8) & 0xFF
        for k in range(4):
            buf[pos + 11 + k] = 0  # sequence
        _put_u64(buf, pos + 15, log_time_ns)
        _put_u64(buf, pos + 23, log_time_ns)
        for k in range(size):
            buf[pos + _MESSAGE_HEADER_BYTES + k] = out[k]
        pos += _MESSAGE_HEADER_BYTES + size
        meta[n, 0] = channel
        meta[n, 1] = log_time_ns
        meta[n, 2] = pos
        n += 1
    counts[0], counts[1] = n, pos
    return True


@jit
def queue_record_rows(buf, meta, counts, times_ns, rows, plan, index, runs, scratch):
    """`queue_records` of every record of `plan` for each row of `rows` (the source vector of
    the records at times_ns[k]), in row order; returns how many rows fitted in the queue."""
    mask = (1 << plan.shape[0]) - 1
    for k in range(rows.shape[0]):
        if not queue_records(buf, meta, counts, times_ns[k], rows[k], plan, mask, index, runs, scratch):
            return k
    return rows.shape[0]


@jit
def message_index_records(rows, n, out, table):
    """The Message Index records of a chunk whose messages are rows[:n] (channel id, log time,
    offset): one per channel, by channel id, entries in write order, laid end to end in `out`.
    `table` ← (channel id, offset of its record in out, entries) per channel. Returns (channels,
    bytes, earliest and latest log time)."""
    top = 0
    start, end = rows[0, 1], rows[0, 1]
    for r in range(n):
        top = max(top, rows[r, 0])
        start = min(start, rows[r, 1])
        end = max(end, rows[r, 1])
    counts = np.zeros(top + 1, np.int64)
    for r in range(n):
        counts[rows[r, 0]] += 1
    pos = 0
    k = 0
    for c in range(top + 1):
        m = counts[c]
        if m == 0:
            continue
        table[k, 0], table[k, 1], table[k, 2] = c, pos, m
        k += 1
        out[pos] = _OP_MESSAGE_INDEX
        _put_u64(out, pos + 1, 2 + 4 + 16 * m)
        out[pos + 9] = c & 0xFF
        out[pos + 10] = (c >> 8) & 0xFF
        size = 16 * m
        for b in range(4):
            out[pos + 11 + b] = (size >> (8 * b)) & 0xFF
        pos += 15
        for r in range(n):
            if rows[r, 0] == c:
                _put_u64(out, pos, rows[r, 1])
                _put_u64(out, pos + 8, rows[r, 2])
                pos += 16
    return k, pos, start, end


@jit
def _first_close(times, ends, i, deadline, base, size_limit):
    """The first queued record from i on after which `_append` would close the chunk (its log
    time at or past the deadline, or the chunk then reaching size_limit bytes), or −1."""
    for j in range(i, times.size):
        if times[j] >= deadline or base + ends[j] >= size_limit:
            return j
    return -1


def warm_up() -> None:
    """Load `_first_close` for both layouts a drain hands it (numba types them apart): columns
    of the queue's rows (strided), and a single row's, which numpy calls contiguous. Without
    this, a one-record drain compiles it mid-flight."""
    rows = np.zeros((4, 3), np.int64)
    for view in (rows[:, 1], rows[:1, 1]):
        _first_close(view, view, 0, 1, 0, 1)


class RecordQueue:
    """MCAP Message records encoded by compiled code, waiting in write order for `McapLog` to
    move them into its chunk. The log drains the queue before it writes anything else, and
    closes chunks at the same records as writing them one by one would, so the file is the same
    as with immediate writes; queuing costs one compiled call per step instead of a Python call
    per message."""

    def __init__(self, capacity_bytes: int = 1 << 18, capacity_records: int = 4096) -> None:
        self.buf = np.zeros(capacity_bytes, np.uint8)
        self.meta = np.zeros((capacity_records, 3), np.int64)  # channel, log time, end offset
        self.counts = np.zeros(2, np.int64)  # records, bytes

    def __len__(self) -> int:
        return int(self.counts[0])


class RecordSet:
    """Several record channels whose values come from one float64 source vector, queued together
    by one compiled call (`queue(t_ns, values, mask)`): row k of `entries` is (channel id,
    record, index into the source: see `Record.index_into`, None for the record's own slots)."""

    def __init__(self, log: McapLog, entries: Sequence[tuple[int, Record, np.ndarray | None]]) -> None:
        if not 0 < len(entries) <= 62:
            raise ValueError("a record set has 1 to 62 records")
        plan, index, runs, scratch = [], [], [], []
        offset = 0
        for channel_id, record, idx in entries:
            if channel_id not in log._channel_ids:
                raise ValueError(f"unknown channel id {channel_id}")
            plan.append([channel_id, record.size, len(index), len(runs), record._runs.shape[0], offset])
            index += (record._identity if idx is None else np.asarray(idx, np.int64)).tolist()
            runs += record._runs.tolist()
            scratch.append(record._template)
            offset += record.size
        self._log = log
        self._plan = np.array(plan, dtype=np.int64)
        self._index = np.array(index, dtype=np.int64)
        self._runs = np.array(runs, dtype=np.int64).reshape(-1, 4)
        self._scratch = np.concatenate(scratch) if scratch else np.zeros(0, np.uint8)
        self.all = (1 << len(entries)) - 1

    def queue_rows(self, times_ns: np.ndarray, rows: np.ndarray) -> None:
        """All the set's records for each row of `rows` (a source vector per row), at times_ns."""
        q = self._log.queue
        times = np.ascontiguousarray(times_ns, dtype=np.int64)
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        done = 0
        while done < rows.shape[0]:
            n = queue_record_rows(q.buf, q.meta, q.counts, times[done:], rows[done:], self._plan, self._index,
                                  self._runs, self._scratch)
            if n == 0 and len(q) == 0:
                raise ValueError("records larger than the log's queue")
            done += n
            if done < rows.shape[0]:
                self._log.drain_queue()

    def queue(self, log_time_ns: int, values: np.ndarray, mask: int = -1) -> None:
        """Queue the records whose bit is set in `mask` (default: all) at log_time_ns."""
        q = self._log.queue
        m = self.all if mask < 0 else mask
        if not queue_records(q.buf, q.meta, q.counts, log_time_ns, values, self._plan, m, self._index, self._runs,
                             self._scratch):
            self._log.drain_queue()
            if not queue_records(q.buf, q.meta, q.counts, log_time_ns, values, self._plan, m, self._index, self._runs,
                                 self._scratch):
                raise ValueError("records larger than the log's queue")


class McapLog:
    """One MCAP file, flushed by simulated log time.

    Args:
        path: file to create (parent directories are created; an existing file is replaced).
        flush_period_ns: close the open chunk and flush the file whenever log time has advanced
            by this much since the previous flush; bounds what a SIGKILL loses [ns of log time].
        chunk_size_bytes: also close the chunk once its uncompressed size reaches about this
            many bytes [bytes].
        profile: MCAP header profile string (empty: none).
    """

    def __init__(
        self,
        path: Path,
        *,
        flush_period_ns: int = 250_000_000,
        chunk_size_bytes: int = 256 * 1024,
        profile: str = "",
    ) -> None:
        if flush_period_ns <= 0:
            raise ValueError(f"flush_period_ns must be positive, got {flush_period_ns}")
        if chunk_size_bytes <= 0:
            raise ValueError(f"chunk_size_bytes must be positive, got {chunk_size_bytes}")
        self.path = Path(path)
        self._flush_period_ns = int(flush_period_ns)
        self._chunk_size_bytes = int(chunk_size_bytes)
        self._channels: dict[str, _Channel] = {}
        self._channel_ids: set[int] = set()
        self._schema_ids: dict[tuple[str, str, bytes], int] = {}
        self._encoder = json.JSONEncoder(
            separators=(",", ":"), check_circular=False, allow_nan=True, default=_json_fallback
        )
        self._compression, self._zstd = _compressor()
        self._summary = _Summary()
        # The open chunk: its records, time range and per-channel message index entries.
        self._chunk = bytearray()
        # The open chunk's message index: one row per message (channel id, log time, offset).
        self._index_rows = np.zeros((4096, 3), np.int64)
        self._index_count = 0
        self._index_out = np.zeros(1 << 16, np.uint8)  # the Message Index records, when it closes
        self._index_table = np.zeros((256, 3), np.int64)  # per channel: id, record offset, count
        self._next_flush_log_time_ns: int | None = None
        self._deferred_exit_code: int | None = None
        self._closed = False
        self.queue = RecordQueue()  # filled by RecordSet.queue, drained before every other write
        self._live: LiveTap | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        try:
            self._file.write(MCAP_MAGIC + _record(_OP_HEADER, _prefixed(profile) + _prefixed(LIBRARY)))
            self._offset = self._file.tell()
            self._add_metadata("log_format", {"version": str(LOG_FORMAT_VERSION)})
        except BaseException:
            self._file.close()
            raise

    # ----------------------------------------------------------------------------- channels

    def channel(self, topic: str, schema_name: str, schema: Mapping[str, Any], live: Retain = JSON_RETAIN) -> int:
        """Register ``topic`` as a JSON channel with a JSON schema; returns its channel id.

        Registering the same topic again with the same schema returns the same id; a different
        schema for an existing topic is a programming error (ValueError). Channels that share a
        schema (same name and content) share one Schema record. `live`: what the live view keeps
        of the channel for late viewers (sitl_common.live).
        """
        return self._channel(topic, schema_name, _JSON_SCHEMA_ENCODING, _encode_schema(schema), _JSON_MESSAGE_ENCODING,
                             live)

    def record_channel(self, topic: str, record: Record, live: Retain = Retain()) -> int:
        """Register ``topic`` as a channel of ROS 1 `record`s; returns its channel id."""
        return self._channel(topic, record.schema_name, ROS1_SCHEMA_ENCODING, record.schema, ROS1_MESSAGE_ENCODING,
                             live)

    def binary_channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                       message_encoding: str, live: Retain = Retain()) -> int:
        """Register ``topic`` with a schema of any encoding (e.g. a Foxglove protobuf type);
        messages are written encoded (`write_bytes`, `queue_bytes`)."""
        return self._channel(topic, schema_name, schema_encoding, schema_data, message_encoding, live)

    def attach_live(self, tap: LiveTap) -> None:
        """Stream the channels to the live view (sitl_common.live): every channel registered,
        before or after, is advertised; messages flow as `LiveTap` says."""
        self._live = tap
        for c in self._channels.values():
            tap.advertise(c.channel_id, c.topic, c.schema_name, c.schema_encoding, c.schema_data, c.message_encoding,
                          c.live_retain)

    def record_set(self, entries: Sequence[tuple[int, Record, np.ndarray | None]]) -> RecordSet:
        """Record channels logged together from one source vector (see `RecordSet`)."""
        return RecordSet(self, entries)

    def _channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                 message_encoding: str, live: Retain) -> int:
        existing = self._channels.get(topic)
        if existing is not None:
            if existing.schema_name != schema_name or existing.schema_data != schema_data \
                    or existing.message_encoding != message_encoding:
                raise ValueError(f"topic {topic!r} is already registered with another schema")
            return existing.channel_id
        channel_id = self._register(topic, schema_name, schema_encoding, schema_data, message_encoding, live)
        if self._live is not None:
            self._live.advertise(channel_id, topic, schema_name, schema_encoding, schema_data, message_encoding, live)
        self._raise_deferred_exit()
        return channel_id

    # ----------------------------------------------------------------------------- messages

    def write(self, channel_id: int, log_time_ns: int, message: Mapping[str, Any]) -> None:
        """Encode ``message`` as compact JSON (non-finite floats → null) and log it on a JSON
        channel. ``log_time_ns`` is simulated time [ns], 0 ≤ t < 2**64."""
        if self.queue.counts[0]:
            self._drain_queue()
        data = self._encode(message).encode()
        self._append(channel_id, log_time_ns, data)
        if self._live is not None:
            self._live.message(channel_id, log_time_ns, data)
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def _encode(self, message: Mapping[str, Any]) -> str:
        text = self._encoder.encode(message)
        # The C encoder cannot write null for NaN; re-encode a cleaned copy in the rare case a
        # non-finite token appeared. A string merely containing "NaN" only costs a re-encode.
        if "NaN" in text or "Infinity" in text:
            text = self._encoder.encode(_replace_non_finite(message))
        return text

    def write_bytes(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Log an encoded message (a record's payload, or JSON text the caller vouches for)."""
        if self.queue.counts[0]:
            self._drain_queue()
        self._append(channel_id, log_time_ns, data)
        if self._live is not None:
            self._live.message(channel_id, log_time_ns, data)
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def queue_bytes(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Queue an encoded message behind the queued records (as `RecordSet.queue` does), so
        writing it costs no drain of the queue. For state channels: the live view sends only
        the newest queued message of a channel."""
        if channel_id not in self._channel_ids:
            raise ValueError(f"unknown channel id {channel_id} in log {self.path}")
        q = self.queue
        size = _MESSAGE_HEADER_BYTES + len(data)
        if size > q.buf.size:
            raise ValueError("message larger than the log's queue")
        n, pos = int(q.counts[0]), int(q.counts[1])
        if n + 1 > q.meta.shape[0] or pos + size > q.buf.size:
            self.drain_queue()
            n, pos = 0, 0
        q.buf[pos:pos + _MESSAGE_HEADER_BYTES] = np.frombuffer(_MESSAGE_HEADER.pack(
            _OP_MESSAGE, _MESSAGE_FIXED_BYTES + len(data), channel_id, 0, log_time_ns, log_time_ns), np.uint8)
        q.buf[pos + _MESSAGE_HEADER_BYTES:pos + size] = np.frombuffer(data, np.uint8)
        q.meta[n] = (channel_id, log_time_ns, pos + size)
        q.counts[0], q.counts[1] = n + 1, pos + size

    def write_many(self, log_time_ns: int, messages: Sequence[tuple[int, bytes]]) -> None:
        """Several encoded messages (channel id, payload) at one log time, in order."""
        if self.queue.counts[0]:
            self._drain_queue()
        for channel_id, data in messages:
            self._append(channel_id, log_time_ns, data)
            if self._live is not None:
                self._live.message(channel_id, log_time_ns, data)
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a Metadata record (e.g. run configuration, seed); values must be strings."""
        self._add_metadata(name, {str(key): str(value) for key, value in data.items()})
        self._raise_deferred_exit()

    def drain_queue_if_due(self, log_time_ns: int) -> None:
        """Drain the queue if the flush deadline has come (log time `log_time_ns`: the chunk is
        then closed and flushed, so a SIGKILL still loses at most `flush_period_ns` of log time)
        or the queue is half full. For the owner's idle moment (the plant calls it right after
        sending its sensors, the FC after its answer)."""
        q = self.queue
        if self._live is not None:
            self._live.poll(q)
        n, size = q.counts.tolist()
        if n == 0:
            return
        deadline = self._next_flush_log_time_ns
        if deadline is None or log_time_ns >= deadline or size > q.buf.size // 2 or n > q.meta.shape[0] // 2:
            self.drain_queue()

    def poll_live(self) -> None:
        """The live view's turn (its own rate decides whether anything is sent), for a writer
        without an idle moment of its own (the ground)."""
        if self._live is not None:
            self._live.poll(self.queue)

    def drain_queue(self) -> None:
        """Move the queued records into the chunk now (every write does it first anyway)."""
        self._drain_queue()
        self._raise_deferred_exit()

    def flush(self) -> None:
        """Close the open chunk now and flush the file (done automatically by log time)."""
        self._drain_queue()
        self._flush_now()
        self._raise_deferred_exit()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file (and the live
        view's sink, if attached).

        Idempotent. Safe to call from ``finally:`` after an error in the main loop.
        """
        try:
            self._finish()
        finally:
            if self._live is not None:
                live, self._live = self._live, None
                live.close()
        self._raise_deferred_exit()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ critical sections
    # These methods change the file or the open chunk. A signal handled by close_on_signals()
    # while one of them is on the stack is deferred (see _exit_on_signal) and raised by the
    # public method after the critical method has returned.

    def _append(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        # Validate before touching the chunk: a half-written record must never stay behind.
        if self._closed:
            raise ValueError(f"write to closed log {self.path}")
        if channel_id not in self._channel_ids:
            raise ValueError(f"unknown channel id {channel_id} in log {self.path}")
        if type(log_time_ns) is not int:
            log_time_ns = operator.index(log_time_ns)
        if not 0 <= log_time_ns < _UINT64_LIMIT:
            raise ValueError(f"log_time_ns must be in [0, 2**64), got {log_time_ns}")
        chunk = self._chunk
        deadline = self._next_flush_log_time_ns
        if deadline is None:
            deadline = self._next_flush_log_time_ns = log_time_ns + self._flush_period_ns
        k = self._index_count
        if k == self._index_rows.shape[0]:
            self._grow_index(1)
        self._index_rows[k] = (channel_id, log_time_ns, len(chunk))
        self._index_count = k + 1
        chunk += _MESSAGE_HEADER.pack(_OP_MESSAGE, _MESSAGE_FIXED_BYTES + len(data), channel_id, 0,
                                      log_time_ns, log_time_ns)
        chunk += data
        if log_time_ns >= deadline or len(chunk) >= self._chunk_size_bytes:
            self._close_chunk()
            self._next_flush_log_time_ns = log_time_ns + self._flush_period_ns

    def _grow_index(self, extra: int) -> None:
        rows = self._index_rows
        grown = np.zeros((max(2 * rows.shape[0], self._index_count + extra), 3), np.int64)
        grown[:self._index_count] = rows[:self._index_count]
        self._index_rows = grown

    def _drain_queue(self) -> None:
        """The queued records into the chunk, closing it where `_append` would have (a record
        at or past the flush deadline, or the chunk reaching its size), in queue order. (The
        records' channels were checked when their RecordSet was made.)"""
        q = self.queue
        n = int(q.counts[0])
        if n == 0:
            return
        if self._closed:
            raise ValueError(f"write to closed log {self.path}")
        if self._live is not None:
            self._live.poll(q, draining=True)
        meta = q.meta[:n]
        channels, times, ends = meta[:, 0], meta[:, 1], meta[:, 2]
        starts = np.empty(n, np.int64)
        starts[0] = 0
        starts[1:] = ends[:-1]
        i = 0
        while i < n:
            deadline = self._next_flush_log_time_ns
            if deadline is None:
                deadline = self._next_flush_log_time_ns = int(times[i]) + self._flush_period_ns
            chunk = self._chunk
            base = len(chunk) - int(starts[i])
            j = _first_close(times, ends, i, deadline, base, self._chunk_size_bytes)
            last = n - 1 if j < 0 else j
            m = last - i + 1
            k = self._index_count
            if k + m > self._index_rows.shape[0]:
                self._grow_index(m)
            rows = self._index_rows[k:k + m]
            rows[:, 0] = channels[i:last + 1]
            rows[:, 1] = times[i:last + 1]
            rows[:, 2] = starts[i:last + 1] + base
            self._index_count = k + m
            chunk += q.buf[starts[i]:ends[last]].data
            if j >= 0:
                self._close_chunk()
                self._next_flush_log_time_ns = int(times[j]) + self._flush_period_ns
            i = last + 1
        q.counts[:] = 0
        if self._live is not None:
            self._live.queue_drained()

    def _close_chunk(self) -> None:
        """Compress and write the open chunk and its message indexes; flush the file."""
        chunk = self._chunk
        if not chunk:
            return
        data = bytes(chunk)
        n_rows = self._index_count
        out = self._index_out
        if out.size < n_rows * 31:  # (16 bytes an entry, 15 a record header: at most one per row)
            out = self._index_out = np.zeros(2 * n_rows * 31, np.uint8)
        table = self._index_table
        if table.shape[0] < n_rows:
            table = self._index_table = np.zeros((2 * n_rows, 3), np.int64)
        n_channels, n_bytes, start_ns, end_ns = message_index_records(self._index_rows, n_rows, out, table)
        compressed = self._zstd.compress(data) if self._zstd is not None else data
        body = struct.pack("<QQQI", start_ns, end_ns, len(data), zlib.crc32(data))
        body += _prefixed(self._compression) + struct.pack("<Q", len(compressed)) + compressed
        chunk_record = _record(_OP_CHUNK, body)
        index_offsets = {}
        position = self._offset + len(chunk_record)
        s = self._summary
        for channel_id, offset, n in table[:n_channels].tolist():
            index_offsets[channel_id] = position + offset
            s.channel_counts[channel_id] = s.channel_counts.get(channel_id, 0) + n
            s.message_count += n
        indexes = [out[:n_bytes].tobytes()]
        position += n_bytes
        if s.chunk_indexes:
            s.message_start_ns = min(s.message_start_ns, start_ns)
            s.message_end_ns = max(s.message_end_ns, end_ns)
        else:
            s.message_start_ns, s.message_end_ns = start_ns, end_ns
        s.chunk_indexes.append(_ChunkIndexEntry(
            start_ns, end_ns, self._offset, len(chunk_record), index_offsets,
            position - self._offset - len(chunk_record), len(compressed), len(data),
        ))
        self._write(chunk_record + b"".join(indexes))
        self._chunk = bytearray()
        self._index_count = 0
        self._file.flush()

    def _write(self, data: bytes) -> None:
        self._file.write(data)
        self._offset += len(data)

    def _register(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                  message_encoding: str, live: Retain) -> int:
        if self._closed:
            raise ValueError(f"channel registration on closed log {self.path}")
        s = self._summary
        key = (schema_name, schema_encoding, schema_data)
        schema_id = self._schema_ids.get(key)
        records = b""
        if schema_id is None:
            schema_id = len(self._schema_ids) + 1
            self._schema_ids[key] = schema_id
            schema = _record(_OP_SCHEMA, struct.pack("<H", schema_id) + _prefixed(schema_name)
                             + _prefixed(schema_encoding) + _prefixed(schema_data))
            s.schemas.append(schema)
            records += schema
        channel_id = len(self._channels)
        channel = _record(_OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _prefixed(topic)
                          + _prefixed(message_encoding) + _string_map({}))
        s.channels.append(channel)
        records += channel
        # Schema and Channel records go into the data section before any message of the channel
        # (the open chunk is written after them), so a reader of a cut file knows every channel.
        self._write(records)
        self._channels[topic] = _Channel(channel_id, topic, schema_id, schema_name, schema_encoding, schema_data,
                                         message_encoding, live)
        self._channel_ids.add(channel_id)
        return channel_id

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        if self._closed:
            raise ValueError(f"metadata on closed log {self.path}")
        record = _record(_OP_METADATA, _prefixed(name) + _string_map(data))
        self._summary.metadata_indexes.append((self._offset, len(record), name))
        self._write(record)
        self._file.flush()

    def _flush_now(self) -> None:
        if self._closed:
            return
        self._close_chunk()
        self._next_flush_log_time_ns = None

    def _finish(self) -> None:
        if self._closed:
            return
        try:
            self._drain_queue()
        finally:
            self._closed = True
            try:
                self._close_chunk()
                self._write(_record(_OP_DATA_END, struct.pack("<I", 0)))
                self._write_summary()
            finally:
                self._file.close()

    def _write_summary(self) -> None:
        s = self._summary
        summary_start = self._offset
        groups: list[tuple[int, bytes]] = [(_OP_SCHEMA, b"".join(s.schemas)), (_OP_CHANNEL, b"".join(s.channels))]
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(s.channel_counts.items()))
        statistics = struct.pack("<QHIIIIQQ", s.message_count, len(s.schemas), len(s.channels), 0,
                                 len(s.metadata_indexes), len(s.chunk_indexes), s.message_start_ns, s.message_end_ns)
        groups.append((_OP_STATISTICS, _record(_OP_STATISTICS, statistics + struct.pack("<I", len(counts)) + counts)))
        chunk_indexes = []
        for c in s.chunk_indexes:
            offsets = b"".join(struct.pack("<HQ", cid, off) for cid, off in c.index_offsets.items())
            chunk_indexes.append(_record(_OP_CHUNK_INDEX, struct.pack("<QQQQ", c.start_ns, c.end_ns, c.offset, c.length)
                                         + struct.pack("<I", len(offsets)) + offsets + struct.pack("<Q", c.index_length)
                                         + _prefixed(self._compression)
                                         + struct.pack("<QQ", c.compressed_size, c.uncompressed_size)))
        groups.append((_OP_CHUNK_INDEX, b"".join(chunk_indexes)))
        groups.append((_OP_METADATA_INDEX, b"".join(
            _record(_OP_METADATA_INDEX, struct.pack("<QQ", off, length) + _prefixed(name))
            for off, length, name in s.metadata_indexes)))
        summary = b""
        offsets = b""
        for opcode, data in groups:
            if data:
                offsets += _record(_OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary), len(data)))
                summary += data
        summary_offset_start = summary_start + len(summary)
        footer_head = _RECORD_HEADER.pack(_OP_FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)
        crc = zlib.crc32(summary + offsets + footer_head)
        self._write(summary + offsets + footer_head + struct.pack("<I", crc) + MCAP_MAGIC)

    def _defer_exit(self, exit_code: int) -> None:
        if self._deferred_exit_code is None:
            self._deferred_exit_code = exit_code

    def _raise_deferred_exit(self) -> None:
        exit_code = self._deferred_exit_code
        if exit_code is not None:
            self._deferred_exit_code = None
            raise SystemExit(exit_code)


# Code objects of the methods during which a SystemExit must not be raised. An immutable
# constant: the signal handler recognises the methods on the interrupted stack by these.
_CRITICAL_CODE_OBJECTS = frozenset(
    method.__code__
    for method in (
        McapLog._append,
        McapLog._drain_queue,
        McapLog._close_chunk,
        McapLog._write,
        McapLog._register,
        McapLog._add_metadata,
        McapLog._flush_now,
        McapLog._finish,
        McapLog._write_summary,
    )
)


def _log_in_critical_section(frame: FrameType | None) -> McapLog | None:
    """The McapLog whose critical method is on the interrupted stack, if any."""
    while frame is not None:
        if frame.f_code in _CRITICAL_CODE_OBJECTS:
            owner = frame.f_locals.get("self")
            if isinstance(owner, McapLog):
                return owner
        frame = frame.f_back
    return None


def _exit_on_signal(signum: int, frame: FrameType | None) -> None:
    exit_code = 128 + signum
    log = _log_in_critical_section(frame)
    if log is not None:
        log._defer_exit(exit_code)
        return
    raise SystemExit(exit_code)


def close_on_signals(
    signals: Iterable[signal.Signals] = (signal.SIGINT, signal.SIGTERM),
) -> dict[signal.Signals, Any]:
    """Make SIGINT and SIGTERM raise ``SystemExit(128 + signum)`` in the main thread.

    The process then exits with the shell's conventional status (130 for SIGINT, 143 for
    SIGTERM) after running its ``finally:`` blocks, which must close the logs:

        close_on_signals()
        log = McapLog(path)
        try:
            main_loop(log)
        finally:
            log.close()

    Must be called from the main thread. Returns the previous handlers, keyed by signal, so a
    caller (a test) can restore them.
    """
    previous: dict[signal.Signals, Any] = {}
    for signum in signals:
        previous[signal.Signals(signum)] = signal.signal(signum, _exit_on_signal)
    return previous


# ----------------------------------------------------------------------------------- reading


@jit
def _gather_spans(blob, starts, size, slots, out):
    """out[slot·size : (slot+1)·size] ← blob[start : start+size] for each (start, slot)."""
    for k in range(starts.size):
        a, o = starts[k], slots[k] * size
        for b in range(size):
            out[o + b] = blob[a + b]


@jit
def _scan_records(buf, kinds, starts, lengths):
    """The records laid end to end in `buf` (a chunk's records, or a file's data section):
    opcode, start of the body and its length, per record; stops at the first incomplete one.
    Returns how many were found (at most kinds.size)."""
    n = 0
    pos = 0
    size = buf.size
    while pos + 9 <= size and n < kinds.size:
        length = buf[pos + 1:pos + 9].view(np.uint64)[0]
        if length > size - pos - 9:
            break
        kinds[n] = buf[pos]
        starts[n] = pos + 9
        lengths[n] = length
        n += 1
        pos += 9 + int(length)
    return n


@jit
def _message_fields(buf, starts, lengths, channel, log_time):
    """Channel id and log time of Message records (bodies at `starts`); the data follows at
    body + 22."""
    for i in range(starts.size):
        s = starts[i]
        channel[i] = buf[s] | (buf[s + 1] << 8)
        log_time[i] = buf[s + 6:s + 14].view(np.uint64)[0]


@dataclass
class Table:
    """One topic as columns: ``t_ns`` (int64, log times in file order) and one float64 array per
    field, keyed by dotted path (``"outer.s"``; arrays are (n,) or (n, count)). NaN where a
    message did not carry the field (JSON)."""

    topic: str
    t_ns: np.ndarray
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.t_ns.size)

    def __getitem__(self, path: str) -> np.ndarray:
        try:
            return self.columns[path]
        except KeyError:
            raise KeyError(f"{self.topic} has no field {path!r} (it has {', '.join(sorted(self.columns))})") from None

    def get(self, path: str, width: int = 1) -> np.ndarray:
        """The column, or NaN of shape (n,) / (n, width) if no message carried it."""
        if path in self.columns:
            return self.columns[path]
        return np.full((len(self),) if width == 1 else (len(self), width), math.nan)


@dataclass
class _ChannelInfo:
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


class LogFile:
    """Everything in one MCAP file of this project, read once: channels, metadata, and each
    topic's messages as payload spans. Works on finished and on cut (writer killed) files, of
    every log format version (`format_version`).

    `table(topic)` decodes a topic into columns (ROS 1 records with one numpy call, JSON message
    by message); `messages()` yields (topic, log time, dict) in file order.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.channels: dict[int, _ChannelInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self._blobs: list[np.ndarray] = []  # decompressed chunks (and the raw file for top-level messages)
        # Per message, in file order: blob number, channel id, log time, data start, data length.
        self._messages: list[np.ndarray] = []
        data = self.path.read_bytes()
        if not data.startswith(MCAP_MAGIC):
            if not MCAP_MAGIC.startswith(data):  # a file cut inside the magic holds nothing yet
                raise ValueError(f"{self.path}: not an MCAP file")
            data = MCAP_MAGIC
        self._parse(np.frombuffer(data, np.uint8), len(MCAP_MAGIC), top_level=True)
        self._index = np.concatenate(self._messages) if self._messages else np.zeros((0, 5), np.int64)
        self._ros1: dict[int, list[_Ros1Layout]] = {}  # per channel: one layout per message shape
        self._protobuf: dict[int, type] = {}  # per channel: its protobuf message class

    @property
    def format_version(self) -> int:
        return int(self.metadata.get("log_format", {}).get("version", "1"))

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})

    def _parse(self, buf: np.ndarray, start: int, top_level: bool) -> None:
        body = buf[start:]
        capacity = max(16, body.size // 20)
        kinds = np.empty(capacity, np.int64)
        starts = np.empty(capacity, np.int64)
        lengths = np.empty(capacity, np.int64)
        n = _scan_records(body, kinds, starts, lengths)
        while n == capacity:  # more records than room: rescan with more
            capacity *= 4
            kinds, starts, lengths = (np.empty(capacity, np.int64) for _ in range(3))
            n = _scan_records(body, kinds, starts, lengths)
        kinds, starts, lengths = kinds[:n], starts[:n], lengths[:n]
        blob = len(self._blobs)
        self._blobs.append(body)
        for i in np.flatnonzero(kinds != _OP_MESSAGE).tolist():
            kind = int(kinds[i])
            record = body[int(starts[i]):int(starts[i]) + int(lengths[i])].tobytes()
            if kind == _OP_SCHEMA or kind == _OP_CHANNEL:
                self._schema_or_channel(kind, record)
            elif kind == _OP_METADATA:
                name, pos = _read_string(record, 0)
                self.metadata[name] = _read_map(record, pos)[0]
            elif kind == _OP_CHUNK and top_level:
                self._chunk(record, int(starts[i]) + start)
            elif kind == _OP_DATA_END and top_level:
                break
        messages = np.flatnonzero(kinds == _OP_MESSAGE)
        if messages.size:
            if top_level:
                # (Messages outside chunks, from other writers: keep only those before DataEnd.)
                ends = np.flatnonzero(kinds == _OP_DATA_END)
                if ends.size:
                    messages = messages[messages < ends[0]]
            channel = np.empty(messages.size, np.int64)
            log_time = np.empty(messages.size, np.uint64)
            _message_fields(body, starts[messages], lengths[messages], channel, log_time)
            table = np.empty((messages.size, 5), np.int64)
            table[:, 0] = blob
            table[:, 1] = channel
            table[:, 2] = log_time.astype(np.int64)
            table[:, 3] = starts[messages] + _MESSAGE_FIXED_BYTES
            table[:, 4] = lengths[messages] - _MESSAGE_FIXED_BYTES
            self._messages.append(table)

    def _schema_or_channel(self, kind: int, record: bytes) -> None:
        if kind == _OP_SCHEMA:
            (schema_id,) = struct.unpack_from("<H", record, 0)
            name, pos = _read_string(record, 2)
            encoding, pos = _read_string(record, pos)
            (size,) = struct.unpack_from("<I", record, pos)
            self._schemas = getattr(self, "_schemas", {})
            self._schemas[schema_id] = (name, encoding, record[pos + 4:pos + 4 + size])
            return
        channel_id, schema_id = struct.unpack_from("<HH", record, 0)
        topic, pos = _read_string(record, 4)
        encoding, pos = _read_string(record, pos)
        name, schema_encoding, schema_data = getattr(self, "_schemas", {}).get(schema_id, ("", "", b""))
        self.channels[channel_id] = _ChannelInfo(topic, encoding, name, schema_encoding, schema_data)

    def _chunk(self, record: bytes, file_offset: int) -> None:
        (uncompressed_size,) = struct.unpack_from("<Q", record, 16)
        compression, pos = _read_string(record, 28)
        (size,) = struct.unpack_from("<Q", record, pos)
        payload = record[pos + 8:pos + 8 + size]
        if compression == "zstd":
            import zstandard

            payload = zstandard.ZstdDecompressor().decompress(payload, max_output_size=uncompressed_size)
        elif compression == "lz4":
            import lz4.frame

            payload = lz4.frame.decompress(payload)
        elif compression:
            raise ValueError(f"{self.path}: chunk compression {compression!r} not supported")
        self._parse(np.frombuffer(payload, np.uint8), 0, top_level=False)

    # ------------------------------------------------------------------ topics
    def _rows(self, topic: str) -> tuple[list[int], np.ndarray]:
        ids = [cid for cid, c in self.channels.items() if c.topic == topic]
        if not ids:
            raise KeyError(f"{self.path.name} has no topic {topic!r} (it has {', '.join(self.topics())})")
        rows = self._index[np.isin(self._index[:, 1], ids)]
        return ids, rows

    def _payloads(self, rows: np.ndarray) -> Iterator[bytes]:
        for blob, _, _, start, length in rows.tolist():
            yield self._blobs[blob][start:start + length].tobytes()

    def count(self, topic: str) -> int:
        return int(self._rows(topic)[1].shape[0])

    def table(self, topic: str) -> Table:
        """The topic's messages as columns (see `Table`)."""
        ids, rows = self._rows(topic)
        info = self.channels[ids[0]]
        t_ns = rows[:, 2].copy()
        if info.message_encoding != ROS1_MESSAGE_ENCODING:
            return Table(topic, t_ns, _json_columns([self._decode(cid, p) for cid, p in zip(rows[:, 1].tolist(),
                                                                                            self._payloads(rows))]))
        # One numpy decode per message shape (strings and variable arrays make shapes differ;
        # a fixed-layout record has one), merged back into file order.
        groups: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        for size in np.unique(rows[:, 4]).tolist():
            picked = np.flatnonzero(rows[:, 4] == size)
            group = rows[picked]
            payloads = self._gather(group, size)
            layout = self._layout(group[0, 1], next(self._payloads(group[:1])))
            if layout.matches_all(payloads.reshape(-1, size)):
                groups.append((picked, layout.columns(layout.decode(payloads))))
            else:  # shapes differ within one size: message by message
                decoded = [self._layout(cid, p).to_dict(p) for cid, p in zip(group[:, 1].tolist(), self._payloads(group))]
                groups.append((picked, _json_columns(decoded)))
        if len(groups) == 1:
            return Table(topic, t_ns, groups[0][1])
        columns: dict[str, np.ndarray] = {}
        for picked, cols in groups:
            for name, col in cols.items():
                if name not in columns:
                    columns[name] = np.full((rows.shape[0],) + col.shape[1:], math.nan)
                if columns[name].shape[1:] == col.shape[1:]:
                    columns[name][picked] = col
        return Table(topic, t_ns, columns)

    def _gather(self, rows: np.ndarray, size: int) -> np.ndarray:
        """The payloads of `rows` (all of `size` bytes) laid end to end, without a Python loop
        per message."""
        out = np.empty(rows.shape[0] * size, np.uint8)
        for blob in np.unique(rows[:, 0]).tolist():
            picked = np.flatnonzero(rows[:, 0] == blob)
            _gather_spans(self._blobs[blob], rows[picked, 3], size, picked, out)
        return out

    def _layout(self, channel_id: int, payload: bytes) -> _Ros1Layout:
        """The layout of this message's shape on its channel (built from it the first time)."""
        layouts = self._ros1.setdefault(channel_id, [])
        for layout in layouts:
            if layout.matches(payload):
                return layout
        info = self.channels[channel_id]
        layout = _Ros1Layout(info.schema_name, info.schema_data.decode(), payload)
        layouts.append(layout)
        return layout

    def log_times(self, topic: str) -> np.ndarray:
        """Log times [ns] of the topic's messages in file order (nothing is decoded)."""
        ids = [cid for cid, c in self.channels.items() if c.topic == topic]
        return self._index[np.isin(self._index[:, 1], ids), 2].copy()

    def topic_messages(self, topic: str) -> list[tuple[int, dict[str, Any]]]:
        """(log time ns, message as a dict) of one topic in file order; a topic the file does not
        have gives an empty list (its absence is the caller's to judge)."""
        if topic not in self.topics():
            return []
        _, rows = self._rows(topic)
        return [(t_ns, self._decode(cid, payload)) for (cid, t_ns), payload in zip(rows[:, 1:3].tolist(),
                                                                                   self._payloads(rows))]

    def _decode(self, channel_id: int, payload: bytes) -> dict[str, Any]:
        """One message as a dict, ROS 1, protobuf (`protobuf_to_dict`) or JSON by its channel."""
        info = self.channels[channel_id]
        if info.message_encoding == ROS1_MESSAGE_ENCODING:
            return self._layout(channel_id, payload).to_dict(payload)
        if info.message_encoding == PROTOBUF_ENCODING:
            decoder = self._protobuf.get(channel_id)
            if decoder is None:
                decoder = self._protobuf[channel_id] = protobuf_class(info.schema_name, info.schema_data)
            return protobuf_to_dict(decoder.FromString(payload))
        return json.loads(payload)

    def messages(self) -> Iterator[tuple[str, int, dict[str, Any]]]:
        """(topic, log time ns, message as a dict) in file order. ROS 1 payloads become nested
        dicts; NaN floats come back as None in both encodings."""
        for blob, cid, t_ns, start, length in self._index.tolist():
            yield self.channels[cid].topic, t_ns, self._decode(cid, self._blobs[blob][start:start + length].tobytes())


PROTOBUF_ENCODING = "protobuf"


def protobuf_class(schema_name: str, file_descriptor_set: bytes) -> type:
    """The protobuf message class of a channel's schema (a serialized FileDescriptorSet, as MCAP
    and Foxglove carry it)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def protobuf_to_dict(message: Any) -> dict[str, Any]:
    """A protobuf message as plain data: protobuf's JSON mapping with the fields' own names
    (fields at their default value left out, as protobuf does; times as RFC 3339 strings)."""
    from google.protobuf.json_format import MessageToDict

    return MessageToDict(message, preserving_proto_field_name=True)


def _read_string(data: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", data, pos)
    return data[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def _read_map(data: bytes, pos: int) -> tuple[dict[str, str], int]:
    (size,) = struct.unpack_from("<I", data, pos)
    end = pos + 4 + size
    pos += 4
    out = {}
    while pos < end:
        key, pos = _read_string(data, pos)
        value, pos = _read_string(data, pos)
        out[key] = value
    return out, end


def _json_columns(messages: list[dict]) -> dict[str, np.ndarray]:
    """Flatten JSON messages into columns: nested keys joined with '.', numeric lists as (n, k)
    arrays, None (logged NaN) and missing keys as NaN, bools as 0/1. Strings are skipped."""
    flat: list[dict[str, Any]] = []
    for m in messages:
        row: dict[str, Any] = {}
        _flatten(m, "", row)
        flat.append(row)
    widths: dict[str, int] = {}
    for row in flat:
        for key, value in row.items():
            widths[key] = max(widths.get(key, 0), len(value) if isinstance(value, list) else 1)
    columns = {}
    n = len(flat)
    for key, width in widths.items():
        out = np.full((n, width) if _is_list(flat, key) else (n,), math.nan)
        for i, row in enumerate(flat):
            value = row.get(key)
            if value is None:
                continue
            if isinstance(value, list):
                out[i, :len(value)] = [math.nan if v is None else float(v) for v in value]
            else:
                out[i] = float(value)
        columns[key] = out
    return columns


def _is_list(rows: list[dict[str, Any]], key: str) -> bool:
    return any(isinstance(r.get(key), list) for r in rows)


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(item, f"{prefix}.{key}" if prefix else key, out)
    elif isinstance(value, list):
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, str)) for v in value):
            out[prefix] = [None if v is None else float(v) for v in value]
    elif isinstance(value, bool):
        out[prefix] = float(value)
    elif isinstance(value, (int, float)):
        out[prefix] = float(value)
    elif value is None:
        out[prefix] = None


class _Ros1Layout:
    """A numpy layout of one message *shape* of a ROS 1 message definition: fixed arrays and
    nested types, with the strings and variable arrays of a sample message (their lengths are
    the shape; `matches` tells whether another message has the same). Built from the schema in
    the file, so every version's records read without this version's declarations."""

    _PRIMITIVES = {"float64": "<f8", "float32": "<f4", "bool": "u1", "uint8": "u1", "byte": "u1", "char": "u1",
                   "int8": "i1", "uint16": "<u2", "int16": "<i2", "uint32": "<u4", "int32": "<i4",
                   "uint64": "<u8", "int64": "<i8"}

    def __init__(self, name: str, text: str, sample: bytes) -> None:
        self.types = _parse_ros1_definitions(name, text)
        self.name = name
        self._fields: list[tuple[str, str, int, int, str | None]] = []  # path, dtype, count, offset, text
        self._bools: set[str] = set()
        self._lengths: list[tuple[int, int]] = []  # (offset, value) of every string length / array count
        end = self._walk(name, "", sample, 0)
        self.size = end
        numeric = [f for f in self._fields if f[4] is None]
        self.dtype = np.dtype({
            "names": [f[0] for f in numeric],
            "formats": [(f[1], (f[2],)) if f[2] > 1 else f[1] for f in numeric],
            "offsets": [f[3] for f in numeric],
            "itemsize": end,
        })

    def _walk(self, type_name: str, prefix: str, sample: bytes, pos: int) -> int:
        for ftype, count, fname in self.types[type_name]:
            path = prefix + fname
            if count is None:  # variable-length array: uint32 count, from the sample
                (count,) = struct.unpack_from("<I", sample, pos)
                self._lengths.append((pos, count))
                pos += 4
            if ftype in self._PRIMITIVES:
                dt = np.dtype(self._PRIMITIVES[ftype])
                if ftype == "bool":
                    self._bools.add(path)
                self._fields.append((path, dt.str, count, pos, None))
                pos += dt.itemsize * count
            elif ftype == "string":
                (n,) = struct.unpack_from("<I", sample, pos)
                self._lengths.append((pos, n))
                self._fields.append((path, "", 1, pos, sample[pos + 4:pos + 4 + n].decode()))
                pos += 4 + n
            elif ftype in ("time", "duration"):
                self._fields.append((path + ".sec", "<u4" if ftype == "time" else "<i4", 1, pos, None))
                self._fields.append((path + ".nsec", "<u4" if ftype == "time" else "<i4", 1, pos + 4, None))
                pos += 8
            else:
                for k in range(count):
                    pos = self._walk(ftype, path + (f"[{k}]" if count > 1 else "") + ".", sample, pos)
        return pos

    def matches(self, payload: bytes) -> bool:
        """True if `payload` has this layout's shape (size, string lengths, array counts)."""
        return len(payload) == self.size and all(
            struct.unpack_from("<I", payload, pos)[0] == n for pos, n in self._lengths)

    def matches_all(self, payloads: np.ndarray) -> bool:
        """`matches` for every row of an (n, size) byte array."""
        if payloads.shape[1] != self.size:
            return False
        for pos, n in self._lengths:
            if not np.all(payloads[:, pos:pos + 4].copy().view("<u4")[:, 0] == n):
                return False
        return True

    def decode(self, payloads: np.ndarray | bytes, count: int | None = None) -> np.ndarray:
        return np.frombuffer(payloads, dtype=self.dtype, count=-1 if count is None else count)

    def columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {name: rows[name].astype(np.float64) for name in rows.dtype.names}

    def to_dict(self, payload: bytes) -> dict:
        row = self.decode(payload, 1)[0]
        out: dict = {}
        for path, dt, count, offset, text in self._fields:
            *parents, name = path.split(".")
            node = out
            for p in parents:
                node = node.setdefault(p, {})
            if text is not None:
                node[name] = text
                continue
            value = row[path]
            kind = np.dtype(dt).kind
            conv = (lambda v: _finite_or_none(float(v))) if kind == "f" else (bool if path in self._bools else int)
            node[name] = [conv(v) for v in value] if count > 1 else conv(value)
        return out


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _parse_ros1_definitions(name: str, text: str) -> dict[str, list[tuple[str, int | None, str]]]:
    """{type name: [(field type, array count (1 scalar, None variable), field name), …]} of a
    concatenated ROS 1 message definition; constants and comments are skipped."""
    sections = text.split("\n" + "=" * 80 + "\n")
    types: dict[str, list[tuple[str, int | None, str]]] = {}
    package = name.split("/")[0]
    for i, section in enumerate(sections):
        lines = section.splitlines()
        type_name = name
        if i > 0:
            header = next((ln for ln in lines if ln.startswith("MSG: ")), None)
            if header is None:
                continue
            type_name = header[5:].strip()
            lines = lines[lines.index(header) + 1:]
        fields = []
        for line in lines:
            line = line.split("#", 1)[0].strip()
            if not line or "=" in line.split()[-1] or (len(line.split()) > 1 and "=" in line):
                continue
            ftype, fname = line.split()[:2]
            count: int | None = 1
            if "[" in ftype:
                ftype, size = ftype[:-1].split("[")
                count = int(size) if size else None
            if ftype not in _Ros1Layout._PRIMITIVES and ftype not in ("string", "time", "duration") and "/" not in ftype:
                ftype = f"{package}/{ftype}" if ftype != "Header" else "std_msgs/Header"
            fields.append((ftype, count, fname))
        types[type_name] = fields
    # A nested type referenced without its package resolves by its short name.
    short = {t.split("/")[-1]: t for t in types}
    for fields in types.values():
        for k, (ftype, count, fname) in enumerate(fields):
            if ftype not in types and "/" in ftype and ftype.split("/")[-1] in short:
                fields[k] = (short[ftype.split("/")[-1]], count, fname)
    return types


def read_messages(path: Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` in file order (see `LogFile.messages`).

    Works on finished files and on unfinished ones (writer killed): reading stops quietly at
    the first incomplete record.
    """
    yield from LogFile(path).messages()


def read_topic(path: Path, topic: str) -> list[tuple[int, dict[str, Any]]]:
    """All ``(log_time_ns, message)`` of one topic, in file order (see ``read_messages``)."""
    return [(t, m) for message_topic, t, m in read_messages(path) if message_topic == topic]


def is_finished(path: Path) -> bool:
    """True when the file ends with the MCAP magic, i.e. its writer was closed properly."""
    with open(path, "rb") as raw:
        size = raw.seek(0, 2)
        if size < 2 * len(MCAP_MAGIC):
            return False
        raw.seek(size - len(MCAP_MAGIC))
        return raw.read(len(MCAP_MAGIC)) == MCAP_MAGIC
