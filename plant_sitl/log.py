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
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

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
from sitl_common.mcap_log import McapLog
from sitl_common.rotations import quat_to_euler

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
        self._sensor_channels: dict[str, int] = {}
        m.metadata("plant_config", {"json": json.dumps(to_dict(sim.config))})
        self.mcap.write(self._tf, 0, fox.world_to_ned_transform(0))

    def _time_ns(self) -> int:
        return self.sim.time_us * 1000

    def step(self) -> None:
        """Ground truth and forces of the current step."""
        sim = self.sim
        model = sim.model
        t_ns = self._time_ns()
        s = model.state
        bd = model.breakdown
        q = s[6:10]
        self.mcap.write(self._state, t_ns, {
            "t_s": sim.time_s,
            "position_ned_m": s[0:3].tolist(),
            "velocity_ned_m_s": s[3:6].tolist(),
            "quaternion_wxyz": q.tolist(),
            "euler_deg": np.degrees(quat_to_euler(q)).tolist(),
            "rate_body_rad_s": s[10:13].tolist(),
            "rotor_speed_rad_s": s[13:17].tolist(),
            "rotor_command_rad_s": sim.rotor_command_rad_s.tolist(),
            "armed": sim.armed,
            "effectiveness": model.effectiveness.tolist(),
            "wind_ned_m_s": sim.wind_now_ned_m_s.tolist(),
            "on_ground": model.on_ground,
            "crashed": model.crashed,
        })
        self.mcap.write(self._forces, t_ns, {
            "rotor_force_n": bd[BD_ROTOR_FORCE].tolist(),
            "rotor_moment_nm": bd[BD_ROTOR_MOMENT].tolist(),
            "aero_force_n": bd[BD_AERO_FORCE].tolist(),
            "aero_moment_nm": bd[BD_AERO_MOMENT].tolist(),
            "gyro_moment_nm": bd[BD_GYRO_MOMENT].tolist(),
            "airspeed_body_m_s": bd[BD_AIRSPEED].tolist(),
            "specific_force_m_s2": bd[BD_SPECIFIC_FORCE].tolist(),
            "angular_accel_rad_s2": bd[BD_ANGULAR_ACCEL].tolist(),
        })
        self.mcap.write(self._tf, t_ns, fox.frame_transform(
            t_ns, "ned", "body", s[0:3].tolist(), [q[1], q[2], q[3], q[0]],
        ))

    def sensors(self, messages: list[Any]) -> None:
        t_ns = self._time_ns()
        for msg in messages:
            kind = msg.get_type()
            channel = self._sensor_channels.get(kind)
            if channel is None:
                channel = self.mcap.channel(f"/plant/sensors/{kind}", f"mavlink.{kind}", {"type": "object"})
                self._sensor_channels[kind] = channel
            self.mcap.write(channel, t_ns, _fields(msg))

    def actuators(self, time_usec: int, controls: list[float], armed: bool, lockstep: bool) -> None:
        self.mcap.write(self._actuators, self._time_ns(), {
            "time_usec": time_usec, "controls": controls, "armed": armed, "lockstep": lockstep,
        })

    def command(self, msg: Any, sender: tuple[str, int]) -> None:
        self.mcap.write(self._commands, self._time_ns(), {
            "message": {"type": msg.get_type(), **_fields(msg)}, "sender": f"{sender[0]}:{sender[1]}",
        })

    def event(self, applied: AppliedEvent) -> None:
        e = applied.event
        self.mcap.write(self._events, round(applied.time_s * 1e9), {
            "t_s": applied.time_s, "kind": type(e).__name__, "description": e.describe(), "event": to_dict(e),
        })

    def notice(self, level: str, text: str) -> None:
        t_ns = self._time_ns()
        self.mcap.write(self._log, t_ns, fox.log_entry(t_ns, _LEVELS.get(level, 0), text, "plant"))

    def close(self) -> None:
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
