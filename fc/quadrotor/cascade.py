"""The paper's cascade (§3.2, Fig. 2): translational loop → command conversion (Eq. (34)) →
rotational loop → rotor speeds, with NTSMC (Eq. (7)) or INTSMC (Eq. (14)) in both loops.

One `step` per control period (500 Hz): estimate and reference in, rotor speeds out, in one
compiled call (`cascade_kernel`), which runs the pieces in order, each from its own module:

    incremental terms   fc.estimation.incremental.incremental_terms_kernel   (ÿ0, u0; §2.2)
    outer loop          fc.quadrotor.translational.translational_kernel       (Eq. (7)/(14), n = 3)
    Eq. (34)            fc.quadrotor.command_conversion.convert_kernel        } attitude_command_kernel
    command filter      fc.quadrotor.attitude_filter.filter_update_kernel     } (η_c, η̇_c, η̈_c)
    inner loop          fc.quadrotor.rotational.rotational_kernel             (Eq. (7)/(14), n = 4)
    rotor limits        fc.quadrotor.allocation.allocate_kernel, rotor_speeds_kernel
    HIL controls        ω → [0, 1] (sitl_common.sim_protocol's contract)

Every intermediate signal the paper plots is a slot of the diagnostics bus (`DIAGNOSTICS`,
declared below: the one list of these fields), which the kernels write in place and the FC's log
encodes as it is. The sub-objects (`translational`, `rotational`, `terms`, …) expose named views
of the same vectors.
"""

from __future__ import annotations

import math

import numpy as np

from fc.estimation.incremental import SIZE as TERMS_SIZE, IncrementalTerms, filter_alpha, incremental_terms_kernel
from fc.jit import jit, py_max, py_min
from fc.quadrotor.allocation import (
    REPORT_NONFINITE,
    AllocationConfig,
    AllocationReport,
    ControlAllocator,
    allocate_kernel,
    rotor_speeds_kernel,
)
from fc.quadrotor.attitude_filter import AttitudeCommandFilter, filter_update_kernel
from fc.quadrotor.cascade_config import CascadeConfig
from fc.quadrotor.command_conversion import (
    AttitudeThrustCommand,
    CommandConversionConfig,
    CommandConverter,
    command_from_vector,
    convert_kernel,
    setpoint_acceleration_kernel,
)
from fc.quadrotor.controller_model import ControllerModel
from fc.quadrotor.rotational import RotationalLoop, rotational_kernel
from fc.quadrotor.translational import TranslationalLoop, translational_kernel
from fc.state import ATTITUDE_MODE_ATTITUDE, Estimate, Reference
from sitl_common.airframe import Airframe
from sitl_common.records import Bus, Field, Group, Record
from sitl_common.sim_protocol import ROTOR_SPEED_MAX_RAD_S, ROTOR_SPEED_MIN_RAD_S


def _loop_fields(n: int, units: tuple[str, str, str], command: str, command_unit: str) -> tuple[Field, ...]:
    e, e_dot, accel = units
    return (
        Field("e", "float32", n, e, "y − y_r"),
        Field("e_dot", "float32", n, e_dot, "ẏ − ẏ_r"),
        Field("s", "float32", n, e, "sliding variable, Eq. (3)"),
        Field("v_eq", "float32", n, accel, "equivalent virtual control, Eq. (6)/(13)"),
        Field("v_s", "float32", n, accel, "reaching law −K1 s − K2 sig(s)^ρ"),
        Field("y_ddot_0", "float32", n, accel, "INTSMC's measured ÿ0 (filtered)"),
        Field("u_0", "float32", n, command_unit, "INTSMC's measured u0 (filtered)"),
        Field("delta_u", "float32", n, command_unit, "Δu of Eq. (14); 0 for NTSMC"),
        Field("epsilon", "float32", n, accel, "residual perturbation ÿ − (v_eq + v_s), Eq. (8)/(15)"),
        Field(command, "float32", n, command_unit, "the law's u"),
    )


