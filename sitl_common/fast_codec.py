"""Precompiled MAVLink 2 packing and unpacking for the per-step messages, byte-identical to
pymavlink.

pymavlink's generic `msg.pack(codec)` builds a message object, a header object and a CRC object
for every frame (≈5 µs), and `codec.parse_buffer` ≈10 µs per message. At 500 Hz with six or more
messages per step that is a first-order cost of the whole stack (mavlink-interop.md, "pymavlink
facts"). `FastMessage` keeps only what a frame needs — one `struct.Struct` for the payload, the
message id and its crc_extra — so the plant and the flight controller can encode their per-step
messages in about a microsecond each.

Wire contract (what tests/test_fast_codec.py checks against pymavlink 2.4.50 byte for byte):
- MAVLink 2 header `0xFD, len, incompat_flags, compat_flags (0), seq, sysid, compid, msgid (24 bit)`;
  sysid / compid are the codec's `srcSystem` / `srcComponent`;
- payload = the fields in wire order (pymavlink's `ordered_fieldnames`, arrays flattened), with
  trailing zero bytes removed as MAVLink 2 requires (at least one byte is kept);
- CRC-16/MCRF4XX over header (without the magic) + payload + the message's crc_extra;
- signing when the codec signs (`codec.signing.sign_outgoing`), exactly as pymavlink does it;
- sequence numbers: `pack` uses `codec.seq` and advances it (and the codec's sent counters) as
  `codec.send` does, so frames from `FastMessage.pack` and from `pack_message` (any pymavlink
  message) share one continuous sequence.

Decoding (`FastMessage.unpack_frame`) accepts only the simplest case — the datagram is exactly one
unsigned MAVLink 2 frame of that message with a valid CRC — and returns the field values in wire
order; anything else returns None and the caller hands the datagram to pymavlink. Use
`fast_decode_allowed(codec)` before it and `note_received(codec, n)` after it, so the codec's
parser state and counters stay what `parse_buffer` would have left.
"""

from __future__ import annotations

import functools
import hashlib
import re
import struct
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from sitl_common.mavlink_io import mavlink

if TYPE_CHECKING:
    from sitl_common.mcap_log import JsonTemplate

__all__ = ["FastMessage", "fast_decode_allowed", "note_received", "pack_message"]

_MAGIC_V2 = 253
_HEADER = struct.Struct("<BBBBBBBHB")
_HEADER_LEN = mavlink.HEADER_LEN_V2  # 10
_FRAME_OVERHEAD = _HEADER_LEN + 2  # header + CRC
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGN_PREFIX = struct.Struct("<BQ")
_CRC = struct.Struct("<H")

_HEADER_PACK = _HEADER.pack
_CRC_PACK = _CRC.pack

_mcrf4xx = getattr(mavlink, "mcrf4xx", None)
if _mcrf4xx is not None:
    _crc16 = functools.partial(_mcrf4xx, initial=0xFFFF)  # fastcrc's C function
else:  # pragma: no cover - pymavlink without fastcrc
    def _crc16(data: bytes) -> int:
        return mavlink.x25crc(data).crc


