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
| /fc/log          | foxglove.Log: everything the FC says as STATUSTEXT, and more               |
| /fc/mavlink/in   | every message received on the GCS and API links, at its arrival            |

Everything except /fc/mavlink/in is a function of simulated time and inputs (deterministic in
lockstep); arrival times on the GCS links depend on the wall clock. Offboard setpoints are not
logged on arrival (a scripted run streams 500 per second): the ground logs what it sent
(ground.mcap /ground/setpoints) and /fc/control holds the reference the FC derived from them.

/fc/control is written at 500 Hz with ~150 numbers per record, so it is not built as a dict and
JSON-encoded: `control_values` gathers the numbers flat (one `.tolist()` per vector) and a
`JsonTemplate` per (mode, output) formats them, which gives the same JSON text as encoding
`control_record`'s dict (non-finite numbers still go through the general encoder, as null).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

from fc.quadrotor.cascade import DIAGNOSTIC_LAYOUT
from sitl_common import foxglove_schemas as fox
from sitl_common.mcap_log import Const, JsonTemplate, McapLog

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
        self.log = m.channel("/fc/log", fox.LOG_SCHEMA_NAME, fox.LOG_SCHEMA)
        self.mavlink_in = m.channel("/fc/mavlink/in", "fc.MavlinkIn", _OBJECT)
        self._last_status: tuple | None = None

    def step(self, time_us: int, est, vehicle, cascade, output) -> None:
        self.mcap.write_template(self.control, time_us * 1000, *control_values(est, vehicle, cascade, output))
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


_ESTIMATE_LAYOUT = (
    ("position_ned_m", 3), ("velocity_ned_m_s", 3), ("euler_rad", 3), ("rate_body_rad_s", 3),
    ("specific_force_m_s2", 3), ("accel_ned_m_s2", 3), ("rotor_speed_rad_s", 4),
)
_REFERENCE_LAYOUT = (
    ("position_ned_m", 3), ("velocity_ned_m_s", 3), ("accel_ned_m_s2", 3), ("yaw_rad", "number"),
    ("yaw_rate_rad_s", "number"), ("yaw_accel_rad_s2", "number"),
)


@functools.lru_cache(maxsize=None)
def _control_template(mode: str, output: str, n_controls: int) -> JsonTemplate:
    """The /fc/control layout for one flight mode and output mode (the strings are constants of
    the template); with the cascade's diagnostics when it ran (output "control")."""
    layout = [
        ("t_s", "number"), ("mode", Const(mode)), ("armed", "bool"), ("output", Const(output)),
        ("landed_state", "number"), ("estimate", _ESTIMATE_LAYOUT), ("reference", _REFERENCE_LAYOUT),
        ("controls", n_controls),
    ]
    if output == "control":
        layout += DIAGNOSTIC_LAYOUT
    return JsonTemplate(layout)


def control_values(est, vehicle, cascade, output) -> tuple[JsonTemplate, tuple]:
    """The /fc/control record of one step as (template, flat values)."""
    c = vehicle.commander
    ref = c.reference
    values = (
        est.time_us / 1e6, c.armed, int(c.landed_state),
        *est.position_ned_m.tolist(), *est.velocity_ned_m_s.tolist(), *est.euler_rad.tolist(),
        *est.rate_body_rad_s.tolist(), *est.specific_force_body_m_s2.tolist(), *est.accel_ned_m_s2.tolist(),
        *est.rotor_speed_rad_s.tolist(),
        *ref.position_ned_m.tolist(), *ref.velocity_ned_m_s.tolist(), *ref.accel_ned_m_s2.tolist(),
        ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_accel_rad_s2,
        *output.controls,
    )
    if output.mode == "control":
        values += cascade.diagnostic_values()
    return _control_template(c.mode.name, output.mode, len(output.controls)), values


def control_record(est, vehicle, cascade, output) -> dict[str, Any]:
    """The /fc/control record of one step as a dict (what `FcLog.step` writes)."""
    template, values = control_values(est, vehicle, cascade, output)
    return template.to_dict(values)
