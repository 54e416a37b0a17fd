"""What the FC writes to `logs/<run>/fc.mcap` (simulated time stamps, JSON channels).

| topic            | content (per control step unless noted)                                   |
|------------------|---------------------------------------------------------------------------|
| /fc/control      | the state used by the controllers, the reference (P, V, A, ψ), the outer   |
|                  | loop (e, ė, s, v_eq, v_s, ÿ0, u0, Δu, ε, u_tr), the command conversion     |
|                  | (φ_r, θ_r, ψ_r, T_r, η_c and its rates), the inner loop (the same signals), |
|                  | rotor commands before and after the limits, the HIL controls sent          |
| /fc/status       | mode, arming, landed state, flying (on change)                             |
| /fc/commands     | every command received, where from, and its result                         |
| /fc/params       | every parameter set (accepted or refused, with the reason)                 |
| /fc/setpoints    | every offboard setpoint when it is applied                                 |
| /fc/log          | foxglove.Log: everything the FC says as STATUSTEXT, and more               |
| /fc/mavlink/in   | every message received on the GCS and API links, at its arrival            |

Everything except /fc/mavlink/in is a function of simulated time and inputs (deterministic in
lockstep); arrival times on the GCS links depend on the wall clock.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sitl_common import foxglove_schemas as fox
from sitl_common.mcap_log import McapLog

_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_OBJECT = {"type": "object"}


class FcLog:
    def __init__(self, path: Path) -> None:
        self.mcap = McapLog(path, profile="intsmc-sitl")
        m = self.mcap
        self.control = m.channel("/fc/control", "fc.Control", _OBJECT)
        self.status = m.channel("/fc/status", "fc.Status", _OBJECT)
        self.commands = m.channel("/fc/commands", "fc.Command", _OBJECT)
        self.params = m.channel("/fc/params", "fc.Param", _OBJECT)
        self.setpoints = m.channel("/fc/setpoints", "fc.Setpoint", _OBJECT)
        self.log = m.channel("/fc/log", fox.LOG_SCHEMA_NAME, fox.LOG_SCHEMA)
        self.mavlink_in = m.channel("/fc/mavlink/in", "fc.MavlinkIn", _OBJECT)
        self._last_status: tuple | None = None

    def step(self, time_us: int, est, vehicle, cascade, output) -> None:
        self.mcap.write(self.control, time_us * 1000, control_record(est, vehicle, cascade, output))
        status = (vehicle.commander.mode.name, vehicle.commander.armed, int(vehicle.commander.landed_state), output.mode)
        if status != self._last_status:
            self._last_status = status
            self.mcap.write(self.status, time_us * 1000, {
                "mode": status[0], "armed": status[1], "landed_state": status[2], "output": status[3],
                "scripted": vehicle.scripted, "horizon_us": vehicle.session_horizon_us,
            })

    def write(self, channel: int, time_us: int, record: dict[str, Any]) -> None:
        self.mcap.write(channel, time_us * 1000, record)

    def notice(self, time_us: int, level: str, text: str) -> None:
        self.mcap.write(self.log, time_us * 1000, fox.log_entry(time_us * 1000, _LEVELS.get(level, 0), text, "fc"))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.mcap.metadata(name, data)

    def close(self) -> None:
        self.mcap.close()


def message_fields(msg: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": msg.get_type(), "src": [msg.get_srcSystem(), msg.get_srcComponent()]}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, bytes):
            value = value.decode("ascii", "replace").rstrip("\x00")
        elif isinstance(value, bytearray):  # raw payloads, e.g. UNKNOWN_<id> from robust parsing
            value = list(value)
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        out[name] = value
    return out


def _vec(a) -> list[float]:
    return [float(x) for x in a]


def control_record(est, vehicle, cascade, output) -> dict[str, Any]:
    c = vehicle.commander
    ref = c.reference
    record: dict[str, Any] = {
        "t_s": est.time_us / 1e6,
        "mode": c.mode.name, "armed": c.armed, "output": output.mode, "landed_state": int(c.landed_state),
        "estimate": {
            "position_ned_m": _vec(est.position_ned_m), "velocity_ned_m_s": _vec(est.velocity_ned_m_s),
            "euler_rad": _vec(est.euler_rad), "rate_body_rad_s": _vec(est.rate_body_rad_s),
            "specific_force_m_s2": _vec(est.specific_force_body_m_s2), "accel_ned_m_s2": _vec(est.accel_ned_m_s2),
            "rotor_speed_rad_s": _vec(est.rotor_speed_rad_s),
        },
        "reference": {
            "position_ned_m": _vec(ref.position_ned_m), "velocity_ned_m_s": _vec(ref.velocity_ned_m_s),
            "accel_ned_m_s2": _vec(ref.accel_ned_m_s2), "yaw_rad": ref.yaw_rad,
            "yaw_rate_rad_s": ref.yaw_rate_rad_s, "yaw_accel_rad_s2": ref.yaw_accel_rad_s2,
        },
        "controls": output.controls,
    }
    if output.mode == "control":
        record.update(cascade.diagnostics())
    return record
