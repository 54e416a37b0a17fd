"""The scripts of issue 11's report, written against MAVSDK's gRPC API (`mavsdk-grpc`, imported as
`mavsdk_grpc`; the API of most published PX4 scripts, `mavsdk<4` before its rename), flown
against a plant + FC in lockstep (tests/support/processes.py's Stack):

1. `failure.inject(SENSOR_GPS, OFF)` and back: answered as PX4 would (MAVSDK raises on a
   refusal, and times out on an ACK it does not recognise);
2. arm, take off, then `offboard.set_attitude` + `offboard.start()`: a 10° roll is flown;
3. `action.do_orbit` about where it hovers: it goes out to the circle;
4. `manual_control.start_position_control()` with full roll deflection: it moves.

The wrapper starts its bundled `mavsdk_server`, whose gRPC port listens on every interface
(0.0.0.0, fixed in MAVSDK's grpc_server.cpp), so this runs inside a network namespace of its
own with only a loopback (the test starts it with `unshare --net`): nothing outside can reach
it, and its fixed port 50051 is free in every namespace, so tests still run in parallel.

    python -m tests.support.grpc_client OUT.json
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import tempfile
from pathlib import Path

from tests.support.clients import until

ROLL_DEG = 10.0
ORBIT_RADIUS_M, ORBIT_SPEED_M_S = 2.0, 1.0


async def fly(api_port: int, hover_thrust: float, out: dict) -> None:
    """The four scripts in turn; what each gave into `out` (its "steps" say how far it came)."""
    from mavsdk_grpc import System
    from mavsdk_grpc.action import OrbitYawBehavior
    from mavsdk_grpc.failure import FailureType, FailureUnit
    from mavsdk_grpc.offboard import Attitude

    drone = System()
    await drone.connect(system_address=f"udpout://127.0.0.1:{api_port}")
    await until(drone.core.connection_state(), lambda s: s.is_connected, 30.0, "connected")
    await until(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok, 30.0,
                 "global position and home")
    # 1. Sensor failure injection, answered (each raises FailureError on anything but success).
    await asyncio.wait_for(drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 15.0)
    await asyncio.wait_for(drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0), 15.0)
    out["steps"].append("gps failure injected and cleared")
    await until(drone.telemetry.health(), lambda h: h.is_armable and h.is_global_position_ok, 30.0, "armable")
    # 2. Take off, then an offboard attitude.
    await asyncio.wait_for(drone.action.arm(), 15.0)
    await asyncio.wait_for(drone.action.takeoff(), 15.0)
    await until(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.2, 60.0, "takeoff altitude")
    out["steps"].append("took off")
    yaw = (await until(drone.telemetry.attitude_euler(), lambda a: True, 10.0, "attitude")).yaw_deg
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, yaw, hover_thrust))
    await asyncio.wait_for(drone.offboard.start(), 15.0)
    await drone.offboard.set_attitude(Attitude(ROLL_DEG, 0.0, yaw, hover_thrust / math.cos(math.radians(ROLL_DEG))))
    reached = await until(drone.telemetry.attitude_euler(), lambda a: abs(a.roll_deg - ROLL_DEG) < 1.0, 30.0,
                           f"roll {ROLL_DEG}°")
    out["roll_deg"], out["pitch_deg"] = reached.roll_deg, reached.pitch_deg
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, yaw, hover_thrust))
    await until(drone.telemetry.attitude_euler(), lambda a: abs(a.roll_deg) < 1.0, 30.0, "level again")
    await asyncio.wait_for(drone.offboard.stop(), 15.0)
    await asyncio.wait_for(drone.action.hold(), 15.0)
    out["steps"].append("offboard attitude flown")
    # 3. Orbit about where it is now (it brakes in Hold first).
    await until(drone.telemetry.velocity_ned(), lambda v: math.hypot(v.north_m_s, v.east_m_s) < 0.2, 60.0,
                 "stopped in Hold")
    centre = await until(drone.telemetry.position(), lambda p: True, 10.0, "position")
    here = (await until(drone.telemetry.position_velocity_ned(), lambda p: True, 10.0, "local position")).position
    await asyncio.wait_for(drone.action.do_orbit(ORBIT_RADIUS_M, ORBIT_SPEED_M_S,
                                                 OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, centre.latitude_deg,
                                                 centre.longitude_deg, centre.absolute_altitude_m), 15.0)
    on_circle = await until(
        drone.telemetry.position_velocity_ned(),
        lambda p: abs(math.hypot(p.position.north_m - here.north_m, p.position.east_m - here.east_m)
                      - ORBIT_RADIUS_M) < 0.25 and math.hypot(p.velocity.north_m_s, p.velocity.east_m_s) > 0.5,
        60.0, "on the orbit's circle, moving")
    out["orbit_distance_m"] = math.hypot(on_circle.position.north_m - here.north_m,
                                         on_circle.position.east_m - here.east_m)
    out["steps"].append("orbiting")
    # 4. Position mode from the sticks (MAVSDK wants the input streaming before it starts).
    for _ in range(10):
        await drone.manual_control.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
        await asyncio.sleep(0.02)
    await asyncio.wait_for(drone.manual_control.start_position_control(), 15.0)
    start = (await until(drone.telemetry.position_velocity_ned(), lambda p: True, 10.0, "local position")).position

    async def sticks() -> None:
        while True:
            await drone.manual_control.set_manual_control_input(0.0, 1.0, 0.5, 0.0)  # full right roll
            await asyncio.sleep(0.02)

    feeder = asyncio.ensure_future(sticks())
    try:
        moved = await until(drone.telemetry.position_velocity_ned(),
                             lambda p: math.hypot(p.position.north_m - start.north_m,
                                                  p.position.east_m - start.east_m) > 2.0, 60.0, "moved by the sticks")
        out["stick_mode"] = str(await until(drone.telemetry.flight_mode(), lambda m: True, 10.0, "mode"))
    finally:
        feeder.cancel()  # (the sticks fall silent: the FC's manual-control loss failsafe follows)
    out["stick_move_m"] = math.hypot(moved.position.north_m - start.north_m, moved.position.east_m - start.east_m)
    out["steps"].append("moved by the sticks")
    drone._stop_mavsdk_server()


def main(argv: list[str]) -> int:
    from tests.support.processes import Stack
    from tests.test_fc_guidance import HOVER_THRUST

    result_path = Path(argv[0])
    out: dict = {"steps": []}
    with tempfile.TemporaryDirectory() as tmp, Stack(Path(tmp)) as stack:
        try:
            asyncio.run(asyncio.wait_for(fly(stack.fc.ports["api"], HOVER_THRUST, out), 240.0))
        except BaseException as exc:  # reported by the test, with how far it came
            out["error"] = f"{type(exc).__name__}: {exc}"
        out["fc_texts"] = stack.gcs.texts()
    result_path.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
