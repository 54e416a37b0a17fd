"""Airframe description: the one place where rotor numbering, geometry and spin are defined.

The plant (the "real" vehicle) and the flight controller (its simplified model) must agree on
this table, so both build their matrices from it. Numbers are the paper's Table 1 and the nominal
hover coefficients of docs/plant.md, "Rigid body and rotors".

Rotor numbering follows the paper's Eq. (33) (rows Mx, My, Mz, T):
    [-b k1,  b k2,  b k3, -b k4]
    [ l k1,  l k2, -l k3, -l k4]
    [ λ1,   -λ2,    λ3,   -λ4  ]
    [ k1,    k2,    k3,    k4  ]
so in body FRD rotor 1 is front right, 2 front left, 3 rear left, 4 rear right, and the yaw
reaction torque of rotor i has sign s_i = (+1, -1, +1, -1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Position pattern of Eq. (33): x = ±l (forward), y = ±b (right) in body FRD.
_X_SIGN = (1.0, 1.0, -1.0, -1.0)
_Y_SIGN = (1.0, -1.0, -1.0, 1.0)
# Sign of each rotor's yaw reaction torque on the body (third row of Eq. (33)).
_YAW_SIGN = (1.0, -1.0, 1.0, -1.0)


@dataclass(frozen=True)
class Airframe:
    """Rigid-body, geometry and rotor data of a quadrotor in the paper's X layout."""

    name: str = "bebop2"
    mass_kg: float = 0.389
    # Inertia about the body FRD axes at the centre of mass (paper Table 1).
    ixx_kg_m2: float = 0.000906
    iyy_kg_m2: float = 0.001242
    izz_kg_m2: float = 0.002054
    ixz_kg_m2: float = 1.42e-5
    rotor_inertia_kg_m2: float = 3.39e-6  # Ip, one rotor about its spin axis
    arm_lateral_m: float = 0.0775  # b: |y| of each hub
    arm_longitudinal_m: float = 0.0975  # l: |x| of each hub
    rotor_radius_paper_m: float = 0.064  # R of Table 1 (documentation only)
    # Radius the identified aerodynamic coefficients are defined with (docs/plant.md, "Identified
    # aerodynamics": a choice).
    rotor_radius_aero_m: float = 0.075
    # Nominal hover coefficients of the identified model at zero advance ratio.
    thrust_coeff_n_per_rad2_s2: float = 1.90e-6  # k: T_i = k ω_i²
    torque_coeff_nm_per_rad2_s2: float = 2.07e-8  # λ: |N_i| = λ ω_i²
    rotor_speed_min_rad_s: float = 300.0
    rotor_speed_max_rad_s: float = 1200.0
    rotor_time_constant_s: float = 0.02
    gravity_m_s2: float = 9.81
    yaw_sign: tuple[float, float, float, float] = field(default=_YAW_SIGN)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """Full body inertia (kg·m²). The product of inertia enters with a minus sign."""
        return np.array(
            [
                [self.ixx_kg_m2, 0.0, -self.ixz_kg_m2],
                [0.0, self.iyy_kg_m2, 0.0],
                [-self.ixz_kg_m2, 0.0, self.izz_kg_m2],
            ]
        )

    @property
    def rotor_positions_m(self) -> np.ndarray:
        """Hub positions (4 × 3) in body FRD, hubs in the plane of the centre of mass."""
        return np.array(
            [
                [sx * self.arm_longitudinal_m, sy * self.arm_lateral_m, 0.0]
                for sx, sy in zip(_X_SIGN, _Y_SIGN)
            ]
        )

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Equal rotor speed whose nominal thrust equals the weight."""
        return float(np.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_per_rad2_s2)))

    def control_effectiveness(
        self,
        thrust_coeffs: np.ndarray | None = None,
        torque_coeffs: np.ndarray | None = None,
        arm_lateral_m: float | None = None,
        arm_longitudinal_m: float | None = None,
    ) -> np.ndarray:
        """G_m of Eq. (33): [Mx, My, Mz, T] = G_m ω².

        Per-rotor coefficients may be given (faults scale them, the controller's model scales
        them by uncertainty factors); the defaults are the nominal ones.
        """
        k = np.full(4, self.thrust_coeff_n_per_rad2_s2) if thrust_coeffs is None else np.asarray(thrust_coeffs, float)
        lam = np.full(4, self.torque_coeff_nm_per_rad2_s2) if torque_coeffs is None else np.asarray(torque_coeffs, float)
        b = self.arm_lateral_m if arm_lateral_m is None else arm_lateral_m
        l = self.arm_longitudinal_m if arm_longitudinal_m is None else arm_longitudinal_m
        y_sign = np.array(_Y_SIGN)
        x_sign = np.array(_X_SIGN)
        s = np.array(self.yaw_sign)
        # Mx = Σ -y_i T_i, My = Σ x_i T_i, Mz = Σ s_i λ_i ω_i².
        return np.vstack([-y_sign * b * k, x_sign * l * k, s * lam, k])


BEBOP2 = Airframe()
