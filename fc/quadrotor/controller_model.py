"""The controllers' simplified model of the quadrotor (paper §4.1, Table 2, Eq. (33), Eq. (35)).

Both NTSMC (Eq. (7), needs Ḡ2 and f̄2) and INTSMC (Eq. (14), needs only Ḡ2) design on this model.
It contains no aerodynamics, gyroscopic or actuator effects, and it is built once from the
nominal airframe multiplied by the paper's uncertainty factors

    Ī_v = diag(1.5, 1.3, 0.7)·I_v,  b̄ = 0.8 b,  l̄ = 0.6 l,  m̄ = 1.5 m,  λ̄_i = 0.6 λ_i,  k̄_i = 1.5 k_i.

It is never updated when rotors fail (§4.3: "constant Ḡ_m and Ī_v are consistently used by both
controllers in spite of faults"); its arrays are read-only to make that invariant hard to break.

Rotational loop (docs/controller.md, "The cascade"; Eq. (35)), with u = ω² (rad²/s²):
    [Ω̇; T/m] = f̄2(Ω) + Ḡ2 ω²,   Ḡ2 = diag(Ī_v⁻¹, 1/m̄) Ḡ_m,   f̄2(Ω) = [−Ī_v⁻¹ Ω × (Ī_v Ω); 0].

**Choice — the product of inertia Ixz is dropped by default.** Table 1 lists Ixz = 1.42e-5 kg·m²,
but (i) its coupling is small: Ixz/√(Ix Iz) ≈ 0.010, two orders of magnitude below the 30–50 %
inertia errors the paper injects on purpose; (ii) the paper's own formula diag(1.5, 1.3, 0.7)·I_v
applied to the full matrix gives a *non-symmetric* "inertia" (row x scaled by 1.5, row z by 0.7,
so Ī_xz ≠ Ī_zx), which is not an inertia tensor, and the paper does not say how it would be
symmetrised; (iii) the paper calls the model "simplified" and Ī_v = diag(·)·I_v reads most
naturally as a diagonal model. The plant keeps the full matrix, so Ixz is one more unmodelled
effect. `keep_product_of_inertia=True` keeps it, scaled by √(f_x f_z) — the symmetric choice that
keeps the correlation Ixz/√(Ix Iz), and hence positive definiteness, unchanged — for ablations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fc.jit import jit
from sitl_common.uncertainty import PAPER_FACTORS, UncertaintyFactors
from sitl_common.airframe import Airframe

FloatArray = npt.NDArray[np.float64]




@jit
def f2_bar_kernel(p, q, r, inertia, inertia_inv, out):
    """f̄2(Ω) = [−Ī_v⁻¹ Ω × (Ī_v Ω); 0] (Table 2; Eq. (32b) with Ω̃ = skew(Ω)), in rad/s², m/s²."""
    hx = inertia[0, 0] * p + inertia[0, 1] * q + inertia[0, 2] * r  # angular momentum Ī_v Ω
    hy = inertia[1, 0] * p + inertia[1, 1] * q + inertia[1, 2] * r
    hz = inertia[2, 0] * p + inertia[2, 1] * q + inertia[2, 2] * r
    cx = q * hz - r * hy  # Ω × (Ī_v Ω)
    cy = r * hx - p * hz
    cz = p * hy - q * hx
    out[0] = -(inertia_inv[0, 0] * cx + inertia_inv[0, 1] * cy + inertia_inv[0, 2] * cz)
    out[1] = -(inertia_inv[1, 0] * cx + inertia_inv[1, 1] * cy + inertia_inv[1, 2] * cz)
    out[2] = -(inertia_inv[2, 0] * cx + inertia_inv[2, 1] * cy + inertia_inv[2, 2] * cz)
    out[3] = 0.0  # the thrust channel has no drift (Eq. (35))


def _frozen(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ControllerModel:
    """m̄, Ī_v, Ḡ_m, Ḡ2 and their inverses, computed once (construct with `from_airframe`).

    All arrays are read-only. Units: mass kg, inertia kg·m², Ḡ_m maps ω² (rad²/s²) to
    [Mx, My, Mz] (N·m) and T (N); Ḡ2 maps ω² to [Ω̇ (rad/s²); T/m (m/s²)].
    """

    mass_kg: float
    inertia_kg_m2: FloatArray  # Ī_v, 3 × 3
    inertia_inv_kg_m2: FloatArray  # Ī_v⁻¹ (units 1/(kg·m²))
    g_m: FloatArray  # Ḡ_m of Eq. (33), 4 × 4
    g_m_inv: FloatArray  # Ḡ_m⁻¹
    g2: FloatArray  # Ḡ2 = diag(Ī_v⁻¹, 1/m̄) Ḡ_m, 4 × 4 (Table 2, Eq. (35))
    g2_inv: FloatArray  # Ḡ2⁻¹ = Ḡ_m⁻¹ diag(Ī_v, m̄)
    thrust_coeff_n_per_rad2_s2: float  # k̄
    torque_coeff_nm_per_rad2_s2: float  # λ̄
    arm_lateral_m: float  # b̄
    arm_longitudinal_m: float  # l̄
    gravity_m_s2: float
    factors: UncertaintyFactors
    airframe_name: str

    @classmethod
    def from_airframe(
        cls,
        airframe: Airframe,
        factors: UncertaintyFactors = PAPER_FACTORS,
        *,
        keep_product_of_inertia: bool = False,
    ) -> ControllerModel:
        """Apply the uncertainty factors of paper §4.1 to the nominal airframe."""
        fx, fy, fz = factors.inertia_xyz
        # Ixz enters the airframe's inertia matrix with a minus sign (Airframe.inertia_matrix).
        ixz = -airframe.ixz_kg_m2 * math.sqrt(fx * fz) if keep_product_of_inertia else 0.0
        inertia = np.array(
            [
                [fx * airframe.ixx_kg_m2, 0.0, ixz],
                [0.0, fy * airframe.iyy_kg_m2, 0.0],
                [ixz, 0.0, fz * airframe.izz_kg_m2],
            ]
        )
        inertia_inv = np.linalg.inv(inertia)
        mass_kg = factors.mass * airframe.mass_kg
        k_bar = factors.thrust_coeff * airframe.thrust_coeff_n_per_rad2_s2
        lam_bar = factors.torque_coeff * airframe.torque_coeff_nm_per_rad2_s2
        b_bar = factors.arm_lateral * airframe.arm_lateral_m
        l_bar = factors.arm_longitudinal * airframe.arm_longitudinal_m
        # Eq. (33) with k̄, λ̄, b̄, l̄: the shared airframe code owns rotor numbering and signs.
        g_m = airframe.control_effectiveness(
            thrust_coeffs=np.full(4, k_bar),
            torque_coeffs=np.full(4, lam_bar),
            arm_lateral_m=b_bar,
            arm_longitudinal_m=l_bar,
        )
        g_m_inv = np.linalg.inv(g_m)
        # Eq. (35): the first three rows are divided by Ī_v (a matrix), the thrust row by m̄.
        scale = np.zeros((4, 4))
        scale[:3, :3] = inertia_inv
        scale[3, 3] = 1.0 / mass_kg
        g2 = scale @ g_m
        unscale = np.zeros((4, 4))
        unscale[:3, :3] = inertia
        unscale[3, 3] = mass_kg
        # Composed from exact factors rather than inv(g2): no extra conditioning loss.
        g2_inv = g_m_inv @ unscale
        return cls(
            mass_kg=mass_kg,
            inertia_kg_m2=_frozen(inertia),
            inertia_inv_kg_m2=_frozen(inertia_inv),
            g_m=_frozen(g_m),
            g_m_inv=_frozen(g_m_inv),
            g2=_frozen(g2),
            g2_inv=_frozen(g2_inv),
            thrust_coeff_n_per_rad2_s2=k_bar,
            torque_coeff_nm_per_rad2_s2=lam_bar,
            arm_lateral_m=b_bar,
            arm_longitudinal_m=l_bar,
            gravity_m_s2=airframe.gravity_m_s2,
            factors=factors,
            airframe_name=airframe.name,
        )

    def f2_bar(self, body_rate_rad_s: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """f̄2(Ω) = [−Ī_v⁻¹ Ω × (Ī_v Ω); 0] (`f2_bar_kernel`), in rad/s², m/s².

        Fills and returns `out` (a 4-vector) if given.
        """
        result = np.empty(4) if out is None else out
        f2_bar_kernel(float(body_rate_rad_s[0]), float(body_rate_rad_s[1]), float(body_rate_rad_s[2]),
                      self.inertia_kg_m2, self.inertia_inv_kg_m2, result)
        return result

    @property
    def hover_rotor_speed_sq_rad2_s2(self) -> float:
        """Equal ω² whose modelled thrust 4 k̄ ω² equals the modelled weight m̄ g."""
        return self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_per_rad2_s2)
