"""The vehicle logic, PX4-like: arming, flight modes, takeoff/land, offboard, failsafes, landing
detection and auto-disarm. It produces the ``Reference`` the cascade tracks and says whether the
rotors should be stopped, idling or controlled; it never touches MAVLink itself (the FC turns
commands into calls here, and drains ``drain_events()`` into STATUSTEXT and the log).

Time is the FC clock in µs (simulated time in lockstep); nothing here reads a clock, so a run is
deterministic given its inputs.

Structure (docs/commander.md draws it), as PX4 splits its commander:

* fc/vehicle/commander_states.py: the state machine as data. States (arming × flight phase:
  INIT, DISARMED, DISARMED_IN_AIR, IDLE, LIFTOFF, FLYING), triggers (commands and detections),
  the transition table (state, trigger) → guards, next state, actions or a refusal, and the
  mode table (what each FlightMode needs and does).
* this module: the interpreter of those tables (`Commander._fire`: every state change goes
  through it), the guards and actions they name, the step, and the reference generators.
* fc/vehicle/land_detector.py: landing and liftoff detection, auto-disarm timers.
* fc/vehicle/failsafe.py: the failsafe checks (offboard loss) and their configured actions.

Behaviour, and where it follows or departs from PX4:

* Arming (MAV_CMD_COMPONENT_ARM_DISARM): refused when the estimate is stale (IMU, odometry and
  rotor speeds fresh within ``estimate_max_age_s`` — also with force: the controllers cannot run
  blind), when tilted more than ``arm_max_tilt_rad`` (PX4's failure detector FD_FAIL_R/P, 60°,
  blocks arming the same way), in Land mode (PX4: "mode prevents arming"), in Offboard without
  fresh setpoints, and in the air unless forced (param2 = 21196) or ``airborne_start``. Home is
  set where the vehicle arms (PX4 sets home on arming).
* Disarm: refused in the air unless forced (PX4: "Disarming denied: not landed"). Auto-disarm
  COM_DISARM_LAND s after landing is detected and COM_DISARM_PRFLT s after arming without a
  takeoff (≤ 0 disables either, as in fc/params/specs/failsafe.toml).
* Modes: Hold and Position brake to a stop from the current reference state and hold there
  (PX4's Hold also brakes and holds; PX4 restarts its smoothing from the *vehicle* state, this FC
  from the *reference* state, so the reference stays continuous; the two differ by the tracking
  error). Position mode has no sticks here, so it holds like Hold. Land descends at
  MPC_LAND_SPEED all the way (PX4 descends faster above MPC_LAND_ALT1/2). Takeoff is accepted
  while disarmed (QGC arms after it is accepted) and starts on arming; it climbs at MPC_TKO_SPEED
  to MIS_TAKEOFF_ALT above home (or the commanded AMSL altitude) and switches to Hold at the
  takeoff point once within ``takeoff_alt_acceptance_m`` (PX4: NAV_MC_ALT_RAD, then Loiter).
  Offboard is refused without a fresh stream (PX4 needs the stream before the switch) and
  falls back to COM_OBL_RC_ACT (Hold by default) once the stream is older than COM_OF_LOSS_T
  (strictly older, by FC time): no setpoint has *arrived* for that long, or the setpoint in
  force applies since longer (`SetpointTimeline.fresh`). Judging arrivals keeps a scripted
  queue that reaches far ahead from hiding a link that went silent (fc/vehicle/failsafe.py).
* Landing detection (PX4's land detector idea; the FC does not know the ground height): landed
  once, for ``land_detect_time_s`` without interruption (LNDMC_TRIG_TIME), the vertical speed is
  below ``land_detect_vz_max_m_s``, the horizontal below ``land_detect_vxy_max_m_s`` and the
  thrust is low: mean rotor ω² below ``land_detect_thrust_ratio`` of the hover ω² — a vehicle
  in the air cannot sit still on low thrust. If the hover rotor speed is not configured (NaN),
  "low thrust" is replaced by "the reference is at least ``land_detect_ref_gap_m`` below the
  vehicle" (it was commanded down and did not follow). The accelerometer cannot tell hover from
  ground contact (both read −g), so it is not used. Disabled during Takeoff
  (fc/vehicle/land_detector.py).
* Rotors (``output_mode``): STOPPED when disarmed; IDLE when armed on the ground (before takeoff,
  after landing; the FC should command idle rotor speeds and reset its controllers, as PX4 spins
  at idle and its position controller outputs no thrust when landed); CONTROL otherwise, including
  Offboard on the ground (state LIFTOFF: the stream may lift the vehicle; it counts as airborne
  once it has climbed ``liftoff_height_m`` above where it stood).
* Airborne start (the paper's scenarios start in the air at rest, rotors at hover): the first
  step (or ``initialise``) sets the landed state from ``airborne_start`` or from rotor speeds
  above ``land_detect_thrust_ratio`` of hover; arming in the air then holds the current
  position, continuing from the estimate's velocity.

The reference is continuous in P, V, A (and ψ, ψ̇, ψ̈) across every mode switch and setpoint,
except by design: when control starts (takeoff, arming in the air, offboard on the ground) it
starts at the estimate, and with ``offboard_entry_blend = False`` the first offboard full-state
setpoint applies directly (the paper's deliberate initial tracking error).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fc.state import ATTITUDE_MODE_ALTITUDE, ATTITUDE_MODE_ATTITUDE, ATTITUDE_MODE_POSITION, Estimate, Reference
from fc.vehicle import offboard_follow as of
from fc.vehicle.commander_states import (
    DETECTIONS,
    MODES,
    ROWS,
    Action,
    CommanderEvent,
    EventKind,
    Go,
    Guard,
    Guidance,
    LandedState,
    OutputMode,
    Reply,
    Request,
    Severity,
    State,
    Trigger,
    When,
)
from fc.vehicle.failsafe import DataLinkLoss, FailsafeCheck, GeofenceBreach, ManualControlLoss, OffboardLoss, PositionLoss
from fc.vehicle.land_detector import AutoDisarm, LandDetector
from fc.vehicle.modes import FlightMode
from fc.vehicle.navigator import Event as NavEvent
from fc.vehicle.navigator import LocalItem, Mission, NavConfig, ReturnToLaunch
from fc.vehicle import orbit as orbits
from fc.vehicle.orbit import CircleGenerator, Orbit, OrbitCommand, OrbitYaw
from fc.vehicle.reference import FullStateFollower, SmoothingConfig, SmoothTarget
from fc.vehicle.setpoints import OffboardSetpoint, SetpointKind, SetpointTimeline
from fc.vehicle.sticks import StickInput, Sticks, StickShaping
from sitl_common.rotations import euler_rate_matrix
from sitl_common.sim_protocol import ROTOR_SPEED_MAX_RAD_S

__all__ = [
    "FORCE_MAGIC", "Commander", "CommanderConfig", "CommanderEvent", "EventKind", "LandedState", "OutputMode",
    "Severity", "State",
]


GRAVITY_M_S2 = 9.81  # the controllers' model's g (fc/quadrotor/controller_model.py), with which ω_hover is computed
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming


@dataclass(frozen=True)
class CommanderConfig:
    """Vehicle settings; the FC fills the PX4-named ones from its parameters (SI units: the
    yaw limits are PX4 deg/s and deg/s² converted to radians)."""

    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_speed_m_s: float = 1.5  # MPC_TKO_SPEED
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    cruise_speed_m_s: float = 5.0  # MPC_XY_CRUISE (Hold, Takeoff, Land, reposition)
    max_speed_xy_m_s: float = 12.0  # MPC_XY_VEL_MAX (offboard position/velocity setpoints)
    max_speed_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    max_speed_down_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    max_accel_m_s2: float = 3.0  # MPC_ACC_HOR
    max_accel_up_m_s2: float = 4.0  # MPC_ACC_UP_MAX
    max_accel_down_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX (z uses the smaller of the two)
    max_jerk_m_s3: float = 4.0  # MPC_JERK_AUTO
    yaw_rate_max_rad_s: float = math.radians(60.0)  # MPC_YAWRAUTO_MAX
    yaw_accel_max_rad_s2: float = math.radians(20.0)  # MPC_YAWRAUTO_ACC
    yaw_jerk_max_rad_s3: float = math.radians(40.0)  # no PX4 equivalent
    sticks: StickShaping = field(default_factory=StickShaping)  # MPC_VEL_MANUAL, MPC_MAN_Y_MAX, …
    max_jerk_manual_m_s3: float = 8.0  # MPC_JERK_MAX (the sticks' reference)
    manual_loss_timeout_s: float = 0.5  # COM_RC_LOSS_T
    manual_loss_mode: FlightMode = FlightMode.HOLD  # NAV_RCL_ACT (1 Hold, 2 Return, 3 Land)
    manual_loss_exceptions: int = 0  # COM_RCL_EXCEPT (bit 0 Mission, bit 1 Hold, bit 2 Offboard)
    orbit_radius_max_m: float = 1000.0  # MC_ORBIT_RAD_MAX
    orbit_yaw_default: OrbitYaw = OrbitYaw.FRONT_TO_CENTRE  # MC_ORBIT_YAW_MOD
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_mode: FlightMode = FlightMode.HOLD  # COM_OBL_RC_ACT
    geofence_action: int = 2  # GF_ACTION (PX4 values: 0 none, 1 warn, 2 Hold, 3 Return, 5 Land)
    geofence_max_hor_m: float = 0.0  # GF_MAX_HOR_DIST (0: off)
    geofence_max_ver_m: float = 0.0  # GF_MAX_VER_DIST (0: off)
    datalink_loss_action: int = 0  # NAV_DLL_ACT (0 off, 1 Hold, 2 Return, 3 Land)
    datalink_loss_timeout_s: float = 10.0  # COM_DL_LOSS_T
    nav: NavConfig = field(default_factory=NavConfig)  # missions and Return (fc/vehicle/navigator.py)
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND (≤ 0 disables)
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT (≤ 0 disables)
    estimate_max_age_s: float = 0.1
    arm_max_tilt_rad: float = math.radians(60.0)  # FD_FAIL_R / FD_FAIL_P
    takeoff_alt_acceptance_m: float = 0.8  # NAV_MC_ALT_RAD
    liftoff_height_m: float = 0.3
    land_detect_vz_max_m_s: float = 0.25  # LNDMC_Z_VEL_MAX is 0.5, with a thrust test too
    land_detect_vxy_max_m_s: float = 1.5  # LNDMC_XY_VEL_MAX
    land_detect_time_s: float = 1.0  # LNDMC_TRIG_TIME
    land_detect_thrust_ratio: float = 0.5  # of hover thrust (mean ω² / ω_hover²)
    hover_rotor_speed_rad_s: float = math.nan  # NaN: use the reference-gap criterion instead
    land_detect_ref_gap_m: float = 0.3
    airborne_start: bool = False
    offboard_blend_rad_s: float = 2.0  # linear bandwidth of the full-state follower's correction
    offboard_entry_blend: bool = True  # False: first full-state setpoint applies directly
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    max_tilt_rad: float = math.radians(60.0)  # FC_TILT_MAX (attitude integrated from body rates)

    @property
    def max_accel_z_m_s2(self) -> float:
        return min(self.max_accel_up_m_s2, self.max_accel_down_m_s2)

    @property
    def thrust_max_per_mass_m_s2(self) -> float:
        """T/m of all rotors at ω_max in the controllers' model: an attitude setpoint's thrust 1.
        Hover thrust is the weight at ω_hover and thrust goes with ω², so T_max/m̄ = g (ω_max/ω_hover)²
        (PX4's normalised thrust with a quadratic thrust model, THR_MDL_FAC = 1)."""
        ratio = ROTOR_SPEED_MAX_RAD_S / self.hover_rotor_speed_rad_s
        return GRAVITY_M_S2 * ratio * ratio


class Generator(enum.Enum):
    """What produces one part of the reference (translation, heading); None: nothing yet, the
    reference was reset to the vehicle's state and the next run configures the mode's."""

    SMOOTH = enum.auto()  # SmoothTarget: jerk-limited toward a position or velocity target
    FOLLOW = enum.auto()  # FullStateFollower: offboard full-state setpoints
    ORBIT = enum.auto()  # CircleGenerator: around the orbit's circle (fc/vehicle/orbit.py)
    ATTITUDE = enum.auto()  # offboard attitude / body-rate setpoints: P_r follows the vehicle
    ALTITUDE = enum.auto()  # Altitude mode: the smoother on the vertical axis, P_r follows horizontally


# Module-level names for the members the step compares (an enum member looked up on its class
# costs ~0.5 µs in CPython 3.11; the step compares a dozen).
_INIT, _DISARMED_IN_AIR, _LIFTOFF, _FLYING = State.INIT, State.DISARMED_IN_AIR, State.LIFTOFF, State.FLYING
_SMOOTH, _FOLLOW, _ORBIT = Generator.SMOOTH, Generator.FOLLOW, Generator.ORBIT
_ATTITUDE, _ALTITUDE = Generator.ATTITUDE, Generator.ALTITUDE
_G_CLIMB, _G_DESCEND, _G_OFFBOARD, _G_ORBIT, _G_STICKS, _G_ALTITUDE = (
    Guidance.CLIMB, Guidance.DESCEND, Guidance.OFFBOARD, Guidance.ORBIT, Guidance.STICKS, Guidance.ALTITUDE)
_G_MISSION, _G_RETURN = Guidance.MISSION, Guidance.RETURN
_OFFBOARD, _HOLD = FlightMode.OFFBOARD, FlightMode.HOLD
_FULL_STATE, _POSITION = SetpointKind.FULL_STATE, SetpointKind.POSITION
_ATTITUDE_SP, _BODY_RATE_SP = SetpointKind.ATTITUDE, SetpointKind.BODY_RATE


class Commander:
    """One vehicle's state machine. Call ``step`` once per control step (after feeding it the
    commands and setpoints that arrived); it returns the reference to track."""

    def __init__(self, config: CommanderConfig = CommanderConfig(), reference: Reference | None = None):
        # The state the compiled steady step shares (fc.vehicle.offboard_follow: CI_*, CF_*);
        # `_ref_time_us`, `_offboard_seq` and `_last_yaw_setpoint` are views of it.
        self._ints = np.zeros(of.CI_SIZE, np.int64)
        self._floats = np.zeros(of.CF_SIZE)
        self._ints[of.CI_OFFBOARD_SEQ] = -1
        self._steady = False  # the last step ended in the state the compiled step continues
        self.steady = False  # the last step was the compiled one: no state but the generators' changed
        self._timeline = SetpointTimeline()
        self._land = LandDetector(config)
        self._auto_disarm = AutoDisarm()
        self._offboard = OffboardLoss(self._timeline)
        self._sticks = StickInput()
        self._last_position = np.zeros(3)  # from the last estimate seen (for commands between steps)
        self._home_ned: np.ndarray | None = None
        self._geofence = GeofenceBreach(self._last_position, lambda: self._home_ned)
        self._datalink = DataLinkLoss()
        self._position_loss = PositionLoss()
        self._failsafes: tuple[FailsafeCheck, ...] = (
            self._offboard, ManualControlLoss(self._sticks), self._geofence, self._datalink, self._position_loss)
        self._mission = Mission(config.nav)
        self._rtl = ReturnToLaunch(config.nav)
        self._nav_events: list = []  # the navigator's, as the step handles them
        self.mission_events: list[tuple[NavEvent, int]] = []  # CURRENT / REACHED, for MISSION_CURRENT / _ITEM_REACHED
        # The state machine: state, mode (and what it means), the failsafe in force.
        self._state = State.INIT
        self._detections = DETECTIONS[State.INIT]
        self._mode = _HOLD
        self._spec = MODES[_HOLD]
        self._cfg = config
        self._apply_config(config)  # (sets `_watching`: the failsafes that watch the mode in force)
        self._failsafe: FailsafeCheck | None = None  # set by a failsafe, cleared by the operator
        self._events: list[CommanderEvent] = []
        self._ref = Reference() if reference is None else reference
        # The generators write straight into the reference: rows p, v, a of the three axes, and
        # of the heading (views of its bus).
        values = self._ref.values
        pos = Reference.RECORD.span("reference.position_ned_m").start
        yaw = Reference.RECORD.span("reference.yaw_rad").start
        assert Reference.RECORD.span("reference.accel_ned_m_s2").stop == pos + 9
        assert Reference.RECORD.span("reference.yaw_accel_rad_s2").stop == yaw + 3
        self._ref_rows = values[pos:pos + 9].reshape(3, 3)
        self._ref_yaw_rows = values[yaw:yaw + 3].reshape(3, 1)
        self.home_version = 0  # counts changes of home (the vehicle re-derives its geodetic home)
        self._ref_time_us = 0
        self._smooth = SmoothTarget(3, config.smoothing)
        self._yaw_smooth = SmoothTarget(1, config.smoothing, wrap=True)
        blend = dataclasses.replace(config.smoothing, bandwidth_rad_s=config.offboard_blend_rad_s)
        self._follow = FullStateFollower(3, blend)
        self._follow.set_limits(
            [config.max_speed_xy_m_s, config.max_speed_xy_m_s, min(config.max_speed_up_m_s, config.max_speed_down_m_s)],
            [config.max_accel_m_s2, config.max_accel_m_s2, config.max_accel_z_m_s2],
            config.max_jerk_m_s3,
        )
        self._yaw_follow = FullStateFollower(1, blend, wrap=True)
        self._yaw_follow.set_limits(config.yaw_rate_max_rad_s, config.yaw_accel_max_rad_s2, config.yaw_jerk_max_rad_s3)
        self._trans_gen: Generator | None = None
        self._yaw_gen: Generator | None = None
        self._offboard_seq = None
        # The offboard intake's memory: Offboard was entered and no setpoint applied since (the
        # first one may apply without blending, `offboard_entry_blend`).
        self._offboard_entry = False
        # Targets of the guidance (Takeoff's point and altitude, Hold's point and heading).
        self._takeoff_rel_alt_m = config.takeoff_alt_m
        self._takeoff_target = np.full(3, math.nan)
        self._hold_target: np.ndarray | None = None
        self._hold_yaw = math.nan
        self._last_yaw_setpoint = None
        # Orbit: the circle in force (None: not orbiting) and its circling generator.
        self._orbit: Orbit | None = None
        self._circle = CircleGenerator(config.smoothing)
        self._orbit_target = np.full(3, math.nan)  # the approach's point of the circle
        self._orbit_heading: float | None = None  # the approach's heading (None: held)
        # Attitude setpoints: the one in force, and the attitude (φ, θ) integrated from body rates.
        self._attitude_sp: OffboardSetpoint | None = None
        self._rate_attitude = [0.0, 0.0]
        self._estimate: Estimate | None = None  # this step's (the attitude generators follow it)

    # ================================================================== status
    @property
    def config(self) -> CommanderConfig:
        return self._cfg

    def reconfigure(self, config: CommanderConfig) -> None:
        """New limits, timeouts or blending between steps (parameter changes, scripted sessions);
        the state machine and the generators' states are kept."""
        self._cfg = config
        self._apply_config(config)

    def _apply_config(self, config: CommanderConfig) -> None:
        self._steady = False
        self._estimate_max_age_us = int(round(config.estimate_max_age_s * 1e6))
        for check in self._failsafes:
            check.configure(config)
        # Which checks watch which mode may depend on the settings (COM_RCL_EXCEPT).
        self._watch = {m: tuple(c for c in self._failsafes if c.watches(m)) for m in FlightMode}
        self._watching = self._watch[self._mode]
        self._stick_timeout_us = int(round(config.manual_loss_timeout_s * 1e6))
        self._mission.config = self._rtl.config = config.nav
        self._land.configure(config)
        self._ints[of.CI_LOSS_TIMEOUT] = self._offboard.timeout_us
        f = self._floats
        f[of.CF_LAND_VZ], f[of.CF_LAND_VXY] = config.land_detect_vz_max_m_s, config.land_detect_vxy_max_m_s
        f[of.CF_LAND_RATIO], f[of.CF_HOVER] = config.land_detect_thrust_ratio, config.hover_rotor_speed_rad_s

    # The parts of the state the compiled steady step reads and writes, as views of its vectors.
    @property
    def _ref_time_us(self) -> int:
        return int(self._ints[of.CI_REF_TIME])

    @_ref_time_us.setter
    def _ref_time_us(self, value: int) -> None:
        self._ints[of.CI_REF_TIME] = value

    @property
    def _offboard_seq(self) -> int | None:
        seq = int(self._ints[of.CI_OFFBOARD_SEQ])
        return None if seq < 0 else seq

    @_offboard_seq.setter
    def _offboard_seq(self, value: int | None) -> None:
        self._ints[of.CI_OFFBOARD_SEQ] = -1 if value is None else value

    @property
    def _last_yaw_setpoint(self) -> tuple[int, float] | None:
        """(apply time µs, yaw rate) of the last heading setpoint followed."""
        if not self._ints[of.CI_HAS_YAW_SP]:
            return None
        return int(self._ints[of.CI_YAW_SP_TIME]), float(self._floats[of.CF_YAW_SP_RATE])

    @_last_yaw_setpoint.setter
    def _last_yaw_setpoint(self, value: tuple[int, float] | None) -> None:
        self._ints[of.CI_HAS_YAW_SP] = value is not None
        if value is not None:
            self._ints[of.CI_YAW_SP_TIME], self._floats[of.CF_YAW_SP_RATE] = value

    @property
    def state(self) -> State:
        """Arming × flight phase (fc/vehicle/commander_states.py)."""
        return self._state

    @property
    def armed(self) -> bool:
        return self._state.armed

    @property
    def mode(self) -> FlightMode:
        return self._mode

    @property
    def on_ground(self) -> bool:
        return self._state.on_ground

    @property
    def landed_state(self) -> LandedState:
        return LandedState.ON_GROUND if self._state.on_ground else self._spec.in_air

    @property
    def failsafe_active(self) -> bool:
        """An automatic failsafe (offboard loss) chose the mode; cleared by the operator's next
        mode change, takeoff or arming (HEARTBEAT system_status CRITICAL while set, as PX4)."""
        return self._failsafe is not None

    @property
    def output_mode(self) -> OutputMode:
        state = self._state
        if not state.armed:
            return OutputMode.STOPPED
        return OutputMode.CONTROL if state.controlled else OutputMode.IDLE

    @property
    def home_position_ned_m(self) -> np.ndarray | None:
        return None if self._home_ned is None else self._home_ned.copy()

    @property
    def reference(self) -> Reference:
        """The last reference (the commander's own object, overwritten by each ``step``)."""
        return self._ref

    @property
    def timeline(self) -> SetpointTimeline:
        return self._timeline

    def has_events(self) -> bool:
        return bool(self._events)

    def drain_events(self) -> list[CommanderEvent]:
        events, self._events = self._events, []
        return events

    # ================================================================== commands
    def initialise(self, now_us: int, estimate: Estimate) -> None:
        """Landed state at start-up: in the air if configured so or if the rotors already turn
        near hover (a scenario that starts airborne). Called by the first ``step`` if not before;
        once the state is known, nothing."""
        if self._state is _INIT:
            self._fire(Trigger.INITIALISED, Request(now_us, estimate))

    def prearm_check(self, now_us: int, estimate: Estimate, force: bool = False) -> tuple[bool, str]:
        """The arming checks without arming (SYS_STATUS PREARM_CHECK, MAVSDK's is_armable): the
        guards of the arming row of the disarmed state the vehicle is in, or would be in."""
        state = self._state
        if state.armed:
            state = State.DISARMED if state.on_ground else State.DISARMED_IN_AIR
        request = Request(now_us, estimate)
        outcome = self._select(state, Trigger.ARM_FORCED if force else Trigger.ARM, request)
        assert isinstance(outcome, Go)
        return self._check(outcome.needs, request)

    def arm(self, now_us: int, estimate: Estimate, force: bool = False) -> tuple[bool, str]:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1 (``force``: param2 = 21196)."""
        return self._fire(Trigger.ARM_FORCED if force else Trigger.ARM, Request(now_us, estimate))

    def disarm(self, now_us: int, force: bool = False) -> tuple[bool, str]:
        return self._fire(Trigger.DISARM_FORCED if force else Trigger.DISARM, Request(now_us))

    def set_mode(self, mode: FlightMode, now_us: int, estimate: Estimate) -> tuple[bool, str]:
        """A mode change asked by the ground station (SET_MODE, MAV_CMD_DO_SET_MODE)."""
        return self._fire(Trigger.SET_MODE, Request(now_us, estimate, mode=mode))

    def takeoff(
        self, now_us: int, altitude_amsl_m: float = math.nan, home_alt_amsl_m: float = math.nan
    ) -> tuple[bool, str]:
        """MAV_CMD_NAV_TAKEOFF: param7 = AMSL altitude (QGC) or NaN (MAVSDK: MIS_TAKEOFF_ALT
        above home). Accepted while disarmed; the climb starts when armed."""
        return self._fire(Trigger.TAKEOFF, Request(now_us, altitude_amsl_m=altitude_amsl_m,
                                                   home_alt_amsl_m=home_alt_amsl_m))

    def land(self, now_us: int, estimate: Estimate) -> tuple[bool, str]:
        """MAV_CMD_NAV_LAND (at the current position)."""
        return self._fire(Trigger.LAND, Request(now_us, estimate, mode=FlightMode.LAND))

    def reposition(self, now_us: int, position_ned_m: np.ndarray, yaw_rad: float = math.nan) -> tuple[bool, str]:
        """MAV_CMD_DO_REPOSITION, already converted to local NED by the caller: fly to the point
        in Hold (PX4 does the same). NaN components keep the current reference value."""
        return self._fire(Trigger.REPOSITION, Request(now_us, position_ned_m=position_ned_m, yaw_rad=yaw_rad))

    def manual_control(self, sticks: Sticks, now_us: int) -> None:
        """MANUAL_CONTROL: the sticks Position mode flies by (fc/vehicle/sticks.py)."""
        self._sticks.push(sticks, now_us)

    @property
    def sticks_seen(self) -> bool:
        return self._sticks.seen

    def orbit(self, now_us: int, command: OrbitCommand = OrbitCommand()) -> tuple[bool, str]:
        """MAV_CMD_DO_ORBIT, its centre already in local NED (fc/vehicle/orbit.py)."""
        return self._fire(Trigger.ORBIT, Request(now_us, orbit=command))

    @property
    def active_orbit(self) -> Orbit | None:
        """The orbit being flown (Orbit mode), or None."""
        return self._orbit if self._mode is FlightMode.ORBIT else None

    def return_to_launch(self, now_us: int, estimate: Estimate) -> tuple[bool, str]:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH (as SET_MODE to Return)."""
        return self._fire(Trigger.RETURN, Request(now_us, estimate, mode=FlightMode.RTL))

    # ---------------------------------------------------------------- missions, geofence, link
    def set_mission(self, plan: list[LocalItem], current: int = 0) -> None:
        """A new mission (in local NED; fc/vehicle/navigator.plan_from_items), flown from `current`.
        Flying in Mission, the vehicle goes on with the new one from there (PX4 does the same)."""
        self._mission.load(plan, current)
        self._steady = False
        if self._mode is FlightMode.MISSION and self._state is _FLYING:
            self._configure_mode()

    def set_mission_current(self, seq: int) -> tuple[bool, str]:
        """MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT: fly item `seq` next."""
        if not self._mission.set_current(seq):
            return False, f"Mission item {seq} not in the list of {self._mission.total}"
        self.mission_events.append((NavEvent.CURRENT, seq))
        if self._mode is FlightMode.MISSION and self._state is _FLYING:
            self._configure_mode()
        return True, ""

    @property
    def mission(self) -> Mission:
        """The mission's progress (current item, last reached, finished)."""
        return self._mission

    def set_geofence(self, areas) -> None:
        """The fence's areas in local NED (fc/vehicle/geofence.areas_from_items)."""
        self._geofence.set_fence(areas)
        self._steady = False

    def position_source(self, lost: bool) -> None:
        """The vehicle's sensor checks: the position source is lost (or back). A loss leaves the
        compiled steady step, so the next step's failsafe checks see it."""
        if lost != self._position_loss.lost:
            self._position_loss.set_lost(lost)
            self._steady = False

    def gcs_heartbeat(self, now_us: int) -> None:
        """A ground station's HEARTBEAT arrived (data-link loss is counted from the first)."""
        self._datalink.heartbeat(now_us)

    def offboard_setpoint(
        self, setpoint: OffboardSetpoint, now_us: int, apply_time_us: int | None = None
    ) -> tuple[bool, str]:
        """Queue a parsed setpoint; ``apply_time_us`` (scripted sessions) defaults to now."""
        result = self._timeline.push(setpoint, now_us if apply_time_us is None else apply_time_us, now_us)
        self._timeline.current(now_us)  # drop superseded ones even while not in Offboard
        return result

    def offboard_rows(self, apply_times_us: np.ndarray, rows: np.ndarray, now_us: int) -> bool:
        """Queue setpoints in the timeline's row layout in bulk, as `offboard_setpoint` one by one
        would, if they can be appended as they are (`SetpointTimeline.push_rows`); False (nothing
        queued) otherwise."""
        if not self._timeline.push_rows(apply_times_us, rows, now_us):
            return False
        self._timeline.current(now_us)
        return True

    # ================================================================== the table's interpreter
    def _fire(self, trigger: Trigger, request: Request) -> tuple[bool, str]:
        """Handle a trigger as the transition table says (the only place the state changes)."""
        outcome = self._select(self._state, trigger, request)
        if isinstance(outcome, Reply):
            return outcome.accepted, outcome.text
        if not isinstance(outcome, Go):  # SameAs
            return self._fire(outcome.trigger, request)
        ok, reason = self._check(outcome.needs, request)
        if not ok:
            return ok, reason
        self._steady = False
        if outcome.to is not None:
            self._state = outcome.to
            self._detections = DETECTIONS[outcome.to]
        for action in outcome.do:
            self._ACTIONS[action](self, request)
        return True, ""

    def _select(self, state: State, trigger: Trigger, request: Request) -> Go | Reply:
        for row in ROWS[state][trigger]:
            if row.when is None or self._CONDITIONS[row.when](self, request):
                return row.outcome
        raise AssertionError("the table ends every alternative list unconditionally")

    def _check(self, guards: tuple[Guard, ...], request: Request) -> tuple[bool, str]:
        for guard in guards:  # in order: some work out what later ones and the actions read
            if not self._GUARDS[guard](self, request):
                return False, guard.value.format(r=request, c=self)
        return True, ""

    # ---------------------------------------------------------------- conditions (When)
    def _starts_airborne(self, r: Request) -> bool:
        return self._land.starts_airborne(r.estimate)

    def _same_mode(self, r: Request) -> bool:
        return r.mode is self._mode

    def _to_takeoff(self, r: Request) -> bool:
        return r.mode is FlightMode.TAKEOFF

    def _to_orbit(self, r: Request) -> bool:
        return r.mode is FlightMode.ORBIT
    def _plan_flown(self, r: Request) -> bool:
        return not self._mission.flyable

    # ---------------------------------------------------------------- guards
    def _estimate_fresh(self, r: Request) -> bool:
        return r.estimate.valid(r.now_us, self._estimate_max_age_us)

    def _in_air_ok(self, r: Request) -> bool:
        return self._cfg.airborne_start

    def _level(self, r: Request) -> bool:
        tilt = _tilt_rad(r.estimate.quaternion)
        if tilt > self._cfg.arm_max_tilt_rad:
            r.tilt_deg = math.degrees(tilt)
            return False
        return True

    def _armable_mode(self, r: Request) -> bool:
        return self._spec.arms_on_ground

    def _stream_for_arming(self, r: Request) -> bool:
        return not self._spec.needs_stream or self._offboard.fresh(r.now_us)

    def _stream_for_mode(self, r: Request) -> bool:
        return not MODES[r.mode].needs_stream or self._offboard.fresh(r.now_us)

    def _mode_ready(self, r: Request) -> bool:
        spec = MODES[r.mode]
        if spec.needs_mission and not self._mission.flyable:
            r.why = "no mission" if not self._mission.total else "mission complete (set an item current)"
            return False
        if spec.needs_home and self._home_ned is None:
            r.why = "no home position"
            return False
        return True

    def _home_alt_known(self, r: Request) -> bool:
        return not (math.isfinite(r.altitude_amsl_m) and not math.isfinite(r.home_alt_amsl_m))

    def _takeoff_alt_positive(self, r: Request) -> bool:
        if math.isfinite(r.altitude_amsl_m):
            r.takeoff_alt_m = r.altitude_amsl_m - r.home_alt_amsl_m
        else:
            r.takeoff_alt_m = self._cfg.takeoff_alt_m
        return r.takeoff_alt_m > 0.0

    # ---------------------------------------------------------------- actions
    def _do_initialise(self, r: Request) -> None:
        self._last_position[:] = r.estimate.position_ned_m
        self._reset_reference(r.now_us, r.estimate, keep_velocity=not self._state.on_ground)

    def _do_arm(self, r: Request) -> None:
        now_us, estimate = r.now_us, r.estimate
        self._last_position[:] = estimate.position_ned_m
        in_air = not self._state.on_ground
        self._failsafe = None
        self._auto_disarm.arm(now_us, in_air)
        self._land.stand(float(estimate.position_ned_m[2]))
        self._home_ned = np.array(estimate.position_ned_m, dtype=float)
        self.home_version += 1
        if self._mode is FlightMode.MISSION:
            self._mission.restart_if_finished()
        self._emit(now_us, EventKind.ARMED, "Armed" + (" in air" if in_air else ""), Severity.INFO)
        if in_air:
            self._start_control(now_us, estimate, keep_velocity=True)
        else:
            self._reset_reference(now_us, estimate, keep_velocity=False)

    def _stopped(self, r: Request, kind: EventKind, text: str, severity: Severity) -> None:
        self._failsafe = None
        self._land.restart()
        self._emit(r.now_us, kind, text, severity)

    def _do_disarm(self, r: Request) -> None:
        self._stopped(r, EventKind.DISARMED, "Disarmed", Severity.INFO)

    def _do_disarm_in_air(self, r: Request) -> None:
        self._stopped(r, EventKind.DISARMED, "Disarmed in air (forced)", Severity.WARNING)

    def _do_auto_disarm(self, r: Request) -> None:
        self._stopped(r, EventKind.AUTO_DISARMED, r.reason, Severity.INFO)

    def _do_set_mode(self, r: Request) -> None:
        self._failsafe = None  # the operator took over
        self._enter_mode(r.mode, r.now_us)

    def _do_takeoff(self, r: Request) -> None:
        rel = self._takeoff_rel_alt_m = r.takeoff_alt_m
        if not self._state.on_ground:
            base = self._home_ned if self._home_ned is not None else self._last_position
            self._takeoff_target = np.array([self._ref.position_ned_m[0], self._ref.position_ned_m[1], base[2] - rel])
        self._failsafe = None
        self._enter_mode(FlightMode.TAKEOFF, r.now_us)

    def _do_reposition(self, r: Request) -> None:
        target = np.where(np.isfinite(r.position_ned_m), r.position_ned_m, self._ref.position_ned_m).astype(float)
        if self._mode is not _HOLD:
            self._enter_mode(_HOLD, r.now_us, hold_target=target, hold_yaw=r.yaw_rad)
        else:
            self._hold_target, self._hold_yaw = target, r.yaw_rad
            self._configure_mode()

    def _do_orbit(self, r: Request) -> None:
        ref = self._ref
        previous = self._orbit if self._mode is FlightMode.ORBIT else None
        orbit = orbits.resolve(r.orbit or OrbitCommand(), previous, ref.position_ned_m, ref.yaw_rad,
                               self._cfg.orbit_radius_max_m, self._cfg.orbit_yaw_default)
        self._failsafe = None
        circling = self._trans_gen is _ORBIT and orbits.on_circle(orbit, ref.position_ned_m)
        self._orbit = orbit
        self._emit(r.now_us, EventKind.ORBIT, f"Orbit r {orbit.radius_m:.1f} m, {orbit.speed_m_s:.1f} m/s",
                   Severity.INFO)
        if previous is not None and circling:
            self._circle.retarget(orbit)  # same circle: keep going round
            if orbits.circle_heading(orbit, 0.0) is None:
                self._configure_orbit_yaw()
            return
        if self._mode is FlightMode.ORBIT:
            self._configure_mode()  # a new circle: approach it again
        else:
            self._enter_mode(FlightMode.ORBIT, r.now_us)

    def _do_failsafe(self, r: Request) -> None:
        check = r.failsafe
        self._emit(r.now_us, check.event, check.text(), Severity.WARNING)
        if check.mode is None:  # a warning only (GF_ACTION 1)
            return
        if check.mode is FlightMode.RTL and self._home_ned is None:
            self._failsafe = check
            self._enter_mode(FlightMode.LAND, r.now_us)  # no home to return to: land (PX4 falls back so too)
            return
        self._failsafe = check
        self._enter_mode(check.mode, r.now_us)

    def _do_start_climb(self, r: Request) -> None:
        estimate = r.estimate
        home = self._home_ned if self._home_ned is not None else np.array(estimate.position_ned_m, dtype=float)
        p = estimate.position_ned_m
        self._takeoff_target = np.array([p[0], p[1], home[2] - self._takeoff_rel_alt_m])
        self._auto_disarm.taken_off = True
        self._start_control(r.now_us, estimate, keep_velocity=False)
        self._emit(r.now_us, EventKind.TAKEOFF_STARTED, f"Takeoff to {self._takeoff_rel_alt_m:.1f} m", Severity.INFO)

    def _do_start_control(self, r: Request) -> None:
        self._start_control(r.now_us, r.estimate, keep_velocity=False)

    def _do_lifted_off(self, r: Request) -> None:
        self._auto_disarm.taken_off = True
        self._emit(r.now_us, EventKind.LIFTOFF, "Takeoff detected", Severity.INFO)

    def _do_takeoff_complete(self, r: Request) -> None:
        self._emit(r.now_us, EventKind.TAKEOFF_COMPLETE, "Takeoff complete", Severity.INFO)
        self._enter_mode(_HOLD, r.now_us, hold_target=self._takeoff_target.copy())

    def _do_touchdown(self, r: Request) -> None:
        self._auto_disarm.landed_us = r.now_us
        self._emit(r.now_us, EventKind.LANDED, "Landing detected", Severity.INFO)
        self._reset_reference(r.now_us, r.estimate, keep_velocity=False)
        if self._mode is FlightMode.MISSION:
            self._mission.touchdown(self._nav_events)
            self._handle_nav_events(r.now_us, r.estimate)

    def _do_start_mission(self, r: Request) -> None:
        estimate = r.estimate
        self._auto_disarm.taken_off = True
        home = self._home_ned if self._home_ned is not None else np.array(estimate.position_ned_m, dtype=float)
        self._emit(r.now_us, EventKind.MISSION_STARTED, f"Mission started at item {self._mission.current}",
                   Severity.INFO)
        self._mission.begin(r.now_us, estimate.position_ned_m, float(estimate.euler_rad[2]), home, True,
                            self._nav_events)
        self._start_control(r.now_us, estimate, keep_velocity=False)
        self._handle_nav_events(r.now_us, estimate)

    def _do_mission_done(self, r: Request) -> None:
        self._emit(r.now_us, EventKind.MISSION_COMPLETE, "Mission complete" + (
            ": returning" if r.reason == "return" else ""), Severity.INFO)
        if r.reason == "return":
            self._enter_mode(FlightMode.RTL, r.now_us)
        else:
            leg = self._mission.leg
            self._enter_mode(_HOLD, r.now_us, hold_target=None if leg is None else leg.target.copy())

    _CONDITIONS: dict[When, Callable[[Commander, Request], bool]] = {
        When.IN_AIR: _starts_airborne, When.SAME_MODE: _same_mode, When.TO_TAKEOFF: _to_takeoff,
        When.TO_ORBIT: _to_orbit,
        When.PLAN_FLOWN: _plan_flown,
    }
    _GUARDS: dict[Guard, Callable[[Commander, Request], bool]] = {
        Guard.ESTIMATE: _estimate_fresh, Guard.IN_AIR_OK: _in_air_ok, Guard.LEVEL: _level,
        Guard.ARMABLE_MODE: _armable_mode, Guard.STREAM: _stream_for_arming, Guard.MODE_STREAM: _stream_for_mode,
        Guard.MODE_ESTIMATE: _estimate_fresh, Guard.HOME_ALT: _home_alt_known, Guard.TAKEOFF_ALT: _takeoff_alt_positive,
        Guard.MODE_READY: _mode_ready,
    }
    _ACTIONS: dict[Action, Callable[[Commander, Request], None]] = {
        Action.INITIALISE: _do_initialise, Action.ARM: _do_arm, Action.DISARM: _do_disarm,
        Action.DISARM_IN_AIR: _do_disarm_in_air, Action.AUTO_DISARM: _do_auto_disarm, Action.SET_MODE: _do_set_mode,
        Action.TAKEOFF: _do_takeoff, Action.REPOSITION: _do_reposition, Action.FAILSAFE: _do_failsafe,
        Action.START_CLIMB: _do_start_climb, Action.START_CONTROL: _do_start_control,
        Action.LIFTED_OFF: _do_lifted_off, Action.TAKEOFF_COMPLETE: _do_takeoff_complete,
        Action.TOUCHDOWN: _do_touchdown, Action.ORBIT: _do_orbit, Action.START_MISSION: _do_start_mission, Action.MISSION_DONE: _do_mission_done,
    }
    assert set(_CONDITIONS) == set(When) and set(_GUARDS) == set(Guard) and set(_ACTIONS) == set(Action)

    # ================================================================== the step
    def step(self, now_us: int, estimate: Estimate) -> Reference:
        if self._steady and self._steady_step(now_us, estimate) == of.STEADY:
            self.steady = True
            return self._ref
        self.steady = False
        self._general_step(now_us, estimate)
        self._steady = self._is_steady()
        return self._ref

    def _steady_step(self, now_us: int, estimate: Estimate) -> int:
        """The compiled step of a steady offboard follow (fc.vehicle.offboard_follow): the same
        result as `_general_step` in that state, or a code saying why `_general_step` must run."""
        f, y, tl = self._follow, self._yaw_follow, self._timeline
        return of.offboard_follow_step(
            now_us, estimate.values, of.EST_SLOTS, self._last_position, self._ints, self._floats,
            tl.times, tl.seqs, tl.rows, tl.state, tl.applied_row,
            f._state, f._corr._axes, f._gains, f._work, f._clock, self._ref_rows,
            y._state, y._corr._axes, y._gains, y._work, y._clock, self._ref_yaw_rows)

    def _is_steady(self) -> bool:
        """The state `_steady_step` continues: FLYING in Offboard, both followers running
        (full-state setpoints with heading and rate), no land detection under way."""
        hover = self._cfg.hover_rotor_speed_rad_s
        return (self._state is _FLYING and self._mode is _OFFBOARD
                and not self._geofence.active and not self._datalink.active  # (the compiled step checks neither)
                and not self._position_loss.lost
                and self._trans_gen is _FOLLOW and self._yaw_gen is _FOLLOW and not self._offboard_entry
                and self._land.candidate_since_us is None and math.isfinite(hover) and hover > 0.0
                and self._follow.has_setpoint and self._yaw_follow.has_setpoint
                and not self._follow.pending and not self._yaw_follow.pending)

    def _general_step(self, now_us: int, estimate: Estimate) -> None:
        """What each state does at a step, and the detections it looks for (each one fires only
        in the states where the table has a row for it: `DETECTIONS`)."""
        if self._state is _INIT:
            self._fire(Trigger.INITIALISED, Request(now_us, estimate))
        self._last_position[:] = estimate.position_ned_m
        self._estimate = estimate
        detections = self._detections
        for check in self._watching:
            if check.trigger in detections and check is not self._failsafe and check.tripped(now_us):
                self._fire(check.trigger, Request(now_us, estimate, failsafe=check))
                break  # (the mode changed: the next step asks the new mode's checks)
        state = self._state
        if state is _FLYING:
            self._fly(now_us, estimate)
        elif state.armed:  # IDLE, LIFTOFF
            self._on_ground_armed(now_us, estimate)
        else:
            if state is _DISARMED_IN_AIR and self._land.landed(now_us, estimate, False, self._ref):
                self._fire(Trigger.LANDING_DETECTED, Request(now_us, estimate))
            self._reset_reference(now_us, estimate, keep_velocity=False)

    def _fly(self, now_us: int, estimate: Estimate) -> None:
        self._run_generators(now_us)
        guidance = self._spec.guidance
        if guidance is _G_MISSION or guidance is _G_RETURN:
            self._navigate(now_us, estimate)
            guidance = self._spec.guidance
        if guidance is _G_CLIMB:  # Takeoff: the climb ends at the altitude (no land detection)
            if abs(estimate.position_ned_m[2] - self._takeoff_target[2]) <= self._cfg.takeoff_alt_acceptance_m:
                self._fire(Trigger.TAKEOFF_ALT_REACHED, Request(now_us, estimate))
            return
        if guidance is _G_MISSION and self._mission.leg is not None and self._mission.leg.climb:
            return  # a mission's takeoff climb: no land detection either
        if guidance is _G_ORBIT and self._trans_gen is _SMOOTH and self._orbit_approached():
            self._start_circling()  # (from the next step on)
        if self._land.landed(now_us, estimate, True, self._ref):
            self._fire(Trigger.LANDING_DETECTED, Request(now_us, estimate))
            self._auto_disarm_check(now_us)

    def _navigate(self, now_us: int, estimate: Estimate) -> None:
        """The mission's or the return's next leg, once the current one is done."""
        position = estimate.position_ned_m
        if self._spec.guidance is _G_MISSION:
            home = self._home_ned if self._home_ned is not None else self._last_position
            changed = self._mission.update(now_us, position, float(estimate.euler_rad[2]), home, self._nav_events)
        else:
            changed = self._rtl.leg is not None and self._rtl.update(now_us, position)
        if changed:
            self._configure_mode()
        if self._nav_events:
            self._handle_nav_events(now_us, estimate)

    def _handle_nav_events(self, now_us: int, estimate: Estimate) -> None:
        events, self._nav_events = self._nav_events, []
        for kind, seq in events:
            if kind is NavEvent.CURRENT or kind is NavEvent.REACHED:
                self.mission_events.append((kind, seq))
            elif (kind is NavEvent.HOLD or kind is NavEvent.RETURN) and Trigger.MISSION_DONE in self._detections:
                self._fire(Trigger.MISSION_DONE, Request(now_us, estimate,
                                                         reason="return" if kind is NavEvent.RETURN else "hold"))

    def _on_ground_armed(self, now_us: int, estimate: Estimate) -> None:
        """IDLE and LIFTOFF: the mode says whether to idle, climb or control from the ground."""
        wish = self._spec.on_ground
        if wish in self._detections:
            self._fire(wish, Request(now_us, estimate))
        state = self._state
        if state is _FLYING:  # the climb started: its first step
            self._fly(now_us, estimate)
        elif state is _LIFTOFF:
            self._run_generators(now_us)
            if self._land.lifted_off(estimate):
                self._fire(Trigger.LIFTOFF_DETECTED, Request(now_us, estimate))
            else:
                self._auto_disarm_check(now_us)
        else:
            self._reset_reference(now_us, estimate, keep_velocity=False)
            self._auto_disarm_check(now_us)

    def _auto_disarm_check(self, now_us: int) -> None:
        reason = self._auto_disarm.due(now_us, self._cfg)
        if reason is not None:
            self._fire(Trigger.AUTO_DISARM, Request(now_us, reason=reason))

    # ================================================================== internals
    def _emit(self, now_us: int, kind: EventKind, text: str, severity: Severity) -> None:
        self._events.append(CommanderEvent(now_us, kind, text[:50], severity))

    def _reset_reference(self, now_us: int, estimate: Estimate, keep_velocity: bool) -> None:
        """Reference = the vehicle's state (control not running, or starting from scratch)."""
        ref = self._ref
        ref.position_ned_m[:] = estimate.position_ned_m
        ref.velocity_ned_m_s[:] = estimate.velocity_ned_m_s if keep_velocity else 0.0
        ref.accel_ned_m_s2[:] = 0.0
        ref.set_yaw(float(estimate.euler_rad[2]), 0.0, 0.0)
        ref.set_attitude(ATTITUDE_MODE_POSITION)
        self._ref_time_us = now_us
        self._trans_gen = None
        self._yaw_gen = None

    def _start_control(self, now_us: int, estimate: Estimate, keep_velocity: bool) -> None:
        self._reset_reference(now_us, estimate, keep_velocity)
        self._land.restart()
        self._configure_mode()

    def _enter_mode(
        self, mode: FlightMode, now_us: int, hold_target: np.ndarray | None = None, hold_yaw: float = math.nan
    ) -> None:
        self._steady = False
        changed = mode is not self._mode
        self._mode = mode
        self._spec = MODES[mode]
        self._watching = self._watch[mode]
        self._hold_target = hold_target
        self._hold_yaw = hold_yaw
        if changed:  # Mission resumes its current item from here; Return starts over
            self._mission.leg = None
            self._rtl.leg = None
        if self._spec.guidance is _G_OFFBOARD:
            self._offboard_seq = None
            self._offboard_entry = True
        if changed:
            self._emit(now_us, EventKind.MODE_CHANGED, f"Mode: {mode.display_name}", Severity.INFO)
        if self._state.controlled:
            self._configure_mode()

    # ---------------------------------------------------------------- generators
    def _use_smooth(self) -> SmoothTarget:
        """Make the smoother the translational generator, starting from the last reference."""
        if self._trans_gen is not _SMOOTH:
            r = self._ref
            self._smooth.reset(r.position_ned_m, r.velocity_ned_m_s, r.accel_ned_m_s2)
            self._trans_gen = _SMOOTH
        return self._smooth

    def _use_yaw_smooth(self) -> SmoothTarget:
        if self._yaw_gen is not _SMOOTH:
            r = self._ref
            self._yaw_smooth.reset([r.yaw_rad], [r.yaw_rate_rad_s], [r.yaw_accel_rad_s2])
            self._yaw_gen = _SMOOTH
        return self._yaw_smooth

    def _set_limits(self, xy_speed: float, up_speed: float, down_speed: float) -> None:
        cfg = self._cfg
        self._smooth.set_limits(
            [xy_speed, xy_speed, down_speed],
            [cfg.max_accel_m_s2, cfg.max_accel_m_s2, cfg.max_accel_z_m_s2],
            cfg.max_jerk_m_s3,
            speed_min_m_s=[-xy_speed, -xy_speed, -up_speed],
        )
        self._yaw_smooth.set_limits(cfg.yaw_rate_max_rad_s, cfg.yaw_accel_max_rad_s2, cfg.yaw_jerk_max_rad_s3)

    def _configure_mode(self) -> None:
        """Targets and limits of the active mode's generators (state carried over)."""
        cfg, guidance = self._cfg, self._spec.guidance
        if guidance is _G_OFFBOARD:
            self._offboard_seq = None  # (re)configured from the next applied setpoint
            return
        if guidance is _G_ORBIT:
            self._configure_orbit_approach()
            return
        if guidance is _G_STICKS:
            self._configure_sticks()
            return
        if guidance is _G_ALTITUDE:
            self._configure_altitude()
            return
        smooth, yaw = self._use_smooth(), self._use_yaw_smooth()
        if guidance is _G_MISSION or guidance is _G_RETURN:
            self._configure_leg(smooth, yaw)
            return
        if guidance is _G_CLIMB:
            self._set_limits(cfg.cruise_speed_m_s, cfg.takeoff_speed_m_s, cfg.max_speed_down_m_s)
            smooth.set_position_target(self._takeoff_target)
        elif guidance is _G_DESCEND:
            self._set_limits(cfg.cruise_speed_m_s, cfg.max_speed_up_m_s, cfg.land_speed_m_s)
            smooth.set_velocity_target([0.0, 0.0, cfg.land_speed_m_s])
        else:  # HOLD: brake and hold, or fly to a hold target
            self._set_limits(cfg.cruise_speed_m_s, cfg.max_speed_up_m_s, cfg.max_speed_down_m_s)
            if self._hold_target is not None:
                smooth.set_position_target(self._hold_target)
            else:
                smooth.set_velocity_target([0.0, 0.0, 0.0])
        if math.isfinite(self._hold_yaw):  # (set only by a reposition, which enters Hold)
            yaw.set_position_target([self._hold_yaw])
        else:
            yaw.set_velocity_target([0.0])

    def _configure_sticks(self) -> None:
        """Position mode: limits MPC_VEL_MANUAL, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR, MPC_JERK_MAX
        and MPC_MAN_Y_MAX, then the sticks' targets."""
        cfg = self._cfg
        self._set_stick_limits(self._use_smooth(), min(cfg.sticks.speed_xy_m_s, cfg.max_speed_xy_m_s))
        self._follow_sticks(self._ref_time_us)

    def _configure_altitude(self) -> None:
        """Altitude mode: the smoother (MPC_Z_VEL_MAX_UP/DN, MPC_ACC_UP/DOWN_MAX) for the climb
        rate, the heading smoother for the yaw rate, the sticks' tilt for φ, θ."""
        r = self._ref
        if self._trans_gen is not _ALTITUDE:
            self._smooth.reset(r.position_ned_m, r.velocity_ned_m_s, r.accel_ned_m_s2)
            self._trans_gen = _ALTITUDE
        self._set_stick_limits(self._smooth, self._cfg.max_speed_xy_m_s)
        self._follow_altitude_sticks(self._ref_time_us)

    def _set_stick_limits(self, smooth, speed_xy_m_s: float) -> None:
        """The limits of the modes the sticks fly: `speed_xy_m_s` across, MPC_Z_VEL_MAX_UP/DN,
        MPC_ACC_HOR and MPC_ACC_UP/DOWN_MAX, MPC_JERK_MAX on `smooth`; MPC_MAN_Y_MAX (at least
        the heading's own rate limit) on the heading smoother."""
        cfg, shaping = self._cfg, self._cfg.sticks
        smooth.set_limits([speed_xy_m_s] * 2 + [shaping.speed_down_m_s],
                          [cfg.max_accel_m_s2, cfg.max_accel_m_s2, cfg.max_accel_z_m_s2], cfg.max_jerk_manual_m_s3,
                          speed_min_m_s=[-speed_xy_m_s] * 2 + [-shaping.speed_up_m_s])
        self._use_yaw_smooth().set_limits(max(shaping.yaw_rate_rad_s, cfg.yaw_rate_max_rad_s),
                                          cfg.yaw_accel_max_rad_s2, cfg.yaw_jerk_max_rad_s3)

    def _follow_altitude_sticks(self, now_us: int) -> None:
        roll, pitch, v_d, yaw_rate = self._sticks.current(now_us, self._stick_timeout_us).tilt_targets(self._cfg.sticks)
        self._smooth.set_velocity_target([0.0, 0.0, v_d])
        self._yaw_smooth.set_velocity_target([yaw_rate])
        self._rate_attitude[0], self._rate_attitude[1] = roll, pitch

    def _follow_sticks(self, now_us: int) -> None:
        """The sticks in force (centred when none are fresh) as velocity targets, PX4's scaling
        (fc/vehicle/sticks.py)."""
        smooth, yaw = self._smooth, self._yaw_smooth
        sticks = self._sticks.current(now_us, self._stick_timeout_us)
        velocity, yaw_rate = sticks.velocity_targets(self._cfg.sticks, self._ref.yaw_rad)
        smooth.set_velocity_target(velocity)
        yaw.set_velocity_target([yaw_rate])

    def _configure_orbit_approach(self) -> None:
        """Orbit, step 1 (fc/vehicle/orbit.py): the smoother to the circle's nearest point, the
        heading to what the yaw behaviour wants there."""
        cfg, orbit, r = self._cfg, self._orbit, self._ref
        smooth, yaw = self._use_smooth(), self._use_yaw_smooth()
        self._set_limits(cfg.cruise_speed_m_s, cfg.max_speed_up_m_s, cfg.max_speed_down_m_s)
        target = orbits.approach_point(orbit, r.position_ned_m, r.yaw_rad)
        smooth.set_position_target(target)
        cn, ce, _ = orbit.centre_ned_m
        heading = orbits.circle_heading(orbit, math.atan2(target[1] - ce, target[0] - cn))
        self._orbit_target = target
        self._orbit_heading = heading
        if heading is not None:
            yaw.set_position_target([heading])
        else:
            self._configure_orbit_yaw()

    def _configure_orbit_yaw(self) -> None:
        """The yaw behaviours that hold a heading: the one the command found, or the current."""
        yaw = self._use_yaw_smooth()
        if self._orbit.yaw is OrbitYaw.INITIAL_HEADING:
            yaw.set_position_target([self._orbit.initial_heading_rad])
        else:
            yaw.set_velocity_target([0.0])

    def _orbit_approached(self) -> bool:
        """The approach is over: the reference rests at the circle's point, heading as wanted."""
        if not self._smooth.settled(orbits.APPROACH_POSITION_TOL_M, orbits.APPROACH_SPEED_TOL_M_S):
            return False
        return self._orbit_heading is None or self._yaw_smooth.settled(orbits.APPROACH_YAW_TOL_RAD,
                                                                       orbits.APPROACH_YAW_TOL_RAD)

    def _start_circling(self) -> None:
        """Orbit, step 2: the circle generator takes over from the approach's state."""
        cfg, r = self._cfg, self._ref
        self._circle.start(self._orbit, r.position_ned_m, r.velocity_ned_m_s, r.accel_ned_m_s2)
        accel, jerk = cfg.max_accel_m_s2, cfg.max_jerk_m_s3
        if self._orbit_heading is not None:  # the heading turns with the arc: keep ψ̈, ψ⃛ in their limits
            radius = self._orbit.radius_m
            accel, jerk = min(accel, cfg.yaw_accel_max_rad_s2 * radius), min(jerk, cfg.yaw_jerk_max_rad_s3 * radius)
        self._circle.set_limits(cfg.max_speed_xy_m_s, accel, jerk)
        self._trans_gen = _ORBIT
        if self._orbit_heading is not None:
            self._yaw_gen = _ORBIT

    def _configure_leg(self, smooth: SmoothTarget, yaw: SmoothTarget) -> None:
        """The navigator's leg as targets of the smoothers (started from the vehicle's position
        if the mode just began: a mission resumes at its current item, a return starts over)."""
        cfg = self._cfg
        here = self._last_position
        home = self._home_ned if self._home_ned is not None else here.copy()
        if self._spec.guidance is _G_MISSION:
            if self._mission.leg is None and self._mission.flyable:
                self._mission.begin(self._ref_time_us, here, float(self._ref.yaw_rad), home, False, self._nav_events)
            leg = self._mission.leg
        else:
            if self._rtl.leg is None:
                self._rtl.begin(self._ref_time_us, here, home)
            leg = self._rtl.leg
        if leg is None:  # nothing to fly: brake and hold
            self._set_limits(cfg.cruise_speed_m_s, cfg.max_speed_up_m_s, cfg.max_speed_down_m_s)
            smooth.set_velocity_target([0.0, 0.0, 0.0])
            yaw.set_velocity_target([0.0])
            return
        self._set_limits(leg.speed_xy, leg.speed_up, leg.speed_down)
        if leg.descend:  # over the point, down at the landing speed
            smooth.set_axis_targets([leg.target[0], leg.target[1], math.nan], [0.0, 0.0, leg.speed_down])
        else:
            smooth.set_position_target(leg.target)
        if math.isfinite(leg.yaw):
            yaw.set_position_target([leg.yaw])
        else:
            yaw.set_velocity_target([0.0])

    def _apply_offboard(self, now_us: int) -> None:
        timed = self._timeline.current(now_us)
        if timed is None or timed.sequence == self._offboard_seq:
            return
        self._offboard_seq = timed.sequence
        cfg, sp = self._cfg, timed.setpoint
        blend = cfg.offboard_entry_blend or not self._offboard_entry
        self._offboard_entry = False
        r = self._ref
        if sp.kind is _ATTITUDE_SP or sp.kind is _BODY_RATE_SP:
            self._apply_attitude_setpoint(sp)
            return
        if sp.kind is _FULL_STATE:
            if self._trans_gen is not _FOLLOW:
                self._follow.reset(r.position_ned_m, r.velocity_ned_m_s, r.accel_ned_m_s2, self._ref_time_us)
                self._trans_gen = _FOLLOW
            self._follow.set_setpoint_block(sp.block, timed.apply_time_us, now_us, blend)
        else:
            smooth = self._use_smooth()
            self._set_limits(cfg.max_speed_xy_m_s, cfg.max_speed_up_m_s, cfg.max_speed_down_m_s)
            if sp.kind is _POSITION:
                smooth.set_position_target(sp.position_ned_m)
            else:
                smooth.set_velocity_target(sp.velocity_ned_m_s)
        if sp.uses_yaw and sp.uses_yaw_rate:
            if self._yaw_gen is not _FOLLOW:
                self._yaw_follow.reset([r.yaw_rad], [r.yaw_rate_rad_s], [r.yaw_accel_rad_s2], self._ref_time_us)
                self._yaw_gen = _FOLLOW
            # SET_POSITION_TARGET_LOCAL_NED has no yaw acceleration: differentiate the streamed
            # yaw rate (backward difference over a short gap), so a densely streamed heading is
            # followed as sent instead of being blended (which lags).
            yaw_accel = 0.0
            last = self._last_yaw_setpoint
            if last is not None and 0 < timed.apply_time_us - last[0] <= 100_000:
                yaw_accel = (sp.yaw_rate_rad_s - last[1]) / ((timed.apply_time_us - last[0]) * 1e-6)
            self._last_yaw_setpoint = (timed.apply_time_us, sp.yaw_rate_rad_s)
            self._yaw_follow.set_setpoint(sp.yaw_rad, sp.yaw_rate_rad_s, yaw_accel, timed.apply_time_us, now_us, blend)
        else:
            yaw = self._use_yaw_smooth()
            if sp.uses_yaw:
                yaw.set_position_target([sp.yaw_rad])
            else:  # yaw rate, or neither: PX4 then holds the current heading
                yaw.set_velocity_target([sp.yaw_rate_rad_s if sp.uses_yaw_rate else 0.0])

    def _apply_attitude_setpoint(self, sp: OffboardSetpoint) -> None:
        """SET_ATTITUDE_TARGET (fc/vehicle/setpoints.py): the inner loop takes it (Reference mode 1,
        set each step by `_attitude_step`); the heading goes through the yaw smoother (an attitude's
        ψ as its target, a body rate's Euler ψ̇ as its speed), as every other heading reference."""
        previous = self._attitude_sp if self._trans_gen is _ATTITUDE else None
        self._trans_gen = _ATTITUDE
        if sp.kind is _BODY_RATE_SP and (previous is None or previous.kind is not _BODY_RATE_SP):
            # Body rates integrate from the attitude commanded until now, or at entry from the
            # attitude the vehicle has (the command filter starts there too).
            if previous is not None:
                self._rate_attitude[0], self._rate_attitude[1] = self._ref.attitude_setpoint[:2]
            elif self._estimate is not None:
                euler = self._estimate.euler_rad
                self._rate_attitude[0], self._rate_attitude[1] = float(euler[0]), float(euler[1])
        self._attitude_sp = sp
        yaw = self._use_yaw_smooth()
        if sp.kind is _ATTITUDE_SP:
            yaw.set_position_target([sp.yaw_rad])

    def _attitude_step(self, dt_s: float) -> None:
        """The reference under an attitude setpoint: P_r, V_r the vehicle's own (so a mode change
        takes over from where it is), A_r = 0, and (φ, θ, T/m) for the inner loop. Body rates
        become Euler rates, η̇ = E(η) Ω (Eq. (32a)), integrated from the attitude at entry, each angle kept
        within the tilt limit (the inner loop tracks Euler angles: no flips)."""
        sp, est, r = self._attitude_sp, self._estimate, self._ref
        if est is not None:
            r.position_ned_m[:] = est.position_ned_m
            r.velocity_ned_m_s[:] = est.velocity_ned_m_s
        r.accel_ned_m_s2[:] = 0.0
        if sp.kind is _ATTITUDE_SP:
            roll, pitch = float(sp.attitude_euler_rad[0]), float(sp.attitude_euler_rad[1])
        else:
            roll, pitch = self._rate_attitude
            roll_rate, pitch_rate, yaw_rate = euler_rate_matrix(roll, pitch) @ sp.body_rate_rad_s  # Eq. (32a)
            self._yaw_smooth.set_velocity_target([float(yaw_rate)])
            limit = self._cfg.max_tilt_rad
            roll = max(-limit, min(limit, roll + float(roll_rate) * dt_s))
            pitch = max(-limit, min(limit, pitch + float(pitch_rate) * dt_s))
            self._rate_attitude[0], self._rate_attitude[1] = roll, pitch
        r.set_attitude(ATTITUDE_MODE_ATTITUDE, roll, pitch, sp.thrust * self._cfg.thrust_max_per_mass_m_s2)

    def _altitude_step(self, dt_s: float) -> None:
        """Altitude mode's reference: the smoother's vertical channel, the vehicle's own horizontal
        position and velocity, and the sticks' tilt (Reference mode 2)."""
        smooth, est, r = self._smooth, self._estimate, self._ref
        smooth.step(dt_s)
        r.position_ned_m[:] = smooth.position
        r.velocity_ned_m_s[:] = smooth.velocity
        r.accel_ned_m_s2[:] = smooth.acceleration
        if est is not None:
            r.position_ned_m[:2] = est.position_ned_m[:2]
            r.velocity_ned_m_s[:2] = est.velocity_ned_m_s[:2]
        r.accel_ned_m_s2[:2] = 0.0
        r.set_attitude(ATTITUDE_MODE_ALTITUDE, self._rate_attitude[0], self._rate_attitude[1], math.nan)

    def _run_generators(self, now_us: int) -> None:
        guidance = self._spec.guidance
        if guidance is _G_OFFBOARD:
            self._apply_offboard(now_us)
        elif guidance is _G_STICKS and self._trans_gen is _SMOOTH and self._yaw_gen is _SMOOTH:
            self._follow_sticks(now_us)
        elif guidance is _G_ALTITUDE and self._trans_gen is _ALTITUDE and self._yaw_gen is _SMOOTH:
            self._follow_altitude_sticks(now_us)
        if self._trans_gen is None or self._yaw_gen is None:
            self._configure_mode()
            if self._trans_gen is None or self._yaw_gen is None:  # offboard without a setpoint yet
                self._use_smooth().set_velocity_target([0.0, 0.0, 0.0])
                self._use_yaw_smooth().set_velocity_target([0.0])
        dt_s = (now_us - self._ref_time_us) * 1e-6
        ref = self._ref
        if self._trans_gen is _FOLLOW:
            self._follow.step(now_us, out=self._ref_rows)
        elif self._trans_gen is _ORBIT:
            theta, rate, accel = self._circle.step(dt_s, self._ref_rows)
            if self._yaw_gen is _ORBIT:
                heading = orbits.circle_heading(self._orbit, theta)
                ref.set_yaw(heading, rate, accel)
        elif self._trans_gen is _ATTITUDE:
            self._attitude_step(dt_s)
        elif self._trans_gen is _ALTITUDE:
            self._altitude_step(dt_s)
        else:
            self._smooth.step(dt_s)
            ref.position_ned_m[:] = self._smooth.position
            ref.velocity_ned_m_s[:] = self._smooth.velocity
            ref.accel_ned_m_s2[:] = self._smooth.acceleration
        if self._yaw_gen is _FOLLOW:
            self._yaw_follow.step(now_us, out=self._ref_yaw_rows)
        elif self._yaw_gen is _ORBIT:
            pass  # (set with the circle above)
        else:
            self._yaw_smooth.step(dt_s)
            ref.set_yaw(self._yaw_smooth.position[0], self._yaw_smooth.velocity[0], self._yaw_smooth.acceleration[0])
        if self._trans_gen is not _ATTITUDE and self._trans_gen is not _ALTITUDE and ref.attitude_mode:
            ref.set_attitude(ATTITUDE_MODE_POSITION)  # (the outer loop takes over again)
        self._ref_time_us = now_us


def _tilt_rad(q: np.ndarray) -> float:
    """Angle between body z and NED z: cos(tilt) = 1 − 2(q_x² + q_y²) for q = [w, x, y, z]."""
    c = 1.0 - 2.0 * (float(q[1]) ** 2 + float(q[2]) ** 2)
    return math.acos(max(-1.0, min(1.0, c)))
