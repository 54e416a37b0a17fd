"""The commander's transition table (fc/vehicle/commander_states.py) is its behaviour: every
(state, trigger) pair of the table, driven on a real Commander, either moves as its row says or
is refused with the row's reason; a detection without a row in a state is not looked for there;
docs/commander.md shows the table as it is.

Each case brings a fresh commander to the state (through the commands and steps a ground
station and the vehicle would produce), then fires the trigger: a command by calling it, a
detection by making its condition true (still on low thrust, a stale stream, a climb…) and
stepping. Every guard of a row is also broken on its own, once each. What is checked: the
reply, the state the commander reports (`Commander.state` and the public surface that depends
on it: armed, on_ground, output_mode), the mode, and the events the row's actions emit."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fc.vehicle.commander import Commander, CommanderConfig, EventKind, OutputMode
from fc.vehicle.commander_states import (
    COMMANDS,
    DETECTIONS,
    MODES,
    ROWS,
    Action,
    Go,
    Guard,
    Reply,
    Row,
    SameAs,
    State,
    Trigger,
    When,
    markdown,
)
from fc.vehicle import mission_items as mi
from fc.vehicle.modes import FlightMode
from fc.vehicle.orbit import OrbitCommand
from fc.vehicle.sticks import Sticks
from fc.vehicle.navigator import LocalItem
from fc.vehicle.setpoints import OffboardSetpoint, SetpointKind
from sitl_common.rotations import euler_to_quat
from tests.support.commander_sim import DT_US, HOVER_RAD_S, fresh_estimate

CFG = CommanderConfig(hover_rotor_speed_rad_s=HOVER_RAD_S)
STALE_US = 1_500_000  # longer than COM_OF_LOSS_T
GROUND, AIR = (0.0, 0.0, 0.0), (0.0, 0.0, -3.0)

# The events each action emits (MODE_CHANGED only when the mode changes): an account of the
# behaviour independent of the commander's code.
EMITS: dict[Action, tuple[EventKind, ...]] = {
    Action.INITIALISE: (), Action.ARM: (EventKind.ARMED,), Action.DISARM: (EventKind.DISARMED,),
    Action.DISARM_IN_AIR: (EventKind.DISARMED,), Action.AUTO_DISARM: (EventKind.AUTO_DISARMED,),
    Action.SET_MODE: (EventKind.MODE_CHANGED,), Action.TAKEOFF: (EventKind.MODE_CHANGED,),
    Action.REPOSITION: (EventKind.MODE_CHANGED,), Action.FAILSAFE: (EventKind.OFFBOARD_LOST, EventKind.MODE_CHANGED),
    Action.START_CLIMB: (EventKind.TAKEOFF_STARTED,), Action.START_CONTROL: (),
    Action.LIFTED_OFF: (EventKind.LIFTOFF,), Action.TAKEOFF_COMPLETE: (EventKind.TAKEOFF_COMPLETE, EventKind.MODE_CHANGED),
    Action.TOUCHDOWN: (EventKind.LANDED,), Action.ORBIT: (EventKind.ORBIT, EventKind.MODE_CHANGED),
    Action.START_MISSION: (EventKind.MISSION_STARTED,),
    Action.MISSION_DONE: (EventKind.MISSION_COMPLETE, EventKind.MODE_CHANGED),
}
# A failsafe's first event is its check's.
FAILSAFE_EVENTS = {Trigger.OFFBOARD_LOST: EventKind.OFFBOARD_LOST, Trigger.GEOFENCE_BREACH: EventKind.GEOFENCE_BREACH,
                   Trigger.DATALINK_LOST: EventKind.DATALINK_LOST, Trigger.POSITION_LOST: EventKind.POSITION_LOST,
                   Trigger.MANUAL_CONTROL_LOST: EventKind.MANUAL_CONTROL_LOST}


def emits(action: Action, trigger: Trigger) -> tuple[EventKind, ...]:
    kinds = EMITS[action]
    if action is Action.FAILSAFE:
        return (FAILSAFE_EVENTS[trigger], *kinds[1:])
    return kinds


class Rig:
    """A commander and the estimate it is given, stepped by hand; every `_fire` is recorded as
    (state before, trigger, state after, reply)."""

    def __init__(self, cfg: CommanderConfig, at=GROUND, rotor: float = 0.0):
        self.cmd = Commander(cfg)
        self.t = 0
        self.est = fresh_estimate(0, at, rotor=rotor)
        self.fired: list[tuple[State, Trigger, State, tuple[bool, str]]] = []
        real = self.cmd._fire

        def fire(trigger, request):
            k = len(self.fired)
            self.fired.append((self.cmd.state, trigger, None, None))  # in call order (SameAs nests)
            reply = real(trigger, request)
            self.fired[k] = (self.fired[k][0], trigger, self.cmd.state, reply)
            return reply

        self.cmd._fire = fire

    def wait(self, us: int) -> None:
        """Time passes without a step (commands arrive between steps)."""
        self.t += us
        self.restamp()

    def restamp(self, p=None, v=None, rotor=None) -> None:
        e = self.est
        self.est = fresh_estimate(self.t, e.position_ned_m if p is None else p, e.velocity_ned_m_s if v is None else v,
                                  e.euler_rad[2], e.rotor_speed_rad_s[0] if rotor is None else rotor)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.cmd.step(self.t, self.est)
            self.wait(DT_US)

    def stream(self) -> None:
        """A fresh offboard setpoint (hold where the vehicle is)."""
        p = self.est.position_ned_m.copy()
        self.cmd.offboard_setpoint(OffboardSetpoint(SetpointKind.POSITION, position_ned_m=p), self.t)

    def enter(self, mode: FlightMode) -> None:
        if mode is self.cmd.mode:
            return
        if MODES[mode].needs_stream:
            self.stream()
        ok = self.cmd.takeoff(self.t) if mode is FlightMode.TAKEOFF else self.cmd.set_mode(mode, self.t, self.est)
        assert ok == (True, ""), (mode, ok)

    def events(self) -> list[EventKind]:
        return [e.kind for e in self.cmd.drain_events()]


def reach(state: State, cfg: CommanderConfig = CFG, mode: FlightMode = FlightMode.HOLD, airborne_init: bool = False) -> Rig:
    """A commander in `state` and `mode`, its events drained and its record cleared."""
    in_air = state in (State.DISARMED_IN_AIR, State.FLYING) or (state is State.INIT and airborne_init)
    rig = Rig(cfg, AIR if in_air else GROUND, HOVER_RAD_S if in_air else 0.0)
    if state is State.LIFTOFF:
        rig.enter(FlightMode.OFFBOARD)  # armed on the ground in Offboard: control starts at the step
    if state is not State.INIT:
        rig.step()
    if state.armed:
        assert rig.cmd.arm(rig.t, rig.est, force=True)[0]
        rig.step()
    assert rig.cmd.state is state, (state, rig.cmd.state)
    rig.enter(mode)
    assert rig.cmd.state is state and rig.cmd.mode is mode
    rig.events()
    rig.fired.clear()
    return rig


def assert_surface(cmd: Commander) -> None:
    """The public surface says what the state is."""
    s = cmd.state
    assert cmd.armed is s.armed and cmd.on_ground is s.on_ground
    assert cmd.output_mode is (OutputMode.CONTROL if s.controlled else OutputMode.IDLE if s.armed else OutputMode.STOPPED)


# ====================================================================== commands
@dataclass
class Scenario:
    """How a command case is set up: the commander's settings and state, what the command is
    given, and the reply a broken guard must give (literally)."""

    cfg: CommanderConfig = CFG
    mode: FlightMode = FlightMode.HOLD  # in force when the command comes
    airborne_init: bool = False  # INIT: the first estimate says airborne
    stale_stream: bool = False  # the stream older than COM_OF_LOSS_T when the command comes
    stale_estimate: bool = False
    tilted: bool = False
    target: FlightMode | None = None  # SET_MODE's mode
    takeoff: tuple[float, float] = (math.nan, math.nan)  # TAKEOFF's (param7, home altitude)
    refusal: str = ""


def _default_mode(state: State, trigger: Trigger) -> FlightMode:
    return FlightMode.OFFBOARD if state is State.LIFTOFF and trigger is not Trigger.SET_MODE else FlightMode.HOLD


def scenario(row: Row, broken: Guard | None) -> Scenario:
    """All of the row's guards hold, its `when` holds and the earlier alternatives' do not;
    with `broken`, that guard fails (the guards before it hold)."""
    s = Scenario(mode=_default_mode(row.state, row.trigger))
    needs = row.outcome.needs if isinstance(row.outcome, Go) else ()
    if Guard.IN_AIR_OK in needs and broken is not Guard.IN_AIR_OK:
        s.cfg = dataclasses.replace(CFG, airborne_start=True)
    if row.when is When.IN_AIR:
        s.airborne_init = True
    if row.trigger in (Trigger.SET_MODE, Trigger.LAND, Trigger.RETURN):
        if row.when is When.SAME_MODE:
            s.target = s.mode
        elif row.when is When.TO_TAKEOFF:
            s.target = FlightMode.TAKEOFF
        elif row.when is When.TO_ORBIT:
            s.target = FlightMode.ORBIT
        else:
            s.target = FlightMode.POSCTL
    if broken is Guard.ESTIMATE or broken is Guard.MODE_ESTIMATE:
        s.stale_estimate = True
        s.refusal = "Arming denied: estimate not fresh" if broken is Guard.ESTIMATE else "Position denied: estimate not fresh"
    elif broken is Guard.IN_AIR_OK:
        s.refusal = "Arming denied: in air (force to arm)"
    elif broken is Guard.LEVEL:
        s.tilted, s.refusal = True, "Arming denied: tilt 70 deg"
    elif broken is Guard.ARMABLE_MODE:
        s.mode, s.refusal = FlightMode.LAND, "Arming denied: Land mode"
    elif broken is Guard.STREAM:
        s.mode, s.stale_stream, s.refusal = FlightMode.OFFBOARD, True, "Arming denied: no offboard setpoints"
    elif broken is Guard.MODE_READY:
        s.target, s.refusal = FlightMode.MISSION, "Mission denied: no mission"
    elif broken is Guard.MODE_STREAM:
        s.target, s.stale_stream, s.refusal = FlightMode.OFFBOARD, True, "Offboard denied: stream setpoints first"
    elif broken is Guard.HOME_ALT:
        s.takeoff, s.refusal = (105.0, math.nan), "Takeoff denied: home altitude unknown"
    elif broken is Guard.TAKEOFF_ALT:
        s.takeoff, s.refusal = (99.0, 100.0), "Takeoff denied: altitude -1.0 m above home"
    return s


def issue(rig: Rig, trigger: Trigger, s: Scenario) -> tuple[bool, str]:
    cmd, t = rig.cmd, rig.t
    est = rig.est
    if s.stale_estimate:
        est = fresh_estimate(t - 1_000_000, est.position_ned_m)
    elif s.tilted:
        est = fresh_estimate(t, est.position_ned_m, rotor=est.rotor_speed_rad_s[0])
        est.quaternion[:] = euler_to_quat(math.radians(70.0), 0.0, 0.0)
    if trigger in (Trigger.ARM, Trigger.ARM_FORCED):
        return cmd.arm(t, est, force=trigger is Trigger.ARM_FORCED)
    if trigger in (Trigger.DISARM, Trigger.DISARM_FORCED):
        return cmd.disarm(t, force=trigger is Trigger.DISARM_FORCED)
    if trigger is Trigger.SET_MODE:
        return cmd.set_mode(s.target, t, est)
    if trigger is Trigger.LAND:
        return cmd.land(t, est)
    if trigger is Trigger.TAKEOFF:
        return cmd.takeoff(t, *s.takeoff)
    if trigger is Trigger.ORBIT:
        return cmd.orbit(t, OrbitCommand(3.0, 1.0, 0, (5.0, 0.0, math.nan)))
    if trigger is Trigger.RETURN:
        return cmd.return_to_launch(t, est)
    assert trigger is Trigger.REPOSITION
    return cmd.reposition(t, np.array([1.0, 2.0, math.nan]), 0.5)


def command_cases():
    for state in State:
        for trigger in sorted(COMMANDS, key=lambda t: t.name):
            for k, row in enumerate(ROWS[state][trigger]):
                yield pytest.param(row, None, id=f"{state.name}-{trigger.name}-{k}")
                if isinstance(row.outcome, Go):
                    for guard in row.outcome.needs:
                        yield pytest.param(row, guard, id=f"{state.name}-{trigger.name}-{k}-no-{guard.name}")


def expected_outcome(row: Row, s: Scenario) -> tuple[Row, Go | Reply]:
    """Follow SameAs as the commander must (the same request, in the same state)."""
    outcome = row.outcome
    while isinstance(outcome, SameAs):
        trigger = outcome.trigger
        alternatives = ROWS[row.state][trigger]
        target = {Trigger.LAND: FlightMode.LAND, Trigger.RETURN: FlightMode.RTL}.get(row.trigger, s.target)
        picked = None
        for alt in alternatives:
            if alt.when is None or (alt.when is When.SAME_MODE and target is s.mode) or (
                    alt.when is When.TO_TAKEOFF and target is FlightMode.TAKEOFF) or (
                    alt.when is When.TO_ORBIT and target is FlightMode.ORBIT):
                picked = alt
                break
        row, outcome = picked, picked.outcome
    return row, outcome


@pytest.mark.parametrize("row, broken", list(command_cases()))
def test_every_command_in_every_state_does_what_its_row_says(row: Row, broken: Guard | None):
    s = scenario(row, broken)
    if row.trigger is Trigger.LAND and row.outcome == SameAs(Trigger.SET_MODE):
        s.target = FlightMode.LAND
    if row.trigger is Trigger.RETURN:
        s.target = FlightMode.RTL
    rig = reach(row.state, s.cfg, s.mode, s.airborne_init)
    if rig.cmd.home_position_ned_m is None:
        rig.cmd._home_ned = np.zeros(3)  # home known, as after an earlier flight (Return needs one)
    if s.stale_stream:
        rig.wait(STALE_US)
    mode_before = rig.cmd.mode
    reply = issue(rig, row.trigger, s)
    events = rig.events()
    final_row, outcome = expected_outcome(row, s)
    assert rig.fired[0][:2] == (row.state, row.trigger)  # the trigger reached the table
    assert_surface(rig.cmd)
    if broken is not None:
        template = broken.value.format(r=SimpleNamespace(tilt_deg=70.0, takeoff_alt_m=-1.0, mode=s.target, why="no mission"),
                                       c=SimpleNamespace(mode=mode_before))
        assert reply == (False, s.refusal) and template == s.refusal
        assert rig.cmd.state is row.state and rig.cmd.mode is mode_before and events == []
        return
    if isinstance(outcome, Reply):
        assert reply == (outcome.accepted, outcome.text)
        assert rig.cmd.state is row.state and rig.cmd.mode is mode_before and events == []
        return
    assert reply == (True, "")
    assert rig.cmd.state is (row.state if outcome.to is None else outcome.to)
    if final_row.trigger is not row.trigger:  # handled as another trigger: it reached the table too
        assert (row.state, final_row.trigger) in [f[:2] for f in rig.fired]
    expected = [k for a in outcome.do for k in emits(a, row.trigger) if k is not EventKind.MODE_CHANGED or rig.cmd.mode is not mode_before]
    assert events == expected
    if final_row.trigger is Trigger.SET_MODE:
        assert rig.cmd.mode is s.target
        assert not rig.cmd.failsafe_active
    elif final_row.trigger is Trigger.TAKEOFF:
        assert rig.cmd.mode is FlightMode.TAKEOFF
    elif final_row.trigger is Trigger.REPOSITION:
        assert rig.cmd.mode is FlightMode.HOLD
    elif final_row.trigger is Trigger.ORBIT:
        assert rig.cmd.mode is FlightMode.ORBIT and rig.cmd.active_orbit is not None


def test_the_table_answers_every_command_in_every_state():
    for state in State:
        for trigger in COMMANDS:
            assert ROWS[state][trigger][-1].when is None, (state, trigger)


def test_prearm_check_is_the_arming_rows_guards():
    """SYS_STATUS's pre-arm bit: the checks of the arming row, without arming."""
    rig = reach(State.DISARMED, mode=FlightMode.LAND)
    assert rig.cmd.prearm_check(rig.t, rig.est) == (False, "Arming denied: Land mode")
    assert rig.cmd.state is State.DISARMED and rig.events() == []
    rig = reach(State.INIT, airborne_init=True)
    assert rig.cmd.prearm_check(rig.t, rig.est) == (False, "Arming denied: in air (force to arm)")
    assert rig.cmd.prearm_check(rig.t, rig.est, force=True) == (True, "") and rig.cmd.state is State.INIT


