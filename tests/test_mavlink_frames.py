"""sitl_common.mavlink_frames against pymavlink, byte for byte: frames, sequence numbers,
truncation, decoding of clean, mixed and damaged datagrams — and every fast path built on it
(the plant's sensor datagram and answer decoding, the FC's sensor and setpoint decoding and its
answer, the ground's setpoint stream) against the pymavlink path it replaces."""

from __future__ import annotations

import io
import math
import random

import numpy as np
import pytest

from sitl_common.mavlink_frames import FrameDecoder, FrameEncoder, MessageLayout, pack_message
from sitl_common.mavlink_io import make_codec, mavlink, parse_datagram

NAN21 = [math.nan] * 21
CLASSES = (
    mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_odometry_message, mavlink.MAVLink_raw_rpm_message,
    mavlink.MAVLink_hil_gps_message, mavlink.MAVLink_hil_state_quaternion_message,
    mavlink.MAVLink_hil_actuator_controls_message, mavlink.MAVLink_set_position_target_local_ned_message,
)
LAYOUTS = [MessageLayout(c) for c in CLASSES]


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
    return mavlink.MAVLink(sink, srcSystem=system_id, srcComponent=component_id), sink


def random_message(rng: random.Random, cls: type):
    """A message of `cls` with random field values of their wire types (integers below 2**53:
    time stamps, the only 64-bit fields, are float64 slots in the fast paths)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.lengths))

    def one(t: str):
        if t == "float":
            return rng.choice([0.0, -0.0, 1.0, rng.uniform(-1e4, 1e4), rng.uniform(-1e-6, 1e-6), math.nan])
        if t.startswith("uint"):
            return rng.choice([0, rng.randrange(1 << min(53, int(t[4:-2])))])
        if t.startswith("int"):
            bits = min(53, int(t[3:-2]))
            return rng.randrange(-(1 << (bits - 1)), 1 << (bits - 1))
        raise AssertionError(t)

    args = []
    for name, t in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        args.append([one(t) for _ in range(n)] if n > 1 else one(t))
    return cls(*args)


def test_frames_and_sequence_match_pymavlink_send_byte_for_byte():
    rng = random.Random(1)
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    encoders = {layout.msg_class: FrameEncoder([layout], [range(layout.slots)]) for layout in LAYOUTS}
    ours = []
    for _ in range(60):  # > 256 frames: the sequence number wraps
        for layout in LAYOUTS:
            msg = random_message(rng, layout.msg_class)
            ref.send(msg)
            ours.append(encoders[layout.msg_class].encode(fast, np.array(layout.values_of(msg))))
    assert len(ours) > 300
    assert ours == sink.frames
    assert [frame[4] for frame in ours] == [i % 256 for i in range(len(ours))]
    assert (fast.seq, fast.total_packets_sent, fast.total_bytes_sent) == (
        ref.seq, ref.total_packets_sent, ref.total_bytes_sent)


def test_trailing_zeros_are_truncated_as_mavlink2_requires():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    layout = MessageLayout(mavlink.MAVLink_raw_rpm_message)
    encoder = FrameEncoder([layout], [range(layout.slots)])
    for msg in (mavlink.MAVLink_raw_rpm_message(0, 0.0), mavlink.MAVLink_raw_rpm_message(3, 0.0)):
        ref.send(msg)
        assert encoder.encode(fast, np.array(layout.values_of(msg))) == sink.frames[-1]
    assert sink.frames[0][1] == 1  # all-zero payload: one byte kept
    assert sink.frames[1][1] == 5  # frequency 0.0, index 3


def test_several_messages_from_one_source_and_a_plan():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    rpm = MessageLayout(mavlink.MAVLink_raw_rpm_message)
    # source: frequencies 0..3 at slots 0..3, the indices at 4..7
    encoder = FrameEncoder([rpm] * 4, [[i, 4 + i] for i in range(4)])
    source = np.array([10.5, 0.0, -3.25, 7.0, 0, 1, 2, 3], dtype=float)
    frames = encoder.encode(fast, source, encoder.plan([True, False, True, True]))
    for i in (0, 2, 3):
        ref.send(mavlink.MAVLink_raw_rpm_message(i, source[i]))
    assert frames == b"".join(sink.frames)


def test_pack_message_shares_the_sequence_and_signing_is_refused():
    ref, sink = reference_codec()
    fast = make_codec(1, 25)
    layout = MessageLayout(mavlink.MAVLink_raw_rpm_message)
    encoder = FrameEncoder([layout], [range(layout.slots)])
    ack = mavlink.MAVLink_command_ack_message(31010, 0, 0, 100, 255, 190)
    rpm = mavlink.MAVLink_raw_rpm_message(1, 6765.5)
    ours = [pack_message(ack, fast), encoder.encode(fast, np.array(layout.values_of(rpm))), pack_message(ack, fast)]
    for msg in (ack, rpm, ack):
        ref.send(msg)
    assert ours == sink.frames
    assert [f[4] for f in ours] == [0, 1, 2]
    fast.signing.secret_key = bytes(32)
    fast.signing.sign_outgoing = True
    with pytest.raises(ValueError, match="sign"):
        encoder.encode(fast, np.array(layout.values_of(rpm)))


def _pymavlink_values(data: bytes, decoder: FrameDecoder) -> dict[int, list[list[float]]]:
    """What pymavlink decodes of `data`, per known kind, as wire-order value lists."""
    out: dict[int, list[list[float]]] = {}
    names = [layout.name for layout in decoder.layouts]
    for msg in parse_datagram(make_codec(9, 9), data):
        if msg.get_type() in names:
            k = names.index(msg.get_type())
            out.setdefault(k, []).append(decoder.layouts[k].values_of(msg))
    return out


def test_decoding_matches_pymavlink_on_clean_mixed_and_damaged_datagrams():
    rng = random.Random(2)
    sender = make_codec(1, 1)
    rows = [1, 1, 4, 1, 1, 1, 300]
    decoder = FrameDecoder(LAYOUTS, rows)
    others = (mavlink.MAVLink_statustext_message(4, b"hello", 0, 0),
              mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190))
    for trial in range(600):
        messages = [random_message(rng, rng.choice(CLASSES)) for _ in range(rng.randrange(1, 8))]
        if trial % 3 == 0:
            messages.insert(rng.randrange(len(messages) + 1), rng.choice(others))
        data = b"".join(pack_message(m, sender) for m in messages)
        damaged = trial % 4 == 0
        if damaged:
            i = rng.randrange(len(data))
            data = data[:i] + bytes([data[i] ^ 0x55]) + data[i + 1:]
        known = decoder.decode(data)
        fast = {k: [list(decoder.values[decoder.bases[k] + r * decoder.layouts[k].slots:
                                        decoder.bases[k] + (r + 1) * decoder.layouts[k].slots])
                    for r in range(int(decoder.counts[k]))] for k in range(len(LAYOUTS))}
        assert known == sum(len(v) for v in fast.values())
        # Everything the fast path took, plus what pymavlink finds in the rest, is what
        # pymavlink finds in the whole datagram (for a clean one); a damaged one never yields a
        # frame pymavlink would not also decode.
        rest = _pymavlink_values(decoder.others, decoder)
        whole = _pymavlink_values(data, decoder)
        for k in range(len(LAYOUTS)):
            combined = fast[k] + rest.get(k, [])
            expected = whole.get(k, [])
            if damaged:
                for values in fast[k]:
                    assert any(np.array_equal(values, e, equal_nan=True) for e in expected)
            else:
                assert len(combined) == len(expected)
                assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(combined, expected))


def test_decoder_leaves_signed_cut_and_garbage_data_to_pymavlink():
    layout = MessageLayout(mavlink.MAVLink_hil_actuator_controls_message)
    decoder = FrameDecoder([layout], [1])
    sender = make_codec(1, 1)
    msg = mavlink.MAVLink_hil_actuator_controls_message(2000, [0.5] * 16, 129, 1)
    frame = pack_message(msg, sender)
    assert decoder.decode(frame) == 1 and decoder.others == b""
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 1])
    assert decoder.decode(bad_crc) == 0 and decoder.others == bad_crc
    assert decoder.decode(frame + frame) == 1 and decoder.others == frame  # one row: the second is pymavlink's
    assert decoder.decode(frame[:-3]) == 0 and decoder.others == frame[:-3]
    signed = make_codec(1, 1)
    signed.signing.secret_key = bytes(32)
    signed.signing.sign_outgoing = True
    signed_frame = pack_message(msg, signed)
    assert decoder.decode(signed_frame) == 0 and decoder.others == signed_frame
    assert decoder.decode(b"\xfd" * 20) == 0
    assert decoder.decode(b"") == 0 and decoder.others == b""


def test_a_datagram_of_many_other_frames_never_overruns_the_span_table():
    sender = make_codec(1, 1)
    text = b"".join(pack_message(mavlink.MAVLink_statustext_message(6, b"x", 0, 0), sender) for _ in range(2000))
    decoder = FrameDecoder([MessageLayout(mavlink.MAVLink_raw_rpm_message)], [4])
    assert decoder.decode(text) == 0
    assert decoder.others == text


# ---------------------------------------------------------------- the fast paths built on it


def _old_sensor_frames(bridge, sim, codec) -> bytes:
    """The plant's sensor datagram as pymavlink packs it (what the bridge sent before it was
    encoded by FrameEncoder)."""
    from plant_sitl.bridge import mavlink_bridge as mb

    r = sim.readings
    v = r.row.tolist()
    t = sim.time_us
    a, g, m = mb.READING_ACCEL, mb.READING_GYRO, mb.READING_MAG
    msgs = [mavlink.MAVLink_hil_sensor_message(
        t, v[a], v[a + 1], v[a + 2], v[g], v[g + 1], v[g + 2], v[m], v[m + 1], v[m + 2], v[mb.READING_PRESSURE], 0.0,
        v[mb.READING_PRESSURE_ALT], v[mb.READING_TEMPERATURE], mb.HIL_SENSOR_FIELDS, 0)]
    if r.odometry_due:
        o = v[mb.READING_ODO_POS:mb.READING_ODO_RATE + 3]
        msgs.append(mavlink.MAVLink_odometry_message(
            t, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, o[0], o[1], o[2], o[3:7], o[7], o[8], o[9],
            o[10], o[11], o[12], NAN21, NAN21, 0, mavlink.MAV_ESTIMATOR_TYPE_MOCAP, 100))
    for i in range(4):
        msgs.append(mavlink.MAVLink_raw_rpm_message(i, v[mb.READING_RPM + i] * 60.0 / mb._TWO_PI))
    source = bridge.source
    if bridge.included[6]:  # (computed in Python by the bridge, at 10 Hz)
        msgs.append(mb.HIL_GPS.message(source[mb._S_GPS:mb._S_GPS + mb.HIL_GPS.slots]))
    if bridge.included[7]:
        msgs.append(mb.HIL_STATE_QUATERNION.message(source[mb._S_TRUTH:mb._S_TRUTH + mb.HIL_STATE_QUATERNION.slots]))
    return b"".join(pack_message(m, codec) for m in msgs)


def test_the_plant_sensor_datagram_is_what_pymavlink_packs():
    from plant_sitl.bridge.mavlink_bridge import PlantBridge
    from plant_sitl.config import PlantConfig, StartConfig
    from plant_sitl.sensors.config import ImuConfig, SensorConfig
    from plant_sitl.simulator import Simulator

    config = PlantConfig(start=StartConfig(in_air=True, position_ned_m=(1.0, -2.0, -3.0)),
                         sensors=SensorConfig(imu=ImuConfig(accel_noise_m_s2=0.05, gyro_noise_rad_s=0.01)))
    sim = Simulator(config)
    bridge = PlantBridge(sim, lambda level, text: None)
    reference = make_codec(bridge.codec.srcSystem, bridge.codec.srcComponent)
    for step in range(120):  # GPS every 50th step, ground truth every 10th
        sim.set_actuators([0.45, 0.46, 0.44, 0.45], True)
        data = bridge.sensor_datagram()
        assert data == _old_sensor_frames(bridge, sim, reference), f"step {step}"
        sim.step()


def test_the_rpm_conversion_inlined_by_the_plant_is_sim_protocols():
    from plant_sitl.bridge.mavlink_bridge import _TWO_PI
    from sitl_common.sim_protocol import rpm_from_rad_s

    rng = random.Random(6)
    for speed in [0.0, 300.0, 708.4846323202252, 1200.0] + [rng.uniform(0, 1300) for _ in range(1000)]:
        assert speed * 60.0 / _TWO_PI == rpm_from_rad_s(speed)


def test_the_plant_applies_an_answer_as_the_pymavlink_path_does():
    from plant_sitl.bridge.mavlink_bridge import PlantBridge
    from plant_sitl.config import PlantConfig
    from plant_sitl.simulator import Simulator

    rng = random.Random(7)
    fc = make_codec(1, 1)
    for _ in range(300):
        fast_sim, slow_sim = Simulator(PlantConfig()), Simulator(PlantConfig())
        fast, slow = PlantBridge(fast_sim, lambda *a: None), PlantBridge(slow_sim, lambda *a: None)
        controls = [rng.choice([rng.random(), 0.0, 1.0, -0.1, 1.2, math.nan]) for _ in range(4)]
        mode = rng.choice([129, 1])
        time_us = rng.choice([0, 2000])
        data = pack_message(mavlink.MAVLink_hil_actuator_controls_message(time_us, controls + [0.0] * 12, mode, 1), fc)
        applied = fast.lockstep_answer(data, 2000)
        commands = slow.handle_datagram(data).actuators
        expected = [c for c in commands if c.time_usec == 2000]
        if applied:
            assert len(expected) == 1 and expected[0].armed
            slow_sim.set_actuators(expected[0].controls, True)
            assert np.array_equal(fast_sim.rotor_command_rad_s, slow_sim.rotor_command_rad_s)
            assert fast_sim.armed
        else:  # not the simple case: nothing changed, the general path decides
            assert np.all(fast_sim.rotor_command_rad_s == 0.0) and not fast_sim.armed
            assert not (expected and expected[0].armed and all(0.0 <= c <= 1.0 for c in controls))


def test_the_fc_reads_a_sensor_datagram_as_the_pymavlink_path_does():
    from fc.estimation.estimator import Estimator
    from fc.links.plant_link import PlantLink
    from plant_sitl.bridge.mavlink_bridge import PlantBridge
    from plant_sitl.config import PlantConfig, StartConfig
    from plant_sitl.simulator import Simulator

    sim = Simulator(PlantConfig(start=StartConfig(in_air=True, position_ned_m=(0.5, 0.25, -2.0), yaw_deg=30.0)))
    bridge = PlantBridge(sim, lambda *a: None)
    fast, slow = Estimator(), Estimator()
    link = PlantLink(("127.0.0.1", 9), fast, 1, 1)
    slow_link = PlantLink(("127.0.0.1", 9), slow, 1, 1)
    for step in range(150):
        sim.set_actuators([0.46, 0.44, 0.47, 0.43], True)
        data = bridge.sensor_datagram()
        traffic = link.handle(data)
        slow_traffic = slow_link._handle_messages(type(traffic)(), data)
        assert traffic.new_step_us == slow_traffic.new_step_us == sim.time_us
        assert np.array_equal(fast.estimate.values, slow.estimate.values), f"step {step}"
        for name in ("time_us", "last_imu_us", "last_odometry_us", "last_rpm_us", "last_gps_us", "gps_fix_type",
                     "lat_deg", "lon_deg", "alt_amsl_m"):
            assert getattr(fast.estimate, name) == getattr(slow.estimate, name), name
        link.answered_us = slow_link.answered_us = sim.time_us
        assert link.handle(data).repeated_step  # the same step again: not a new one
        sim.step()


def test_the_ground_setpoint_stream_is_what_pymavlink_packs():
    from ground.session import SetpointStream, setpoint_message
    from ground.trajectories import Spiral

    trajectory = Spiral()
    times = [k * 0.002 for k in range(237)]
    references = np.empty((len(times), 12))
    samples = [trajectory.sample(t) for t in times]
    for row, s in zip(references, samples):
        row[0:3], row[3:6], row[6:9] = s.position_ned_m, s.velocity_ned_m_s, s.accel_ned_m_s2
        row[9:12] = s.yaw_rad, s.yaw_rate_rad_s, s.yaw_accel_rad_s2
    fast, slow = make_codec(255, 190), make_codec(255, 190)
    datagrams = SetpointStream().datagrams(fast, times, references)
    assert len(datagrams) == 3
    assert b"".join(datagrams) == b"".join(pack_message(setpoint_message(t, s), slow) for t, s in zip(times, samples))


def test_the_fc_takes_a_setpoint_datagram_as_it_takes_each_setpoint():
    from fc.estimation.estimator import Estimator
    from fc.links.udp_link import Link, LinkConfig, MavlinkPort
    from fc.params.store import ParameterStore
    from fc.vehicle.vehicle import Vehicle

    rng = random.Random(8)
    ground = make_codec(255, 190)
    msgs = []
    for k in range(150):
        mask = 0 if k % 3 else rng.choice([0, 2552, 2503, 3072, 0b111111111, 2048 | 512])
        values = [rng.uniform(-5, 5) for _ in range(11)]
        if k % 17 == 0:
            values[rng.randrange(11)] = math.nan
        msgs.append(mavlink.MAVLink_set_position_target_local_ned_message(
            1000 + 2 * k, 1, 1, rng.choice([1, 1, 1, 8]), mask, *values))
    data = b"".join(m.pack(ground) for m in msgs)
    port = MavlinkPort(Link(LinkConfig("gcs", 0, None)), 1, 1)
    try:
        rows = port.setpoint_rows(data)
        assert rows is not None and rows.shape[0] == len(msgs)
        fast, slow = (Vehicle(ParameterStore(), Estimator(), 700.0) for _ in range(2))
        for v in (fast, slow):
            v.session_horizon_us = 10**9  # scripted: time_boot_ms is the apply time
        fast.setpoints(rows, 500_000)
        for msg in parse_datagram(make_codec(1, 1), data):
            slow.handle(msg, 500_000, "gcs")
        assert fast.rejected_setpoints == slow.rejected_setpoints > 0
        a, b = fast.commander.timeline, slow.commander.timeline
        assert a.pending == b.pending
        for (ta, qa, sa), (tb, qb, sb) in zip(a.pending_entries(), b.pending_entries()):
            assert (ta, qa, sa.kind, sa.type_mask, sa.frame, sa.time_boot_ms) == (tb, qb, sb.kind, sb.type_mask, sb.frame,
                                                                                 sb.time_boot_ms)
            assert np.array_equal(sa.block, sb.block, equal_nan=True)
            assert np.array_equal([sa.yaw_rad, sa.yaw_rate_rad_s], [sb.yaw_rad, sb.yaw_rate_rad_s], equal_nan=True)
        # A datagram of nothing but in-order full-state setpoints: the one-copy bulk path.
        plain = b"".join(mavlink.MAVLink_set_position_target_local_ned_message(
            2000 + 2 * k, 1, 1, 1, 0, *[rng.uniform(-5, 5) for _ in range(11)]).pack(ground) for k in range(40))
        before = a.pending
        fast.setpoints(port.setpoint_rows(plain), 600_000)
        for msg in parse_datagram(make_codec(1, 1), plain):
            slow.handle(msg, 600_000, "gcs")
        assert a.pending == b.pending == before + 40
        for (ta, qa, sa), (tb, qb, sb) in zip(a.pending_entries(), b.pending_entries()):
            assert (ta, qa, sa.kind, sa.time_boot_ms) == (tb, qb, sb.kind, sb.time_boot_ms)
            assert np.array_equal(np.append(sa.block, [sa.yaw_rad, sa.yaw_rate_rad_s]),
                                  np.append(sb.block, [sb.yaw_rad, sb.yaw_rate_rad_s]), equal_nan=True)
        assert a.last_receive_us == b.last_receive_us == 600_000
        assert port.setpoint_rows(data + pack_message(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), ground)) is None
        other_target = mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 25, 1, 0, *([0.0] * 11))
        assert port.setpoint_rows(other_target.pack(ground)) is None  # for the plant: routed, not ours
    finally:
        port.link.close()
