"""Rotational (inner) loop, paper §3.2 and Eq. (35): n = 4 with
    x1 = [η; ∫∫T/m],  x2 = [Ω; ∫T/m],  G1 = diag(E(η), 1),  u = ω²,
    f2 = [−I_v⁻¹ Ω × (I_v Ω); 0],  G2 = diag(I_v⁻¹, 1/m) G_m,  d = [I_v⁻¹(M_a + M_g); 0].
So ẏ = [E Ω; ∫T/m] and ÿ = [Ė Ω + E Ω̇; T/m]; the term (∂(G1 x2)/∂x1) G1 x2 of Eq. (7) is [Ė Ω; 0].

The fourth channel tracks ∫∫T_r/m: its error is ∫∫(T − T_r)/m, its rate ∫(T − T_r)/m and its
reference acceleration T_r/m. T/m is measured by the accelerometer (−f_z). The integrals start
at zero when the loop engages.

NTSMC, Eq. (7):   ω² = (G1 Ḡ2)⁻¹ (v_eq + v_s − [Ė Ω; 0] − G1 f̄2)
INTSMC, Eq. (14): ω² = ω²_0 + (G1 Ḡ2)⁻¹ (v_eq + v_s − ÿ0)
Ḡ2 and f̄2 come from the controllers' simplified model (fixed through faults, §4.1), so a rotor
fault changes the true G_m while the law keeps inverting Ḡ_m: INTSMC's u0 and ÿ0 carry the fault.
"""

from __future__ import annotations

import math

import numpy as np

from fc.estimation.incremental import IncrementalTerms
from fc.quadrotor.controller_model import ControllerModel
from fc.smc import INTSMC, NTSMC, INTSMCOutput, NTSMCOutput, SlidingModeGains
from fc.state import Estimate
from sitl_common.rotations import wrap_pi


