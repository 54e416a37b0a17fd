"""The paper's cascade (§3.2, Fig. 2): translational loop → command conversion (Eq. (34)) →
rotational loop → rotor speeds, with NTSMC (Eq. (7)) or INTSMC (Eq. (14)) in both loops.

One `step` per control period (500 Hz): estimate and reference in, rotor speeds out. Every
intermediate signal the paper plots is kept on the object for the log (docs/controller.md).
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


class Cascade:
    def __init__(self, config: CascadeConfig, airframe: Airframe, step_s: float) -> None:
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
        self.attitude_filter = AttitudeCommandFilter(
            config.attitude_filter_natural_freq_rad_s, config.attitude_filter_damping, step_s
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
        self.eta_c = np.zeros(3)
        self.eta_c_dot = np.zeros(3)
        self.eta_c_ddot = np.zeros(3)
        self.rotor_speed_sq_cmd = np.zeros(4)  # before limits (what the law asked for)
        self.rotor_speed_sq_alloc = np.zeros(4)  # after limits
        self.rotor_speed_cmd = np.zeros(4)
        self.allocation_report = None
        self.nonfinite_steps = 0
        self._target2 = np.zeros(2)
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
        self._target2[0] = cmd.roll_rad
        self._target2[1] = cmd.pitch_rad
        self.attitude_filter.update(self._target2)
        self.eta_c[0:2] = self.attitude_filter.position
        self.eta_c_dot[0:2] = self.attitude_filter.rate
        self.eta_c_ddot[0:2] = self.attitude_filter.accel
        self.eta_c[2] = ref.yaw_rad
        self.eta_c_dot[2] = ref.yaw_rate_rad_s
        self.eta_c_ddot[2] = ref.yaw_accel_rad_s2
        # Inner loop → ω² (rad²/s²).
        w2 = self.rotational.step(est, self.eta_c, self.eta_c_dot, self.eta_c_ddot, cmd.thrust_per_mass_m_s2, self.terms)
        self.rotor_speed_sq_cmd[:] = w2
        if not np.all(np.isfinite(w2)):
            self.nonfinite_steps += 1
        _, self.allocation_report = self.allocator.allocate(self.rotor_speed_sq_cmd, out=self.rotor_speed_sq_alloc)
        rotor_speeds_from_squares(
            self.rotor_speed_sq_alloc, self.rotor_speed_min_rad_s, self.rotor_speed_max_rad_s, out=self.rotor_speed_cmd
        )
        return self.rotor_speed_cmd

    def disengage(self) -> None:
        self._engaged = False

    def diagnostics(self) -> dict:
        """Every signal of the last step, for the log (names follow the paper's symbols)."""
        tr, ro, terms = self.translational, self.rotational, self.terms
        cmd = self.attitude_command
        rep = self.allocation_report
        return {
            "outer": {
                "e": tr.e.tolist(), "e_dot": tr.e_dot.tolist(), "s": tr.out.s.tolist(),
                "v_eq": tr.out.v_eq.tolist(), "v_s": tr.out.v_s.tolist(),
                "y_ddot_0": terms.accel_ned_0.tolist(), "u_0": terms.thrust_vector_0.tolist(),
                "delta_u": tr.delta_u.tolist(), "epsilon": tr.epsilon.tolist(), "u_tr": tr.out.u.tolist(),
            },
            "conversion": None if cmd is None else {
                "roll_r": cmd.roll_rad, "pitch_r": cmd.pitch_rad, "yaw_r": cmd.yaw_rad,
                "thrust_per_mass_r": cmd.thrust_per_mass_m_s2, "thrust_r_n": cmd.thrust_n,
                "tilt_limited": cmd.tilt_limited, "thrust_floored": cmd.thrust_floored,
                "eta_c": self.eta_c.tolist(), "eta_c_dot": self.eta_c_dot.tolist(), "eta_c_ddot": self.eta_c_ddot.tolist(),
            },
            "inner": {
                "e": ro.e.tolist(), "e_dot": ro.e_dot.tolist(), "s": ro.out.s.tolist(),
                "v_eq": ro.out.v_eq.tolist(), "v_s": ro.out.v_s.tolist(),
                "y_ddot_0": ro.y_ddot_0.tolist(), "u_0": terms.rotor_speed_sq_0.tolist(),
                "delta_u": ro.delta_u.tolist(), "epsilon": ro.epsilon.tolist(),
                "rotor_speed_sq_cmd": self.rotor_speed_sq_cmd.tolist(),
            },
            "allocation": None if rep is None else {
                "rotor_speed_sq": self.rotor_speed_sq_alloc.tolist(), "rotor_speed": self.rotor_speed_cmd.tolist(),
                "stage": int(rep.stage), "at_min_mask": rep.rotors_at_min_mask, "at_max_mask": rep.rotors_at_max_mask,
                "lost": [rep.lost_roll_nm, rep.lost_pitch_nm, rep.lost_yaw_nm, rep.lost_thrust_n],
            },
        }
