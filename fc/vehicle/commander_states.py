"""The commander's state machine as data: its states, the triggers it reacts to, the transition
table, and the table of the flight modes (fc/vehicle/commander.py interprets both; docs/commander.md
shows them with a picture).

* **State** (`State`): arming × flight phase, the six pairs that occur. The flight mode
  (`FlightMode`) is the third dimension, kept apart: a mode change moves no state, and what a
  mode means to the machine is a row of `MODES` (`ModeSpec`), so the transition table does not
  repeat itself per mode. MAV_LANDED_STATE TAKEOFF and LANDING are not phases: they are IN_AIR
  in the Takeoff and Land modes (`ModeSpec.in_air`), as PX4 derives them from its setpoint type.
* **Trigger**: the commands (the FC turns MAVLink commands into them) and the detections the
  step looks for (land detector, failsafes, the mode's wish on the ground).
* **TRANSITIONS**: (state, trigger) → outcome, tried in order where a `when` condition selects
  among alternatives. An outcome is a move (`go`: the guards that must hold, each with its
  refusal text, the next state and the actions), an answer without a move (`ok`, `no`), or
  "handle as that trigger" (`same_as`). Every command has a row in every state; a detection has
  rows only where the step looks for it (tests/test_fc_commander_table.py walks every pair).

Nothing here runs: the guards, conditions and actions are names (`Guard`, `When`, `Action`) that
`Commander` maps to its methods, and each name's value says what it checks or does.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fc.vehicle.modes import FlightMode

if TYPE_CHECKING:
    from fc.state import Estimate
    from fc.vehicle.orbit import OrbitCommand
    from fc.vehicle.failsafe import FailsafeCheck


# ====================================================================== what the commander reports
class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE, as EXTENDED_SYS_STATE reports it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class OutputMode(enum.Enum):
    STOPPED = "stopped"  # disarmed: rotors off
    IDLE = "idle"  # armed on the ground: idle rotor speed, controllers reset
    CONTROL = "control"  # the cascade tracks ``Reference``


class Severity(enum.IntEnum):
    """MAV_SEVERITY, for STATUSTEXT."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class EventKind(enum.Enum):
    ARMED = "armed"
    DISARMED = "disarmed"
    AUTO_DISARMED = "auto_disarmed"
    MODE_CHANGED = "mode_changed"
    OFFBOARD_LOST = "offboard_lost"
    MANUAL_CONTROL_LOST = "manual_control_lost"
    GEOFENCE_BREACH = "geofence_breach"
    DATALINK_LOST = "datalink_lost"
    POSITION_LOST = "position_lost"
    MISSION_STARTED = "mission_started"
    MISSION_COMPLETE = "mission_complete"
    TAKEOFF_STARTED = "takeoff_started"
    TAKEOFF_COMPLETE = "takeoff_complete"
    LIFTOFF = "liftoff"
    LANDED = "landed"
    ORBIT = "orbit"


@dataclass(frozen=True)
class CommanderEvent:
    time_us: int
    kind: EventKind
    text: str  # ≤ 50 characters: one STATUSTEXT
    severity: Severity


# ====================================================================== states
class Arming(enum.Enum):
    """PX4's arming state (vehicle_status.arming_state: STANDBY, ARMED)."""

    DISARMED = enum.auto()
    ARMED = enum.auto()


class Phase(enum.Enum):
    """Where the vehicle is, as the land detector and the control loop see it."""

    INIT = enum.auto()  # before the first estimate: not known yet (reported as on the ground)
    ON_GROUND = enum.auto()  # landed; armed: rotors idle, controllers reset
    LIFTOFF = enum.auto()  # on the ground, rotors under control, until the detector sees liftoff
    AIRBORNE = enum.auto()  # in the air (under control if armed)


