"""Missions, Return and the geofence through the real processes and the real cascade: MAVSDK 4.x's
mission plugin uploads, downloads and flies a three-waypoint mission with "return to launch
after mission" (lockstep); pymavlink uploads a fence and flies out of it (realtime); the
ground's `mission` command refuses a bad QGroundControl plan before it sends anything.

The landing point's bound: Return's descent and landing target home's north and east exactly
(fc/vehicle/navigator.py), so what remains is the position loop's horizontal tracking error in a
slow descent and at touchdown; the offboard test holds its corners to 0.2 m with the same cascade
at rest, and that bound is used here too (the measured value is printed). Where each waypoint is
reached is the navigator's rule, tested on its own in tests/test_fc_navigator.py.
"""

from __future__ import annotations

import asyncio
import math
import sys
from pathlib import Path

import pytest

from sitl_common.geodesy import LocalTangentPlane
from tests.support.clients import mavsdk_autopilot, run_client_script, until
from tests.support.processes import Stack

WAYPOINTS_NE = [(4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]  # m from home
ALTITUDE_M = 3.0
ACCEPTANCE_M = 0.5
LANDING_BOUND_M = 0.2


async def _mavsdk_mission(port: int, log: list[str]) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    from mavsdk.plugins.mission import MissionItem, MissionPlan

    out: dict = {}
    async with mavsdk_autopilot(port) as system:
        telemetry, action, mission, param = TelemetryAsync(system), ActionAsync(system), MissionAsync(system), ParamAsync(system)
        await until(telemetry.subscribe_health_all_ok(), bool, 30.0, "health_all_ok")
        home = await until(telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg), 10.0, "home")
        plane = LocalTangentPlane(home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        # Return: climb to 4 m, descend to 2 m above home, then land (PX4's RTL_* parameters).
        await param.set_param_float("RTL_RETURN_ALT", 4.0)
        await param.set_param_float("RTL_DESCEND_ALT", 2.0)
        items = []
        for n, e in WAYPOINTS_NE:
            lat, lon, _ = plane.geodetic_from_ned((n, e, 0.0))
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALTITUDE_M, speed_m_s=2.0,
                                     is_fly_through=False, acceptance_radius_m=ACCEPTANCE_M, loiter_time_s=1.0))
        await mission.set_return_to_launch_after_mission(True)
        await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), 20.0)
        log.append("uploaded")
        out["downloaded"] = await asyncio.wait_for(mission.download_mission(), 20.0)
        out["rtl_after"] = await mission.get_return_to_launch_after_mission()
        log.append("downloaded")
        out["items"] = items
        await asyncio.wait_for(action.arm(), 10.0)
        await asyncio.wait_for(mission.start_mission(), 10.0)
        log.append("started")

        out["return_mode"] = await until(telemetry.subscribe_flight_mode(),
                                          lambda m: m == FlightMode.RETURN_TO_LAUNCH, 90.0, "Return after the mission")
        out["finished"] = await mission.is_mission_finished()
        log.append("returning")
        await until(telemetry.subscribe_armed(), lambda armed: not armed, 90.0, "disarmed after Return")
        out["final"] = (await telemetry.position_velocity_ned()).position
        out["in_air"] = await telemetry.in_air()
        log.append("disarmed")
    return out


def test_mavsdk_uploads_downloads_and_flies_three_waypoints_then_returns(tmp_path):
    log: list[str] = []
    with Stack(tmp_path) as stack:
        out = run_client_script(_mavsdk_mission(stack.fc.ports["api"], log), 200.0, log, stack)
        texts = stack.gcs.texts()
        reached = stack.gcs.messages("MISSION_ITEM_REACHED")
        positions = stack.gcs.messages("LOCAL_POSITION_NED")
    # The download gives back what was uploaded (MAVSDK converts the items both ways).
    got = out["downloaded"].mission_items
    assert len(got) == len(out["items"]) and out["rtl_after"]
    for a, b in zip(out["items"], got):
        assert (b.latitude_deg, b.longitude_deg) == pytest.approx((a.latitude_deg, a.longitude_deg), abs=1e-7)
        assert b.relative_altitude_m == pytest.approx(ALTITUDE_M) and b.acceptance_radius_m == pytest.approx(ACCEPTANCE_M)
        assert b.speed_m_s == pytest.approx(2.0) and b.loiter_time_s == pytest.approx(1.0)
    assert out["finished"]
    assert "Mission complete: returning" in texts and "Disarmed by landing" in texts
    # MISSION_ITEM_REACHED for every MAVLink item, in order (DO_CHANGE_SPEED items included).
    seqs = [m.seq for m in reached]
    assert seqs == sorted(seqs) and len(set(seqs)) == seqs[-1] + 1
    final = out["final"]
    # (What MAVSDK holds is the FC's own last position, not a default: the GCS link saw the same.)
    last = positions[-1]
    assert (final.north_m, final.east_m, final.down_m) == pytest.approx((last.x, last.y, last.z), abs=1e-3)
    landing_error = math.hypot(final.north_m, final.east_m)
    print(f"landing {landing_error:.3f} m from home", file=sys.stderr)
    assert landing_error < LANDING_BOUND_M and abs(final.down_m) < 0.05 and not out["in_air"]


