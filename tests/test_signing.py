"""MAVLink 2 signing on the FC's ground links (issue 10, item 3; docs/security.md): the key file,
refusal of unsigned and badly signed frames, replay protection (also across a restart, and
never advanced by a forged frame), SETUP_SIGNING and its first-key moment, the ground client and
MAVProxy signing against the FC. Real processes, real UDP."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

from ground.link import GROUND_COMPONENT_ID, GROUND_SYSTEM_ID
from sitl_common.mavlink_frames import pack_message
from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint, make_codec, mavlink, parse_datagram
from sitl_common.signing import (
    MAX_TIMESTAMP,
    SigningPolicy,
    frame_signature,
    passphrase_key,
    sign_frame,
    timestamp_now,
)
from sitl_common.sim_protocol import FC_COMPONENT_ID, SYSTEM_ID
from tests.support.clients import run_mavproxy_until
from tests.support.fc_peer import GcsPeer
from tests.support.processes import REPO, FcProcess, Stack

PASSPHRASE = "correct-horse-battery-staple"  # (MAVProxy takes a passphrase without spaces)
KEY = passphrase_key(PASSPHRASE)
PARAM = "MIS_TAKEOFF_ALT"  # default 2.5 m
FORCE = 21196


def _param_set(value: float) -> mavlink.MAVLink_param_set_message:
    return mavlink.MAVLink_param_set_message(SYSTEM_ID, FC_COMPONENT_ID, PARAM.encode(), value,
                                             mavlink.MAV_PARAM_TYPE_REAL32)


def _ground_codec(key: bytes | None, timestamp: int | None = None, link_id: int = 0):
    codec = make_codec(GROUND_SYSTEM_ID, GROUND_COMPONENT_ID)
    if key is not None:
        codec.signing.secret_key, codec.signing.sign_outgoing, codec.signing.link_id = key, True, link_id
        codec.signing.timestamp = timestamp_now() if timestamp is None else timestamp
    return codec


def _forged(frame: bytes, timestamp: int) -> bytes:
    """`frame` (signed) with its timestamp replaced and a signature made with the wrong key."""
    signed_part = frame[:-12] + struct.pack("<Q", timestamp)[:6]
    return signed_part + frame_signature(passphrase_key("not the key"), signed_part)


def _value(peer: GcsPeer) -> float:
    return peer.param_read(PARAM, timeout_s=3.0).param_value


def _count(peer: GcsPeer) -> int:
    return peer.param_read(PARAM, timeout_s=3.0).param_count


def _becomes(peer: GcsPeer, value: float, timeout_s: float = 5.0) -> None:
    """The parameter reads `value` (a read's answer, not an echo that may answer an older set)."""
    deadline = time.monotonic() + timeout_s
    while _value(peer) != value:
        assert time.monotonic() < deadline, f"{PARAM} did not become {value}"


def _key_file(tmp: Path) -> Path:
    path = tmp / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    return path


def test_a_forged_frame_never_advances_a_stream_and_plant_frames_are_re_signed():
    """The policy checks the signature before it records anything. pymavlink's own check
    records first: the same forged frame locks the genuine sender out there (which is why the
    FC and the ground use SigningPolicy)."""
    sender = _ground_codec(KEY)
    genuine = pack_message(_param_set(3.0), sender)
    forged = _forged(pack_message(_param_set(4.0), sender), MAX_TIMESTAMP)
    later = pack_message(_param_set(5.0), sender)

    pymavlink_own = make_codec(SYSTEM_ID, FC_COMPONENT_ID)
    pymavlink_own.signing.secret_key = KEY
    pymavlink_own.signing.allow_unsigned_callback = lambda mav, msg_id: False
    ours = make_codec(SYSTEM_ID, FC_COMPONENT_ID)
    policy = SigningPolicy(KEY)
    policy.attach(ours, 0)
    for codec in (pymavlink_own, ours):
        assert [m.get_type() for m in parse_datagram(codec, genuine)] == ["PARAM_SET"]
        assert [m.get_type() for m in parse_datagram(codec, forged)] == ["BAD_DATA"]
    assert [m.get_type() for m in parse_datagram(pymavlink_own, later)] == ["BAD_DATA"]  # locked out
    assert [m.param_value for m in parse_datagram(ours, later)] == [5.0]
    assert max(policy.streams.values()) < MAX_TIMESTAMP and policy.newest < MAX_TIMESTAMP
    assert policy.counters.bad_signature == 1
    assert [m.get_type() for m in parse_datagram(ours, later)] == ["BAD_DATA"]  # the same frame again
    assert policy.counters.replayed == 1

    # A frame routed from the plant, re-signed for a signed link: its header is kept, and a
    # receiver with the key takes it.
    plant = make_codec(SYSTEM_ID, 25)
    ack = pack_message(mavlink.MAVLink_command_ack_message(31010, 0, 0, 0, GROUND_SYSTEM_ID, GROUND_COMPONENT_ID), plant)
    receiver = _ground_codec(KEY)
    SigningPolicy(KEY).attach(receiver, 0)
    assert [m.get_type() for m in parse_datagram(receiver, ack)] == ["BAD_DATA"]  # unsigned: refused
    [msg] = parse_datagram(receiver, sign_frame(ack, KEY, 0, timestamp_now()))
    assert (msg.get_type(), msg.get_srcComponent(), msg.command) == ("COMMAND_ACK", 25, 31010)


def test_a_missing_empty_or_unreadable_key_file_stops_the_fc_at_start(tmp_path):
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    unreadable = tmp_path / "unreadable.key"
    unreadable.write_text(PASSPHRASE)
    unreadable.chmod(0)
    cases = {tmp_path / "missing.key": "does not exist", empty: "is empty", tmp_path: "cannot be read"}
    if os.geteuid() != 0:  # (root reads anything)
        cases[unreadable] = "cannot be read"
    for path, reason in cases.items():
        done = subprocess.run([sys.executable, "-m", "fc", "--no-log", "--signing-key-file", str(path)], cwd=REPO,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, done
        assert f"signing key file {path} {reason}" in done.stderr, done.stderr


def test_signed_fc_refuses_unsigned_forged_and_replayed_frames_also_after_a_restart(tmp_path):
    key_file = _key_file(tmp_path)
    store = key_file.with_name(key_file.name + ".signing-state.json")
    fc_args = ("--script-hold", "--signing-key-file", str(key_file))
    stranger = UdpEndpoint(LOOPBACK, 0)
    try:
        with Stack(tmp_path / "stack", fc_args=fc_args, gcs_signing_key=KEY) as stack:
            peer, fc = stack.gcs, stack.fc
            gcs, api = (LOOPBACK, fc.ports["gcs"]), (LOOPBACK, fc.ports["api"])
            assert _value(peer) == 2.5  # the signed peer is answered (and takes the FC's signed frames)
            assert peer.signing.counters.total == 0

            # Unsigned: a command and a parameter set from a stranger without the key.
            cursor = peer.mark()
            unsigned = _ground_codec(None)
            stranger.send(pack_message(_param_set(7.0), unsigned), gcs)
            stranger.send(pack_message(_param_set(7.0), unsigned), api)
            stranger.send(pack_message(mavlink.MAVLink_command_long_message(
                SYSTEM_ID, FC_COMPONENT_ID, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, FORCE, 0, 0, 0, 0, 0),
                unsigned), gcs)
            text, _ = peer.wait_statustext("frames refused", 5.0, since=cursor)
            assert _value(peer) == 2.5
            assert not peer.heartbeat_now().base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

            # Forged: the peer's own stream, a wrong signature, the largest timestamp. Nothing
            # advances; the genuine sender's next frame is taken.
            with peer._send_lock:
                template = pack_message(_param_set(8.0), peer.codec)
            stranger.send(_forged(template, MAX_TIMESTAMP), gcs)
            stranger.send(_forged(template, MAX_TIMESTAMP), api)
            assert _value(peer) == 2.5
            peer.send(_param_set(3.0))
            _becomes(peer, 3.0)  # not locked out

            # Replay: a genuine frame captured on the wire, sent again after a newer one.
            with peer._send_lock:
                captured = pack_message(_param_set(4.0), peer.codec)
            peer.send_datagrams([captured])
            _becomes(peer, 4.0)
            peer.send(_param_set(3.5))
            _becomes(peer, 3.5)
            stranger.send(captured, gcs)
            stranger.send(captured, api)  # (the other link shares the streams)
            assert _value(peer) == 3.5

            fc.terminate()
            stored = json.loads(store.read_text())
            assert (store.stat().st_mode & 0o777) == 0o600
            stamps = stored["streams"].values()
            assert stamps and max(stamps) < timestamp_now() + 100_000  # the forged timestamp was never stored

            # Restart: a new FC with the same key file; the frame captured before is refused.
            peer2 = GcsPeer(KEY)
            try:
                (tmp_path / "fc2").mkdir()
                fc2 = FcProcess(tmp_path / "fc2", stack.plant.port, peer2.port, 0, *fc_args)
                try:
                    peer2.connect(30.0)
                    assert _value(peer2) == 2.5
                    cursor = peer2.mark()
                    stranger.send(captured, (LOOPBACK, fc2.ports["gcs"]))
                    peer2.wait_statustext("1 frames refused", 5.0, since=cursor)
                    assert _value(peer2) == 2.5
                    peer2.send(_param_set(6.0))
                    _becomes(peer2, 6.0)
                finally:
                    fc2.terminate()
            finally:
                peer2.close()
        assert "replayed" in text or "unsigned" in text
    finally:
        stranger.close()


def test_setup_signing_sets_the_first_key_disarmed_only_and_the_store_keeps_it(tmp_path):
    store = tmp_path / "store.json"
    fc_args = ("--script-hold", "--signing-store", str(store))
    with Stack(tmp_path / "stack", fc_args=fc_args) as stack:
        peer = stack.gcs  # no key: signing is off, everything is taken
        assert _value(peer) == 2.5
        # The first key, unsigned, disarmed: accepted.
        cursor = peer.mark()
        peer.send(mavlink.MAVLink_setup_signing_message(SYSTEM_ID, FC_COMPONENT_ID, list(KEY), timestamp_now()))
        peer.wait_statustext("MAVLink signing on", 5.0, since=cursor)
        cursor = peer.mark()
        peer.send(_param_set(9.0))  # unsigned now: refused
        peer.wait_statustext("frames refused", 5.0, since=cursor)
        peer.close()

        signed = GcsPeer(KEY)
        try:
            signed.fc_address = (LOOPBACK, stack.fc.ports["gcs"])
            assert _value(signed) == 2.5
            signed.horizon_ms = -1  # (the FC's clock is held before step 0)
            signed.advance(1.0)
            assert signed.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
            # Armed: even a signed SETUP_SIGNING is refused (and turning signing off too).
            cursor = signed.mark()
            signed.send(mavlink.MAVLink_setup_signing_message(SYSTEM_ID, FC_COMPONENT_ID, [0] * 32, 0))
            signed.wait_statustext("SETUP_SIGNING refused: not while armed", 5.0, since=cursor)
            assert signed.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
            assert _value(signed) == 2.5
        finally:
            signed.close()
        stack.fc.terminate()
        assert json.loads(store.read_text())["key"] == KEY.hex()

        # A restart with the same store starts signed.
        peer2, signed2 = GcsPeer(), None
        try:
            (tmp_path / "fc2").mkdir()
            fc2 = FcProcess(tmp_path / "fc2", stack.plant.port, peer2.port, 0, *fc_args)
            try:
                peer2.connect(30.0)  # (its heartbeat is signed: a keyless client still sees it)
                cursor = peer2.mark()
                peer2.send(_param_set(9.0))
                peer2.wait_statustext("frames refused", 5.0, since=cursor)
                signed2 = GcsPeer(KEY)
                signed2.fc_address = (LOOPBACK, fc2.ports["gcs"])
                assert _value(signed2) == 2.5
            finally:
                fc2.terminate()
        finally:
            peer2.close()
            if signed2 is not None:
                signed2.close()


def test_mavproxy_signs_against_a_signed_fc(tmp_path):
    """MAVProxy's `signing key PASSPHRASE` (its signing module, loaded by default) against an
    FC started with that passphrase: its parameter download, which the FC answers only when
    signed, completes."""
    key_file = _key_file(tmp_path)
    with Stack(tmp_path / "stack", fc_args=("--script-hold", "--signing-key-file", str(key_file)),
               gcs_signing_key=KEY) as stack:
        expected = _count(stack.gcs)  # (the FC's table: the built-in one and what controllers registered)
        output = run_mavproxy_until(tmp_path, stack.fc.ports["gcs"], f"Received {expected} parameters", "--nowait",
                                    f"--cmd=signing key {PASSPHRASE}")
        assert "Setup signing key" in output
        assert stack.fc.alive()