class State(enum.Enum):
    """The pairs (arming, phase) that occur. A disarmed vehicle is never under control, so there
    is no disarmed LIFTOFF; INIT is PX4's ARMING_STATE_INIT, left at the first step or arming."""

    INIT = (Arming.DISARMED, Phase.INIT)
    DISARMED = (Arming.DISARMED, Phase.ON_GROUND)
    DISARMED_IN_AIR = (Arming.DISARMED, Phase.AIRBORNE)  # airborne start, or disarmed in flight
    IDLE = (Arming.ARMED, Phase.ON_GROUND)
    LIFTOFF = (Arming.ARMED, Phase.LIFTOFF)  # Offboard from the ground: the stream may lift it
    FLYING = (Arming.ARMED, Phase.AIRBORNE)

    def __init__(self, arming: Arming, phase: Phase) -> None:
        # Plain attributes: the step reads them (an enum property would cost a call).
        self.arming, self.phase = arming, phase
        self.armed = arming is Arming.ARMED
        self.on_ground = phase is not Phase.AIRBORNE
        self.controlled = self.armed and phase in (Phase.LIFTOFF, Phase.AIRBORNE)  # OutputMode.CONTROL


# ====================================================================== triggers
class Trigger(enum.Enum):
    # commands
    ARM = "MAV_CMD_COMPONENT_ARM_DISARM param1 = 1"
    ARM_FORCED = "MAV_CMD_COMPONENT_ARM_DISARM param1 = 1, param2 = 21196"
    DISARM = "MAV_CMD_COMPONENT_ARM_DISARM param1 = 0"
    DISARM_FORCED = "MAV_CMD_COMPONENT_ARM_DISARM param1 = 0, param2 = 21196"
    SET_MODE = "SET_MODE, MAV_CMD_DO_SET_MODE (the request names the mode)"
    LAND = "MAV_CMD_NAV_LAND (at the current position)"
    TAKEOFF = "MAV_CMD_NAV_TAKEOFF (the request holds param7 and the home altitude)"
    REPOSITION = "MAV_CMD_DO_REPOSITION (in local NED)"
    ORBIT = "MAV_CMD_DO_ORBIT (centre in local NED; fc/vehicle/orbit.py)"
    RETURN = "MAV_CMD_NAV_RETURN_TO_LAUNCH"
    # detections (the step looks for them in the states that have a row for them)
    INITIALISED = "the first step (or `initialise`): the first estimate"
    OFFBOARD_LOST = "failsafe: the offboard stream older than COM_OF_LOSS_T (fc/vehicle/failsafe.py)"
    MANUAL_CONTROL_LOST = "failsafe: MANUAL_CONTROL, once seen, older than COM_RC_LOSS_T (fc/vehicle/failsafe.py)"
    GEOFENCE_BREACH = "failsafe: the vehicle left the geofence or GF_MAX_HOR_DIST / GF_MAX_VER_DIST (GF_ACTION)"
    DATALINK_LOST = "failsafe: no ground-station HEARTBEAT for COM_DL_LOSS_T (NAV_DLL_ACT)"
    POSITION_LOST = "failsafe: the position source (ODOMETRY) lost or rejected in flight (fc/vehicle/sensor_checks.py)"
    MODE_CLIMBS = "armed on the ground in a mode that climbs from there (Takeoff)"
    MODE_CONTROLS = "armed on the ground in a mode that controls from there (Offboard)"
    MODE_IDLES = "armed on the ground in a mode that idles there (the others)"
    MODE_FLIES = "armed on the ground in a mode that flies a plan from there (Mission)"
    MISSION_DONE = "the mission's last item reached (fc/vehicle/navigator.py): hold there, or return"
    LIFTOFF_DETECTED = "climbed liftoff_height_m above where it stood (fc/vehicle/land_detector.py)"
    TAKEOFF_ALT_REACHED = "within NAV_MC_ALT_RAD of the takeoff altitude"
    LANDING_DETECTED = "the land detector: still on low thrust for LNDMC_TRIG_TIME"
    AUTO_DISARM = "COM_DISARM_LAND after landing, COM_DISARM_PRFLT after arming without takeoff"

    @property
    def is_command(self) -> bool:
        return self in COMMANDS


