"""Controllers behind one contract (docs/controllers.md). Where each piece lives:

    the contract: Controller, AttitudeThrustController, inputs, setup  → `interface`
    choosing one by name or module:Class, FC_CONTROLLER values           → `registry`
    the FC's parameter table with every controller's parameters           → `registry.parameter_table`
    checks before the rotors, start-up self-check, INTSMC fallback        → `guard`
    INTSMC (Eq. (14)), NTSMC (Eq. (7)), VHG-NTSMC (§4.4); the
      rotational loop alone                                               → `sliding_mode`
    baseline: INDI in both loops (Smeur, Chu, de Croon 2016)              → `indi`
    baseline: PX4's cascade (position P, velocity PID, attitude P, rate PID) → `pid`
    the baselines' compiled steps (one fused kernel each), the law codes
      the FC's steady step runs, the shared rotor-limit kernels           → `compiled`
    the baselines' parameters as data                                     → `specs/*.toml`
"""

from fc.controllers.interface import (
    AttitudeInput,
    AttitudeThrustController,
    Controller,
    ControllerInput,
    ControllerSetup,
)

__all__ = ["AttitudeInput", "AttitudeThrustController", "Controller", "ControllerInput", "ControllerSetup"]
