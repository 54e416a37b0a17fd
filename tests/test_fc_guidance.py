"""Guidance modes flown through the real cascade (plant + FC in lockstep, pymavlink as the ground
station): what the vehicle does with MAV_CMD_DO_ORBIT, as PX4's users measure it from the
telemetry (LOCAL_POSITION_NED at 50 Hz, FC time).

The bars come from the issue's contract and the physics: an orbit holds its radius within 0.5 m
and flies the commanded tangential speed (angular rate v/r within 10 %) for at least a lap.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fc.vehicle.modes import FlightMode
from sitl_common.airframe import Airframe
from sitl_common.mavlink_io import mavlink
from sitl_common.sim_protocol import ROTOR_SPEED_MAX_RAD_S
from tests.support.processes import IN_AIR_2M, Stack

FORCE = 21196
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ORBIT = FlightMode.ORBIT.custom_mode
HOLD = FlightMode.HOLD.custom_mode
RADIUS_TOL_M = 0.5
RATE_TOL = 0.10


def _xyz(messages) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([m.time_boot_ms for m in messages]) * 1e-3
    return t, np.array([[m.x, m.y, m.z] for m in messages])


def last_lap(t: np.ndarray, p: np.ndarray, centre: np.ndarray, lap_s: float) -> tuple[np.ndarray, float, float]:
    """The last `lap_s` of an orbit flown at times `t` through NED positions `p` about `centre`:
    each sample's horizontal distance from the centre [m], the mean angular rate [rad/s, > 0
    clockwise from above] and the angle swept [rad]."""
    lap = t >= t[-1] - lap_s
    d = p[lap, :2] - centre[:2]
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return np.hypot(d[:, 0], d[:, 1]), (theta[-1] - theta[0]) / (t[lap][-1] - t[lap][0]), theta[-1] - theta[0]


def test_orbit_holds_radius_and_angular_rate_for_a_lap_then_any_mode_change_leaves_it(tmp_path):
    radius, speed = 2.0, 1.0  # clockwise (radius > 0), front to centre (yaw behaviour 0)
    rate = speed / radius
    lap_s = 2.0 * math.pi / rate
    with Stack(tmp_path, plant_args=IN_AIR_2M) as stack:
        g = stack.gcs
        g.stream_position(50.0)
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
        g.wait_fc_seconds(1.0)
        centre = np.array(g.position_ned())  # NaN centre: the vehicle's position (MAVLink's rule)
        here = g.wait_for("GLOBAL_POSITION_INT", since=g.mark())
        cursor = g.mark()
        ack = g.command(mavlink.MAV_CMD_DO_ORBIT, radius, speed, 0, math.nan, math.nan, math.nan, math.nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        g.wait_mode(ORBIT, since=cursor)
        # Approach (2 m out, settle), spin up, then more than a lap.
        g.wait_fc_seconds(8.0 + 1.2 * lap_s, timeout_s=120.0)
        t, p = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        status = g.messages("ORBIT_EXECUTION_STATUS", cursor)
        assert g.heartbeat_now().custom_mode == ORBIT
        leave = g.mark()
        g.set_mode(HOLD)  # any mode change leaves the orbit
        g.wait_mode(HOLD, since=leave)
        settled = g.mark()
        g.wait_fc_seconds(5.0)
        stopped = g.messages("LOCAL_POSITION_NED", leave)[-1]
        after = g.messages("ORBIT_EXECUTION_STATUS", settled)
    # ORBIT_EXECUTION_STATUS at 2 Hz on the GCS link while orbiting (PX4's NORMAL stream), not after:
    # the signed radius (> 0 clockwise), the centre in MAV_FRAME_GLOBAL (1e-7 deg ≈ 1 cm).
    assert len(status) >= 2 * (t[-1] - t[0]) * 0.9 and not after
    assert all(m.radius == radius and m.frame == mavlink.MAV_FRAME_GLOBAL for m in status)
    assert all(abs(m.x - here.lat) <= 20 and abs(m.y - here.lon) <= 20 for m in status), (status[0], here)
    distance, measured, swept = last_lap(t, p, centre, lap_s)
    assert np.abs(distance - radius).max() < RADIUS_TOL_M, distance
    assert np.abs(p[t >= t[-1] - lap_s, 2] - centre[2]).max() < RADIUS_TOL_M
    assert abs(measured - rate) < RATE_TOL * rate, (measured, rate)
    assert swept > 2.0 * math.pi * (1.0 - RATE_TOL)  # a lap flown
    assert math.hypot(stopped.vx, stopped.vy) < 0.05  # Hold braked and holds


def _sticks(g, x: int = 0, y: int = 0, z: int = 500, r: int = 0, seconds: float = 1.0, period_s: float = 0.05):
    """MANUAL_CONTROL at 20 Hz of FC time (the clock held between sends: --script-hold)."""
    for _ in range(int(round(seconds / period_s))):
        g.send(mavlink.MAVLink_manual_control_message(1, x, y, z, r, 0))
        g.advance(period_s)


def test_sticks_fly_position_mode_at_px4s_scaled_velocity_and_centred_sticks_hold(tmp_path):
    """Half pitch stick forward: expo_deadzone(0.5) × MPC_VEL_MANUAL = 2.30 m/s along the
    heading (fc/vehicle/sticks.py), within 10 %; centred, the vehicle stops and holds within
    0.2 m; no sticks for COM_RC_LOSS_T: the failsafe (NAV_RCL_ACT = Hold)."""
    from fc.vehicle.sticks import StickShaping, expo_deadzone

    shaping = StickShaping()
    expected = expo_deadzone(0.5, shaping.xy_expo, shaping.deadzone) * shaping.speed_xy_m_s
    with Stack(tmp_path, plant_args=IN_AIR_2M, fc_args=("--script-hold",)) as stack:
        g = stack.gcs
        g.advance(0.1)
        g.stream_position(50.0)
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
        _sticks(g, seconds=1.0)
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 3, 0).result == mavlink.MAV_RESULT_ACCEPTED
        heading = g.latest("ATTITUDE").yaw
        _sticks(g, x=500, seconds=4.0)  # accelerate (MPC_ACC_HOR), then steady
        cursor = g.mark()
        _sticks(g, x=500, seconds=2.0)
        t, p = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        velocity = (p[-1] - p[0]) / (t[-1] - t[0])
        along = velocity[0] * math.cos(heading) + velocity[1] * math.sin(heading)
        across = -velocity[0] * math.sin(heading) + velocity[1] * math.cos(heading)
        assert abs(along - expected) < RATE_TOL * expected, (along, expected)
        assert abs(across) < RATE_TOL * expected and abs(velocity[2]) < RATE_TOL * expected
        _sticks(g, seconds=4.0)  # centred: brake (the braking distance is not part of the hold)
        cursor = g.mark()
        _sticks(g, seconds=3.0)
        _, held = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        assert np.linalg.norm(held - held[0], axis=1).max() < 0.2
        lost = g.mark()
        g.advance(0.5 + 0.1)  # no MANUAL_CONTROL for longer than COM_RC_LOSS_T
        g.wait_statustext("Manual control lost: switching to Hold", since=lost)
        assert g.heartbeat_now().custom_mode == HOLD


# ---------------------------------------------------------------------------- attitude setpoints
OFFBOARD = FlightMode.OFFBOARD.custom_mode
ALTCTL = FlightMode.ALTCTL.custom_mode
# Thrust 1 is every rotor at ω_max, thrust ∝ ω² (fc/vehicle/commander.py thrust_max_per_mass_m_s2):
# the weight is held at (ω_hover/ω_max)² (the controllers' model has the plant's ω_hover, §4.1).
HOVER_THRUST = (Airframe().hover_rotor_speed_rad_s / ROTOR_SPEED_MAX_RAD_S) ** 2
# An attitude setpoint commands an acceleration, g·tan φ sideways: at 10° of roll a 3° error is
# 30 % of it, the window the lateral acceleration is held to below. (Measured: INTSMC 0.6°, the
# §4.4 high-gain NTSMC 2.4°; NTSMC at the paper's nominal inner-loop gains does not hold a
# tilt against the model's uncertainty and is not asked to: docs/controllers.md.)
ATTITUDE_TOL_RAD = math.radians(3.0)


def _attitude(g, roll: float, pitch: float, yaw: float, thrust: float, seconds: float, type_mask: int = 7,
              rates: tuple[float, float, float] = (0.0, 0.0, 0.0), period_s: float = 0.02) -> None:
    """SET_ATTITUDE_TARGET at 50 Hz of FC time (the clock held between sends)."""
    for _ in range(int(round(seconds / period_s))):
        g.attitude_target(roll, pitch, yaw, thrust, type_mask, rates)
        g.advance(period_s)


def _settled_in_air(g) -> float:
    """Armed in the air (Hold catches the vehicle the plant drops at 2 m); the heading."""
    g.advance(0.1)
    g.stream_position(50.0)
    assert g.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000).result == mavlink.MAV_RESULT_ACCEPTED
    assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
    g.advance(3.0)
    return g.latest("ATTITUDE").yaw


@pytest.mark.parametrize("controller", ["intsmc", "vhg-ntsmc", "indi", "pid"])
def test_offboard_attitude_and_body_rate_setpoints_are_flown_by_the_inner_loop(tmp_path, controller):
    """MAVSDK's set_attitude (type_mask 7) then set_attitude_rate (128) in Offboard, for INTSMC,
    the NTSMC law (with the §4.4 gains that make it hold a tilt) and both baselines (INDI, PX4's
    cascade: their attitude loops take the setpoint as their outer loops' output): a 10° roll
    with the thrust that holds the weight is tracked within ATTITUDE_TOL_RAD, the vehicle
    accelerates to its right (not forward) at no more than g·tan 10° and keeps its height; a
    roll rate of −0.35 rad/s for 0.5 s brings it back level, where zero rates hold it."""
    roll = math.radians(10.0)
    with Stack(tmp_path, plant_args=IN_AIR_2M, fc_args=("--script-hold", "--controller", controller)) as stack:
        g = stack.gcs
        yaw = _settled_in_air(g)
        _attitude(g, 0.0, 0.0, yaw, HOVER_THRUST, 0.2)  # (PX4: the stream runs before Offboard is entered)
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        cursor = g.mark()
        _attitude(g, roll, 0.0, yaw, HOVER_THRUST / math.cos(roll), 2.0)
        tilted = [m for m in g.messages("ATTITUDE", cursor) if m.time_boot_ms >= g.fc_time_ms - 500]
        t, p = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        v = np.array([[m.vx, m.vy, m.vz] for m in g.messages("LOCAL_POSITION_NED", cursor)])
        assert g.heartbeat_now().custom_mode == OFFBOARD
        cursor = g.mark()
        _attitude(g, 0.0, 0.0, 0.0, HOVER_THRUST / math.cos(roll), 0.5, type_mask=128, rates=(-roll / 0.5, 0.0, 0.0))
        _attitude(g, 0.0, 0.0, 0.0, HOVER_THRUST, 1.5, type_mask=128)
        level = [m for m in g.messages("ATTITUDE", cursor) if m.time_boot_ms >= g.fc_time_ms - 500]
    assert max(abs(m.roll - roll) for m in tilted) < ATTITUDE_TOL_RAD
    assert max(abs(m.pitch) for m in tilted) < ATTITUDE_TOL_RAD
    assert max(abs(math.remainder(m.yaw - yaw, 2 * math.pi)) for m in tilted) < ATTITUDE_TOL_RAD
    late = t >= t[-1] - 1.0
    accel = (v[late][-1] - v[late][0]) / (t[late][-1] - t[late][0])
    right = -accel[0] * math.sin(yaw) + accel[1] * math.cos(yaw)
    forward = accel[0] * math.cos(yaw) + accel[1] * math.sin(yaw)
    # Sideways, to the right, at most what the tilt gives (the drag of the speed gained takes some:
    # at ~2.5 m/s a third here); none along the heading.
    assert 0.0 < right < 1.05 * 9.81 * math.tan(roll), accel
    assert abs(forward) < 0.1 * 9.81 * math.tan(roll), accel
    if controller != "pid":
        # The thrust holds the weight at the tilt: the incremental laws close the loop on T/m (the
        # measured specific force). PX4's cascade turns T/m into rotor speeds through its model
        # alone, as PX4 does (no thrust feedback in offboard attitude): what the identified
        # aerodynamics take from the thrust at the sideways speed (Ct(α, μ), H-forces:
        # docs/plant.md) makes it sink, 0.5 m/s² here, as they would PX4's.
        assert np.abs(v[late, 2]).max() < 0.3
    assert max(abs(m.roll) for m in level) < ATTITUDE_TOL_RAD
    assert max(abs(math.remainder(m.yaw - yaw, 2 * math.pi)) for m in level) < ATTITUDE_TOL_RAD


def test_altitude_mode_tilts_with_the_sticks_and_holds_the_height(tmp_path):
    """Altitude mode (PX4's ALTCTL): half pitch stick forward tilts the nose down by
    atan(expo_deadzone(0.5)·tan MPC_MAN_TILT_MAX) (fc/vehicle/sticks.py) and the vehicle speeds up
    forward while its height stays within 0.3 m; centred sticks level it."""
    from fc.vehicle.sticks import StickShaping, Sticks

    shaping = StickShaping()
    _, pitch, _, _ = Sticks(pitch=0.5).tilt_targets(shaping)
    with Stack(tmp_path, plant_args=IN_AIR_2M, fc_args=("--script-hold",)) as stack:
        g = stack.gcs
        yaw = _settled_in_air(g)
        _sticks(g, seconds=0.5)
        height = g.position_ned()[2]
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 2, 0).result == mavlink.MAV_RESULT_ACCEPTED
        cursor = g.mark()
        _sticks(g, x=500, seconds=2.0)
        tilted = [m for m in g.messages("ATTITUDE", cursor) if m.time_boot_ms >= g.fc_time_ms - 500]
        t, p = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
        assert g.heartbeat_now().custom_mode == ALTCTL
        cursor = g.mark()
        _sticks(g, seconds=2.0)
        level = [m for m in g.messages("ATTITUDE", cursor) if m.time_boot_ms >= g.fc_time_ms - 500]
        _, q = _xyz(g.messages("LOCAL_POSITION_NED", cursor))
    assert pitch < -math.radians(5.0)  # (nose down: the stick's tilt is a real one)
    assert max(abs(m.pitch - pitch) for m in tilted) < ATTITUDE_TOL_RAD, (pitch, [m.pitch for m in tilted][-3:])
    forward = (p[-1] - p[-10]) @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
    assert forward > 0.0
    assert np.abs(np.concatenate([p[:, 2], q[:, 2]]) - height).max() < 0.3
    assert max(max(abs(m.roll), abs(m.pitch)) for m in level) < ATTITUDE_TOL_RAD


def test_attitude_setpoints_that_cannot_be_flown_are_refused_with_the_reason(tmp_path):
    """Refused, each with one STATUSTEXT, nothing flown: a thrust outside [0, 1], the throttle
    ignored (PX4 would command zero thrust), neither attitude nor rates, and any attitude
    setpoint (or Altitude mode) while a controller with a position interface only flies (a user's
    controller that does not declare `attitude_setpoints`: examples/pd_controller.py)."""
    with Stack(tmp_path, fc_args=("--script-hold", "--controller", "examples.pd_controller:PDController")) as stack:
        g = stack.gcs
        g.advance(0.1)
        cursor = g.mark()
        g.attitude_target(0.0, 0.0, 0.0, HOVER_THRUST)
        g.advance(0.1)
        g.wait_statustext("Setpoint rejected: controller pd-example takes position setpoints only", since=cursor)
        cursor = g.mark()
        g.set_mode(ALTCTL)
        g.wait_statustext("Altitude mode refused: controller pd-example takes position setpoints only", since=cursor)
        assert g.heartbeat_now().custom_mode != ALTCTL
    with Stack(tmp_path / "intsmc", fc_args=("--script-hold",)) as stack:
        g = stack.gcs
        g.advance(0.1)
        for thrust, mask, reason in ((1.5, 7, "thrust must be in [0, 1], got 1.5"),
                                     (0.5, 7 | 64, "thrust ignored (a setpoint needs thrust)"),
                                     (0.5, 128 | 1, "no attitude and no roll/pitch rates")):
            cursor = g.mark()
            g.attitude_target(0.0, 0.0, 0.0, thrust, mask)
            g.advance(1.1)  # (one complaint per second of FC time)
            g.wait_statustext(f"Setpoint rejected: {reason}", since=cursor)
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0).result == mavlink.MAV_RESULT_DENIED  # no stream
