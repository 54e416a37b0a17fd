"""A minimal pymavlink peer of the plant: the flight controller's side of PX4's simulator
protocol, driven step by step from the test (no controller logic)."""

from __future__ import annotations

import selectors
import time
from dataclasses import dataclass, field

from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink
from sitl_common.sim_protocol import ARMED_MODE_FLAG, HIL_MODE_FLAG, LOCKSTEP_FLAG


@dataclass
class Step:
    time_usec: int
    messages: dict[str, list] = field(default_factory=dict)

    def one(self, kind: str):
        return self.messages[kind][0]


class SimPeer:
    def __init__(self, plant_address: tuple[str, int], system_id: int = 1, component_id: int = 1) -> None:
        self.endpoint = UdpEndpoint()
        self.codec = make_codec(system_id, component_id)
        self.plant = plant_address
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.endpoint.sock, selectors.EVENT_READ)
        self.other: list = []  # non-sensor messages received (ACKs, PARAM_VALUE, STATUSTEXT)
        self.last_time_usec = -1
        self.last_actuation = None

    def send(self, msg) -> None:
        self.endpoint.send(msg.pack(self.codec), self.plant)

    def hello(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3))

    def receive(self, timeout_s: float) -> list:
        """Messages of the datagrams that arrive within timeout_s (at least one datagram)."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return []
            if self.selector.select(timeout=remaining):
                out = []
                while (d := self.endpoint.receive()) is not None:
                    out.extend(self.codec.parse_buffer(d.data) or [])
                if out:
                    return out

    def next_step(self, timeout_s: float = 10.0, skip_resent: bool = True) -> Step:
        """Wait for the next sensor burst (one HIL_SENSOR and its companions)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg in self.receive(deadline - time.monotonic()):
                kind = msg.get_type()
                if kind == "HIL_SENSOR":
                    step = Step(msg.time_usec, {"HIL_SENSOR": [msg]})
                    self._pending = step
                elif kind in ("ODOMETRY", "RAW_RPM", "HIL_GPS", "HIL_STATE_QUATERNION") and getattr(self, "_pending", None):
                    self._pending.messages.setdefault(kind, []).append(msg)
                else:
                    self.other.append(msg)
            step = getattr(self, "_pending", None)
            if step is not None:
                self._pending = None
                if skip_resent and step.time_usec <= self.last_time_usec:
                    # The plant re-sent a step we already answered (our answer was late or lost):
                    # answer it again, as a flight controller must, and wait for the next one.
                    if step.time_usec == self.last_time_usec and self.last_actuation is not None:
                        self.send(self.last_actuation)
                    continue
                self.last_time_usec = step.time_usec
                return step
        raise TimeoutError("no sensor step from the plant")

    def actuate(self, time_usec: int, controls: list[float], armed: bool = True) -> None:
        mode = HIL_MODE_FLAG | (ARMED_MODE_FLAG if armed else 0)
        msg = mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, list(controls) + [0.0] * (16 - len(controls)), mode, LOCKSTEP_FLAG)
        if time_usec == self.last_time_usec:
            self.last_actuation = msg
        self.send(msg)

    def wait_for(self, kind: str, timeout_s: float = 5.0, predicate=lambda m: True):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i, msg in enumerate(self.other):
                if msg.get_type() == kind and predicate(msg):
                    return self.other.pop(i)
            for msg in self.receive(min(0.05, max(0.0, deadline - time.monotonic()))):
                self.other.append(msg)
        raise TimeoutError(f"no {kind} within {timeout_s} s")

    def close(self) -> None:
        self.endpoint.close()