COMMANDS = frozenset({Trigger.ARM, Trigger.ARM_FORCED, Trigger.DISARM, Trigger.DISARM_FORCED, Trigger.SET_MODE,
                      Trigger.LAND, Trigger.TAKEOFF, Trigger.REPOSITION, Trigger.ORBIT, Trigger.RETURN})


@dataclass
class Request:
    """A trigger's arguments (the command's, or what a detection found), and what the guards
    worked out on the way (the refusal texts and the actions read them)."""

    now_us: int
    estimate: Estimate | None = None
    mode: FlightMode | None = None  # SET_MODE's (and LAND's, RETURN's) mode
    altitude_amsl_m: float = math.nan  # TAKEOFF: param7 (NaN: MIS_TAKEOFF_ALT above home)
    home_alt_amsl_m: float = math.nan
    position_ned_m: np.ndarray | None = None  # REPOSITION (NaN components: keep)
    yaw_rad: float = math.nan
    orbit: OrbitCommand | None = None  # ORBIT's parameters (None: all left out, as SET_MODE(Orbit))
    failsafe: FailsafeCheck | None = None  # the failsafe that tripped
    reason: str = ""  # AUTO_DISARM: which timer ran out (its STATUSTEXT)
    tilt_deg: float = math.nan  # worked out by Guard.LEVEL
    takeoff_alt_m: float = math.nan  # worked out by Guard.TAKEOFF_ALT: above home
    why: str = ""  # worked out by Guard.MODE_READY: what the mode lacks


# ====================================================================== conditions, guards, actions
class When(enum.Enum):
    """Conditions that choose between alternatives of one (state, trigger)."""

    IN_AIR = "the land detector's start-up guess says in the air (airborne_start, or rotors near hover)"
    SAME_MODE = "the mode asked for is the mode in force"
    TO_TAKEOFF = "the mode asked for is Takeoff"
    TO_ORBIT = "the mode asked for is Orbit"
    PLAN_FLOWN = "nothing is left of the mission to fly (none loaded, or completed)"


@enum.unique
class Guard(enum.Enum):
    """What a move needs; the value is the refusal text (COMMAND_ACK's reason, a STATUSTEXT),
    formatted with r = the `Request` and c = the commander."""

    ESTIMATE = "Arming denied: estimate not fresh"  # IMU, odometry, rotor speeds (also forced)
    IN_AIR_OK = "Arming denied: in air (force to arm)"  # airborne_start allows it unforced
    LEVEL = "Arming denied: tilt {r.tilt_deg:.0f} deg"  # FD_FAIL_R/P; not checked when forced
    ARMABLE_MODE = "Arming denied: {c.mode.display_name} mode"  # PX4: "mode prevents arming"
    STREAM = "Arming denied: no offboard setpoints"  # the mode in force needs the stream
    MODE_STREAM = "{r.mode.display_name} denied: stream setpoints first"  # the mode asked for needs it
    MODE_ESTIMATE = "{r.mode.display_name} denied: estimate not fresh"
    MODE_READY = "{r.mode.display_name} denied: {r.why}"  # Mission: a mission and a global position; Return: home
    HOME_ALT = "Takeoff denied: home altitude unknown"  # an AMSL altitude without a home altitude
    TAKEOFF_ALT = "Takeoff denied: altitude {r.takeoff_alt_m:.1f} m above home"  # must be > 0


