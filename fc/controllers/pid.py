"""Baseline: PX4's multicopter cascade (PX4-Autopilot v1.14), on the Bebop through the FC's mixer.

    position P → velocity PID → acceleration → thrust vector and attitude setpoint
      (src/modules/mc_pos_control/PositionControl/PositionControl.cpp, ControlMath.cpp)
    attitude P on quaternions, reduced attitude with yaw weight
      (src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp)
    rate PID with D on the measured angular acceleration
      (src/lib/rate_control/rate_control.cpp)
    mixer: torque and thrust → ω² through the controllers' Ḡ_m and the FC's allocation (FC_ALLOC)

PX4's structure and default gains (fc/controllers/specs/pid.toml, PX4's names), with these
scalings to the Bebop, each the only one of its kind (docs/controllers.md, "PX4 cascade"):

1. **Rate loop.** PX4's rate PID outputs a normalised torque u ∈ [−1, 1]; what u means in
   physical units is the airframe's: its mixer turns u = 1 into the airframe's full authority.
   PX4's defaults were tuned on its reference SITL airframe, the x500 (Gazebo model: m = 2 kg,
   I = diag(0.0217, 0.0217, 0.040) kg·m², motor constant 8.549e-6 N/(rad/s)², ω_max = 1000 rad/s,
   moment constant 0.016 m, rotors at x = ±0.13 m, y = ±0.21 m (airframe 4001_gz_x500)). We keep
   its closed-loop dynamics, not its numbers: u is turned into an angular acceleration with the
   x500's authority per unit of u, A = τ_max / I with τ_max the torque with every rotor moved by
   half its thrust range (2 y T_max, 2 x T_max, 2 k_m T_max), A = (165.7, 102.6, 6.84) rad/s² per
   unit u, and the Bebop's torque is Ī_v α (Ī_v: the controllers' model, §4.1). So
   MC_ROLLRATE_P = 0.15 is α = 24.9 rad/s² per rad/s on the Bebop as on the x500.
2. **Thrust.** PX4 turns acceleration into normalised thrust with the hover thrust
   (MPC_THR_HOVER); we use the controllers' model mass m̄: T = m̄ ‖a_T‖ (no hover-thrust
   estimator; the velocity integrator absorbs the model's error). MPC_THR_MIN/MAX are fractions
   of the model's maximum thrust 4 k̄ ω_max².
3. **Position and attitude gains** are physical already (1/s, m/s² per m/s): unchanged.

Left out, as the other laws do without them: PX4's horizontal thrust margin
(MPC_THR_XY_MARG), integrator freezing on mixer saturation, the yaw-torque low-pass
(MC_YAW_TQ_CUTOFF), the hover-thrust estimator. The angular acceleration for the D term is the
gyro's backward difference through a first-order 30 Hz low-pass (PX4: IMU_DGYRO_CUTOFF = 30 Hz,
second order).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fc.controllers.compiled import (
    ALLOCATION_CONSTANTS,
    KERNEL_PX4,
    OUTPUT_NONFINITE,
    OUTPUT_STATE,
    CompiledStep,
    allocation_constants,
    rotor_limits_kernel,
)
from fc.controllers.interface import AttitudeInput, AttitudeThrustController, Controller, ControllerInput, ControllerSetup
from fc.jit import jit, py_hypot, py_max, py_min, quat_to_euler
from fc.params.table import load_group
from fc.quadrotor.cascade import DIAGNOSTICS
from fc.quadrotor.command_conversion import setpoint_acceleration_kernel
from fc.state import ATTITUDE_MODE_ATTITUDE, ATTITUDE_MODE_POSITION
from sitl_common.records import Bus, Field, Record

SPECS = Path(__file__).resolve().parent / "specs"
GRAVITY_M_S2 = 9.81

# The x500's angular acceleration per unit normalised torque (module docstring, scaling 1).
_X500_T_MAX_N = 8.54858e-06 * 1000.0**2
REFERENCE_AUTHORITY_RAD_S2 = np.array([2 * 0.21 * _X500_T_MAX_N / 0.02166666666666667,
                                       2 * 0.13 * _X500_T_MAX_N / 0.02166666666666667,
                                       2 * 0.016 * _X500_T_MAX_N / 0.04000000000000001])
DGYRO_CUTOFF_HZ = 30.0  # PX4's IMU_DGYRO_CUTOFF


# --- quaternions (w, x, y, z), Hamilton, body → NED (PX4's matrix::Quatf); vectors as tuples of
# floats, compiled (the kernels below call them).
@jit
def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@jit
def quat_inv(q):
    return (q[0], -q[1], -q[2], -q[3])


@jit
def _unit3(x, y, z):
    n = math.sqrt(x * x + y * y + z * z)
    return (x / n, y / n, z / n)


@jit
def _unit4(w, x, y, z):
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


@jit
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def quat_from_dcm(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """The unit quaternion of a rotation matrix (Shepperd's method, as matrix::Quaternion)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        return _unit4(0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    if r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        return _unit4((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    if r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        return _unit4((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
    return _unit4((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)


@jit
def quat_dcm_z(q):
    """The third column of the rotation matrix (the body z axis in NED)."""
    w, x, y, z = q
    return (2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z)


@jit
def quat_between(src, dst):
    """The shortest rotation taking `src` to `dst` (matrix::Quaternion(src, dst))."""
    cr = _cross(src, dst)
    dt = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]) < 1e-6 and dt < 0:
        # opposite: 180° about the axis most perpendicular to src (its smallest component, first on ties)
        a0, a1, a2 = abs(src[0]), abs(src[1]), abs(src[2])
        axis = (1.0, 0.0, 0.0)
        smallest = a0
        if a1 < smallest:
            axis, smallest = (0.0, 1.0, 0.0), a1
        if a2 < smallest:
            axis = (0.0, 0.0, 1.0)
        c = _cross(src, axis)
        return _unit4(0.0, c[0], c[1], c[2])
    norms = (src[0] * src[0] + src[1] * src[1] + src[2] * src[2]) * (dst[0] * dst[0] + dst[1] * dst[1] + dst[2] * dst[2])
    return _unit4(dt + math.sqrt(norms), cr[0], cr[1], cr[2])


