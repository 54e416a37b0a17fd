"""Seeded hostile MAVLink traffic, for the flood test (tests/test_hardening.py) and the flood
bench (bench/flood.py): what a stranger on 127.0.0.1 can send to the FC's GCS and API ports and
to the plant's port (docs/security.md).

Ground-link frames (`ground_frames`), from a stranger's system id (77, not the GCS's 255):
random bytes (some starting with a MAVLink magic byte), truncated and byte-mutated copies of
valid frames, valid frames with NaN, ±inf and huge fields, and COMMAND_LONGs whose values must
be refused (an arm/disarm that is neither 0 nor 1, NaN altitudes and modes, out-of-range
simulation commands, unknown commands). No frame is a valid request the FC must obey (a real
disarm, a mode it flies, a script hold that stops its clock): those are the business of signing
(issue 10 item 3), not of a flood test.

Plant-port frames (`plant_frames`): a stranger trying to fly the vehicle — HIL_ACTUATOR_CONTROLS
(rotors off, full, NaN), valid simulation commands (all rotors μ = 0, motor off, reset, wind),
PARAM_SET SIM_MOT1_EFF = 0, heartbeats (to become the peer) — mixed with garbage. All of these
are valid and would be obeyed from the peer; the plant must refuse them from anyone else.

`python -m sitl_common.hostile --gcs PORT --api PORT --plant PORT --frames N --seed S [--nice K]`
sends N frames to each port given, interleaved, as fast as it can, then prints a JSON summary
(frames and bytes sent, replies received by kind).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import selectors
import socket
import sys
import time
from collections import Counter
from collections.abc import Iterator

from sitl_common.mavlink_io import LOOPBACK, make_codec, mavlink, parse_datagram
from sitl_common.sim_protocol import (
    FC_CMD_SCRIPT_HOLD,
    FC_COMPONENT_ID,
    PLANT_COMPONENT_ID,
    SIM_CMD_GUST,
    SIM_CMD_RESET,
    SIM_CMD_ROTOR_EFFECTIVENESS,
    SIM_CMD_WIND,
    SYSTEM_ID,
)

STRANGER_SYSTEM_ID = 77
STRANGER_COMPONENT_ID = 190
_BAD = (math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38)


def _bad(rng: random.Random) -> float:
    return rng.choice(_BAD)


def _command(rng: random.Random, target_component: int, command: int, params: list[float]):
    return mavlink.MAVLink_command_long_message(SYSTEM_ID, target_component, command, rng.randrange(256), *params)


def _bad_commands(rng: random.Random):
    """A COMMAND_LONG for the vehicle or the plant whose values must be refused."""
    nan = math.nan
    choice = rng.randrange(10)
    if choice == 0:  # arm/disarm: param1 neither 0 nor 1
        return _command(rng, FC_COMPONENT_ID, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                        [rng.choice((nan, math.inf, 2.0, -1.0, 0.5)), _bad(rng), 0, 0, 0, 0, 0])
    if choice == 1:  # a mode that is no mode: NaN base mode, or the custom flag with main mode 200
        return _command(rng, FC_COMPONENT_ID, mavlink.MAV_CMD_DO_SET_MODE,
                        rng.choice(([nan, 4.0, 3.0], [1.0, 200.0, 0.0], [1.0, -5.0, 1e9])) + [0.0] * 4)
    if choice == 2:  # script hold with param1 not 0/1 or a NaN/negative horizon
        return _command(rng, FC_COMPONENT_ID, FC_CMD_SCRIPT_HOLD,
                        rng.choice(([nan, 10.0], [1.0, nan], [1.0, -5.0], [7.0, 1.0])) + [0.0] * 5)
    if choice == 3:  # message interval of a message that does not exist
        return _command(rng, FC_COMPONENT_ID, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        [float(rng.randrange(20000, 60000)), _bad(rng), 0, 0, 0, 0, 0])
    if choice == 4:  # rotor effectiveness out of range (rotor 7, μ NaN / 5)
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_ROTOR_EFFECTIVENESS,
                        rng.choice(([7.0, 0.5, 0.0], [1.0, nan, 0.0], [0.0, 5.0, 0.0], [nan, 0.0, 0.0])) + [0.0] * 4)
    if choice == 5:  # wind beyond ±50 m/s or NaN
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_WIND, [_bad(rng), 0.0, 0.0, 0.0, 0, 0, 0])
    if choice == 6:  # gust on axis 9
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_GUST, [9.0, 0.0, 1.0, 3.0, 0, 0, 0])
    if choice == 7:  # failure injection of a unit that is not simulated
        return _command(rng, PLANT_COMPONENT_ID, mavlink.MAV_CMD_INJECT_FAILURE, [999.0, 1.0, 1.0, 0, 0, 0, 0])
    if choice == 8:  # reset at an infinite time
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_RESET, [math.inf, 0, 0, 0, 0, 0, 0])
    # a command nobody handles
    return _command(rng, FC_COMPONENT_ID, rng.randrange(40000, 50000), [_bad(rng) for _ in range(7)])


def _bad_values(rng: random.Random):
    """A valid frame whose fields are NaN, ±inf or huge."""
    choice = rng.randrange(5)
    if choice == 0:  # a setpoint of NaN/inf/huge values (refused as non-finite or out of bounds)
        values = [_bad(rng) for _ in range(11)]
        return mavlink.MAVLink_set_position_target_local_ned_message(
            rng.randrange(1 << 32), SYSTEM_ID, FC_COMPONENT_ID, mavlink.MAV_FRAME_LOCAL_NED, 0, *values)
    if choice == 1:  # a parameter set to NaN or a huge value
        name = rng.choice((b"TR_LAM_X", b"RO_K1_R", b"FC_TILT_MAX", b"NO_SUCH_PARAM", bytes(rng.randrange(65, 91) for _ in range(12))))
        return mavlink.MAVLink_param_set_message(SYSTEM_ID, FC_COMPONENT_ID, name, _bad(rng), mavlink.MAV_PARAM_TYPE_REAL32)
    if choice == 2:  # a parameter read of an index that does not exist
        return mavlink.MAVLink_param_request_read_message(SYSTEM_ID, FC_COMPONENT_ID, b"", rng.randrange(5000, 30000))
    if choice == 3:  # a heartbeat of nonsense
        return mavlink.MAVLink_heartbeat_message(rng.randrange(256), rng.randrange(256), rng.randrange(256),
                                                 rng.randrange(1 << 32), rng.randrange(256), 3)
    # a SET_MODE with a custom mode that names no mode
    return mavlink.MAVLink_set_mode_message(SYSTEM_ID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 200 << 16)


def _garbage(rng: random.Random, templates: list[bytes]) -> bytes:
    """Random bytes, or a truncated or mutated copy of a valid frame."""
    choice = rng.randrange(3)
    if choice == 0:
        n = rng.randrange(1, 300)
        data = bytearray(rng.getrandbits(8) for _ in range(n))
        if rng.random() < 0.5:
            data[0] = rng.choice((0xFD, 0xFE))
        return bytes(data)
    frame = rng.choice(templates)
    if choice == 1:
        return frame[:rng.randrange(1, len(frame))]
    data = bytearray(frame)
    for _ in range(rng.randrange(1, 5)):
        data[rng.randrange(len(data))] = rng.getrandbits(8)
    return bytes(data)


def ground_frames(seed: int, count: int) -> Iterator[bytes]:
    """`count` hostile datagrams for a ground link (module docstring), the same for a seed."""
    rng = random.Random(seed)
    codec = make_codec(STRANGER_SYSTEM_ID, STRANGER_COMPONENT_ID)
    templates = [m.pack(codec) for m in (_bad_commands(rng) for _ in range(8))] + \
                [m.pack(codec) for m in (_bad_values(rng) for _ in range(8))]
    for _ in range(count):
        kind = rng.random()
        if kind < 0.4:
            yield _garbage(rng, templates)
        elif kind < 0.7:
            yield _bad_values(rng).pack(codec)
        else:
            yield _bad_commands(rng).pack(codec)


def _plant_hijack(rng: random.Random):
    """A valid message that would fly (or spoil) the vehicle if it came from the plant's peer."""
    choice = rng.randrange(6)
    if choice == 0:  # rotors off / full / NaN, armed, for any step
        controls = rng.choice(([0.0] * 4, [1.0] * 4, [math.nan] * 4, [1.0, 0.0, 1.0, 0.0]))
        return mavlink.MAVLink_hil_actuator_controls_message(rng.randrange(1 << 40), controls + [0.0] * 12, 129, 1)
    if choice == 1:  # every rotor's effectiveness to 0, now (MAV_CMD_USER_1)
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_ROTOR_EFFECTIVENESS, [0.0, 0.0, 0.0, 0, 0, 0, 0])
    if choice == 2:  # motor 1 off (MAV_CMD_INJECT_FAILURE)
        return _command(rng, PLANT_COMPONENT_ID, mavlink.MAV_CMD_INJECT_FAILURE,
                        [mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF, 1.0, 0, 0, 0, 0])
    if choice == 3:  # a gale, and a reset
        if rng.random() < 0.5:
            return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_WIND, [40.0, 0.0, 0.0, 0.0, 0, 0, 0])
        return _command(rng, PLANT_COMPONENT_ID, SIM_CMD_RESET, [0.0] * 7)
    if choice == 4:  # a parameter: rotor 1 dead
        return mavlink.MAVLink_param_set_message(SYSTEM_ID, PLANT_COMPONENT_ID, b"SIM_MOT1_EFF", 0.0,
                                                 mavlink.MAV_PARAM_TYPE_REAL32)
    # a heartbeat, as a flight controller announces itself to become the peer
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                             mavlink.MAV_STATE_STANDBY, 3)


