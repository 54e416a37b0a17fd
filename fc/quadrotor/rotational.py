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
from fc.jit import jit, wrap_pi
from fc.quadrotor.controller_model import ControllerModel, f2_bar_kernel
from fc.quadrotor.euler_kinematics import euler_rate_matrix_and_derivative, matvec_add
from fc.smc import INTSMCOutput, NTSMCOutput, SlidingModeGains
from fc.smc.intsmc import intsmc_kernel
from fc.smc.ntsmc import ntsmc_kernel
from fc.smc.virtual_control import residual_perturbation_into
from fc.state import Estimate


@jit
def inner_loop_signals(euler, rate, rate_dot_raw, rate_dot_0, eta_c, eta_c_dot, eta_c_ddot,
                       thrust_error, thrust_rate_error, thrust_per_mass_ref, thrust_per_mass, thrust_per_mass_0,
                       e_mat, e_dot_mat, eta_dot, drift, e, e_dot, y_r_ddot, y_ddot_measured, y_ddot_0):
    """Everything the loop feeds Eq. (7)/(14) with, from the measured η, Ω, Ω̇ and T/m:
    E(η) and η̇ = E Ω, then Ė (it needs η̇) and the drift [Ė Ω; 0]; the errors
    e = [η − η_c (ψ wrapped); ∫∫(T − T_r)/m], ė = [η̇ − η̇_c; ∫(T − T_r)/m], ÿ_r = [η̈_c; T_r/m];
    the measured ÿ = [Ė Ω + E Ω̇; T/m] (raw Ω̇, for ε) and, unless `rate_dot_0` is None, INTSMC's
    ÿ0 = [Ė Ω + E Ω̇0; (T/m)0] (filtered)."""
    roll, pitch = euler[0], euler[1]
    euler_rate_matrix_and_derivative(roll, pitch, 0.0, 0.0, e_mat, e_dot_mat)
    matvec_add(e_mat, rate, None, eta_dot)
    euler_rate_matrix_and_derivative(roll, pitch, eta_dot[0], eta_dot[1], e_mat, e_dot_mat)
    matvec_add(e_dot_mat, rate, None, drift)
    e[0] = roll - eta_c[0]
    e[1] = pitch - eta_c[1]
    e[2] = wrap_pi(euler[2] - eta_c[2])
    e[3] = thrust_error
    for i in range(3):
        e_dot[i] = eta_dot[i] - eta_c_dot[i]
        y_r_ddot[i] = eta_c_ddot[i]
    e_dot[3] = thrust_rate_error
    y_r_ddot[3] = thrust_per_mass_ref
    matvec_add(e_mat, rate_dot_raw, drift, y_ddot_measured)
    y_ddot_measured[3] = thrust_per_mass
    if rate_dot_0 is not None:
        matvec_add(e_mat, rate_dot_0, drift, y_ddot_0)
        y_ddot_0[3] = thrust_per_mass_0


# Slots of the loop's thrust-channel state (a 3-vector): ∫(T − T_r)/m, ∫∫(T − T_r)/m, and the
# previous T_r/m (NaN: the first step after engaging).
THRUST_RATE_ERROR, THRUST_ERROR, LAST_THRUST_REF = 0, 1, 2


@jit
def rotational_kernel(euler, rate, specific_force, rate_dot_raw, rate_dot_0, thrust_per_mass_0, rotor_speed_sq_0,
                      eta_c, eta_c_dot, eta_c_ddot, thrust_per_mass_ref, incremental, gains, g2_bar, inertia,
                      inertia_inv, step_s, thrust_state, g1, e_dot_mat, eta_dot, drift, y_r_ddot, y_ddot_measured,
                      f2_bar, e, e_dot, s, v_eq, v_s, y_ddot_0, u, delta_u, epsilon, rhs, g1_f2_bar, work):
    """One step of the inner loop (module docstring): the thrust channel's integrals, E(η), Ė and
    the errors (`inner_loop_signals`), the law (Eq. (14) or Eq. (7)) into u = ω², and ε."""
    thrust_per_mass = -specific_force[2]
    if thrust_state[LAST_THRUST_REF] != thrust_state[LAST_THRUST_REF]:  # NaN: first step after engaging
        thrust_state[LAST_THRUST_REF] = thrust_per_mass_ref
    # The previous T_r held over the last step (zero-order hold), then the new error.
    thrust_state[THRUST_RATE_ERROR] += (thrust_per_mass - thrust_state[LAST_THRUST_REF]) * step_s
    thrust_state[THRUST_ERROR] += thrust_state[THRUST_RATE_ERROR] * step_s
    thrust_state[LAST_THRUST_REF] = thrust_per_mass_ref
    # E(η) lands inside G1 (its upper-left block); ÿ0 only for INTSMC.
    inner_loop_signals(
        euler, rate, rate_dot_raw, rate_dot_0 if incremental else None, eta_c, eta_c_dot, eta_c_ddot,
        thrust_state[THRUST_ERROR], thrust_state[THRUST_RATE_ERROR], thrust_per_mass_ref, thrust_per_mass,
        thrust_per_mass_0 if incremental else 0.0, g1[:3, :3], e_dot_mat, eta_dot, drift, e, e_dot, y_r_ddot,
        y_ddot_measured, y_ddot_0,
    )
    if incremental:
        intsmc_kernel(e, e_dot, y_r_ddot, y_ddot_0, rotor_speed_sq_0, g1, g2_bar, gains[0], gains[1], gains[2],
                      gains[3], gains[4], gains[5], gains[6], u, delta_u, s, v_eq, v_s, rhs, work)
    else:
        f2_bar_kernel(rate[0], rate[1], rate[2], inertia, inertia_inv, f2_bar)
        ntsmc_kernel(e, e_dot, y_r_ddot, g1, g2_bar, f2_bar, drift, gains[0], gains[1], gains[2], gains[3],
                     gains[4], gains[5], gains[6], u, s, v_eq, v_s, rhs, g1_f2_bar, work)
    residual_perturbation_into(y_ddot_measured, v_eq, v_s, epsilon)


