"""The controller contract (fc/controllers/, docs/controllers.md): the paper's laws as its first
implementations with unchanged results, user controllers chosen as module:Class (the ones below,
defined in this file), the baselines (INDI, PX4 cascade) against their design, and the guard that
keeps a misbehaving controller's commands from the rotors.

Bounds come from each baseline's design: with its model cancelled, INDI's position error obeys
ë + 2ζω ė + ω² e = 0 (ω = INDI_POS_W, ζ = 1); PX4's position P + velocity PID (D on the measured
acceleration) gives (1 + K_d) e⁽³⁾ + K_v ë + (K_v K_p + K_i) ė + K_i K_p e = 0. A 1 m step is
flown and compared with that design response; the rest (inner loops, filters, the §4.1 model
errors) add a lag: the flown error may leave the design response by a tenth of the step plus
the design's largest error rate times that lag, τ = 2/FC_ATT_CF_W (the attitude command filter's
delay) for INDI and 1/MC_ROLL_P (the attitude loop's time constant) for PX4.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

# Only light imports at the top: the FC processes of the tests below import this module to find
# its controllers (module:Class), and must start within the test stack's 30 s.
from examples.pd_controller import PDController
from fc.params.spec import ParamSpec

HERE = "tests.test_controllers"
STEP_M = 1.0


# ------------------------------------------------------------------ controllers of this file
class FileController(PDController):
    """The documented example under another name, with one parameter more (a user's own)."""

    name = "file-controller"
    parameters = PDController.parameters + (
        ParamSpec("TST_FILE_GAIN", 1.0, "float", minimum=0.0, group="Test controller", description="unused"),)


class RaisingController(PDController):
    name = "raising"

    def step(self, inputs):
        raise RuntimeError("boom")


class BadAfter(PDController):
    """Flies as the example, then returns `bad()` from its `after`-th step on (its self-check,
    50 steps of a fresh instance, passes)."""

    after = 150
    name = "bad-after"

    def __init__(self, setup):
        super().__init__(setup)
        self.steps = 0

    def bad(self, good):
        return np.full(4, math.nan)

    def step(self, inputs):
        self.steps += 1
        good = super().step(inputs)
        return self.bad(good) if self.steps > self.after else good


class WrongLength(BadAfter):
    name = "wrong-length"

    def bad(self, good):
        return good[:3]


class Slow(BadAfter):
    name = "slow"

    def bad(self, good):
        time.sleep(0.004)
        return good


class BrokenInit(PDController):
    name = "broken-init"

    def __init__(self, setup):
        raise ValueError("no gains")


# ------------------------------------------------------------------ the paper's laws, unchanged
@pytest.mark.parametrize("name", ["intsmc", "vhg-ntsmc"])
def test_the_papers_laws_through_the_contract_fly_the_cascades_bits(name):
    from fc.controllers.registry import resolve
    from fc.quadrotor.cascade import Cascade
    from fc.quadrotor.cascade_config import CascadeConfig
    from ground.trajectories import Spiral
    from harness.inprocess import controller_step, fly

    through = fly(Spiral(), name, 0.4, initial_error_m=(-2, -2, -2))
    direct = fly(Spiral(), CascadeConfig.preset(name), 0.4, initial_error_m=(-2, -2, -2))
    assert np.array_equal(np.array(through.rotor_cmd), np.array(direct.rotor_cmd))
    assert isinstance(controller_step(name), Cascade)  # compiled: the FC's fast path runs it
    choice = resolve(name)
    assert choice.cls.compiled and choice.code == (0 if name == "intsmc" else 1)


# ------------------------------------------------------------------ the baselines, compiled
@pytest.mark.parametrize("spec", ["indi", "pid"])
def test_each_baselines_compiled_step_flies_its_python_classes_bits(spec):
    """The FC flies a baseline as one fused kernel (fc/controllers/compiled.py); its Python class,
    inside the guard, is the library path it replaces. The spiral from a 2 m initial error (the
    position limits, the tilt limit and the transient all taken) both ways: the same rotor
    commands and the same logged signals, bit for bit, every step (NaN where neither writes)."""
    from fc.controllers.compiled import CompiledStep
    from ground.trajectories import Spiral
    from harness.inprocess import controller_step, fly

    compiled, library = (fly(Spiral(), spec, 2.0, initial_error_m=(-2, -2, -2), record_signals=True, library=lib)
                         for lib in (False, True))
    assert compiled.crashed_at_s is None and len(compiled.rotor_cmd) == 1000
    assert np.array_equal(np.array(compiled.rotor_cmd), np.array(library.rotor_cmd))
    assert np.array_equal(np.array(compiled.signals), np.array(library.signals), equal_nan=True)
    step = controller_step(spec)
    assert isinstance(step, CompiledStep) and step.kernel_code == (1 if spec == "indi" else 2)
    assert step.nonfinite_steps == 0


# ------------------------------------------------------------------ selection and parameters
def test_a_user_controller_is_found_by_module_and_class_and_registers_its_parameters():
    from fc.controllers.registry import parameter_table, resolve
    from fc.params.table import PARAMETERS

    choice = resolve(f"{HERE}:FileController")
    assert choice.cls.__qualname__ == "FileController" and not choice.builtin and choice.code == 4
    table = parameter_table(FileController)
    # Built-in parameters keep their indices; the controllers' come after, the user's last.
    assert table.names[:len(PARAMETERS)] == tuple(s.name for s in PARAMETERS)
    assert table.names[-3:] == ("PD_POS_W", "PD_ATT_W", "TST_FILE_GAIN")
    assert {"INDI_ATT_W", "MPC_XY_VEL_P_ACC", "MC_ROLLRATE_P"} <= set(table.names)
    assert dict(table.specs[table.names.index("FC_CONTROLLER")].choices)[4] == "user controller file-controller"
    for bad, message in (("nosuchmodule:X", "cannot import"), (f"{HERE}:Missing", "has no Missing"),
                         (f"{HERE}:HERE", "not a fc.controllers.Controller"), ("pidd", "unknown controller"),
                         ("fc.controllers.interface:Controller", "does not implement")):
        with pytest.raises(ValueError, match=message):
            resolve(bad)

    class Clash(PDController):
        parameters = (ParamSpec("MC_ROLL_P", 1.0, "float", group="x"),)

    with pytest.raises(ValueError, match="defined twice"):
        parameter_table(Clash)


# ------------------------------------------------------------------ the guard
def _hover_inputs():
    from fc.state import Estimate, Reference
    from sitl_common.airframe import BEBOP2

    est = Estimate(position_ned_m=np.array([0.0, 0.0, -2.0]), specific_force_body_m_s2=np.array([0.0, 0.0, -9.81]),
                   rotor_speed_rad_s=np.full(4, BEBOP2.hover_rotor_speed_rad_s))
    return est, Reference(position_ned_m=np.array([0.0, 0.0, -2.0]))


def _guard(cls, budget_s=0.002, overruns=5):
    from fc.controllers.guard import GuardedController
    from fc.controllers.interface import ControllerSetup
    from fc.controllers.registry import parameter_table
    from fc.params.store import ParameterStore
    from fc.quadrotor.cascade import DIAGNOSTICS, Cascade
    from sitl_common.airframe import BEBOP2
    from sitl_common.records import Bus

    params = ParameterStore(parameter_table(cls))
    signals = Bus(DIAGNOSTICS, np.zeros(DIAGNOSTICS.slots))
    cascade = Cascade(params.to_cascade_config(), BEBOP2, 0.002, diagnostics=signals.values)
    setup = ControllerSetup(BEBOP2, 0.002, cascade.model, params.snapshot(), signals)
    said = []
    guard = GuardedController.build(cls, setup, lambda: cascade, lambda level, text: said.append((level, text)),
                                    budget_s, overruns)
    return guard, setup, said, signals


@pytest.mark.parametrize("cls, reason", [(BadAfter, "non-finite"), (WrongLength, "3 rotor commands"),
                                         (Slow, "overran its 2 ms step budget 5 steps in a row")])
def test_a_controller_going_bad_in_flight_is_replaced_by_intsmc_before_its_command_reaches_the_rotors(cls, reason):
    guard, setup, said, signals = _guard(cls)
    est, ref = _hover_inputs()
    controls = []
    for k in range(cls.after + 12):
        est.time_us = k * 2000
        guard.step(est, ref)
        controls.append(guard.controls.copy())
    assert guard.failed and reason in guard.failure
    assert said == [("critical", f"controller {cls.name} {guard.failure}: INTSMC flies the rest of the flight")]
    commands = np.array(controls)
    assert np.all(np.isfinite(commands)) and np.all((commands >= 0) & (commands <= 1))
    # From the failing step on, the commands are INTSMC's (its diagnostics filled: s of Eq. (3)).
    assert np.all(np.isfinite(signals.view("inner.s")))
    if cls is not Slow:  # (the slow one's overrunning steps still flew: its commands were sound)
        assert guard.controller.steps == cls.after + 1 and guard.steps == cls.after


def test_a_controller_failing_its_self_check_is_named_with_the_reason():
    from fc.controllers.guard import self_check

    _, setup, _, _ = _guard(PDController)
    est, _ = _hover_inputs()
    assert self_check(PDController, setup, est, 0.02) is None
    assert self_check(RaisingController, setup, est, 0.02) == "raised RuntimeError: boom"
    assert "non-finite" in self_check(type("Early", (BadAfter,), {"after": 10}), setup, est, 0.02)
    assert "over the 1e-06 ms budget" in self_check(PDController, setup, est, 1e-9)
    guard, *_ = _guard(BrokenInit)
    assert guard.failed and guard.construction_error == "raised ValueError when built: no gains"


# ------------------------------------------------------------------ baselines against their design
def _design_step(spec: str, t: np.ndarray) -> np.ndarray:
    """The position error of a 1 m step in the design model (module docstring)."""
    from scipy.linalg import expm

    from fc.controllers.registry import parameter_table

    p = {s.name: s.default for s in parameter_table()}
    if spec == "indi":
        w = p["INDI_POS_W"]
        return STEP_M * (1 + w * t) * np.exp(-w * t)
    kp, kv, ki, kd = p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
    # x = [e, ė, ë]; from rest at e = 1 m the integrator is empty, so ë(0) = −K_v K_p e(0) / (1 + K_d).
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki * kp, -(kv * kp + ki), -kv]])
    a[2] /= 1.0 + kd
    x0 = np.array([STEP_M, 0.0, -kv * kp * STEP_M / (1.0 + kd)])
    return np.array([(expm(a * ti) @ x0)[0] for ti in t])