def euler_rate_matrix_and_derivative(roll: float, pitch: float, roll_rate: float, pitch_rate: float,
                                     e_out: np.ndarray, e_dot_out: np.ndarray) -> None:
    """E(η) of Eq. (32a) and its time derivative Ė = ∂E/∂φ φ̇ + ∂E/∂θ θ̇ (both 3 × 3)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    tp = sp / cp
    sec2 = 1.0 / (cp * cp)
    e_out[0, 0], e_out[0, 1], e_out[0, 2] = 1.0, sr * tp, cr * tp
    e_out[1, 0], e_out[1, 1], e_out[1, 2] = 0.0, cr, -sr
    e_out[2, 0], e_out[2, 1], e_out[2, 2] = 0.0, sr / cp, cr / cp
    e_dot_out[0, 0] = 0.0
    e_dot_out[0, 1] = cr * tp * roll_rate + sr * sec2 * pitch_rate
    e_dot_out[0, 2] = -sr * tp * roll_rate + cr * sec2 * pitch_rate
    e_dot_out[1, 0] = 0.0
    e_dot_out[1, 1] = -sr * roll_rate
    e_dot_out[1, 2] = -cr * roll_rate
    e_dot_out[2, 0] = 0.0
    e_dot_out[2, 1] = cr / cp * roll_rate + sr * sp * sec2 * pitch_rate
    e_dot_out[2, 2] = -sr / cp * roll_rate + cr * sp * sec2 * pitch_rate


class RotationalLoop:
    def __init__(self, gains: SlidingModeGains, model: ControllerModel, incremental: bool, step_s: float) -> None:
        self.incremental = incremental
        self.model = model
        self.step_s = step_s
        self._law = INTSMC(gains) if incremental else NTSMC(gains)
        self.out = INTSMCOutput.allocate(4) if incremental else NTSMCOutput.allocate(4)
        self.g1 = np.eye(4)
        self._e_mat = self.g1[:3, :3]  # view: E(η) lives inside G1
        self._e_dot = np.zeros((3, 3))
        self.e = np.zeros(4)
        self.e_dot = np.zeros(4)
        self.y_r_ddot = np.zeros(4)
        self.drift = np.zeros(4)  # [Ė Ω; 0]
        self.f2_bar = np.zeros(4)
        self.y_ddot_0 = np.zeros(4)
        self.y_ddot_measured = np.zeros(4)
        self.delta_u = np.zeros(4)
        self.epsilon = np.zeros(4)
        self.eta_dot = np.zeros(3)
        # Channel 4 integrals: ∫(T − T_r)/m and ∫∫(T − T_r)/m.
        self.thrust_rate_error = 0.0
        self.thrust_error = 0.0
        self._last_thrust_ref = math.nan

    def reset(self) -> None:
        self.thrust_rate_error = 0.0
        self.thrust_error = 0.0
        self._last_thrust_ref = math.nan

    def step(self, est: Estimate, eta_c: np.ndarray, eta_c_dot: np.ndarray, eta_c_ddot: np.ndarray,
             thrust_per_mass_ref: float, terms: IncrementalTerms) -> np.ndarray:
        roll, pitch, yaw = est.euler_rad
        rate = est.rate_body_rad_s
        # η̇ = E(η) Ω first needs E; its derivative needs η̇ (roll and pitch rates only).
        euler_rate_matrix_and_derivative(roll, pitch, 0.0, 0.0, self._e_mat, self._e_dot)
        np.matmul(self._e_mat, rate, out=self.eta_dot)
        euler_rate_matrix_and_derivative(roll, pitch, self.eta_dot[0], self.eta_dot[1], self._e_mat, self._e_dot)

        thrust_per_mass = -est.specific_force_body_m_s2[2]
        if self._last_thrust_ref != self._last_thrust_ref:  # NaN: first step after engaging
            self._last_thrust_ref = thrust_per_mass_ref
        # The previous T_r held over the last step (zero-order hold), then the new error.
        self.thrust_rate_error += (thrust_per_mass - self._last_thrust_ref) * self.step_s
        self.thrust_error += self.thrust_rate_error * self.step_s
        self._last_thrust_ref = thrust_per_mass_ref

        e = self.e
        e[0] = roll - eta_c[0]
        e[1] = pitch - eta_c[1]
        e[2] = wrap_pi(yaw - eta_c[2])
        e[3] = self.thrust_error
        ed = self.e_dot
        ed[0:3] = self.eta_dot - eta_c_dot
        ed[3] = self.thrust_rate_error
        self.y_r_ddot[0:3] = eta_c_ddot
        self.y_r_ddot[3] = thrust_per_mass_ref

        np.matmul(self._e_dot, rate, out=self.drift[0:3])
        self.drift[3] = 0.0
        # Measured ÿ = [Ė Ω + E Ω̇; T/m], unfiltered, for the residual perturbation ε.
        self.y_ddot_measured[0:3] = self.drift[0:3] + self._e_mat @ terms.rate_dot_raw
        self.y_ddot_measured[3] = thrust_per_mass
        g2_bar = self.model.g2
        if self.incremental:
            self.y_ddot_0[0:3] = self.drift[0:3] + self._e_mat @ terms.rate_dot_0
            self.y_ddot_0[3] = terms.thrust_per_mass_0
            self._law.compute(e, ed, self.y_r_ddot, self.y_ddot_0, terms.rotor_speed_sq_0,
                              g1=self.g1, g2_bar=g2_bar, out=self.out)
            self.delta_u[:] = self.out.delta_u
        else:
            self.model.f2_bar(rate, out=self.f2_bar)
            self._law.compute(e, ed, self.y_r_ddot, g1=self.g1, g2_bar=g2_bar, f2_bar=self.f2_bar,
                              drift=self.drift, out=self.out)
        self.epsilon[:] = self.y_ddot_measured - self.out.v_eq - self.out.v_s
        return self.out.u