@jit
def canonical(q):
    return (-q[0], -q[1], -q[2], -q[3]) if q[0] < 0.0 else q


@jit
def attitude_from_thrust(tx, ty, tz, yaw_rad):
    """ControlMath::bodyzToAttitude: the attitude whose −z axis is along the thrust, at `yaw`."""
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    body_z = (-tx / n, -ty / n, -tz / n) if n > 1e-9 else (0.0, 0.0, 1.0)
    body_x = _cross((-math.sin(yaw_rad), math.cos(yaw_rad), 0.0), body_z)
    if body_z[2] < 0.0:
        body_x = (-body_x[0], -body_x[1], -body_x[2])
    if abs(body_z[2]) < 1e-6:  # thrust horizontal: x straight up (PX4 does the same)
        body_x = (0.0, 0.0, 1.0)
    body_x = _unit3(body_x[0], body_x[1], body_x[2])
    body_y = _cross(body_z, body_x)
    return quat_from_dcm(body_x[0], body_y[0], body_z[0], body_x[1], body_y[1], body_z[1], body_x[2], body_y[2],
                         body_z[2])


# --- mc_att_control and mc_rate_control with the mixer: one kernel, its constants and state as
# flat vectors (the fused kernel holds the same vectors inside its own).
_ATT_CONSTANTS = Record("intsmc_sitl/PX4AttitudeRateConstants", [
    Field(name, "float64", n) for name, n in (
        ("yaw_weight", 1), ("att_p", 3), ("rate_max", 3), ("rate_p", 3), ("rate_i", 3), ("rate_d", 3),
        ("int_lim", 3), ("authority", 3), ("inertia", 9), ("g_m_inv", 16), ("mass_kg", 1), ("step_s", 1),
        ("dgyro_alpha", 1), ("i_range", 1))
])
_ATT_STATE = Record("intsmc_sitl/PX4AttitudeRateState", [
    Field(name, "float64", n) for name, n in (
        ("rate_int", 3), ("last_rate", 3), ("have_rate", 1), ("angular_accel", 3), ("rate_sp", 3), ("moments", 4))
])
_AC = {f.name: _ATT_CONSTANTS.span(f.name).start for f in _ATT_CONSTANTS.fields}
_AS = {f.name: _ATT_STATE.span(f.name).start for f in _ATT_STATE.fields}
_AC_YAW_WEIGHT, _AC_ATT_P, _AC_RATE_MAX, _AC_RATE_P, _AC_RATE_I, _AC_RATE_D, _AC_INT_LIM, _AC_AUTHORITY = (
    _AC["yaw_weight"], _AC["att_p"], _AC["rate_max"], _AC["rate_p"], _AC["rate_i"], _AC["rate_d"], _AC["int_lim"],
    _AC["authority"])
