"""6-DOF rigid-body and rotor dynamics of the plant, integrated with classical RK4.

State vector (17): position NED (m) 0:3, velocity NED (m/s) 3:6, attitude quaternion body → NED
(w, x, y, z) 6:10, body rates FRD (rad/s) 10:13, rotor speeds (rad/s) 13:17.

Equations (docs/plant.md, "Frames" and "Rigid body and rotors"; paper Eq. (31)–(32)):
    Ṗ = V,   m V̇ = m g + L_IB F,   q̇ = ½ q ⊗ (0, Ω),   I Ω̇ = −Ω × (I Ω) + M,
    ω̇_i = (ω_cmd,i − ω_i) / τ   (first-order actuator, paper §4),
with F, M the sum of rotor, aerodynamic and gyroscopic parts. Inputs (rotor commands, rotor
effectiveness, wind) are held constant over one integration step.

Speed (bench/plant_step.py): the kernels allocate nothing and call no BLAS. Crossing from Python
into numba costs about 50 ns per array argument but microseconds for a tuple of arrays, so the
plant's hot path (`integrate_kernel`, `evaluate_kernel`) takes the body constants packed in one
float array (`pack_constants`) and rebuilds the `BodyConstants` view inside compiled code.
The 3 × 3 matrix–vector products are written out as the fused multiply-add chains that
OpenBLAS's dgemv computes for `A @ x` (`_mv`) and `A.T @ x` (`_mtv`) — the calls this code used
before — so trajectories are bit-identical to that version (checked on an AVX2/FMA machine).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from plant_sitl.physics.aerodynamics import AeroTables, aero_forces_moments
from plant_sitl.physics.jit import fma, jit

STATE_SIZE = 17
POS, VEL, QUAT, RATE, ROTOR = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 17)

# Breakdown vector written by `derivative` (body FRD): what the log shows as forces and moments.
BREAKDOWN_SIZE = 24
# 0:3 rotor force, 3:6 rotor moment, 6:9 aero force, 9:12 aero moment, 12:15 gyroscopic moment,
# 15:18 airspeed, 18:21 specific force (what an accelerometer measures, m/s²), 21:24 angular
# acceleration (rad/s²).
BD_ROTOR_FORCE, BD_ROTOR_MOMENT = slice(0, 3), slice(3, 6)
BD_AERO_FORCE, BD_AERO_MOMENT, BD_GYRO_MOMENT = slice(6, 9), slice(9, 12), slice(12, 15)
BD_AIRSPEED, BD_SPECIFIC_FORCE, BD_ANGULAR_ACCEL = slice(15, 18), slice(18, 21), slice(21, 24)

# Scratch rows `rk4_step` / `integrate_kernel` need: k1, k2, k3, k4, the stage state.
RK4_WORK_SHAPE = (5, STATE_SIZE)


class BodyConstants(NamedTuple):
    """Everything the compiled derivative needs besides the state and inputs."""

    mass_kg: float
    gravity_m_s2: float
    inertia: np.ndarray  # 3 × 3, kg·m²
    inertia_inv: np.ndarray  # 3 × 3
    rotor_inertia_kg_m2: float
    rotor_time_constant_s: float
    rotor_pos: np.ndarray  # 4 × 3, body FRD, m
    yaw_sign: np.ndarray  # s_i of Eq. (33)
    model_spin_sign: np.ndarray  # SN_i = −s_i of the identified model
    radius_m: float
    frame_area_m2: float  # S = 4 b l
    aerodynamics_on: bool
    gyroscopic_on: bool
    tables: AeroTables


# ------------------------------------------------------------------ packed constants
# Layout of `pack_constants`: scalars, then the arrays in C order.
_P_MASS, _P_G, _P_INERTIA, _P_INERTIA_INV = 0, 1, 2, 11
_P_ROTOR_INERTIA, _P_TAU, _P_ROTOR_POS, _P_YAW_SIGN, _P_SPIN_SIGN = 20, 21, 22, 34, 38
_P_RADIUS, _P_AREA, _P_AERO_ON, _P_GYRO_ON = 42, 43, 44, 45
_P_K_CT, _P_K_CQ, _P_AF_FORCE, _P_INPLANE, _P_AF_MOMENT = 46, 62, 78, 84, 88
PACKED_SIZE = 106


def pack_constants(c: BodyConstants) -> np.ndarray:
    """The constants as one float64 vector (the form the hot-path kernels take)."""
    p = np.zeros(PACKED_SIZE)
    p[_P_MASS] = c.mass_kg
    p[_P_G] = c.gravity_m_s2
    p[_P_INERTIA:_P_INERTIA + 9] = np.asarray(c.inertia, dtype=float).reshape(9)
    p[_P_INERTIA_INV:_P_INERTIA_INV + 9] = np.asarray(c.inertia_inv, dtype=float).reshape(9)
    p[_P_ROTOR_INERTIA] = c.rotor_inertia_kg_m2
    p[_P_TAU] = c.rotor_time_constant_s
    p[_P_ROTOR_POS:_P_ROTOR_POS + 12] = np.asarray(c.rotor_pos, dtype=float).reshape(12)
    p[_P_YAW_SIGN:_P_YAW_SIGN + 4] = c.yaw_sign
    p[_P_SPIN_SIGN:_P_SPIN_SIGN + 4] = c.model_spin_sign
    p[_P_RADIUS] = c.radius_m
    p[_P_AREA] = c.frame_area_m2
    p[_P_AERO_ON] = 1.0 if c.aerodynamics_on else 0.0
    p[_P_GYRO_ON] = 1.0 if c.gyroscopic_on else 0.0
    t = c.tables
    p[_P_K_CT:_P_K_CT + 16] = t.k_ct
    p[_P_K_CQ:_P_K_CQ + 16] = t.k_cq
    p[_P_AF_FORCE:_P_AF_FORCE + 6] = np.asarray(t.airframe_force, dtype=float).reshape(6)
    p[_P_INPLANE:_P_INPLANE + 4] = t.rotor_inplane
    p[_P_AF_MOMENT:_P_AF_MOMENT + 18] = np.asarray(t.airframe_moment, dtype=float).reshape(18)
    return p


@jit
def _unpack_constants(p: np.ndarray) -> BodyConstants:
    """`BodyConstants` whose arrays are views into the packed vector (no copy, no allocation)."""
    tables = AeroTables(
        p[_P_K_CT:_P_K_CT + 16],
        p[_P_K_CQ:_P_K_CQ + 16],
        p[_P_AF_FORCE:_P_AF_FORCE + 6].reshape((3, 2)),
        p[_P_INPLANE:_P_INPLANE + 4],
        p[_P_AF_MOMENT:_P_AF_MOMENT + 18].reshape((3, 6)),
    )
    return BodyConstants(
        p[_P_MASS],
        p[_P_G],
        p[_P_INERTIA:_P_INERTIA + 9].reshape((3, 3)),
        p[_P_INERTIA_INV:_P_INERTIA_INV + 9].reshape((3, 3)),
        p[_P_ROTOR_INERTIA],
        p[_P_TAU],
        p[_P_ROTOR_POS:_P_ROTOR_POS + 12].reshape((4, 3)),
        p[_P_YAW_SIGN:_P_YAW_SIGN + 4],
        p[_P_SPIN_SIGN:_P_SPIN_SIGN + 4],
        p[_P_RADIUS],
        p[_P_AREA],
        p[_P_AERO_ON] != 0.0,
        p[_P_GYRO_ON] != 0.0,
        tables,
    )


# ------------------------------------------------------------------ 3 × 3 products
@jit
def _mv(a: np.ndarray, i: int, x0: float, x1: float, x2: float) -> float:
    """(A @ x)[i], rounded as OpenBLAS dgemv ('N') does."""
    return 0.0 + fma(a[i, 2], x2, fma(a[i, 0], x0, a[i, 1] * x1))


@jit
def _mtv(a: np.ndarray, i: int, x0: float, x1: float, x2: float) -> float:
    """(A.T @ x)[i], rounded as OpenBLAS dgemv ('T') does."""
    return fma(a[2, i], x2, fma(a[1, i], x1, fma(a[0, i], x0, 0.0)))


@jit
def _dcm_entries(w: float, x: float, y: float, z: float) -> tuple:
    """L_IB of sitl_common.rotations.quat_to_dcm, as nine scalars (row-major)."""
    return (
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )


# ------------------------------------------------------------------ model
@jit
def _derivative(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    c: BodyConstants,
    dx: np.ndarray,
    breakdown: np.ndarray,
) -> None:
    w, qx, qy, qz = x[6], x[7], x[8], x[9]
    p, qq, r = x[10], x[11], x[12]
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = _dcm_entries(w, qx, qy, qz)
    # airspeed = L_IBᵀ (V − V_wind), body FRD
    rel0 = x[3] - wind_ned[0]
    rel1 = x[4] - wind_ned[1]
    rel2 = x[5] - wind_ned[2]
    breakdown[15] = fma(d20, rel2, fma(d10, rel1, fma(d00, rel0, 0.0)))
    breakdown[16] = fma(d21, rel2, fma(d11, rel1, fma(d01, rel0, 0.0)))
    breakdown[17] = fma(d22, rel2, fma(d12, rel1, fma(d02, rel0, 0.0)))

    rotor_force = breakdown[0:3]
    rotor_moment = breakdown[3:6]
    aero_force = breakdown[6:9]
    aero_moment = breakdown[9:12]
    aero_forces_moments(
        breakdown[15:18], x[10:13], x[13:17], effectiveness, c.rotor_pos, c.model_spin_sign, c.radius_m,
        c.frame_area_m2, c.tables, rotor_force, rotor_moment, aero_force, aero_moment,
    )
    if not c.aerodynamics_on:
        for j in range(6, 12):
            breakdown[j] = 0.0

    # Rotor speed dynamics, needed here for the spin-up reaction of the gyroscopic moment.
    tau = c.rotor_time_constant_s
    for i in range(4):
        dx[13 + i] = (rotor_cmd[i] - x[13 + i]) / tau
    # Gyroscopic moment (docs/plant.md, "Rigid body and rotors"):
    # Ω × [0, 0, Ip Σ s_i ω_i] + [0, 0, Ip Σ s_i ω̇_i];
    # a faulted rotor's contribution is scaled by its effectiveness like its other terms.
    h = 0.0
    h_dot = 0.0
    if c.gyroscopic_on:
        for i in range(4):
            h += c.yaw_sign[i] * effectiveness[i] * x[13 + i]
            h_dot += c.yaw_sign[i] * effectiveness[i] * dx[13 + i]
        h *= c.rotor_inertia_kg_m2
        h_dot *= c.rotor_inertia_kg_m2
    breakdown[12] = qq * h
    breakdown[13] = -p * h
    breakdown[14] = h_dot

    mass = c.mass_kg
    f0 = breakdown[0] + breakdown[6]
    f1 = breakdown[1] + breakdown[7]
    f2 = breakdown[2] + breakdown[8]
    m0 = breakdown[3] + breakdown[9] + breakdown[12]
    m1 = breakdown[4] + breakdown[10] + breakdown[13]
    m2 = breakdown[5] + breakdown[11] + breakdown[14]
    breakdown[18] = f0 / mass
    breakdown[19] = f1 / mass
    breakdown[20] = f2 / mass

    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    # V̇ = L_IB F / m + g
    dx[3] = (0.0 + fma(d02, f2, fma(d00, f0, d01 * f1))) / mass
    dx[4] = (0.0 + fma(d12, f2, fma(d10, f0, d11 * f1))) / mass
    dx[5] = (0.0 + fma(d22, f2, fma(d20, f0, d21 * f1))) / mass + c.gravity_m_s2
    # q̇ = ½ q ⊗ (0, Ω)
    dx[6] = 0.5 * (-qx * p - qy * qq - qz * r)
    dx[7] = 0.5 * (w * p + qy * r - qz * qq)
    dx[8] = 0.5 * (w * qq - qx * r + qz * p)
    dx[9] = 0.5 * (w * r + qx * qq - qy * p)
    # I Ω̇ = M − Ω × (I Ω)
    inertia = c.inertia
    h0 = _mv(inertia, 0, p, qq, r)
    h1 = _mv(inertia, 1, p, qq, r)
    h2 = _mv(inertia, 2, p, qq, r)
    e0 = m0 - (qq * h2 - r * h1)
    e1 = m1 - (r * h0 - p * h2)
    e2 = m2 - (p * h1 - qq * h0)
    inertia_inv = c.inertia_inv
    for i in range(3):
        dx[10 + i] = _mv(inertia_inv, i, e0, e1, e2)
        breakdown[21 + i] = dx[10 + i]


@jit
def derivative(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    c: BodyConstants,
    dx: np.ndarray,
    breakdown: np.ndarray,
) -> None:
    """dx = f(x, u); also fills `breakdown` with the force and moment parts at this state."""
    _derivative(x, rotor_cmd, effectiveness, wind_ned, c, dx, breakdown)


@jit
def _rk4(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    c: BodyConstants,
    dt_s: float,
    substeps: int,
    breakdown: np.ndarray,
    work: np.ndarray,
) -> None:
    h = dt_s / substeps
    half_h = 0.5 * h
    sixth_h = h / 6.0
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    n = x.shape[0]
    for _ in range(substeps):
        _derivative(x, rotor_cmd, effectiveness, wind_ned, c, k1, breakdown)
        for i in range(n):
            tmp[i] = x[i] + half_h * k1[i]
        _derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k2, breakdown)
        for i in range(n):
            tmp[i] = x[i] + half_h * k2[i]
        _derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k3, breakdown)
        for i in range(n):
            tmp[i] = x[i] + h * k3[i]
        _derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k4, breakdown)
        for i in range(n):
            x[i] += sixth_h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        norm = np.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        for i in range(6, 10):
            x[i] /= norm


@jit
def rk4_step(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    c: BodyConstants,
    dt_s: float,
    substeps: int,
    breakdown: np.ndarray,
) -> None:
    """Advance x in place by `substeps` RK4 steps of dt_s/substeps; renormalise the quaternion.
    `breakdown` is scratch space here; the caller evaluates the outputs at the new state."""
    work = np.empty(RK4_WORK_SHAPE)
    _rk4(x, rotor_cmd, effectiveness, wind_ned, c, dt_s, substeps, breakdown, work)


# ------------------------------------------------------------------ the plant's hot path
@jit
def integrate_kernel(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    packed: np.ndarray,
    dt_s: float,
    substeps: int,
    breakdown: np.ndarray,
    work: np.ndarray,
    free_specific_force: np.ndarray,
) -> float:
    """`rk4_step` with packed constants and caller-owned scratch (`work`, RK4_WORK_SHAPE).
    Returns the downward acceleration at the state *before* the step from the body forces of
    `free_specific_force` (what the ground contact judges lift-off on): (L_IB f)[2] + g."""
    c = _unpack_constants(packed)
    w, qx, qy, qz = x[6], x[7], x[8], x[9]
    d20 = 2.0 * (qx * qz - w * qy)
    d21 = 2.0 * (qy * qz + w * qx)
    d22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    f0, f1, f2 = free_specific_force[0], free_specific_force[1], free_specific_force[2]
    accel_down = (0.0 + fma(d22, f2, fma(d20, f0, d21 * f1))) + c.gravity_m_s2
    _rk4(x, rotor_cmd, effectiveness, wind_ned, c, dt_s, substeps, breakdown, work)
    return accel_down


@jit
def evaluate_kernel(
    x: np.ndarray,
    rotor_cmd: np.ndarray,
    effectiveness: np.ndarray,
    wind_ned: np.ndarray,
    packed: np.ndarray,
    dx: np.ndarray,
    breakdown: np.ndarray,
    free_specific_force: np.ndarray,
) -> None:
    """`derivative` with packed constants; also copies the specific force of the body forces
    (breakdown[BD_SPECIFIC_FORCE]) into `free_specific_force`."""
    c = _unpack_constants(packed)
    _derivative(x, rotor_cmd, effectiveness, wind_ned, c, dx, breakdown)
    free_specific_force[0] = breakdown[18]
    free_specific_force[1] = breakdown[19]
    free_specific_force[2] = breakdown[20]
