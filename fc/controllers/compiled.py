"""The built-in controllers the FC runs compiled, and what they share with the guarded ones.

Every built-in law has one fused kernel with one signature, `kernel(est, ref, io, diag, mem, c)`:
the estimate's and reference's vectors, where their fields sit (`io`, the cascade's `_IO`), the
FC's diagnostics bus of the paper's symbols (`diag`, written in place), the law's state and
scratch (`mem`) and its constants (`c`), each a flat float64 vector described by a
`sitl_common.records.Record` of the law's module. `KERNELS` numbers them; the FC's compiled
steady step (fc/fast_step.py) dispatches on that number, its Python step calls the same kernel
through `step`, so both share one state vector and give the same bits:

    0  the paper's cascade, INTSMC / NTSMC        fc.quadrotor.cascade.cascade_kernel
    1  INDI in both loops                        fc.controllers.indi.indi_kernel
    2  PX4's multicopter cascade                 fc.controllers.pid.px4_kernel

The baselines' Python classes stay the readable library path: their `step` runs the same
per-part kernels (INDI's outer and inner loop, PX4's position and attitude-rate controllers)
that the fused kernel runs, in the same order (tests/test_controllers.py flies both ways and
compares the bits). A compiled built-in is trusted as the paper's laws are: no guard; a
non-finite ω² is mapped to a rotor limit by the allocator and counted (`nonfinite_steps`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from fc.jit import jit
from fc.quadrotor.allocation import REPORT_NONFINITE, REPORT_SIZE, ControlAllocator, allocate_kernel
from fc.quadrotor.cascade import DIAGNOSTICS, _IO
from fc.quadrotor.controller_model import ControllerModel
from sitl_common.records import Bus, Field, Record
from sitl_common.sim_protocol import ROTOR_SPEED_MAX_RAD_S, ROTOR_SPEED_MIN_RAD_S

KERNEL_CASCADE, KERNEL_INDI, KERNEL_PX4 = 0, 1, 2

# The float slots of the paper's bus: NaN ("does not apply") until the controller writes them.
FLOAT_SLOTS = np.array([i for path, f in DIAGNOSTICS.leaves() if f.type.startswith("float")
                        for i in range(DIAGNOSTICS.span(path).start, DIAGNOSTICS.span(path).stop)], dtype=np.int64)

_CONTROL_SPAN = ROTOR_SPEED_MAX_RAD_S - ROTOR_SPEED_MIN_RAD_S


@jit
def rotor_outputs_kernel(command, speeds, speeds_sq, controls):
    """What the FC sends for four rotor-speed commands ω (rad/s) of a controller other than the
    paper's cascade: ω within [ω_min, ω_max], its square, and the HIL_ACTUATOR_CONTROLS value
    (sim_protocol.rotor_speed_to_control; ω is within the range, so no further clamp)."""
    for i in range(4):
        w = command[i]
        if w < ROTOR_SPEED_MIN_RAD_S:
            w = ROTOR_SPEED_MIN_RAD_S
        if w > ROTOR_SPEED_MAX_RAD_S:
            w = ROTOR_SPEED_MAX_RAD_S
        speeds[i] = w
        speeds_sq[i] = w * w
        controls[i] = (w - ROTOR_SPEED_MIN_RAD_S) / _CONTROL_SPAN


# The rotor-limit part every baseline ends with: its constants (the allocator's, FC_ALLOC) and its
# state, each a block inside the baseline's own vectors.
ALLOCATION_CONSTANTS = Record("intsmc_sitl/AllocationConstants", [
    Field(name, "float64", n) for name, n in (("lo", 1), ("hi", 1), ("tol", 1), ("strategy", 1), ("g_m", 16),
                                              ("b_alloc", 16))])
OUTPUT_STATE = Record("intsmc_sitl/RotorOutputState", [
    Field(name, "float64", n) for name, n in (("rotor_speed_sq", 4), ("rotor_speed", 4), ("alloc_report", REPORT_SIZE),
                                              ("alloc_work", 16), ("nonfinite_steps", 1))])
_AL = {f.name: ALLOCATION_CONSTANTS.span(f.name).start for f in ALLOCATION_CONSTANTS.fields}
_OUT = {f.name: OUTPUT_STATE.span(f.name).start for f in OUTPUT_STATE.fields}
_AL_LO, _AL_HI, _AL_TOL, _AL_STRATEGY, _AL_GM, _AL_B = (_AL["lo"], _AL["hi"], _AL["tol"], _AL["strategy"], _AL["g_m"],
                                                        _AL["b_alloc"])
_OUT_W2, _OUT_W, _OUT_REPORT, _OUT_WORK = _OUT["rotor_speed_sq"], _OUT["rotor_speed"], _OUT["alloc_report"], \
    _OUT["alloc_work"]
OUTPUT_NONFINITE = _OUT["nonfinite_steps"]
_D_W2, _D_W, _D_CONTROLS = (DIAGNOSTICS.span(p).start for p in (
    "allocation.rotor_speed_sq", "allocation.rotor_speed", "allocation.controls"))


def allocation_constants(allocator: ControlAllocator) -> np.ndarray:
    """The `ALLOCATION_CONSTANTS` vector of a controller's allocator."""
    values = np.zeros(ALLOCATION_CONSTANTS.slots)
    bus = Bus(ALLOCATION_CONSTANTS, values)
    for name, value in (("lo", allocator.lo), ("hi", allocator.hi), ("tol", allocator.tol),
                        ("strategy", allocator.strategy_code), ("g_m", allocator.g), ("b_alloc", allocator.b)):
        bus.view(name)[:] = np.ravel(value)
    return values