_AC_INERTIA, _AC_GM_INV, _AC_MASS, _AC_STEP, _AC_DGYRO_ALPHA, _AC_I_RANGE = (
    _AC["inertia"], _AC["g_m_inv"], _AC["mass_kg"], _AC["step_s"], _AC["dgyro_alpha"], _AC["i_range"])
_AS_RATE_INT, _AS_LAST_RATE, _AS_HAVE_RATE, _AS_ANGULAR_ACCEL, _AS_RATE_SP, _AS_MOMENTS = (
    _AS["rate_int"], _AS["last_rate"], _AS["have_rate"], _AS["angular_accel"], _AS["rate_sp"], _AS["moments"])


@jit
def attitude_rate_setpoint(q, qd, yaw_rate_sp, yaw_weight, att_p, rate_max, out):
    """AttitudeControl::update: the body-rate setpoint from attitude q to qd, into `out`."""
    e_z, e_z_d = quat_dcm_z(q), quat_dcm_z(qd)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1 - 1e-5 or abs(qd_red[2]) > 1 - 1e-5:
        qd_red = qd  # the thrust directions are opposite: full attitude
    else:
        qd_red = quat_mul(qd_red, q)  # the rotation from the current to the desired thrust direction, world frame
    q_mix = canonical(quat_mul(quat_inv(qd_red), qd))
    w0, w3 = py_min(py_max(q_mix[0], -1.0), 1.0), py_min(py_max(q_mix[3], -1.0), 1.0)
    qd = quat_mul(qd_red, (math.cos(yaw_weight * math.acos(w0)), 0.0, 0.0, math.sin(yaw_weight * math.asin(w3))))
    qe = canonical(quat_mul(quat_inv(q), qd))
    finite = math.isfinite(yaw_rate_sp)
    z_body = quat_dcm_z(quat_inv(q)) if finite else (0.0, 0.0, 0.0)
    feedforward = yaw_rate_sp if finite else 0.0
    for i in range(3):  # + the world-z yaw rate feedforward in the body frame
        r = 2.0 * qe[i + 1] * att_p[i] + z_body[i] * feedforward
        out[i] = py_min(py_max(r, -rate_max[i]), rate_max[i])


@jit
def px4_attitude_rate_kernel(body_to_ned, rate, qd, yaw_rate_sp, thrust_per_mass, c, s, rotor_speed_sq):
    """One step of `PX4AttitudeRate` (c: its constants, s: its state, `_ATT_*` layouts): the rate
    setpoint (`attitude_rate_setpoint`), RateControl::update, then the mixer: normalised torque →
    α (scaling 1) → Ī_v α, and [τ; m̄ T/m] → ω² = Ḡ_m⁻¹ [τ; T] (before the rotor limits)."""
    b = body_to_ned
    q = quat_from_dcm(b[0, 0], b[0, 1], b[0, 2], b[1, 0], b[1, 1], b[1, 2], b[2, 0], b[2, 1], b[2, 2])
    rate_sp = s[_AS_RATE_SP:_AS_RATE_SP + 3]
    attitude_rate_setpoint(q, qd, yaw_rate_sp, c[_AC_YAW_WEIGHT], c[_AC_ATT_P:_AC_ATT_P + 3],
                           c[_AC_RATE_MAX:_AC_RATE_MAX + 3], rate_sp)
    rate_int = s[_AS_RATE_INT:_AS_RATE_INT + 3]
    last_rate = s[_AS_LAST_RATE:_AS_LAST_RATE + 3]
    angular_accel = s[_AS_ANGULAR_ACCEL:_AS_ANGULAR_ACCEL + 3]
    moments = s[_AS_MOMENTS:_AS_MOMENTS + 4]
    if s[_AS_HAVE_RATE] == 0.0:  # the first step: no gyro difference yet
        for i in range(3):
            last_rate[i] = rate[i]
        s[_AS_HAVE_RATE] = 1.0
    step_s, alpha = c[_AC_STEP], c[_AC_DGYRO_ALPHA]
    for i in range(3):
        angular_accel[i] += alpha * ((rate[i] - last_rate[i]) / step_s - angular_accel[i])
        last_rate[i] = rate[i]
        error = rate_sp[i] - rate[i]
        torque = c[_AC_RATE_P + i] * error + rate_int[i] - c[_AC_RATE_D + i] * angular_accel[i]
        x = error / c[_AC_I_RANGE]
        i_factor = 1.0 - x * x
        if i_factor < 0.0:
            i_factor = 0.0
        integral = rate_int[i] + i_factor * c[_AC_RATE_I + i] * error * step_s
        limit = c[_AC_INT_LIM + i]
        if integral < -limit:
            integral = -limit
        if integral > limit:
            integral = limit
        rate_int[i] = integral
        moments[i] = c[_AC_AUTHORITY + i] * torque  # α, rad/s²
    a0, a1, a2 = moments[0], moments[1], moments[2]
    inertia = c[_AC_INERTIA:_AC_INERTIA + 9]
    for i in range(3):
        moments[i] = inertia[3 * i] * a0 + inertia[3 * i + 1] * a1 + inertia[3 * i + 2] * a2
    moments[3] = c[_AC_MASS] * thrust_per_mass
    g = c[_AC_GM_INV:_AC_GM_INV + 16]
    for i in range(4):
        rotor_speed_sq[i] = (g[4 * i] * moments[0] + g[4 * i + 1] * moments[1] + g[4 * i + 2] * moments[2]
                             + g[4 * i + 3] * moments[3])


