"""Baseline: incremental nonlinear dynamic inversion (INDI) in both loops of the paper's cascade.

Smeur, Chu and de Croon, "Adaptive incremental nonlinear dynamic inversion for attitude control
of micro air vehicles" (J. Guidance, Control, and Dynamics 39(3), 2016): the control increment
inverts the input effectiveness alone, Δu = G⁻¹ (ν − ÿ0), u = u0 + Δu, with the measured output
acceleration ÿ0 and the measured actuator state u0 filtered alike (synchronised); ν is a linear
virtual control. Sun et al.'s fault-tolerant INDI for the Bebop 2 (the identified model our plant
uses) is the same law. INTSMC (Eq. (14)) is this increment with the sliding-mode virtual control
v_eq + v_s in place of ν, so INDI here differs from INTSMC in ν only: the same incremental terms
(fc/estimation/incremental.py, FC_SENS_FILT_T), the same model Ḡ2 (§4.1 uncertainty), the same
Eq. (34) conversion, command filter and rotor allocation (FC_ALLOC).

    outer (n = 3):  ν_P = A_r − 2ζ_P ω_P ė − ω_P² e,       u_tr = u_tr,0 + ν_P − P̈0
    inner (n = 4):  ν_η = η̈_c − 2ζ_η ω_η ė_η − ω_η² e_η,   ν_T = T_r/m
                    ω² = ω²_0 + (G1 Ḡ2)⁻¹ (ν − ÿ0),  ÿ0 = [Ė Ω + E Ω̇0; (T/m)0]

With the model cancelled each error obeys ë + 2ζω ė + ω² e = 0. Gains by one rule
(fc/controllers/specs/indi.toml): ζ = 1; ω_η = 1/(2 T_f) = 25 rad/s, half the corner of the
synchronised filter the loop sees; ω_P = ω_η / 5 = 5 rad/s. The thrust channel increments T/m to
T_r/m directly (Smeur et al.'s cascaded INDI), with no ∫∫T/m channel.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fc.controllers.compiled import (
    ALLOCATION_CONSTANTS,
    KERNEL_INDI,
    OUTPUT_NONFINITE,
    OUTPUT_STATE,
    CompiledStep,
    allocation_constants,
    rotor_limits_kernel,
)
from fc.controllers.interface import AttitudeInput, AttitudeThrustController, Controller, ControllerInput, ControllerSetup
from fc.estimation.incremental import (
    ACCEL,
    RATE_DOT,
    ROTOR_SQ,
    SIZE as TERMS_SIZE,
    THRUST_PER_MASS,
    THRUST_VECTOR,
    IncrementalTerms,
    incremental_terms_kernel,
)
from fc.jit import jit
from fc.params.table import load_group
from fc.quadrotor.attitude_filter import AttitudeCommandFilter
from fc.quadrotor.cascade import DIAGNOSTICS, attitude_command_kernel
from fc.quadrotor.command_conversion import CommandConversionConfig, CommandConverter, setpoint_acceleration_kernel
from fc.quadrotor.rotational import inner_loop_signals
from fc.smc.effectiveness import solve_effectiveness_kernel
from fc.state import ATTITUDE_MODE_ATTITUDE
from sitl_common.records import Bus, Field, Record

SPECS = Path(__file__).resolve().parent / "specs"


def _pd(setup: ControllerSetup, prefix: str) -> tuple[float, float]:
    """(k_p, k_d) = (ω², 2ζω) of the `prefix` channels."""
    w, z = float(setup.params[f"{prefix}_W"]), float(setup.params[f"{prefix}_Z"])
    return w * w, 2.0 * z * w


# ------------------------------------------------------------------ the two loops' kernels
@jit
def indi_outer_kernel(position, velocity, ref_position, ref_velocity, ref_accel, accel, thrust_vector_0, accel_0,
                      kp, kd, e, e_dot, u_tr, epsilon):
    """The outer loop (n = 3): e, ė, ν_P = A_r − k_d ė − k_p e, u_tr = u_tr,0 + ν_P − P̈0 and the
    residual ε = P̈ − ν_P (measured acceleration against the one asked for)."""
    for i in range(3):
        e[i] = position[i] - ref_position[i]
        e_dot[i] = velocity[i] - ref_velocity[i]
        nu = ref_accel[i] - kd * e_dot[i] - kp * e[i]
        u_tr[i] = thrust_vector_0[i] + nu - accel_0[i]
        epsilon[i] = accel[i] - nu


@jit
def indi_inner_kernel(euler, rate, specific_force, rate_dot_raw, rate_dot_0, thrust_per_mass_0, rotor_speed_sq_0,
                      eta_c, eta_c_dot, eta_c_ddot, thrust_per_mass_ref, kp, kd, g2_bar, g1, e_dot_mat, eta_dot,
                      drift, y_r_ddot, y_ddot, y_ddot_0, nu, e, e_dot, epsilon, rhs, work, rotor_speed_sq_cmd):
    """The inner loop (n = 4): E(η), the errors and ÿ, ÿ0 (`inner_loop_signals`, as INTSMC's;
    the thrust channel without integrals), ν = [η̈_c − k_d ė_η − k_p e_η; T_r/m], then
    ω² = ω²_0 + (G1 Ḡ2)⁻¹ (ν − ÿ0) and ε = ÿ − ν."""
    inner_loop_signals(euler, rate, rate_dot_raw, rate_dot_0, eta_c, eta_c_dot, eta_c_ddot, 0.0, 0.0,
                       thrust_per_mass_ref, -specific_force[2], thrust_per_mass_0, g1[:3, :3], e_dot_mat, eta_dot,
                       drift, e, e_dot, y_r_ddot, y_ddot, y_ddot_0)
    for i in range(3):
        nu[i] = y_r_ddot[i] - kd * e_dot[i] - kp * e[i]
    nu[3] = thrust_per_mass_ref
    for i in range(4):
        rhs[i] = nu[i] - y_ddot_0[i]
        epsilon[i] = y_ddot[i] - nu[i]
    solve_effectiveness_kernel(g1, g2_bar, rhs, rotor_speed_sq_cmd, work)
    for i in range(4):
        rotor_speed_sq_cmd[i] = rotor_speed_sq_0[i] + rotor_speed_sq_cmd[i]


class INDIAttitude(AttitudeThrustController):
    """The inner loop alone: η_c, η̇_c, η̈_c and T_r/m to ω² (module docstring). `signals`, if
    given, is the FC's bus of the paper's symbols, whose inner.* slots it then writes."""

    name = "indi-attitude"
    parameters = load_group(SPECS / "indi.toml")

    def __init__(self, setup: ControllerSetup, terms: IncrementalTerms | None = None, signals: Bus | None = None) -> None:
        super().__init__(setup)
        self.kp, self.kd = _pd(setup, "INDI_ATT")
        self.own_terms = terms is None
        self.terms = IncrementalTerms(float(setup.params["FC_SENS_FILT_T"]), setup.step_s) if terms is None else terms
        self.g2 = np.array(setup.model.g2)
        self.g1 = np.eye(4)
        self.e_dot_mat, self.work = np.zeros((3, 3)), np.zeros((4, 4))
        self.eta_dot, self.drift = np.zeros(3), np.zeros(4)
        self.y_r_ddot, self.y_ddot, self.y_ddot_0, self.nu, self.rhs = (np.zeros(4) for _ in range(5))
        view = (lambda name: signals.view(f"inner.{name}")) if signals is not None else (lambda name: np.zeros(4))
        self.e, self.e_dot, self.epsilon, self.rotor_speed_sq_cmd = (
            view(name) for name in ("e", "e_dot", "epsilon", "rotor_speed_sq_cmd"))

    def reset(self) -> None:
        if self.own_terms:
            self.terms.reset()

    def step(self, inputs: AttitudeInput) -> np.ndarray:
        est, t = inputs.estimate, self.terms
        if self.own_terms:
            t.update(est, est.body_to_ned)
        indi_inner_kernel(est.euler_rad, est.rate_body_rad_s, est.specific_force_body_m_s2, t.rate_dot_raw,
                          t.rate_dot_0, t.thrust_per_mass_0, t.rotor_speed_sq_0, inputs.eta_c, inputs.eta_c_dot,
                          inputs.eta_c_ddot, inputs.thrust_per_mass, self.kp, self.kd, self.g2, self.g1,
                          self.e_dot_mat, self.eta_dot, self.drift, self.y_r_ddot, self.y_ddot, self.y_ddot_0,
                          self.nu, self.e, self.e_dot, self.epsilon, self.rhs, self.work, self.rotor_speed_sq_cmd)
        return self.rotor_speed_sq_cmd


class INDIController(Controller):
    """INDI in both loops (module docstring). `compiled_step` builds the FC's compiled form."""

    name = "indi"
    compiled = True
    attitude_setpoints = True  # an attitude setpoint replaces the outer loop's u_tr (`setpoint_acceleration_kernel`)
    parameters = INDIAttitude.parameters

    def __init__(self, setup: ControllerSetup) -> None:
        super().__init__(setup)
        p = setup.params
        self.kp, self.kd = _pd(setup, "INDI_POS")
        self.terms = IncrementalTerms(float(p["FC_SENS_FILT_T"]), setup.step_s)
        self.attitude = INDIAttitude(setup, self.terms, setup.signals)
        self.converter = CommandConverter(CommandConversionConfig(max_tilt_rad=math.radians(float(p["FC_TILT_MAX"]))))
        self.mass_kg = setup.model.mass_kg
        sig = setup.signal
        self.e, self.e_dot, self.u_tr, self.eps_outer = sig("outer.e"), sig("outer.e_dot"), sig("outer.u_tr"), \
            sig("outer.epsilon")
        start = setup.signals.record.span("conversion.roll_r").start
        self.conversion = setup.signals.values[start:start + 8]  # convert_kernel's layout (fc/quadrotor/cascade.py)
        self.eta_c, self.eta_c_dot, self.eta_c_ddot = sig("conversion.eta_c"), sig("conversion.eta_c_dot"), \
            sig("conversion.eta_c_ddot")
        self.filter = AttitudeCommandFilter(float(p["FC_ATT_CF_W"]), float(p["FC_ATT_CF_Z"]), setup.step_s,
                                            outputs=(self.eta_c[0:2], self.eta_c_dot[0:2], self.eta_c_ddot[0:2]))
        self.allocator = setup.allocator()
        self.w2 = np.zeros(4)
        self._engage = True

    def reset(self) -> None:
        self.terms.reset()
        self._engage = True

    def step(self, inputs: ControllerInput) -> np.ndarray:
        est, ref, t = inputs.estimate, inputs.reference, self.terms
        t.update(est, est.body_to_ned)
        if self._engage:  # the command filter starts at the measured attitude, at rest
            self.filter.reset(est.euler_rad[:2])
            self._engage = False
        if ref.attitude_mode == ATTITUDE_MODE_ATTITUDE:  # the setpoint stands in for the outer loop
            for signal in (self.e, self.e_dot, self.eps_outer):
                signal[:] = math.nan  # ("does not apply", as the cascade logs it)
        else:
            indi_outer_kernel(est.position_ned_m, est.velocity_ned_m_s, ref.position_ned_m, ref.velocity_ned_m_s,
                              ref.accel_ned_m_s2, est.accel_ned_m_s2, t.thrust_vector_0, t.accel_ned_0, self.kp,
                              self.kd, self.e, self.e_dot, self.u_tr, self.eps_outer)
        setpoint_acceleration_kernel(ref.attitude_vector, est.euler_rad[2], self.converter.tan_max_tilt, self.u_tr)
        filt = self.filter
        attitude_command_kernel(self.u_tr, est.euler_rad[2], self.mass_kg, self.converter.tan_max_tilt,
                                self.converter.min_up, filt.ad, filt.bd, filt.a, filt.b, ref.yaw_rad, ref.yaw_rate_rad_s,
                                ref.yaw_accel_rad_s2, self.conversion, self.eta_c, self.eta_c_dot, self.eta_c_ddot)
        w2 = self.attitude.step(AttitudeInput(inputs.time_us, est, self.eta_c, self.eta_c_dot, self.eta_c_ddot,
                                              float(self.conversion[3]), inputs.step_s))
        self.allocator.allocate(w2, self.w2)
        return np.sqrt(self.w2)

    @classmethod
    def compiled_step(cls, setup: ControllerSetup) -> CompiledStep:
        """The FC's compiled INDI (`indi_kernel`), its constants taken from a library instance."""
        lib = cls(setup)
        a, filt, alloc = lib.attitude, lib.filter, lib.allocator
        constants = np.zeros(_CONSTANTS.slots)
        bus = Bus(_CONSTANTS, constants)
        for name, value in (
            ("step_s", setup.step_s), ("filter_alpha", lib.terms.alpha), ("mass_kg", lib.mass_kg),
            ("tan_max_tilt", lib.converter.tan_max_tilt), ("min_up", lib.converter.min_up),
            ("pos_kp", lib.kp), ("pos_kd", lib.kd), ("att_kp", a.kp), ("att_kd", a.kd), ("g2_bar", a.g2),
            ("ad", filt.ad), ("bd", filt.bd), ("af", filt.a), ("bf", filt.b),
            ("allocation", allocation_constants(alloc)),
        ):
            bus.view(name)[:] = np.ravel(value)
        state = np.zeros(_STATE.slots)
        state[_S_G1:_S_G1 + 16] = np.eye(4).ravel()
        return CompiledStep(cls.name, indi_kernel, KERNEL_INDI, setup.signals, state, constants, _S_ENGAGED,
                            _S_OUTPUT + OUTPUT_NONFINITE, setup.model)


