"""The FC's MAVLink links, PX4 style: each link binds a local UDP port and sends to a default
remote port on 127.0.0.1 (QGroundControl listens on 14550, MAVSDK on 14540), and also answers
whichever peers have sent to it (a GCS that connects from another port is heard and answered).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint, make_codec, mavlink


@dataclass(frozen=True)
class LinkConfig:
    name: str
    local_port: int  # 0 = any free port
    remote_port: int | None  # where to send before (and besides) anyone has spoken to us
    host: str = LOOPBACK


@dataclass
class Link:
    config: LinkConfig
    endpoint: UdpEndpoint = field(init=False)
    peers: set[tuple[str, int]] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.endpoint = UdpEndpoint(self.config.host, self.config.local_port)

    @property
    def name(self) -> str:
        return self.config.name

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

    def pack(self, messages: list[mavlink.MAVLink_message]) -> bytes:
        return b"".join(m.pack(self.codec) for m in messages)

    def send(self, messages: list[mavlink.MAVLink_message], to: tuple[str, int] | None = None) -> None:
        if messages:
            self.link.send(self.pack(messages), to)