def _check_designed_step(spec: str, t: np.ndarray, e: np.ndarray) -> None:
    """The step axis within the lag tolerance of its design (module docstring), the others
    hovering within a tenth of the step."""
    from fc.controllers.registry import parameter_table

    p = {s.name: s.default for s in parameter_table()}
    lag_s = 2.0 / p["FC_ATT_CF_W"] if spec == "indi" else 1.0 / p["MC_ROLL_P"]
    design = _design_step(spec, t)
    tolerance = 0.1 * STEP_M + lag_s * np.max(np.abs(np.gradient(design, t)))
    assert np.max(np.abs(e[:, 0] - design)) < tolerance
    assert np.max(np.abs(e[:, 1:])) < 0.1 * STEP_M


# (The bound on wall time is for a loaded 2-core machine, not a claim about speed: docs/benchmarks.md.)
SLOW = pytest.mark.timeout(900)


@SLOW
@pytest.mark.parametrize("spec", ["indi", "pid"])
def test_each_baseline_holds_hover_and_follows_its_designed_step(spec):
    from ground.trajectories import Hover
    from harness.inprocess import fly

    trace = fly(Hover(), spec, 4.0, initial_error_m=(STEP_M, 0.0, 0.0))
    assert trace.crashed_at_s is None
    _check_designed_step(spec, np.array(trace.time_s), np.array(trace.position_error_m))


