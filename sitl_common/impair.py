"""A seeded UDP impairment proxy: loss, duplication, reordering, delay and jitter between any
two processes of the stack (docs/security.md, "Lossy links"), for tests and users alike.

The proxy has two sockets on 127.0.0.1. The *listen* side is where a client sends (the FC as
the plant's client, a ground station as the FC's); the *upstream* side talks to the server.
Each side's peer is given (`--to` for the upstream's, `--reply-to` for the listen side's) or
learned: the first sender heard on that side (later senders are ignored and counted, so a
stranger cannot take a learned peer over). A datagram heard on the listen side goes out of the
upstream socket to the upstream peer ("up"); one heard upstream goes out of the listen socket to
the listen peer ("down"). The server therefore sees the proxy's upstream socket as its client,
and the client sees the listen socket as its server.

Wiring, with the proxy's ports from its `--port-file` (JSON: {"listen": A, "upstream": B}):

- plant link: `python -m sitl_common.impair --to 127.0.0.1:PLANT_PORT --loss 0.1`, then the FC
  with `--plant 127.0.0.1:A` (the FC's hello teaches the proxy the FC's address);
- GCS link: `python -m sitl_common.impair --reply-to 127.0.0.1:14550 --loss 0.3`, then the FC
  with `--gcs-port B` (its first heartbeat teaches the proxy the FC's GCS port), and the ground
  station listening on 14550 as usual: it sees the FC at A.

Each direction has its own impairment (`Impairment`; the CLI's `--loss` etc. set both,
`--up-loss`/`--down-loss` etc. one) and its own random stream, seeded from `--seed` and the
direction: per datagram, in arrival order, the same four draws (loss, duplication, reordering,
jitter), so the same datagram sequence meets the same fate in every run. What is random in a
realtime run is only which datagrams arrive when; the decisions for the n-th datagram of a
direction do not depend on the machine. Delivery: a datagram is released `delay_s` plus a
uniform jitter in [0, `jitter_s`] after it arrived; a reordered one `reorder_gap_s` later still,
so the datagrams behind it overtake it; a duplicate is released again (its own jitter) after
the first copy. Release is in time order through one heap, so jitter reorders on its own, as a
real network's queues do.

`python -m sitl_common.impair ... ` runs until SIGTERM/SIGINT and then prints (and writes to
`--stats-file`) a JSON summary: per direction, datagrams heard, dropped, duplicated, reordered,
sent, and those from strangers.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import random
import selectors
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint, parse_hostport


@dataclass(frozen=True)
class Impairment:
    """What one direction does to its datagrams. Probabilities in [0, 1], times in seconds."""

    loss: float = 0.0  # probability a datagram is dropped
    duplicate: float = 0.0  # probability a (kept) datagram is delivered twice
    reorder: float = 0.0  # probability a (kept) datagram is held `reorder_gap_s` longer than the rest
    delay_s: float = 0.0  # fixed one-way delay
    jitter_s: float = 0.0  # plus a uniform random delay in [0, jitter_s]
    reorder_gap_s: float = 0.005  # the extra hold of a reordered datagram (2.5 plant steps)

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {value}")
        for name in ("delay_s", "jitter_s", "reorder_gap_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 10.0):
                raise ValueError(f"{name} must be in [0, 10] s, got {value}")


@dataclass
class DirectionCounters:
    heard: int = 0  # datagrams from the side's peer
    dropped: int = 0  # lost on purpose
    duplicated: int = 0
    reordered: int = 0
    sent: int = 0  # copies handed to the kernel (duplicates counted twice)
    strangers: int = 0  # datagrams from someone not the side's peer (ignored)
    no_peer: int = 0  # heard before the other side's peer was known (dropped)


class Direction:
    """One direction's impairment, random stream and counters. `decide` is the whole policy:
    given a datagram's arrival time, the release times of its copies (empty: lost)."""

    def __init__(self, impairment: Impairment, seed: int, name: str) -> None:
        self.impairment = impairment
        # A stream of its own per direction: the fate of the n-th datagram up does not depend on
        # how many came down meanwhile.
        self._rng = random.Random(f"{seed}/{name}")
        self.counters = DirectionCounters()

    def decide(self, now: float) -> list[float]:
        imp, rng, c = self.impairment, self._rng, self.counters
        c.heard += 1
        # Always the same draws per datagram, whatever is decided (the stream stays aligned).
        u_loss, u_dup, u_reorder = rng.random(), rng.random(), rng.random()
        jitters = (rng.random() * imp.jitter_s, rng.random() * imp.jitter_s)
        if u_loss < imp.loss:
            c.dropped += 1
            return []
        release = now + imp.delay_s + jitters[0]
        if u_reorder < imp.reorder:
            c.reordered += 1
            release += imp.reorder_gap_s
        if u_dup < imp.duplicate:
            c.duplicated += 1
            return [release, max(release, now + imp.delay_s + jitters[1])]
        return [release]


