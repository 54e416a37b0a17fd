"""MAVLink 2 frames in compiled code, byte-identical to pymavlink: the per-step messages of the
simulator protocol and the scripted setpoint stream, encoded and decoded without a Python call
per frame (docs/protocol.md, "Fast paths").

pymavlink builds a message object, a header object and a CRC object for every frame it packs
(~5–10 µs) and parses byte by byte (~10–30 µs per message). At 500 Hz with six or more frames a
step, in three processes, that alone would cap the whole stack at a few times real time. Here a
message type is a `MessageLayout` (its wire-order fields and their types, taken from pymavlink's
generated class, so the two can never disagree), and a datagram is encoded or decoded by one
numba kernel over float64 value vectors, exactly as `sitl_common.records` encodes log records.

Wire contract (tests/test_mavlink_frames.py checks it against pymavlink 2.4.50 byte for byte,
and decodes every frame pymavlink would decode):
- header ``0xFD, len, incompat_flags (0), compat_flags (0), seq, sysid, compid, msgid (24 bit)``;
- payload = the fields in wire order (pymavlink's ``ordered_fieldnames``, arrays flattened),
  trailing zero bytes removed as MAVLink 2 requires (at least one byte kept), and zero-extended
  again on decoding;
- CRC-16/MCRF4XX (X.25) over header (without the magic) + payload + the message's crc_extra;
- signed frames are never produced here; decoding hands a signed frame, a frame of a message it
  does not know and anything malformed to pymavlink (`FrameScan.others`).

Sequence numbers are the codec's: encoding uses ``codec.seq`` and advances it (and its sent
counters) as ``codec.send`` would, so these frames and pymavlink's share one sequence.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from sitl_common.jit import jit
from sitl_common.records import Field, Record, pack_runs

__all__ = ["FrameDecoder", "FrameEncoder", "MessageLayout", "message_record", "note_received", "pack_message", "x25_crc"]

MAGIC_V2 = 0xFD
HEADER_BYTES = 10
CRC_BYTES = 2
SIGNATURE_BYTES = 13
INCOMPAT_SIGNED = 0x01
# struct code → records wire code (sitl_common.records._PRIMITIVES): d f B b H h I i Q q; char
# arrays as bytes.
_CODES = {"d": (0, 8), "f": (1, 4), "B": (2, 1), "c": (2, 1), "s": (2, 1), "b": (3, 1), "H": (4, 2), "h": (5, 2),
          "I": (6, 4), "i": (7, 4), "Q": (8, 8), "q": (9, 8)}


def _crc_table() -> np.ndarray:
    """CRC-16/MCRF4XX (reflected polynomial 0x8408) one byte at a time."""
    table = np.zeros(256, np.int64)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x8408 if c & 1 else c >> 1
        table[i] = c
    return table


_CRC_TABLE = _crc_table()


@jit
def x25_crc(buf, start, stop, crc_extra):
    """CRC-16/MCRF4XX (X.25) of buf[start:stop] followed by the byte crc_extra: MAVLink's
    checksum, table-driven (the same values as pymavlink's bitwise `x25crc.accumulate`)."""
    table = _CRC_TABLE
    crc = 0xFFFF
    for i in range(start, stop):
        crc = (crc >> 8) ^ table[(crc ^ buf[i]) & 0xFF]
    return (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]


class MessageLayout:
    """One MAVLink message type (a pymavlink message class) as a table of typed runs.

    ``slots`` values in wire order, arrays flattened (``slot(name)`` is where a field starts);
    ``size`` is the full payload length before MAVLink 2 truncation.
    """

    def __init__(self, msg_class: type) -> None:
        self.msg_class = msg_class
        self.name: str = msg_class.msgname
        self.msg_id: int = msg_class.id
        self.crc_extra: int = msg_class.crc_extra
        fmt = msg_class.unpacker.format
        tokens: list[tuple[int, str]] = []
        i = 1  # skip "<"
        while i < len(fmt):
            j = i
            while fmt[j].isdigit():
                j += 1
            tokens.append((int(fmt[i:j]) if j > i else 1, fmt[j]))
            i = j + 1
        fields = list(msg_class.ordered_fieldnames)
        if len(tokens) != len(fields):  # pragma: no cover - pymavlink layout changed
            raise ValueError(f"cannot map {fmt!r} onto the fields of {self.name}")
        runs = []
        slots: dict[str, int] = {}
        slot = offset = 0
        for name, (count, code) in zip(fields, tokens):
            wire, size = _CODES[code]
            slots[name] = slot
            if runs and runs[-1][0] == wire:  # consecutive fields of one type: one run
                runs[-1][3] += count
            else:
                runs.append([wire, offset, slot, count])
            slot += count
            offset += size * count
        self._counts = dict(zip(fields, (c for c, _ in tokens)))
        self.fields = tuple(fields)
        self.slots = slot
        self.size = offset
        self._slot = slots
        self.runs = np.array(runs, dtype=np.int64)

    def slot(self, field: str) -> int:
        try:
            return self._slot[field]
        except KeyError:
            raise KeyError(f"{self.name} has no field {field!r}") from None

    def values_of(self, msg) -> list[float]:
        """The slots of a pymavlink message of this type, as floats in wire order."""
        out: list[float] = []
        for name in self.fields:
            value = getattr(msg, name)
            if isinstance(value, (bytes, bytearray)):
                count = self._counts[name]
                out += list(bytes(value).ljust(count, b"\0")[:count])
            elif isinstance(value, (list, tuple)):
                out += [float(v) for v in value]
            else:
                out.append(float(value))
        return out

    def message(self, values):
        """The pymavlink message (of `msg_class`) of wire-order slot values: the inverse of
        `values_of`."""
        values = list(values)
        fmt = [c for c in self.msg_class.unpacker.format[1:] if not c.isdigit()]
        kwargs = {}
        for name, code in zip(self.fields, fmt):
            n = self._counts[name]
            start = self._slot[name]
            chunk = values[start:start + n]
            cast = float if code in "fd" else int
            if code in "cs":
                kwargs[name] = bytes(int(v) for v in chunk)
            else:
                kwargs[name] = [cast(v) for v in chunk] if n > 1 else cast(chunk[0])
        return self.msg_class(**kwargs)


@jit
def _encode_frames(values, index, plan, runs, scratch, out, seq, sysid, compid):
    """Frames for each row of `plan` (msg id, crc_extra, payload size, first run, run count,
    first index entry) into `out`; returns the bytes written. The payload of a row is
    pack_runs(values, index[first index:], its runs). seq advances by one per frame (mod 256)."""
    pos = 0
    for r in range(plan.shape[0]):
        msg_id, crc_extra, size = plan[r, 0], plan[r, 1], plan[r, 2]
        run0, nruns, idx0 = plan[r, 3], plan[r, 4], plan[r, 5]
        for k in range(size):
            scratch[k] = 0
        pack_runs(values, index[idx0:], runs[run0:run0 + nruns], scratch)
        n = size
        while n > 1 and scratch[n - 1] == 0:
            n -= 1
        out[pos] = 0xFD
        out[pos + 1] = n
        out[pos + 2] = 0
        out[pos + 3] = 0
        out[pos + 4] = (seq + r) & 0xFF
        out[pos + 5] = sysid
        out[pos + 6] = compid
        out[pos + 7] = msg_id & 0xFF
        out[pos + 8] = (msg_id >> 8) & 0xFF
        out[pos + 9] = (msg_id >> 16) & 0xFF
        for k in range(n):
            out[pos + 10 + k] = scratch[k]
        crc = x25_crc(out, pos + 1, pos + 10 + n, crc_extra)
        out[pos + 10 + n] = crc & 0xFF
        out[pos + 11 + n] = crc >> 8
        pos += 12 + n
    return pos


class FrameEncoder:
    """Encodes a fixed sequence of messages (`layouts`) from one float64 source vector.

    `sources[k]` lists, for layout k, where each of its slots comes from in the source vector
    (one entry per slot). `encode(codec, source, plan)` returns the frames of the messages of
    `plan(include)` (all by default), in order, using and advancing ``codec.seq``.
    """

    def __init__(self, layouts: Sequence[MessageLayout], sources: Sequence[Sequence[int]]) -> None:
        if len(layouts) != len(sources):
            raise ValueError("one source map per layout")
        runs, index, plan = [], [], []
        for layout, source in zip(layouts, sources):
            if len(source) != layout.slots:
                raise ValueError(f"{layout.name}: {layout.slots} slots, {len(source)} sources")
            plan.append([layout.msg_id, layout.crc_extra, layout.size, len(runs), len(layout.runs), len(index)])
            runs += layout.runs.tolist()
            index += list(source)
        self.layouts = tuple(layouts)
        self.sources = tuple(np.array(list(src), dtype=np.int64) for src in sources)
        self._runs = np.array(runs, dtype=np.int64).reshape(-1, 4)
        self._index = np.array(index, dtype=np.int64)
        self._plan = np.array(plan, dtype=np.int64).reshape(-1, 6)
        largest = max(layout.size for layout in layouts)
        self._scratch = np.zeros(largest, np.uint8)
        self._out = np.zeros(sum(HEADER_BYTES + layout.size + CRC_BYTES for layout in layouts), np.uint8)
        self._plans: dict[tuple[bool, ...], np.ndarray] = {}

    def plan(self, include: Sequence[bool]) -> np.ndarray:
        """The encoding plan of the messages whose `include` flag is set (cached per pattern)."""
        key = tuple(bool(x) for x in include)
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = np.ascontiguousarray(self._plan[np.array(key, dtype=bool)])
        return plan

    def encode(self, codec, source: np.ndarray, plan: np.ndarray | None = None) -> bytes:
        """Frames of every message (or of a `plan`'s), from `source`; advances ``codec.seq``.
        Unsigned only: a codec that signs must pack with pymavlink (ValueError here)."""
        if codec.signing.sign_outgoing:
            raise ValueError("FrameEncoder does not sign: pack signed frames with pymavlink")
        plan = self._plan if plan is None else plan
        n = _encode_frames(source, self._index, plan, self._runs, self._scratch, self._out, codec.seq,
                           codec.srcSystem, codec.srcComponent)
        frames = plan.shape[0]
        codec.seq = (codec.seq + frames) % 256
        codec.total_packets_sent += frames
        codec.total_bytes_sent += n
        return self._out[:n].tobytes()


@jit
def _unpack_runs(buf, start, runs, out, base):
    """out[base + slot] ← the field values of a payload at buf[start:] (already zero-extended to
    its full size), for every run (code, byte offset, first slot, count)."""
    for r in range(runs.shape[0]):
        code, o, first, n = runs[r, 0], start + runs[r, 1], base + runs[r, 2], runs[r, 3]
        if code == 0:
            v8 = buf[o:o + 8 * n].view(np.float64)
            for k in range(n):
                out[first + k] = v8[k]
        elif code == 1:
            v4 = buf[o:o + 4 * n].view(np.float32)
            for k in range(n):
                out[first + k] = v4[k]
        elif code == 2:
            for k in range(n):
                out[first + k] = buf[o + k]
        elif code == 3:
            i1 = buf[o:o + n].view(np.int8)
            for k in range(n):
                out[first + k] = i1[k]
        elif code == 4:
            u2 = buf[o:o + 2 * n].view(np.uint16)
            for k in range(n):
                out[first + k] = u2[k]
        elif code == 5:
            i2 = buf[o:o + 2 * n].view(np.int16)
            for k in range(n):
                out[first + k] = i2[k]
        elif code == 6:
            u4 = buf[o:o + 4 * n].view(np.uint32)
            for k in range(n):
                out[first + k] = u4[k]
        elif code == 7:
            i4 = buf[o:o + 4 * n].view(np.int32)
            for k in range(n):
                out[first + k] = i4[k]
        elif code == 8:
            u8 = buf[o:o + 8 * n].view(np.uint64)
            for k in range(n):
                out[first + k] = u8[k]
        else:
            i8 = buf[o:o + 8 * n].view(np.int64)
            for k in range(n):
                out[first + k] = i8[k]


@jit
def decode_frames_kernel(buf, n_bytes, kinds, runs, scratch, out, frames):
    """Scan a datagram of MAVLink 2 frames. A frame whose msg id is row k of `kinds` (msg id,
    crc_extra, payload size, first run, run count, out slot base, out stride, max rows) and whose
    CRC is right is unpacked into out[base + row·stride + slot], its row being the count of earlier
    frames of that kind; the row count per kind is returned in `frames[k, 0]`. Anything else
    (unknown id, signed, more rows than room) is listed as (start, end) in frames[kinds.shape[0]:],
    so the caller can hand exactly those bytes to pymavlink; from a bad CRC, a cut frame or a
    byte that starts no MAVLink 2 frame on, the whole rest is. Returns (known frames, other spans)."""
    n_kinds = kinds.shape[0]
    for k in range(n_kinds):
        frames[k, 0] = 0
    n_other = 0
    pos = 0
    known = 0
    room = frames.shape[0] - n_kinds - 1  # other spans that fit; the last one takes the rest
    while pos < n_bytes:
        if n_other >= room or buf[pos] != 0xFD or pos + HEADER_BYTES + CRC_BYTES > n_bytes:
            # Not a frame start (a MAVLink 1 frame, garbage): the rest goes to pymavlink.
            frames[n_kinds + n_other, 0] = pos
            frames[n_kinds + n_other, 1] = n_bytes
            n_other += 1
            break
        length = buf[pos + 1]
        incompat = buf[pos + 2]
        end = pos + HEADER_BYTES + length + CRC_BYTES + (SIGNATURE_BYTES if incompat & INCOMPAT_SIGNED else 0)
        if end > n_bytes:
            frames[n_kinds + n_other, 0] = pos
            frames[n_kinds + n_other, 1] = n_bytes
            n_other += 1
            break
        msg_id = buf[pos + 7] | (buf[pos + 8] << 8) | (buf[pos + 9] << 16)
        kind = -1
        if incompat == 0:
            for k in range(n_kinds):
                if kinds[k, 0] == msg_id:
                    kind = k
                    break
        ok = False
        if kind >= 0:
            crc = buf[pos + HEADER_BYTES + length] | (buf[pos + HEADER_BYTES + length + 1] << 8)
            ok = crc == x25_crc(buf, pos + 1, pos + HEADER_BYTES + length, kinds[kind, 1])
        if kind >= 0 and not ok:
            # A frame of a known kind with a bad checksum: corrupt, possibly in its length, so
            # the rest of the datagram is pymavlink's to resynchronise (as it would have).
            frames[n_kinds + n_other, 0] = pos
            frames[n_kinds + n_other, 1] = n_bytes
            n_other += 1
            break
        if ok and frames[kind, 0] < kinds[kind, 7]:
            size = kinds[kind, 2]
            for b in range(size):
                scratch[b] = buf[pos + HEADER_BYTES + b] if b < length else 0
            row = frames[kind, 0]
            _unpack_runs(scratch, 0, runs[kinds[kind, 3]:kinds[kind, 3] + kinds[kind, 4]], out,
                         kinds[kind, 5] + row * kinds[kind, 6])
            frames[kind, 0] = row + 1
            known += 1
        else:  # another message (or one more of a kind than there are rows): pymavlink's
            frames[n_kinds + n_other, 0] = pos
            frames[n_kinds + n_other, 1] = end
            n_other += 1
        pos = end
    return known, n_other


class FrameDecoder:
    """Decodes the frames of known kinds in a datagram into one float64 vector: kind k's frames
    land at `bases[k] + row · layouts[k].slots` for row 0, 1, … (up to `max_rows[k]`; more of
    the same kind go to the others).

    After `decode(data)`: `counts[k]` frames of kind k were decoded, `known` in all, and
    `others` holds every frame it did not decode, concatenated (for pymavlink; b"" if none)."""

    def __init__(self, layouts: Sequence[MessageLayout], max_rows: Sequence[int]) -> None:
        runs, kinds = [], []
        base = 0
        self.bases: list[int] = []
        for layout, rows in zip(layouts, max_rows):
            kinds.append([layout.msg_id, layout.crc_extra, layout.size, len(runs), len(layout.runs), base,
                          layout.slots, rows])
            self.bases.append(base)
            runs += layout.runs.tolist()
            base += layout.slots * rows
        self.layouts = tuple(layouts)
        self.values = np.zeros(base)
        self._kinds = np.array(kinds, dtype=np.int64)
        self._runs = np.array(runs, dtype=np.int64)
        self._scratch = np.zeros(max(layout.size for layout in layouts), np.uint8)
        self._frames = np.zeros((len(layouts) + 256, 2), np.int64)
        self.counts = self._frames[:len(layouts), 0]
        self.known = 0
        self.others = b""

    def base(self, name: str) -> int:
        for layout, base in zip(self.layouts, self.bases):
            if layout.name == name:
                return base
        raise KeyError(name)

    def decode(self, data: bytes | bytearray | memoryview) -> int:
        """Decode `data`; returns `known` (see the class docstring for `counts` and `others`)."""
        buf = np.frombuffer(data, np.uint8)
        frames = self._frames
        n = len(self.layouts)
        if frames.shape[0] < n + buf.size // (HEADER_BYTES + CRC_BYTES) + 1:
            frames = self._frames = np.zeros((n + buf.size // (HEADER_BYTES + CRC_BYTES) + 1, 2), np.int64)
            self.counts = frames[:n, 0]
        known, n_other = decode_frames_kernel(buf, buf.size, self._kinds, self._runs, self._scratch, self.values, frames)
        self.known = known
        if n_other:
            spans = frames[n:n + n_other].tolist()
            self.others = b"".join(bytes(data[a:b]) for a, b in spans)
        else:
            self.others = b""
        return known


_RECORD_TYPES = {"d": "float64", "f": "float32", "B": "uint8", "c": "uint8", "s": "uint8", "b": "int8", "H": "uint16",
                 "h": "int16", "I": "uint32", "i": "int32", "Q": "uint64", "q": "int64"}


def message_record(layout: MessageLayout) -> Record:
    """A log record of one MAVLink message type: its fields in wire order with their wire types
    (char arrays as uint8 arrays) and the units the message definition gives them, so
    `record.pack(values, index)` logs exactly what was sent."""
    fmt = layout.msg_class.unpacker.format
    codes = [c for c in fmt[1:] if not c.isdigit()]
    units = getattr(layout.msg_class, "fieldunits_by_name", {})
    fields = [Field(name, _RECORD_TYPES[code], layout._counts[name], units.get(name, ""))
              for name, code in zip(layout.fields, codes)]
    return Record(f"mavlink/{layout.name}", fields, doc=f"MAVLink {layout.name} ({layout.msg_id}), fields in wire order.")


def pack_message(msg, codec) -> bytes:
    """pymavlink's `msg.pack(codec)` plus what `codec.send` does besides writing: advance the
    sequence number and the sent counters. For every message not encoded by a `FrameEncoder`,
    so that one codec's frames carry one continuous sequence."""
    frame = msg.pack(codec)
    codec.seq = (codec.seq + 1) % 256
    codec.total_packets_sent += 1
    codec.total_bytes_sent += len(frame)
    return frame


def note_received(codec, frames: int, n_bytes: int) -> None:
    """Count frames decoded here in the codec's receive statistics, as parse_buffer would."""
    codec.total_bytes_received += n_bytes
    codec.total_packets_received += frames


def unpack_header(frame: bytes) -> tuple[int, int, int, int]:
    """(seq, sysid, compid, msg id) of one MAVLink 2 frame."""
    seq, sysid, compid, lo, hi = struct.unpack_from("<BBBHB", frame, 4)
    return seq, sysid, compid, lo | (hi << 16)