# ------------------------------------------------------------------ the fused kernel
# INDI's state and scratch, and its constants: one vector each (as the cascade's).
_STATE = Record("intsmc_sitl/INDIState", [
    Field(name, "float64", n) for name, n in (
        ("terms_filtered", TERMS_SIZE), ("terms_raw", TERMS_SIZE), ("last_rate", 3), ("have_rate", 1),
        ("filter_initialised", 1), ("engaged", 1), ("g1", 16), ("e_dot_mat", 9), ("eta_dot", 3), ("drift", 4),
        ("y_r_ddot", 4), ("y_ddot", 4), ("y_ddot_0", 4), ("nu", 4), ("rhs", 4), ("work", 16),
        ("output", OUTPUT_STATE.slots))
])
_CONSTANTS = Record("intsmc_sitl/INDIConstants", [
    Field(name, "float64", n) for name, n in (
        ("step_s", 1), ("filter_alpha", 1), ("mass_kg", 1), ("tan_max_tilt", 1), ("min_up", 1), ("pos_kp", 1),
        ("pos_kd", 1), ("att_kp", 1), ("att_kd", 1), ("g2_bar", 16), ("ad", 4), ("bd", 2), ("af", 4), ("bf", 2),
        ("allocation", ALLOCATION_CONSTANTS.slots))
])
_S = {f.name: _STATE.span(f.name).start for f in _STATE.fields}
_C = {f.name: _CONSTANTS.span(f.name).start for f in _CONSTANTS.fields}
_D = {path: DIAGNOSTICS.span(path).start for path in (
    "outer.e", "outer.e_dot", "outer.u_tr", "outer.epsilon", "conversion.roll_r", "conversion.eta_c",
    "conversion.eta_c_dot", "conversion.eta_c_ddot", "inner.e", "inner.e_dot", "inner.epsilon",
    "inner.rotor_speed_sq_cmd")}
