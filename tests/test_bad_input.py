"""Bad input everywhere (issue 10, item 7; docs/security.md, "Bad input"): a property-based test
(hypothesis) sends generated invalid messages to a running FC and plant (real processes, real
UDP, lockstep with the clock held by a scripted session, the vehicle armed in Offboard at 2 m)
and reads their state back after each: the parameter it touched, the mode and arming, the
rotors' effectiveness μ, the session's horizon, the mission; at the end the FC's log shows the
reference never left the valid setpoint. Every invalid message must be refused (COMMAND_ACK not
ACCEPTED, the parameter's old value echoed, a STATUSTEXT) and change nothing.

What is invalid is decided here, from the MAVLink definitions and the parameter table's data,
not by asking the product: an infinite command parameter (NaN means "unset", ±inf nothing), a
latitude beyond ±90°, a parameter value outside its table range or of the wrong param_type, a
mode PX4 does not have, a setpoint whose every field is NaN (invalid whatever its type_mask) or
in a frame MAVLink does not define. Every command of fc/vehicle/command_args.COMMAND_ARGS (and
the plant's simulation commands) is fuzzed: a handler added there is fuzzed with it.

Determinism and time: derandomized (the same examples in every run), a bounded number of
examples, no per-example deadline (a loaded machine answers slower; every wait has a timeout),
no shrinking (the first failing example is reported as it came).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from fc.params.table import PARAMETERS
from fc.vehicle.command_args import COMMAND_ARGS
from ground.link import param_name
from sitl_common.mavlink_io import mavlink
from sitl_common.mcap_log import LogFile
from sitl_common.sim_protocol import (
    FC_CMD_SCRIPT_HOLD,
    FC_COMPONENT_ID,
    PLANT_COMPONENT_ID,
    SIM_CMD_GUST,
    SIM_CMD_ROTOR_EFFECTIVENESS,
    SIM_CMD_SENSOR_FAULT,
    SIM_CMD_WIND,
    SYSTEM_ID,
)
from tests.support.processes import IN_AIR_2M, Stack

EXAMPLES = 120
FORCE = 21196
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = 6 << 16
STEP_S = 0.01  # FC time let pass after each example (the baseline setpoint keeps applying)
SIM_PARAMS = ("SIM_MOT1_EFF", "SIM_MOT2_EFF", "SIM_MOT3_EFF", "SIM_MOT4_EFF", "SIM_WIND_N", "SIM_WIND_E", "SIM_WIND_D")
PLANT_COMMANDS = (SIM_CMD_ROTOR_EFFECTIVENESS, SIM_CMD_WIND, SIM_CMD_GUST, mavlink.MAV_CMD_INJECT_FAILURE,
                  SIM_CMD_SENSOR_FAULT)
# The failure units the plant simulates (plant_sitl/sensors/faults.py, and the motors): any other
# unit is refused.
SIMULATED_UNITS = (0, 1, 2, 3, 4, 6, 101)
FC_COMMANDS = tuple(sorted(COMMAND_ARGS))
PARAM_TYPES = tuple(range(0, 12)) + (200,)  # MAV_PARAM_TYPE 1..10, and values no type has


@dataclass(frozen=True)
class Case:
    kind: str  # "param" | "sim_param" | "command" | "set_mode" | "setpoint" | "mission"
    message: mavlink.MAVLink_message
    what: str

    def __repr__(self) -> str:
        return f"{self.what}: {self.message.to_dict()}"


# ------------------------------------------------------------------------------ generators

def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def f32(low: float, high: float) -> st.SearchStrategy[float]:
    """Floats in [low, high] as they travel (float32); the bounds here survive the rounding."""
    return st.floats(low, high).map(_float32)


NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)


@st.composite
def param_sets(draw) -> Case:
    spec = draw(st.sampled_from(PARAMETERS))
    own_type = spec.mav_param_type
    choices = [v for v, _ in spec.choices]
    families = ["non-finite", "wrong type"]
    if spec.minimum is not None:
        families.append("below")
    if spec.maximum is not None:
        families.append("above")
    if spec.kind == "int":
        families.append("fraction")
    if choices:
        families.append("not a choice")
    family = draw(st.sampled_from(families))
    param_type = own_type
    if family == "non-finite":
        value = draw(NON_FINITE)
        if spec.kind == "int":  # (an int's bytes can never be non-finite: a C-cast float is meant)
            param_type = mavlink.MAV_PARAM_TYPE_REAL32
    elif family == "wrong type":
        allowed = {own_type} | ({mavlink.MAV_PARAM_TYPE_REAL32} if spec.kind == "int" else set())
        param_type = draw(st.sampled_from([t for t in PARAM_TYPES if t not in allowed]))
        value = float(spec.default) if spec.kind == "float" else _bytewise(int(spec.default))
    elif family in ("below", "above"):
        bound = spec.minimum if family == "below" else spec.maximum
        step = draw(st.floats(0.5, 1e6)) * max(1.0, abs(bound))
        number = bound - step if family == "below" else bound + step
        number = math.copysign(min(abs(number), 3e38), number)  # (inside float32)
        if spec.kind == "int":  # (the next integer outside)
            number = float(math.floor(number) if family == "below" else math.ceil(number))
            value, param_type = (_bytewise(int(number)), own_type) if abs(number) < 2**22 else (number, mavlink.MAV_PARAM_TYPE_REAL32)
        else:
            value = _float32(number)
    elif family == "fraction":
        value, param_type = float(spec.default) + 0.5, mavlink.MAV_PARAM_TYPE_REAL32
    else:
        bad = draw(st.integers(-(2**22), 2**22 - 1).filter(lambda v: v not in choices))
        value = _bytewise(bad)
    return Case("param", mavlink.MAVLink_param_set_message(SYSTEM_ID, FC_COMPONENT_ID, spec.name.encode(), value,
                                                           param_type), f"{spec.name} {family}")


def _bytewise(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


@st.composite
def sim_param_sets(draw) -> Case:
    name = draw(st.sampled_from(SIM_PARAMS))
    family = draw(st.sampled_from(["non-finite", "range", "type"]))
    param_type = mavlink.MAV_PARAM_TYPE_REAL32
    if family == "non-finite":
        value = draw(NON_FINITE)
    elif family == "range":
        value = draw(f32(1.0001, 1e30) if "MOT" in name else f32(50.01, 1e30))
        value = -value if draw(st.booleans()) and "WIND" in name else value
        if "MOT" in name and draw(st.booleans()):
            value = -draw(f32(1e-3, 1e30))
    else:  # the rotor's μ = 1 sent as an INT32's bytes (~0 as a float: would stop the rotor)
        value, param_type = _bytewise(1), draw(st.sampled_from([t for t in PARAM_TYPES if t != mavlink.MAV_PARAM_TYPE_REAL32]))
    return Case("sim_param", mavlink.MAVLink_param_set_message(SYSTEM_ID, PLANT_COMPONENT_ID, name.encode(), value,
                                                               param_type), f"{name} {family}")


@st.composite
def commands(draw) -> Case:
    """A handled command with one infinite parameter, or a value its MAVLink definition rules
    out; as COMMAND_LONG or COMMAND_INT."""
    command = draw(st.sampled_from(FC_COMMANDS + PLANT_COMMANDS))
    params = draw(st.lists(f32(-1e3, 1e3) | st.just(math.nan), min_size=7, max_size=7))
    as_int = draw(st.booleans())
    specific = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (0, st.floats(width=32).filter(lambda v: v not in (0.0, 1.0))),
        FC_CMD_SCRIPT_HOLD: (0, st.floats(width=32).filter(lambda v: v not in (0.0, 1.0))),
        mavlink.MAV_CMD_DO_SET_MODE: (0, st.integers(0, 255).filter(lambda v: not v & CUSTOM).map(float)),
        mavlink.MAV_CMD_DO_REPOSITION: (4, f32(90.001, 1e6)),
        mavlink.MAV_CMD_NAV_TAKEOFF: (4, f32(90.001, 1e6)),
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: (1, f32(-1e9, -1.001) | f32(-0.999, -1e-3)),
        SIM_CMD_ROTOR_EFFECTIVENESS: (1, f32(1.001, 1e30) | f32(-1e30, -1e-3) | st.just(math.nan)),
        SIM_CMD_WIND: (0, f32(50.01, 1e30)),
        SIM_CMD_GUST: (0, st.integers(4, 1000).map(float)),
        mavlink.MAV_CMD_INJECT_FAILURE: (0, st.integers(0, 300).filter(lambda v: v not in SIMULATED_UNITS).map(float)),
        SIM_CMD_SENSOR_FAULT: (0, st.integers(0, 300).filter(lambda v: v not in SIMULATED_UNITS).map(float)),
    }
    if command in specific and draw(st.booleans()):
        index, strategy = specific[command]
        params[index] = draw(strategy)
        what = f"param{index + 1} out of its definition"
        if as_int and index in (4, 5):  # a latitude > 90° as the int32 of 1e-7 degrees it travels as
            params[index] = float(min(round(params[index] * 1e7), 2**31 - 2))
    else:
        index = draw(st.sampled_from([0, 1, 2, 3, 6] if as_int else list(range(7))))
        params[index] = draw(st.sampled_from([math.inf, -math.inf]))
        what = f"param{index + 1} infinite"
    component = PLANT_COMPONENT_ID if command in PLANT_COMMANDS and draw(st.booleans()) else FC_COMPONENT_ID
    if as_int:
        x, y = (int(v) if math.isfinite(v) else 0x7FFFFFFF for v in params[4:6])
        msg = mavlink.MAVLink_command_int_message(SYSTEM_ID, component, mavlink.MAV_FRAME_GLOBAL, command, 0, 0,
                                                  *params[:4], x, y, params[6])
    else:
        msg = mavlink.MAVLink_command_long_message(SYSTEM_ID, component, command, 0, *params)
    return Case("command", msg, f"{'COMMAND_INT' if as_int else 'COMMAND_LONG'} {command} {what}")


@st.composite
def set_modes(draw) -> Case:
    if draw(st.booleans()):
        base, custom = draw(st.integers(0, 255).filter(lambda v: not v & CUSTOM)), OFFBOARD + (3 << 16)
        what = "no custom-mode flag"
    else:  # PX4's main modes are 1..8 (px4_custom_mode.h); 0 and 9..255 are none
        main = draw(st.sampled_from([0, *range(9, 256)]))
        base, custom = CUSTOM, (main << 16) | (draw(st.integers(0, 255)) << 24)
        what = f"main mode {main}"
    return Case("set_mode", mavlink.MAVLink_set_mode_message(SYSTEM_ID, base, custom), f"SET_MODE {what}")


@st.composite
def setpoints(draw, far: tuple[float, float, float]) -> Case:
    """Invalid whatever the type_mask: every field NaN (or ±inf); or far away in a frame MAVLink
    does not define."""
    mask = draw(st.integers(0, 0xFFFF))
    if draw(st.booleans()):
        fill = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        fields = [fill] * 11
        frame, what = mavlink.MAV_FRAME_LOCAL_NED, f"mask {mask:#06x}, every field {fill}"
    else:
        fields = [*far, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        frame = draw(st.integers(26, 255))  # (MAV_FRAME's values end at 25)
        what = f"mask {mask:#06x}, frame {frame}"
    return Case("setpoint", mavlink.MAVLink_set_position_target_local_ned_message(
        0, SYSTEM_ID, FC_COMPONENT_ID, frame, mask, *fields), what)


@st.composite
def missions(draw) -> Case:
    if draw(st.booleans()):
        mission_type = draw(st.integers(4, 254))  # (MAV_MISSION_TYPE: 0..2, 255 = all)
        msg = mavlink.MAVLink_mission_count_message(SYSTEM_ID, FC_COMPONENT_ID, draw(st.integers(1, 65535)), mission_type)
        return Case("mission", msg, f"MISSION_COUNT of type {mission_type}")
    params = draw(st.lists(ANY_FLOAT, min_size=4, max_size=4))
    msg = mavlink.MAVLink_mission_item_int_message(
        SYSTEM_ID, FC_COMPONENT_ID, draw(st.integers(0, 65535)), draw(st.integers(0, 255)),
        draw(st.integers(0, 65535)), 0, 1, *params, draw(st.integers(-(2**31), 2**31 - 1)),
        draw(st.integers(-(2**31), 2**31 - 1)), draw(ANY_FLOAT), 0)
    return Case("mission", msg, "unsolicited MISSION_ITEM_INT")


# ------------------------------------------------------------------------------ the live check

class LiveStack:
    """The stack under test and what is known about its state."""

    def __init__(self, stack: Stack) -> None:
        self.stack = stack
        self.g = g = stack.gcs
        g.advance(0.2)
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE).result == mavlink.MAV_RESULT_ACCEPTED
        g.advance(0.3)
        self.target = (0.0, 0.0, -2.0)
        self._baseline()
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
        self.advance()
        self.applied_from_ms = g.horizon_ms
        self.advance()
        self.mode = self.heartbeat()
        assert self.mode == (OFFBOARD, True), self.mode
        self.params = {s.name: self.param(s.name) for s in PARAMETERS}
        self.sim = {name: self.param(name, PLANT_COMPONENT_ID) for name in SIM_PARAMS}

    def _baseline(self) -> None:
        """The valid setpoint (a full state at rest at the hover point: the reference is exactly
        it), applying at the next step (in a scripted session time_boot_ms is when it applies)."""
        g = self.g
        g.send(mavlink.MAVLink_set_position_target_local_ned_message(
            max(g.horizon_ms, 0) + 1, SYSTEM_ID, FC_COMPONENT_ID, mavlink.MAV_FRAME_LOCAL_NED, 0,
            *self.target, 0, 0, 0, 0, 0, 0, 0, 0))

    def advance(self) -> None:
        self._baseline()
        self.g.advance(STEP_S)

    def heartbeat(self) -> tuple[int, bool]:
        """(custom_mode, armed) now: a HEARTBEAT asked for (REQUEST_MESSAGE), not waited for."""
        g = self.g
        cursor = g.mark()
        assert g.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 0).result == mavlink.MAV_RESULT_ACCEPTED
        hb = g.wait_for("HEARTBEAT", 3.0, since=cursor, component=FC_COMPONENT_ID)
        return hb.custom_mode, bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def param(self, name: str, component: int = FC_COMPONENT_ID) -> float:
        return self.g.param_read(name, component, timeout_s=3.0).param_value

    def check(self, case: Case) -> None:
        g = self.g
        cursor = g.mark()
        g.send(case.message)
        if case.kind in ("param", "sim_param"):
            name = param_name(case.message)
            component = FC_COMPONENT_ID if case.kind == "param" else PLANT_COMPONENT_ID
            known = self.params if case.kind == "param" else self.sim
            echo = g.wait_for("PARAM_VALUE", 3.0, lambda m: param_name(m) == name, since=cursor, component=component,
                              what=f"the echo of {case.what}")
            assert echo.param_value == known[name] or (math.isnan(echo.param_value) and math.isnan(known[name])), case
            assert self.param(name, component) == known[name], case
        elif case.kind == "command":
            command = case.message.command
            ack = g.wait_for("COMMAND_ACK", 3.0, lambda a: a.command == command, since=cursor,
                             what=f"the COMMAND_ACK of {case.what}")
            assert ack.result in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED), (case, ack)
            if command in PLANT_COMMANDS:
                assert {n: self.param(n, PLANT_COMPONENT_ID) for n in SIM_PARAMS} == self.sim, case
        elif case.kind == "mission":
            reply = g.wait_for("MISSION_ACK", 3.0, since=cursor, what=f"the MISSION_ACK of {case.what}") \
                if case.message.get_type() == "MISSION_COUNT" else None
            assert reply is None or reply.type != mavlink.MAV_MISSION_ACCEPTED, case
            cursor = g.mark()
            g.send(mavlink.MAVLink_mission_request_list_message(SYSTEM_ID, FC_COMPONENT_ID, 0))
            assert g.wait_for("MISSION_COUNT", 3.0, since=cursor).count == 0, case
        self.advance()  # (then the HEARTBEAT asked for is of a step after the message)
        assert self.heartbeat() == self.mode, case  # mode and arming kept (SET_MODE, setpoints, …)
        assert g.fc_time_ms <= g.horizon_ms, case  # no refused hold moved the clock on


@pytest.mark.timeout(300)
def test_every_invalid_message_is_refused_and_changes_nothing(tmp_path):
    with Stack(tmp_path / "stack", plant_args=IN_AIR_2M, fc_args=("--script-hold",)) as stack:
        live = LiveStack(stack)
        far = (live.target[0] + 50.0, live.target[1] - 50.0, live.target[2] - 20.0)
        cases = st.one_of(param_sets(), sim_param_sets(), commands(), set_modes(), setpoints(far), missions())

        # No shrinking: each example costs round trips to live processes, and the first failing
        # one is reported as it is (the assertion names the case).
        @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                  phases=(Phase.explicit, Phase.generate), report_multiple_bugs=False,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
        @given(case=cases)
        def refused_and_nothing_changed(case: Case) -> None:
            live.check(case)

        refused_and_nothing_changed()
        # Everything the FC holds is as it was: every parameter, the plant's, mode and arming.
        assert {s.name: live.param(s.name) for s in PARAMETERS} == live.params
        assert {n: live.param(n, PLANT_COMPONENT_ID) for n in SIM_PARAMS} == live.sim
        assert live.heartbeat() == live.mode
        texts = " | ".join(stack.gcs.texts())
        for refusal in ("refused", "must be", "unknown PX4 mode", "denied"):
            assert refusal in texts, (refusal, texts[-2000:])
        assert stack.fc.alive() and stack.plant.proc.poll() is None
        end_ms = stack.gcs.horizon_ms
        log_path = stack.fc.log_path
        assert stack.fc.terminate() == 128 + 15  # (SIGTERM: the log closed)
    control = LogFile(log_path).table("/fc/control")
    t_ms = control.t_ns // 1_000_000
    reference = control.get("reference.position_ned_m", 3)[(t_ms >= live.applied_from_ms) & (t_ms <= end_ms)]
    assert len(reference) > EXAMPLES
    # The reference is the valid setpoint's at every step (float32 in the log): no invalid setpoint
    # ever applied.
    np.testing.assert_allclose(reference, np.tile(np.float32(live.target), (len(reference), 1)), atol=1e-6)
