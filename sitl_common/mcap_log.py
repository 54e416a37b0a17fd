"""MCAP logging shared by the plant, the flight controller and the ground script.

Every process writes one MCAP file of JSON channels (``message_encoding="json"``, schemas of
encoding ``"jsonschema"``) that Foxglove opens directly. Log times are *simulated* time in
nanoseconds; ``publish_time`` is set equal to ``log_time``.

Determinism
    Two runs that log the same message sequence produce byte-identical files. Nothing in the
    file depends on the wall clock: chunk boundaries are decided only from log time and from
    byte counts, schemas are serialised with fixed separators, and the header carries only the
    mcap library version. (Identity holds for the same mcap / zstandard versions, since zstd
    output may change between library releases.)

Crash safety
    Messages collect in an in-memory chunk. The chunk is closed, compressed, written and the
    file object flushed to the OS whenever log time has advanced by ``flush_period_ns`` since the
    previous flush, or when the chunk holds about ``chunk_size_bytes``. So:

    * SIGKILL (or a hard crash) loses at most the last ``flush_period_ns`` of log time (strictly
      less), and never corrupts what is on disk: the file is a clean prefix of the full stream.
      ``read_messages`` reads such an unfinished file up to the cut.
    * SIGINT / SIGTERM: call ``close_on_signals()`` once at start-up; it turns both signals into
      ``SystemExit(128 + signum)`` in the main thread. Processes **must** wrap their main loop in
      ``try: ... finally: log.close()`` (or ``with McapLog(...)``) so the summary and footer get
      written. A signal that arrives while the writer is in the middle of a record (inside
      ``write``/``channel``/``close``) is deferred until that record is complete and then raised
      from the same call, so a signal never leaves a half-written record behind.
    * The OS page cache survives a killed process; the logger does not ``fsync`` (a power cut
      may lose more than ``flush_period_ns``).

NaN policy
    JSON has no NaN or Infinity. Non-finite floats (``nan``, ``inf``, ``-inf``, also inside numpy
    arrays and nested containers) are written as ``null``; readers get ``None`` back.

Speed
    A process logging at 500 Hz writes ~10 messages per step, so both halves of `write` matter:
    ``JsonTemplate`` + ``write_template`` produce the same JSON text as ``write`` with one
    %-format instead of building and encoding a dict, and ``_append`` adds the Message record to
    the open chunk directly (the bookkeeping of ``mcap.writer.Writer.add_message``, ~10× cheaper:
    no Message object, no per-field stream calls). The direct path is used only when the
    installed mcap has the Writer internals it expects (checked at start-up, else it falls back
    to ``add_message``); tests/test_mcap_direct.py checks both paths write byte-identical files.

A ``McapLog`` is used from one thread only (the process's main loop).
"""

from __future__ import annotations

import importlib.util
import io
import itertools
import json
import math
import operator
import signal
import struct
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, BinaryIO

from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

__all__ = [
    "MCAP_MAGIC",
    "Const",
    "JsonTemplate",
    "McapLog",
    "close_on_signals",
    "is_finished",
    "read_messages",
    "read_topic",
]

# The 8-byte magic that starts and ends every MCAP file; a finished file ends with it.
MCAP_MAGIC = b"\x89MCAP0\r\n"

# Bytes a Message record occupies beyond its payload: opcode (1), record length (8),
# channel id (2), sequence (4), log time (8), publish time (8). Used to track chunk size.
_MESSAGE_RECORD_OVERHEAD_BYTES = 31
# Rough size of the fixed fields of Schema / Channel records, for the same bookkeeping.
_SCHEMA_RECORD_OVERHEAD_BYTES = 1 + 8 + 2 + 4 + 4 + 4
_CHANNEL_RECORD_OVERHEAD_BYTES = 1 + 8 + 2 + 2 + 4 + 4 + 4

_UINT64_LIMIT = 1 << 64