# ------------------------------------------------------------------ through the MAVLink stack
@pytest.fixture(scope="module")
def stack_runs(tmp_path_factory):
    """The step scenario through plant + FC + ground over MAVLink: the two baselines, this file's
    controller chosen as module:Class, and one that goes bad in flight."""
    from tests.support.processes import REPO

    base = tmp_path_factory.mktemp("controllers")
    scenario = REPO / "tests" / "scenarios" / "baselines_step.toml"
    specs = ("indi", "pid", f"{HERE}:FileController", f"{HERE}:BadAfter")
    # (`all`: the scenario file lists the four; two stacks at a time)
    result = subprocess.run([sys.executable, "-m", "ground", "scenario", str(scenario), "--log-dir", str(base),
                             "--run-name", "runs", "--quiet", "--spin", "0", "--no-figures", "--jobs", "2",
                             "--param", "CTRL_BUDGET=0"], cwd=REPO, capture_output=True, text=True, timeout=850)
    assert result.returncode == 0, result.stderr + result.stdout
    return {spec: base / "runs" / spec.replace(":", ".") for spec in specs}


@SLOW
@pytest.mark.parametrize("spec", ["indi", "pid"])
def test_each_baseline_flies_its_designed_step_over_mavlink(stack_runs, spec):
    from sitl_common.mcap_log import read_topic

    from ground.metrics import load_run

    d = load_run(stack_runs[spec])
    e = d.position - d.ref_p
    assert not d.crashed.any()
    _check_designed_step(spec, d.t, e)
    texts = [m["message"] for _, m in read_topic(stack_runs[spec] / "fc.mcap", "/fc/log")]
    assert not any("INTSMC flies" in x for x in texts)


@SLOW
def test_a_user_controller_from_a_test_file_flies_over_mavlink_and_logs_its_diagnostics(stack_runs):
    from sitl_common.mcap_log import read_topic

    run = stack_runs[f"{HERE}:FileController"]
    results = json.loads((run / "results.json").read_text())
    assert results["crashed"] is False and results["controller"] == f"{HERE}:FileController"
    rows = [m for _, m in read_topic(run / "fc.mcap", "/fc/controller")]
    assert len(rows) > 900 and rows[-1]["controller"]["thrust_n"] > 0  # every controlled step
    # SMC-only signals do not apply: null in the results, not a made-up zero.
    assert results["residual_perturbation"]["max_eps_inner_pqr"] is None


