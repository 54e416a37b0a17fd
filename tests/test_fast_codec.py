"""sitl_common.fast_codec against pymavlink, byte for byte (frames, sequence numbers, signing,
truncation, decoding) — and the plant's per-step messages encoded through it."""

from __future__ import annotations

import io
import math
import random

import pytest

from sitl_common.fast_codec import FastMessage, fast_decode_allowed, note_received, pack_message
from sitl_common.mavlink_io import make_codec, mavlink

NAN21 = [math.nan] * 21


class Sink(io.RawIOBase):
    """File object for pymavlink's `send`: collects the frames it writes."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data) -> int:  # type: ignore[override]
        self.frames.append(bytes(data))
        return len(data)


def reference_codec(system_id: int = 1, component_id: int = 25):
    """A pymavlink codec whose `send` records frames (and advances seq, as `send` does)."""
    sink = Sink()
    codec = mavlink.MAVLink(sink, srcSystem=system_id, srcComponent=component_id)
    return codec, sink


def random_messages(rng: random.Random):
    f = lambda: rng.choice([0.0, -0.0, 1.0, rng.uniform(-1e4, 1e4), rng.uniform(-1e-6, 1e-6)])  # noqa: E731
    t = rng.choice([0, 1, rng.randrange(1 << 40)])
    yield mavlink.MAVLink_hil_sensor_message(
        t, *[f() for _ in range(13)], rng.choice([0, 0x1BFF]), rng.choice([0, 1]))
    yield mavlink.MAVLink_odometry_message(
        t, 1, 12, f(), f(), f(), [f() for _ in range(4)], f(), f(), f(), f(), f(), f(),
        NAN21, NAN21, 0, 6, rng.choice([0, 100]))
    yield mavlink.MAVLink_raw_rpm_message(rng.randrange(4), f())
    yield mavlink.MAVLink_hil_gps_message(
        t, 3, rng.randrange(-900_000_000, 900_000_000), rng.randrange(-1_800_000_000, 1_800_000_000),
        rng.randrange(-10_000, 10_000_000), 30, 40, rng.randrange(65536), rng.randrange(-32767, 32767),
        rng.randrange(-32767, 32767), rng.randrange(-32767, 32767), rng.choice([65535, 1234]), 12, 0, 0)
    yield mavlink.MAVLink_hil_state_quaternion_message(
        t, [f() for _ in range(4)], f(), f(), f(), 473977420, 85455940, 492000,
        rng.randrange(-32767, 32767), 0, 5, 0, 0, 0, 0, rng.randrange(-32767, 32767))
    yield mavlink.MAVLink_hil_actuator_controls_message(
        t, [rng.random() for _ in range(4)] + [0.0] * 12, rng.choice([1, 129]), rng.choice([0, 1]))


def test_frames_and_sequence_match_pymavlink_send_byte_for_byte():
    rng = random.Random(1)
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    packers: dict[type, FastMessage] = {}
    ours = []
    for _ in range(70):  # > 256 frames: the sequence number wraps
        for msg in random_messages(rng):
            packer = packers.setdefault(type(msg), FastMessage(type(msg)))
            ref.send(msg)
            ours.append(packer.pack(fast, *packer.values_of(msg)))
    assert len(ours) > 300
    assert ours == sink.frames
    assert [frame[4] for frame in ours] == [i % 256 for i in range(len(ours))]
    assert (fast.seq, fast.total_packets_sent, fast.total_bytes_sent) == (
        ref.seq, ref.total_packets_sent, ref.total_bytes_sent)


def test_trailing_zeros_are_truncated_as_mavlink2_requires():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    packer = FastMessage(mavlink.MAVLink_raw_rpm_message)
    for msg in (mavlink.MAVLink_raw_rpm_message(0, 0.0), mavlink.MAVLink_raw_rpm_message(3, 0.0)):
        ref.send(msg)
        frame = packer.pack(fast, *packer.values_of(msg))
        assert frame == sink.frames[-1]
    assert sink.frames[0][1] == 1  # all-zero payload: one byte kept
    assert sink.frames[1][1] == 5  # frequency 0.0, index 3


def test_fixed_fields_pack_the_same_frames():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    packer = FastMessage(mavlink.MAVLink_odometry_message, fixed={
        "frame_id": 1, "child_frame_id": 12, "pose_covariance": NAN21, "velocity_covariance": NAN21,
        "reset_counter": 0, "estimator_type": 6, "quality": 100})
    assert packer.variable_fields == (
        "time_usec", "x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed")
    rng = random.Random(2)
    for _ in range(20):
        msg = next(m for m in random_messages(rng) if m.get_type() == "ODOMETRY")
        msg.quality = 100
        ref.send(msg)
        assert packer.pack(fast, *packer.values_of(msg)) == sink.frames[-1]
    with pytest.raises(ValueError):
        FastMessage(mavlink.MAVLink_odometry_message, fixed={"no_such_field": 0})


def test_pack_message_shares_the_sequence():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    packer = FastMessage(mavlink.MAVLink_raw_rpm_message)
    ack = mavlink.MAVLink_command_ack_message(31010, 0, 0, 100, 255, 190)
    rpm = mavlink.MAVLink_raw_rpm_message(1, 6765.5)
    ours = [pack_message(ack, fast), packer.pack(fast, *packer.values_of(rpm)), pack_message(ack, fast)]
    for msg in (ack, rpm, ack):
        ref.send(msg)
    assert ours == sink.frames
    assert [f[4] for f in ours] == [0, 1, 2]


def test_signed_frames_match_pymavlink():
    key = bytes(range(32))
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    for codec in (ref, fast):
        codec.signing.secret_key = key
        codec.signing.sign_outgoing = True
        codec.signing.link_id = 3
        codec.signing.timestamp = 123456789
    packer = FastMessage(mavlink.MAVLink_hil_sensor_message)
    for msg in list(random_messages(random.Random(3)))[:1] * 3:
        ref.send(msg)
        assert packer.pack(fast, *packer.values_of(msg)) == sink.frames[-1]
    assert fast.signing.timestamp == ref.signing.timestamp == 123456792
    assert sink.frames[-1][2] == mavlink.MAVLINK_IFLAG_SIGNED


def test_unpack_frame_matches_pymavlink_decode():
    rng = random.Random(4)
    sender = make_codec(1, 1)
    receiver = make_codec(1, 25)
    packer = FastMessage(mavlink.MAVLink_hil_actuator_controls_message)
    for _ in range(200):
        msg = next(m for m in random_messages(rng) if m.get_type() == "HIL_ACTUATOR_CONTROLS")
        frame = pack_message(msg, sender)
        values = packer.unpack_frame(frame)
        (decoded,) = receiver.parse_buffer(frame)
        assert values is not None
        assert values == packer.values_of(decoded)
        assert (values[0], list(values[2:18]), values[18], values[1]) == (
            decoded.time_usec, decoded.controls, decoded.mode, decoded.flags)


def test_unpack_frame_refuses_what_it_does_not_handle():
    sender = make_codec(1, 1)
    packer = FastMessage(mavlink.MAVLink_hil_actuator_controls_message)
    msg = mavlink.MAVLink_hil_actuator_controls_message(2000, [0.5] * 16, 129, 1)
    frame = pack_message(msg, sender)
    assert packer.unpack_frame(frame) is not None
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 1])
    assert packer.unpack_frame(bad_crc) is None
    assert packer.unpack_frame(frame + frame) is None  # two frames: pymavlink's job
    assert packer.unpack_frame(frame[:-3]) is None  # truncated
    other = pack_message(mavlink.MAVLink_raw_rpm_message(1, 2.0), sender)
    assert packer.unpack_frame(other) is None
    signed_codec = make_codec(1, 1)
    signed_codec.signing.secret_key = bytes(32)
    signed_codec.signing.sign_outgoing = True
    assert packer.unpack_frame(pack_message(msg, signed_codec)) is None
    assert packer.unpack_frame(b"") is None and packer.unpack_frame(b"\xfd" * 20) is None


def test_codec_state_after_the_fast_path_is_what_parse_buffer_leaves():
    sender = make_codec(1, 1)
    frame = pack_message(mavlink.MAVLink_hil_actuator_controls_message(4000, [0.25] * 16, 129, 1), sender)
    a, b = make_codec(1, 25), make_codec(1, 25)
    for _ in range(3):
        a.parse_buffer(frame)
        assert fast_decode_allowed(b)
        note_received(b, len(frame))
    fields = ("total_bytes_received", "total_packets_received", "have_prefix_error", "expected_length", "buf_index")
    assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
    assert bytes(a.buf) == bytes(b.buf) == b""
    # Half a frame buffered by pymavlink: the next datagram must go through pymavlink too.
    a.parse_buffer(frame[:7])
    assert not fast_decode_allowed(a)


def test_json_template_writes_what_the_log_wrote_from_pymavlink_messages():
    import json

    from plant_sitl.log import _fields
    from sitl_common.mcap_log import _replace_non_finite

    encoder = json.JSONEncoder(separators=(",", ":"), allow_nan=False)
    rng = random.Random(5)
    odometry = FastMessage(mavlink.MAVLink_odometry_message, fixed={
        "frame_id": 1, "child_frame_id": 12, "pose_covariance": NAN21, "velocity_covariance": NAN21,
        "reset_counter": 0, "estimator_type": 6, "quality": 100})
    for _ in range(30):
        for msg in random_messages(rng):
            packer = odometry if msg.get_type() == "ODOMETRY" else FastMessage(type(msg))
            if msg.get_type() == "ODOMETRY":
                msg.quality = 100
            expected = encoder.encode(_replace_non_finite(_fields(msg)))
            assert packer.json_template().format(packer.values_of(msg)) == expected


def test_the_bridge_inlines_rpm_from_rad_s_exactly():
    from plant_sitl.bridge.mavlink_bridge import _TWO_PI
    from sitl_common.sim_protocol import rpm_from_rad_s

    rng = random.Random(6)
    for speed in [0.0, 300.0, 708.4846323202252, 1200.0] + [rng.uniform(0, 1300) for _ in range(1000)]:
        assert speed * 60.0 / _TWO_PI == rpm_from_rad_s(speed)
