"""The vehicle as ground software sees it: turns MAVLink commands, modes and setpoints into
commander calls, the commander's output mode into rotor commands through the cascade, and the
vehicle's state into telemetry. No sockets here (fc/app.py owns them).

Scripted sessions (docs/scripted-runs.md): FC_CMD_SCRIPT_HOLD opens a session and holds the FC's
clock at a horizon: the FC answers no plant step later than it, so in lockstep the whole
simulation waits. While a session is open, a setpoint's time_boot_ms is the FC time at which it
applies. A ground script that sends its setpoints and timed commands for [t, t_h] before it
moves the horizon to t_h gets the same flight on any machine.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fc.estimation.dead_reckoning import DeadReckoning
from fc.estimation.estimator import Estimator
from fc.links.mission_protocol import MissionProtocol, MissionStore, Outgoing
from fc.params.store import ParameterStore
from fc.quadrotor.cascade import Cascade
from fc.state import Reference
from fc.vehicle.command_args import COMMAND_ARGS
from fc.vehicle.command_answers import (
    OTHER_COMMANDS,
    REBOOT_REFUSED,
    STORAGE_RESET_REFUSED,
    TUNE_FORMAT_QBASIC1_1,
    TUNE_MESSAGES,
)
from fc.vehicle import mission_items
from fc.vehicle.commander import Commander, CommanderConfig, OutputMode, Severity
from fc.vehicle.failsafe import MANUAL_LOSS_ACTIONS, OFFBOARD_ACTIONS
from fc.vehicle.geofence import areas_from_items
from fc.vehicle.navigator import Event as NavEvent
from fc.vehicle.navigator import NavConfig, plan_from_items
from fc.vehicle.modes import FlightMode, mode_from_do_set_mode, mode_from_set_mode
from fc.vehicle.orbit import OrbitCommand, OrbitYaw, yaw_behaviour_error
from fc.vehicle.sensor_checks import SensorChecks
from fc.vehicle.sticks import Sticks, StickShaping
from fc.links.udp_link import SET_POSITION_TARGET_LOCAL_NED
from fc.vehicle.setpoints import (
    KIND_CODES,
    MAV_FRAME_LOCAL_NED,
    ROW_BLOCK,
    ROW_FRAME,
    ROW_KIND,
    ROW_MASK,
    ROW_TIME_BOOT_MS,
    ROW_WIDTH,
    ROW_YAW,
    ROW_YAW_RATE,
    OffboardSetpoint,
    SetpointError,
    SetpointKind,
    apply_time_us,
    parse_set_attitude_target,
    parse_set_position_target_local_ned,
)
from fc.vehicle.telemetry import (
    NORMAL_PROFILE,
    EstimateStreams,
    ONBOARD_PROFILE,
    SUPPORTED_MESSAGES,
    TELEMETRY_COMMANDS,
    GlobalOrigin,
    GpsReport,
    HomePosition,
    TelemetryScheduler,
    VehicleStatus,
    build_message,
    heartbeat,
    mission_current_message,
    sensor_health,
)
from sitl_common.command_args import INT32_UNSET, command_params, command_refusal
from sitl_common.mavlink_frames import pack_message
from sitl_common.mavlink_io import mavlink
from sitl_common.sim_protocol import FC_CMD_SCRIPT_HOLD, FC_COMPONENT_ID, SYSTEM_ID

FORCE_MAGIC = 21196
_SP_FIELDS = SET_POSITION_TARGET_LOCAL_NED.fields
_SP_TIME, _SP_YAW, _SP_YAW_RATE, _SP_MASK, _SP_FRAME = (SET_POSITION_TARGET_LOCAL_NED.slot(f) for f in (
    "time_boot_ms", "yaw", "yaw_rate", "type_mask", "coordinate_frame"))
assert [SET_POSITION_TARGET_LOCAL_NED.slot(f) for f in ("x", "vx", "afx")] == [1, 4, 7]  # rows[1:10]: p, v, a
_LEVEL = {Severity.EMERGENCY: "critical", Severity.CRITICAL: "critical", Severity.ERROR: "error",
          Severity.WARNING: "warning", Severity.NOTICE: "notice", Severity.INFO: "info"}


@dataclass
class OutputCommand:
    controls: np.ndarray  # HIL_ACTUATOR_CONTROLS values, rotor 1..4 (a view: read it this step)
    armed: bool
    mode: str  # "stopped" | "idle" | "control"


@dataclass(frozen=True)
class VehicleEvent:
    level: str
    text: str


def commander_config(params: ParameterStore, hover_rotor_speed_rad_s: float, scripted: bool = False) -> CommanderConfig:
    """The commander's settings from the parameters. In a scripted session the first offboard
    setpoint applies exactly, without the entry blend: the script is authoritative (the paper
    starts its runs with a deliberate initial error of [−2, −2, −2] m)."""
    g = params.get
    return CommanderConfig(
        takeoff_alt_m=g("MIS_TAKEOFF_ALT"), takeoff_speed_m_s=g("MPC_TKO_SPEED"), land_speed_m_s=g("MPC_LAND_SPEED"),
        cruise_speed_m_s=g("MPC_XY_CRUISE"), max_speed_xy_m_s=g("MPC_XY_VEL_MAX"),
        max_speed_up_m_s=g("MPC_Z_VEL_MAX_UP"), max_speed_down_m_s=g("MPC_Z_VEL_MAX_DN"),
        max_accel_m_s2=g("MPC_ACC_HOR"), max_accel_up_m_s2=g("MPC_ACC_UP_MAX"), max_accel_down_m_s2=g("MPC_ACC_DOWN_MAX"),
        max_jerk_m_s3=g("MPC_JERK_AUTO"), yaw_rate_max_rad_s=math.radians(g("MPC_YAWRAUTO_MAX")),
        yaw_accel_max_rad_s2=math.radians(g("MPC_YAWRAUTO_ACC")), offboard_loss_timeout_s=g("COM_OF_LOSS_T"),
        offboard_loss_mode=OFFBOARD_ACTIONS.get(int(g("COM_OBL_RC_ACT")), FlightMode.HOLD),
        disarm_after_land_s=g("COM_DISARM_LAND"), disarm_preflight_s=g("COM_DISARM_PRFLT"),
        orbit_radius_max_m=g("MC_ORBIT_RAD_MAX"), orbit_yaw_default=OrbitYaw(int(g("MC_ORBIT_YAW_MOD"))),
        sticks=StickShaping(
            deadzone=g("MPC_HOLD_DZ"), xy_expo=g("MPC_XY_MAN_EXPO"), z_expo=g("MPC_Z_MAN_EXPO"),
            yaw_expo=g("MPC_YAW_EXPO"), speed_xy_m_s=g("MPC_VEL_MANUAL"), speed_up_m_s=g("MPC_Z_VEL_MAX_UP"),
            speed_down_m_s=g("MPC_Z_VEL_MAX_DN"), yaw_rate_rad_s=math.radians(g("MPC_MAN_Y_MAX")),
            tilt_max_rad=math.radians(min(g("MPC_MAN_TILT_MAX"), g("FC_TILT_MAX")))),
        max_tilt_rad=math.radians(g("FC_TILT_MAX")),
        max_jerk_manual_m_s3=g("MPC_JERK_MAX"), manual_loss_timeout_s=g("COM_RC_LOSS_T"),
        manual_loss_mode=MANUAL_LOSS_ACTIONS.get(int(g("NAV_RCL_ACT")), FlightMode.HOLD),
        manual_loss_exceptions=int(g("COM_RCL_EXCEPT")),
        hover_rotor_speed_rad_s=hover_rotor_speed_rad_s, offboard_entry_blend=not scripted,
        takeoff_alt_acceptance_m=g("NAV_MC_ALT_RAD"),
        geofence_action=int(g("GF_ACTION")), geofence_max_hor_m=g("GF_MAX_HOR_DIST"),
        geofence_max_ver_m=g("GF_MAX_VER_DIST"), datalink_loss_action=int(g("NAV_DLL_ACT")),
        datalink_loss_timeout_s=g("COM_DL_LOSS_T"), nav=nav_config(params),
    )


def nav_config(params: ParameterStore) -> NavConfig:
    """The navigator's settings (missions, Return) from the parameters."""
    g = params.get
    return NavConfig(
        cruise_speed_m_s=g("MPC_XY_CRUISE"), max_speed_xy_m_s=g("MPC_XY_VEL_MAX"), takeoff_speed_m_s=g("MPC_TKO_SPEED"),
        max_speed_up_m_s=g("MPC_Z_VEL_MAX_UP"), max_speed_down_m_s=g("MPC_Z_VEL_MAX_DN"),
        land_speed_m_s=g("MPC_LAND_SPEED"), takeoff_alt_m=g("MIS_TAKEOFF_ALT"), acceptance_radius_m=g("NAV_ACC_RAD"),
        alt_acceptance_m=g("NAV_MC_ALT_RAD"), yaw_acceptance_rad=math.radians(g("MIS_YAW_ERR")),
        rtl_return_alt_m=g("RTL_RETURN_ALT"), rtl_descend_alt_m=g("RTL_DESCEND_ALT"),
        rtl_land_delay_s=g("RTL_LAND_DELAY"),
    )