def plant_frames(seed: int, count: int) -> Iterator[bytes]:
    """`count` hostile datagrams for the plant's port (module docstring), the same for a seed."""
    rng = random.Random(seed)
    codec = make_codec(STRANGER_SYSTEM_ID, STRANGER_COMPONENT_ID)
    templates = [_plant_hijack(rng).pack(codec) for _ in range(8)]
    for _ in range(count):
        if rng.random() < 0.25:
            yield _garbage(rng, templates)
        else:
            yield _plant_hijack(rng).pack(codec)


def flood(targets: dict[str, tuple[str, int]], frames: int, seed: int) -> dict:
    """Send `frames` hostile datagrams to each target ("gcs"/"api": ground frames, "plant":
    plant frames), interleaved one by one, as fast as the socket takes them; read what comes
    back meanwhile (a socket per target, so replies are told apart). Returns a summary."""
    streams = {}
    for i, (name, address) in enumerate(targets.items()):
        make = plant_frames if name == "plant" else ground_frames
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind((LOOPBACK, 0))
        sock.setblocking(False)
        streams[name] = (sock, address, make(seed + 1000 * i, frames))
    sent = Counter()
    sent_bytes = Counter()
    refused_sends = Counter()
    replies = {name: Counter() for name in targets}
    reply_bytes = Counter()
    codec = make_codec(STRANGER_SYSTEM_ID, STRANGER_COMPONENT_ID)

    def read_replies(name: str, sock: socket.socket) -> None:
        while True:
            try:
                data = sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            reply_bytes[name] += len(data)
            for msg in parse_datagram(codec, data):
                replies[name][msg.get_type()] += 1

    start = time.perf_counter()
    active = dict(streams)
    n = 0
    while active:
        for name in list(active):
            sock, address, frames_left = active[name]
            data = next(frames_left, None)
            if data is None:
                del active[name]
                continue
            try:
                sock.sendto(data, address)
                sent[name] += 1
                sent_bytes[name] += len(data)
            except OSError:  # buffer full or the port gone: counted, not retried (a flood does not care)
                refused_sends[name] += 1
            n += 1
            if n % 64 == 0:
                read_replies(name, sock)
    elapsed = time.perf_counter() - start
    # The replies still on their way (an ACK for the last command read).
    selector = selectors.DefaultSelector()
    for name, (sock, _, _) in streams.items():
        selector.register(sock, selectors.EVENT_READ, name)
    quiet_until = time.monotonic() + 0.3
    while time.monotonic() < quiet_until:
        for key, _ in selector.select(timeout=0.05):
            read_replies(key.data, key.fileobj)
    for sock, _, _ in streams.values():
        sock.close()
    return {
        "seed": seed, "frames_per_target": frames, "seconds": elapsed,
        "frames_per_s": sum(sent.values()) / elapsed if elapsed > 0 else 0.0,
        "sent": dict(sent), "sent_bytes": dict(sent_bytes), "send_errors": dict(refused_sends),
        "replies": {name: dict(c) for name, c in replies.items()}, "reply_bytes": dict(reply_bytes),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Send seeded hostile MAVLink traffic (docs/security.md).")
    parser.add_argument("--gcs", type=int, help="the FC's GCS port")
    parser.add_argument("--api", type=int, help="the FC's API port")
    parser.add_argument("--plant", type=int, help="the plant's port")
    parser.add_argument("--frames", type=int, default=10_000, help="datagrams per port (default %(default)s)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--nice", type=int, default=0,
                        help="lower this sender's priority by N (a test on a loaded machine: the flood, not the "
                             "sender's share of the processor, is what is tested)")
    args = parser.parse_args(argv)
    if args.nice:
        os.nice(args.nice)
    targets = {name: (LOOPBACK, port) for name, port in (("gcs", args.gcs), ("api", args.api), ("plant", args.plant))
               if port}
    if not targets:
        parser.error("give at least one of --gcs, --api, --plant")
    json.dump(flood(targets, args.frames, args.seed), sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