class FastMessage:
    """Packer / unpacker of one MAVLink message type (a pymavlink message class).

    `fixed` names fields whose value never changes (e.g. ODOMETRY's covariances): they are
    packed once at construction, and `pack` takes only the other fields, in wire order with
    arrays flattened (`variable_fields` lists them).
    """

    __slots__ = ("msg_class", "msg_id", "name", "crc_extra", "wire_fields", "wire_lengths",
                 "variable_fields", "fixed", "_struct", "_runs", "_size", "_msgid_low",
                 "_msgid_high", "_crc_extra_byte", "_variable_offsets")

    def __init__(self, msg_class: type, fixed: Mapping[str, Any] | None = None) -> None:
        self.msg_class = msg_class
        self.msg_id: int = msg_class.id
        self.name: str = msg_class.msgname
        self.crc_extra: int = msg_class.crc_extra
        # Field names in wire order and their array lengths (1 = scalar or char array).
        self.wire_fields: tuple[str, ...] = tuple(msg_class.ordered_fieldnames)
        self.wire_lengths: tuple[int, ...] = tuple(msg_class.lengths)
        self.fixed: dict[str, Any] = dict(fixed or {})
        unknown = set(self.fixed) - set(self.wire_fields)
        if unknown:
            raise ValueError(f"{self.name} has no field(s) {sorted(unknown)}")
        self.variable_fields = tuple(f for f in self.wire_fields if f not in self.fixed)
        self._struct: struct.Struct = msg_class.unpacker
        self._size: int = self._struct.size
        self._msgid_low = self.msg_id & 0xFFFF
        self._msgid_high = self.msg_id >> 16
        self._crc_extra_byte = bytes((self.crc_extra,))
        tokens = re.findall(r"(\d*)([a-zA-Z?])", self._struct.format[1:])
        if len(tokens) != len(self.wire_fields):  # pragma: no cover - pymavlink layout changed
            raise ValueError(f"cannot map {self._struct.format!r} onto the fields of {self.name}")
        # Runs of consecutive variable fields (one Struct each) and fixed fields (bytes).
        runs: list[tuple[Any, int, int]] = []
        offsets: dict[str, int] = {}
        n_values = 0
        fmt = ""
        run_start = 0
        for name, (count, code), length in zip(self.wire_fields, tokens, self.wire_lengths):
            token = count + code
            if name in self.fixed:
                if fmt:
                    runs.append((struct.Struct("<" + fmt), run_start, n_values))
                    fmt = ""
                value = self.fixed[name]
                flat = list(value) if length > 1 else [value]
                packed = struct.pack("<" + token, *flat)
                if runs and type(runs[-1][0]) is bytes:
                    packed = runs.pop()[0] + packed
                runs.append((packed, 0, 0))
            else:
                if not fmt:
                    run_start = n_values
                fmt += token
                offsets[name] = n_values
                n_values += length
        if fmt:
            runs.append((struct.Struct("<" + fmt), run_start, n_values))
        self._runs = None if not self.fixed else tuple(runs)
        self._variable_offsets = offsets

    def pack(self, codec: Any, *values: Any) -> bytes:
        """One frame from the variable field values in wire order (arrays flattened); uses and
        advances codec.seq."""
        runs = self._runs
        if runs is None:
            payload = self._struct.pack(*values)
        elif len(runs) == 2 and type(runs[1][0]) is bytes:  # variable fields, then fixed ones
            payload = runs[0][0].pack(*values) + runs[1][0]
        else:
            payload = b"".join(
                run if type(run) is bytes else run.pack(*values[a:b]) for run, a, b in runs
            )
        payload = payload.rstrip(b"\x00") or b"\x00"
        if codec.signing.sign_outgoing:
            return _frame(codec, self._msgid_low, self._msgid_high, self._crc_extra_byte, payload)
        # Unsigned (the usual case), inlined: _frame without the signature.
        seq = codec.seq
        body = _HEADER_PACK(_MAGIC_V2, len(payload), 0, 0, seq, codec.srcSystem, codec.srcComponent,
                            self._msgid_low, self._msgid_high) + payload
        frame = body + _CRC_PACK(_crc16(body[1:] + self._crc_extra_byte))
        codec.seq = (seq + 1) % 256
        codec.total_packets_sent += 1
        codec.total_bytes_sent += len(frame)
        return frame

    def values_of(self, msg: Any) -> tuple:
        """The variable values of a pymavlink message of this type, in `pack`'s order (numeric
        fields; a text field would need its bytes, e.g. `msg._text_raw`)."""
        out: list[Any] = []
        for name, length in zip(self.wire_fields, self.wire_lengths):
            if name in self.fixed:
                continue
            value = getattr(msg, name)
            if length > 1:
                out.extend(value)
            else:
                out.append(value)
        return tuple(out)

    def unpack_frame(self, data: bytes) -> tuple | None:
        """All field values (wire order, arrays flattened) if `data` is exactly one unsigned
        MAVLink 2 frame of this message with a valid CRC, else None (let pymavlink parse it)."""
        n = len(data)
        if n < _FRAME_OVERHEAD or data[0] != _MAGIC_V2 or data[2] != 0:
            return None
        plen = data[1]
        if n != plen + _FRAME_OVERHEAD:
            return None
        if data[7] != (self._msgid_low & 0xFF) or data[8] != (self._msgid_low >> 8) or data[9] != self._msgid_high:
            return None
        if _crc16(data[1:n - 2] + self._crc_extra_byte) != data[n - 2] | (data[n - 1] << 8):
            return None
        size = self._size
        payload = data[_HEADER_LEN:_HEADER_LEN + plen]
        if plen < size:
            payload += bytes(size - plen)  # MAVLink 2: trailing zeros were truncated
        elif plen > size:
            payload = payload[:size]
        return self._struct.unpack(payload)

    def json_template(self) -> JsonTemplate:
        """A `JsonTemplate` of this message as a log record: fields in pymavlink's field order
        (`get_fieldnames()`), fixed fields written in once (NaN → null, char arrays as text),
        and `format` taking the same values as `pack`."""
        from sitl_common.mcap_log import Const, JsonTemplate

        lengths = dict(zip(self.wire_fields, self.wire_lengths))
        layout: list[tuple[str, Any]] = []
        order: list[int] = []
        for name in self.msg_class.fieldnames:
            length = lengths[name]
            if name in self.fixed:
                value = self.fixed[name]
                if isinstance(value, bytes):
                    value = value.decode("ascii", "replace").rstrip("\x00")
                elif length > 1:
                    value = list(value)
                layout.append((name, Const(value)))
                continue
            start = self._variable_offsets[name]
            if length > 1:
                layout.append((name, length))
                order.extend(range(start, start + length))
            elif self._is_char_array(name):
                raise ValueError(f"{self.name}.{name} is text: make it fixed to log it by template")
            else:
                layout.append((name, "number"))
                order.append(start)
        return JsonTemplate(layout, order=order)

    def _is_char_array(self, name: str) -> bool:
        return self.msg_class.fieldtypes[self.msg_class.fieldnames.index(name)] == "char"