_COMMANDER_PARAMS = frozenset({
    "MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_SPEED", "MPC_XY_CRUISE", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR", "MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX", "MPC_JERK_AUTO", "MPC_YAWRAUTO_MAX",
    "MPC_YAWRAUTO_ACC", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
    "MC_ORBIT_RAD_MAX", "MC_ORBIT_YAW_MOD", "MPC_HOLD_DZ", "MPC_XY_MAN_EXPO", "MPC_Z_MAN_EXPO", "MPC_YAW_EXPO",
    "MPC_VEL_MANUAL", "MPC_MAN_Y_MAX", "MPC_JERK_MAX", "COM_RC_LOSS_T", "NAV_RCL_ACT", "COM_RCL_EXCEPT",
    "NAV_ACC_RAD", "NAV_MC_ALT_RAD", "MIS_YAW_ERR", "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY",
    "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "NAV_DLL_ACT", "COM_DL_LOSS_T", "MPC_MAN_TILT_MAX",
    "FC_TILT_MAX",
})


class Vehicle:
    def __init__(self, params: ParameterStore, estimator: Estimator, hover_rotor_speed_rad_s: float,
                 link_names: tuple[str, ...] = ("gcs", "api"), reference: Reference | None = None) -> None:
        self.params = params
        self.estimator = estimator
        self.hover_rotor_speed_rad_s = hover_rotor_speed_rad_s
        self.commander = Commander(commander_config(params, hover_rotor_speed_rad_s), reference)
        self._commander_dirty = False
        params.on_change.append(self._on_param_change)
        profiles = {"gcs": NORMAL_PROFILE, "api": ONBOARD_PROFILE}
        self.schedulers = {name: TelemetryScheduler(profiles.get(name, NORMAL_PROFILE)) for name in link_names}
        self.mission_store = MissionStore()
        self.mission_store.on_change.append(self._mission_changed)
        self.mission = MissionProtocol(self.mission_store, set_current=self.commander.set_mission_current)
        self.mission.current_seq_provider = lambda: self.commander.mission.current
        self.status = VehicleStatus()
        self.session_horizon_us: int | None = None
        # Asked before every arming: a reason to refuse it (the FC's controller self-check), or None.
        self.arm_check: Callable[[], str | None] | None = None
        # Asked for each attitude setpoint and before Altitude mode: why the controller flying
        # cannot take one (a controller with a position interface only), or None.
        self.attitude_setpoint_refusal: Callable[[], str | None] | None = None
        self.crashed = False
        # No plant datagram for a while (fc/app.py): reported in the heartbeat, arming refused.
        self.simulator_lost = False
        self._events: list[VehicleEvent] = []
        self._origin: GlobalOrigin | None = None
        self._home: HomePosition | None = None
        self._home_version = -1
        self._plans_pending = False  # a list arrived before the global origin was known
        self._zero_controls = np.zeros(4)
        self.last_output = OutputCommand(self._zero_controls, False, "stopped")
        self._control_output = OutputCommand(self._zero_controls, True, "control")  # (HIL controls, a view)
        self.steady = False  # the last step was the commander's steady one (nothing changed state)
        self._status_time_us = -1  # FC time `status` was last brought up to date
        self._step_time_us = 0
        self.rejected_setpoints = 0
        self._rows_scratch = np.zeros((0, ROW_WIDTH))
        self._streams = EstimateStreams(estimator.estimate)
        self._last_setpoint_complaint_us = -10**12
        # Sensor health, arming checks and position loss (fc/vehicle/sensor_checks.py); dead
        # reckoning while the position source is lost in flight (docs/sensor-faults.md).
        self.sensor_checks = SensorChecks(estimator)
        self.dead_reckoning = DeadReckoning()

    # ------------------------------------------------------------------ events
    def _event(self, level: str, text: str) -> None:
        self._events.append(VehicleEvent(level, text))

    def has_events(self) -> bool:
        return bool(self._events) or self.commander.has_events()

    def drain_events(self) -> list[VehicleEvent]:
        for e in self.commander.drain_events():
            self._events.append(VehicleEvent(_LEVEL.get(e.severity, "info"), e.text))
        events, self._events = self._events, []
        return events

    def _on_param_change(self, name: str, _value) -> None:
        if name in _COMMANDER_PARAMS:
            self._commander_dirty = True

    # ------------------------------------------------------------------ clock
    def may_step(self, time_us: int) -> bool:
        return self.session_horizon_us is None or time_us <= self.session_horizon_us

    @property
    def scripted(self) -> bool:
        return self.session_horizon_us is not None

    # ------------------------------------------------------------------ control step
    def step(self, time_us: int, cascade: Cascade) -> OutputCommand:
        if self._commander_dirty:
            # Limits and timeouts change between steps; the commander keeps its state.
            self.commander.reconfigure(commander_config(self.params, self.hover_rotor_speed_rad_s, self.scripted))
            self._commander_dirty = False
        est = self.estimator.estimate
        if time_us >= self.sensor_checks.due_us:
            self._check_sensors(time_us)
        dead_reckoning = self.dead_reckoning.active
        if dead_reckoning:
            self.dead_reckoning.propagate(est, self.sensor_checks.baro_down_m())
        if self._origin is None or self._home_version != self.commander.home_version:
            self._update_origin_and_home(est)
        commander = self.commander
        ref = commander.step(time_us, est)
        # A steady step (the commander's compiled one) changes no mode, arming or landed state.
        self.steady = commander.steady
        mode = OutputMode.CONTROL if self.steady else commander.output_mode
        if mode is OutputMode.CONTROL and (est.valid(time_us) or (dead_reckoning and self._imu_fresh(est, time_us))):
            cascade.step(est, ref)
            out = self._control_output
            if out.controls is not cascade.controls:  # a new cascade (parameters changed)
                out = self._control_output = OutputCommand(cascade.controls, True, "control")
        else:
            self.steady = False
            cascade.disengage()
            armed = mode is not OutputMode.STOPPED
            out = OutputCommand(self._zero_controls, armed, "idle" if armed else "stopped")  # idle = 300 rad/s
        self.last_output = out
        self._step_time_us = time_us
        return out

    def steady_step_done(self, time_us: int) -> None:
        """A steady step run by compiled code (fc/fast_step.py): what `step` leaves behind."""
        self.steady = self.commander.steady = True
        self.last_output = self._control_output
        self._step_time_us = time_us
        if time_us >= self.sensor_checks.due_us:
            self._check_sensors(time_us)

    @staticmethod
    def _imu_fresh(est, time_us: int, max_age_us: int = 100_000) -> bool:
        """What dead reckoning needs to go on controlling: IMU and rotor speeds fresh."""
        return (0 <= est.last_imu_us and time_us - est.last_imu_us <= max_age_us
                and 0 <= est.last_rpm_us and time_us - est.last_rpm_us <= max_age_us)

    def _check_sensors(self, time_us: int) -> None:
        """The sensor checks' round (every SensorCheckConfig.check_period_us): health texts, and
        the position source lost or back (the commander's PositionLoss failsafe, dead reckoning)."""
        checks = self.sensor_checks
        checks.run(time_us)
        for level, text in checks.drain_events():
            self._event(level, text)
        commander = self.commander
        lost = commander.armed and checks.reason("odometry") is not None
        dr = self.dead_reckoning
        if lost and not dr.active and (checks.reason("odometry") == "TIMEOUT" or checks.good_pose is not None):
            est = self.estimator.estimate
            if checks.reason("odometry") == "TIMEOUT":  # none arrived since: the estimate holds the last one
                t0 = est.last_odometry_us
            else:  # stale or rejected: from the last the checks accepted
                t0, q, v, p = checks.good_pose
                est.quaternion[:], est.velocity_ned_m_s[:], est.position_ned_m[:] = q, v, p
            dr.start(est, t0)
            self._event("critical", f"Vision position {checks.reason('odometry')}: dead reckoning on the IMU")
        elif dr.active and (not lost or not commander.armed):
            dr.stop()
        commander.position_source(lost)

    def _update_origin_and_home(self, est) -> None:
        if (self._origin is None and est.last_gps_us >= 0 and est.gps_fix_type >= 3
                and self.sensor_checks.reason("gps") is None):  # (not from a GPS the checks reject)
            at_gps = GlobalOrigin(est.lat_deg, est.lon_deg, est.alt_amsl_m)
            lat, lon, alt = at_gps.geodetic_from_ned(-np.asarray(est.position_ned_m))
            self._origin = GlobalOrigin(lat, lon, alt)
            self.sensor_checks.origin_ned = self._origin.ned_from_geodetic  # (the GPS consistency check)
        home_ned = self.commander.home_position_ned_m
        if self._origin is not None:
            self._home_version = self.commander.home_version
            if home_ned is None and self._home is None:
                home_ned = np.array(est.position_ned_m)  # PX4 sets home once the position is valid
            if home_ned is not None and (self._home is None or tuple(home_ned) != self._home.position_ned_m):
                lat, lon, alt = self._origin.geodetic_from_ned(home_ned)
                self._home = HomePosition(lat, lon, alt, tuple(float(v) for v in home_ned))
            if self._plans_pending:
                self._plans_pending = False
                self._mission_changed(mission_items.MISSION, self.commander.mission.current)
                self._mission_changed(mission_items.FENCE, 0)

    # ------------------------------------------------------------------ missions
    def _mission_changed(self, mission_type: int, current_seq: int) -> None:
        """A list was uploaded or cleared: the mission and the fence, in the local frame, to the
        commander (once the global origin is known: until then they wait)."""
        if self._origin is None:
            self._plans_pending = True
            return
        items = self.mission_store.lists[mission_type]
        if mission_type == mission_items.MISSION:
            self.commander.set_mission(plan_from_items(items, self._origin), current_seq)
            self.commander.mission_events.append((NavEvent.CURRENT, self.commander.mission.current))
        elif mission_type == mission_items.FENCE:
            self.commander.set_geofence(areas_from_items(items, self._origin))

    def mission_progress(self) -> tuple[int, int, int]:
        """MISSION_CURRENT's seq, total and mission_state, as PX4 reports them."""
        c = self.commander
        m = c.mission
        if not m.total:
            return 0, 0, mavlink.MISSION_STATE_NO_MISSION
        if m.finished:
            state = mavlink.MISSION_STATE_COMPLETE
        elif not m.started:
            state = mavlink.MISSION_STATE_NOT_STARTED
        elif c.mode is FlightMode.MISSION:
            state = mavlink.MISSION_STATE_ACTIVE
        else:
            state = mavlink.MISSION_STATE_PAUSED
        return m.current, m.total, state

    def mission_messages(self) -> list:
        """MISSION_CURRENT on a change of the current item, MISSION_ITEM_REACHED per item reached
        (PX4 sends both when its mission result changes), for every link."""
        events = self.commander.mission_events
        if not events:
            return []
        out = []
        for kind, seq in events:
            if kind is NavEvent.REACHED:
                out.append(mavlink.MAVLink_mission_item_reached_message(seq))
            else:
                out.append(mission_current_message(*self.mission_progress()))
        events.clear()
        return out

    def poll_mission_protocol(self) -> Outgoing | None:
        return self.mission.poll()

    def _refresh_status(self, time_us: int) -> VehicleStatus:
        """Bring `status` up to date for the telemetry of FC time `time_us` (only when something
        is sent: building it every step would cost more than the control law)."""
        s = self.status
        if self._status_time_us == time_us:
            return s
        self._status_time_us = time_us
        est = self.estimator.estimate
        out = self.last_output
        c = self.commander
        s.time_us = time_us
        s.booting = est.last_imu_us < 0
        s.armed = c.armed
        s.mode = c.mode
        s.landed_state = int(c.landed_state)
        s.failsafe = c.failsafe_active
        s.crashed = self.crashed
        s.prearm_ok = (c.prearm_check(time_us, est)[0] and self.sensor_checks.arming_refusal() is None
                       if not c.armed else True)
        base = sensor_health(est, time_us)
        checked = self.sensor_checks.health()
        s.health = dataclasses.replace(checked, motors=base.motors, ahrs=base.ahrs) if self.sensor_checks.checks else base
        s.estimate = est
        s.origin = self._origin
        s.home = self._home
        if est.last_gps_us >= 0:
            s.gps = GpsReport(est.last_gps_us, est.gps_fix_type, est.lat_deg, est.lon_deg, est.alt_amsl_m)
        s.throttle_pct = 100.0 * sum(out.controls.tolist()) / 4.0 if out.armed else 0.0
        s.mission = self.mission_progress()
        s.orbit = c.active_orbit
        return s

    # ------------------------------------------------------------------ telemetry
    def telemetry_due(self, time_us: int, link: str) -> list:
        due = self.schedulers[link].due(time_us)
        if not due:
            return []
        status = self._refresh_status(time_us)
        out = []
        for msg_id in due:
            msg = build_message(msg_id, status)
            if msg is not None:
                out.append(msg)
        return out

    def telemetry_frames(self, time_us: int, link: str, codec) -> bytes:
        """`telemetry_due` as frames for `codec` (the same bytes as packing those messages): the
        estimate's own streams are encoded straight from the estimate, and the vehicle status is
        brought up to date only if another message is due too."""
        due = self.schedulers[link].due(time_us)
        if not due:
            return b""
        # (the compiled encoders do not sign: a signing link's frames are packed by pymavlink)
        streams = self._streams if not codec.signing.sign_outgoing else ()
        frames = []
        status = None
        for msg_id in due:
            if msg_id in streams:
                frames.append(streams.frame(msg_id, codec, time_us))
                continue
            if status is None:
                status = self._refresh_status(time_us)
            msg = build_message(msg_id, status)
            if msg is not None:
                frames.append(pack_message(msg, codec))
        return b"".join(frames)

    def heartbeat_messages(self) -> list:
        # Sent on the wall clock, also while a scripted session holds FC time: show the
        # commander's state now, not the last step's, so that a mode change or an arming made
        # while the clock stands still is confirmed (QGC and MAVSDK check the heartbeat).
        s, c = self.status, self.commander
        s.armed, s.mode, s.failsafe, s.crashed = c.armed, c.mode, c.failsafe_active, self.crashed
        s.booting = self.estimator.estimate.last_imu_us < 0
        hb = heartbeat(s)
        if self.simulator_lost:
            # No sensor data at all: EMERGENCY armed (nothing flies the vehicle: it is going
            # down), CRITICAL disarmed (fc/app.py, docs/security.md "Killed processes").
            hb.system_status = mavlink.MAV_STATE_EMERGENCY if c.armed else mavlink.MAV_STATE_CRITICAL
        return [hb]

    def restart_telemetry_clock(self) -> None:
        """FC time begins again (a new simulator session, fc/app.py): every stream the links
        have is due at once, its interval kept. (HEARTBEAT's own schedule cannot be set; the
        wall-clock heartbeat covers it until FC time has passed its old deadline.)"""
        for scheduler in self.schedulers.values():
            for msg_id in SUPPORTED_MESSAGES:
                interval = scheduler.interval_us(msg_id)
                if interval is not None and msg_id != mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    scheduler.set_message_interval(msg_id, interval, 0)

    # ------------------------------------------------------------------ incoming
    def ack(self, msg, result: int, result_param2: int = 0):
        return mavlink.MAVLink_command_ack_message(msg.command, result, 0, result_param2, msg.get_srcSystem(), msg.get_srcComponent())

    def plant_command_refusal(self, msg) -> str | None:
        if msg.command == mavlink.MAV_CMD_INJECT_FAILURE and int(self.params.get("SYS_FAILURE_EN")) != 1:
            return "Failure injection disabled: set SYS_FAILURE_EN to 1"
        return None

    def handle(self, msg, now_us: int, link: str, sender: tuple[str, int] | None = None) -> list:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            target = msg.target_component
            if target not in (0, FC_COMPONENT_ID):
                return []
            return self._command(msg, now_us, link)
        if kind == "SET_MODE":
            if msg.target_system not in (0, SYSTEM_ID):
                return []
            mode = mode_from_set_mode(msg.base_mode, msg.custom_mode)
            self._change_mode(mode, now_us)  # no ACK for SET_MODE (QGC checks the heartbeat)
            return []
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system not in (0, SYSTEM_ID) or msg.target_component not in (0, FC_COMPONENT_ID):
                return []
            self._setpoint(msg, now_us)
            return []
        if kind == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, SYSTEM_ID) or msg.target_component not in (0, FC_COMPONENT_ID):
                return []
            self._attitude_setpoint(msg, now_us)
            return []
        if kind in MissionProtocol.HANDLED:
            return self.mission.handle(msg, (link, sender))
        if kind == "MANUAL_CONTROL":
            if msg.target in (0, SYSTEM_ID):
                self.commander.manual_control(Sticks.from_manual_control(msg.x, msg.y, msg.z, msg.r), now_us)
            return []
        if kind in TUNE_MESSAGES:
            if msg.target_system in (0, SYSTEM_ID) and msg.target_component in (0, FC_COMPONENT_ID):
                self._tune(msg)
            return []
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                self.commander.gcs_heartbeat(now_us)
            return []
        if kind == "FILE_TRANSFER_PROTOCOL":
            return [self._ftp_nak(msg)]
        return []

    def _ftp_nak(self, msg):
        # No MAVLink FTP here: a NAK (UnknownCommand) makes MAVProxy fall back to the parameter
        # protocol at once instead of waiting for its FTP timeout.
        req = bytes(msg.payload)
        payload = bytearray(251)
        payload[0:2] = req[0:2]  # sequence
        payload[2] = req[2] if len(req) > 2 else 0  # session
        payload[3] = 129  # NAK
        payload[4] = 1  # size
        payload[5] = req[3] if len(req) > 3 else 0  # req_opcode
        payload[12] = 7  # kErrUnknownCommand
        return mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), list(payload))

    def _change_mode(self, mode, now_us: int) -> tuple[bool, str]:
        if isinstance(mode, str):
            self._event("warning", mode)
            return False, mode
        if mode is FlightMode.ALTCTL and self.attitude_setpoint_refusal is not None:
            refusal = self.attitude_setpoint_refusal()
            if refusal is not None:  # (Altitude mode flies an attitude setpoint: fc/vehicle/sticks.py)
                self._event("warning", f"Altitude mode refused: {refusal}")
                return False, f"Altitude mode refused: {refusal}"
        ok, reason = self.commander.set_mode(mode, now_us, self.estimator.estimate)
        if not ok:
            self._event("warning", reason)
        return ok, reason

    def _setpoint(self, msg, now_us: int) -> None:
        try:
            setpoint = parse_set_position_target_local_ned(msg, float(self.estimator.estimate.euler_rad[2]))
        except SetpointError as exc:
            self._setpoint_refused(str(exc), now_us)
            return
        self._queue_setpoint(setpoint, msg.time_boot_ms, now_us)

    def _attitude_setpoint(self, msg, now_us: int) -> None:
        """SET_ATTITUDE_TARGET into the same timeline as position setpoints (the same offboard
        stream, freshness and loss failsafe), if the controller flying takes attitude setpoints."""
        refusal = self.attitude_setpoint_refusal() if self.attitude_setpoint_refusal is not None else None
        if refusal is not None:
            self._setpoint_refused(refusal, now_us)
            return
        try:
            setpoint = parse_set_attitude_target(msg)
        except SetpointError as exc:
            self._setpoint_refused(str(exc), now_us)
            return
        self._queue_setpoint(setpoint, msg.time_boot_ms, now_us)

    def setpoints(self, rows: np.ndarray, now_us: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED decoded in bulk (fc.links.udp_link), each row its
        wire-order field values, handled exactly as `handle` handles them one by one. A datagram
        of nothing but the usual full-state setpoint of a scripted run (type_mask 0, LOCAL_NED,
        all finite), in order, goes into the timeline with one array copy; any other row goes
        through the same parser as a pymavlink message."""
        masks, frames = rows[:, _SP_MASK], rows[:, _SP_FRAME]
        plain = (masks == 0) & (frames == MAV_FRAME_LOCAL_NED) & np.isfinite(rows[:, 1:12]).all(axis=1)
        if plain.all():
            n = rows.shape[0]
            block = self._setpoint_rows(n)
            block[:, ROW_KIND] = KIND_CODES[SetpointKind.FULL_STATE]
            block[:, ROW_BLOCK:ROW_BLOCK + 9] = rows[:, 1:10]
            block[:, ROW_YAW], block[:, ROW_YAW_RATE] = rows[:, _SP_YAW], rows[:, _SP_YAW_RATE]
            block[:, ROW_MASK], block[:, ROW_FRAME] = 0, MAV_FRAME_LOCAL_NED
            block[:, ROW_TIME_BOOT_MS] = rows[:, _SP_TIME]
            times = rows[:, _SP_TIME].astype(np.int64) * 1000 if self.scripted else np.full(n, now_us, np.int64)
            if self.commander.offboard_rows(times, block, now_us):
                return
        for i in range(rows.shape[0]):
            time_boot_ms = int(rows[i, _SP_TIME])
            if plain[i]:
                row = rows[i]
                setpoint = OffboardSetpoint.from_block(
                    SetpointKind.FULL_STATE, row[1:10].reshape(3, 3).copy(), row[_SP_YAW], row[_SP_YAW_RATE],
                    0, MAV_FRAME_LOCAL_NED, time_boot_ms)
            else:
                msg = types.SimpleNamespace(**{name: rows[i, k].item() for k, name in enumerate(_SP_FIELDS)})
                msg.type_mask, msg.coordinate_frame, msg.time_boot_ms = int(masks[i]), int(frames[i]), time_boot_ms
                try:
                    setpoint = parse_set_position_target_local_ned(msg, float(self.estimator.estimate.euler_rad[2]))
                except SetpointError as exc:
                    self._setpoint_refused(str(exc), now_us)
                    continue
            self._queue_setpoint(setpoint, time_boot_ms, now_us)

    def _setpoint_rows(self, n: int) -> np.ndarray:
        """Scratch rows (the timeline's layout) for a bulk push."""
        if self._rows_scratch.shape[0] < n:
            self._rows_scratch = np.zeros((n, ROW_WIDTH))
        return self._rows_scratch[:n]

    def _queue_setpoint(self, setpoint: OffboardSetpoint, time_boot_ms: int, now_us: int) -> None:
        ok, reason = self.commander.offboard_setpoint(setpoint, now_us, apply_time_us(time_boot_ms, now_us, self.scripted))
        if not ok:
            self._setpoint_refused(reason, now_us)

    def _setpoint_refused(self, reason: str, now_us: int) -> None:
        self.rejected_setpoints += 1
        # One complaint per second of FC time: a 50 Hz stream of bad setpoints must not flood.
        if now_us - self._last_setpoint_complaint_us >= 1_000_000:
            self._event("warning", f"Setpoint rejected: {reason}")
            self._last_setpoint_complaint_us = now_us

    def _command(self, msg, now_us: int, link: str) -> list:
        cmd = msg.command
        p = command_params(msg)
        est = self.estimator.estimate
        A, D, U = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
        refusal = command_refusal(cmd, p, msg.get_type() == "COMMAND_INT", COMMAND_ARGS)
        if refusal is not None:  # (fc/vehicle/command_args.py: values first, state in the handlers)
            self._event("warning", refusal)
            return [self.ack(msg, D)]
        if cmd in TELEMETRY_COMMANDS:
            outcome = self.schedulers[link].handle_command(
                cmd, p, now_us, lambda mid: build_message(mid, self._refresh_status(self._step_time_us)))
            if outcome is not None:
                return [self.ack(msg, outcome.result), *outcome.messages]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = p[1] == FORCE_MAGIC
            refusal = self.arm_check() if p[0] == 1 and self.arm_check is not None else None
            if p[0] == 1 and self.simulator_lost:
                # The FC's clock (the plant's) stands still, so the estimate would look fresh.
                ok, reason = False, "Arming denied: no sensor data (simulator lost)"
            elif refusal is not None:  # the controller's self-check (fc/controllers/guard.py); force cannot skip it
                ok, reason = False, refusal
            elif p[0] == 1 and not force and self.sensor_checks.arming_refusal() is not None:
                ok, reason = False, self.sensor_checks.arming_refusal()  # (PX4: force skips the preflight checks)
            elif p[0] == 1:
                ok, reason = self.commander.arm(now_us, est, force)
            elif p[0] == 0:
                ok, reason = self.commander.disarm(now_us, force)
            else:
                ok, reason = False, f"arm/disarm param1 must be 0 or 1, got {p[0]:g}"
            if not ok:
                self._event("warning", reason)
            return [self.ack(msg, A if ok else D)]
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            home_alt = self._home.alt_amsl_m if self._home is not None else math.nan
            ok, reason = self.commander.takeoff(now_us, p[6], home_alt)
            if not ok:
                self._event("warning", reason)
            return [self.ack(msg, A if ok else D)]
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            ok, reason = self.commander.land(now_us, est)
            if not ok:
                self._event("warning", reason)
            return [self.ack(msg, A if ok else D)]
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            ok, _ = self._change_mode(mode_from_do_set_mode(p[0], p[1], p[2]), now_us)
            return [self.ack(msg, A if ok else D)]
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok, reason = self.commander.return_to_launch(now_us, est)
            if not ok:
                self._event("warning", reason)
            return [self.ack(msg, A if ok else D)]
        if cmd in (mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, mavlink.MAV_CMD_DO_PAUSE_CONTINUE):
            return [self.ack(msg, A if self._mission_command(cmd, p, now_us) else D)]
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            if self._origin is None:
                self._event("warning", "Reposition denied: no global position")
                return [self.ack(msg, D)]
            target = self._local_point(msg, p, self.commander.reference.position_ned_m)
            ok, reason = self.commander.reposition(now_us, target, math.radians(p[3]) if math.isfinite(p[3]) else math.nan)
            if not ok:
                self._event("warning", reason)
            return [self.ack(msg, A if ok else D)]
        if cmd == mavlink.MAV_CMD_DO_ORBIT:
            reason = yaw_behaviour_error(p[2])
            if reason is None and self._origin is None and any(map(math.isfinite, p[4:7])):
                reason = "Orbit denied: no global position"
            if reason is None:
                centre = self._local_point(msg, p, np.full(3, math.nan)) if self._origin is not None else (math.nan,) * 3
                ok, reason = self.commander.orbit(now_us, OrbitCommand(p[0], p[1], p[2], tuple(float(c) for c in centre)))
            if reason:
                self._event("warning", reason)
            return [self.ack(msg, D if reason else A)]
        if cmd == FC_CMD_SCRIPT_HOLD:
            return [self._script_hold(msg, p, now_us)]
        return [self.ack(msg, self._other_command(cmd, p, now_us))]

    def _other_command(self, cmd: int, p: list[float], now_us: int) -> int:
        """The result for a command this vehicle does not fly (fc/vehicle/command_answers.py)."""
        A, D, U = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:  # PX4: terminate = rotors off at once, in the air too (a forced disarm)
                self._event("critical", "Flight termination: rotors off")
                self.commander.disarm(now_us, True)
            return A
        if cmd == mavlink.MAV_CMD_RUN_PREARM_CHECKS:
            if self.commander.armed:
                self._event("warning", "Preflight checks denied: armed")
                return D
            ok, reason = self.commander.prearm_check(now_us, self.estimator.estimate)
            self._event("info" if ok else "warning", "Preflight checks pass" if ok else reason)
            return A
        if cmd == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if p[0] == 0 and (p[1] == 0 or not math.isfinite(p[1])):
                return A  # "do nothing"
            self._event("warning", REBOOT_REFUSED)
            return D
        if cmd == mavlink.MAV_CMD_PREFLIGHT_STORAGE:
            if p[0] in (0, 1):
                return A
            self._event("warning", STORAGE_RESET_REFUSED)
            return D
        answer = OTHER_COMMANDS.get(cmd)
        if answer is None:
            return U
        self._event("warning" if answer.result == D else "notice", answer.reason)
        return answer.result

    def _tune(self, msg) -> None:
        """PLAY_TUNE / PLAY_TUNE_V2: played (logged) as PX4 plays it; an empty tune, or a format
        PX4 cannot parse, is refused with a STATUSTEXT (the protocol has no ACK)."""
        fmt = getattr(msg, "format", TUNE_FORMAT_QBASIC1_1)
        text = "".join(str(getattr(msg, name, "") or "") for name in ("tune", "tune2"))
        if fmt != TUNE_FORMAT_QBASIC1_1:
            self._event("warning", f"Tune refused: format {fmt} (QBASIC 1.1 only)")
        elif not text.strip():
            self._event("warning", "Tune refused: empty")

    def _local_point(self, msg, p: list[float], keep: np.ndarray) -> np.ndarray:
        """A command's latitude, longitude and AMSL altitude (param5-7; COMMAND_INT: x, y in
        degE7) in local NED; a coordinate not given (NaN, or INT32_UNSET in COMMAND_INT) keeps
        `keep`'s (MAV_CMD_DO_REPOSITION, MAV_CMD_DO_ORBIT)."""
        if msg.get_type() == "COMMAND_INT":
            lat, lon = (math.nan if v == INT32_UNSET else v * 1e-7 for v in (p[4], p[5]))
        else:
            lat, lon = p[4], p[5]
        alt = p[6]
        n, e, d = self._origin.ned_from_geodetic(
            lat if math.isfinite(lat) else self._origin.lat_deg, lon if math.isfinite(lon) else self._origin.lon_deg,
            alt if math.isfinite(alt) else self._origin.alt_amsl_m)
        return np.array([n if math.isfinite(lat) else keep[0], e if math.isfinite(lon) else keep[1],
                         d if math.isfinite(alt) else keep[2]])

    def _mission_command(self, cmd: int, p: list[float], now_us: int) -> bool:
        """MAV_CMD_MISSION_START (param1 first item; PX4 ignores param2; arms), DO_SET_MISSION_CURRENT
        (param1 item, −1: keep), DO_PAUSE_CONTINUE (param1 0: Hold, 1: Mission)."""
        c = self.commander
        if cmd == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            if p[0] not in (0.0, 1.0):
                self._event("warning", f"Pause/continue: param1 must be 0 or 1, got {p[0]:g}")
                return False
            return self._change_mode(FlightMode.HOLD if p[0] == 0.0 else FlightMode.MISSION, now_us)[0]
        seq = p[0]
        if not (math.isnan(seq) or seq == -1):  # (−1 / NaN: keep the current item)
            if not (math.isfinite(seq) and seq >= 0 and seq == math.floor(seq)):
                self._event("warning", f"Mission item {seq:g} is not an item number")
                return False
            ok, reason = c.set_mission_current(int(seq))
            if not ok:
                self._event("warning", reason)
                return False
        if cmd == mavlink.MAV_CMD_MISSION_START:  # PX4: Mission mode, and arms (arm_disarm_reason mission_start)
            if not self._change_mode(FlightMode.MISSION, now_us)[0]:
                return False
            if not c.armed:
                ok, reason = c.arm(now_us, self.estimator.estimate)
                if not ok:
                    self._event("warning", reason)
                return ok
        return True

    def _script_hold(self, msg, p: list[float], now_us: int):
        if p[0] == 0:
            self.session_horizon_us = None
            self._commander_dirty = True
            return self.ack(msg, mavlink.MAV_RESULT_ACCEPTED, now_us // 1000)
        if p[0] != 1 or not math.isfinite(p[1]) or p[1] < 0:
            self._event("warning", "Script hold: param1 must be 0 or 1 and param2 a time in ms ≥ 0")
            return self.ack(msg, mavlink.MAV_RESULT_DENIED)
        horizon_us = int(round(p[1])) * 1000
        if self.session_horizon_us is not None and horizon_us < self.session_horizon_us:
            self._event("warning", "Script hold: the horizon cannot move back")
            return self.ack(msg, mavlink.MAV_RESULT_DENIED)
        if self.session_horizon_us is None or self.session_horizon_us < 0 and horizon_us >= 0:
            self._commander_dirty = True  # scripted: no offboard entry blend
        self.session_horizon_us = horizon_us
        return self.ack(msg, mavlink.MAV_RESULT_ACCEPTED, now_us // 1000)
