"""The plant process: simulator + MAVLink bridge + log + a UDP port, run by one of the clocks."""

from __future__ import annotations

import math
import selectors
import sys
from pathlib import Path

from plant_sitl.bridge.clock import run_lockstep, run_realtime
from plant_sitl.bridge.mavlink_bridge import ActuatorCommand, PlantBridge
from plant_sitl.config import PlantConfig
from plant_sitl.log import PlantLog
from plant_sitl.simulator import Simulator
from sitl_common.mavlink_io import UdpEndpoint, mavlink

_SEVERITY = {
    "info": mavlink.MAV_SEVERITY_INFO,
    "warning": mavlink.MAV_SEVERITY_WARNING,
    "error": mavlink.MAV_SEVERITY_ERROR,
    "fatal": mavlink.MAV_SEVERITY_CRITICAL,
}


class PlantProcess:
    def __init__(self, config: PlantConfig, host: str, port: int, log_path: Path | None, quiet: bool = False) -> None:
        self.sim = Simulator(config)
        self.endpoint = UdpEndpoint(host, port)
        self.log = PlantLog(log_path, self.sim) if log_path is not None else None
        self.quiet = quiet
        self.bridge = PlantBridge(self.sim, self.notify)
        self.peer: tuple[str, int] | None = None
        self.resends = 0
        self.overruns = 0
        self.sim.on_event = self._on_event
        if self.log is not None:
            self.log.step()

    # ------------------------------------------------------------------ reporting
    def notify(self, level: str, text: str) -> None:
        if self.log is not None:
            self.log.notice(level, text)
        if not self.quiet or level in ("error", "fatal"):
            print(f"[plant {self.sim.time_s:9.3f} s] {level}: {text}", file=sys.stderr, flush=True)
        if self.peer is not None and level != "debug":
            self.endpoint.send(self.bridge.status_text(_SEVERITY.get(level, 6), text), self.peer)

    def _on_event(self, applied) -> None:
        if self.log is not None:
            self.log.event(applied)
        self.notify("info", f"t = {applied.time_s:.3f} s: {applied.event.describe()}")

    # ------------------------------------------------------------------ I/O
    def send_to_peer(self, data: bytes) -> None:
        if self.peer is not None:
            self.endpoint.send(data, self.peer)

    def sensor_datagram(self) -> bytes:
        data = self.bridge.sensor_datagram()
        if self.log is not None:
            self.log.sensors(self.bridge.sent)
        return data

    def after_send(self) -> None:
        """Work that may wait until the sensors are on their way: the log's queued encoding
        (it then overlaps the flight controller's turn)."""
        if self.log is not None:
            self.log.flush_pending()

    def drain(self) -> list[ActuatorCommand]:
        """Handle every pending datagram; return the actuator commands among them."""
        commands: list[ActuatorCommand] = []
        while (datagram := self.endpoint.receive()) is not None:
            incoming = self.bridge.handle_datagram(datagram.data)
            if incoming.is_peer_traffic and self.peer != datagram.sender:
                if self.peer is not None:
                    self.notify("warning", f"simulator peer changed from {self.peer} to {datagram.sender}")
                self.peer = datagram.sender
            for reply in incoming.replies:
                self.endpoint.send(reply, datagram.sender)
            if self.log is not None:
                for msg in self.bridge.last_requests:
                    self.log.command(msg, datagram.sender)
            commands.extend(incoming.actuators)
        return commands

    def wait_for_peer(self, selector: selectors.BaseSelector) -> None:
        while self.peer is None:
            selector.select(timeout=0.5)
            self.drain()

    # ------------------------------------------------------------------ stepping
    def apply_actuators(self, command: ActuatorCommand) -> None:
        """The command for the current step. Only applied commands are logged: duplicates (a
        re-sent step answered twice) depend on timing, and the log must not."""
        self.sim.set_actuators(command.controls, command.armed)
        if self.log is not None:
            self.log.actuators(command.time_usec, command.controls, command.armed, command.lockstep_flag)

    def advance(self) -> None:
        self.sim.step()
        crash = self.sim.new_crash()
        if crash is not None:
            self.notify("fatal", f"CRASH at t = {self.sim.time_s:.3f} s: {crash}")
        if self.log is not None:
            self.log.step()

    def run(self, duration_s: float | None) -> None:
        end_step = None if duration_s is None or not math.isfinite(duration_s) else round(duration_s / self.sim.period_s)
        if self.sim.config.clock.mode == "lockstep":
            run_lockstep(self, end_step)
        else:
            run_realtime(self, end_step)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
        self.endpoint.close()
