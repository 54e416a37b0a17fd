"""What the plant writes to `logs/<run>/plant.mcap` (simulated time stamps; docs/logs.md has every
channel, field, unit and rate).

| topic                    | encoding | content                                                 |
|--------------------------|----------|---------------------------------------------------------|
| /plant/state             | ROS 1    | ground truth each step: P, V, q, Euler, Ω, ω, commands, μ, wind, specific force, rotor force and moment, flags |
| /plant/forces            | ROS 1    | body forces and moments: rotor, aerodynamic, gyroscopic; airspeed, specific force, Ω̇ |
| /plant/sensors/<MSG>     | ROS 1    | the sensor messages sent (HIL_SENSOR, ODOMETRY, RAW_RPM, HIL_GPS, HIL_STATE_QUATERNION), fields in wire order |
| /plant/actuators         | ROS 1    | the HIL_ACTUATOR_CONTROLS applied                        |
| /tf                      | ROS 1    | foxglove_msgs/FrameTransform world → ned (static) and ned → body |
| /plant/commands          | JSON     | every command / parameter request received and its result |
| /plant/events            | JSON     | events applied (faults, wind, reset) at their effect time |
| /plant/log               | JSON     | foxglove.Log: notices, warnings, crashes                 |

Rates (`LogConfig.profile`): "default" logs /plant/state every step, /plant/forces every 5th,
the sensor messages, the actuators and /tf every 10th step (50 Hz at 500 Hz); "full" logs
everything every step. Every record is encoded by one compiled call from the values at hand.

Deferred writes: `step`, `sensors` and `actuators` queue their records in the log's
`RecordQueue` (one compiled call each); `flush_pending()` moves the queue into the file when the
flush period has passed or the queue is half full. The lockstep loop calls it right after
sending the sensors, so the chunk work overlaps the flight controller's turn instead of
lengthening the round trip. Every other write and `close()` drain the queue first, so the file
is the same (records, order, log times, chunk boundaries) as writing each record at once.
"""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path
from typing import Any

import numpy as np

from plant_sitl.config import LogConfig
from plant_sitl.bridge.mavlink_bridge import SENSOR_MESSAGES, SENSOR_SOURCES, SOURCE_SIZE
from plant_sitl.physics.dynamics import BD_SPECIFIC_FORCE, BREAKDOWN_SIZE
from plant_sitl.physics.jit import jit
from plant_sitl.simulator import AppliedEvent, SensorFaultEvent, Simulator
from sitl_common import foxglove_schemas as fox
from sitl_common import rotations
from sitl_common.config_io import to_dict
from sitl_common.mavlink_frames import message_record
from sitl_common.live import LiveTap, Retain
from sitl_common.mcap_log import McapLog
from sitl_common.records import Field, Group, Record, Text
from sitl_common.scene import PATH_SEGMENT_S, SCENE_PERIOD_S, PathSegments, VehicleScene, scene_schema
from sitl_common.sim_protocol import ARMED_MODE_FLAG

_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_NS_PER_S = 1_000_000_000


STATE = Record("intsmc_sitl/PlantState", [
    Field("position_ned_m", "float32", 3, "m"),
    Field("velocity_ned_m_s", "float32", 3, "m/s"),
    Field("quaternion_wxyz", "float32", 4, "", "body to NED"),
    Field("euler_deg", "float32", 3, "deg", "roll, pitch, yaw (ZYX)"),
    Field("rate_body_rad_s", "float32", 3, "rad/s"),
    Field("rotor_speed_rad_s", "float32", 4, "rad/s"),
    Field("rotor_command_rad_s", "float32", 4, "rad/s", "the applied HIL_ACTUATOR_CONTROLS"),
    Field("effectiveness", "float32", 4, "", "μ per rotor (1 healthy, 0 lost)"),
    Field("wind_ned_m_s", "float32", 3, "m/s", "velocity of the air mass"),
    Field("specific_force_m_s2", "float32", 3, "m/s^2", "body; what an ideal accelerometer reads"),
    Field("rotor_force_n", "float32", 3, "N", "body; the rotors' axial thrust"),
    Field("rotor_moment_nm", "float32", 3, "N·m", "body; moments of the thrusts and rotor torques"),
    Field("armed", "bool"),
    Field("on_ground", "bool"),
    Field("crashed", "bool"),
], doc="Ground truth of the simulated Bebop 2 at this step.")
_FORCE_FIELDS = (("rotor_force_n", "N"), ("rotor_moment_nm", "N·m"), ("aero_force_n", "N"), ("aero_moment_nm", "N·m"),
                 ("gyro_moment_nm", "N·m"), ("airspeed_body_m_s", "m/s"), ("specific_force_m_s2", "m/s^2"),
                 ("angular_accel_rad_s2", "rad/s^2"))
