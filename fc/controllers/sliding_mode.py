"""The paper's laws as the first implementations of the controller contract
(fc/controllers/interface.py): INTSMC (Eq. (14)) and NTSMC (Eq. (7)) in both loops of the
cascade (`fc.quadrotor.cascade.Cascade`), VHG-NTSMC being NTSMC with the §4.4 multipliers
(`RO_K1_MULT`, `RO_K2_MULT`, set by its preset). Their gains are the TR_*/RO_* parameters.

They are `compiled`: the FC runs their cascade's kernel in its compiled steady step
(fc/fast_step.py), and they are not wrapped by the guard (their non-finite commands are mapped to
a rotor limit and counted by the allocator, as before). The `step` here is the library path of
the same kernel (the FC's Python step calls `Cascade.step` directly), so a run through this
interface gives the same bits as the FC (tests/test_controllers.py).

`SlidingModeAttitude` is the rotational loop alone (n = 4, Eq. (32)–(35)) behind the
attitude-and-thrust contract, with its own synchronised incremental terms (§2.2).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fc.controllers.interface import AttitudeInput, AttitudeThrustController, Controller, ControllerInput, ControllerSetup
from fc.estimation.incremental import IncrementalTerms
from fc.params.cascade import cascade_config_from_values
from fc.quadrotor.cascade import Cascade
from fc.quadrotor.cascade_config import CascadeConfig, ControllerKind
from fc.quadrotor.rotational import RotationalLoop


def cascade_config(setup: ControllerSetup, law: ControllerKind) -> CascadeConfig:
    """The cascade configuration the FC's parameters describe, with `law` in both loops."""
    return dataclasses.replace(cascade_config_from_values(setup.params), controller=law)


class SlidingModeCascade(Controller):
    """The paper's cascade with one law in both loops (`law`)."""

    compiled = True
    attitude_setpoints = True  # (the cascade's kernel reads Reference.attitude_mode)
    law: ControllerKind = "intsmc"

    def __init__(self, setup: ControllerSetup, cascade: Cascade | None = None) -> None:
        super().__init__(setup)
        if cascade is None:
            signals = setup.signals.values if setup.signals is not None else None
            cascade = Cascade(cascade_config(setup, self.law), setup.airframe, setup.step_s, diagnostics=signals)
        self.cascade = cascade

    def reset(self) -> None:
        self.cascade.reset()

    def step(self, inputs: ControllerInput) -> np.ndarray:
        return self.cascade.step(inputs.estimate, inputs.reference)


class INTSMCController(SlidingModeCascade):
    """INTSMC, Eq. (14), in both loops (the FC's default, and its fallback)."""

    name = "intsmc"
    law = "intsmc"


class NTSMCController(SlidingModeCascade):
    """NTSMC, Eq. (7), in both loops; VHG-NTSMC with RO_K1_MULT = 12, RO_K2_MULT = 20 (§4.4)."""

    name = "ntsmc"
    law = "ntsmc"


class SlidingModeAttitude(AttitudeThrustController):
    """The rotational loop of the cascade alone: η_c, η̇_c, η̈_c and T_r/m to ω² (Eq. (7)/(14),
    n = 4), with the RO_* gains and multipliers and the controllers' model."""

    name = "smc-attitude"

    def __init__(self, setup: ControllerSetup, law: ControllerKind = "intsmc") -> None:
        super().__init__(setup)
        config = cascade_config(setup, law)
        gains = config.rotational.sliding_mode_gains(config.rotational_k1_multiplier, config.rotational_k2_multiplier)
        self.terms = IncrementalTerms(config.sensor_filter_time_constant_s, setup.step_s)
        self.loop = RotationalLoop(gains, setup.model, law == "intsmc", setup.step_s)

    def reset(self) -> None:
        self.terms.reset()
        self.loop.reset()

    def step(self, inputs: AttitudeInput) -> np.ndarray:
        est = inputs.estimate
        self.terms.update(est, est.body_to_ned)
        return self.loop.step(est, inputs.eta_c, inputs.eta_c_dot, inputs.eta_c_ddot, inputs.thrust_per_mass,
                              self.terms)