@dataclass
class ProxyConfig:
    up: Impairment = field(default_factory=Impairment)  # listen side → upstream (client → server)
    down: Impairment = field(default_factory=Impairment)  # upstream → listen side (server → client)
    seed: int = 0
    listen_port: int = 0
    upstream_port: int = 0
    to: tuple[str, int] | None = None  # the upstream peer (learned from the first sender if None)
    reply_to: tuple[str, int] | None = None  # the listen side's peer (learned if None)


class ImpairProxy:
    """The proxy (see the module docstring). `run` serves it until `stop()` or `duration_s`."""

    def __init__(self, config: ProxyConfig) -> None:
        self.config = config
        self.listen = UdpEndpoint(LOOPBACK, config.listen_port)
        self.upstream = UdpEndpoint(LOOPBACK, config.upstream_port)
        self.listen_peer = config.reply_to
        self.upstream_peer = config.to
        self.up = Direction(config.up, config.seed, "up")
        self.down = Direction(config.down, config.seed, "down")
        self._queue: list[tuple[float, int, bool, bytes]] = []  # (release, order, upward, data)
        self._order = 0
        self._running = True

    @property
    def ports(self) -> dict[str, int]:
        return {"listen": self.listen.sock.getsockname()[1], "upstream": self.upstream.sock.getsockname()[1]}

    def stop(self) -> None:
        self._running = False

    def stats(self) -> dict:
        return {"up": asdict(self.up.counters), "down": asdict(self.down.counters),
                "listen_peer": self.listen_peer, "upstream_peer": self.upstream_peer}

    def _heard(self, upward: bool, data: bytes, sender: tuple[str, int], now: float) -> None:
        direction = self.up if upward else self.down
        if upward:
            if self.listen_peer is None:
                self.listen_peer = sender
            peer, destination = self.listen_peer, self.upstream_peer
        else:
            if self.upstream_peer is None:
                self.upstream_peer = sender
            peer, destination = self.upstream_peer, self.listen_peer
        if sender != peer:
            direction.counters.strangers += 1
            return
        if destination is None:
            direction.counters.no_peer += 1
            return
        for release in direction.decide(now):
            self._order += 1
            heapq.heappush(self._queue, (release, self._order, upward, data))

    def _release_due(self, now: float) -> None:
        queue = self._queue
        while queue and queue[0][0] <= now:
            _, _, upward, data = heapq.heappop(queue)
            if upward:
                self.upstream.send(data, self.upstream_peer)
                self.up.counters.sent += 1
            else:
                self.listen.send(data, self.listen_peer)
                self.down.counters.sent += 1

    def run(self, duration_s: float | None = None) -> None:
        selector = selectors.DefaultSelector()
        selector.register(self.listen.sock, selectors.EVENT_READ, True)
        selector.register(self.upstream.sock, selectors.EVENT_READ, False)
        end = None if duration_s is None else time.monotonic() + duration_s
        clock = time.monotonic
        while self._running and (end is None or clock() < end):
            now = clock()
            timeout = 0.05 if not self._queue else max(0.0, self._queue[0][0] - now)
            for key, _ in selector.select(timeout=min(timeout, 0.05)):
                endpoint = self.listen if key.data else self.upstream
                for _ in range(256):  # bounded: the queue's releases must not wait on a flood
                    received = endpoint.receive_raw()
                    if received is None:
                        break
                    self._heard(key.data, received[0], received[1], clock())
            self._release_due(clock())
        selector.close()

    def close(self) -> None:
        self.listen.close()
        self.upstream.close()