FORCES = Record("intsmc_sitl/PlantForces", [Field(name, "float32", 3, unit, "body frame") for name, unit in _FORCE_FIELDS],
                doc="The physics' force and moment breakdown (paper Eq. (31)-(33); identified aerodynamics).")
assert FORCES.slots == BREAKDOWN_SIZE  # the record is the breakdown vector, in order
ACTUATORS = Record("intsmc_sitl/ActuatorControls", [
    Field("time_usec", "uint64", 1, "us", "the step it answers"),
    Field("controls", "float32", 4, "", "rotor 1..4, [0, 1]"),
    Field("armed", "bool"),
    Field("lockstep", "bool"),
], doc="A HIL_ACTUATOR_CONTROLS the plant applied.")


ROTOR_LIMITS = Record("intsmc_sitl/RotorLimits", [
    Field("min_rad_s", "float32", 1, "rad/s", "ω_min of the airframe"),
    Field("max_rad_s", "float32", 1, "rad/s", "ω_max of the airframe"),
], doc="The rotor speed limits, once a second (so a plot draws them as lines next to the speeds).")
LIMITS_PERIOD_S = 1.0
# A path segment per PATH_SEGMENT_S: the live view keeps an hour of them for a late viewer.
PATH_RETAIN = Retain(last=round(3600 / PATH_SEGMENT_S))
FLOWN_PATH_COLOUR = (0.95, 0.6, 0.1)


def _frame_transform(parent: str, child: str) -> Record:
    """foxglove_msgs/FrameTransform (ROS 1) with constant frame ids."""
    return Record("foxglove_msgs/FrameTransform", [
        Field("timestamp", "time"),
        Text("parent_frame_id", parent),
        Text("child_frame_id", child),
        Group("translation", "geometry_msgs/Vector3", (Field("x", "float64"), Field("y", "float64"), Field("z", "float64"))),
        Group("rotation", "geometry_msgs/Quaternion",
              (Field("x", "float64"), Field("y", "float64"), Field("z", "float64"), Field("w", "float64"))),
    ])


BODY_TF = _frame_transform(fox.NED_FRAME_ID, "body")
WORLD_TF = _frame_transform(fox.WORLD_FRAME_ID, fox.NED_FRAME_ID)
_quat_to_euler = jit(rotations.quat_to_euler)
_DEG_PER_RAD = 180.0 / math.pi


@jit
def fill_state(out, state, breakdown, specific_force_start, command, effectiveness, wind, armed, on_ground, crashed):
    """STATE's values, in order, from the simulator's arrays (the breakdown's layout is passed
    in: a cached kernel must not hold another module's constants)."""
    for i in range(10):  # position, velocity, quaternion
        out[i] = state[i]
    euler = _quat_to_euler(state[6:10])
    for i in range(3):
        out[10 + i] = euler[i] * _DEG_PER_RAD
    for i in range(7):  # rates, rotor speeds
        out[13 + i] = state[10 + i]
    for i in range(4):
        out[20 + i] = command[i]
        out[24 + i] = effectiveness[i]
    for i in range(3):
        out[28 + i] = wind[i]
        out[31 + i] = breakdown[specific_force_start + i]
        out[34 + i] = breakdown[i]  # rotor force
        out[37 + i] = breakdown[3 + i]  # rotor moment
    out[40], out[41], out[42] = armed, on_ground, crashed


assert BD_SPECIFIC_FORCE.start != 0 and BREAKDOWN_SIZE >= 6  # rotor force, rotor moment first
assert [STATE.span(p).start for p in ("euler_deg", "rate_body_rad_s", "rotor_command_rad_s", "wind_ned_m_s",
                                      "specific_force_m_s2", "rotor_force_n", "rotor_moment_nm", "armed")] == \
    [10, 13, 20, 28, 31, 34, 37, 40]
assert [FORCES.span(f"{name}").start for name, _ in _FORCE_FIELDS[:2]] == [0, 3]


