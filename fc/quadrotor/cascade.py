"""The paper's cascade (§3.2, Fig. 2): translational loop → command conversion (Eq. (34)) →
rotational loop → rotor speeds, with NTSMC (Eq. (7)) or INTSMC (Eq. (14)) in both loops.

One `step` per control period (500 Hz): estimate and reference in, rotor speeds out. Every
intermediate signal the paper plots is kept on the object for the log (docs/controller.md):
`diagnostics()` as a nested record, or flat as `diagnostic_values()` in the order of
`DIAGNOSTIC_LAYOUT` (what the FC log formats each step without building the record).
"""

from __future__ import annotations

import numpy as np

from fc.estimation.incremental import IncrementalTerms
from fc.quadrotor.allocation import AllocationConfig, ControlAllocator, rotor_speeds_from_squares
from fc.quadrotor.attitude_filter import AttitudeCommandFilter
from fc.quadrotor.cascade_config import CascadeConfig
from fc.quadrotor.command_conversion import AttitudeThrustCommand, CommandConversionConfig, CommandConverter
from fc.quadrotor.controller_model import ControllerModel
from fc.quadrotor.rotational import RotationalLoop
from fc.quadrotor.translational import TranslationalLoop
from fc.state import Estimate, Reference
from sitl_common.airframe import Airframe
from sitl_common.mcap_log import JsonTemplate

# Every signal of a step, names after the paper's symbols: field → vector length, "number" or
# "bool" (the layout of `sitl_common.mcap_log.JsonTemplate`). `Cascade.diagnostic_values` lists
# the values in this order.
DIAGNOSTIC_LAYOUT = (
    ("outer", (("e", 3), ("e_dot", 3), ("s", 3), ("v_eq", 3), ("v_s", 3), ("y_ddot_0", 3), ("u_0", 3),
               ("delta_u", 3), ("epsilon", 3), ("u_tr", 3))),
    ("conversion", (("roll_r", "number"), ("pitch_r", "number"), ("yaw_r", "number"),
                    ("thrust_per_mass_r", "number"), ("thrust_r_n", "number"), ("tilt_limited", "bool"),
                    ("thrust_floored", "bool"), ("eta_c", 3), ("eta_c_dot", 3), ("eta_c_ddot", 3))),
    ("inner", (("e", 4), ("e_dot", 4), ("s", 4), ("v_eq", 4), ("v_s", 4), ("y_ddot_0", 4), ("u_0", 4),
               ("delta_u", 4), ("epsilon", 4), ("rotor_speed_sq_cmd", 4))),
    ("allocation", (("rotor_speed_sq", 4), ("rotor_speed", 4), ("stage", "number"), ("at_min_mask", "number"),
                    ("at_max_mask", "number"), ("lost", 4))),
)
_DIAGNOSTICS = JsonTemplate(DIAGNOSTIC_LAYOUT)
# Stand-ins before the first step (diagnostics() then reports conversion and allocation as None).
_NO_COMMAND = AttitudeThrustCommand(0.0, 0.0, 0.0, 0.0, 0.0, False, False, 0.0)


_kernels_ready = False


def _prepare_kernels(airframe: Airframe, step_s: float) -> None:
    """Load every kernel of both laws from numba's cache (or compile them, the first time after
    a change) by running one throwaway step of each: the first control step of a run, or the
    first after a parameter switches the law, then never waits for the compiler. Once per process."""
    global _kernels_ready
    if _kernels_ready:
        return
    _kernels_ready = True
    for controller in ("intsmc", "ntsmc"):
        Cascade(CascadeConfig(controller=controller), airframe, step_s).step(Estimate(), Reference(), np.eye(3))


