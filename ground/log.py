"""`logs/<run>/ground.mcap`: what the ground sent and what it heard.

| topic                  | content                                                          |
|------------------------|------------------------------------------------------------------|
| /ground/setpoints      | every SET_POSITION_TARGET_LOCAL_NED, at the FC time it applies    |
| /ground/reference      | the trajectory's P, V, A, ψ at each setpoint (what the metrics use) |
| /ground/commands       | every command sent and its COMMAND_ACK                            |
| /ground/telemetry      | LOCAL_POSITION_NED and ATTITUDE from the FC, at their time_boot_ms |
| /ground/statustext     | STATUSTEXT received (stamped with the FC time last seen: arrival)  |
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sitl_common.mcap_log import McapLog

_OBJECT = {"type": "object"}


class GroundLog:
    def __init__(self, path: Path) -> None:
        self.mcap = McapLog(path, profile="intsmc-sitl")
        m = self.mcap
        self.setpoints = m.channel("/ground/setpoints", "ground.Setpoint", _OBJECT)
        self.reference = m.channel("/ground/reference", "ground.Reference", _OBJECT)
        self.commands = m.channel("/ground/commands", "ground.Command", _OBJECT)
        self.telemetry = m.channel("/ground/telemetry", "ground.Telemetry", _OBJECT)
        self.statustext = m.channel("/ground/statustext", "ground.StatusText", _OBJECT)

    def write(self, channel: int, time_us: int, record: dict[str, Any]) -> None:
        self.mcap.write(channel, max(0, int(time_us)) * 1000, record)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.mcap.metadata(name, data)

    def close(self) -> None:
        self.mcap.close()