# ------------------------------------------------------------------------------ geofence (realtime)
NAN7 = (math.nan,) * 7
HOLD = 4 << 16 | 3 << 24  # AUTO.LOITER
FENCE_RADIUS_M = 3.0
REPOSITION_M = 30.0


def test_fence_breach_holds_and_a_plan_for_elsewhere_uploads_nothing(tmp_path):
    import json

    from fc.vehicle import mission_items as mi
    from ground import cli
    from ground.plan import upload
    from sitl_common.mavlink_io import mavlink

    with Stack(tmp_path, plant_args=("--mode", "realtime")) as stack:
        g = stack.gcs
        home = g.wait_for("HOME_POSITION", 30.0, keep=True)
        lat0, lon0, alt0 = home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3
        # A plan drawn 1 km away is refused after connecting, before any upload.
        far = json.loads((Path(__file__).parent / "plans" / "square.plan").read_text())
        far["mission"]["plannedHomePosition"][0] += 0.01
        (tmp_path / "far.plan").write_text(json.dumps(far))
        assert cli.main(["mission", str(tmp_path / "far.plan"), "--fc", f"127.0.0.1:{stack.fc.ports['gcs']}"]) == 2
        cursor = g.mark()
        g.send(mavlink.MAVLink_mission_request_list_message(1, 1, mi.MISSION))
        assert g.wait_for("MISSION_COUNT", 5.0, since=cursor).count == 0
        # A circular inclusion fence of 3 m around home (Hold on a breach: GF_ACTION's default).
        fence = [mi.MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mi.FENCE_CIRCLE_INCLUSION, FENCE_RADIUS_M, x=lat0, y=lon0,
                                mission_type=mi.FENCE)]
        upload(g, fence, mi.FENCE)
        g.param_set("GF_ACTION", 2, mavlink.MAV_PARAM_TYPE_INT32)  # Hold (PX4's default, set for clarity)
        assert g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *NAN7).result == mavlink.MAV_RESULT_ACCEPTED
        armed = g.mark()
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        g.wait_for("HEARTBEAT", 60.0, lambda m: m.custom_mode == HOLD, since=armed)
        g.stream_position(20.0)
        out = LocalTangentPlane(lat0, lon0, alt0).geodetic_from_ned((REPOSITION_M, 0.0, 0.0))
        sent = g.mark()
        ack = g.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, out[0], out[1], alt0 + 2.5)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        text, _ = g.wait_statustext("Geofence: outside the fence, Hold", 30.0, since=sent)
        breach = g.mark()
        beat = g.wait_for("HEARTBEAT", 5.0, since=breach)
        assert beat.custom_mode == HOLD and beat.system_status == mavlink.MAV_STATE_CRITICAL  # failsafe flag
        g.wait_fc_seconds(8.0, timeout_s=60.0)  # (the stop takes about 3 s, the settling longer)
        stopped = g.messages("LOCAL_POSITION_NED", since=breach)[-1]
        texts = g.texts(sent)
    # Crossed out, then stopped by Hold short of the reposition, within the stopping distance of
    # the jerk-limited reference (fc/vehicle/reference.py, brake margin 0.8 on MPC_ACC_HOR = 3 m/s²
    # and MPC_JERK_AUTO = 4 m/s³) from at most MPC_XY_CRUISE = 5 m/s while still accelerating:
    # first the acceleration is turned round (A/J s, gaining A²/2J m/s), then a stop from there.
    a, j, v0 = 0.8 * 3.0, 0.8 * 4.0, 5.0
    v1 = v0 + a * a / (2 * j)
    stop_m = v0 * a / j + a * (a / j) ** 2 / 2 + v1 * v1 / (2 * a) + v1 * a / (2 * j)  # ≈ 13.9 m
    assert FENCE_RADIUS_M < stopped.x < FENCE_RADIUS_M + stop_m + 0.5 < REPOSITION_M
    assert math.hypot(stopped.vx, stopped.vy) < 0.1
    assert sum("Geofence" in t for t in texts) == 1  # once per breach
