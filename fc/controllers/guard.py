"""Keeping a controller's bad commands from the rotors (docs/controllers.md, "Safety").

Every controller that the FC does not run compiled (every user controller; the built-in ones,
the paper's laws and the two baselines, run as compiled kernels, fc/controllers/compiled.py)
flies inside `GuardedController`. Each step it checks what the controller returned: an exception,
anything but four finite rotor speeds, or a step slower than `CTRL_BUDGET` for
`CTRL_OVERRUNS` steps in a row fails the controller. That step and every later one of the
flight are then flown by the built-in INTSMC (engaging from the current state, as at takeoff);
the FC says so in a critical STATUSTEXT and in its log. A failed controller stays replaced until
the vehicle disarms; the next arming runs the self-check again.

The budget is wall time (`time.perf_counter`; the thread's CPU time costs a system call of
~40 µs here, more than a step). Its default, 20 ms = ten control periods, catches a controller
that hangs or is grossly too slow without failing a sound one on a machine shared with other
processes, where a step may wait for a core; lower it to hold a controller to realtime.

`self_check` is the start-up check (at FC start, after a parameter change and at every arming):
a fresh instance flies 50 steps of a hover on copies of the current estimate; arming is refused
while it fails. The wall-clock budget is the only part of a run that depends on the machine; a lockstep run
stays deterministic as long as no budget is exceeded for that many steps in a row
(`CTRL_BUDGET` = 0 turns the timing check off).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from fc.controllers.compiled import FLOAT_SLOTS, rotor_outputs_kernel
from fc.controllers.interface import Controller, ControllerInput, ControllerSetup, diagnostics_record
from fc.quadrotor.cascade import DIAGNOSTICS, Cascade
from fc.state import Estimate, Reference
from sitl_common.records import Bus

SELF_CHECK_STEPS = 50


def command_fault(command: object) -> str | None:
    """Why `command` is not four finite rotor speeds, or None if it is."""
    try:
        w = np.asarray(command, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return f"returned {type(command).__name__}, not rotor speeds ({exc})"
    if w.shape != (4,):
        return f"returned {w.size} rotor commands of shape {w.shape}, not 4"
    if not np.all(np.isfinite(w)):
        return f"returned a non-finite rotor command {w.tolist()}"
    return None


def self_check(cls: type[Controller], setup: ControllerSetup, estimate: Estimate, budget_s: float,
               steps: int = SELF_CHECK_STEPS) -> str | None:
    """Why `cls` fails the start-up check, or None. A fresh instance (writing to a scratch bus)
    flies `steps` steps of hover at the estimate's position and heading, rotors at hover speed."""
    scratch = ControllerSetup(setup.airframe, setup.step_s, setup.model, setup.params,
                              Bus(DIAGNOSTICS, np.full(DIAGNOSTICS.slots, np.nan)))
    est = Estimate(estimate.values.copy())
    est.velocity_ned_m_s[:] = 0.0
    est.rate_body_rad_s[:] = 0.0
    est.euler_rad[:2] = 0.0
    yaw = float(est.euler_rad[2]) if math.isfinite(est.euler_rad[2]) else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    est.body_to_ned[:] = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    est.quaternion[:] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    est.specific_force_body_m_s2[:] = (0.0, 0.0, -setup.airframe.gravity_m_s2)
    est.accel_ned_m_s2[:] = 0.0
    est.rotor_speed_rad_s[:] = setup.airframe.hover_rotor_speed_rad_s
    ref = Reference(position_ned_m=est.position_ned_m.copy())
    ref.yaw_rad = yaw
    try:
        controller = cls(scratch)
        controller.reset()
        durations = []
        for k in range(steps):
            inputs = ControllerInput(estimate.time_us + round(k * setup.step_s * 1e6), est, ref, setup.step_s)
            start = time.perf_counter()
            command = controller.step(inputs)
            durations.append(time.perf_counter() - start)
            fault = command_fault(command)
            if fault is not None:
                return f"{fault} at self-check step {k}"
    except Exception as exc:  # noqa: BLE001 - whatever a controller raises is a failed check
        return f"raised {type(exc).__name__}: {exc}"
    median = float(np.median(durations))
    if budget_s > 0 and median > budget_s:
        return f"takes {median * 1e3:.2f} ms per step (median of {steps}), over the {budget_s * 1e3:g} ms budget"
    return None


