"""A minimal pymavlink peer of the plant: the flight controller's side of PX4's simulator
protocol, driven step by step from the test (no controller logic). Sensor bursts become
`Step`s; everything else (ACKs, PARAM_VALUE, STATUSTEXT) goes to the product's message history
(ground/link.py), whose waits cannot miss a message."""

from __future__ import annotations

import selectors
import time
from dataclasses import dataclass, field

from ground.link import MessageHistory
from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink
from sitl_common.sim_protocol import ARMED_MODE_FLAG, HIL_MODE_FLAG, LOCKSTEP_FLAG

STEP_COMPANIONS = ("ODOMETRY", "RAW_RPM", "HIL_GPS", "HIL_STATE_QUATERNION")


@dataclass
class Step:
    time_usec: int
    messages: dict[str, list] = field(default_factory=dict)

    def one(self, kind: str):
        return self.messages[kind][0]


class SimPeer(MessageHistory):
    def __init__(self, plant_address: tuple[str, int], system_id: int = 1, component_id: int = 1) -> None:
        super().__init__()
        self.endpoint = UdpEndpoint()
        self.codec = make_codec(system_id, component_id)
        self.plant = plant_address
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.endpoint.sock, selectors.EVENT_READ)
        self._pending: Step | None = None  # the newest sensor burst, not yet returned by next_step
        self.last_time_usec = -1
        self.last_actuation = None

    def send(self, msg) -> None:
        self.endpoint.send(msg.pack(self.codec), self.plant)

    def hello(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3))

    def _receive(self, timeout_s: float) -> None:
        """Sort the datagrams pending once one has arrived (or timeout_s has passed): a
        HIL_SENSOR starts a step, its companions join it, the rest goes to the history."""
        if timeout_s <= 0 or not self.selector.select(timeout=timeout_s):
            return
        other = []
        while (d := self.endpoint.receive()) is not None:
            for msg in self.codec.parse_buffer(d.data) or []:
                kind = msg.get_type()
                if kind == "HIL_SENSOR":
                    self._pending = Step(msg.time_usec, {"HIL_SENSOR": [msg]})
                elif kind in STEP_COMPANIONS and self._pending is not None:
                    self._pending.messages.setdefault(kind, []).append(msg)
                else:
                    other.append(msg)
        if other:
            self.append(other)

    def _pump(self, timeout_s: float) -> None:
        self._receive(timeout_s)

    def next_step(self, timeout_s: float = 10.0, skip_resent: bool = True) -> Step:
        """Wait for the next sensor burst (one HIL_SENSOR and its companions)."""
        deadline = time.monotonic() + timeout_s
        while True:
            step, self._pending = self._pending, None
            if step is not None:
                if skip_resent and step.time_usec <= self.last_time_usec:
                    # The plant re-sent a step we already answered (our answer was late or lost):
                    # answer it again, as a flight controller must, and wait for the next one.
                    if step.time_usec == self.last_time_usec and self.last_actuation is not None:
                        self.send(self.last_actuation)
                    continue
                self.last_time_usec = step.time_usec
                return step
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no sensor step from the plant within {timeout_s:g} s")
            self._receive(remaining)

    def actuate(self, time_usec: int, controls: list[float], armed: bool = True) -> None:
        mode = HIL_MODE_FLAG | (ARMED_MODE_FLAG if armed else 0)
        msg = mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, list(controls) + [0.0] * (16 - len(controls)), mode, LOCKSTEP_FLAG)
        if time_usec == self.last_time_usec:
            self.last_actuation = msg
        self.send(msg)

    def close(self) -> None:
        self.selector.close()
        self.endpoint.close()
