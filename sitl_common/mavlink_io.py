"""MAVLink 2 codec and UDP endpoints shared by the plant, the FC and the ground script.

pymavlink must see MAVLINK20=1 before its first import, otherwise the first MAVLink 2 packet
rebuilds the codec (docs/connecting.md, "pymavlink"); importing this module sets it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import errno
import socket
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402  (after MAVLINK20)

LOOPBACK = "127.0.0.1"
MAX_DATAGRAM_BYTES = 65507


def make_codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    """A socketless codec: `msg.pack(codec)` encodes, `codec.parse_buffer(data)` decodes."""
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True  # garbage becomes BAD_DATA instead of an exception
    return codec


def parse_datagram(codec: mavlink.MAVLink, data: bytes) -> list[mavlink.MAVLink_message]:
    """The messages of one UDP datagram. A datagram carries whole frames, so the parser starts
    fresh for each: a truncated frame at the end of one datagram must not swallow the first
    messages of the next (pymavlink's parser otherwise treats UDP like a byte stream)."""
    codec.buf = bytearray()
    codec.buf_index = 0
    codec.expected_length = mavlink.HEADER_LEN_V1 + 2
    codec.have_prefix_error = False
    return codec.parse_buffer(data) or []


def parse_hostport(text: str, default_host: str = LOOPBACK) -> tuple[str, int]:
    """'HOST:PORT' or 'PORT' → (host, port), with a clear error for anything else."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = default_host, text
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port out of range in {text!r}")
    return (host or default_host), port


@dataclass
class Datagram:
    data: bytes
    sender: tuple[str, int]


class UdpEndpoint:
    """A non-blocking UDP socket bound to (host, port); port 0 picks a free port."""

    def __init__(self, host: str = LOOPBACK, port: int = 0, *, reuse: bool = False) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if reuse:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # A lockstep burst is small, but a GCS parameter download is not: keep generous buffers.
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address: tuple[str, int] = self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes, address: tuple[str, int]) -> bool:
        """Send one datagram; False (not an exception) when the peer is gone or the buffer full."""
        try:
            self.sock.sendto(data, address)
            return True
        except OSError as exc:
            if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS, errno.EWOULDBLOCK):
                return False
            raise

    def receive(self) -> Datagram | None:
        """One pending datagram, or None."""
        try:
            data, sender = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:
            # Linux reports an earlier send's ICMP "port unreachable" on the next receive.
            return None
        return Datagram(data, sender)

    def receive_raw(self) -> tuple[bytes, tuple[str, int]] | None:
        """`receive` without the Datagram wrapper: (data, sender), or None (the hot loops')."""
        try:
            return self.sock.recvfrom(MAX_DATAGRAM_BYTES)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return None

    def close(self) -> None:
        self.sock.close()


STATUSTEXT_CHUNK_CHARS = 50


def statustext_messages(severity: int, text: str, message_id: int) -> list[mavlink.MAVLink_statustext_message]:
    """STATUSTEXT for `text`, split into 50-character chunks when longer (MAVLink 2: `id` ties
    the chunks together, `chunk_seq` orders them; id 0 means a single-chunk message)."""
    data = text.encode("utf-8", "replace")
    if len(data) <= STATUSTEXT_CHUNK_CHARS:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i:i + STATUSTEXT_CHUNK_CHARS] for i in range(0, len(data), STATUSTEXT_CHUNK_CHARS)]
    ident = (message_id % 65535) + 1
    return [mavlink.MAVLink_statustext_message(severity, c, ident, seq) for seq, c in enumerate(chunks)]
