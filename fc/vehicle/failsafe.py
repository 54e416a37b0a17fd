"""The failsafes: conditions watched while armed, each with a configured action (PX4: the
failsafe_flags its checks raise, and the failsafe framework that acts on them with the action
its parameter chooses: COM_OBL_RC_ACT, NAV_DLL_ACT, NAV_RCL_ACT, GF_ACTION).

A check says which modes it watches, whether it has tripped, and the mode its action switches
to (None: a warning only, PX4's "Warning" action). The commander asks the checks of the mode in
force at the start of every step, in the states where the transition table has a row for the
check's trigger (armed for offboard loss, in the air for the others); the first that trips fires
its trigger, and the row's action (Action.FAILSAFE) enters the check's mode with the failsafe
flag set (HEARTBEAT system_status CRITICAL) until the operator takes over (a mode change,
takeoff, arming, disarming). The checks:

* offboard loss (COM_OBL_RC_ACT after COM_OF_LOSS_T; the stream modes);
* geofence breach (GF_ACTION; fc/vehicle/geofence.py; every mode): fires once per breach, when
  the vehicle crosses out, and again only after it was back inside;
* data-link loss (NAV_DLL_ACT after COM_DL_LOSS_T without a ground station's HEARTBEAT, counted
  once one was heard; every mode): fires once per loss, again only after a heartbeat;
* manual-control loss (NAV_RCL_ACT after COM_RC_LOSS_T, counted once sticks were seen; the modes
  the sticks fly or adjust, and Hold, Offboard and Mission unless COM_RCL_EXCEPT excepts them);
* position loss (the motion-capture ODOMETRY lost or rejected in flight, fc/vehicle/sensor_checks.py;
  every mode but Land): Land, flown on inertial dead reckoning (PX4's position-loss failsafe with
  no RC: Descend; docs/sensor-faults.md).

Another check is another subclass and a table row.

Actions are the modes this FC flies (Position, Hold, Land, Return) or a warning; PX4's
Terminate, Lockdown and Disarm are not offered (the parameters' choices say so).
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from fc.vehicle.commander_states import MODES, EventKind, Trigger
from fc.vehicle.geofence import Geofence
from fc.vehicle.modes import FlightMode

if TYPE_CHECKING:
    from fc.vehicle.commander import CommanderConfig
    from fc.vehicle.setpoints import SetpointTimeline
    from fc.vehicle.sticks import StickInput

# PX4's action values → the mode entered (None: a warning only). GF_ACTION: 1 warn, 2 Hold,
# 3 Return, 5 Land; NAV_DLL_ACT: 1 Hold, 2 Return, 3 Land; COM_OBL_RC_ACT: 0 Position, 3 Return,
# 4 Land, 5 Hold.
GEOFENCE_ACTIONS = {1: None, 2: FlightMode.HOLD, 3: FlightMode.RTL, 5: FlightMode.LAND}
DATALINK_ACTIONS = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}
OFFBOARD_ACTIONS = {0: FlightMode.POSCTL, 3: FlightMode.RTL, 4: FlightMode.LAND, 5: FlightMode.HOLD}
# NAV_RCL_ACT: 1 Hold, 2 Return, 3 Land.
MANUAL_LOSS_ACTIONS = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}


class FailsafeCheck(abc.ABC):
    trigger: ClassVar[Trigger]  # what the state machine receives when it trips
    event: ClassVar[EventKind]  # what is reported
    what: ClassVar[str]  # the STATUSTEXT's start: "<what>: switching to <mode>"

    def __init__(self) -> None:
        self.mode: FlightMode | None = FlightMode.HOLD  # the configured action (None: warn only)

    @abc.abstractmethod
    def configure(self, config: CommanderConfig) -> None:
        """Timeouts and the action from the commander's settings."""

    @abc.abstractmethod
    def watches(self, mode: FlightMode) -> bool:
        """The check runs in this mode."""

    @abc.abstractmethod
    def tripped(self, now_us: int) -> bool:
        ...

    def text(self) -> str:
        if self.mode is None:
            return self.what
        return f"{self.what}: switching to {self.mode.display_name}"


class OffboardLoss(FailsafeCheck):
    """The offboard stream is older than COM_OF_LOSS_T, strictly, by FC time: no setpoint has
    *arrived* for that long, or the setpoint in force applies since longer
    (`SetpointTimeline.fresh`); judging arrivals keeps a scripted queue that reaches far ahead
    from hiding a link that went silent. Watched in the modes that need the stream (PX4: only in
    Offboard); action COM_OBL_RC_ACT (`CommanderConfig.offboard_loss_mode`, Hold by default)."""

    trigger = Trigger.OFFBOARD_LOST
    event = EventKind.OFFBOARD_LOST
    what = "Offboard lost"

    def __init__(self, timeline: SetpointTimeline) -> None:
        super().__init__()
        self._timeline = timeline
        self.timeout_us = 0

    def configure(self, config: CommanderConfig) -> None:
        self.timeout_us = int(round(config.offboard_loss_timeout_s * 1e6))
        self.mode = config.offboard_loss_mode

    def watches(self, mode: FlightMode) -> bool:
        return MODES[mode].needs_stream

    def fresh(self, now_us: int) -> bool:
        """The stream is alive (also what entering and arming in a stream mode need)."""
        return self._timeline.fresh(now_us, self.timeout_us)

    def tripped(self, now_us: int) -> bool:
        return not self._timeline.fresh(now_us, self.timeout_us)


# COM_RCL_EXCEPT bits: the modes in which manual-control loss is ignored (PX4's).
RCL_EXCEPT_MISSION = 1 << 0
RCL_EXCEPT_HOLD = 1 << 1
RCL_EXCEPT_OFFBOARD = 1 << 2