@jit
def fill_body_tf(out, time_ns, state):
    """BODY_TF's values: timestamp, translation, rotation (x, y, z, w) from the state."""
    out[0] = time_ns // 1_000_000_000
    out[1] = time_ns % 1_000_000_000
    out[2], out[3], out[4] = state[0], state[1], state[2]
    out[5], out[6], out[7], out[8] = state[7], state[8], state[9], state[6]


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def warm_up() -> None:
    """Load the record kernels (see plant_sitl.app.warm_up)."""
    from sitl_common.mcap_log import queue_records

    for record in (STATE, FORCES, ACTUATORS, BODY_TF):
        record.pack(np.zeros(record.slots))
    VehicleScene().values(np.ones(4), np.ones(4))
    values = np.zeros(LOG_SIZE)
    fill_log_step(values, np.zeros(17), np.zeros(BREAKDOWN_SIZE), BD_SPECIFIC_FORCE.start, np.zeros(4), np.zeros(4),
                  np.zeros(3), False, False, False, 0, True, True)
    fill_log_actuators(values, np.zeros(32), 1, 2, 3, ARMED_MODE_FLAG)
    plan = np.array([[0, STATE.size, 0, 0, STATE._runs.shape[0], 0]], dtype=np.int64)
    queue_records(np.zeros(1024, np.uint8), np.zeros((4, 3), np.int64), np.zeros(2, np.int64), 0, values, plan, 1,
                  np.arange(STATE.slots), STATE._runs, STATE._template.copy())


# The log's source vector: every per-step record is a selection of it (one RecordSet, one
# compiled call per step). Sections: STATE, the force breakdown (FORCES), BODY_TF, ACTUATORS,
# then a copy of the bridge's sensor source vector (the sensor messages' records).
LOG_STATE = 0
LOG_FORCES = LOG_STATE + STATE.slots
LOG_TF = LOG_FORCES + FORCES.slots
LOG_ACTUATORS = LOG_TF + BODY_TF.slots
LOG_SENSORS = LOG_ACTUATORS + ACTUATORS.slots
LOG_SIZE = LOG_SENSORS + SOURCE_SIZE
_STATE_SLOTS, _TF_SLOTS = STATE.slots, BODY_TF.slots
# Record bits of the set: state, forces, body tf, actuators, then one per SENSOR_MESSAGES entry.
BIT_STATE, BIT_FORCES, BIT_TF, BIT_ACTUATORS, BIT_SENSOR0 = 0, 1, 2, 3, 4


@jit
def fill_log_step(values, state, breakdown, specific_force_start, command, effectiveness, wind, armed, on_ground,
                  crashed, time_ns, with_forces, with_tf):
    """The log's source vector at a step (STATE always; the breakdown and the body transform
    when they are logged this step)."""
    fill_state(values[LOG_STATE:LOG_STATE + _STATE_SLOTS], state, breakdown, specific_force_start, command,
               effectiveness, wind, armed, on_ground, crashed)
    if with_forces:
        for i in range(breakdown.size):
            values[LOG_FORCES + i] = breakdown[i]
    if with_tf:
        fill_body_tf(values[LOG_TF:LOG_TF + _TF_SLOTS], time_ns, state)


@jit
def fill_log_actuators(values, answer, controls_slot, mode_slot, flags_slot, armed_flag):
    """ACTUATORS' values from a decoded HIL_ACTUATOR_CONTROLS (wire-order slots)."""
    values[LOG_ACTUATORS] = answer[0]  # time_usec
    for i in range(4):
        values[LOG_ACTUATORS + 1 + i] = answer[controls_slot + i]
    values[LOG_ACTUATORS + 5] = 1.0 if int(answer[mode_slot]) & armed_flag else 0.0
    values[LOG_ACTUATORS + 6] = 1.0 if int(answer[flags_slot]) & 1 else 0.0


@jit
def step_mask(step_index: int, forces_every: int, echo_every: int) -> int:
    """The record bits `PlantLog.step` logs at a step."""
    mask = 1 << BIT_STATE
    if step_index % forces_every == 0:
        mask |= 1 << BIT_FORCES
    if step_index % echo_every == 0:
        mask |= 1 << BIT_TF
    return mask


def sensor_mask(included: tuple[bool, ...]) -> int:
    """The record bits of the sensor messages a datagram carried."""
    mask = 0
    for k, sent in enumerate(included):
        if sent:
            mask |= 1 << (BIT_SENSOR0 + k)
    return mask


