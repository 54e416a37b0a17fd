"""The FC's MAVLink links, PX4 style: each link binds a local UDP port and sends to a default
remote port on 127.0.0.1 (QGroundControl listens on 14550, MAVSDK on 14540), and also answers
whichever peers have sent to it (a GCS that connects from another port is heard and answered).

A link reads within a budget (docs/security.md, "The control loop comes first"): per loop
iteration of the FC at most `LinkConfig.max_datagrams` datagrams or `max_seconds` of handling,
whichever comes first (the plant waits no longer than that), and over time at most `rate_per_s`
datagrams per second with `burst` saved up. Beyond the rate, datagrams are read and dropped
unparsed (at most `max_discards` per iteration, so the plant is served again promptly) and
counted, as a saturated radio loses them; within the rate but over the per-iteration budget
they simply wait in the socket for the next iteration. The rate is a count, not a share of the
time: what a datagram costs varies with the machine's load (and a command may take a control
step with it), and a legitimate GCS must never lose a datagram to that, which a scripted
session's setpoints would (lost, the run is no longer the same); at the rate, a flood of the
costliest datagrams (~0.25 ms each, parsed, handled and logged) takes ~6 % of a core per link.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sitl_common.mavlink_frames import FrameDecoder, MessageLayout, note_received, pack_message
from sitl_common.mavlink_io import LOOPBACK, MAX_DATAGRAM_BYTES, UdpEndpoint, make_codec, mavlink
from sitl_common.rate_limit import TokenBucket
from sitl_common.sim_protocol import FC_COMPONENT_ID, SYSTEM_ID

SET_POSITION_TARGET_LOCAL_NED = MessageLayout(mavlink.MAVLink_set_position_target_local_ned_message)
_MAX_SETPOINTS_PER_DATAGRAM = 1024  # a full 64 KiB datagram holds ~1000
# Senders a link streams telemetry to besides its default remote (a GCS, MAVProxy, a script):
# a bound, so that datagrams from many source ports cannot multiply the FC's telemetry.
MAX_PEERS = 8
PEER_SILENCE_S = 10.0  # a peer not heard for this long (wall time) gives its place to a new one


@dataclass(frozen=True)
class LinkConfig:
    name: str
    local_port: int  # 0 = any free port
    remote_port: int | None  # where to send before (and besides) anyone has spoken to us
    host: str = LOOPBACK
    # The reading budget (module docstring). Per FC loop iteration: datagrams handled, seconds
    # of wall time spent handling them, datagrams read and dropped beyond the rate.
    max_datagrams: int = 32
    max_seconds: float = 0.0005
    max_discards: int = 256
    # Datagrams handled per second of wall time, sustained, and saved up. A GCS sends tens per
    # second, a scripted session ~45 at 6x real time (~160 at 20x), a parameter download's
    # re-requests a few hundred at once.
    rate_per_s: float = 250.0
    burst: int = 500

    def __post_init__(self) -> None:
        if not (self.max_datagrams >= 1 and self.max_discards >= 0 and self.max_seconds > 0
                and self.rate_per_s > 0 and self.burst >= 1):
            raise ValueError(f"link {self.name}: the reading budget must be positive")


@dataclass
class LinkCounters:
    """What a link read: handled, and dropped unread over the budget (docs/security.md)."""

    handled: int = 0
    dropped: int = 0
    dropped_reported: int = 0  # `dropped` when it was last reported
    peers_refused: int = 0  # datagrams from a sender not taken as a peer (the link was full)


@dataclass
class Link:
    config: LinkConfig
    endpoint: UdpEndpoint = field(init=False)
    peers: dict[tuple[str, int], float] = field(default_factory=dict)  # sender → last heard (monotonic s)
    counters: LinkCounters = field(default_factory=LinkCounters)

    def __post_init__(self) -> None:
        self.endpoint = UdpEndpoint(self.config.host, self.config.local_port)
        # Datagrams that may be handled (refilled on time.monotonic()).
        self.bucket = TokenBucket(self.config.rate_per_s, self.config.burst, time.monotonic())
        self._scratch = bytearray(MAX_DATAGRAM_BYTES)  # where dropped datagrams are read to

    def add_peer(self, sender: tuple[str, int]) -> None:
        """`sender` answered from now on (telemetry, texts), up to MAX_PEERS senders heard in
        the last PEER_SILENCE_S; more are counted and still answered directly (replies go to
        whoever asked)."""
        peers = self.peers
        now = time.monotonic()
        if sender not in peers and len(peers) >= MAX_PEERS:
            for silent in [p for p, heard in peers.items() if now - heard > PEER_SILENCE_S]:
                del peers[silent]
            if len(peers) >= MAX_PEERS:
                self.counters.peers_refused += 1
                return
        peers[sender] = now

    def discard(self, limit: int) -> int:
        """Read and drop up to `limit` pending datagrams unparsed (over the budget); returns how
        many were dropped (also counted)."""
        recv_into = self.endpoint.sock.recv_into
        scratch = self._scratch
        n = 0
        for _ in range(limit):
            try:
                recv_into(scratch)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # an earlier send's ICMP error, not a datagram
            n += 1
        self.counters.dropped += n
        return n

    @property
    def name(self) -> str:
        return self.config.name

    def has_destinations(self) -> bool:
        """Whether anything sent on this link goes anywhere (a default remote, or a peer)."""
        return bool(self.peers) or self.config.remote_port is not None

    def destinations(self) -> set[tuple[str, int]]:
        out = set(self.peers)
        if self.config.remote_port is not None:
            out.add((self.config.host, self.config.remote_port))
        return out

    def send(self, data: bytes, to: tuple[str, int] | None = None) -> None:
        if not data:
            return
        if to is not None:
            self.endpoint.send(data, to)
            return
        for address in self.destinations():
            self.endpoint.send(data, address)

    def close(self) -> None:
        self.endpoint.close()


class MavlinkPort:
    """A link with its own codec (each link keeps its own MAVLink sequence numbers and parser)."""

    def __init__(self, link: Link, system_id: int, component_id: int) -> None:
        self.link = link
        self.codec = make_codec(system_id, component_id)
        self._setpoints = FrameDecoder([SET_POSITION_TARGET_LOCAL_NED], [_MAX_SETPOINTS_PER_DATAGRAM])
        self._slots = SET_POSITION_TARGET_LOCAL_NED.slots
        self._target_system = SET_POSITION_TARGET_LOCAL_NED.slot("target_system")
        self._target_component = SET_POSITION_TARGET_LOCAL_NED.slot("target_component")

    def setpoint_rows(self, data: bytes) -> np.ndarray | None:
        """The SET_POSITION_TARGET_LOCAL_NED of a datagram that holds nothing else, each for this
        vehicle, as rows of wire-order field values; None for anything else (pymavlink's)."""
        codec = self.codec
        if not data or data[0] != 0xFD or codec.signing.secret_key is not None or codec.callback is not None:
            return None
        decoder = self._setpoints
        decoder.decode(data)
        count = int(decoder.counts[0])
        if not count or decoder.others:
            return None
        rows = self._setpoints.values[:count * self._slots].reshape(count, self._slots)
        systems, components = rows[:, self._target_system], rows[:, self._target_component]
        if not (np.all((systems == 0) | (systems == SYSTEM_ID))
                and np.all((components == 0) | (components == FC_COMPONENT_ID))):
            return None
        note_received(codec, count, len(data))
        return rows

    def pack(self, messages: list[mavlink.MAVLink_message]) -> bytes:
        """The frames of `messages`, each with the link's next sequence number."""
        codec = self.codec
        return b"".join(pack_message(m, codec) for m in messages)

    def send(self, messages: list[mavlink.MAVLink_message], to: tuple[str, int] | None = None) -> None:
        if messages:
            self.link.send(self.pack(messages), to)