class Action(enum.Enum):
    INITIALISE = "reference = the estimate (its velocity kept in the air)"
    ARM = "home here, auto-disarm timer, 'Armed' / 'Armed in air'; in the air control starts at the estimate"
    DISARM = "'Disarmed'"
    DISARM_IN_AIR = "'Disarmed in air (forced)' (WARNING)"
    AUTO_DISARM = "'Disarmed by landing' / 'Disarmed: no takeoff'"
    SET_MODE = "failsafe cleared (the operator took over), the mode entered: 'Mode: …'"
    TAKEOFF = "takeoff altitude (in the air also the point), failsafe cleared, Takeoff entered"
    REPOSITION = "Hold, flying to the point (and heading)"
    ORBIT = "the orbit resolved (fc/vehicle/orbit.py), failsafe cleared, Orbit entered: approach, then circle"
    FAILSAFE = "failsafe set, its configured mode entered: 'Offboard lost: switching to Hold' (a warning only: no mode)"
    START_CLIMB = "takeoff point above home, control starts at the estimate: 'Takeoff to 2.5 m'"
    START_CONTROL = "control starts at the estimate"
    LIFTED_OFF = "'Takeoff detected'"
    TAKEOFF_COMPLETE = "'Takeoff complete', Hold at the takeoff point"
    TOUCHDOWN = "'Landing detected', auto-disarm timer, reference = the estimate; a mission's land item is reached"
    START_MISSION = "control starts at the estimate, the mission flies from its current item: 'Mission started'"
    MISSION_DONE = "'Mission complete'; Hold at its last point, or Return if it ended with NAV_RETURN_TO_LAUNCH"


# ====================================================================== the transition table
@dataclass(frozen=True)
class Go:
    """A move: if every guard holds (in order; the first that fails refuses with its text), the
    state becomes `to` (None: unchanged) and the actions run (in order)."""

    to: State | None
    do: tuple[Action, ...] | Action
    needs: tuple[Guard, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.do, Action):  # (one action written without its tuple)
            object.__setattr__(self, "do", (self.do,))


@dataclass(frozen=True)
class Reply:
    """An answer without a move."""

    accepted: bool
    text: str


@dataclass(frozen=True)
class SameAs:
    """Handled as another trigger, with the same request."""

    trigger: Trigger


Outcome = Go | Reply | SameAs


@dataclass(frozen=True)
class Row:
    state: State
    trigger: Trigger
    when: When | None  # None: always (the last alternative)
    outcome: Outcome


def ok(text: str = "") -> Reply:
    return Reply(True, text)


def no(text: str) -> Reply:
    return Reply(False, text)


S, T, W, G, A = State, Trigger, When, Guard, Action
ANY = tuple(State)
DISARMED_STATES = (S.INIT, S.DISARMED, S.DISARMED_IN_AIR)
ARMED_STATES = (S.IDLE, S.LIFTOFF, S.FLYING)
ARMED_ON_GROUND = (S.IDLE, S.LIFTOFF)
NOT_FLYING = (*DISARMED_STATES, *ARMED_ON_GROUND)
# The arming checks (PX4's preflight checks, in this order), on the ground and in the air.
CHECKS = (G.ESTIMATE, G.LEVEL, G.ARMABLE_MODE, G.STREAM)
CHECKS_IN_AIR = (G.ESTIMATE, G.IN_AIR_OK, G.LEVEL, G.STREAM)
FORCED = (G.ESTIMATE, G.ARMABLE_MODE, G.STREAM)
FORCED_IN_AIR = (G.ESTIMATE, G.STREAM)
STAY = None
_ = None

