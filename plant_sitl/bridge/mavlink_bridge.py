"""The plant's MAVLink side: sensor messages out, actuator and simulation-control messages in.

Message set and conventions: docs/protocol.md ("Messages", "Simulation control") and
docs/connecting.md ("Simulator link", "Failure injection"), and sitl_common/sim_protocol.py for
the simulation-control commands. The bridge never touches a socket: it turns a simulator step
into one datagram and a datagram into actions, so the clock loops (clock.py) own all I/O.

Speed: the per-step messages are encoded from one float64 source vector (the sensor readings, the
values derived from them, constants) by `sitl_common.mavlink_frames.FrameEncoder` in one
compiled call, byte-identical to pymavlink's `msg.pack`; a HIL_ACTUATOR_CONTROLS is decoded by
`FrameDecoder`; everything else goes through pymavlink. All frames the plant sends carry one
continuous sequence number (`pack_message` for the pymavlink-packed ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from plant_sitl.physics.wind import GustConfig
from plant_sitl.simulator import (
    ConstantWindEvent,
    Event,
    GustEvent,
    ResetEvent,
    RotorEffectivenessEvent,
    SensorFaultEvent,
    Simulator,
)
from plant_sitl.sensors.faults import UNIT_NAMES, FailureType, FailureUnit
from plant_sitl.sensors.models import (
    READING_ACCEL,
    READING_ALT,
    READING_GPS_VEL,
    READING_GYRO,
    READING_LAT,
    READING_LON,
    READING_MAG,
    READING_ODO_POS,
    READING_ODO_RATE,
    READING_PRESSURE,
    READING_PRESSURE_ALT,
    READING_RPM,
    READING_SIZE,
    READING_TEMPERATURE,
    UPDATED_ACCEL,
    UPDATED_ALL,
    UPDATED_BARO,
    UPDATED_GYRO,
    UPDATED_MAG,
)
from plant_sitl.sim_params import SimParameters
from plant_sitl.physics.jit import jit
from sitl_common.command_args import command_params, infinite_param
from sitl_common.jit import py_hypot, py_max, py_min
from sitl_common.mavlink_frames import FrameDecoder, FrameEncoder, note_received, pack_message
from sitl_common.mavlink_io import make_codec, mavlink, parse_datagram, statustext_messages
from sitl_common.sim_protocol import (
    ARMED_MODE_FLAG,
    FIELDS_ACCEL,
    FIELDS_ALL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    HIL_ACTUATOR_CONTROLS,
    HIL_GPS,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    ODOMETRY,
    RAW_RPM,
    PLANT_COMMANDS,
    PLANT_COMPONENT_ID,
    ROTOR_SPEED_MAX_RAD_S,
    ROTOR_SPEED_MIN_RAD_S,
    SIM_CMD_GUST,
    SIM_CMD_RESET,
    SIM_CMD_ROTOR_EFFECTIVENESS,
    SIM_CMD_SENSOR_FAULT,
    SIM_CMD_WIND,
    SYSTEM_ID,
)

# HIL_SENSOR.fields_updated: accel, gyro, mag, abs pressure, pressure alt, temperature
# (docs/connecting.md, "Simulator link").
HIL_SENSOR_FIELDS = FIELDS_ALL
# fields_updated for each combination of updated parts (SensorReadings.updated: a sensor fault
# clears some; docs/sensor-faults.md).
_PART_BITS = ((UPDATED_ACCEL, FIELDS_ACCEL), (UPDATED_GYRO, FIELDS_GYRO), (UPDATED_MAG, FIELDS_MAG),
              (UPDATED_BARO, FIELDS_BARO))
FIELDS_FOR_UPDATED = tuple(float(sum(bits for part, bits in _PART_BITS if updated & part))
                           for updated in range(UPDATED_ALL + 1))
assert FIELDS_FOR_UPDATED[UPDATED_ALL] == HIL_SENSOR_FIELDS
_GUST_AXES = {1: "north", 2: "east", 3: "down"}

_MG_PER_M_S2 = 1000.0 / 9.80665
_TWO_PI = 2.0 * 3.141592653589793  # as sim_protocol.rpm_from_rad_s computes it (test_mavlink_frames)

# The sensor datagram's source vector: the reading row, the values derived from it each step,
# the GPS and ground-truth message values (filled when due) and the constants.
_S_TIME = READING_SIZE
_S_RPM = _S_TIME + 1  # 4
_S_GPS = _S_RPM + 4  # HIL_GPS.slots, wire order
_S_TRUTH = _S_GPS + HIL_GPS.slots  # HIL_STATE_QUATERNION.slots, wire order
_S_CONST = _S_TRUTH + HIL_STATE_QUATERNION.slots
_CONSTANTS = {"zero": 0.0, "fields": float(HIL_SENSOR_FIELDS), "nan": math.nan,
              "local_ned": float(mavlink.MAV_FRAME_LOCAL_NED), "body_frd": float(mavlink.MAV_FRAME_BODY_FRD),
              "mocap": float(mavlink.MAV_ESTIMATOR_TYPE_MOCAP), "quality": 100.0,
              "one": 1.0, "two": 2.0, "three": 3.0}
_C = {name: _S_CONST + i for i, name in enumerate(_CONSTANTS)}
_FIELDS_SLOT = _C["fields"]
SOURCE_SIZE = _S_CONST + len(_CONSTANTS)

_SENSOR_SOURCE = (
    [_S_TIME] + [READING_ACCEL + i for i in range(3)] + [READING_GYRO + i for i in range(3)]
    + [READING_MAG + i for i in range(3)]
    + [READING_PRESSURE, _C["zero"], READING_PRESSURE_ALT, READING_TEMPERATURE, _C["fields"], _C["zero"]]
)
# ODOMETRY: the row holds position, quaternion, body velocity, rates in its wire order.
_ODOMETRY_SOURCE = (
    [_S_TIME] + list(range(READING_ODO_POS, READING_ODO_RATE + 3)) + [_C["nan"]] * 42
    + [_C["local_ned"], _C["body_frd"], _C["zero"], _C["mocap"], _C["quality"]]
)
_RPM_SOURCES = [[_S_RPM + i, _C[("zero", "one", "two", "three")[i]]] for i in range(4)]
# The messages of a sensor datagram, in order; which are due changes from step to step.
SENSOR_MESSAGES = (HIL_SENSOR, ODOMETRY, RAW_RPM, RAW_RPM, RAW_RPM, RAW_RPM, HIL_GPS, HIL_STATE_QUATERNION)
SENSOR_SOURCES = (_SENSOR_SOURCE, _ODOMETRY_SOURCE, *_RPM_SOURCES, list(range(_S_GPS, _S_GPS + HIL_GPS.slots)),
                  list(range(_S_TRUTH, _S_TRUTH + HIL_STATE_QUATERNION.slots)))
assert [len(src) == m.slots for m, src in zip(SENSOR_MESSAGES, SENSOR_SOURCES)] == [True] * 8


_CONTROL_SPAN = ROTOR_SPEED_MAX_RAD_S - ROTOR_SPEED_MIN_RAD_S


@jit
def apply_answer_kernel(values, target_us, controls, mode, rotor_command):
    """If the decoded HIL_ACTUATOR_CONTROLS in `values` is for step target_us, armed, with four
    controls in [0, 1] (NaN fails the test), write the commanded rotor speeds
    (sim_protocol.control_to_rotor_speed) and return True; else change nothing."""
    if values[0] != target_us or (int(values[mode]) & ARMED_MODE_FLAG) == 0:
        return False
    for i in range(4):
        c = values[controls + i]
        if not (0.0 <= c <= 1.0):
            return False
    for i in range(4):
        c = py_min(1.0, py_max(0.0, values[controls + i]))
        rotor_command[i] = ROTOR_SPEED_MIN_RAD_S + _CONTROL_SPAN * c
    return True


@jit
def fill_sensor_source(source, row, time_us, slots):
    """The per-step part of the source vector: the reading row, time_usec, the rotor speeds in
    RPM (sim_protocol.rpm_from_rad_s, inlined). `slots` = SOURCE_SLOTS (the layouts' offsets
    are passed in: a cached kernel must not hold another module's constants)."""
    s_time, s_rpm, reading_rpm = slots[0], slots[1], slots[2]
    for i in range(row.size):
        source[i] = row[i]
    source[s_time] = time_us
    for i in range(4):
        source[s_rpm + i] = row[reading_rpm + i] * 60.0 / _TWO_PI


# Where fill_sensor_source writes: time_usec, the RPM block; where it reads the rotor speeds.
SOURCE_SLOTS = np.array([_S_TIME, _S_RPM, READING_RPM], dtype=np.int64)


@jit
def _cm_s(v_m_s):
    """A speed in cm/s as an int16 (MAVLink's velocity fields)."""
    return _int16(v_m_s * 100.0)


@jit
def _int16(x):
    return max(-32767, min(32767, round(x)))


@jit
def fill_gps_source(source, row, time_us, params):
    """HIL_GPS's values (wire order) into the source vector from a reading row. params:
    source offset, the row's lat, lon, alt and NED-velocity slots, eph, epv [m], fix type,
    satellites (PlantBridge.gps_params)."""
    o = int(params[0])
    vel = int(params[4])
    vn, ve, vd = row[vel], row[vel + 1], row[vel + 2]
    ground_speed = py_hypot(vn, ve)
    cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) % 36000 if ground_speed > 0.1 else 65535
    source[o] = time_us
    source[o + 1] = round(row[int(params[1])] * 1e7)
    source[o + 2] = round(row[int(params[2])] * 1e7)
    source[o + 3] = round(row[int(params[3])] * 1000)
    source[o + 4] = min(65535, round(params[5] * 100))
    source[o + 5] = min(65535, round(params[6] * 100))
    source[o + 6] = min(65535, round(ground_speed * 100))
    source[o + 7], source[o + 8], source[o + 9] = _cm_s(vn), _cm_s(ve), _cm_s(vd)
    source[o + 10] = cog
    source[o + 11], source[o + 12] = params[7], params[8]
    source[o + 13], source[o + 14] = 0.0, 0.0  # id, yaw (extensions)