OUTER = Group("outer", "intsmc_sitl/OuterLoop", _loop_fields(3, ("m", "m/s", "m/s^2"), "u_tr", "m/s^2"),
              doc="Translational loop, n = 3: y = P, u = u_tr = L_IB F_c / m (NED).")
CONVERSION = Group("conversion", "intsmc_sitl/CommandConversion", (
    Field("roll_r", "float32", 1, "rad", "φ_r of Eq. (34)"),
    Field("pitch_r", "float32", 1, "rad", "θ_r of Eq. (34)"),
    Field("yaw_r", "float32", 1, "rad", "ψ used in Eq. (34) (the measured heading)"),
    Field("thrust_per_mass_r", "float32", 1, "m/s^2", "T_r/m"),
    Field("thrust_r_n", "float32", 1, "N", "T_r with the controllers' mass m̄"),
    Field("tilt_limited", "bool", 1, "", "the tilt limit shortened the horizontal part"),
    Field("thrust_floored", "bool", 1, "", "the upward part was raised to its minimum"),
    Field("acceleration_error_m_s2", "float32", 1, "m/s^2", "‖achieved − u_tr‖ when a limit acted"),
    Field("eta_c", "float32", 3, "rad", "command filter output η_c (ψ_c = ψ_r)"),
    Field("eta_c_dot", "float32", 3, "rad/s", "η̇_c"),
    Field("eta_c_ddot", "float32", 3, "rad/s^2", "η̈_c"),
), doc="Eq. (34) and the attitude command filter.")
INNER = Group("inner", "intsmc_sitl/InnerLoop",
              _loop_fields(4, ("rad | m", "rad/s | m/s", "rad/s^2 | m/s^2"), "rotor_speed_sq_cmd", "rad^2/s^2"),
              doc="Rotational loop, n = 4: y = [η; ∫∫T/m], u = ω² before the limits.")
ALLOCATION = Group("allocation", "intsmc_sitl/Allocation", (
    Field("rotor_speed_sq", "float32", 4, "rad^2/s^2", "ω² within the limits"),
    Field("rotor_speed", "float32", 4, "rad/s", "ω commanded"),
    Field("stage", "uint8", 1, "", "0 unsaturated, 1 yaw reduced, 2 thrust moved, 3 roll/pitch scaled, 4 clipped"),
    Field("at_min_mask", "uint8", 1, "", "rotor i at ω_min: bit i − 1"),
    Field("at_max_mask", "uint8", 1, "", "rotor i at ω_max: bit i − 1"),
    Field("lost", "float32", 4, "N·m | N", "desired − achieved [Mx, My, Mz, T] through Ḡ_m"),
    Field("yaw_scale", "float32", 1, "", "α: fraction of the yaw moment kept"),
    Field("roll_pitch_scale", "float32", 1, "", "β: fraction of [Mx, My] kept"),
    Field("nonfinite_input", "bool", 1, "", "NaN or ±inf in ω² (mapped to a limit)"),
    Field("controls", "float32", 4, "", "HIL_ACTUATOR_CONTROLS value of each rotor, [0, 1]"),
), doc="Rotor-speed limits (FC_ALLOC) and the actuator command.")
DIAGNOSTIC_GROUPS = (OUTER, CONVERSION, INNER, ALLOCATION)
DIAGNOSTICS = Record("intsmc_sitl/CascadeDiagnostics", DIAGNOSTIC_GROUPS,
                     doc="Every signal of one cascade step, named after the paper's symbols.")