# fmt: off
TRANSITIONS: tuple[tuple, ...] = (
    # state(s)          trigger(s)             when          outcome: Go(→ state, actions, guards) or an answer
    # -- start-up (the first step)
    (S.INIT,            T.INITIALISED,         W.IN_AIR,     Go(S.DISARMED_IN_AIR, A.INITIALISE)),
    (S.INIT,            T.INITIALISED,         _,            Go(S.DISARMED, A.INITIALISE)),
    # -- commands (each has a row in every state)
    (S.INIT,            T.ARM,                 W.IN_AIR,     Go(S.FLYING, (A.INITIALISE, A.ARM), CHECKS_IN_AIR)),
    (S.INIT,            T.ARM,                 _,            Go(S.IDLE, (A.INITIALISE, A.ARM), CHECKS)),
    (S.INIT,            T.ARM_FORCED,          W.IN_AIR,     Go(S.FLYING, (A.INITIALISE, A.ARM), FORCED_IN_AIR)),
    (S.INIT,            T.ARM_FORCED,          _,            Go(S.IDLE, (A.INITIALISE, A.ARM), FORCED)),
    (S.DISARMED,        T.ARM,                 _,            Go(S.IDLE, A.ARM, CHECKS)),
    (S.DISARMED,        T.ARM_FORCED,          _,            Go(S.IDLE, A.ARM, FORCED)),
    (S.DISARMED_IN_AIR, T.ARM,                 _,            Go(S.FLYING, A.ARM, CHECKS_IN_AIR)),
    (S.DISARMED_IN_AIR, T.ARM_FORCED,          _,            Go(S.FLYING, A.ARM, FORCED_IN_AIR)),
    (ARMED_STATES,      (T.ARM, T.ARM_FORCED), _,            ok("already armed")),
    (DISARMED_STATES,   T.DISARM,              _,            ok("already disarmed")),
    (DISARMED_STATES,   T.DISARM_FORCED,       _,            ok("already disarmed")),
    (ARMED_ON_GROUND,   T.DISARM,              _,            Go(S.DISARMED, A.DISARM)),
    (ARMED_ON_GROUND,   T.DISARM_FORCED,       _,            Go(S.DISARMED, A.DISARM)),
    (S.FLYING,          T.DISARM,              _,            no("Disarming denied: not landed")),
    (S.FLYING,          T.DISARM_FORCED,       _,            Go(S.DISARMED_IN_AIR, A.DISARM_IN_AIR)),
    (ANY,               T.SET_MODE,            W.SAME_MODE,  ok()),
    (ANY,               T.SET_MODE,            W.TO_TAKEOFF, SameAs(T.TAKEOFF)),
    (ANY,               T.SET_MODE,            W.TO_ORBIT,   SameAs(T.ORBIT)),  # with PX4's default orbit
    (DISARMED_STATES,   T.SET_MODE,            _,            Go(STAY, A.SET_MODE, (G.MODE_STREAM, G.MODE_READY))),
    (ARMED_STATES,      T.SET_MODE,            _,            Go(STAY, A.SET_MODE, (G.MODE_STREAM, G.MODE_ESTIMATE, G.MODE_READY))),
    (ANY,               T.LAND,                _,            SameAs(T.SET_MODE)),  # with mode = Land
    (ANY,               T.RETURN,              _,            SameAs(T.SET_MODE)),  # with mode = Return
    (ANY,               T.TAKEOFF,             _,            Go(STAY, A.TAKEOFF, (G.HOME_ALT, G.TAKEOFF_ALT))),
    (S.FLYING,          T.REPOSITION,          _,            Go(STAY, A.REPOSITION)),
    (NOT_FLYING,        T.REPOSITION,          _,            no("Reposition denied: not flying")),
    (S.FLYING,          T.ORBIT,               _,            Go(STAY, A.ORBIT)),
    (NOT_FLYING,        T.ORBIT,               _,            no("Orbit denied: not flying")),
    # -- detections (the step looks for them where they have a row)
    (ARMED_STATES,      T.OFFBOARD_LOST,       _,            Go(STAY, A.FAILSAFE)),
    (S.FLYING,          T.MANUAL_CONTROL_LOST, _,            Go(STAY, A.FAILSAFE)),
    (S.FLYING,          T.GEOFENCE_BREACH,     _,            Go(STAY, A.FAILSAFE)),
    (S.FLYING,          T.DATALINK_LOST,       _,            Go(STAY, A.FAILSAFE)),
    (S.FLYING,          T.POSITION_LOST,       _,            Go(STAY, A.FAILSAFE)),
    (ARMED_ON_GROUND,   T.MODE_CLIMBS,         _,            Go(S.FLYING, A.START_CLIMB)),
    (S.IDLE,            T.MODE_CONTROLS,       _,            Go(S.LIFTOFF, A.START_CONTROL)),
    (S.LIFTOFF,         T.MODE_IDLES,          _,            Go(S.IDLE, ())),
    (ARMED_ON_GROUND,   T.MODE_FLIES,          W.PLAN_FLOWN, ok("nothing left to fly")),
    (ARMED_ON_GROUND,   T.MODE_FLIES,          _,            Go(S.FLYING, A.START_MISSION)),
    (S.FLYING,          T.MISSION_DONE,        _,            Go(STAY, A.MISSION_DONE)),
    (S.LIFTOFF,         T.LIFTOFF_DETECTED,    _,            Go(S.FLYING, A.LIFTED_OFF)),
    (S.FLYING,          T.TAKEOFF_ALT_REACHED, _,            Go(STAY, A.TAKEOFF_COMPLETE)),
    (S.FLYING,          T.LANDING_DETECTED,    _,            Go(S.IDLE, A.TOUCHDOWN)),
    (S.DISARMED_IN_AIR, T.LANDING_DETECTED,    _,            Go(S.DISARMED, A.TOUCHDOWN)),
    (ARMED_ON_GROUND,   T.AUTO_DISARM,         _,            Go(S.DISARMED, A.AUTO_DISARM)),
)
# fmt: on