@jit
def fill_truth_source(source, time_us, state, breakdown, params):
    """HIL_STATE_QUATERNION's values (wire order) into the source vector: the true state, its
    geodetic position on the GPS model's tangent plane (sitl_common.geodesy, the same
    operations), airspeed, specific force in mG. params: source offset, the plane's lat, lon,
    alt, north and east radii, mG per m/s² (PlantBridge.truth_params)."""
    o = int(params[0])
    lat = math.degrees(math.radians(params[1]) + state[0] / params[4])
    lon = math.degrees(math.radians(params[2]) + state[1] / params[5])
    alt = params[3] - state[2]
    a0, a1, a2 = breakdown[15], breakdown[16], breakdown[17]  # airspeed, body
    airspeed = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    mg = params[6]
    source[o] = time_us
    for i in range(7):  # quaternion, body rates
        source[o + 1 + i] = state[6 + i]
    source[o + 8], source[o + 9], source[o + 10] = round(lat * 1e7), round(lon * 1e7), round(alt * 1000)
    source[o + 11], source[o + 12], source[o + 13] = _cm_s(state[3]), _cm_s(state[4]), _cm_s(state[5])
    source[o + 14] = source[o + 15] = min(65535, round(airspeed * 100))
    source[o + 16], source[o + 17], source[o + 18] = _int16(breakdown[18] * mg), _int16(breakdown[19] * mg), \
        _int16(breakdown[20] * mg)