# The cascade's own state and scratch (not logged), and its constants: one vector each, so the
# fused kernel takes a handful of arguments.
_STATE = Record("intsmc_sitl/CascadeState", [
    Field(name, "float64", n) for name, n in (
        ("terms_filtered", TERMS_SIZE), ("terms_raw", TERMS_SIZE), ("last_rate", 3), ("have_rate", 1),
        ("filter_initialised", 1), ("engaged", 1), ("thrust_state", 3), ("g1", 16), ("e_dot_mat", 9),
        ("eta_dot", 3), ("drift", 4), ("y_r_ddot", 4), ("y_ddot_measured", 4), ("f2_bar", 4),
        ("rhs_tr", 3), ("g1_f2_tr", 3), ("work_tr", 9), ("rhs_ro", 4), ("g1_f2_ro", 4), ("work_ro", 16),
        ("alloc_work", 16), ("nonfinite_steps", 1))
])
_CONSTANTS = Record("intsmc_sitl/CascadeConstants", [
    Field(name, "float64", n) for name, n in (
        ("step_s", 1), ("filter_alpha", 1), ("incremental", 1), ("mass_kg", 1), ("tan_max_tilt", 1),
        ("min_up", 1), ("lo", 1), ("hi", 1), ("tol", 1), ("strategy", 1), ("rotor_min_sq", 1),
        ("rotor_max_sq", 1), ("gains_tr", 21), ("gains_ro", 28), ("g2_bar", 16), ("inertia", 9),
        ("inertia_inv", 9), ("g_m", 16), ("b_alloc", 16), ("ad", 4), ("bd", 2), ("af", 4), ("bf", 2))
])


def _slot(record: Record, path: str) -> int:
    return record.span(path).start


# Slots used by the kernel (this module's records: a change here recompiles the kernel).
_D_OUTER = {name: _slot(DIAGNOSTICS, f"outer.{name}") for name in
            ("e", "e_dot", "s", "v_eq", "v_s", "y_ddot_0", "u_0", "delta_u", "epsilon", "u_tr")}
_D_INNER = {name: _slot(DIAGNOSTICS, f"inner.{name}") for name in
            ("e", "e_dot", "s", "v_eq", "v_s", "y_ddot_0", "u_0", "delta_u", "epsilon", "rotor_speed_sq_cmd")}
(_D_CONV, _D_ETA_C, _D_ETA_C_DOT, _D_ETA_C_DDOT, _D_W2, _D_W, _D_REPORT, _D_CONTROLS) = (
    _slot(DIAGNOSTICS, "conversion.roll_r"), _slot(DIAGNOSTICS, "conversion.eta_c"),
    _slot(DIAGNOSTICS, "conversion.eta_c_dot"), _slot(DIAGNOSTICS, "conversion.eta_c_ddot"),
    _slot(DIAGNOSTICS, "allocation.rotor_speed_sq"), _slot(DIAGNOSTICS, "allocation.rotor_speed"),
    _slot(DIAGNOSTICS, "allocation.stage"), _slot(DIAGNOSTICS, "allocation.controls"))
_D_OUTER_E, _D_OUTER_E_DOT, _D_OUTER_S, _D_OUTER_V_EQ, _D_OUTER_V_S = (
    _D_OUTER["e"], _D_OUTER["e_dot"], _D_OUTER["s"], _D_OUTER["v_eq"], _D_OUTER["v_s"])
_D_OUTER_Y0, _D_OUTER_U0, _D_OUTER_DU, _D_OUTER_EPS, _D_OUTER_U = (
    _D_OUTER["y_ddot_0"], _D_OUTER["u_0"], _D_OUTER["delta_u"], _D_OUTER["epsilon"], _D_OUTER["u_tr"])
_D_INNER_E, _D_INNER_E_DOT, _D_INNER_S, _D_INNER_V_EQ, _D_INNER_V_S = (
    _D_INNER["e"], _D_INNER["e_dot"], _D_INNER["s"], _D_INNER["v_eq"], _D_INNER["v_s"])
_D_INNER_Y0, _D_INNER_U0, _D_INNER_DU, _D_INNER_EPS, _D_INNER_U = (
    _D_INNER["y_ddot_0"], _D_INNER["u_0"], _D_INNER["delta_u"], _D_INNER["epsilon"], _D_INNER["rotor_speed_sq_cmd"])