@jit
def rotor_limits_kernel(rotor_speed_sq_cmd, c, s, diag):
    """A baseline's last part, as its Python class does it (`ControlAllocator.allocate`, then ω =
    √ω² and the guard's `rotor_outputs_kernel`): ω² within the limits by FC_ALLOC (c:
    `ALLOCATION_CONSTANTS`), a non-finite ω² mapped to a limit and counted (s: `OUTPUT_STATE`),
    then ω, ω² and the HIL controls into the FC's bus `diag`."""
    w2 = s[_OUT_W2:_OUT_W2 + 4]
    report = s[_OUT_REPORT:_OUT_REPORT + REPORT_SIZE]
    allocate_kernel(rotor_speed_sq_cmd, w2, c[_AL_GM:_AL_GM + 16].reshape((4, 4)), c[_AL_B:_AL_B + 16].reshape((4, 4)),
                    c[_AL_LO], c[_AL_HI], c[_AL_TOL], int(c[_AL_STRATEGY]), report,
                    s[_OUT_WORK:_OUT_WORK + 16].reshape((4, 4)))
    if report[REPORT_NONFINITE] != 0.0:  # NaN or ±inf in ω² (mapped to a limit by the allocator)
        s[OUTPUT_NONFINITE] += 1.0
    speeds = s[_OUT_W:_OUT_W + 4]
    for i in range(4):
        speeds[i] = math.sqrt(w2[i])
    rotor_outputs_kernel(speeds, diag[_D_W:_D_W + 4], diag[_D_W2:_D_W2 + 4], diag[_D_CONTROLS:_D_CONTROLS + 4])


class CompiledStep:
    """A built-in baseline's fused kernel with its state and constants. The interface the vehicle
    drives (`step(est, ref)`, `controls`, `disengage()`, as `Cascade` has) and what the compiled
    steady step takes (`kernel_code`, `io`, `diagnostics`, `_state`, `_constants`, `controls_slot`).

    `signals` is the FC's bus of the paper's symbols: its float slots are set NaN here ("does not
    apply"), as the guard does for a Python controller; the kernel writes the ones it means.
    `engaged_slot`, `nonfinite_slot`: where the kernel keeps its engaged flag and its count of
    steps with a non-finite ω² in `state`."""

    compiled = True

    def __init__(self, name: str, kernel: Callable, kernel_code: int, signals: Bus, state: np.ndarray,
                 constants: np.ndarray, engaged_slot: int, nonfinite_slot: int, model: ControllerModel) -> None:
        self.name = name
        self.kernel = kernel
        self.kernel_code = kernel_code
        self.io = _IO
        self.signals = signals
        self.diagnostics = signals.values
        self.diagnostics[FLOAT_SLOTS] = math.nan
        self._state = state
        self._constants = constants
        self._engaged_slot = engaged_slot
        self._nonfinite_slot = nonfinite_slot
        self.model = model
        self.controls = signals.view("allocation.controls")
        self.rotor_speed_cmd = signals.view("allocation.rotor_speed")
        self.controls_slot = DIAGNOSTICS.span("allocation.controls").start

    def reset(self) -> None:
        """Engage again at the next step (filters at the measurements, integrators at zero)."""
        self._state[self._engaged_slot] = 0.0

    disengage = reset

    def step(self, est, ref) -> np.ndarray:
        """Rotor speed commands (rad/s, a view of the diagnostics) for this estimate and reference."""
        self.kernel(est.values, ref.values, self.io, self.diagnostics, self._state, self._constants)
        return self.rotor_speed_cmd

    @property
    def engaged(self) -> bool:
        return self._state[self._engaged_slot] != 0.0

    @property
    def nonfinite_steps(self) -> int:
        """Steps whose ω² held a NaN or ±inf (mapped to a limit by the allocator)."""
        return int(self._state[self._nonfinite_slot])


def warm_up(airframe, step_s: float, library: bool = False) -> None:
    """Load (or compile) the baselines' fused kernels by one throwaway step of each, so no control
    step waits for the compiler; `library`: also their Python classes' part kernels (`ground
    warm-up`, for in-process use: the FC never runs them)."""
    from fc.controllers.interface import ControllerInput, ControllerSetup
    from fc.controllers.registry import builtin_classes, parameter_table
    from fc.params.store import ParameterStore
    from fc.quadrotor.cascade import Cascade
    from fc.state import Estimate, Reference

    params = ParameterStore(parameter_table())
    est, ref = Estimate(), Reference()
    est.rotor_speed_rad_s[:] = airframe.hover_rotor_speed_rad_s
    est.specific_force_body_m_s2[2] = -airframe.gravity_m_s2
    for cls in builtin_classes().values():
        if not hasattr(cls, "compiled_step"):
            continue
        signals = Bus(DIAGNOSTICS, np.zeros(DIAGNOSTICS.slots))
        model = Cascade(params.to_cascade_config(), airframe, step_s, diagnostics=signals.values).model
        setup = ControllerSetup(airframe, step_s, model, params.snapshot(), signals)
        cls.compiled_step(setup).step(est, ref)
        if library:
            cls(setup).step(ControllerInput(0, est, ref, step_s))
