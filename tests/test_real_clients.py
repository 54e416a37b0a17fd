"""Real MAVLink clients against the plant + FC processes: MAVSDK-Python (the C++ core in-process)
and MAVProxy (a separate headless process). These are the proof that tools written for PX4
accept this vehicle unchanged (docs/connecting.md, "What PX4 tools expect"). Both connect to
the FC's link ports as to a remote PX4 (udpout, from a port their own OS picks, the FC answering
whoever speaks to it): no port is chosen for them before they bind it.

Both packages are installed by the project's setup (see the Makefile); a missing one fails the
test loudly rather than skipping it. MAVSDK's own timeouts are wall-clock (0.5 s per command,
3 retries), so the stack must stay responsive: the FC answers commands from its socket loop
whatever the clock.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fc.controllers.registry import parameter_table
from sitl_common.mavlink_io import mavlink
from tests.support.clients import mavsdk_autopilot, run_client_script, run_mavproxy_until, until
from tests.support.processes import REPO, Stack

SQUARE_SIDE_M = 2.0
CORNER_TOLERANCE_M = 0.2
TAKEOFF_ALT_M = 2.5  # MIS_TAKEOFF_ALT, which MAVSDK's takeoff leaves to the vehicle (it sends NaN)


# ------------------------------------------------------------------------------ MAVSDK


async def _mavsdk_flight(fc_api_port: int, log: list[str]) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    out: dict = {}
    async with mavsdk_autopilot(fc_api_port) as system:
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        # health_all_ok: gyro/accel/mag calibrated, local + global position, home position.
        await until(telemetry.subscribe_health_all_ok(), bool, 30.0, "health_all_ok")
        out["health"] = await telemetry.health()
        log.append("healthy")
        out["takeoff_altitude"] = await asyncio.wait_for(action.get_takeoff_altitude(), 10.0)
        await asyncio.wait_for(action.arm(), 10.0)
        await asyncio.wait_for(action.takeoff(), 10.0)
        log.append("takeoff")
        await until(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 30.0, "Hold after takeoff")
        await until(telemetry.subscribe_position_velocity_ned(),
                     lambda p: abs(p.position.down_m + TAKEOFF_ALT_M) < CORNER_TOLERANCE_M, 30.0, "takeoff altitude")
        out["in_air"] = await telemetry.in_air()
        here = (await telemetry.position_velocity_ned()).position
        north, east, down = here.north_m, here.east_m, -TAKEOFF_ALT_M

        # MAVSDK needs a setpoint before offboard.start() (it streams it at 20 Hz).
        await offboard.set_position_ned(PositionNedYaw(north, east, down, 0.0))
        await asyncio.wait_for(offboard.start(), 10.0)
        log.append("offboard")
        out["offboard_mode"] = await until(telemetry.subscribe_flight_mode(),
                                            lambda m: m == FlightMode.OFFBOARD, 10.0, "Offboard mode")
        corners = [(north + SQUARE_SIDE_M, east), (north + SQUARE_SIDE_M, east + SQUARE_SIDE_M),
                   (north, east + SQUARE_SIDE_M), (north, east)]
        out["corners"] = []
        for n, e in corners:
            await offboard.set_position_ned(PositionNedYaw(n, e, down, 0.0))
            reached = await until(
                telemetry.subscribe_position_velocity_ned(),
                lambda p, n=n, e=e: math.dist((p.position.north_m, p.position.east_m, p.position.down_m),
                                              (n, e, down)) < CORNER_TOLERANCE_M,
                30.0, f"corner ({n:.1f}, {e:.1f})")
            out["corners"].append(((n, e, down), reached.position))
            log.append(f"corner {n:.1f} {e:.1f}")
        await asyncio.wait_for(offboard.stop(), 10.0)
        out["after_offboard"] = await until(telemetry.subscribe_flight_mode(),
                                             lambda m: m != FlightMode.OFFBOARD, 10.0, "offboard stop")
        await asyncio.wait_for(action.land(), 10.0)
        log.append("land")
        await until(telemetry.subscribe_armed(), lambda armed: not armed, 60.0, "auto-disarm after landing")
        out["final"] = (await telemetry.position_velocity_ned()).position
        log.append("disarmed")
    return out


def test_mavsdk_arm_takeoff_offboard_square_land(tmp_path):
    import mavsdk  # an ImportError fails the test: it is installed by the project's setup

    assert mavsdk.__version__.startswith("4."), mavsdk.__version__
    log: list[str] = []
    with Stack(tmp_path) as stack:
        out = run_client_script(_mavsdk_flight(stack.fc.ports["api"], log), 150.0, log, stack)
        texts = stack.gcs.texts()
    health = out["health"]
    assert health.is_local_position_ok and health.is_global_position_ok and health.is_home_position_ok
    assert health.is_armable
    assert out["takeoff_altitude"] == pytest.approx(TAKEOFF_ALT_M)
    assert out["in_air"]
    for (n, e, d), p in out["corners"]:
        assert math.dist((p.north_m, p.east_m, p.down_m), (n, e, d)) < CORNER_TOLERANCE_M
    assert abs(out["final"].down_m) < 0.05  # on the ground at home level
    assert "Disarmed by landing" in texts


async def _mavsdk_orbit(fc_api_port: int, radius_m: float, speed_m_s: float, log: list[str]) -> dict:
    """MAVSDK's action.do_orbit (MAV_CMD_DO_ORBIT as COMMAND_INT, the centre in lat/lon and
    AMSL altitude) about where the vehicle hovers after takeoff, front to the centre."""
    from mavsdk.asyncio.plugins.action import ActionAsync, OrbitYawBehavior
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    out: dict = {}
    async with mavsdk_autopilot(fc_api_port) as system:
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await until(telemetry.subscribe_health_all_ok(), bool, 30.0, "health_all_ok")
        await asyncio.wait_for(action.arm(), 10.0)
        await asyncio.wait_for(action.takeoff(), 10.0)
        await until(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 30.0, "Hold after takeoff")
        log.append("takeoff")
        centre = await telemetry.position()
        out["centre_ned"] = (await telemetry.position_velocity_ned()).position
        await asyncio.wait_for(action.do_orbit(radius_m, speed_m_s, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                               centre.latitude_deg, centre.longitude_deg,
                                               centre.absolute_altitude_m), 10.0)
        log.append("orbit accepted")
    return out


async def _mavsdk_inject(fc_api_port: int) -> dict:
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureResult, FailureType, FailureUnit

    out: dict = {}
    async with mavsdk_autopilot(fc_api_port) as system:
        failure = FailureAsync(system)
        # Routed to the plant; the ACK must come back as the autopilot's, or MAVSDK drops it
        # ("Received ack for not-existing command: 420") and times out.
        await asyncio.wait_for(failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 2), 10.0)
        out["motor_off"] = "ok"
        await asyncio.wait_for(failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 2), 10.0)
        out["motor_ok"] = "ok"
        try:  # a failure the plant refuses: a definite DENIED, not a timeout
            await asyncio.wait_for(failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.SLOW, 2), 10.0)
            out["refused"] = "accepted"
        except FailureError as exc:
            out["refused"] = FailureResult(exc.result).name
        # Sensor faults (docs/sensor-faults.md): GPS off and back; a unit the plant does not
        # simulate and a second gyro are UNSUPPORTED, as PX4's simulator answers them.
        await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 10.0)
        out["gps_off"] = "ok"
        await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0), 10.0)
        out["gps_ok"] = "ok"
        for name, unit, instance in (("airspeed", FailureUnit.SENSOR_AIRSPEED, 0), ("gyro2", FailureUnit.SENSOR_GYRO, 2)):
            try:
                await asyncio.wait_for(failure.inject(unit, FailureType.OFF, instance), 10.0)
                out[name] = "accepted"
            except FailureError as exc:
                out[name] = FailureResult(exc.result).name
    return out


def test_mavsdk_failure_inject_is_acknowledged(tmp_path):
    """MAVSDK's failure plugin (failure.inject → MAV_CMD_INJECT_FAILURE, routed to the plant):
    success and refusal both arrive as answers MAVSDK accepts; the plant applied the fault."""
    from sitl_common.sim_protocol import PLANT_COMPONENT_ID

    with Stack(tmp_path, fc_args=("--script-hold",)) as stack:
        stack.gcs.advance(0.1)
        out = asyncio.run(asyncio.wait_for(_mavsdk_inject(stack.fc.ports["api"]), 60.0))
        stack.gcs.advance(0.01)
        assert stack.gcs.param_read("SIM_MOT2_EFF", component=PLANT_COMPONENT_ID).param_value == 1.0
    assert out == {"motor_off": "ok", "motor_ok": "ok", "refused": "DENIED", "gps_off": "ok", "gps_ok": "ok",
                   "airspeed": "UNSUPPORTED", "gyro2": "UNSUPPORTED"}, out
    # The plant applied the two it accepted: rotor 2 off, then on again (its event log).
    from tests.support.logs import finished_topic
    events = [m for _, m in finished_topic(stack.plant.log_path, "/plant/events")]
    rotor2 = [m["event"]["effectiveness"] for m in events
              if m["kind"] == "RotorEffectivenessEvent" and m["event"]["rotor"] == 2]
    assert rotor2 == [0.0, 1.0], events
    gps = [m["sensor_fault"]["type"] for m in events if m["kind"] == "SensorFaultEvent"]
    assert gps == ["OFF", "OK"], events


def test_mavsdk_do_orbit_is_flown_about_its_centre_facing_it(tmp_path):
    """MAVSDK's action.do_orbit is accepted (MAVSDK raises on anything else) and flown as the
    pymavlink orbit test measures it (tests/test_fc_guidance.py: radius within RADIUS_TOL_M,
    angular rate v/r within RATE_TOL, a lap), the nose on the centre (yaw behaviour 0) within
    10°, in Orbit mode."""
    from fc.vehicle.modes import FlightMode
    from tests.test_fc_guidance import RADIUS_TOL_M, RATE_TOL, _xyz, last_lap

    radius, speed = 2.0, 1.0
    rate, log = speed / radius, []
    with Stack(tmp_path) as stack:
        g = stack.gcs
        out = run_client_script(_mavsdk_orbit(stack.fc.ports["api"], radius, speed, log), 120.0, log, stack)
        cursor = g.mark()
        g.stream_position(50.0)
        assert g.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000).result == mavlink.MAV_RESULT_ACCEPTED
        lap_s = 2.0 * math.pi / rate
        g.wait_fc_seconds(8.0 + 1.2 * lap_s, timeout_s=120.0)
        mode = g.heartbeat_now().custom_mode
        t, p = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        attitude = g.messages("ATTITUDE", cursor)
    assert mode == FlightMode.ORBIT.custom_mode
    c = out["centre_ned"]
    centre = np.array([c.north_m, c.east_m, c.down_m])
    distance, measured, swept = last_lap(t, p, centre, lap_s)
    assert np.abs(distance - radius).max() < RADIUS_TOL_M, distance
    assert abs(measured - rate) < RATE_TOL * rate and swept > 2.0 * math.pi * (1.0 - RATE_TOL), (measured, swept)
    # Facing the centre: the heading is the bearing from the vehicle to it (the position
    # interpolated to each ATTITUDE's FC time).
    ta = np.array([m.time_boot_ms for m in attitude]) * 1e-3
    yaw = np.array([m.yaw for m in attitude])
    late = ta >= t[-1] - lap_s
    north, east = (np.interp(ta[late], t, p[:, k]) for k in (0, 1))
    errors = np.abs(np.remainder(yaw[late] - np.arctan2(centre[1] - east, centre[0] - north) + np.pi, 2 * np.pi) - np.pi)
    assert late.sum() > 10 and errors.max() < math.radians(10.0), np.degrees(errors.max())


def test_mavsdk_grpc_api_scripts_are_answered_and_flown(tmp_path):
    """The scripts of the issue, on MAVSDK's gRPC API (mavsdk-grpc; tests/support/grpc_client.py,
    in a private network namespace: its server's gRPC port listens on every interface): GPS
    failure injected and cleared (MAVSDK accepts both answers), offboard attitude flown (the
    10° roll reached, pitch level), do_orbit flown out to its circle, Position mode from the
    sticks moved by full roll deflection; each within its wall timeout, in the FC's modes."""
    import shutil

    if shutil.which("ip") is None or subprocess.run(["unshare", "--net", "true"], capture_output=True).returncode:
        pytest.skip("needs `unshare --net` and `ip` (root or user namespaces) to keep mavsdk_server's "
                    "all-interfaces gRPC port off the network")
    result = tmp_path / "grpc.json"
    run = subprocess.run(["unshare", "--net", "--", "sh", "-c",
                          f'ip link set lo up && exec "{sys.executable}" -m tests.support.grpc_client "{result}"'],
                         cwd=REPO, capture_output=True, text=True, timeout=280)
    assert run.returncode == 0 and result.exists(), run.stderr[-3000:]
    out = json.loads(result.read_text())
    assert "error" not in out, out
    assert out["steps"] == ["gps failure injected and cleared", "took off", "offboard attitude flown", "orbiting",
                            "moved by the sticks"], out
    assert abs(out["pitch_deg"]) < 3.0  # a roll, not a tilt in any direction
    assert abs(out["orbit_distance_m"] - 2.0) < 0.25 and out["stick_move_m"] > 2.0
    assert out["stick_mode"].endswith("POSCTL"), out["stick_mode"]
    texts = out["fc_texts"]
    assert {"Mode: Offboard", "Mode: Orbit", "Mode: Position"} <= set(texts), texts
    assert any(t.startswith("command 420 accepted: gps off") for t in texts), texts