class Cascade:
    def __init__(self, config: CascadeConfig, airframe: Airframe, step_s: float) -> None:
        _prepare_kernels(airframe, step_s)
        self.config = config
        self.step_s = step_s
        incremental = config.controller == "intsmc"
        self.model = ControllerModel.from_airframe(airframe, config.uncertainty)
        self.terms = IncrementalTerms(config.sensor_filter_time_constant_s, step_s)
        self.translational = TranslationalLoop(config.translational.sliding_mode_gains(), incremental)
        self.rotational = RotationalLoop(
            config.rotational.sliding_mode_gains(config.rotational_k1_multiplier, config.rotational_k2_multiplier),
            self.model, incremental, step_s,
        )
        self.converter = CommandConverter(CommandConversionConfig(max_tilt_rad=config.max_tilt_rad))
        self.eta_c = np.zeros(3)
        self.eta_c_dot = np.zeros(3)
        self.eta_c_ddot = np.zeros(3)
        # The filter's outputs are the roll and pitch entries of η_c, η̇_c, η̈_c (views).
        self.attitude_filter = AttitudeCommandFilter(
            config.attitude_filter_natural_freq_rad_s, config.attitude_filter_damping, step_s,
            outputs=(self.eta_c[0:2], self.eta_c_dot[0:2], self.eta_c_ddot[0:2]),
        )
        self.allocator = ControlAllocator(
            self.model.g_m,
            AllocationConfig(
                strategy=config.allocation,
                rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
                rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
            ),
        )
        self.rotor_speed_min_rad_s = airframe.rotor_speed_min_rad_s
        self.rotor_speed_max_rad_s = airframe.rotor_speed_max_rad_s
        # Outputs and diagnostics of the last step.
        self.attitude_command: AttitudeThrustCommand | None = None
        self.rotor_speed_sq_cmd = np.zeros(4)  # before limits (what the law asked for)
        self.rotor_speed_sq_alloc = np.zeros(4)  # after limits
        self.rotor_speed_cmd = np.zeros(4)
        self.allocation_report = None
        self.nonfinite_steps = 0
        self._engaged = False

    def reset(self, est: Estimate) -> None:
        """Engage from the current state: filters start at the measurements, integrals at zero."""
        self.terms.reset()
        self.rotational.reset()
        self.attitude_filter.reset(est.euler_rad[0:2])
        self._engaged = True

    def step(self, est: Estimate, ref: Reference, body_to_ned: np.ndarray) -> np.ndarray:
        if not self._engaged:
            self.reset(est)
        self.terms.update(est, body_to_ned)
        # Outer loop → u_tr (NED acceleration).
        u_tr = self.translational.step(est, ref, self.terms)
        # Eq. (34), exact and singularity-free; the heading is the measured ψ (the paper's ψ).
        cmd = self.converter.convert(u_tr, est.euler_rad[2], self.model.mass_kg)
        self.attitude_command = cmd
        self.attitude_filter.update((cmd.roll_rad, cmd.pitch_rad))  # → η_c, η̇_c, η̈_c [0:2]
        self.eta_c[2] = ref.yaw_rad
        self.eta_c_dot[2] = ref.yaw_rate_rad_s
        self.eta_c_ddot[2] = ref.yaw_accel_rad_s2
        # Inner loop → ω² (rad²/s²).
        w2 = self.rotational.step(est, self.eta_c, self.eta_c_dot, self.eta_c_ddot, cmd.thrust_per_mass_m_s2, self.terms)
        np.copyto(self.rotor_speed_sq_cmd, w2)
        _, self.allocation_report = self.allocator.allocate(self.rotor_speed_sq_cmd, out=self.rotor_speed_sq_alloc)
        if self.allocation_report.nonfinite_input:  # NaN or ±inf in ω² (mapped to a limit by the allocator)
            self.nonfinite_steps += 1
        rotor_speeds_from_squares(
            self.rotor_speed_sq_alloc, self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s, out=self.rotor_speed_cmd
        )
        return self.rotor_speed_cmd

    def disengage(self) -> None:
        self._engaged = False

    def diagnostics(self) -> dict:
        """Every signal of the last step, for the log (names follow the paper's symbols)."""
        record = _DIAGNOSTICS.to_dict(self.diagnostic_values())
        if self.attitude_command is None:
            record["conversion"] = None
        if self.allocation_report is None:
            record["allocation"] = None
        return record

    def diagnostic_values(self) -> tuple:
        """The values of `diagnostics()` as Python numbers, flat, in `DIAGNOSTIC_LAYOUT` order."""
        tr, ro, terms = self.translational, self.rotational, self.terms
        cmd = _NO_COMMAND if self.attitude_command is None else self.attitude_command
        rep = self.allocator.clean_report if self.allocation_report is None else self.allocation_report
        return (
            *tr.e.tolist(), *tr.e_dot.tolist(), *tr.out.s.tolist(), *tr.out.v_eq.tolist(), *tr.out.v_s.tolist(),
            *terms.accel_ned_0.tolist(), *terms.thrust_vector_0.tolist(), *tr.delta_u.tolist(),
            *tr.epsilon.tolist(), *tr.out.u.tolist(),
            cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_per_mass_m_s2, cmd.thrust_n,
            cmd.tilt_limited, cmd.thrust_floored,
            *self.eta_c.tolist(), *self.eta_c_dot.tolist(), *self.eta_c_ddot.tolist(),
            *ro.e.tolist(), *ro.e_dot.tolist(), *ro.out.s.tolist(), *ro.out.v_eq.tolist(), *ro.out.v_s.tolist(),
            *ro.y_ddot_0.tolist(), *terms.rotor_speed_sq_0.tolist(), *ro.delta_u.tolist(), *ro.epsilon.tolist(),
            *self.rotor_speed_sq_cmd.tolist(),
            *self.rotor_speed_sq_alloc.tolist(), *self.rotor_speed_cmd.tolist(),
            int(rep.stage), rep.rotors_at_min_mask, rep.rotors_at_max_mask,
            rep.lost_roll_nm, rep.lost_pitch_nm, rep.lost_yaw_nm, rep.lost_thrust_n,
        )