# --- mc_pos_control: its constants and state.
_POS_CONSTANTS = Record("intsmc_sitl/PX4PositionConstants", [
    Field(name, "float64", n) for name, n in (
        ("pos_p", 3), ("vel_p", 3), ("vel_i", 3), ("vel_d", 3), ("vel_max_xy", 1), ("vel_max_xy_sq", 1),
        ("vel_max_up", 1), ("vel_max_down", 1), ("tilt_max", 1), ("sin_tilt_max", 1), ("cos_tilt_max", 1),
        ("thr_min", 1), ("thr_max", 1), ("step_s", 1))
])
_PC = {f.name: _POS_CONSTANTS.span(f.name).start for f in _POS_CONSTANTS.fields}
_PC_POS_P, _PC_VEL_P, _PC_VEL_I, _PC_VEL_D, _PC_VMAX_XY, _PC_VMAX_XY_SQ, _PC_VMAX_UP, _PC_VMAX_DOWN = (
    _PC["pos_p"], _PC["vel_p"], _PC["vel_i"], _PC["vel_d"], _PC["vel_max_xy"], _PC["vel_max_xy_sq"],
    _PC["vel_max_up"], _PC["vel_max_down"])
_PC_TILT, _PC_SIN_TILT, _PC_COS_TILT, _PC_THR_MIN, _PC_THR_MAX, _PC_STEP = (
    _PC["tilt_max"], _PC["sin_tilt_max"], _PC["cos_tilt_max"], _PC["thr_min"], _PC["thr_max"], _PC["step_s"])


