"""The seeded impairment proxy (sitl_common/impair.py; docs/security.md, "Lossy links"), as a
real process between two real UDP sockets.

A client sends numbered datagrams (sequence number and send time in the payload) through the
proxy to a server, which echoes each back. What arrives must be what the impairment says, in
the statistical sense for a fraction (binomial bounds, n = 1500: ±5 σ) and exactly for what is
seeded: one sender on loopback delivers in order, so the n-th datagram the proxy hears is the
n-th sent, and the same seed loses the same sequence numbers in every run."""

from __future__ import annotations

import math
import struct
import time

import pytest

from sitl_common.impair import Direction, Impairment
from sitl_common.mavlink_io import UdpEndpoint
from tests.support.processes import ImpairProcess

COUNT = 1500
PAYLOAD = struct.Struct("<Id")  # sequence number, send time (monotonic s)


def exchange(tmp, *args: str) -> dict:
    """COUNT datagrams client → proxy → server, each echoed by the server; what came where."""
    server = UdpEndpoint()
    client = UdpEndpoint()
    proxy = ImpairProcess(tmp, "--to", f"127.0.0.1:{server.address[1]}", *args)
    listen = ("127.0.0.1", proxy.ports["listen"])
    at_server: list[tuple[int, float]] = []
    at_client: list[int] = []

    def pump(until: float) -> None:
        while time.monotonic() < until:
            got = False
            while (r := server.receive_raw()) is not None:
                seq, sent = PAYLOAD.unpack(r[0])
                at_server.append((seq, time.monotonic() - sent))
                server.send(r[0], r[1])  # echoed to whoever sent it: the proxy's upstream socket
                got = True
            while (r := client.receive_raw()) is not None:
                at_client.append(PAYLOAD.unpack(r[0])[0])
                got = True
            if not got:
                time.sleep(0.0002)

    try:
        for seq in range(COUNT):
            client.send(PAYLOAD.pack(seq, time.monotonic()), listen)
            pump(time.monotonic() + 0.0005)
        pump(time.monotonic() + 1.0)
        stats = proxy.stats()
    finally:
        proxy.terminate()
        server.close()
        client.close()
    return {"server": at_server, "client": at_client, "stats": stats}


def within(count: int, n: int, p: float) -> bool:
    """count ~ Binomial(n, p), within 5 standard deviations."""
    return abs(count - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1


def test_loss_is_seeded_and_as_asked(tmp_path):
    first = exchange(tmp_path / "a", "--up-loss", "0.2", "--seed", "3")
    again = exchange(tmp_path / "b", "--up-loss", "0.2", "--seed", "3")
    arrived = [s for s, _ in first["server"]]
    assert within(COUNT - len(arrived), COUNT, 0.2)
    assert first["stats"]["up"]["heard"] == COUNT and first["stats"]["up"]["dropped"] == COUNT - len(arrived)
    # The same seed loses the same datagrams (another seed others: test_directions_draw_their_own_streams).
    assert set(arrived) == {s for s, _ in again["server"]}
    # Only "up" was impaired: every echo came back.
    assert sorted(first["client"]) == sorted(arrived)
    assert first["stats"]["down"]["dropped"] == 0


def test_duplication_reordering_and_delay(tmp_path):
    got = exchange(tmp_path, "--up-duplicate", "0.1", "--up-reorder", "0.1", "--up-reorder-gap-ms", "3",
                   "--up-delay-ms", "5", "--up-jitter-ms", "2", "--seed", "1")
    seqs = [s for s, _ in got["server"]]
    up = got["stats"]["up"]
    assert up["dropped"] == 0 and set(seqs) == set(range(COUNT))  # nothing lost
    assert len(seqs) - COUNT == up["duplicated"] and within(up["duplicated"], COUNT, 0.1)
    assert within(up["reordered"], COUNT, 0.1)
    overtaken = sum(1 for a, b in zip(seqs, seqs[1:]) if b < a)
    assert overtaken > 0.3 * up["reordered"]  # a held-back datagram is overtaken by those behind it
    delays = [d for _, d in got["server"]]
    assert min(delays) >= 0.005  # never earlier than the fixed delay
    assert sorted(delays)[len(delays) // 2] < 0.005 + 0.002 + 0.05  # (+ jitter, + a loaded machine's wake-ups)


def test_directions_draw_their_own_streams():
    impairment = Impairment(loss=0.3, duplicate=0.1, reorder=0.1, delay_s=0.001, jitter_s=0.002)
    a, b = Direction(impairment, 7, "up"), Direction(impairment, 7, "up")
    assert [a.decide(float(i)) for i in range(500)] == [b.decide(float(i)) for i in range(500)]
    other_seed = Direction(impairment, 8, "up")
    assert [len(other_seed.decide(float(i))) for i in range(500)] != [len(Direction(impairment, 7, "up").decide(float(i)))
                                                                     for i in range(500)]
    down = Direction(impairment, 7, "down")
    assert [len(down.decide(float(i))) for i in range(500)] != [len(Direction(impairment, 7, "up").decide(float(i)))
                                                               for i in range(500)]


@pytest.mark.parametrize("bad", [{"loss": 1.5}, {"duplicate": -0.1}, {"reorder": math.nan}, {"delay_s": -1.0},
                                 {"jitter_s": math.inf}])
def test_bad_impairments_are_refused(bad):
    with pytest.raises(ValueError):
        Impairment(**bad)