def _rows(transitions: tuple[tuple, ...]) -> dict[State, dict[Trigger, tuple[Row, ...]]]:
    """The table by state and trigger, alternatives in order; checks that every command has an
    unconditional last alternative in every state and that nothing follows one."""
    table: dict[State, dict[Trigger, list[Row]]] = {s: {} for s in State}
    for states, triggers, when, outcome in transitions:
        for s in states if isinstance(states, tuple) else (states,):
            for t in triggers if isinstance(triggers, tuple) else (triggers,):
                alts = table[s].setdefault(t, [])
                if alts and alts[-1].when is None:
                    raise ValueError(f"({s.name}, {t.name}): a row after the unconditional one")
                alts.append(Row(s, t, when, outcome))
    for s, by_trigger in table.items():
        for t, alts in by_trigger.items():
            if alts[-1].when is None:
                continue
            raise ValueError(f"({s.name}, {t.name}): no unconditional alternative")
        missing = [t.name for t in COMMANDS if t not in by_trigger]
        if missing:
            raise ValueError(f"{s.name}: no row for the commands {sorted(missing)}")
    return {s: {t: tuple(alts) for t, alts in by_trigger.items()} for s, by_trigger in table.items()}


ROWS = _rows(TRANSITIONS)
# The detections the step may fire in each state (a tuple: the step tests membership by identity).
DETECTIONS = {s: tuple(t for t in ROWS[s] if not t.is_command) for s in State}


# ====================================================================== the modes
class Guidance(enum.Enum):
    """How a mode generates the reference (Commander._configure_mode)."""

    HOLD = "brake to a stop and hold, or fly to the hold target (reposition, takeoff point)"
    CLIMB = "to the takeoff point, up at MPC_TKO_SPEED; ends at the takeoff altitude"
    DESCEND = "straight down at MPC_LAND_SPEED"
    OFFBOARD = "the offboard setpoint stream"
    ORBIT = "to the nearest point of the circle, then around it (fc/vehicle/orbit.py)"
    STICKS = "MANUAL_CONTROL's velocities, PX4's scaling; centred sticks brake and hold (fc/vehicle/sticks.py)"
    ALTITUDE = ("MANUAL_CONTROL's tilt (MPC_MAN_TILT_MAX), climb rate and yaw rate; the altitude held, the "
                "horizontal position free (fc/vehicle/sticks.py)")
    MISSION = "the mission's items, one leg at a time (fc/vehicle/navigator.py Mission)"
    RETURN = "climb, fly home, descend, land (fc/vehicle/navigator.py ReturnToLaunch)"


@dataclass(frozen=True)
class ModeSpec:
    """What a flight mode means to the state machine (PX4: a mode's requirements and behaviour)."""

    guidance: Guidance
    on_ground: Trigger = Trigger.MODE_IDLES  # what the step fires when armed on the ground in it
    needs_stream: bool = False  # entering and arming need a fresh offboard stream; its loss is a failsafe
    arms_on_ground: bool = True  # False: arming on the ground is refused (PX4: "mode prevents arming")
    in_air: LandedState = LandedState.IN_AIR  # EXTENDED_SYS_STATE while airborne
    needs_mission: bool = False  # entering needs a mission to fly and a global position
    needs_home: bool = False  # entering needs a home position