_S = {f.name: _slot(_STATE, f.name) for f in _STATE.fields}
_S_FILTERED, _S_RAW, _S_LAST_RATE, _S_HAVE_RATE, _S_INITIALISED, _S_ENGAGED = (
    _S["terms_filtered"], _S["terms_raw"], _S["last_rate"], _S["have_rate"], _S["filter_initialised"], _S["engaged"])
_S_THRUST, _S_G1, _S_EDOT, _S_ETA_DOT, _S_DRIFT, _S_YR, _S_YM, _S_F2 = (
    _S["thrust_state"], _S["g1"], _S["e_dot_mat"], _S["eta_dot"], _S["drift"], _S["y_r_ddot"],
    _S["y_ddot_measured"], _S["f2_bar"])
_S_RHS_TR, _S_G1F2_TR, _S_WORK_TR, _S_RHS_RO, _S_G1F2_RO, _S_WORK_RO, _S_ALLOC, _S_NONFINITE = (
    _S["rhs_tr"], _S["g1_f2_tr"], _S["work_tr"], _S["rhs_ro"], _S["g1_f2_ro"], _S["work_ro"], _S["alloc_work"],
    _S["nonfinite_steps"])
_C = {f.name: _slot(_CONSTANTS, f.name) for f in _CONSTANTS.fields}
_C_STEP, _C_ALPHA, _C_INCREMENTAL, _C_MASS, _C_TAN, _C_MIN_UP, _C_LO, _C_HI, _C_TOL, _C_STRATEGY = (
    _C["step_s"], _C["filter_alpha"], _C["incremental"], _C["mass_kg"], _C["tan_max_tilt"], _C["min_up"],
    _C["lo"], _C["hi"], _C["tol"], _C["strategy"])
_C_WMIN, _C_WMAX, _C_GTR, _C_GRO, _C_G2, _C_I, _C_IINV, _C_GM, _C_B, _C_AD, _C_BD, _C_AF, _C_BF = (
    _C["rotor_min_sq"], _C["rotor_max_sq"], _C["gains_tr"], _C["gains_ro"], _C["g2_bar"], _C["inertia"],
    _C["inertia_inv"], _C["g_m"], _C["b_alloc"], _C["ad"], _C["bd"], _C["af"], _C["bf"])

# Where the kernel finds the estimate and reference quantities (their records live in fc.state,
# so the positions are passed at run time: a cached kernel never holds stale offsets).
_IO = np.array([Estimate.RECORD.span(p).start for p in (
    "estimate.position_ned_m", "estimate.velocity_ned_m_s", "estimate.euler_rad", "estimate.rate_body_rad_s",
    "estimate.specific_force_body_m_s2", "estimate.accel_ned_m_s2", "estimate.rotor_speed_rad_s",
    "estimate_internal.body_to_ned")] + [Reference.RECORD.span(p).start for p in (
        "reference.position_ned_m", "reference.velocity_ned_m_s", "reference.accel_ned_m_s2", "reference.yaw_rad",
        "reference.yaw_rate_rad_s", "reference.yaw_accel_rad_s2", "reference.attitude_mode")], dtype=np.int64)
_CONTROL_SPAN = ROTOR_SPEED_MAX_RAD_S - ROTOR_SPEED_MIN_RAD_S
_OUTER_SPAN = DIAGNOSTICS.span("outer.u_tr").start - _D_OUTER_E  # outer.e … outer.epsilon (u_tr is set below)