_S_FILTERED, _S_RAW, _S_LAST_RATE, _S_HAVE_RATE, _S_INITIALISED, _S_ENGAGED, _S_G1, _S_EDOT, _S_ETA_DOT = (
    _S["terms_filtered"], _S["terms_raw"], _S["last_rate"], _S["have_rate"], _S["filter_initialised"],
    _S["engaged"], _S["g1"], _S["e_dot_mat"], _S["eta_dot"])
_S_DRIFT, _S_YR, _S_Y, _S_Y0, _S_NU, _S_RHS, _S_WORK, _S_OUTPUT = (
    _S["drift"], _S["y_r_ddot"], _S["y_ddot"], _S["y_ddot_0"], _S["nu"], _S["rhs"], _S["work"], _S["output"])
_C_STEP, _C_ALPHA, _C_MASS, _C_TAN, _C_MIN_UP, _C_POS_KP, _C_POS_KD, _C_ATT_KP, _C_ATT_KD, _C_G2 = (
    _C["step_s"], _C["filter_alpha"], _C["mass_kg"], _C["tan_max_tilt"], _C["min_up"], _C["pos_kp"],
    _C["pos_kd"], _C["att_kp"], _C["att_kd"], _C["g2_bar"])
_C_AD, _C_BD, _C_AF, _C_BF, _C_ALLOC = _C["ad"], _C["bd"], _C["af"], _C["bf"], _C["allocation"]
_C_ALLOC_END, _S_OUTPUT_END = _C_ALLOC + ALLOCATION_CONSTANTS.slots, _S_OUTPUT + OUTPUT_STATE.slots
_D_E, _D_E_DOT, _D_U_TR, _D_EPS, _D_CONV, _D_ETA_C, _D_ETA_C_DOT, _D_ETA_C_DDOT = (
    _D["outer.e"], _D["outer.e_dot"], _D["outer.u_tr"], _D["outer.epsilon"], _D["conversion.roll_r"],
    _D["conversion.eta_c"], _D["conversion.eta_c_dot"], _D["conversion.eta_c_ddot"])
