"""What the plant writes to `logs/<run>/plant.mcap` (simulated time stamps, JSON channels).

| topic                    | content                                                        |
|--------------------------|----------------------------------------------------------------|
| /plant/state             | ground truth each step: P, V, q, Euler, Ω, ω, commands, μ, wind |
| /plant/forces            | body forces and moments: rotor (thrust, torque), aerodynamic, gyroscopic; specific force, Ω̇ |
| /plant/sensors/<MSG>     | every sensor message sent (HIL_SENSOR, ODOMETRY, RAW_RPM, HIL_GPS, HIL_STATE_QUATERNION) |
| /plant/actuators         | every HIL_ACTUATOR_CONTROLS received                           |
| /plant/commands          | every command / parameter request received and its result      |
| /plant/events            | events applied (faults, wind, reset) at their effect time      |
| /plant/log               | foxglove.Log: notices, warnings, crashes                       |
| /tf                      | foxglove.FrameTransform world → ned (static) and ned → body     |

The per-step records (state, forces, tf, sensor messages, actuators) are written with
`JsonTemplate`s from the values at hand (one %-format each, no dict, no `.tolist()` per field):
the same topics, keys, order and JSON text as encoding the equivalent dicts, several times
cheaper (bench/plant_step.py). Non-finite numbers still go through the general encoder (→ null).

Deferred encoding: `step`, `sensors` and `actuators` capture their values at once but queue the
encoding; `flush_pending()` writes the queue. The lockstep loop calls it right after sending the
sensors, so the JSON work overlaps the flight controller's turn instead of lengthening the round
trip. Every other write, `close()` and a queue longer than a few steps flush it first, so the
file is the same (same records, order and log times) as writing at once; a SIGKILL loses at most
the queued steps beyond what the flush period already allows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


from plant_sitl.physics.dynamics import (
    BD_AERO_FORCE,
    BD_AERO_MOMENT,
    BD_AIRSPEED,
    BD_ANGULAR_ACCEL,
    BD_GYRO_MOMENT,
    BD_ROTOR_FORCE,
    BD_ROTOR_MOMENT,
    BD_SPECIFIC_FORCE,
)
from plant_sitl.simulator import AppliedEvent, Simulator
from sitl_common import foxglove_schemas as fox
from sitl_common.config_io import to_dict
from sitl_common.fast_codec import FastMessage
from sitl_common.mcap_log import Const, JsonTemplate, McapLog

_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

_STATE_FIELDS = {
    "t_s": "number", "position_ned_m": "array", "velocity_ned_m_s": "array",
    "quaternion_wxyz": "array", "euler_deg": "array", "rate_body_rad_s": "array",
    "rotor_speed_rad_s": "array", "rotor_command_rad_s": "array", "armed": "boolean",
    "effectiveness": "array", "wind_ned_m_s": "array", "on_ground": "boolean", "crashed": "boolean",
}
_FORCE_FIELDS = {
    "rotor_force_n": "array", "rotor_moment_nm": "array", "aero_force_n": "array",
    "aero_moment_nm": "array", "gyro_moment_nm": "array", "airspeed_body_m_s": "array",
    "specific_force_m_s2": "array", "angular_accel_rad_s2": "array",
}

# Templates of the per-step records; values in the order `PlantLog.step` / `actuators` give them.
_STATE_TEMPLATE = JsonTemplate([
    ("t_s", "number"), ("position_ned_m", 3), ("velocity_ned_m_s", 3), ("quaternion_wxyz", 4),
    ("euler_deg", 3), ("rate_body_rad_s", 3), ("rotor_speed_rad_s", 4), ("rotor_command_rad_s", 4),
    ("armed", "bool"), ("effectiveness", 4), ("wind_ned_m_s", 3), ("on_ground", "bool"),
    ("crashed", "bool"),
])
_FORCES_TEMPLATE = JsonTemplate([(name, 3) for name in _FORCE_FIELDS])  # breakdown order
_BODY_TF_TEMPLATE = JsonTemplate([  # fox.frame_transform(t, "ned", "body", p, q_xyzw)
    ("timestamp", [("sec", "number"), ("nsec", "number")]),
    ("parent_frame_id", Const("ned")),
    ("child_frame_id", Const("body")),
    ("translation", [("x", "number"), ("y", "number"), ("z", "number")]),
    ("rotation", [("x", "number"), ("y", "number"), ("z", "number"), ("w", "number")]),
])
_ACTUATORS_TEMPLATE = JsonTemplate([
    ("time_usec", "number"), ("controls", 4), ("armed", "bool"), ("lockstep", "bool"),
])
# The forces record is the whole breakdown vector, in order: its fields must be its 3-vectors.
assert [BD_ROTOR_FORCE, BD_ROTOR_MOMENT, BD_AERO_FORCE, BD_AERO_MOMENT, BD_GYRO_MOMENT,
        BD_AIRSPEED, BD_SPECIFIC_FORCE, BD_ANGULAR_ACCEL] == [slice(3 * i, 3 * i + 3) for i in range(8)]
assert len(_FORCE_FIELDS) == 8
_NS_PER_S = 1_000_000_000
_MAX_PENDING_BATCHES = 8  # queued (time, records) groups before an automatic flush


def _euler_deg(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """np.degrees(sitl_common.rotations.quat_to_euler(q)) on Python floats (same operations)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = 2.0 * (w * y - z * x)
    pitch = math.asin(min(1.0, max(-1.0, sin_pitch)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


class PlantLog:
    def __init__(self, path: Path, sim: Simulator) -> None:
        self.mcap = McapLog(path, profile="intsmc-sitl")
        self.sim = sim
        m = self.mcap
        self._state = m.channel("/plant/state", "plant.State", fox.json_schema_for(_STATE_FIELDS))
        self._forces = m.channel("/plant/forces", "plant.Forces", fox.json_schema_for(_FORCE_FIELDS))
        self._actuators = m.channel(
            "/plant/actuators", "plant.ActuatorControls",
            fox.json_schema_for({"time_usec": "integer", "controls": "array", "armed": "boolean", "lockstep": "boolean"}),
        )
        self._commands = m.channel(
            "/plant/commands", "plant.Command",
            {"type": "object", "properties": {"message": {"type": "object"}, "sender": {"type": "string"}}},
        )
        self._events = m.channel(
            "/plant/events", "plant.Event",
            {"type": "object", "properties": {"t_s": {"type": "number"}, "kind": {"type": "string"}, "description": {"type": "string"}, "event": {"type": "object"}}},
        )
        self._log = m.channel("/plant/log", fox.LOG_SCHEMA_NAME, fox.LOG_SCHEMA)
        self._tf = m.channel("/tf", fox.FRAME_TRANSFORM_SCHEMA_NAME, fox.FRAME_TRANSFORM_SCHEMA)
        self._sensor_channels: dict[str, tuple[int, JsonTemplate]] = {}
        # Queued per-step records: (log time ns, [(channel, template, values), …]).
        self._pending: list[tuple[int, list[tuple[int, JsonTemplate, tuple]]]] = []
        m.metadata("plant_config", {"json": json.dumps(to_dict(sim.config))})
        self.mcap.write(self._tf, 0, fox.world_to_ned_transform(0))

    def _time_ns(self) -> int:
        return self.sim.time_us * 1000

    def _queue(self, t_ns: int, items: list[tuple[int, JsonTemplate, tuple]]) -> None:
        pending = self._pending
        if pending and pending[-1][0] == t_ns:
            pending[-1][1].extend(items)
            return
        if len(pending) >= _MAX_PENDING_BATCHES:
            self.flush_pending()
        pending.append((t_ns, items))

    def flush_pending(self) -> None:
        """Encode and write the queued per-step records (see the module docstring)."""
        pending = self._pending
        while pending:
            t_ns, items = pending.pop(0)  # popped first: a signal mid-write never repeats it
            self.mcap.write_templates(t_ns, items)

    def step(self) -> None:
        """Ground truth and forces of the current step."""
        sim = self.sim
        model = sim.model
        t_ns = self._time_ns()
        s = model.state.tolist()
        w, x, y, z = s[6:10]
        sec, nsec = divmod(t_ns, _NS_PER_S)
        self._queue(t_ns, [
            (self._state, _STATE_TEMPLATE, (
                sim.time_s, *s[0:10], *_euler_deg(w, x, y, z), *s[10:17],
                *sim.rotor_command_rad_s.tolist(), sim.armed, *model.effectiveness.tolist(),
                *sim.wind_now_ned_m_s.tolist(), model.on_ground, model.crashed,
            )),
            (self._forces, _FORCES_TEMPLATE, tuple(model.breakdown.tolist())),
            (self._tf, _BODY_TF_TEMPLATE, (sec, nsec, s[0], s[1], s[2], x, y, z, w)),
        ])

    def sensors(self, sent: list[tuple[FastMessage, tuple]]) -> None:
        """The messages of one sensor datagram: (packer, values in wire order), as
        `PlantBridge.sent` lists them; one channel per message type."""
        t_ns = self._time_ns()
        items = []
        channels = self._sensor_channels
        for packer, values in sent:
            entry = channels.get(packer.name)
            if entry is None:
                # First of its kind: the earlier messages go first, then the channel record.
                self._queue(t_ns, items)
                self.flush_pending()
                items = []
                kind = packer.name
                channel = self.mcap.channel(f"/plant/sensors/{kind}", f"mavlink.{kind}", {"type": "object"})
                entry = channels[kind] = (channel, packer.json_template())
            items.append((entry[0], entry[1], values))
        self._queue(t_ns, items)

    def actuators(self, time_usec: int, controls: list[float], armed: bool, lockstep: bool) -> None:
        if len(controls) == 4:
            self._queue(self._time_ns(), [(self._actuators, _ACTUATORS_TEMPLATE, (time_usec, *controls, armed, lockstep))])
            return
        self.flush_pending()
        self.mcap.write(self._actuators, self._time_ns(), {
            "time_usec": time_usec, "controls": controls, "armed": armed, "lockstep": lockstep,
        })

    def command(self, msg: Any, sender: tuple[str, int]) -> None:
        self.flush_pending()
        self.mcap.write(self._commands, self._time_ns(), {
            "message": {"type": msg.get_type(), **_fields(msg)}, "sender": f"{sender[0]}:{sender[1]}",
        })

    def event(self, applied: AppliedEvent) -> None:
        e = applied.event
        self.flush_pending()
        self.mcap.write(self._events, round(applied.time_s * 1e9), {
            "t_s": applied.time_s, "kind": type(e).__name__, "description": e.describe(), "event": to_dict(e),
        })

    def notice(self, level: str, text: str) -> None:
        t_ns = self._time_ns()
        self.flush_pending()
        self.mcap.write(self._log, t_ns, fox.log_entry(t_ns, _LEVELS.get(level, 0), text, "plant"))

    def close(self) -> None:
        try:
            self.flush_pending()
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