class RotationalLoop:
    """The inner loop's signals and state. `signals`, if given, is a `fc.quadrotor.cascade`
    diagnostics bus whose "inner" views are used (the loop writes straight into the log's
    vector)."""

    def __init__(self, gains: SlidingModeGains, model: ControllerModel, incremental: bool, step_s: float,
                 signals=None) -> None:
        self.incremental = incremental
        self.model = model
        self.step_s = step_s
        self.gains = gains.kernel_table
        self.inertia = np.ascontiguousarray(model.inertia_kg_m2)
        self.inertia_inv = np.ascontiguousarray(model.inertia_inv_kg_m2)
        view = (lambda name: signals.view(f"inner.{name}")) if signals is not None else (lambda name: np.zeros(4))
        self.e = view("e")
        self.e_dot = view("e_dot")
        self.y_ddot_0 = view("y_ddot_0")
        self.delta_u = view("delta_u")  # Δu of Eq. (14); 0 for NTSMC
        self.epsilon = view("epsilon")
        s, v_eq, v_s, u = view("s"), view("v_eq"), view("v_s"), view("rotor_speed_sq_cmd")
        self.out = (INTSMCOutput(u, self.delta_u, s, v_eq, v_s) if incremental else NTSMCOutput(u, s, v_eq, v_s))
        self.g1 = np.eye(4)
        self._e_dot = np.zeros((3, 3))
        self.y_r_ddot = np.zeros(4)
        self.drift = np.zeros(4)  # [Ė Ω; 0]
        self.f2_bar = np.zeros(4)
        self.y_ddot_measured = np.zeros(4)
        self.eta_dot = np.zeros(3)
        self.thrust_state = np.array([0.0, 0.0, math.nan])  # THRUST_RATE_ERROR, THRUST_ERROR, LAST_THRUST_REF
        self._rhs = np.zeros(4)
        self._g1_f2_bar = np.zeros(4)
        self._work = np.zeros((4, 4))

    @property
    def thrust_rate_error(self) -> float:
        """∫(T − T_r)/m."""
        return float(self.thrust_state[THRUST_RATE_ERROR])

    @property
    def thrust_error(self) -> float:
        """∫∫(T − T_r)/m."""
        return float(self.thrust_state[THRUST_ERROR])

    def reset(self) -> None:
        self.thrust_state[:] = (0.0, 0.0, math.nan)

    def step(self, est: Estimate, eta_c: np.ndarray, eta_c_dot: np.ndarray, eta_c_ddot: np.ndarray,
             thrust_per_mass_ref: float, terms: IncrementalTerms) -> np.ndarray:
        out = self.out
        rotational_kernel(
            est.euler_rad, est.rate_body_rad_s, est.specific_force_body_m_s2, terms.rate_dot_raw, terms.rate_dot_0,
            terms.thrust_per_mass_0, terms.rotor_speed_sq_0, eta_c, eta_c_dot, eta_c_ddot, thrust_per_mass_ref,
            self.incremental, self.gains, self.model.g2, self.inertia, self.inertia_inv, self.step_s,
            self.thrust_state, self.g1, self._e_dot, self.eta_dot, self.drift, self.y_r_ddot, self.y_ddot_measured,
            self.f2_bar, self.e, self.e_dot, out.s, out.v_eq, out.v_s, self.y_ddot_0, out.u, self.delta_u,
            self.epsilon, self._rhs, self._g1_f2_bar, self._work,
        )
        return out.u
