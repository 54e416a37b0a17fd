"""6-DOF rigid-body and rotor dynamics of the plant, integrated with classical RK4.

State vector (17): position NED (m) 0:3, velocity NED (m/s) 3:6, attitude quaternion body → NED
(w, x, y, z) 6:10, body rates FRD (rad/s) 10:13, rotor speeds (rad/s) 13:17.

Equations (plant-model.md "Frames and kinematics", paper Eq. (31)–(32)):
    Ṗ = V,   m V̇ = m g + L_IB F,   q̇ = ½ q ⊗ (0, Ω),   I Ω̇ = −Ω × (I Ω) + M,
    ω̇_i = (ω_cmd,i − ω_i) / τ   (first-order actuator, paper §4),
with F, M the sum of rotor, aerodynamic and gyroscopic parts. Inputs (rotor commands, rotor
effectiveness, wind) are held constant over one integration step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from plant_sitl.physics.aerodynamics import AeroTables, aero_forces_moments
from plant_sitl.physics.jit import jit
from sitl_common.rotations import quat_to_dcm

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

_quat_to_dcm = jit(quat_to_dcm)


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
    q = x[6:10]
    rate = x[10:13]
    rotor = x[13:17]
    dcm = _quat_to_dcm(q)
    rel = x[3:6] - wind_ned  # airspeed = ground velocity − wind (NED)
    airspeed = dcm.T @ rel

    rotor_force = breakdown[0:3]
    rotor_moment = breakdown[3:6]
    aero_force = breakdown[6:9]
    aero_moment = breakdown[9:12]
    gyro_moment = breakdown[12:15]
    aero_forces_moments(
        airspeed, rate, rotor, effectiveness, c.rotor_pos, c.model_spin_sign, c.radius_m,
        c.frame_area_m2, c.tables, rotor_force, rotor_moment, aero_force, aero_moment,
    )
    if not c.aerodynamics_on:
        aero_force[:] = 0.0
        aero_moment[:] = 0.0
    breakdown[15:18] = airspeed

    # Rotor speed dynamics, needed here for the spin-up reaction of the gyroscopic moment.
    rotor_rate = (rotor_cmd - rotor) / c.rotor_time_constant_s
    # Gyroscopic moment (plant-model.md): Ω × [0, 0, Ip Σ s_i ω_i] + [0, 0, Ip Σ s_i ω̇_i];
    # a faulted rotor's contribution is scaled by its effectiveness like its other terms.
    h = 0.0
    h_dot = 0.0
    if c.gyroscopic_on:
        for i in range(4):
            h += c.yaw_sign[i] * effectiveness[i] * rotor[i]
            h_dot += c.yaw_sign[i] * effectiveness[i] * rotor_rate[i]
        h *= c.rotor_inertia_kg_m2
        h_dot *= c.rotor_inertia_kg_m2
    gyro_moment[0] = rate[1] * h
    gyro_moment[1] = -rate[0] * h
    gyro_moment[2] = h_dot

    force = rotor_force + aero_force
    moment = rotor_moment + aero_moment + gyro_moment
    breakdown[18:21] = force / c.mass_kg

    dx[0:3] = x[3:6]
    acc = dcm @ force / c.mass_kg
    dx[3] = acc[0]
    dx[4] = acc[1]
    dx[5] = acc[2] + c.gravity_m_s2
    # q̇ = ½ q ⊗ (0, Ω)
    w, qx, qy, qz = q[0], q[1], q[2], q[3]
    p, qq, r = rate[0], rate[1], rate[2]
    dx[6] = 0.5 * (-qx * p - qy * qq - qz * r)
    dx[7] = 0.5 * (w * p + qy * r - qz * qq)
    dx[8] = 0.5 * (w * qq - qx * r + qz * p)
    dx[9] = 0.5 * (w * r + qx * qq - qy * p)
    ang_mom = c.inertia @ rate
    cross = np.empty(3)
    cross[0] = rate[1] * ang_mom[2] - rate[2] * ang_mom[1]
    cross[1] = rate[2] * ang_mom[0] - rate[0] * ang_mom[2]
    cross[2] = rate[0] * ang_mom[1] - rate[1] * ang_mom[0]
    dx[10:13] = c.inertia_inv @ (moment - cross)
    breakdown[21:24] = dx[10:13]
    dx[13:17] = rotor_rate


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
    h = dt_s / substeps
    k1 = np.empty(STATE_SIZE)
    k2 = np.empty(STATE_SIZE)
    k3 = np.empty(STATE_SIZE)
    k4 = np.empty(STATE_SIZE)
    tmp = np.empty(STATE_SIZE)
    scratch = breakdown
    for _ in range(substeps):
        derivative(x, rotor_cmd, effectiveness, wind_ned, c, k1, scratch)
        tmp[:] = x + 0.5 * h * k1
        derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k2, scratch)
        tmp[:] = x + 0.5 * h * k2
        derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k3, scratch)
        tmp[:] = x + h * k3
        derivative(tmp, rotor_cmd, effectiveness, wind_ned, c, k4, scratch)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        norm = np.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
        x[6:10] /= norm