MODES: dict[FlightMode, ModeSpec] = {
    FlightMode.POSCTL: ModeSpec(Guidance.STICKS),
    FlightMode.ALTCTL: ModeSpec(Guidance.ALTITUDE),
    FlightMode.HOLD: ModeSpec(Guidance.HOLD),
    FlightMode.TAKEOFF: ModeSpec(Guidance.CLIMB, on_ground=Trigger.MODE_CLIMBS, in_air=LandedState.TAKEOFF),
    FlightMode.LAND: ModeSpec(Guidance.DESCEND, arms_on_ground=False, in_air=LandedState.LANDING),
    FlightMode.OFFBOARD: ModeSpec(Guidance.OFFBOARD, on_ground=Trigger.MODE_CONTROLS, needs_stream=True),
    FlightMode.ORBIT: ModeSpec(Guidance.ORBIT, arms_on_ground=False),  # entered only while flying
    FlightMode.MISSION: ModeSpec(Guidance.MISSION, on_ground=Trigger.MODE_FLIES, needs_mission=True),
    FlightMode.RTL: ModeSpec(Guidance.RETURN, arms_on_ground=False, needs_home=True),
}
assert set(MODES) == set(FlightMode), "every flight mode needs a row"


# ====================================================================== the tables in docs
_GROUPS = {ANY: "any", DISARMED_STATES: "disarmed (INIT, DISARMED, DISARMED_IN_AIR)",
           ARMED_STATES: "armed (IDLE, LIFTOFF, FLYING)", ARMED_ON_GROUND: "IDLE, LIFTOFF",
           NOT_FLYING: "any but FLYING"}


def _names(items) -> str:
    return ", ".join(i.name for i in (items if isinstance(items, tuple) else (items,)))


def _outcome(outcome: Outcome) -> tuple[str, str, str]:
    """(needs, → state, do) columns."""
    if isinstance(outcome, Reply):
        return "", f"{'accepted' if outcome.accepted else 'refused'}: \"{outcome.text}\"", ""
    if isinstance(outcome, SameAs):
        return "", f"as {outcome.trigger.name}", ""
    return _names(outcome.needs), "(stays)" if outcome.to is None else outcome.to.name, _names(outcome.do) or "—"


def markdown() -> str:
    """The transition table, the guards, conditions and actions it names and the mode table, as
    docs/commander.md shows them (tests/test_fc_commander_table.py checks the docs are current)."""
    lines = ["| state | trigger | when | needs | → | actions |", "|---|---|---|---|---|---|"]
    for states, triggers, when, outcome in TRANSITIONS:
        where = _GROUPS.get(states, _names(states)) if isinstance(states, tuple) else states.name
        needs, to, do = _outcome(outcome)
        lines.append(f"| {where} | {_names(triggers)} | {when.name if when else ''} | {needs} | {to} | {do} |")
    lines += ["", "| guard | refusal text (r = the request, c = the commander) |", "|---|---|"]
    lines += [f"| {g.name} | `{g.value}` |" for g in Guard]
    lines += ["", "| condition | holds when |", "|---|---|"] + [f"| {w.name} | {w.value} |" for w in When]
    lines += ["", "| action | does |", "|---|---|"] + [f"| {a.name} | {a.value} |" for a in Action]
    lines += ["", "| mode | guidance | armed on the ground | needs | arms on the ground | in the air |",
              "|---|---|---|---|---|---|"]
    for mode, spec in MODES.items():
        needs = [what for what, flag in (("the stream", spec.needs_stream), ("a mission", spec.needs_mission),
                                         ("home", spec.needs_home)) if flag]
        lines.append(f"| {mode.display_name} | {spec.guidance.name} | {spec.on_ground.name} | "
                     f"{', '.join(needs) or '—'} | {'yes' if spec.arms_on_ground else 'no'} | "
                     f"{spec.in_air.name} |")
    return "\n".join(lines) + "\n"