@jit
def px4_position_kernel(position, velocity, accel, ref_position, ref_velocity, ref_accel, ref_yaw, c, vel_int, e,
                        e_dot, thrust):
    """One step of mc_pos_control (c: `_POS_CONSTANTS`; vel_int: the velocity integrator): the
    errors e, ė for the log, then the attitude setpoint qd and the collective thrust per mass
    (NED, negative up), the thrust vector per mass into `thrust`."""
    for i in range(3):
        e[i] = position[i] - ref_position[i]
        e_dot[i] = velocity[i] - ref_velocity[i]
    # PositionControl::_positionControl: P on position plus the feedforward, the position part
    # first within the horizontal limit (ControlMath::constrainXY), then the vertical limits.
    a0 = (ref_position[0] - position[0]) * c[_PC_POS_P]
    a1 = (ref_position[1] - position[1]) * c[_PC_POS_P + 1]
    a2 = (ref_position[2] - position[2]) * c[_PC_POS_P + 2]
    b0, b1 = ref_velocity[0], ref_velocity[1]
    vx, vy, vz = a0 + b0, a1 + b1, a2 + ref_velocity[2]
    vmax = c[_PC_VMAX_XY]
    if math.sqrt(vx * vx + vy * vy) > vmax:
        norm_a = math.sqrt(a0 * a0 + a1 * a1)
        if norm_a >= vmax:
            vx, vy = a0 / norm_a * vmax, a1 / norm_a * vmax
        else:  # keep the position part whole; add as much feedforward as fits
            bb, ab = b0 * b0 + b1 * b1, a0 * b0 + a1 * b1
            s = (-ab + math.sqrt(ab * ab - bb * (a0 * a0 + a1 * a1 - c[_PC_VMAX_XY_SQ]))) / bb if bb > 0 else 0.0
            vx, vy = a0 + s * b0, a1 + s * b1
    vz = py_min(py_max(vz, -c[_PC_VMAX_UP]), c[_PC_VMAX_DOWN])
    # PositionControl::_velocityControl, D on the measured acceleration, A_r as feedforward.
    e0, e1, e2 = vx - velocity[0], vy - velocity[1], vz - velocity[2]
    vp, vi, vd = c[_PC_VEL_P:_PC_VEL_P + 3], c[_PC_VEL_I:_PC_VEL_I + 3], c[_PC_VEL_D:_PC_VEL_D + 3]
    ax = ref_accel[0] + e0 * vp[0] + vel_int[0] - vd[0] * accel[0]
    ay = ref_accel[1] + e1 * vp[1] + vel_int[1] - vd[1] * accel[1]
    az = ref_accel[2] + e2 * vp[2] + vel_int[2] - vd[2] * accel[2]
    # PositionControl::_accelerationControl: the direction from the horizontal acceleration and
    # g, the tilt limited; the collective from the vertical acceleration (per mass, NED).
    bx, by, bz = _limit_tilt(_unit3(-ax, -ay, GRAVITY_M_S2), c)
    thr_min, thr_max = c[_PC_THR_MIN], c[_PC_THR_MAX]
    collective = (az - GRAVITY_M_S2) / bz  # negative: up
    collective = py_min(py_max(collective, -thr_max), -thr_min)
    tx, ty, tz = bx * collective, by * collective, bz * collective  # thrust per mass, NED (PX4's _thr_sp)
    # Anti-windup: vertical as PX4 (stop integrating into the thrust limit), horizontal
    # tracking anti-windup with the acceleration the tilted thrust produces.
    if (collective >= -thr_min and e2 >= 0.0) or (collective <= -thr_max and e2 <= 0.0):
        e2 = 0.0
    # (PX4 scales the normalised thrust by g / hover thrust; per mass it is the acceleration itself)
    lx, ly = (tx, ty) if ax * ax + ay * ay > tx * tx + ty * ty else (ax, ay)
    if vp[0] > 0:
        arw = 2.0 / vp[0]
        e0 -= arw * (ax - lx)
        e1 -= arw * (ay - ly)
    step_s = c[_PC_STEP]
    vel_int[0] += e0 * vi[0] * step_s
    vel_int[1] += e1 * vi[1] * step_s
    vel_int[2] += e2 * vi[2] * step_s
    vel_int[2] = py_min(py_max(vel_int[2], -GRAVITY_M_S2), GRAVITY_M_S2)
    thrust[0], thrust[1], thrust[2] = tx, ty, tz
    return attitude_from_thrust(tx, ty, tz, ref_yaw), collective


@jit
def _limit_tilt(body_z, c):
    """ControlMath::limitTilt: the body z axis (NED, unit) tilted at most MPC_TILTMAX_AIR."""
    bx, by, bz = body_z
    if math.acos(py_min(1.0, bz)) > c[_PC_TILT]:
        h = py_hypot(bx, by)
        s_t = c[_PC_SIN_TILT]
        bx, by, bz = s_t * bx / h, s_t * by / h, c[_PC_COS_TILT]
    return bx, by, bz


@jit
def px4_setpoint_kernel(attitude_setpoint, psi, ref_yaw, c, thrust):
    """An attitude setpoint (`Reference.attitude_vector`) as PX4's attitude setpoint: `thrust`
    (the position loop's thrust vector per mass, NED) becomes the setpoint's
    (`setpoint_acceleration_kernel`, mode 2 keeping its vertical part), then PX4's own tail of
    _accelerationControl: the tilt limited, the collective within the thrust limits, the
    attitude at the yaw setpoint (bodyzToAttitude). Returns (qd, collective) as
    `px4_position_kernel` does."""
    setpoint_acceleration_kernel(attitude_setpoint, psi, c[_PC_SIN_TILT] / c[_PC_COS_TILT], thrust)
    n = math.sqrt(thrust[0] * thrust[0] + thrust[1] * thrust[1] + thrust[2] * thrust[2])
    body_z = (-thrust[0] / n, -thrust[1] / n, -thrust[2] / n) if n > 1e-9 else (0.0, 0.0, 1.0)
    bx, by, bz = _limit_tilt(body_z, c)
    collective = py_min(py_max(-n, -c[_PC_THR_MAX]), -c[_PC_THR_MIN])
    return attitude_from_thrust(bx * collective, by * collective, bz * collective, ref_yaw), collective


@jit
def px4_command_signals(qd, thrust_per_mass, yaw_rate, command, eta_c, eta_c_dot):
    """The attitude and thrust command in the paper's slots: φ_r, θ_r, ψ_r, T_r/m into `command`
    (conversion.roll_r … thrust_per_mass_r), η_c and η̇_c (PX4 has no attitude-rate feedforward
    but yaw's)."""
    euler = quat_to_euler(qd)
    for i in range(3):
        command[i] = euler[i]
        eta_c[i] = euler[i]
    command[3] = thrust_per_mass
    eta_c_dot[0], eta_c_dot[1], eta_c_dot[2] = 0.0, 0.0, yaw_rate