# ====================================================================== detections
def _provoke(rig: Rig, trigger: Trigger) -> int:
    """Make the detection's condition true in whatever state the rig is; the steps to run."""
    cmd = rig.cmd
    if trigger is Trigger.OFFBOARD_LOST:
        rig.enter(FlightMode.OFFBOARD)
        rig.wait(STALE_US)
        return 1
    if trigger is Trigger.MANUAL_CONTROL_LOST:
        cmd.manual_control(Sticks(), rig.t)  # seen once, then silent
        rig.enter(FlightMode.POSCTL)
        rig.wait(STALE_US)
        return 1
    if trigger is Trigger.MODE_CLIMBS:
        assert cmd.takeoff(rig.t)[0]
        return 1
    if trigger is Trigger.MODE_CONTROLS:
        rig.enter(FlightMode.OFFBOARD)
        rig.stream()
        return 1
    if trigger is Trigger.MODE_IDLES:
        rig.enter(FlightMode.HOLD)
        return 1
    if trigger is Trigger.LIFTOFF_DETECTED:
        rig.stream()
        z = cmd._land.ground_z_m - 2 * cmd.config.liftoff_height_m
        rig.restamp(p=(0.0, 0.0, z))
        return 1
    if trigger is Trigger.TAKEOFF_ALT_REACHED:
        assert cmd.takeoff(rig.t)[0]
        home = cmd.home_position_ned_m
        z = (rig.est.position_ned_m[2] if home is None else home[2]) - cmd.config.takeoff_alt_m
        rig.restamp(p=(0.0, 0.0, z))
        return 1
    if trigger is Trigger.LANDING_DETECTED:
        rig.stream()  # (LIFTOFF stays in Offboard)
        rig.restamp(v=(0.0, 0.0, 0.0), rotor=HOVER_RAD_S / 3)  # still, on low thrust
        return int(cmd.config.land_detect_time_s * 1e6 / DT_US) + 2
    if trigger is Trigger.AUTO_DISARM:
        rig.stream()
        return int(max(cmd.config.disarm_preflight_s, cmd.config.disarm_after_land_s) * 1e6 / DT_US) + 2
    if trigger is Trigger.GEOFENCE_BREACH:
        cmd.reconfigure(dataclasses.replace(cmd.config, geofence_action=5, geofence_max_hor_m=1.0))
        rig.restamp(p=rig.est.position_ned_m + np.array([2.0, 0.0, 0.0]))
        return 1
    if trigger is Trigger.DATALINK_LOST:
        cmd.reconfigure(dataclasses.replace(cmd.config, datalink_loss_action=3, datalink_loss_timeout_s=5.0))
        cmd.gcs_heartbeat(rig.t)
        rig.wait(5_100_000)
        rig.restamp()
        rig.stream()  # (LIFTOFF stays in Offboard)
        return 1
    if trigger is Trigger.POSITION_LOST:
        cmd.position_source(lost=True)  # (the vehicle's sensor checks say so: fc/vehicle/sensor_checks.py)
        rig.stream()  # (LIFTOFF stays in Offboard)
        return 1
    if trigger is Trigger.MODE_FLIES:
        cmd.set_mission([LocalItem(0, mi.NAV_TAKEOFF, math.nan, math.nan, -2.0, True)])
        rig.enter(FlightMode.MISSION)
        return 1
    if trigger is Trigger.MISSION_DONE:
        cmd.set_mission([LocalItem(0, mi.NAV_WAYPOINT, *rig.est.position_ned_m[:2], 0.0, True)])
        rig.enter(FlightMode.MISSION)
        return 2
    raise AssertionError(trigger)