class ManualControlLoss(FailsafeCheck):
    """The sticks (MANUAL_CONTROL) older than COM_RC_LOSS_T, strictly, by FC time; counted only
    once one has arrived (fc/vehicle/sticks.py). Watched in Position and Orbit (the modes the
    sticks fly or adjust), and in Hold, Offboard and Mission unless COM_RCL_EXCEPT excepts them,
    as PX4; not in Takeoff, Land and Return (they finish on their own). Action NAV_RCL_ACT
    (`CommanderConfig.manual_loss_mode`)."""

    trigger = Trigger.MANUAL_CONTROL_LOST
    event = EventKind.MANUAL_CONTROL_LOST
    what = "Manual control lost"

    def __init__(self, sticks: StickInput) -> None:
        super().__init__()
        self._sticks = sticks
        self.timeout_us = 0
        self.exceptions = 0

    def configure(self, config: CommanderConfig) -> None:
        self.timeout_us = int(round(config.manual_loss_timeout_s * 1e6))
        self.mode = config.manual_loss_mode
        self.exceptions = config.manual_loss_exceptions

    def watches(self, mode: FlightMode) -> bool:
        if mode in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.ORBIT):
            return True
        if mode is FlightMode.HOLD:
            return not self.exceptions & RCL_EXCEPT_HOLD
        if mode is FlightMode.OFFBOARD:
            return not self.exceptions & RCL_EXCEPT_OFFBOARD
        if mode is FlightMode.MISSION:
            return not self.exceptions & RCL_EXCEPT_MISSION
        return False

    def tripped(self, now_us: int) -> bool:
        return not self._sticks.fresh(now_us, self.timeout_us)
class GeofenceBreach(FailsafeCheck):
    """The vehicle crossed out of the geofence (fc/vehicle/geofence.py), edge-triggered: once per
    breach. GF_ACTION 0 turns the check off; the fence and limits come from `set_fence`."""

    trigger = Trigger.GEOFENCE_BREACH
    event = EventKind.GEOFENCE_BREACH
    what = "Geofence breached"

    def __init__(self, position: np.ndarray, home) -> None:
        super().__init__()
        self._position = position  # the commander's last estimate position (a view)
        self._home = home  # () -> home NED or None
        self.fence = Geofence()
        self.enabled = False
        self._outside = False
        self.reason = ""

    def configure(self, config: CommanderConfig) -> None:
        action = int(config.geofence_action)
        self.enabled = action in GEOFENCE_ACTIONS
        self.mode = GEOFENCE_ACTIONS.get(action)
        self.fence = Geofence(self.fence.areas, config.geofence_max_hor_m, config.geofence_max_ver_m)

    def set_fence(self, areas) -> None:
        self.fence = Geofence(tuple(areas), self.fence.max_horizontal_m, self.fence.max_vertical_m)
        self._outside = False

    @property
    def active(self) -> bool:
        return self.enabled and self.fence.active

    def watches(self, mode: FlightMode) -> bool:
        return True

    def tripped(self, now_us: int) -> bool:
        if not self.active:
            return False
        reason = self.fence.violation(self._position, self._home())
        if reason is None:
            self._outside = False
            return False
        if self._outside:
            return False
        self._outside = True
        self.reason = reason
        return True

    def text(self) -> str:
        return f"Geofence: {self.reason}" + ("" if self.mode is None else f", {self.mode.display_name}")


class PositionLoss(FailsafeCheck):
    """The position source lost in flight (the vehicle's sensor checks say so: `lost`), edge-
    triggered: once per loss. Action Land (PX4 without RC falls back to Descend: down at the
    landing speed without horizontal position control; here the vehicle lands on its IMU dead
    reckoning, the closest it can fly). Not watched in Land, which it would enter."""

    trigger = Trigger.POSITION_LOST
    event = EventKind.POSITION_LOST
    what = "Local position lost"

    def __init__(self) -> None:
        super().__init__()
        self.mode = FlightMode.LAND
        self.lost = False
        self._fired = False

    def configure(self, config: CommanderConfig) -> None:
        pass

    def set_lost(self, lost: bool) -> None:
        self.lost = lost
        if not lost:
            self._fired = False

    def watches(self, mode: FlightMode) -> bool:
        return mode is not FlightMode.LAND

    def tripped(self, now_us: int) -> bool:
        if not self.lost or self._fired:
            return False
        self._fired = True
        return True


class DataLinkLoss(FailsafeCheck):
    """No ground-station HEARTBEAT (MAV_TYPE_GCS) for longer than COM_DL_LOSS_T by FC time, once
    one was heard; edge-triggered: once per loss. NAV_DLL_ACT 0 turns it off (PX4's default)."""

    trigger = Trigger.DATALINK_LOST
    event = EventKind.DATALINK_LOST
    what = "Data link lost"

    def __init__(self) -> None:
        super().__init__()
        self.enabled = False
        self.timeout_us = 10_000_000
        self.last_heartbeat_us: int | None = None
        self._lost = False

    def configure(self, config: CommanderConfig) -> None:
        action = int(config.datalink_loss_action)
        self.enabled = action in DATALINK_ACTIONS
        self.mode = DATALINK_ACTIONS.get(action)
        self.timeout_us = int(round(config.datalink_loss_timeout_s * 1e6))

    def heartbeat(self, now_us: int) -> None:
        self.last_heartbeat_us = now_us
        self._lost = False

    @property
    def active(self) -> bool:
        return self.enabled and self.last_heartbeat_us is not None

    def watches(self, mode: FlightMode) -> bool:
        return True

    def tripped(self, now_us: int) -> bool:
        if not self.active or self._lost or now_us - self.last_heartbeat_us <= self.timeout_us:
            return False
        self._lost = True
        return True