class PX4AttitudeRate(AttitudeThrustController):
    """mc_att_control + mc_rate_control + the mixer: attitude and thrust to ω² (`px4_attitude_rate_kernel`).
    Takes the attitude setpoint as a quaternion (`step_quaternion`) or, through the contract, as
    η_c (ZYX) whose ψ̇_c is the yaw-rate feedforward."""

    name = "px4-attitude"
    parameters = load_group(SPECS / "pid.toml")

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        p = {k: float(setup.params[k]) for k in (
            "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX",
            "MC_YAWRATE_MAX", "MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")}
        yaw_weight = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        att_p = np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]])
        if yaw_weight > 1e-4:  # AttitudeControl::setProportionalGain: yaw gain compensates the weight
            att_p[2] /= yaw_weight
        gain = lambda kind: np.array([float(setup.params[f"MC_{a}RATE_{kind}"]) for a in ("ROLL", "PITCH", "YAW")])
        self.constants = np.zeros(_ATT_CONSTANTS.slots)
        bus = Bus(_ATT_CONSTANTS, self.constants)
        for name, value in (
            ("yaw_weight", yaw_weight), ("att_p", att_p),
            ("rate_max", np.radians([p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]])),
            ("rate_p", gain("P")), ("rate_i", gain("I")), ("rate_d", gain("D")),
            ("int_lim", [p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]]),
            ("authority", REFERENCE_AUTHORITY_RAD_S2), ("inertia", setup.model.inertia_kg_m2),
            ("g_m_inv", setup.model.g_m_inv), ("mass_kg", setup.model.mass_kg), ("step_s", setup.step_s),
            ("dgyro_alpha", 1.0 - math.exp(-2.0 * math.pi * DGYRO_CUTOFF_HZ * setup.step_s)),
            ("i_range", math.radians(400.0)),  # the integrator fades out at 400°/s of rate error (PX4)
        ):
            bus.view(name)[:] = np.ravel(value)
        self.state = np.zeros(_ATT_STATE.slots)
        self.rate_sp = self.state[_AS_RATE_SP:_AS_RATE_SP + 3]
        self.w2 = np.zeros(4)

    def reset(self) -> None:
        self.state[:] = 0.0  # integrators, the D term's filter and the last gyro sample forgotten

    def step_quaternion(self, est, qd, yaw_rate_sp: float, thrust_per_mass: float) -> np.ndarray:
        px4_attitude_rate_kernel(est.body_to_ned, est.rate_body_rad_s, qd, yaw_rate_sp, thrust_per_mass,
                                 self.constants, self.state, self.w2)
        return self.w2

    def step(self, inputs: AttitudeInput) -> np.ndarray:
        roll, pitch, yaw = (float(x) for x in inputs.eta_c)
        cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                                  math.cos(yaw / 2), math.sin(yaw / 2))
        qd = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
              cr * cp * sy - sr * sp * cy)  # ZYX Euler → quaternion
        return self.step_quaternion(inputs.estimate, qd, float(inputs.eta_c_dot[2]), inputs.thrust_per_mass)