_D_IN_E, _D_IN_E_DOT, _D_IN_EPS, _D_IN_U = (
    _D["inner.e"], _D["inner.e_dot"], _D["inner.epsilon"], _D["inner.rotor_speed_sq_cmd"])


@jit
def indi_kernel(est, ref, io, diag, mem, c):
    """One step of `INDIController` (the same kernels in the same order), all state in `mem`,
    the signals in `diag` (fc/controllers/compiled.py has the signature)."""
    p, v, eu, om, f, acc, w, dcm = io[0], io[1], io[2], io[3], io[4], io[5], io[6], io[7]
    rp, rv, ra, ryaw, ryaw_rate, ryaw_accel, ratt = io[8], io[9], io[10], io[11], io[12], io[13], io[14]
    euler = est[eu:eu + 3]
    filtered = mem[_S_FILTERED:_S_FILTERED + TERMS_SIZE]
    raw = mem[_S_RAW:_S_RAW + TERMS_SIZE]
    eta_c = diag[_D_ETA_C:_D_ETA_C + 3]
    eta_c_dot = diag[_D_ETA_C_DOT:_D_ETA_C_DOT + 3]
    eta_c_ddot = diag[_D_ETA_C_DDOT:_D_ETA_C_DDOT + 3]
    if mem[_S_ENGAGED] == 0.0:  # reset(): the terms' filter afresh, the command filter at the attitude, at rest
        mem[_S_HAVE_RATE] = 0.0
        mem[_S_INITIALISED] = 0.0
        eta_c[0], eta_c[1] = euler[0], euler[1]
        for i in range(2):
            eta_c_dot[i] = 0.0
            eta_c_ddot[i] = 0.0
        mem[_S_ENGAGED] = 1.0
    incremental_terms_kernel(est[om:om + 3], mem[_S_LAST_RATE:_S_LAST_RATE + 3], mem[_S_HAVE_RATE] != 0.0,
                             c[_C_STEP], est[f:f + 3], est[acc:acc + 3], est[dcm:dcm + 9].reshape((3, 3)),
                             est[w:w + 4], raw, filtered, c[_C_ALPHA], mem[_S_INITIALISED] != 0.0)
    mem[_S_HAVE_RATE] = 1.0
    mem[_S_INITIALISED] = 1.0
    u_tr = diag[_D_U_TR:_D_U_TR + 3]
    if ref[ratt] == ATTITUDE_MODE_ATTITUDE:
        for i in range(3):
            diag[_D_E + i] = math.nan
            diag[_D_E_DOT + i] = math.nan
            diag[_D_EPS + i] = math.nan
    else:
        indi_outer_kernel(est[p:p + 3], est[v:v + 3], ref[rp:rp + 3], ref[rv:rv + 3], ref[ra:ra + 3],
                          est[acc:acc + 3], filtered[THRUST_VECTOR:THRUST_VECTOR + 3], filtered[ACCEL:ACCEL + 3],
                          c[_C_POS_KP], c[_C_POS_KD], diag[_D_E:_D_E + 3], diag[_D_E_DOT:_D_E_DOT + 3], u_tr,
                          diag[_D_EPS:_D_EPS + 3])
    setpoint_acceleration_kernel(ref[ratt:ratt + 4], euler[2], c[_C_TAN], u_tr)
    conversion = diag[_D_CONV:_D_CONV + 8]
    attitude_command_kernel(u_tr, euler[2], c[_C_MASS], c[_C_TAN], c[_C_MIN_UP], c[_C_AD:_C_AD + 4].reshape((2, 2)),
                            c[_C_BD:_C_BD + 2], c[_C_AF:_C_AF + 4].reshape((2, 2)), c[_C_BF:_C_BF + 2], ref[ryaw],
                            ref[ryaw_rate], ref[ryaw_accel], conversion, eta_c, eta_c_dot, eta_c_ddot)
    w2_cmd = diag[_D_IN_U:_D_IN_U + 4]
    indi_inner_kernel(euler, est[om:om + 3], est[f:f + 3], raw[RATE_DOT:RATE_DOT + 3], filtered[RATE_DOT:RATE_DOT + 3],
                      filtered[THRUST_PER_MASS], filtered[ROTOR_SQ:ROTOR_SQ + 4], eta_c, eta_c_dot, eta_c_ddot,
                      conversion[3], c[_C_ATT_KP], c[_C_ATT_KD], c[_C_G2:_C_G2 + 16].reshape((4, 4)),
                      mem[_S_G1:_S_G1 + 16].reshape((4, 4)), mem[_S_EDOT:_S_EDOT + 9].reshape((3, 3)),
                      mem[_S_ETA_DOT:_S_ETA_DOT + 3], mem[_S_DRIFT:_S_DRIFT + 4], mem[_S_YR:_S_YR + 4],
                      mem[_S_Y:_S_Y + 4], mem[_S_Y0:_S_Y0 + 4], mem[_S_NU:_S_NU + 4], diag[_D_IN_E:_D_IN_E + 4],
                      diag[_D_IN_E_DOT:_D_IN_E_DOT + 4], diag[_D_IN_EPS:_D_IN_EPS + 4], mem[_S_RHS:_S_RHS + 4],
                      mem[_S_WORK:_S_WORK + 16].reshape((4, 4)), w2_cmd)
    rotor_limits_kernel(w2_cmd, c[_C_ALLOC:_C_ALLOC_END], mem[_S_OUTPUT:_S_OUTPUT_END], diag)