DETECTION_TRIGGERS = sorted((t for t in Trigger if not t.is_command and t is not Trigger.INITIALISED), key=lambda t: t.name)
# Short auto-disarm timers (for AUTO_DISARM only: elsewhere they would end the state early).
DETECT_CFG = dataclasses.replace(CFG, disarm_preflight_s=0.1, disarm_after_land_s=0.1)


@pytest.mark.parametrize("state", [s for s in State if s is not State.INIT], ids=lambda s: s.name)
@pytest.mark.parametrize("trigger", DETECTION_TRIGGERS, ids=lambda t: t.name)
def test_every_detection_in_every_state_moves_as_its_row_says_or_is_not_looked_for(state: State, trigger: Trigger):
    cfg = DETECT_CFG if trigger is Trigger.AUTO_DISARM else CFG
    if state is State.DISARMED_IN_AIR and trigger is Trigger.LANDING_DETECTED:
        cfg = dataclasses.replace(cfg, airborne_start=True)  # in the air with the rotors stopped
    rig = reach(state, cfg, _default_mode(state, trigger))
    rig.step(_provoke(rig, trigger))
    here = [f for f in rig.fired if f[:2] == (state, trigger)]
    if trigger not in ROWS[state]:
        assert here == [] and trigger not in DETECTIONS[state]
        return
    *others, row = ROWS[state][trigger]  # (earlier alternatives answer without a move; provoked: the last)
    assert isinstance(row.outcome, Go) and all(isinstance(o.outcome, Reply) for o in others)
    assert here, f"({state.name}, {trigger.name}) not detected"
    before, _, after, reply = here[0]
    assert reply == (True, "") and after is (state if row.outcome.to is None else row.outcome.to)
    assert_surface(rig.cmd)
    emitted = iter(rig.events())  # the actions' events, in order, among the step's
    assert all(kind in emitted for a in row.outcome.do for kind in emits(a, trigger)), (state, trigger)


@pytest.mark.parametrize("airborne", [False, True])
def test_the_first_step_initialises_from_the_estimate(airborne: bool):
    rig = reach(State.INIT, airborne_init=airborne)
    rig.step()
    (row,) = [r for r in ROWS[State.INIT][Trigger.INITIALISED] if (r.when is When.IN_AIR) == airborne]
    assert rig.fired[0] == (State.INIT, Trigger.INITIALISED, row.outcome.to, (True, ""))
    assert rig.cmd.state is row.outcome.to
    assert_surface(rig.cmd)
    rig.cmd.initialise(rig.t, rig.est)  # once known, nothing
    assert len([f for f in rig.fired if f[1] is Trigger.INITIALISED]) == 1


# ====================================================================== the docs
def test_docs_show_the_table_as_it_is():
    text = (Path(__file__).resolve().parents[1] / "docs" / "commander.md").read_text()
    block = re.search(r"<!-- transition table: begin -->\n(.*?)<!-- transition table: end -->", text, re.S)
    assert block is not None, "docs/commander.md lost its transition table markers"
    assert block.group(1) == markdown(), "docs/commander.md: paste fc.vehicle.commander_states.markdown()"