class PX4CascadeController(Controller):
    """mc_pos_control's position P and velocity PID (`px4_position_kernel`), then `PX4AttitudeRate`
    (module docstring). `compiled_step` builds the FC's compiled form."""

    name = "pid"
    compiled = True
    attitude_setpoints = True  # an attitude setpoint replaces mc_pos_control's thrust vector (`px4_setpoint_kernel`)
    parameters = PX4AttitudeRate.parameters

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        p = setup.params
        f = lambda name: float(p[name])
        tilt_max = math.radians(f("MPC_TILTMAX_AIR"))
        thrust_max_per_mass = 4.0 * setup.model.thrust_coeff_n_per_rad2_s2 * setup.airframe.rotor_speed_max_rad_s**2 \
            / setup.model.mass_kg
        self.constants = np.zeros(_POS_CONSTANTS.slots)
        bus = Bus(_POS_CONSTANTS, self.constants)
        for name, value in (
            ("pos_p", [f("MPC_XY_P"), f("MPC_XY_P"), f("MPC_Z_P")]),
            ("vel_p", [f("MPC_XY_VEL_P_ACC"), f("MPC_XY_VEL_P_ACC"), f("MPC_Z_VEL_P_ACC")]),
            ("vel_i", [f("MPC_XY_VEL_I_ACC"), f("MPC_XY_VEL_I_ACC"), f("MPC_Z_VEL_I_ACC")]),
            ("vel_d", [f("MPC_XY_VEL_D_ACC"), f("MPC_XY_VEL_D_ACC"), f("MPC_Z_VEL_D_ACC")]),
            ("vel_max_xy", f("MPC_XY_VEL_MAX")), ("vel_max_xy_sq", f("MPC_XY_VEL_MAX")**2),
            ("vel_max_up", f("MPC_Z_VEL_MAX_UP")), ("vel_max_down", f("MPC_Z_VEL_MAX_DN")),
            ("tilt_max", tilt_max), ("sin_tilt_max", math.sin(tilt_max)), ("cos_tilt_max", math.cos(tilt_max)),
            ("thr_min", f("MPC_THR_MIN") * thrust_max_per_mass), ("thr_max", f("MPC_THR_MAX") * thrust_max_per_mass),
            ("step_s", setup.step_s),
        ):
            bus.view(name)[:] = np.ravel(value)
        self.vel_int = np.zeros(3)
        self.thrust = np.zeros(3)  # the thrust vector per mass (NED) the attitude setpoint comes from
        self.attitude = PX4AttitudeRate(setup)
        self.allocator = setup.allocator()
        sig = setup.signal
        self.e, self.e_dot = sig("outer.e"), sig("outer.e_dot")
        start = setup.signals.record.span("conversion.roll_r").start
        self.command = setup.signals.values[start:start + 4]  # roll_r, pitch_r, yaw_r, thrust_per_mass_r
        self.eta_c, self.eta_c_dot = sig("conversion.eta_c"), sig("conversion.eta_c_dot")
        self.w2_cmd = sig("inner.rotor_speed_sq_cmd")
        self.w2 = np.zeros(4)
        self.reset()

    def reset(self) -> None:
        self.vel_int[:] = 0.0
        self.attitude.reset()

    def step(self, inputs: ControllerInput) -> np.ndarray:
        est, ref = inputs.estimate, inputs.reference
        mode = ref.attitude_mode
        if mode == ATTITUDE_MODE_ATTITUDE:  # the setpoint stands in for mc_pos_control
            self.e[:] = math.nan
            self.e_dot[:] = math.nan
        else:
            qd, collective = px4_position_kernel(est.position_ned_m, est.velocity_ned_m_s, est.accel_ned_m_s2,
                                                 ref.position_ned_m, ref.velocity_ned_m_s, ref.accel_ned_m_s2,
                                                 float(ref.yaw_rad), self.constants, self.vel_int, self.e, self.e_dot,
                                                 self.thrust)
        if mode != ATTITUDE_MODE_POSITION:
            qd, collective = px4_setpoint_kernel(ref.attitude_vector, float(est.euler_rad[2]), float(ref.yaw_rad),
                                                 self.constants, self.thrust)
        # mc_att_control and mc_rate_control.
        yaw_rate = float(ref.yaw_rate_rad_s)
        w2 = self.attitude.step_quaternion(est, qd, yaw_rate, -collective)
        px4_command_signals(qd, -collective, yaw_rate, self.command, self.eta_c, self.eta_c_dot)
        self.w2_cmd[:] = w2
        self.allocator.allocate(w2, self.w2)
        return np.sqrt(self.w2)

    @classmethod
    def compiled_step(cls, setup: ControllerSetup) -> CompiledStep:
        """The FC's compiled PX4 cascade (`px4_kernel`), its constants taken from a library instance."""
        lib = cls(setup)
        alloc = lib.allocator
        constants = np.zeros(_CONSTANTS.slots)
        bus = Bus(_CONSTANTS, constants)
        for name, value in (("attitude", lib.attitude.constants), ("position", lib.constants),
                            ("allocation", allocation_constants(alloc))):
            bus.view(name)[:] = np.ravel(value)
        return CompiledStep(cls.name, px4_kernel, KERNEL_PX4, setup.signals, np.zeros(_STATE.slots), constants,
                            _S_ENGAGED, _S_OUTPUT + OUTPUT_NONFINITE, setup.model)


