"""Translational (outer) loop, paper §3.2: Eq. (31) in the form of Eq. (1) with n = 3,
x1 = P, x2 = V, G1 = G2 = I, f2 = g, d = L_IB F_a/m, control u_tr = L_IB F_c/m (m/s², NED).

NTSMC, Eq. (7):   u_tr = v_eq + v_s − g                      (model: f̄2 = g, Ḡ2 = I)
INTSMC, Eq. (14): u_tr = u_tr,0 + v_eq + v_s − P̈0            (sensors: P̈0 and u_tr,0)
Neither needs the mass: u_tr is an acceleration. The aerodynamic force is the disturbance d; the
incremental law measures it through P̈0 − u_tr,0.
"""

from __future__ import annotations

import numpy as np

from fc.estimation.incremental import IncrementalTerms
from fc.smc import INTSMC, NTSMC, INTSMCOutput, NTSMCOutput, SlidingModeGains, residual_perturbation
from fc.state import Estimate, Reference

GRAVITY_NED_M_S2 = np.array([0.0, 0.0, 9.81])


class TranslationalLoop:
    def __init__(self, gains: SlidingModeGains, incremental: bool) -> None:
        self.incremental = incremental
        self._law = INTSMC(gains) if incremental else NTSMC(gains)
        self.out = INTSMCOutput.allocate(3) if incremental else NTSMCOutput.allocate(3)
        self.e = np.zeros(3)
        self.e_dot = np.zeros(3)
        self.delta_u = self.out.delta_u if incremental else np.zeros(3)  # Δu of Eq. (14); 0 for NTSMC
        self.epsilon = np.zeros(3)  # residual perturbation ε = P̈ − (v_eq + v_s), Eq. (8)/(15)
        self.u_tr = self.out.u

    def step(self, est: Estimate, ref: Reference, terms: IncrementalTerms) -> np.ndarray:
        np.subtract(est.position_ned_m, ref.position_ned_m, out=self.e)
        np.subtract(est.velocity_ned_m_s, ref.velocity_ned_m_s, out=self.e_dot)
        if self.incremental:
            self._law.compute(
                self.e, self.e_dot, ref.accel_ned_m_s2, terms.accel_ned_0, terms.thrust_vector_0, out=self.out
            )
        else:
            self._law.compute(self.e, self.e_dot, ref.accel_ned_m_s2, f2_bar=GRAVITY_NED_M_S2, out=self.out)
        residual_perturbation(est.accel_ned_m_s2, self.out.v_eq, self.out.v_s, out=self.epsilon)
        return self.out.u