class GuardedController:
    """A controller behind the checks of the module docstring, with the interface the vehicle
    drives (`step(est, ref)`, `controls`, `disengage()`, as `Cascade` has)."""

    compiled = False

    def __init__(self, controller: Controller | None, fallback: Callable[[], Cascade], signals: Bus,
                 notify: Callable[[str, str], None], budget_s: float, overrun_steps: int,
                 on_step: Callable[[int, np.ndarray], None] | None = None, cls: type[Controller] | None = None,
                 construction_error: str | None = None) -> None:
        """`controller` None: its class `cls` raised `construction_error` when built (the
        guard is failed from the start: arming is refused, and in flight INTSMC flies)."""
        self.controller = controller
        cls = type(controller) if controller is not None else cls
        self.name = cls.name or cls.__name__
        self.record = diagnostics_record(cls)
        self.construction_error = construction_error
        self._fallback_factory = fallback
        self.fallback: Cascade | None = None
        self.failure: str | None = None
        self._notify = notify
        self.budget_s = budget_s
        self.overrun_steps = overrun_steps
        self._overruns = 0
        self._on_step = on_step
        self._signals = signals
        self.controls = signals.view("allocation.controls")
        self._speeds = signals.view("allocation.rotor_speed")
        self._speeds_sq = signals.view("allocation.rotor_speed_sq")
        self._command = np.zeros(4)
        self._engaged = False
        self.steps = 0
        signals.values[FLOAT_SLOTS] = math.nan
        if construction_error is not None:
            self.failure = construction_error
            self.fallback = fallback()

    @classmethod
    def build(cls, controller_cls: type[Controller], setup: ControllerSetup, fallback: Callable[[], Cascade],
              notify: Callable[[str, str], None], budget_s: float, overrun_steps: int,
              on_step: Callable[[int, np.ndarray], None] | None = None) -> GuardedController:
        """Build `controller_cls` from `setup` and guard it (an exception while building is kept
        as the guard's `construction_error`)."""
        try:
            controller, error = controller_cls(setup), None
        except Exception as exc:  # noqa: BLE001 - a controller that cannot be built never flies
            controller, error = None, f"raised {type(exc).__name__} when built: {exc}"
        return cls(controller, fallback, setup.signals, notify, budget_s, overrun_steps, on_step, controller_cls, error)

    @property
    def failed(self) -> bool:
        return self.failure is not None

    def disengage(self) -> None:
        """No control this step (idle, stopped): the next controlled step engages afresh."""
        self._engaged = False
        if self.fallback is not None:
            self.fallback.disengage()

    def fail_over(self, reason: str) -> None:
        """Start replaced (a rebuilt guard of a controller that failed earlier in this flight)."""
        self.failure = reason
        self.fallback = self._fallback_factory()

    def rearm(self) -> None:
        """Arming again after a passed self-check: the controller flies this flight."""
        if self.construction_error is not None:
            return
        self.failure = None
        self.fallback = None
        self._overruns = 0
        self._engaged = False

    def step(self, est: Estimate, ref: Reference) -> np.ndarray:
        if self.failure is None:
            command = self._guarded_step(est, ref)
            if command is not None:
                self._write(command)
                return self._speeds
        return self.fallback.step(est, ref)

    def _guarded_step(self, est: Estimate, ref: Reference) -> np.ndarray | None:
        controller = self.controller
        try:
            if not self._engaged:
                controller.reset()
                self._engaged = True
            start = time.perf_counter()
            command = controller.step(ControllerInput(est.time_us, est, ref, controller.setup.step_s))
            elapsed = time.perf_counter() - start
        except Exception as exc:  # noqa: BLE001 - whatever a controller raises must not reach the rotors
            self._fail(f"raised {type(exc).__name__}: {exc}")
            return None
        fault = command_fault(command)
        if fault is not None:
            self._fail(fault)
            return None
        if self.budget_s > 0 and elapsed > self.budget_s:
            self._overruns += 1
            if self._overruns >= self.overrun_steps:
                self._fail(f"overran its {self.budget_s * 1e3:g} ms step budget {self._overruns} steps in a row "
                           f"(last {elapsed * 1e3:.2f} ms)")
                return None
        else:
            self._overruns = 0
        self.steps += 1
        if self._on_step is not None:
            self._on_step(est.time_us, controller.diagnostic_values)
        return np.asarray(command, dtype=np.float64)

    def _write(self, command: np.ndarray) -> None:
        self._command[:] = command  # (one array type for the kernel, whatever the controller returned)
        rotor_outputs_kernel(self._command, self._speeds, self._speeds_sq, self.controls)

    def _fail(self, reason: str) -> None:
        self.failure = reason
        self.fallback = self._fallback_factory()
        self._notify("critical", f"controller {self.name} {reason}: INTSMC flies the rest of the flight")