@dataclass
class ActuatorCommand:
    time_usec: int
    controls: list[float]
    armed: bool
    lockstep_flag: bool


@dataclass
class Incoming:
    """What one datagram asked for."""

    actuators: list[ActuatorCommand] = field(default_factory=list)
    replies: list[bytes] = field(default_factory=list)  # to the sender
    is_peer_traffic: bool = False  # the sender speaks the simulator protocol (actuators/heartbeat)


class PlantBridge:
    """Encodes sensor datagrams and decodes what peers send. `notify(level, text)` reports
    problems (the plant logs them and may forward them as STATUSTEXT)."""

    def __init__(self, sim: Simulator, notify: Callable[[str, str], None]) -> None:
        self.sim = sim
        self.notify = notify
        self.codec = make_codec(SYSTEM_ID, PLANT_COMPONENT_ID)
        self.params = SimParameters(sim)
        gt_rate = sim.config.clock.ground_truth_rate_hz
        self.ground_truth_period_steps = max(1, round(1.0 / (gt_rate * sim.period_s)))
        self.source = np.zeros(SOURCE_SIZE)
        self.source[_S_CONST:] = list(_CONSTANTS.values())
        self.encoder = FrameEncoder(SENSOR_MESSAGES, SENSOR_SOURCES)
        self.included: tuple[bool, ...] = ()  # which SENSOR_MESSAGES the last datagram carried
        self._actuators = FrameDecoder([HIL_ACTUATOR_CONTROLS], [1])
        self._controls = self.controls_slot = HIL_ACTUATOR_CONTROLS.slot("controls")
        self._mode = self.mode_slot = HIL_ACTUATOR_CONTROLS.slot("mode")
        self._flags = self.flags_slot = HIL_ACTUATOR_CONTROLS.slot("flags")
        self.last_requests: list[mavlink.MAVLink_message] = []  # commands/params of the last datagram
        # A codec of its own for strangers' datagrams (`stranger_datagram`): their frames must not
        # touch the peer's parser state or counters.
        self._stranger_codec = make_codec(SYSTEM_ID, PLANT_COMPONENT_ID)
        self._statustext_count = 0
        # What the compiled GPS and ground-truth fills need (GPS_PARAMS, TRUTH_PARAMS layouts).
        g = sim.sensors.config.gps
        gps = sim.readings._gps
        self.gps_params = np.array([_S_GPS, READING_LAT, READING_LON, READING_ALT, READING_GPS_VEL, gps.eph_m, gps.epv_m,
                                    g.fix_type, g.satellites], dtype=np.float64)
        plane = sim.sensors.home_plane
        self.truth_params = np.array([_S_TRUTH, plane.lat_deg, plane.lon_deg, plane.alt_amsl_m, plane.north_radius_m,
                                      plane.east_radius_m, _MG_PER_M_S2], dtype=np.float64)

    # ------------------------------------------------------------------ out
    def sensor_datagram(self) -> bytes:
        """All messages due at the simulator's current step, concatenated in one datagram."""
        sim = self.sim
        r = sim.readings
        t_us = sim.time_us
        source = self.source
        fill_sensor_source(source, r.row, t_us, SOURCE_SLOTS)
        # (a sensor fault may leave HIL_SENSOR parts not updated; the compiled step never runs then)
        source[_FIELDS_SLOT] = FIELDS_FOR_UPDATED[r.updated]
        gps = r.gps
        if gps is not None:
            fill_gps_source(source, r.row, t_us, self.gps_params)
        truth_due = sim.step_index % self.ground_truth_period_steps == 0
        if truth_due:
            model = sim.model
            fill_truth_source(source, t_us, model.state, model.breakdown, self.truth_params)
        self.included = (True, r.odometry_due, True, True, True, True, gps is not None, truth_due)
        return self.encoder.encode(self.codec, source, self.encoder.plan(self.included))

    # ------------------------------------------------------------------ in
    def handle_datagram(self, data: bytes) -> Incoming:
        incoming = Incoming()
        self.last_requests = []
        codec = self.codec
        if codec.signing.secret_key is None and codec.callback is None and data[:1] == b"\xfd":
            # The lockstep case: one HIL_ACTUATOR_CONTROLS per datagram. Anything else is pymavlink's.
            decoder = self._actuators
            if decoder.decode(data) == 1 and not decoder.others:
                note_received(codec, 1, len(data))
                v = self._actuators.values
                incoming.is_peer_traffic = True
                c = self._controls
                command = self._actuator_command(int(v[0]), [float(v[c]), float(v[c + 1]), float(v[c + 2]),
                                                             float(v[c + 3])], int(v[self._mode]), int(v[self._flags]))
                if command is not None:
                    incoming.actuators.append(command)
                return incoming
        try:
            messages = parse_datagram(self.codec, data)
        except Exception as exc:  # robust_parsing makes this rare; never let input kill the plant
            self.notify("warning", f"unparseable datagram ({len(data)} bytes): {exc}")
            return incoming
        for msg in messages:
            kind = msg.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                incoming.is_peer_traffic = True
                command = self._decode_actuators(msg)
                if command is not None:
                    incoming.actuators.append(command)
            elif kind == "HEARTBEAT":
                incoming.is_peer_traffic = True
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.last_requests.append(msg)
                reply = self._handle_command(msg)
                if reply is not None:
                    incoming.replies.append(reply)
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                self.last_requests.append(msg)
                incoming.replies.extend(self.params.handle(msg, self.codec, self.notify))
            elif kind == "BAD_DATA":
                self.notify("warning", "bad MAVLink data received (ignored)")
        return incoming

    def stranger_datagram(self, data: bytes) -> Incoming:
        """A datagram from someone who is not the peer (docs/security.md): nothing in it is
        applied. Each simulation command in it (a plant command, or any command for the plant's
        component) is answered MAV_RESULT_DENIED (to the sender); its commands and parameter
        requests are in `last_requests` (for the log); `is_peer_traffic` says whether it would
        have been peer traffic."""
        incoming = Incoming()
        self.last_requests = []
        try:
            messages = parse_datagram(self._stranger_codec, data)
        except Exception:  # noqa: BLE001 - robust parsing makes this rare; a stranger's garbage is just dropped
            return incoming
        for msg in messages:
            kind = msg.get_type()
            if kind in ("HIL_ACTUATOR_CONTROLS", "HEARTBEAT"):
                incoming.is_peer_traffic = True
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.last_requests.append(msg)
                if msg.target_system in (0, SYSTEM_ID) and (
                        msg.command in PLANT_COMMANDS or msg.target_component == PLANT_COMPONENT_ID):
                    incoming.replies.append(self._ack(msg, mavlink.MAV_RESULT_DENIED, 0))
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                self.last_requests.append(msg)  # refused without an answer: no parameter is a stranger's business
        return incoming

    def lockstep_answer(self, data: bytes, target_us: int) -> int:
        """The fast path of `handle_datagram` for the answer the lockstep loop waits for: if `data`
        is exactly one HIL_ACTUATOR_CONTROLS, armed, with four controls in [0, 1], for step
        `target_us`, it is applied to the simulator at once and 1 is returned (its values stay in
        `answer_values`). Anything else returns 0 and changes nothing: give it to
        `handle_datagram`."""
        codec = self.codec
        if codec.signing.secret_key is not None or codec.callback is not None or data[:1] != b"\xfd":
            return 0
        decoder = self._actuators
        if decoder.decode(data) != 1 or decoder.others:
            return 0
        if not apply_answer_kernel(decoder.values, target_us, self._controls, self._mode, self.sim.rotor_command_rad_s):
            return 0
        note_received(codec, 1, len(data))
        self.sim.armed = True
        return 1

    @property
    def answer_values(self) -> np.ndarray:
        """The last decoded HIL_ACTUATOR_CONTROLS, fields in wire order."""
        return self._actuators.values

    def _decode_actuators(self, msg: mavlink.MAVLink_hil_actuator_controls_message) -> ActuatorCommand | None:
        return self._actuator_command(msg.time_usec, list(msg.controls[:4]), msg.mode, msg.flags)

    def _actuator_command(self, time_usec: int, controls: list[float], mode: int, flags: int) -> ActuatorCommand | None:
        armed = bool(mode & ARMED_MODE_FLAG)
        if armed and len(controls) == 4:
            c0, c1, c2, c3 = controls  # the usual case: four values in range (NaN fails every test)
            if 0.0 <= c0 <= 1.0 and 0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0:
                return ActuatorCommand(time_usec, controls, armed, bool(flags & 1))
        if armed and not all(math.isfinite(c) for c in controls):
            self.notify(
                "error",
                f"actuators rejected (non-finite): {controls} at {time_usec} µs; previous command kept",
            )
            return None
        if armed and any(c < 0.0 or c > 1.0 for c in controls):
            self.notify("warning", f"actuators clamped to [0, 1]: {controls} at {time_usec} µs")
        return ActuatorCommand(time_usec, controls, armed, bool(flags & 1))

    def _handle_command(self, msg) -> bytes | None:
        command = msg.command
        if msg.target_system not in (0, SYSTEM_ID):
            return None
        params = command_params(msg)
        try:
            infinite = infinite_param(command, params)  # (the rule for every command, sitl_common/command_args.py)
            if infinite is not None and (command in PLANT_COMMANDS or msg.target_component == PLANT_COMPONENT_ID):
                raise ValueError(infinite)
            event, effect_time_s = self._command_event(command, params)
        except _Unsupported:
            if msg.target_component not in (0, PLANT_COMPONENT_ID):
                return None  # someone else's command that reached us; not ours to answer
            return self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED, 0)
        except NotSimulated as exc:  # a valid request for something the plant has not got (PX4: UNSUPPORTED)
            self.notify("error", f"command {command} unsupported: {exc}")
            return self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED, 0)
        except ValueError as exc:
            self.notify("error", f"command {command} denied: {exc}")
            return self._ack(msg, mavlink.MAV_RESULT_DENIED, 0)
        effective_s = self.sim.schedule(event, effect_time_s)
        self.notify("info", f"command {command} accepted: {event.describe()} at t = {effective_s:.3f} s")
        return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED, round(effective_s * 1000))

    def _command_event(self, command: int, p: list[float]) -> tuple[Event, float]:
        if command == SIM_CMD_SENSOR_FAULT:
            return sensor_fault_event(p[0], p[1], p[2]), _time(p[3])
        if command == mavlink.MAV_CMD_INJECT_FAILURE:
            unit, kind, instance = p[0], p[1], p[2]
            if unit != mavlink.FAILURE_UNIT_SYSTEM_MOTOR:
                return sensor_fault_event(unit, kind, instance), math.nan
            if kind == mavlink.FAILURE_TYPE_OK:
                mu = 1.0
            elif kind == mavlink.FAILURE_TYPE_OFF:
                mu = 0.0
            else:
                raise ValueError(f"failure type {kind:g} not simulated for motors (OK 0 and OFF 1 are)")
            return RotorEffectivenessEvent(_rotor(instance), mu), math.nan
        if command == SIM_CMD_ROTOR_EFFECTIVENESS:
            mu = p[1]
            if not (math.isfinite(mu) and 0.0 <= mu <= 1.0):
                raise ValueError(f"rotor effectiveness must be in [0, 1], got {mu:g}")
            return RotorEffectivenessEvent(_rotor(p[0]), float(mu)), _time(p[2])
        if command == SIM_CMD_WIND:
            wind = (p[0], p[1], p[2])
            if not all(math.isfinite(v) and abs(v) <= 50.0 for v in wind):
                raise ValueError(f"wind components must be finite and within ±50 m/s, got {wind}")
            return ConstantWindEvent(tuple(float(v) for v in wind)), _time(p[3])  # type: ignore[arg-type]
        if command == SIM_CMD_GUST:
            if p[0] == 0:
                return GustEvent(None), math.nan
            axis = _GUST_AXES.get(int(p[0])) if math.isfinite(p[0]) and p[0] == int(p[0]) else None
            if axis is None:
                raise ValueError(f"gust axis must be 1 (N), 2 (E) or 3 (D), got {p[0]:g}")
            if not (math.isfinite(p[3]) and abs(p[3]) <= 50.0):
                raise ValueError(f"gust peak must be finite and within ±50 m/s, got {p[3]:g}")
            return GustEvent(GustConfig(axis, float(p[1]), float(p[2]), float(p[3]))), math.nan
        if command == SIM_CMD_RESET:
            return ResetEvent(), _time(p[0])
        raise _Unsupported

    def _ack(self, msg, result: int, result_param2: int) -> bytes:
        ack = mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, result_param2, msg.get_srcSystem(), msg.get_srcComponent()
        )
        return pack_message(ack, self.codec)

    def status_text(self, severity: int, text: str) -> bytes:
        self._statustext_count += 1
        return b"".join(pack_message(m, self.codec) for m in statustext_messages(severity, text, self._statustext_count))


