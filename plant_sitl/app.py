"""The plant process: simulator + MAVLink bridge + log + a UDP port, run by one of the clocks."""

from __future__ import annotations

import dataclasses
import math
import selectors
import sys
from pathlib import Path

from plant_sitl.bridge.clock import ClockCounters, run_lockstep, run_realtime
from plant_sitl.bridge.fast_step import FastStep
from plant_sitl.bridge.mavlink_bridge import ActuatorCommand, PlantBridge
from plant_sitl.config import PlantConfig, StartConfig
from plant_sitl.log import PlantLog
from plant_sitl.simulator import Simulator
from sitl_common.mavlink_io import UdpEndpoint, mavlink

_SEVERITY = {
    "info": mavlink.MAV_SEVERITY_INFO,
    "warning": mavlink.MAV_SEVERITY_WARNING,
    "error": mavlink.MAV_SEVERITY_ERROR,
    "fatal": mavlink.MAV_SEVERITY_CRITICAL,
}


def warm_up(config: PlantConfig) -> None:
    """Load every per-step kernel (numba cache, or compile after a change) before the port is
    announced, explicitly, once per process: a throwaway simulator of the same configuration
    steps once in the air and once on the ground, encodes its sensors, applies an answer and
    encodes the log records. Without this the first step would take tens of milliseconds and a
    flight controller's first commands could arrive before any sensor data."""
    from plant_sitl import log
    from sitl_common.mavlink_io import make_codec

    answer = mavlink.MAVLink_hil_actuator_controls_message(0, [0.5] * 4 + [0.0] * 12, 128, 1).pack(make_codec(1, 1))
    for start in (StartConfig(in_air=True, position_ned_m=(0.0, 0.0, -2.0)), StartConfig()):
        sim = Simulator(dataclasses.replace(config, start=start))
        bridge = PlantBridge(sim, lambda level, text: None)
        bridge.sensor_datagram()
        bridge.lockstep_answer(answer, sim.time_us)
        sim.step()
    log.warm_up()
    if config.clock.fast_step:
        from plant_sitl.bridge import fast_step

        fast_step.warm_up(PlantProcess(dataclasses.replace(config, clock=dataclasses.replace(config.clock, fast_step=False)),
                                       "127.0.0.1", 0, None, quiet=True, warm=False))


class PlantProcess:
    def __init__(self, config: PlantConfig, host: str, port: int, log_path: Path | None, quiet: bool = False,
                 warm: bool = True) -> None:
        if warm:
            warm_up(config)
        self.sim = Simulator(config)
        self.endpoint = UdpEndpoint(host, port)
        self.log = PlantLog(log_path, self.sim, config.log) if log_path is not None else None
        self.quiet = quiet
        self.bridge = PlantBridge(self.sim, self.notify)
        self.peer: tuple[str, int] | None = None
        self.counters = ClockCounters()
        # One datagram or None (the clock's receive: the endpoint's own method, no extra call per poll).
        self.receive = self.endpoint.receive_raw
        self.sim.on_event = self._on_event
        # The lockstep loop's compiled step (bridge/fast_step.py); None: every step in Python.
        self.fast_step: FastStep | None = FastStep(self) if config.clock.fast_step else None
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

    # ------------------------------------------------------------------ what the clock sees (bridge/clock.py)
    @property
    def step_index(self) -> int:
        return self.sim.step_index

    @property
    def time_us(self) -> int:
        return self.sim.time_us

    @property
    def period_s(self) -> float:
        return self.sim.period_s

    @property
    def armed(self) -> bool:
        return self.sim.armed

    def fileno(self) -> int:
        return self.endpoint.sock.fileno()

    def stop_rotors(self) -> None:
        self.sim.stop_rotors()

    # ------------------------------------------------------------------ I/O
    def send_to_peer(self, data: bytes) -> None:
        if self.peer is not None:
            self.endpoint.send(data, self.peer)

    def sensor_datagram(self) -> bytes:
        data = self.bridge.sensor_datagram()
        if self.log is not None:
            self.log.sensors(self.bridge.source, self.bridge.included)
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
            commands.extend(self.handle(datagram.data, datagram.sender))
        return commands

    def handle(self, data: bytes, sender: tuple[str, int]) -> list[ActuatorCommand]:
        """One datagram: replies go back to the sender; returns its actuator commands."""
        incoming = self.bridge.handle_datagram(data)
        if incoming.is_peer_traffic and self.peer != sender:
            if self.peer is not None:
                self.notify("warning", f"simulator peer changed from {self.peer} to {sender}")
            self.peer = sender
        for reply in incoming.replies:
            self.endpoint.send(reply, sender)
        if self.log is not None:
            for msg in self.bridge.last_requests:
                self.log.command(msg, sender)
        return incoming.actuators

    def answer_applied(self) -> None:
        """The lockstep fast path applied the current step's answer (`PlantBridge.lockstep_answer`):
        log it as `apply_actuators` would."""
        if self.log is not None:
            b = self.bridge
            self.log.answer(b.answer_values, b.controls_slot, b.mode_slot, b.flags_slot)

    def take_answer(self, data: bytes, target_us: int, want_next: bool = True):
        """A datagram from the peer while step `target_us` waits for its answer: if it is that
        answer (the plain lockstep one), apply it, advance the step and return the next sensor
        datagram (b"" when `want_next` is False: the run ends); else None, nothing changed (hand
        it to `handle`). The compiled step (bridge/fast_step.py) takes it when it can."""
        fast = self.fast_step
        if fast is not None:
            result = fast.step(data, target_us, want_next)
            if result is not None:
                if result is ...:
                    return self.sensor_datagram() if want_next else b""
                return result
        if not self.bridge.lockstep_answer(data, target_us):
            return None
        self.answer_applied()
        self.advance()
        return self.sensor_datagram() if want_next else b""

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
        self.finish_advance()

    def finish_advance(self) -> None:
        """`advance` once the simulator has stepped: the crash check and the step's log."""
        crash = self.sim.new_crash()
        if crash is not None:
            self.notify("fatal", f"CRASH at t = {self.sim.time_s:.3f} s: {crash}")
        if self.log is not None:
            self.log.step()

    def run(self, duration_s: float | None) -> None:
        end_step = None if duration_s is None or not math.isfinite(duration_s) else round(duration_s / self.sim.period_s)
        clock = self.sim.config.clock
        run = run_lockstep if clock.mode == "lockstep" else run_realtime
        run(self, clock, end_step, self.counters)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
        self.endpoint.close()