# We decide chunk boundaries ourselves (so that each one is followed by a file flush); the
# Writer's own size trigger must therefore never fire.
_WRITER_CHUNK_SIZE_NEVER = 1 << 62

_JSON_SCHEMA_ENCODING = "jsonschema"
_JSON_MESSAGE_ENCODING = "json"

# Message record header as mcap.records.Message.write lays it out: opcode 0x05, record length,
# channel id, sequence (always 0 here), log time, publish time (= log time).
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED_BYTES = 2 + 4 + 8 + 8
_INDEX_HEADER = struct.Struct("<HI")  # MessageIndex: channel id, byte length of the entries


def _available_compression() -> CompressionType:
    """zstd when the ``zstandard`` module is importable (mcap depends on it), else none."""
    if importlib.util.find_spec("zstandard") is not None:
        return CompressionType.ZSTD
    return CompressionType.NONE


def _json_fallback(value: Any) -> Any:
    """``default=`` hook of the encoder: numpy arrays and scalars become lists / Python numbers."""
    to_list = getattr(value, "tolist", None)
    if to_list is not None:
        return to_list()
    raise TypeError(f"object of type {type(value).__name__} is not JSON serialisable")


def _replace_non_finite(value: Any) -> Any:
    """Copy of ``value`` with every non-finite float replaced by ``None``.

    Only used on the rare messages that contain NaN/inf, so speed does not matter here.
    """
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


class _PackedMessageIndex(MessageIndex):
    """MessageIndex whose record is written with one struct call instead of two `write8` calls
    per message (the same bytes as `MessageIndex.write`; at 500 Hz × 10 topics the per-entry
    calls cost several µs per step when a chunk closes)."""

    def write(self, stream: Any) -> None:
        records = self.records
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(_INDEX_HEADER.pack(self.channel_id, len(records) * 16))
        if records:
            stream.write(struct.pack(f"<{2 * len(records)}Q", *itertools.chain.from_iterable(records)))
        stream.finish_record()


def _writer_internals(writer: Writer) -> tuple[Any, Any] | None:
    """(statistics, chunk builder) of an mcap Writer when they look as `McapLog._append`'s
    direct path expects (mcap 1.x with chunking); None makes it use `Writer.add_message`."""
    stats = getattr(writer, "_Writer__statistics", None)
    chunk = getattr(writer, "_Writer__chunk_builder", None)
    if stats is None or chunk is None:
        return None
    if not all(hasattr(stats, name) for name in (
        "message_count", "message_start_time", "message_end_time", "channel_message_counts",
    )):
        return None
    if not all(hasattr(chunk, name) for name in (
        "num_messages", "message_start_time", "message_end_time", "message_indices", "record_writer",
    )):
        return None
    if not isinstance(getattr(chunk.record_writer, "_buffer", None), io.BytesIO):
        return None
    if not hasattr(stats.channel_message_counts, "default_factory"):
        return None
    return stats, chunk


# ------------------------------------------------------------------------------ JSON templates


@dataclass(frozen=True)
class Const:
    """A fixed field value in a `JsonTemplate` layout (written into the template once)."""

    value: Any