@jit
def attitude_command_kernel(u_tr, psi, mass_kg, tan_max_tilt, min_up, ad, bd, af, bf, yaw_r, yaw_rate_r, yaw_accel_r,
                            conversion, eta_c, eta_c_dot, eta_c_ddot):
    """Eq. (34) of u_tr at heading ψ into `conversion` (`convert_kernel`'s layout), then the
    command filter's step toward φ_r, θ_r (η_c, η̇_c, η̈_c) and ψ_c = ψ_r with its derivatives
    (the cascade's and the INDI baseline's, fc/controllers/indi.py)."""
    convert_kernel(u_tr[0], u_tr[1], u_tr[2], psi, mass_kg, tan_max_tilt, min_up, conversion)
    filter_update_kernel(ad, bd, af, bf, eta_c[0:2], eta_c_dot[0:2], eta_c_ddot[0:2], conversion[0:2])
    eta_c[2] = yaw_r
    eta_c_dot[2] = yaw_rate_r
    eta_c_ddot[2] = yaw_accel_r


@jit
def cascade_kernel(est, ref, io, diag, mem, c):
    """One step of the cascade (module docstring), all state in `mem`, outputs in `diag`."""
    p, v, eu, om, f, acc, w, dcm = io[0], io[1], io[2], io[3], io[4], io[5], io[6], io[7]
    rp, rv, ra, ryaw, ryaw_rate, ryaw_accel, ratt = io[8], io[9], io[10], io[11], io[12], io[13], io[14]
    euler = est[eu:eu + 3]
    rate = est[om:om + 3]
    force = est[f:f + 3]
    body_to_ned = est[dcm:dcm + 9].reshape((3, 3))
    filtered = mem[_S_FILTERED:_S_FILTERED + TERMS_SIZE]
    raw = mem[_S_RAW:_S_RAW + TERMS_SIZE]
    eta_c = diag[_D_ETA_C:_D_ETA_C + 3]
    eta_c_dot = diag[_D_ETA_C_DOT:_D_ETA_C_DOT + 3]
    eta_c_ddot = diag[_D_ETA_C_DDOT:_D_ETA_C_DDOT + 3]
    thrust_state = mem[_S_THRUST:_S_THRUST + 3]
    incremental = c[_C_INCREMENTAL] != 0.0
    if mem[_S_ENGAGED] == 0.0:
        # Engage from the current state: filters start at the measurements, integrals at zero.
        mem[_S_HAVE_RATE] = 0.0
        mem[_S_INITIALISED] = 0.0
        thrust_state[0], thrust_state[1], thrust_state[2] = 0.0, 0.0, math.nan
        eta_c[0], eta_c[1] = euler[0], euler[1]
        for i in range(2):
            eta_c_dot[i] = 0.0
            eta_c_ddot[i] = 0.0
        mem[_S_ENGAGED] = 1.0
    # ÿ0 and u0 of both loops, through one synchronised filter (§2.2).
    incremental_terms_kernel(rate, mem[_S_LAST_RATE:_S_LAST_RATE + 3], mem[_S_HAVE_RATE] != 0.0, c[_C_STEP], force,
                             est[acc:acc + 3], body_to_ned, est[w:w + 4], raw, filtered, c[_C_ALPHA],
                             mem[_S_INITIALISED] != 0.0)
    mem[_S_HAVE_RATE] = 1.0
    mem[_S_INITIALISED] = 1.0
    # Outer loop → u_tr (NED acceleration); an attitude setpoint bypasses it (mode 1) or keeps
    # its vertical channel only (mode 2, Altitude), its u_tr then what the setpoint means.
    u_tr = diag[_D_OUTER_U:_D_OUTER_U + 3]
    attitude_mode = ref[ratt]
    if attitude_mode == ATTITUDE_MODE_ATTITUDE:
        for k in range(_D_OUTER_E, _D_OUTER_E + _OUTER_SPAN):
            diag[k] = math.nan  # ("does not apply")
    else:
        translational_kernel(est[p:p + 3], est[v:v + 3], ref[rp:rp + 3], ref[rv:rv + 3], ref[ra:ra + 3], est[acc:acc + 3],
                             filtered[0:3], filtered[3:6], incremental, c[_C_GTR:_C_GTR + 21].reshape((7, 3)),
                             diag[_D_OUTER_E:_D_OUTER_E + 3], diag[_D_OUTER_E_DOT:_D_OUTER_E_DOT + 3],
                             diag[_D_OUTER_S:_D_OUTER_S + 3], diag[_D_OUTER_V_EQ:_D_OUTER_V_EQ + 3],
                             diag[_D_OUTER_V_S:_D_OUTER_V_S + 3], u_tr, diag[_D_OUTER_DU:_D_OUTER_DU + 3],
                             diag[_D_OUTER_EPS:_D_OUTER_EPS + 3], mem[_S_RHS_TR:_S_RHS_TR + 3],
                             mem[_S_G1F2_TR:_S_G1F2_TR + 3], mem[_S_WORK_TR:_S_WORK_TR + 9].reshape((3, 3)))
    setpoint_acceleration_kernel(ref[ratt:ratt + 4], euler[2], c[_C_TAN], u_tr)
    for i in range(3):
        diag[_D_OUTER_Y0 + i] = filtered[i]
        diag[_D_OUTER_U0 + i] = filtered[3 + i]
    # Eq. (34), exact and singularity-free; the heading is the measured ψ (the paper's ψ).
    conversion = diag[_D_CONV:_D_CONV + 8]
    attitude_command_kernel(u_tr, euler[2], c[_C_MASS], c[_C_TAN], c[_C_MIN_UP], c[_C_AD:_C_AD + 4].reshape((2, 2)),
                            c[_C_BD:_C_BD + 2], c[_C_AF:_C_AF + 4].reshape((2, 2)), c[_C_BF:_C_BF + 2], ref[ryaw],
                            ref[ryaw_rate], ref[ryaw_accel], conversion, eta_c, eta_c_dot, eta_c_ddot)
    # Inner loop → ω² (rad²/s²).
    w2_cmd = diag[_D_INNER_U:_D_INNER_U + 4]
    rotational_kernel(euler, rate, force, raw[6:9], filtered[6:9], filtered[9], filtered[10:14], eta_c, eta_c_dot,
                      eta_c_ddot, conversion[3], incremental, c[_C_GRO:_C_GRO + 28].reshape((7, 4)),
                      c[_C_G2:_C_G2 + 16].reshape((4, 4)), c[_C_I:_C_I + 9].reshape((3, 3)),
                      c[_C_IINV:_C_IINV + 9].reshape((3, 3)), c[_C_STEP], thrust_state,
                      mem[_S_G1:_S_G1 + 16].reshape((4, 4)), mem[_S_EDOT:_S_EDOT + 9].reshape((3, 3)),
                      mem[_S_ETA_DOT:_S_ETA_DOT + 3], mem[_S_DRIFT:_S_DRIFT + 4], mem[_S_YR:_S_YR + 4],
                      mem[_S_YM:_S_YM + 4], mem[_S_F2:_S_F2 + 4], diag[_D_INNER_E:_D_INNER_E + 4],
                      diag[_D_INNER_E_DOT:_D_INNER_E_DOT + 4], diag[_D_INNER_S:_D_INNER_S + 4],
                      diag[_D_INNER_V_EQ:_D_INNER_V_EQ + 4], diag[_D_INNER_V_S:_D_INNER_V_S + 4],
                      diag[_D_INNER_Y0:_D_INNER_Y0 + 4], w2_cmd, diag[_D_INNER_DU:_D_INNER_DU + 4],
                      diag[_D_INNER_EPS:_D_INNER_EPS + 4], mem[_S_RHS_RO:_S_RHS_RO + 4],
                      mem[_S_G1F2_RO:_S_G1F2_RO + 4], mem[_S_WORK_RO:_S_WORK_RO + 16].reshape((4, 4)))
    for i in range(4):
        diag[_D_INNER_U0 + i] = filtered[10 + i]
    # Rotor limits, then ω and the HIL controls.
    w2 = diag[_D_W2:_D_W2 + 4]
    report = diag[_D_REPORT:_D_REPORT + 10]
    allocate_kernel(w2_cmd, w2, c[_C_GM:_C_GM + 16].reshape((4, 4)), c[_C_B:_C_B + 16].reshape((4, 4)), c[_C_LO],
                    c[_C_HI], c[_C_TOL], int(c[_C_STRATEGY]), report, mem[_S_ALLOC:_S_ALLOC + 16].reshape((4, 4)))
    if report[REPORT_NONFINITE] != 0.0:  # NaN or ±inf in ω² (mapped to a limit by the allocator)
        mem[_S_NONFINITE] += 1.0
    speeds = diag[_D_W:_D_W + 4]
    rotor_speeds_kernel(w2, c[_C_WMIN], c[_C_WMAX], speeds)
    for i in range(4):
        control = (speeds[i] - ROTOR_SPEED_MIN_RAD_S) / _CONTROL_SPAN  # sim_protocol.rotor_speed_to_control
        diag[_D_CONTROLS + i] = py_min(1.0, py_max(0.0, control))


