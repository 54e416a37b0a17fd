"""Identified aerodynamic model of the Parrot Bebop 2 (rotor and airframe terms).

Equations and coefficients: docs/plant.md, section "Identified aerodynamics" (S. Sun et al.,
TU Delft wind-tunnel identification). All quantities in body FRD, SI units.
Rotor faults (paper §4.3) scale each rotor's thrust, torque, in-plane force and hub moments by its
effectiveness μ_i.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from plant_sitl.physics.jit import jit

AIR_DENSITY_KG_M3 = 1.225
ADVANCE_RATIO_MAX = 0.6  # the identification's validity range; the polynomial is clipped there
AIRFRAME_MIN_AIRSPEED_M_S = 0.01  # below this the airframe terms are zero (direction undefined)


@dataclass(frozen=True)
class AeroCoefficients:
    """Coefficients of the identified model, in the regressor order of docs/plant.md."""

    k_ct: tuple[float, ...] = (
        0.0156087, -0.0552037, 0.683737, -2.23867, 3.04876, -1.51514, -0.014453, 0.456642,
        -0.524512, 0.233113, -0.0258479, 0.040081, -0.0115552, -0.00223122, -0.0225366, 0.00336036,
    )
    k_cq: tuple[float, ...] = (
        -0.00226663, -0.00112723, 0.00367558, -0.100845, 0.22599, -0.146257, -0.0030488,
        -0.0074756, -0.11113, 0.121542, 0.00335626, 0.00363403, -0.00728801, 0.00116296,
        0.00257344, -0.000680564,
    )
    k1: tuple[float, float] = (0.8383, -2.8537)  # airframe vertical force T0
    k2: tuple[float, float] = (0.0300102, -0.0891891)  # airframe X0
    k3: tuple[float, float] = (-0.509321, 0.399665)  # airframe Y0
    k4: float = -3.96215e-5  # rotor in-plane force, along the local airspeed
    k5: float = 2.29259e-5  # rotor in-plane force, across the local airspeed
    k6: float = 4.64449e-6  # hub moment
    k7: float = -9.66106e-7  # hub moment, spin dependent
    k8: tuple[float, ...] = (0.0117443, -0.000497831, 0.0168769, -0.0264817, 0.0624349, -0.0456888)
    k9: tuple[float, ...] = (-0.0846259, 0.276463, 0.101883, -0.194186, 0.0362842, 0.0197868)
    k10: tuple[float, ...] = (-0.0307292, 0.0759085, -0.013399, -0.0450668, 0.015522, -0.00572197)


class AeroTables(NamedTuple):
    """The coefficients as arrays, the form the compiled model takes."""

    k_ct: np.ndarray
    k_cq: np.ndarray
    airframe_force: np.ndarray  # 3 × 2: rows k1, k2, k3
    rotor_inplane: np.ndarray  # k4, k5, k6, k7
    airframe_moment: np.ndarray  # 3 × 6: rows k8, k9, k10


def make_tables(c: AeroCoefficients | None = None) -> AeroTables:
    c = AeroCoefficients() if c is None else c
    return AeroTables(
        k_ct=np.array(c.k_ct),
        k_cq=np.array(c.k_cq),
        airframe_force=np.array([c.k1, c.k2, c.k3]),
        rotor_inplane=np.array([c.k4, c.k5, c.k6, c.k7]),
        airframe_moment=np.array([c.k8, c.k9, c.k10]),
    )


@jit
def _regressor(alpha: float, mu: float, out: np.ndarray) -> None:
    """P(α, μ) = [1, μ, μ², μ³, μ⁴, μ⁵, μα, μ²α, μ³α, μ⁴α, μα², μ²α², μ³α², μα³, μ²α³, μα⁴]."""
    mu2 = mu * mu
    mu3 = mu2 * mu
    a2 = alpha * alpha
    out[0] = 1.0
    out[1] = mu
    out[2] = mu2
    out[3] = mu3
    out[4] = mu3 * mu
    out[5] = mu3 * mu2
    out[6] = mu * alpha
    out[7] = mu2 * alpha
    out[8] = mu3 * alpha
    out[9] = mu3 * mu * alpha
    out[10] = mu * a2
    out[11] = mu2 * a2
    out[12] = mu3 * a2
    out[13] = mu * a2 * alpha
    out[14] = mu2 * a2 * alpha
    out[15] = mu * a2 * a2


@jit
def _ct_cq(alpha: float, mu: float, k_ct: np.ndarray, k_cq: np.ndarray) -> tuple[float, float]:
    """(P(α, μ)·kCt, P(α, μ)·kCq): `_regressor` and the two dot products, summed in index order,
    without the regressor array (the same operations, hence the same bits)."""
    mu2 = mu * mu
    mu3 = mu2 * mu
    a2 = alpha * alpha
    r4 = mu3 * mu
    r5 = mu3 * mu2
    r6 = mu * alpha
    r7 = mu2 * alpha
    r8 = mu3 * alpha
    r9 = mu3 * mu * alpha
    r10 = mu * a2
    r11 = mu2 * a2
    r12 = mu3 * a2
    r13 = mu * a2 * alpha
    r14 = mu2 * a2 * alpha
    r15 = mu * a2 * a2
    ct = 0.0
    cq = 0.0
    ct += 1.0 * k_ct[0]
    cq += 1.0 * k_cq[0]
    ct += mu * k_ct[1]
    cq += mu * k_cq[1]
    ct += mu2 * k_ct[2]
    cq += mu2 * k_cq[2]
    ct += mu3 * k_ct[3]
    cq += mu3 * k_cq[3]
    ct += r4 * k_ct[4]
    cq += r4 * k_cq[4]
    ct += r5 * k_ct[5]
    cq += r5 * k_cq[5]
    ct += r6 * k_ct[6]
    cq += r6 * k_cq[6]
    ct += r7 * k_ct[7]
    cq += r7 * k_cq[7]
    ct += r8 * k_ct[8]
    cq += r8 * k_cq[8]
    ct += r9 * k_ct[9]
    cq += r9 * k_cq[9]
    ct += r10 * k_ct[10]
    cq += r10 * k_cq[10]
    ct += r11 * k_ct[11]
    cq += r11 * k_cq[11]
    ct += r12 * k_ct[12]
    cq += r12 * k_cq[12]
    ct += r13 * k_ct[13]
    cq += r13 * k_cq[13]
    ct += r14 * k_ct[14]
    cq += r14 * k_cq[14]
    ct += r15 * k_ct[15]
    cq += r15 * k_cq[15]
    return ct, cq


@jit
def _p3_dot(x1: float, x2: float, k: np.ndarray) -> float:
    """P3(x1, x2)·k with P3 = [x1, x1², x1·x2, x1³, x1·x2², x1²·x2]."""
    return (
        k[0] * x1
        + k[1] * x1 * x1
        + k[2] * x1 * x2
        + k[3] * x1 * x1 * x1
        + k[4] * x1 * x2 * x2
        + k[5] * x1 * x1 * x2
    )


@jit
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@jit
def aero_forces_moments(
    airspeed_body: np.ndarray,
    rate_body: np.ndarray,
    rotor_speed: np.ndarray,
    effectiveness: np.ndarray,
    rotor_pos: np.ndarray,
    model_spin_sign: np.ndarray,
    radius_m: float,
    frame_area_m2: float,
    tables: AeroTables,
    rotor_force: np.ndarray,
    rotor_moment: np.ndarray,
    aero_force: np.ndarray,
    aero_moment: np.ndarray,
) -> None:
    """Evaluate the identified model; write the results into the four output vectors.

    rotor_force/rotor_moment: the rotors' axial thrust and reaction torque (the paper's F_c, M_c,
    with the identified Ct(α, μ), Cq(α, μ) instead of constant k, λ).
    aero_force/aero_moment: everything else aerodynamic (rotor in-plane forces, hub moments and
    the airframe terms), the paper's F_a, M_a.
    `model_spin_sign` is SN_i of the identified model (= −s_i, see docs/plant.md).
    """
    area = math.pi * radius_m * radius_m
    dyn = AIR_DENSITY_KG_M3 * radius_m * radius_m * area  # ρ R² A, times ω² gives thrust / Ct
    k4 = tables.rotor_inplane[0]
    k5 = tables.rotor_inplane[1]
    k6 = tables.rotor_inplane[2]
    k7 = tables.rotor_inplane[3]
    for j in range(3):
        rotor_force[j] = 0.0
        rotor_moment[j] = 0.0
        aero_force[j] = 0.0
        aero_moment[j] = 0.0
    for i in range(4):
        xi = rotor_pos[i, 0]
        yi = rotor_pos[i, 1]
        zi = rotor_pos[i, 2]
        # Local airspeed at the hub: V_i = V_a + Ω × d_i.
        u = airspeed_body[0] + rate_body[1] * zi - rate_body[2] * yi
        v = airspeed_body[1] + rate_body[2] * xi - rate_body[0] * zi
        w = airspeed_body[2] + rate_body[0] * yi - rate_body[1] * xi
        w_rotor = rotor_speed[i]
        if w_rotor < 0.0:
            w_rotor = 0.0
        speed = math.sqrt(u * u + v * v + w * w)
        tip_speed = w_rotor * radius_m
        # At ω → 0 the ratio is undefined but every rotor term carries ω or ω², so μ = 0 is exact.
        mu = 0.0
        if tip_speed > 1e-9:
            mu = min(speed / tip_speed, ADVANCE_RATIO_MAX)
        horizontal = math.sqrt(u * u + v * v)
        alpha = math.atan2(w, horizontal)  # atan(w/√(u²+v²)), and 0 for the 0/0 case
        ct, cq = _ct_cq(alpha, mu, tables.k_ct, tables.k_cq)
        if ct < 0.0:
            ct = 0.0  # the polynomial goes negative in fast axial climb; a rotor cannot pull down
        eff = effectiveness[i]
        sn = model_spin_sign[i]
        w2 = w_rotor * w_rotor
        thrust = eff * ct * dyn * w2
        torque = eff * sn * cq * dyn * w2 * radius_m
        fx = eff * (k4 * u * w_rotor + sn * k5 * v * w_rotor)
        fy = eff * (-sn * k5 * u * w_rotor + k4 * v * w_rotor)
        hub_l = eff * (sn * k7 * u * w_rotor - k6 * v * w_rotor)
        hub_m = eff * (k6 * u * w_rotor + sn * k7 * v * w_rotor)
        rotor_force[2] -= thrust
        rotor_moment[0] -= yi * thrust
        rotor_moment[1] += xi * thrust
        rotor_moment[2] += torque
        aero_force[0] += fx
        aero_force[1] += fy
        aero_moment[0] += hub_l
        aero_moment[1] += hub_m
        aero_moment[2] += xi * fy - yi * fx

    # Airframe terms, from the body airspeed's direction and dynamic pressure.
    va = math.sqrt(
        airspeed_body[0] * airspeed_body[0]
        + airspeed_body[1] * airspeed_body[1]
        + airspeed_body[2] * airspeed_body[2]
    )
    if va >= AIRFRAME_MIN_AIRSPEED_M_S:
        ub = airspeed_body[0] / va
        vb = airspeed_body[1] / va
        wb = airspeed_body[2] / va
        qs = 0.5 * AIR_DENSITY_KG_M3 * va * va * frame_area_m2
        kf = tables.airframe_force
        t0 = -(kf[0, 0] * abs(wb) + kf[0, 1] * wb * wb) * qs * _sign(wb)
        x0 = (kf[1, 0] * abs(ub) + kf[1, 1] * ub * ub) * qs * _sign(ub)
        y0 = (kf[2, 0] * abs(vb) + kf[2, 1] * vb * vb) * qs * _sign(vb)
        km = tables.airframe_moment
        l0 = _p3_dot(abs(vb), wb, km[0]) * qs * _sign(vb)
        m0 = _p3_dot(abs(ub), wb, km[1]) * qs * _sign(ub)
        n0 = _p3_dot(abs(vb), abs(ub), km[2]) * qs * _sign(vb) * _sign(ub)
        aero_force[0] += x0
        aero_force[1] += y0
        aero_force[2] -= t0
        aero_moment[0] += l0
        aero_moment[1] += m0
        aero_moment[2] += n0