class JsonTemplate:
    """Compact JSON text of a fixed record layout, made with one %-format.

    ``format(values)`` returns exactly the text ``McapLog.write`` writes for
    ``to_dict(values)`` (compact separators, ``float.__repr__`` numbers, ``true``/``false``),
    without building the dict, or None when it cannot (a non-finite float, which JSON writes as
    null, or a number that is not a Python int/float); ``McapLog.write_template`` then falls back
    to ``write``.

    ``layout``: sequence of ``(key, spec)``; spec is
        ``"number"``  one int or float (not bool)
        n (int)       an array of n numbers
        ``"bool"``    one bool
        ``Const(v)``  a fixed value (any JSON-able value; NaN becomes null)
        a layout      a nested object
    ``values`` is a flat tuple: one entry per number, array element and bool, in layout order.
    ``order`` (optional) picks those entries from a longer tuple by index, e.g. a MAVLink
    message's wire-order values into its field order.

    Numbers must be Python ints or floats and bools Python bools (numpy scalars are detected and
    sent to the general path; a bool in a number slot is not detected and would be written as
    ``True``). The non-finite test is one C-level ``sum`` of the values: any NaN or infinity
    makes it non-finite (finite values that overflow the sum only cost the general path).
    """

    __slots__ = ("_format", "_pick", "_bools", "_layout", "_slots")

    def __init__(self, layout: Iterable[tuple[str, Any]], order: Iterable[int] | None = None) -> None:
        self._layout = tuple(layout)
        self._bools: list[int] = []
        counter = [0]
        self._format = self._object(self._layout, counter)
        self._slots = counter[0]
        indices = None if order is None else tuple(int(i) for i in order)
        if indices is not None and len(indices) != self._slots:
            raise ValueError(f"order has {len(indices)} indices for {self._slots} value slots")
        self._pick: Any = None
        if indices is not None:
            if len(indices) > 1:
                self._pick = operator.itemgetter(*indices)  # returns a tuple
            else:
                self._pick = lambda values, _i=indices: tuple(values[i] for i in _i)

    @property
    def slots(self) -> int:
        """How many values `format` takes."""
        return self._slots

    def _object(self, layout: tuple, counter: list[int]) -> str:
        parts = []
        for key, spec in layout:
            name = json.dumps(str(key)).replace("%", "%%")
            if isinstance(spec, Const):
                value = _encode_schema_free(_replace_non_finite(spec.value)).replace("%", "%%")
            elif spec == "number":
                value = "%r"
                counter[0] += 1
            elif spec == "bool":
                value = "%s"
                self._bools.append(counter[0])
                counter[0] += 1
            elif isinstance(spec, bool):
                raise ValueError(f"bad template spec {spec!r} for {key!r}")
            elif isinstance(spec, int):
                if spec < 0:
                    raise ValueError(f"negative array length for {key!r}")
                value = "[" + ",".join(["%r"] * spec) + "]"
                counter[0] += spec
            elif isinstance(spec, (tuple, list)):
                value = self._object(tuple(spec), counter)
            else:
                raise ValueError(f"bad template spec {spec!r} for {key!r}")
            parts.append(f"{name}:{value}")
        return "{" + ",".join(parts) + "}"

    def format(self, values: tuple) -> str | None:
        vals = self._pick(values) if self._pick is not None else values
        try:
            total = sum(vals)
        except (TypeError, OverflowError):
            return None
        kind = type(total)
        if kind is float:
            if not math.isfinite(total):
                return None
        elif kind is not int:  # a numpy scalar somewhere
            return None
        if self._bools:
            vals = list(vals)
            for i in self._bools:
                vals[i] = "true" if vals[i] else "false"
            vals = tuple(vals)
        return self._format % vals

    def to_dict(self, values: tuple) -> dict[str, Any]:
        """The record as a dict (what `format` encodes)."""
        vals = self._pick(values) if self._pick is not None else tuple(values)
        it = iter(vals)
        return self._build(self._layout, it)

    def _build(self, layout: tuple, it: Iterator[Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, spec in layout:
            if isinstance(spec, Const):
                out[key] = spec.value
            elif spec == "number":
                out[key] = next(it)
            elif spec == "bool":
                out[key] = bool(next(it))
            elif isinstance(spec, int):
                out[key] = [next(it) for _ in range(spec)]
            else:
                out[key] = self._build(tuple(spec), it)
        return out


def _encode_schema_free(value: Any) -> str:
    """Compact JSON of a fixed value, as McapLog's encoder writes it."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False, default=_json_fallback)


@dataclass(frozen=True)
class _RegisteredChannel:
    channel_id: int
    schema_name: str
    schema_bytes: bytes


class McapLog:
    """One MCAP file of JSON channels, flushed by simulated log time.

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
        chunk_size_bytes: int = 64 * 1024,
        profile: str = "",
    ) -> None:
        if flush_period_ns <= 0:
            raise ValueError(f"flush_period_ns must be positive, got {flush_period_ns}")
        if chunk_size_bytes <= 0:
            raise ValueError(f"chunk_size_bytes must be positive, got {chunk_size_bytes}")
        self.path = Path(path)
        self._flush_period_ns = int(flush_period_ns)
        self._chunk_size_bytes = int(chunk_size_bytes)
        self._channels: dict[str, _RegisteredChannel] = {}
        self._channel_ids: set[int] = set()
        self._schema_ids: dict[tuple[str, bytes], int] = {}
        # One encoder for the life of the log: json.dumps would build a new one per call.
        # allow_nan=True only so that encoding never raises; NaN tokens are then replaced.
        self._encoder = json.JSONEncoder(
            separators=(",", ":"), check_circular=False, allow_nan=True, default=_json_fallback
        )
        self._pending_chunk_bytes = 0
        self._next_flush_log_time_ns: int | None = None
        self._deferred_exit_code: int | None = None
        self._closed = False

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        try:
            self._writer = Writer(
                self._file,
                chunk_size=_WRITER_CHUNK_SIZE_NEVER,
                compression=_available_compression(),
            )
            self._writer.start(profile=profile)
            # Put the header on disk at once so even a log killed before its first chunk is a
            # recognisable (empty) MCAP file.
            self._file.flush()
        except BaseException:
            self._file.close()
            raise
        self._direct = _writer_internals(self._writer)  # None: use Writer.add_message

    # ----------------------------------------------------------------------------- public API

    def channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        """Register ``topic`` with a JSON schema and return its channel id.

        Registering the same topic again with the same schema returns the same id; a different
        schema for an existing topic is a programming error (ValueError). Channels that share a
        schema (same name and content) share one Schema record.
        """
        schema_bytes = _encode_schema(schema)
        existing = self._channels.get(topic)
        if existing is not None:
            if existing.schema_name != schema_name or existing.schema_bytes != schema_bytes:
                raise ValueError(f"topic {topic!r} is already registered with another schema")
            return existing.channel_id
        channel_id = self._register(topic, schema_name, schema_bytes)
        self._raise_deferred_exit()
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, message: Mapping[str, Any]) -> None:
        """Encode ``message`` as compact JSON (non-finite floats → null) and log it.

        ``log_time_ns`` is simulated time [ns], 0 ≤ t < 2**64. Numpy arrays and scalars are
        accepted anywhere in the message.
        """
        self._append(channel_id, log_time_ns, self._encode(message).encode())
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def _encode(self, message: Mapping[str, Any]) -> str:
        text = self._encoder.encode(message)
        # The C encoder cannot write null for NaN; re-encode a cleaned copy in the rare case a
        # non-finite token appeared. A string merely containing "NaN" only costs a re-encode.
        if "NaN" in text or "Infinity" in text:
            text = self._encoder.encode(_replace_non_finite(message))
        return text

    def write_raw(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """Log an already encoded JSON message (the caller guarantees it is valid JSON)."""
        self._append(channel_id, log_time_ns, bytes(data))
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def write_template(self, channel_id: int, log_time_ns: int, template: JsonTemplate, values: tuple) -> None:
        """Log the record `template` makes of `values`: the same bytes as
        ``write(channel_id, log_time_ns, template.to_dict(values))``, several times faster."""
        text = template.format(values)
        if text is None:  # a non-finite or non-Python number: the general path handles it
            text = self._encode(template.to_dict(values))
        self._append(channel_id, log_time_ns, text.encode())
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def write_templates(self, log_time_ns: int, items: Iterable[tuple[int, JsonTemplate, tuple]]) -> None:
        """Several `write_template` calls at one log time, in order: (channel id, template,
        values) each. The same file as the single calls, with less bookkeeping per message."""
        records = []
        for channel_id, template, values in items:
            text = template.format(values)
            if text is None:
                text = self._encode(template.to_dict(values))
            records.append((channel_id, text.encode()))
        self._append_many(log_time_ns, records)
        if self._deferred_exit_code is not None:
            self._raise_deferred_exit()

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a Metadata record (e.g. run configuration, seed); values must be strings."""
        self._add_metadata(name, {str(key): str(value) for key, value in data.items()})
        self._raise_deferred_exit()

    def flush(self) -> None:
        """Close the open chunk now and flush the file (done automatically by log time)."""
        self._flush_now()
        self._raise_deferred_exit()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file.

        Idempotent. Safe to call from ``finally:`` after an error in the main loop.
        """
        self._finish()
        self._raise_deferred_exit()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> McapLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ critical sections
    # These methods touch the mcap Writer's state. A signal handled by close_on_signals()
    # while one of them is on the stack is deferred (see _exit_on_signal) and raised by the
    # public method after the critical method has returned.

    def _append(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        self._append_many(log_time_ns, ((channel_id, data),))

    def _append_many(self, log_time_ns: int, records: Sequence[tuple[int, bytes]]) -> None:
        """Messages (channel id, JSON bytes) at one log time, in order. The chunk and flush
        decisions are taken after each message exactly as for single writes."""
        # Validate before touching the Writer: an exception inside it (struct.error on a
        # negative time, say) would leave a half-written record in the chunk.
        if self._closed:
            raise ValueError(f"write to closed log {self.path}")
        channel_ids = self._channel_ids
        for channel_id, _ in records:
            if channel_id not in channel_ids:
                raise ValueError(f"unknown channel id {channel_id} in log {self.path}")
        log_time_ns = operator.index(log_time_ns)
        if not 0 <= log_time_ns < _UINT64_LIMIT:
            raise ValueError(f"log_time_ns must be in [0, 2**64), got {log_time_ns}")
        writer = self._writer
        direct = self._direct
        if direct is not None and "add_message" in writer.__dict__:
            direct = None  # someone wrapped the Writer's add_message: honour it
        stats, chunk = direct if direct is not None else (None, None)
        flush_period_ns = self._flush_period_ns
        chunk_size_bytes = self._chunk_size_bytes
        header = _MESSAGE_HEADER.pack
        n = len(records)
        i = 0
        while i < n:
            # One run of messages up to (and including) the one after which the chunk closes.
            pending = self._pending_chunk_bytes
            deadline_ns = self._next_flush_log_time_ns
            if deadline_ns is None:
                deadline_ns = self._next_flush_log_time_ns = log_time_ns + flush_period_ns
            close_chunk = log_time_ns >= deadline_ns
            j = i
            while j < n:
                pending += _MESSAGE_RECORD_OVERHEAD_BYTES + len(records[j][1])
                j += 1
                if close_chunk or pending >= chunk_size_bytes:
                    close_chunk = True
                    break
            if stats is None:
                for channel_id, data in records[i:j]:
                    writer.add_message(channel_id, log_time_ns, data, log_time_ns)
            else:
                # What Writer.add_message does with chunking on (mcap 1.x): statistics, the
                # chunk's time range and message index, then the Message record into the chunk
                # buffer (all messages of the run share the log time: the ranges move once).
                if stats.message_count == 0 or log_time_ns < stats.message_start_time:
                    stats.message_start_time = log_time_ns
                if log_time_ns > stats.message_end_time:
                    stats.message_end_time = log_time_ns
                if chunk.num_messages == 0 or log_time_ns < chunk.message_start_time:
                    chunk.message_start_time = log_time_ns
                if log_time_ns > chunk.message_end_time:
                    chunk.message_end_time = log_time_ns
                counts = stats.channel_message_counts
                indices = chunk.message_indices
                buffer = chunk.record_writer._buffer
                offset = buffer.tell()
                parts = []
                for channel_id, data in records[i:j]:
                    counts[channel_id] += 1
                    index = indices.get(channel_id)
                    if not index:
                        index = indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
                    index.records.append((log_time_ns, offset))
                    record = header(
                        _MESSAGE_OPCODE, _MESSAGE_FIXED_BYTES + len(data), channel_id, 0, log_time_ns, log_time_ns,
                    ) + data
                    parts.append(record)
                    offset += len(record)
                stats.message_count += j - i
                chunk.num_messages += j - i
                buffer.write(b"".join(parts))
            self._pending_chunk_bytes = pending
            if close_chunk:
                writer.flush()  # closes the chunk and flushes the file object
                self._pending_chunk_bytes = 0
                self._next_flush_log_time_ns = log_time_ns + flush_period_ns
            i = j

    def _register(self, topic: str, schema_name: str, schema_bytes: bytes) -> int:
        if self._closed:
            raise ValueError(f"channel registration on closed log {self.path}")
        key = (schema_name, schema_bytes)
        schema_id = self._schema_ids.get(key)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                schema_name, _JSON_SCHEMA_ENCODING, schema_bytes
            )
            self._schema_ids[key] = schema_id
            self._pending_chunk_bytes += (
                _SCHEMA_RECORD_OVERHEAD_BYTES
                + len(schema_name.encode())
                + len(_JSON_SCHEMA_ENCODING)
                + len(schema_bytes)
            )
        channel_id = self._writer.register_channel(topic, _JSON_MESSAGE_ENCODING, schema_id)
        self._pending_chunk_bytes += (
            _CHANNEL_RECORD_OVERHEAD_BYTES + len(topic.encode()) + len(_JSON_MESSAGE_ENCODING)
        )
        self._channels[topic] = _RegisteredChannel(channel_id, schema_name, schema_bytes)
        self._channel_ids.add(channel_id)
        return channel_id

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        if self._closed:
            raise ValueError(f"metadata on closed log {self.path}")
        self._writer.add_metadata(name, data)
        self._file.flush()

    def _flush_now(self) -> None:
        if self._closed:
            return
        self._writer.flush()
        self._pending_chunk_bytes = 0
        self._next_flush_log_time_ns = None

    def _finish(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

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
        McapLog._append_many,
        McapLog._register,
        McapLog._add_metadata,
        McapLog._flush_now,
        McapLog._finish,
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


class _ExactReads:
    """File wrapper that turns a short read into EndOfFile.

    mcap's stream reader accepts short reads silently (it only stops on an empty one), so a file
    cut inside a record would be parsed as garbage. With exact reads the cut is detected at the
    first incomplete record, whatever its type.
    """

    def __init__(self, raw: BinaryIO) -> None:
        self._raw = raw

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        if size > 0 and len(data) < size:
            raise EndOfFile()
        return data


def read_messages(path: Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Yield ``(topic, log_time_ns, message)`` in file order.

    Works on finished files and on unfinished ones (writer killed): reading stops quietly at
    the first incomplete record. Non-finite floats were logged as null and come back as None.
    """
    with open(path, "rb") as raw:
        reader = NonSeekingReader(_ExactReads(raw))  # type: ignore[arg-type]
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                yield channel.topic, message.log_time, json.loads(message.data)
        except EndOfFile:
            return


def read_topic(path: Path, topic: str) -> list[tuple[int, dict[str, Any]]]:
    """All ``(log_time_ns, message)`` of one topic, in file order (see ``read_messages``)."""
    return [
        (log_time_ns, message)
        for message_topic, log_time_ns, message in read_messages(path)
        if message_topic == topic
    ]


def is_finished(path: Path) -> bool:
    """True when the file ends with the MCAP magic, i.e. its writer was closed properly."""
    with open(path, "rb") as raw:
        size = raw.seek(0, 2)
        if size < 2 * len(MCAP_MAGIC):
            return False
        raw.seek(size - len(MCAP_MAGIC))
        return raw.read(len(MCAP_MAGIC)) == MCAP_MAGIC