class Cascade:
    """The fused cascade. `diagnostics`: a float64 vector of `DIAGNOSTICS.slots` values to write
    the signals into (a view of the FC's signal vector); default: its own."""

    def __init__(self, config: CascadeConfig, airframe: Airframe, step_s: float,
                 diagnostics: np.ndarray | None = None) -> None:
        self.config = config
        self.step_s = step_s
        incremental = config.controller == "intsmc"
        self.model = ControllerModel.from_airframe(airframe, config.uncertainty)
        self.signals = Bus(DIAGNOSTICS, np.zeros(DIAGNOSTICS.slots) if diagnostics is None else diagnostics)
        self.diagnostics = self.signals.values
        self._state = np.zeros(_STATE.slots)
        state = Bus(_STATE, self._state)
        translational_gains = config.translational.sliding_mode_gains()
        rotational_gains = config.rotational.sliding_mode_gains(config.rotational_k1_multiplier,
                                                                config.rotational_k2_multiplier)
        # Named views of the signals and state the kernel writes.
        self.terms = IncrementalTerms(config.sensor_filter_time_constant_s, step_s, raw=state.view("terms_raw"),
                                      filtered=state.view("terms_filtered"), last_rate=state.view("last_rate"))
        self.translational = TranslationalLoop(translational_gains, incremental, signals=self.signals)
        self.rotational = RotationalLoop(rotational_gains, self.model, incremental, step_s, signals=self.signals)
        self.converter = CommandConverter(CommandConversionConfig(max_tilt_rad=config.max_tilt_rad))
        view = self.signals.view
        self.eta_c, self.eta_c_dot, self.eta_c_ddot = view("conversion.eta_c"), view("conversion.eta_c_dot"), \
            view("conversion.eta_c_ddot")
        self.attitude_filter = AttitudeCommandFilter(
            config.attitude_filter_natural_freq_rad_s, config.attitude_filter_damping, step_s,
            outputs=(self.eta_c[0:2], self.eta_c_dot[0:2], self.eta_c_ddot[0:2]),
        )
        self.allocator = ControlAllocator(
            self.model.g_m,
            AllocationConfig(strategy=config.allocation, rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
                             rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s),
        )
        self.rotor_speed_min_rad_s = airframe.rotor_speed_min_rad_s
        self.rotor_speed_max_rad_s = airframe.rotor_speed_max_rad_s
        self.rotor_speed_sq_cmd = view("inner.rotor_speed_sq_cmd")  # before limits (what the law asked for)
        self.rotor_speed_sq_alloc = view("allocation.rotor_speed_sq")  # after limits
        self.rotor_speed_cmd = view("allocation.rotor_speed")
        self.controls = view("allocation.controls")
        self.controls_slot = DIAGNOSTICS.span("allocation.controls").start  # (for compiled callers)
        self.kernel_code, self.io = 0, _IO  # fc/controllers/compiled.py: KERNEL_CASCADE
        consts = np.zeros(_CONSTANTS.slots)
        bus = Bus(_CONSTANTS, consts)
        filt, alloc = self.attitude_filter, self.allocator
        assert DIAGNOSTICS.span("conversion.acceleration_error_m_s2").stop == _D_CONV + 8  # convert_kernel's layout
        for name, value in (
            ("step_s", step_s), ("filter_alpha", filter_alpha(config.sensor_filter_time_constant_s, step_s)),
            ("incremental", 1.0 if incremental else 0.0), ("mass_kg", self.model.mass_kg),
            ("tan_max_tilt", self.converter.tan_max_tilt), ("min_up", self.converter.min_up), ("lo", alloc.lo),
            ("hi", alloc.hi), ("tol", alloc.tol), ("strategy", alloc.strategy_code),
            ("rotor_min_sq", airframe.rotor_speed_min_rad_s * airframe.rotor_speed_min_rad_s),
            ("rotor_max_sq", airframe.rotor_speed_max_rad_s * airframe.rotor_speed_max_rad_s),
            ("gains_tr", self.translational.gains), ("gains_ro", self.rotational.gains), ("g2_bar", self.model.g2),
            ("inertia", self.model.inertia_kg_m2), ("inertia_inv", self.model.inertia_inv_kg_m2),
            ("g_m", alloc.g), ("b_alloc", alloc.b), ("ad", filt.ad), ("bd", filt.bd), ("af", filt.a), ("bf", filt.b),
        ):
            bus.view(name)[:] = np.ravel(value)
        self._constants = consts
        self._state[_S_G1:_S_G1 + 16] = np.eye(4).ravel()

    def reset(self, est: Estimate | None = None) -> None:
        """Engage again at the next step: filters start at the measurements, integrals at zero."""
        self._state[_S_ENGAGED] = 0.0

    disengage = reset

    def step(self, est: Estimate, ref: Reference, body_to_ned: np.ndarray | None = None) -> np.ndarray:
        """Rotor speed commands (rad/s, a view of the diagnostics) for this estimate and reference.
        (`body_to_ned` is the estimate's own L_IB; the argument is accepted for compatibility.)"""
        cascade_kernel(est.values, ref.values, _IO, self.diagnostics, self._state, self._constants)
        return self.rotor_speed_cmd

    @property
    def nonfinite_steps(self) -> int:
        """Steps whose ω² from the inner loop held a NaN or ±inf (mapped to a limit)."""
        return int(self._state[_S_NONFINITE])

    @property
    def engaged(self) -> bool:
        return self._state[_S_ENGAGED] != 0.0

    @property
    def attitude_command(self) -> AttitudeThrustCommand:
        """Eq. (34)'s result of the last step."""
        return command_from_vector(self.diagnostics[_D_CONV:_D_CONV + 8])

    @property
    def allocation_report(self) -> AllocationReport:
        return self.allocator.report_from_vector(self.diagnostics[_D_REPORT:_D_REPORT + 10])

    def diagnostics_dict(self) -> dict:
        """Every signal of the last step as nested dicts (names after the paper's symbols)."""
        return DIAGNOSTICS.to_dict(DIAGNOSTICS.pack(self.diagnostics))


def warm_up(airframe: Airframe, step_s: float) -> None:
    """Load every kernel of both laws and both allocation strategies from numba's cache (or
    compile them, the first time after a change) by running one throwaway step of each, so no
    control step waits for the compiler, not even the first after a parameter switches the law."""
    est = Estimate()
    ref = Reference()
    for controller in ("intsmc", "ntsmc"):
        for allocation in ("clip", "axis_priority"):
            Cascade(CascadeConfig(controller=controller, allocation=allocation), airframe, step_s).step(est, ref)
