"""The FC's side of the simulator protocol (docs/protocol.md): decode the plant's sensor
datagrams into the estimator, answer each step exactly once (and re-send the same answer when
the plant re-sends a step), and carry simulation-control traffic both ways."""

from __future__ import annotations

from dataclasses import dataclass, field

from fc.estimation.estimator import Estimator
from sitl_common.fast_codec import FastMessage
from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink, parse_datagram
from sitl_common.sim_protocol import ARMED_MODE_FLAG, HIL_MODE_FLAG, LOCKSTEP_FLAG, rad_s_from_rpm

_ZEROS16 = [0.0] * 16
_ACTUATORS = FastMessage(mavlink.MAVLink_hil_actuator_controls_message)
assert _ACTUATORS.wire_fields == ("time_usec", "flags", "controls", "mode")


@dataclass
class PlantTraffic:
    """What one plant datagram brought besides sensor data."""

    new_step_us: int | None = None  # a HIL_SENSOR for a time not answered yet
    repeated_step: bool = False  # the plant re-sent the step we answered last
    other: list = field(default_factory=list)  # ACKs, PARAM_VALUE, STATUSTEXT: for the GCS links


class PlantLink:
    def __init__(self, plant_address: tuple[str, int], estimator: Estimator, system_id: int, component_id: int) -> None:
        self.address = plant_address
        self.endpoint = UdpEndpoint()  # any free local port: the plant answers whoever sends
        self.codec = make_codec(system_id, component_id)
        self.estimator = estimator
        self.answered_us = -1  # time of the last step answered
        self._last_answer = b""
        self.ground_truth = None  # last HIL_STATE_QUATERNION (logging only)
        self.bad_datagrams = 0

    def hello(self) -> None:
        """Announce ourselves so the plant knows where to send (it waits for a first datagram)."""
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
        )
        self.endpoint.send(hb.pack(self.codec), self.address)

    def handle(self, data: bytes) -> PlantTraffic:
        traffic = PlantTraffic()
        try:
            messages = parse_datagram(self.codec, data)
        except Exception:
            self.bad_datagrams += 1
            return traffic
        est = self.estimator
        step_us = None
        for msg in messages:
            kind = msg.get_type()
            if kind == "HIL_SENSOR":
                t = msg.time_usec
                if t <= self.answered_us:
                    traffic.repeated_step = t == self.answered_us
                    step_us = None
                    continue
                step_us = t
                est.update_imu(t, (msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro))
                est.update_baro(msg.abs_pressure, msg.pressure_alt, msg.temperature)
            elif step_us is None and kind in ("ODOMETRY", "RAW_RPM", "HIL_GPS", "HIL_STATE_QUATERNION"):
                continue  # companions of a repeated step
            elif kind == "ODOMETRY":
                est.update_odometry(step_us, (msg.x, msg.y, msg.z), msg.q, (msg.vx, msg.vy, msg.vz))
            elif kind == "RAW_RPM":
                est.update_rotor_speed(step_us, msg.index, rad_s_from_rpm(msg.frequency))
            elif kind == "HIL_GPS":
                est.update_gps(step_us, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, msg.fix_type)
            elif kind == "HIL_STATE_QUATERNION":
                self.ground_truth = msg
            elif kind == "BAD_DATA":
                self.bad_datagrams += 1
            else:
                traffic.other.append(msg)
        traffic.new_step_us = step_us
        if traffic.repeated_step and self._last_answer:
            self.endpoint.send(self._last_answer, self.address)
        return traffic

    def answer(self, time_us: int, controls: list[float], armed: bool) -> None:
        mode = HIL_MODE_FLAG | (ARMED_MODE_FLAG if armed else 0)
        # Wire order time_usec, flags, controls[16], mode (struct-packed, byte-identical to pymavlink).
        self._last_answer = _ACTUATORS.pack(self.codec, time_us, LOCKSTEP_FLAG, *controls, *_ZEROS16[len(controls):], mode)
        self.answered_us = time_us
        self.endpoint.send(self._last_answer, self.address)

    def forward(self, raw: bytes) -> None:
        """A message from a GCS for the plant, passed on unchanged (source ids kept)."""
        self.endpoint.send(raw, self.address)

    def close(self) -> None:
        self.endpoint.close()