class PlantLog:
    def __init__(self, path: Path, sim: Simulator, config: LogConfig = LogConfig(), live: LiveTap | None = None) -> None:
        self.mcap = McapLog(path, profile="intsmc-sitl")
        self.sim = sim
        self.config = config
        m = self.mcap
        self.live = live
        if live is not None:
            m.attach_live(live)
        state = m.record_channel("/plant/state", STATE)
        forces = m.record_channel("/plant/forces", FORCES)
        actuators = m.record_channel("/plant/actuators", ACTUATORS)
        self._commands = m.channel(
            "/plant/commands", "plant.Command",
            {"type": "object", "properties": {"message": {"type": "object"}, "sender": {"type": "string"}}},
        )
        self._events = m.channel(
            "/plant/events", "plant.Event",
            {"type": "object", "properties": {"t_s": {"type": "number"}, "kind": {"type": "string"},
                                              "description": {"type": "string"}, "event": {"type": "object"}}},
        )
        self._log = m.channel("/plant/log", fox.LOG_SCHEMA_NAME, fox.LOG_SCHEMA)
        tf = m.record_channel("/tf", BODY_TF, live=Retain(first=True))
        entries = [(state, STATE, np.arange(STATE.slots) + LOG_STATE), (forces, FORCES, np.arange(FORCES.slots) + LOG_FORCES),
                   (tf, BODY_TF, np.arange(BODY_TF.slots) + LOG_TF),
                   (actuators, ACTUATORS, np.arange(ACTUATORS.slots) + LOG_ACTUATORS)]
        # One channel and record per sensor message type; which source slots feed each.
        channels: dict[str, int] = {}
        for layout, source in zip(SENSOR_MESSAGES, SENSOR_SOURCES):
            record = message_record(layout)
            if layout.name not in channels:
                channels[layout.name] = m.record_channel(f"/plant/sensors/{layout.name}", record)
            entries.append((channels[layout.name], record, np.array(source, dtype=np.int64) + LOG_SENSORS))
        self.records = m.record_set(entries)
        self.values = np.zeros(LOG_SIZE)
        self.echo_every = config.echo_every
        self.forces_every = config.forces_every
        m.metadata("plant_config", {"json": json.dumps(to_dict(sim.config))})
        m.metadata("log_profile", {"profile": config.profile})
        self.mcap.write_bytes(tf, 0, WORLD_TF.pack(np.array([0.0, 0.0, 0.0, 0.0, 0.0, *fox.WORLD_TO_NED_ROTATION_XYZW])))
        # The 3D scene (sitl_common.scene), every SCENE_PERIOD_S at the idle moment (flush_pending).
        name, encoding, data = scene_schema()
        self._vehicle = m.binary_channel("/plant/scene/vehicle", name, encoding, data, "protobuf")
        self._flown = m.binary_channel("/plant/scene/flown_path", name, encoding, data, "protobuf", live=PATH_RETAIN)
        limits = m.record_channel("/plant/rotor_limits", ROTOR_LIMITS)
        self._limits = m.record_set([(limits, ROTOR_LIMITS, None)])
        airframe = sim.model.config.airframe
        self._limit_values = np.array([airframe.rotor_speed_min_rad_s, airframe.rotor_speed_max_rad_s])
        self._thrust_coeff = airframe.thrust_coeff_n_per_rad2_s2
        self.vehicle_scene = VehicleScene(airframe)
        self.flown_path = PathSegments("flown", FLOWN_PATH_COLOUR)
        self.scene_every = max(1, round(SCENE_PERIOD_S / sim.period_s))
        self.limits_every = self.scene_every * max(1, round(LIMITS_PERIOD_S / SCENE_PERIOD_S))
        self._scene_step = -1

    def _time_ns(self) -> int:
        return self.sim.time_us * 1000

    def step(self) -> None:
        """Ground truth (and, when due, forces and /tf) of the current step."""
        sim = self.sim
        model = sim.model
        t_ns = self._time_ns()
        mask = step_mask(sim.step_index, self.forces_every, self.echo_every)
        fill_log_step(self.values, model.state, model.breakdown, BD_SPECIFIC_FORCE.start, sim.rotor_command_rad_s,
                      model.effectiveness, sim.wind_now_ned_m_s, sim.armed, model.on_ground, model.crashed, t_ns,
                      bool(mask & (1 << BIT_FORCES)), bool(mask & (1 << BIT_TF)))
        self.records.queue(t_ns, self.values, mask)

    def sensors(self, source: np.ndarray, included: tuple[bool, ...]) -> None:
        """The messages of one sensor datagram: the bridge's source vector and which of
        SENSOR_MESSAGES it carried (logged every `echo_every` steps)."""
        if self.sim.step_index % self.echo_every:
            return
        self.values[LOG_SENSORS:LOG_SENSORS + source.size] = source
        self.records.queue(self._time_ns(), self.values, sensor_mask(included))

    def actuators(self, time_usec: int, controls, armed: bool, lockstep: bool) -> None:
        """The HIL_ACTUATOR_CONTROLS applied, every `echo_every` steps."""
        if self.sim.step_index % self.echo_every:
            return
        v = self.values
        v[LOG_ACTUATORS] = time_usec
        for i in range(min(4, len(controls))):
            v[LOG_ACTUATORS + 1 + i] = controls[i]
        v[LOG_ACTUATORS + 5], v[LOG_ACTUATORS + 6] = armed, lockstep
        self.records.queue(self._time_ns(), v, 1 << BIT_ACTUATORS)

    def answer(self, answer: np.ndarray, controls_slot: int, mode_slot: int, flags_slot: int) -> None:
        """`actuators` from a decoded HIL_ACTUATOR_CONTROLS (its wire-order values)."""
        if self.sim.step_index % self.echo_every:
            return
        fill_log_actuators(self.values, answer, controls_slot, mode_slot, flags_slot, ARMED_MODE_FLAG)
        self.records.queue(self._time_ns(), self.values, 1 << BIT_ACTUATORS)

    def command(self, msg: Any, sender: tuple[str, int], refused: str | None = None) -> None:
        """A command or parameter request received; `refused`: why nothing was done (a stranger's)."""
        record = {"message": {"type": msg.get_type(), **_fields(msg)}, "sender": f"{sender[0]}:{sender[1]}"}
        if refused is not None:
            record["refused"] = refused
        self.mcap.write(self._commands, self._time_ns(), record)

    def event(self, applied: AppliedEvent) -> None:
        e = applied.event
        record = {"t_s": applied.time_s, "kind": type(e).__name__, "description": e.describe(), "event": to_dict(e)}
        if isinstance(e, SensorFaultEvent):  # names beside the MAVLink numbers, and what is in force now
            record["sensor_fault"] = {"unit": e.unit_name, "type": e.kind.name, "instance": e.instance,
                                      "in_force": self.sim.sensor_faults.in_force()}
        self.mcap.write(self._events, round(applied.time_s * 1e9), record)

    def notice(self, level: str, text: str) -> None:
        t_ns = self._time_ns()
        self.mcap.write(self._log, t_ns, fox.log_entry(t_ns, _LEVELS.get(level, 0), text, "plant"))

    def flush_pending(self) -> None:
        """The scene when due, then the queued records into the file when due
        (McapLog.drain_queue_if_due; the live view's turn too): called right after the sensors
        are sent, so the work overlaps the flight controller's turn."""
        self._scene_if_due()
        self.mcap.drain_queue_if_due(self._time_ns())

    def _scene_if_due(self) -> None:
        step = self.sim.step_index
        if step % self.scene_every == 0 and step != self._scene_step:
            # SIGTERM (SystemExit, close_on_signals) waits until the scene is drawn and marked:
            # interrupted in between, close() would skip or redraw it, and a lockstep log would
            # depend on where the signal landed.
            old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
            try:
                self.scene()
                self._scene_step = step
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def scene(self) -> None:
        """The vehicle (μ colours, thrust arrows of the nominal μ k ω² of each rotor), each
        PATH_SEGMENT_S a segment of the flown path, each LIMITS_PERIOD_S the rotor limits."""
        t_ns = self._time_ns()
        model = self.sim.model
        state, mu = model.state, model.effectiveness
        omega = state[13:17]
        m = self.mcap
        m.queue_bytes(self._vehicle, t_ns, self.vehicle_scene.encode(t_ns, mu, mu * self._thrust_coeff * omega * omega))
        if self.sim.step_index % self.limits_every == 0:
            self._limits.queue(t_ns, self._limit_values)
        segment = self.flown_path.add(t_ns, state[0:3])
        if segment is not None:
            m.write_bytes(self._flown, t_ns, segment)

    def close(self) -> None:
        try:
            if not self.mcap.closed:
                # A lockstep plant is stopped at a moment that differs run to run, and its log
                # must not: the scene of the last step logged is drawn if it is due (the flush
                # after the sensors' send may not have run before the stop), and the unfinished
                # last path segment is not written (the full segments every PATH_SEGMENT_S carry
                # the path; at most its last 0.5 s is not drawn).
                self._scene_if_due()
        finally:
            self.mcap.close()


def _fields(msg: Any) -> dict[str, Any]:
    out = {}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, bytes):
            value = value.decode("ascii", "replace").rstrip("\x00")
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        out[name] = value
    return out