def _impairment(args, side: str) -> Impairment:
    def pick(name: str) -> float:
        own = getattr(args, f"{side}_{name}")
        return getattr(args, name) if own is None else own

    return Impairment(loss=pick("loss"), duplicate=pick("duplicate"), reorder=pick("reorder"),
                      delay_s=pick("delay_ms") / 1000.0, jitter_s=pick("jitter_ms") / 1000.0,
                      reorder_gap_s=pick("reorder_gap_ms") / 1000.0)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sitl_common.impair", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen-port", type=int, default=0, help="UDP port clients send to (default: a free one)")
    p.add_argument("--upstream-port", type=int, default=0, help="UDP port the server hears us from (default: a free one)")
    p.add_argument("--to", help="the server, HOST:PORT (default: the first sender heard on the upstream port)")
    p.add_argument("--reply-to", help="the client, HOST:PORT (default: the first sender heard on the listen port)")
    p.add_argument("--port-file", type=Path, help='write {"listen": A, "upstream": B} here once bound')
    p.add_argument("--stats-file", type=Path, help="write the JSON summary here at the end (also printed)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: at SIGTERM/SIGINT)")
    defaults = {"loss": 0.0, "duplicate": 0.0, "reorder": 0.0, "delay_ms": 0.0, "jitter_ms": 0.0, "reorder_gap_ms": 5.0}
    helps = {"loss": "probability a datagram is dropped", "duplicate": "probability a datagram is delivered twice",
             "reorder": "probability a datagram is held back (--reorder-gap-ms) so later ones overtake it",
             "delay_ms": "fixed one-way delay [ms]", "jitter_ms": "plus a uniform random delay in [0, J] ms",
             "reorder_gap_ms": "how much longer a reordered datagram is held [ms]"}
    for name, default in defaults.items():
        flag = name.replace("_", "-")
        p.add_argument(f"--{flag}", dest=name, type=float, default=default,
                       help=f"{helps[name]}, both directions (default {default:g})")
        p.add_argument(f"--up-{flag}", dest=f"up_{name}", type=float, help="the same, client → server only")
        p.add_argument(f"--down-{flag}", dest=f"down_{name}", type=float, help="the same, server → client only")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        config = ProxyConfig(up=_impairment(args, "up"), down=_impairment(args, "down"), seed=args.seed,
                             listen_port=args.listen_port, upstream_port=args.upstream_port,
                             to=parse_hostport(args.to) if args.to else None,
                             reply_to=parse_hostport(args.reply_to) if args.reply_to else None)
        proxy = ImpairProxy(config)
    except (ValueError, OSError) as exc:
        print(f"impair: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: proxy.stop())
    signal.signal(signal.SIGINT, lambda *_: proxy.stop())
    if args.port_file is not None:
        tmp = args.port_file.with_name(args.port_file.name + ".tmp")
        tmp.write_text(json.dumps(proxy.ports))
        tmp.replace(args.port_file)
    try:
        proxy.run(args.duration)
    finally:
        proxy.close()
    summary = json.dumps(proxy.stats())
    if args.stats_file is not None:
        args.stats_file.write_text(summary)
    print(summary, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
