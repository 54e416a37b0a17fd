"""The FC's side of the simulator protocol (docs/protocol.md): decode the plant's sensor
datagrams into the estimator, answer each step exactly once (and re-send the same answer when
the plant re-sends a step), and carry simulation-control traffic both ways.

Speed: the per-step frames (HIL_SENSOR, ODOMETRY, RAW_RPM, HIL_GPS, HIL_STATE_QUATERNION) are
decoded by `sitl_common.mavlink_frames` in one compiled call and go straight into the estimate;
anything else in a datagram (ACKs, STATUSTEXT, PARAM_VALUE, a signed or malformed frame) is
handed to pymavlink. The answer, HIL_ACTUATOR_CONTROLS, is encoded the same way.

One plant: the link takes datagrams only from its plant's address (`address`, the host as an
IPv4 address so it compares equal to a sender's); the FC's loop drops anything else unread and
counts it here (`note_stranger`; docs/security.md).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field

import numpy as np

from fc.estimation.estimator import GRAVITY_NED_M_S2, Estimator, SensorFields, ingest_kernel
from fc.jit import jit
from sitl_common.mavlink_frames import FrameDecoder, FrameEncoder, decode_frames_kernel, note_received, pack_message
from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink, parse_datagram
from sitl_common.sim_protocol import (
    ARMED_MODE_FLAG,
    HIL_ACTUATOR_CONTROLS,
    HIL_GPS,
    HIL_MODE_FLAG,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    LOCKSTEP_FLAG,
    ODOMETRY,
    RAW_RPM,
    rad_s_from_rpm,
)

# Kinds the fast decoder knows, with how many of each one datagram may carry.
_KINDS = ((HIL_SENSOR, 1), (ODOMETRY, 1), (RAW_RPM, 4), (HIL_GPS, 1), (HIL_STATE_QUATERNION, 1))
_SENSOR, _ODOMETRY, _RPM, _GPS, _TRUTH = range(5)


# Slots of the fused kernel's result vector.
_R_KNOWN, _R_OTHERS, _R_TIME, _R_STATUS, _R_RPM_STAMP, _R_FIELDS = range(6)
_NO_SENSOR, _NEW_STEP, _REPEATED_STEP, _OLD_STEP = range(4)


@jit
def sensor_datagram_kernel(buf, kinds, runs, scratch, raw, frames, fields, time_slot, answered_us, est, gravity,
                           result):
    """A plant datagram in one call: its frames decoded (`decode_frames_kernel`), and, when it
    carries the HIL_SENSOR of a step not answered yet, that step's sensors ingested into the
    estimate bus (`ingest_kernel`). `result` ← known frames, other spans, sensor time, status
    (_NO_SENSOR, _NEW_STEP, _REPEATED_STEP: the step answered last, _OLD_STEP), RPM stamp,
    HIL_SENSOR.fields_updated (of a new step)."""
    known, n_other = decode_frames_kernel(buf, buf.size, kinds, runs, scratch, raw, frames)
    result[_R_KNOWN] = known
    result[_R_OTHERS] = n_other
    result[_R_RPM_STAMP] = 0
    if frames[_SENSOR, 0] == 0:
        result[_R_STATUS] = _NO_SENSOR
        return
    t = np.int64(raw[time_slot])
    result[_R_TIME] = t
    if t <= answered_us:
        result[_R_STATUS] = _REPEATED_STEP if t == answered_us else _OLD_STEP
        return
    result[_R_STATUS] = _NEW_STEP
    result[_R_FIELDS] = np.int64(raw[fields[8]])
    result[_R_RPM_STAMP] = ingest_kernel(raw, fields, frames[_ODOMETRY, 0] > 0, frames[_RPM, 0], est, gravity)


@dataclass
class PlantTraffic:
    """What one plant datagram brought besides sensor data."""

    new_step_us: int | None = None  # a HIL_SENSOR for a time not answered yet
    repeated_step: bool = False  # the plant re-sent the step we answered last
    other: list = field(default_factory=list)  # ACKs, PARAM_VALUE, STATUSTEXT: for the GCS links


def ipv4_address(address: tuple[str, int]) -> tuple[str, int]:
    """`address` with its host resolved to the dotted IPv4 form a UDP sender is reported in
    ("localhost" → "127.0.0.1"); unchanged if it does not resolve (sending will say why)."""
    host, port = address
    try:
        return socket.gethostbyname(host), port
    except OSError:
        return host, port


class PlantLink:
    def __init__(self, plant_address: tuple[str, int], estimator: Estimator, system_id: int, component_id: int) -> None:
        self.address = ipv4_address(plant_address)
        # Datagrams from anyone but the plant (dropped unread by the FC's loop), the count when
        # last reported, and the newest such sender.
        self.strangers = 0
        self.strangers_reported = 0
        self.last_stranger: tuple[str, int] | None = None
        self.stale_skipped = 0  # sensor datagrams skipped for a newer one behind them (FlightController._drain_plant)
        self.endpoint = UdpEndpoint()  # any free local port: the plant answers whoever sends
        self.codec = make_codec(system_id, component_id)
        self.estimator = estimator
        self.answered_us = -1  # time of the last step answered
        self._last_answer = b""
        self.bad_datagrams = 0
        self._decoder = FrameDecoder([k for k, _ in _KINDS], [n for _, n in _KINDS])
        raw = self._decoder
        self._fields = SensorFields(raw.bases[_SENSOR], HIL_SENSOR, raw.bases[_ODOMETRY], ODOMETRY,
                                    raw.bases[_RPM], RAW_RPM)
        self._time_slot = raw.bases[_SENSOR] + HIL_SENSOR.slot("time_usec")
        gps = raw.bases[_GPS]
        self._gps_slots = tuple(gps + HIL_GPS.slot(f) for f in ("lat", "lon", "alt", "fix_type"))
        self._result = np.zeros(6, np.int64)
        # The answer: time_usec, flags, controls[16], mode, from one float64 vector.
        self._answer = np.zeros(HIL_ACTUATOR_CONTROLS.slots)
        self._answer[HIL_ACTUATOR_CONTROLS.slot("flags")] = LOCKSTEP_FLAG
        self._controls = HIL_ACTUATOR_CONTROLS.slot("controls")
        self._mode = HIL_ACTUATOR_CONTROLS.slot("mode")
        self._encoder = FrameEncoder([HIL_ACTUATOR_CONTROLS], [range(HIL_ACTUATOR_CONTROLS.slots)])

    def note_stranger(self, sender: tuple[str, int]) -> None:
        """A datagram from `sender`, not the plant: ignored, counted."""
        self.strangers += 1
        self.last_stranger = sender

    def hello(self) -> None:
        """Announce ourselves so the plant knows where to send (it waits for a first datagram)."""
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
        )
        self.endpoint.send(pack_message(hb, self.codec), self.address)

    def handle(self, data: bytes) -> PlantTraffic:
        traffic = PlantTraffic()
        codec = self.codec
        if codec.signing.secret_key is not None or codec.callback is not None:
            return self._handle_messages(traffic, data)  # a signing policy: pymavlink only
        d = self._decoder
        sensor_datagram_kernel(np.frombuffer(data, np.uint8), d._kinds, d._runs, d._scratch, d.values, d._frames,
                               self._fields.array, self._time_slot, self.answered_us, self.estimator.estimate.values,
                               GRAVITY_NED_M_S2, self._result)
        return self.after_decode(data, traffic)

    def after_decode(self, data: bytes, traffic: PlantTraffic | None = None) -> PlantTraffic:
        """The rest of `handle` once `sensor_datagram_kernel` has run on `data` (its result in
        `_result`): health stamps, GPS, the frames it left to pymavlink, a re-sent answer. Also
        what the FC's compiled step (fc/fast_step.py) hands a datagram back with."""
        if traffic is None:
            traffic = PlantTraffic()
        codec = self.codec
        d = self._decoder
        known, n_other, t, status, stamp, fields_updated = self._result.tolist()
        if known:
            note_received(codec, known, len(data))
        if status == _NEW_STEP:
            traffic.new_step_us = t
            e = self.estimator.estimate
            e.time_us = t
            self.estimator.note_fields(t, fields_updated)
            counts = d.counts
            if counts[_ODOMETRY]:
                e.last_odometry_us = t
            if stamp:
                e.last_rpm_us = t
            if counts[_GPS]:
                self.ingest_gps(t)
        elif status == _REPEATED_STEP:
            traffic.repeated_step = True
        if n_other:
            spans = d._frames[len(_KINDS):len(_KINDS) + n_other].tolist()
            others = b"".join(data[a:b] for a, b in spans)
            codec.total_bytes_received -= len(others)  # pymavlink counts those itself
            self._handle_messages(traffic, others)
        if traffic.repeated_step and self._last_answer:
            self.endpoint.send(self._last_answer, self.address)
        return traffic

    def _handle_messages(self, traffic: PlantTraffic, data: bytes) -> PlantTraffic:
        """The pymavlink path: everything the fast decoder did not take (and all of a datagram
        when a signing policy is set), with the same meaning as the fast path."""
        try:
            messages = parse_datagram(self.codec, data)
        except Exception:
            self.bad_datagrams += 1
            return traffic
        est = self.estimator
        step_us = traffic.new_step_us
        for msg in messages:
            kind = msg.get_type()
            if kind == "HIL_SENSOR":
                t = msg.time_usec
                if t <= self.answered_us:
                    traffic.repeated_step = t == self.answered_us
                    step_us = None
                    continue
                step_us = t
                est.update_imu(t, (msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro), msg.fields_updated)
                est.update_baro(msg.abs_pressure, msg.pressure_alt, msg.temperature, msg.fields_updated)
            elif step_us is None and kind in ("ODOMETRY", "RAW_RPM", "HIL_GPS", "HIL_STATE_QUATERNION"):
                continue  # companions of a repeated step
            elif kind == "ODOMETRY":
                est.update_odometry(step_us, (msg.x, msg.y, msg.z), msg.q, (msg.vx, msg.vy, msg.vz))
            elif kind == "RAW_RPM":
                est.update_rotor_speed(step_us, msg.index, rad_s_from_rpm(msg.frequency))
            elif kind == "HIL_GPS":
                est.update_gps(step_us, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.fix_type)
            elif kind == "HIL_STATE_QUATERNION":
                pass  # ground truth: the plant logs it; the FC does not fly on it
            elif kind == "BAD_DATA":
                self.bad_datagrams += 1
            else:
                traffic.other.append(msg)
        if step_us is not None and traffic.new_step_us is None:
            traffic.new_step_us = step_us
            est.finish_step()
        return traffic

    @property
    def plain_codec(self) -> bool:
        """No signing policy: the compiled decoders and encoders may be used."""
        codec = self.codec
        return codec.signing.secret_key is None and codec.callback is None and not codec.signing.sign_outgoing

    def ingest_gps(self, time_us: int) -> None:
        """The HIL_GPS decoded last into the estimator (as `after_decode` does)."""
        d = self._decoder
        lat, lon, alt, fix = (float(d.values[i]) for i in self._gps_slots)
        self.estimator.update_gps(time_us, lat * 1e-7, lon * 1e-7, alt * 1e-3, int(fix))

    def answered(self, time_us: int, frame) -> None:
        """An answer encoded elsewhere (the FC's compiled step) for step `time_us`, with this
        link's codec: counted, remembered for re-sends, sent."""
        codec = self.codec
        codec.seq = (codec.seq + 1) % 256
        codec.total_packets_sent += 1
        codec.total_bytes_sent += len(frame)
        self._last_answer = frame
        self.answered_us = time_us
        self.endpoint.send(frame, self.address)

    def answer(self, time_us: int, controls, armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS for step `time_us`: controls[i] ∈ [0, 1] for rotor i + 1."""
        a = self._answer
        a[0] = time_us
        c = self._controls
        a[c:c + len(controls)] = controls
        a[self._mode] = HIL_MODE_FLAG | (ARMED_MODE_FLAG if armed else 0)
        self._last_answer = self._encoder.encode(self.codec, a)
        self.answered_us = time_us
        self.endpoint.send(self._last_answer, self.address)

    def forward(self, raw: bytes) -> None:
        """A message from a GCS for the plant, passed on unchanged (source ids kept)."""
        self.endpoint.send(raw, self.address)

    def close(self) -> None:
        self.endpoint.close()


def warm_up() -> None:
    """Load the frame kernels (numba cache, or compile) before the first plant datagram, for
    read-only datagrams (bytes, as recvfrom gives them) and writable ones (a bytearray: the
    realtime receive path, a proxy): numba types the two apart."""
    codec = make_codec(1, 25)
    sensor = mavlink.MAVLink_hil_sensor_message(1, *([0.0] * 13), 0, 0).pack(codec)
    for data in (bytes(sensor), bytearray(sensor)):
        FrameDecoder([k for k, _ in _KINDS], [n for _, n in _KINDS]).decode(data)
        PlantLink(("127.0.0.1", 9), Estimator(), 1, 1).handle(data)
    FrameEncoder([HIL_ACTUATOR_CONTROLS], [range(HIL_ACTUATOR_CONTROLS.slots)]).encode(
        codec, np.zeros(HIL_ACTUATOR_CONTROLS.slots))