class _Unsupported(Exception):
    pass


class NotSimulated(ValueError):
    """A well-formed request for a failure unit or type the plant does not simulate."""


# MAVLink's sensor and system failure units (FAILURE_UNIT), for the refusal texts.
_FAILURE_UNIT_NAMES = {value: entry.name.removeprefix("FAILURE_UNIT_")
                       for value, entry in mavlink.enums["FAILURE_UNIT"].items() if not entry.name.endswith("ENUM_END")}


def _whole(value: float, what: str) -> int:
    if not (math.isfinite(value) and value == int(value)):
        raise ValueError(f"{what} must be a whole number, got {value:g}")
    return int(value)


def sensor_fault_event(unit_value: float, type_value: float, instance_value: float) -> SensorFaultEvent:
    """MAV_CMD_INJECT_FAILURE's param1..3 for a sensor as an event, or why not: ValueError for
    a malformed value (DENIED), NotSimulated for a unit, type or instance the plant has not got
    (UNSUPPORTED, as PX4's simulator answers). The units: plant_sitl/sensors/faults.py."""
    unit_number = _whole(unit_value, "failure unit (param1)")
    type_number = _whole(type_value, "failure type (param2)")
    instance = _whole(instance_value, "instance (param3)")
    if unit_number not in _FAILURE_UNIT_NAMES:
        raise ValueError(f"failure unit {unit_number} is not a MAVLink FAILURE_UNIT")
    if type_number not in {t.value for t in FailureType}:
        raise ValueError(f"failure type {type_number} is not a MAVLink FAILURE_TYPE (0 OK … 7 INTERMITTENT)")
    simulated = ", ".join(f"{n} {u.name}" for u, n in ((u, u.value) for u in FailureUnit))
    if unit_number not in {u.value for u in FailureUnit}:
        raise NotSimulated(f"failure unit {unit_number} ({_FAILURE_UNIT_NAMES[unit_number]}) not simulated "
                           f"(sensors: {simulated}; motors: 101 SYSTEM_MOTOR)")
    unit = FailureUnit(unit_number)
    if instance < 0:
        raise ValueError(f"instance must be >= 0 (0 = all), got {instance}")
    if instance > 1:
        raise NotSimulated(f"{UNIT_NAMES[unit]} instance {instance} not simulated: the vehicle has one "
                           f"(instance 1; 0 = all)")
    return SensorFaultEvent(unit, FailureType(type_number), instance)


def _rotor(value: float) -> int:
    if not (math.isfinite(value) and value == int(value) and 0 <= value <= 4):
        raise ValueError(f"rotor must be 1..4 (0 = all), got {value:g}")
    return int(value)


def _time(value: float) -> float:
    """Effect time in simulated seconds; NaN, 0 or negative mean 'now'."""
    if math.isnan(value) or value <= 0.0:
        return math.nan
    if not math.isfinite(value):
        raise ValueError("effect time must be finite")
    return float(value)