@SLOW
def test_a_controller_going_bad_over_mavlink_is_replaced_and_the_vehicle_flies_on(stack_runs):
    from sitl_common.mcap_log import read_topic

    run = stack_runs[f"{HERE}:BadAfter"]
    results = json.loads((run / "results.json").read_text())
    assert results["crashed"] is False
    log = [m for _, m in read_topic(run / "fc.mcap", "/fc/log")]
    critical = [m for m in log if m["level"] == 5]
    assert len(critical) == 1 and "bad-after returned a non-finite rotor command" in critical[0]["message"]
    control = [m for _, m in read_topic(run / "fc.mcap", "/fc/control")]
    assert all(np.all(np.isfinite(m["allocation"]["rotor_speed"])) for m in control)


@SLOW
def test_arming_is_refused_with_a_controller_failing_its_self_check_and_switching_while_armed(tmp_path):
    from fc.params.wire import bytewise_int
    from sitl_common.mavlink_io import mavlink
    from tests.support.processes import IN_AIR_2M, Stack

    with Stack(tmp_path, plant_args=IN_AIR_2M, fc_args=("--script-hold", "--controller", f"{HERE}:RaisingController")) as stack:
        g = stack.gcs
        g.advance(0.1)
        mark = g.mark()
        ack = g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)  # even forced
        assert ack.result == mavlink.MAV_RESULT_DENIED
        g.advance(0.05)
        assert any("fails its self-check: raised RuntimeError: boom" in x for x in g.texts(mark))
        # INTSMC instead, while disarmed: accepted, and it arms.
        assert bytewise_int(g.param_set("FC_CONTROLLER", 0, mavlink.MAV_PARAM_TYPE_INT32).param_value) == 0
        g.advance(0.05)
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).result == mavlink.MAV_RESULT_ACCEPTED  # (in the air)
        g.advance(0.1)
        mark = g.mark()
        echo = g.param_set("FC_CONTROLLER", 3, mavlink.MAV_PARAM_TYPE_INT32)
        g.advance(0.05)
        assert bytewise_int(echo.param_value) == 0  # refused: the value stays
        assert any("switching controller while armed is refused" in x for x in g.texts(mark))



def _attitude_setpoints(t_s: float) -> tuple[int, float, float, float]:
    """Position control, then an 8° roll with the thrust that holds the weight (mode 1), then
    Altitude mode at −6° pitch (mode 2), then position control again."""
    from fc.state import ATTITUDE_MODE_ALTITUDE, ATTITUDE_MODE_ATTITUDE, ATTITUDE_MODE_POSITION

    if 0.5 <= t_s < 1.2:
        return ATTITUDE_MODE_ATTITUDE, math.radians(8.0), 0.0, 9.81 / math.cos(math.radians(8.0))
    if 1.2 <= t_s < 1.9:
        return ATTITUDE_MODE_ALTITUDE, 0.0, math.radians(-6.0), math.nan
    return ATTITUDE_MODE_POSITION, 0.0, 0.0, 0.0


@pytest.mark.parametrize("spec", ["indi", "pid"])
def test_each_baseline_flies_attitude_setpoints_and_its_compiled_step_keeps_the_bits(spec):
    """Offboard attitude setpoints and Altitude mode reach a baseline's attitude loop as they reach
    the cascade's (`setpoint_acceleration_kernel`): the commanded roll, then pitch, is held
    within 3° (ATTITUDE_TOL of tests/test_fc_guidance.py) in the last 0.3 s of each, the other
    axis level; and the fused kernel gives its Python classes' bits through every mode change."""
    from ground.trajectories import Spiral
    from harness.inprocess import fly

    compiled, library = (fly(Spiral(), spec, 2.4, record_signals=True, library=lib, attitude=_attitude_setpoints)
                         for lib in (False, True))
    assert compiled.crashed_at_s is None
    assert np.array_equal(np.array(compiled.rotor_cmd), np.array(library.rotor_cmd))
    assert np.array_equal(np.array(compiled.signals), np.array(library.signals), equal_nan=True)
    t, euler = np.array(compiled.time_s), np.degrees(np.array(compiled.euler_rad))
    rolled, pitched = (t >= 0.9) & (t < 1.2), (t >= 1.6) & (t < 1.9)
    assert np.abs(euler[rolled, 0] - 8.0).max() < 3.0 and np.abs(euler[rolled, 1]).max() < 3.0
    assert np.abs(euler[pitched, 1] + 6.0).max() < 3.0 and np.abs(euler[pitched, 0]).max() < 3.0