# ------------------------------------------------------------------------------ MAVProxy


def test_mavproxy_downloads_every_parameter(tmp_path):
    tlog = tmp_path / "run.tlog"
    with Stack(tmp_path / "stack") as stack:
        port = stack.fc.ports["gcs"]  # MAVProxy is a second ground station on the GCS link
        expected = len(parameter_table())  # the FC's whole table, the controllers' parameters included
        run_mavproxy_until(tmp_path, port, f"Received {expected} parameters", f"--logfile={tlog}")
        assert stack.fc.alive()

    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    indices: set[int] = set()
    counts: set[int] = set()
    ftp_requests = ftp_naks = 0
    first_param_value = ftp_answered_before_params = None
    while (m := log.recv_match()) is not None:
        kind = m.get_type()
        from_fc = (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
        if kind == "PARAM_VALUE" and from_fc:
            indices.add(m.param_index)
            counts.add(m.param_count)
            if first_param_value is None:
                first_param_value = True
                ftp_answered_before_params = ftp_naks > 0
        elif kind == "FILE_TRANSFER_PROTOCOL":
            if from_fc:
                assert m.payload[3] == 129  # NAK (the FC has no MAVLink FTP)
                ftp_naks += 1
            else:
                ftp_requests += 1
    assert counts == {expected}
    assert indices == set(range(expected))  # every index, from the FC's component
    # MAVProxy tries MAVLink FTP first (its param_ftp setting is on by default); the FC's NAK
    # sends it to the parameter protocol at once.
    assert ftp_requests >= 1 and ftp_naks >= 1 and ftp_answered_before_params
    assert (tmp_path / "mav.parm").exists() or any(tmp_path.rglob("mav.parm"))