# --- the fused kernel: the two controllers' vectors inside its own.
_STATE = Record("intsmc_sitl/PX4CascadeState", [
    Field(name, "float64", n) for name, n in (
        ("attitude", _ATT_STATE.slots), ("vel_int", 3), ("thrust", 3), ("engaged", 1), ("output", OUTPUT_STATE.slots))
])
_CONSTANTS = Record("intsmc_sitl/PX4CascadeConstants", [
    Field(name, "float64", n) for name, n in (
        ("attitude", _ATT_CONSTANTS.slots), ("position", _POS_CONSTANTS.slots),
        ("allocation", ALLOCATION_CONSTANTS.slots))
])
_S = {f.name: _STATE.span(f.name).start for f in _STATE.fields}
_C = {f.name: _CONSTANTS.span(f.name).start for f in _CONSTANTS.fields}
_S_ATT, _S_VEL_INT, _S_THRUST, _S_ENGAGED, _S_OUTPUT = (_S["attitude"], _S["vel_int"], _S["thrust"], _S["engaged"],
                                                         _S["output"])
_S_ATT_END, _S_OUTPUT_END = _S_ATT + _ATT_STATE.slots, _S_OUTPUT + OUTPUT_STATE.slots
_C_ATT, _C_POS, _C_ALLOC = _C["attitude"], _C["position"], _C["allocation"]
_C_ATT_END, _C_POS_END, _C_ALLOC_END = (_C_ATT + _ATT_CONSTANTS.slots, _C_POS + _POS_CONSTANTS.slots,
                                        _C_ALLOC + ALLOCATION_CONSTANTS.slots)
_D = {path: DIAGNOSTICS.span(path).start for path in (
    "outer.e", "outer.e_dot", "conversion.roll_r", "conversion.eta_c", "conversion.eta_c_dot",
    "inner.rotor_speed_sq_cmd")}
_D_E, _D_E_DOT, _D_COMMAND, _D_ETA_C, _D_ETA_C_DOT, _D_IN_U = (
    _D["outer.e"], _D["outer.e_dot"], _D["conversion.roll_r"], _D["conversion.eta_c"], _D["conversion.eta_c_dot"],
    _D["inner.rotor_speed_sq_cmd"])


@jit
def px4_kernel(est, ref, io, diag, mem, c):
    """One step of `PX4CascadeController` (the same kernels in the same order), all state in
    `mem`, the signals in `diag` (fc/controllers/compiled.py has the signature)."""
    p, v, eu, om, acc, dcm = io[0], io[1], io[2], io[3], io[5], io[7]
    rp, rv, ra, ryaw, ryaw_rate, ratt = io[8], io[9], io[10], io[11], io[12], io[14]
    attitude = mem[_S_ATT:_S_ATT_END]
    vel_int = mem[_S_VEL_INT:_S_VEL_INT + 3]
    if mem[_S_ENGAGED] == 0.0:  # reset(): integrators, the D term's filter and the last gyro sample forgotten
        for i in range(attitude.size):
            attitude[i] = 0.0
        for i in range(3):
            vel_int[i] = 0.0
        mem[_S_ENGAGED] = 1.0
    thrust = mem[_S_THRUST:_S_THRUST + 3]
    mode = ref[ratt]
    if mode == ATTITUDE_MODE_ATTITUDE:
        for i in range(3):
            diag[_D_E + i] = math.nan
            diag[_D_E_DOT + i] = math.nan
        qd, collective = (1.0, 0.0, 0.0, 0.0), 0.0  # (set below; typed for the compiler)
    else:
        qd, collective = px4_position_kernel(est[p:p + 3], est[v:v + 3], est[acc:acc + 3], ref[rp:rp + 3],
                                             ref[rv:rv + 3], ref[ra:ra + 3], ref[ryaw], c[_C_POS:_C_POS_END], vel_int,
                                             diag[_D_E:_D_E + 3], diag[_D_E_DOT:_D_E_DOT + 3], thrust)
    if mode != ATTITUDE_MODE_POSITION:
        qd, collective = px4_setpoint_kernel(ref[ratt:ratt + 4], est[eu + 2], ref[ryaw], c[_C_POS:_C_POS_END], thrust)
    w2_cmd = diag[_D_IN_U:_D_IN_U + 4]
    px4_attitude_rate_kernel(est[dcm:dcm + 9].reshape((3, 3)), est[om:om + 3], qd, ref[ryaw_rate], -collective,
                             c[_C_ATT:_C_ATT_END], attitude, w2_cmd)
    px4_command_signals(qd, -collective, ref[ryaw_rate], diag[_D_COMMAND:_D_COMMAND + 4],
                        diag[_D_ETA_C:_D_ETA_C + 3], diag[_D_ETA_C_DOT:_D_ETA_C_DOT + 3])
    rotor_limits_kernel(w2_cmd, c[_C_ALLOC:_C_ALLOC_END], mem[_S_OUTPUT:_S_OUTPUT_END], diag)
