"""The controller contract: what the flight controller gives a control law each step and what it
takes back (docs/controllers.md has the contract in prose and a worked example).

Two parts, as the cascade of the paper (§3.2, Fig. 2) has them:

* `Controller` — position to rotor speeds. Each step: the estimate, the reference with its
  derivatives (P_r, V_r, A_r, ψ_r, ψ̇_r, ψ̈_r), the measured rotor speeds and Δt
  (`ControllerInput`); returns four rotor-speed commands ω_1..4 in rad/s, rotor numbering of
  Eq. (33) (`sitl_common/airframe.py`).
* `AttitudeThrustController` — the attitude-and-thrust part alone: from an attitude command with
  its derivatives (η_c, η̇_c, η̈_c) and a thrust per mass T_r/m to the squared rotor speeds ω²
  (`AttitudeInput`). A controller that keeps the paper's translational loop supplies only this;
  the FC's offboard attitude and body-rate setpoints use it too.

What a controller declares, as data (class attributes, read before anything is built):

* `parameters` — `ParamSpec`s (`fc.params.table.load_group` reads them from a TOML file). The FC
  registers them into its parameter table, after the built-in ones, so they are read and set
  over MAVLink, listed in docs/parameters.md (built-in controllers) and varied by sweeps
  (`param.NAME` axes) like every other. Their values come in `ControllerSetup.params`.
* `diagnostics` — `Field`s (`sitl_common.records`): named signals the controller writes every
  step into `self.diagnostic_values` (views by name: `self.signal(name)`); the FC logs them on
  `/fc/controller` at the control rate (docs/logs.md).

And its life cycle: built once per parameter set from a `ControllerSetup` (no I/O, no threads);
`reset()` when control (re-)engages — takeoff, arming in the air, the end of an idle or stopped
phase — after which the next `step` starts from the current state (filters at the measurement,
integrators at zero); `step()` at every control step while the vehicle is controlled.

The FC trusts no controller it did not compile: a plain-Python controller runs inside
`fc.controllers.guard.GuardedController`, which checks every command before it reaches the
rotors (docs/controllers.md, "Safety").
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from fc.params.spec import ParamSpec, ParamValue
from fc.quadrotor.controller_model import ControllerModel
from fc.state import Estimate, Reference
from sitl_common.airframe import Airframe
from sitl_common.records import Bus, Field, Record


@dataclass
class ControllerSetup:
    """What a controller is built from.

    `model` is the controllers' simplified model of the paper (§4.1: Table 1's parameters times
    the uncertainty factors `UNC_*`; Ḡ_m, Ḡ2, Ī_v, m̄): every controller designs on the same
    model, never on the plant's true parameters. `params` holds every FC parameter value by name
    (the controller's own included). `signals` is the FC's bus of the paper's symbols
    (`fc.quadrotor.cascade.DIAGNOSTICS`: outer.*, conversion.*, inner.*, allocation.*); a
    controller may write the slots that mean something for it (e.g. conversion.roll_r, pitch_r,
    thrust_per_mass_r, eta_c, eta_c_dot: its attitude and thrust command, which the metrics
    compare the flown attitude with). Slots it leaves alone are NaN in the log ("does not apply").
    """

    airframe: Airframe
    step_s: float
    model: ControllerModel
    params: Mapping[str, ParamValue]
    signals: Bus | None = None

    def allocator(self):
        """The FC's rotor-limit handling (`FC_ALLOC`, fc/quadrotor/allocation.py) on the model's
        Ḡ_m: what a controller that computes ω² hands its command to, as the paper's laws do."""
        from fc.params.cascade import ALLOCATION_KINDS
        from fc.quadrotor.allocation import AllocationConfig, ControlAllocator

        return ControlAllocator(self.model.g_m, AllocationConfig(
            strategy=ALLOCATION_KINDS[int(self.params["FC_ALLOC"])],
            rotor_speed_min_rad_s=self.airframe.rotor_speed_min_rad_s,
            rotor_speed_max_rad_s=self.airframe.rotor_speed_max_rad_s))

    def signal(self, path: str) -> np.ndarray:
        """A view of one slot group of `signals` (a scratch vector when there is no bus)."""
        if self.signals is None:
            from fc.quadrotor.cascade import DIAGNOSTICS

            self.signals = Bus(DIAGNOSTICS, np.full(DIAGNOSTICS.slots, np.nan))
        return self.signals.view(path)


@dataclass
class ControllerInput:
    """One step's inputs. `estimate` and `reference` are the FC's live buses (read them this
    step, do not keep or write them). `rotor_speed_rad_s` is the measured ω (RAW_RPM) and
    `step_s` the time since the last step (the control period, 2 ms by default)."""

    time_us: int
    estimate: Estimate
    reference: Reference
    step_s: float

    @property
    def rotor_speed_rad_s(self) -> np.ndarray:
        return self.estimate.rotor_speed_rad_s


@dataclass
class AttitudeInput:
    """The attitude-and-thrust part's inputs: the estimate, η_c = [φ_c, θ_c, ψ_c] (rad, ZYX) and
    its first two derivatives, the thrust per mass T_r/m (m/s², along −body z) and Δt."""

    time_us: int
    estimate: Estimate
    eta_c: np.ndarray
    eta_c_dot: np.ndarray
    eta_c_ddot: np.ndarray
    thrust_per_mass: float
    step_s: float


class _Declared:
    """What both parts declare as data, and the diagnostics vector built from it."""

    name: ClassVar[str] = ""
    parameters: ClassVar[tuple[ParamSpec, ...]] = ()
    diagnostics: ClassVar[tuple[Field, ...]] = ()

    def __init__(self, setup: ControllerSetup) -> None:
        self.setup = setup
        record = diagnostics_record(type(self))
        self.diagnostic_values = np.zeros(record.slots)
        self._diagnostic_bus = Bus(record, self.diagnostic_values)

    def signal(self, name: str) -> np.ndarray:
        """A view of one declared diagnostic (write it in `step`)."""
        return self._diagnostic_bus.view(f"controller.{name}")

    def reset(self) -> None:
        """Control (re-)engages: start the next step from the current state."""


class Controller(_Declared, ABC):
    """Position to rotor speeds (module docstring). Subclasses set `name` (what `--controller`
    and the logs call it), optionally `parameters` and `diagnostics`, and implement `step`."""

    # True only for the built-in laws whose step the FC runs compiled (fc/fast_step.py).
    compiled: ClassVar[bool] = False
    # True if `step` honours the reference's attitude setpoint (`Reference.attitude_mode` 1: fly
    # reference.roll_rad, pitch_rad, yaw_rad and thrust_per_mass_m_s2 without the position loop;
    # 2: the same tilt with the thrust holding the vertical reference). Otherwise the FC refuses
    # offboard attitude and body-rate setpoints and Altitude mode while this controller flies.
    attitude_setpoints: ClassVar[bool] = False

    @abstractmethod
    def step(self, inputs: ControllerInput) -> np.ndarray:
        """Four rotor-speed commands ω_1..4 (rad/s). The FC limits them to the rotors' range
        [ω_min, ω_max] before they are sent."""


class AttitudeThrustController(_Declared, ABC):
    """The attitude-and-thrust part alone (module docstring)."""

    @abstractmethod
    def step(self, inputs: AttitudeInput) -> np.ndarray:
        """Four squared rotor-speed commands ω² (rad²/s²), before the rotor limits."""


def diagnostics_record(cls: type) -> Record:
    """The log record of a controller class's declared diagnostics (`/fc/controller`)."""
    from sitl_common.records import Group

    fields = tuple(getattr(cls, "diagnostics", ()))
    name = "".join(c if c.isalnum() else "_" for c in (getattr(cls, "name", "") or cls.__name__))
    return Record(f"intsmc_sitl/Controller_{name}", [Group("controller", f"intsmc_sitl/ControllerSignals_{name}",
                                                          fields)] if fields else [],
                  doc=f"The diagnostics {cls.__name__} declares.")