def _frame(codec: Any, msgid_low: int, msgid_high: int, crc_extra_byte: bytes, payload: bytes) -> bytes:
    signing = codec.signing
    signed = signing.sign_outgoing
    seq = codec.seq
    header = _HEADER.pack(_MAGIC_V2, len(payload), _IFLAG_SIGNED if signed else 0, 0, seq,
                          codec.srcSystem, codec.srcComponent, msgid_low, msgid_high)
    body = header + payload
    frame = body + _CRC.pack(_crc16(body[1:] + crc_extra_byte))
    if signed:
        frame += _SIGN_PREFIX.pack(signing.link_id, signing.timestamp)[:7]
        h = hashlib.new("sha256")
        h.update(signing.secret_key)
        h.update(frame)
        frame += h.digest()[:6]
        signing.timestamp += 1
    codec.seq = (seq + 1) % 256
    codec.total_packets_sent += 1
    codec.total_bytes_sent += len(frame)
    return frame


def pack_message(msg: Any, codec: Any) -> bytes:
    """pymavlink's `msg.pack(codec)` plus what `codec.send` does besides writing: advance the
    sequence number and the sent counters. Use it for every message that is not packed by a
    `FastMessage`, so that one codec's frames carry one continuous sequence."""
    frame = msg.pack(codec)
    codec.seq = (codec.seq + 1) % 256
    codec.total_packets_sent += 1
    codec.total_bytes_sent += len(frame)
    return frame


def fast_decode_allowed(codec: Any) -> bool:
    """Whether a datagram may bypass `codec.parse_buffer`: nothing is buffered from an earlier
    datagram (which pymavlink would prepend), no signing policy applies and no callback is set."""
    return (
        len(codec.buf) == codec.buf_index
        and codec.signing.secret_key is None
        and codec.callback is None
    )


def note_received(codec: Any, n_bytes: int) -> None:
    """Leave the codec as `parse_buffer` would after one complete frame of n_bytes."""
    codec.total_bytes_received += n_bytes
    codec.total_packets_received += 1
    codec.have_prefix_error = False
    codec.expected_length = _FRAME_OVERHEAD
    if codec.buf_index != 0:
        codec.buf = bytearray()
        codec.buf_index = 0
