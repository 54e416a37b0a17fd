"""The generic NTSMC / INTSMC of `fc.smc` against the guarantees of the paper's §2.

Plants are simulated with RK4 at a fine fixed step while u is held (zero-order hold) over each
control period, as on the flight controller. The residual perturbation ε = ÿ − (v_eq + v_s) of
Eq. (8) / (15) is evaluated along the *continuous* trajectory (v_eq, v_s recomputed from the
state at every fine sample, ÿ the plant's true acceleration under the held u), so sampling is
treated exactly as the paper treats any perturbation: Theorem 1 / Corollary 1 then give
|s_i| ≤ Δ_i = (sup|ε_i| / (k2_i − η))^(1/ρ_i), |e_i| ≤ 2Δ_i, |ė_i| ≤ (Δ_i/λ_i)^(1/γ_i).
ÿ jumps at sample instants, so every period is sampled at both ends (t_k⁺ and t_{k+1}⁻).

On time bounds: the proof of Theorem 1 applies Lemma 2 with effective gains λγ|ė|^(γ−1)k that
vanish at ė = 0, so it bounds nothing in seconds. What Eq. (8) does say exactly is that, in the
clock dτ_i = λ_i γ_i |ė_i|^(γ_i−1) dt, ds_i/dτ_i = ε_i − k1_i s_i − k2_i sig(s_i)^ρ_i. For ε = 0
Lemma 2 (V = s_i²/2) is then attained exactly, and because the reaching law is decreasing in s,
a perturbed solution stays within ∫|ε_i| dτ_i of the unperturbed one. Test 1 checks that.

Nothing here depends on machine speed: all times are simulated times.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from fc.smc import (
    INTSMC,
    NTSMC,
    INTSMCOutput,
    NTSMCOutput,
    SlidingModeGains,
    channel_reaching_time,
    equivalent_virtual_control,
    lemma2_reaching_time,
    reaching_law,
    reaching_time_bound,
    residual_perturbation,
    settling_time_on_surface,
    sig,
    sliding_bound,
    sliding_variable,
    sliding_variable_rate,
    surface_gain,
    ultimate_bounds,
)

ETA = 1e-3  # the η of Theorem 1 (any 0 < η < k2 is admissible; small keeps Δ tight)


# ----------------------------------------------------------------------------------------------
# Fixed-step simulation with a zero-order hold
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plant:
    """A system in the form of Eq. (1): ẋ = derivative(t, x, u), y and ẏ, and ÿ."""

    derivative: Callable[[float, np.ndarray, np.ndarray], np.ndarray]
    output: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]  # (y, ẏ)
    output_accel: Callable[[float, np.ndarray, np.ndarray], np.ndarray]  # ÿ


@dataclass(frozen=True)
class Trajectory:
    """Fine samples; each control period contributes substeps + 1 rows (both ends)."""

    t: np.ndarray
    y: np.ndarray
    y_dot: np.ndarray
    y_ddot: np.ndarray
    sample_t: np.ndarray  # control instants t_k
    sample_y: np.ndarray  # y(t_k)


Controller = Callable[[int, float, np.ndarray], np.ndarray]  # (k, t_k, x(t_k)) -> u_k


def simulate(
    plant: Plant, controller: Controller, x0: np.ndarray, t_end: float, period: float, substeps: int
) -> Trajectory:
    """RK4 with u held over each control period."""
    h = period / substeps
    n_periods = int(round(t_end / period))
    x = np.array(x0, dtype=float)
    rows_t, rows_y, rows_yd, rows_ydd, sample_y = [], [], [], [], []

    def record(t: float, x_now: np.ndarray, u: np.ndarray) -> None:
        y, y_dot = plant.output(x_now)
        rows_t.append(t)
        rows_y.append(y)
        rows_yd.append(y_dot)
        rows_ydd.append(plant.output_accel(t, x_now, u))

    for k in range(n_periods):
        t_k = k * period
        sample_y.append(plant.output(x)[0])
        u = np.array(controller(k, t_k, x), dtype=float)
        for m in range(substeps):
            t = t_k + m * h
            record(t, x, u)
            k1 = plant.derivative(t, x, u)
            k2 = plant.derivative(t + 0.5 * h, x + 0.5 * h * k1, u)
            k3 = plant.derivative(t + 0.5 * h, x + 0.5 * h * k2, u)
            k4 = plant.derivative(t + h, x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        record(t_k + period, x, u)  # t_{k+1}⁻: the end of the hold, where ZOH error peaks
    return Trajectory(
        t=np.array(rows_t),
        y=np.array(rows_y),
        y_dot=np.array(rows_yd),
        y_ddot=np.array(rows_ydd),
        sample_t=np.arange(n_periods) * period,
        sample_y=np.array(sample_y),
    )


@dataclass(frozen=True)
class Analysis:
    """Eq. (3) s, ε of Eq. (8)/(15) and the τ clock along a trajectory."""

    e: np.ndarray
    e_dot: np.ndarray
    s: np.ndarray
    epsilon: np.ndarray
    tau: np.ndarray  # τ_i(t) = ∫ λ_i γ_i |ė_i|^(γ_i−1) dt


def analyse(traj: Trajectory, reference: Callable, gains: SlidingModeGains) -> Analysis:
    y_r, y_r_dot, y_r_ddot = reference(traj.t[:, None])
    e = traj.y - y_r
    e_dot = traj.y_dot - y_r_dot
    s = sliding_variable(e, e_dot, gains)
    v_eq = equivalent_virtual_control(y_r_ddot, e_dot, gains)
    v_s = reaching_law(s, gains)
    clock_rate = surface_gain(e_dot, gains.lambda_, gains.gamma)
    increments = 0.5 * (clock_rate[1:] + clock_rate[:-1]) * np.diff(traj.t)[:, None]
    tau = np.vstack([np.zeros((1, gains.n_channels)), np.cumsum(increments, axis=0)])
    return Analysis(e, e_dot, s, residual_perturbation(traj.y_ddot, v_eq, v_s), tau)


# ----------------------------------------------------------------------------------------------
# Plant 1: double integrator ÿ = u + d (Eq. (1) with G1 = G2 = I, f2 = 0)
# ----------------------------------------------------------------------------------------------

DI_GAINS = SlidingModeGains(
    lambda_=[1.0, 0.5], gamma=[1.4, 5.0 / 3.0], k1=[1.0, 3.0], k2=[0.6, 2.0], rho=[0.6, 0.5]
)
DI_AMPLITUDE = np.array([0.5, 0.3])
DI_FREQ = np.array([1.0, 2.0])
DI_X0 = np.array([1.0, -0.5, 0.0, 0.3])  # [y, ẏ]; the reference starts at y_r = 0, ẏ_r = A ω


def di_reference(t):
    phase = DI_FREQ * t
    return (
        DI_AMPLITUDE * np.sin(phase),
        DI_AMPLITUDE * DI_FREQ * np.cos(phase),
        -DI_AMPLITUDE * DI_FREQ**2 * np.sin(phase),
    )


def double_integrator(disturbance: Callable[[float], np.ndarray]) -> Plant:
    return Plant(
        derivative=lambda t, x, u: np.concatenate((x[2:], u + disturbance(t))),
        output=lambda x: (x[:2], x[2:]),
        output_accel=lambda t, x, u: u + disturbance(t),
    )


def run_di_ntsmc(disturbance: Callable[[float], np.ndarray], t_end: float, period: float) -> Trajectory:
    controller = NTSMC(DI_GAINS)
    out = NTSMCOutput.allocate(2)

    def control(k: int, t: float, x: np.ndarray) -> np.ndarray:
        y_r, y_r_dot, y_r_ddot = di_reference(t)
        return controller.compute(x[:2] - y_r, x[2:] - y_r_dot, y_r_ddot, out=out).u  # Ḡ2 = I, f̄2 = 0

    return simulate(double_integrator(disturbance), control, DI_X0, t_end, period, substeps=2)


def test_double_integrator_reaches_in_lemma2_time_then_settles_within_t_s():
    """Perfect model (ε is only the zero-order hold). Per channel:
    1. Lemma 2 in the τ clock: |s(τ) − s_cf(τ)| ≤ ∫|ε| dτ, with s_cf the exact ε = 0 solution
       |s_cf|^(1−ρ) = (|s0|^(1−ρ) + k2/k1) e^(−(1−ρ) k1 τ) − k2/k1, which reaches 0 at
       τ* = `channel_reaching_time`; reaching happens at a finite t_r (τ(t_r) = τ*).
    2. After t_r, |s| ≤ Δ (Eq. (25): the band is invariant), and |e| ≤ 2Δ is reached no later
       than t_r + t_s(|e(t_r)|) + one control period (t_s below Eq. (3), applied to the band
       |s| ≤ Δ as in `settling_time_on_surface`; the extra period covers the sample spacing),
       and no earlier than t_r + t_s(|e(t_r)| + Δ) − t_s(3Δ) (the same argument from below).
    3. Afterwards |e| ≤ 2Δ (Eq. (30)) and |ė| ≤ (Δ/λ)^(1/γ) (Eq. (29)), and that band is
       sampling-limited: below 1e-2 at 1 kHz.
    """
    period = 1e-3
    traj = run_di_ntsmc(lambda t: np.zeros(2), t_end=5.0, period=period)
    a = analyse(traj, di_reference, DI_GAINS)
    tau_star = channel_reaching_time(a.s[0], DI_GAINS)
    for i in range(2):
        k1, k2, rho = DI_GAINS.k1[i], DI_GAINS.k2[i], DI_GAINS.rho[i]
        reached = a.tau[:, i] >= tau_star[i]
        assert reached.any(), f"channel {i}: s did not reach the surface in finite time"
        i_r = int(np.argmax(reached))
        # 1. Lemma 2 (exact in τ) plus the comparison bound for the ZOH perturbation.
        w = (abs(a.s[0, i]) ** (1 - rho) + k2 / k1) * np.exp(-(1 - rho) * k1 * a.tau[: i_r + 1, i]) - k2 / k1
        s_closed_form = np.sign(a.s[0, i]) * np.maximum(w, 0.0) ** (1.0 / (1 - rho))
        clock_rate = surface_gain(a.e_dot[: i_r + 1, i], DI_GAINS.lambda_[i], DI_GAINS.gamma[i])
        eps_dtau = np.abs(a.epsilon[: i_r + 1, i]) * clock_rate
        # Upper Riemann sum: within a hold |ε| grows from ~0 at t_k⁺, so the larger end bounds it.
        upper = np.maximum(eps_dtau[1:], eps_dtau[:-1]) * np.diff(traj.t[: i_r + 1])
        comparison = np.concatenate(([0.0], np.cumsum(upper)))
        assert np.all(np.abs(a.s[: i_r + 1, i] - s_closed_form) <= comparison + 1e-9), f"channel {i}"
        assert comparison[-1] < 1e-2 * abs(a.s[0, i])  # the check is not vacuous
        # 2. Sliding phase: Theorem 1 band for the ZOH ε after t_r, and t_s.
        after = traj.t >= traj.t[i_r]
        delta = sliding_bound(np.abs(a.epsilon[after, i]).max(), k2, rho, ETA)
        assert np.abs(a.s[after, i]).max() <= delta, f"channel {i}: left the Δ band"
        t_s = settling_time_on_surface(a.e[i_r, i], DI_GAINS.lambda_[i], DI_GAINS.gamma[i])
        in_band = after & (np.abs(a.e[:, i]) <= 2.0 * delta)
        assert in_band.any()
        t_settled = traj.t[int(np.argmax(in_band))]
        assert t_settled - traj.t[i_r] <= t_s + period, f"channel {i}: slower than t_s"
        # And no faster than |ė| ≤ ((|e| + Δ)/λ)^(1/γ) allows: t_s(|e(t_r)| + Δ) − t_s(3Δ).
        fastest = settling_time_on_surface(
            np.array([abs(a.e[i_r, i]) + delta, 3.0 * delta]), DI_GAINS.lambda_[i], DI_GAINS.gamma[i]
        )
        assert t_settled - traj.t[i_r] >= fastest[0] - fastest[1], f"channel {i}: faster than possible"
        # 3. Ultimate bounds after settling, and they are small.
        late = traj.t >= traj.t[i_r] + t_s + period
        assert np.abs(a.e[late, i]).max() <= 2.0 * delta
        assert np.abs(a.e_dot[late, i]).max() <= (delta / DI_GAINS.lambda_[i]) ** (1.0 / DI_GAINS.gamma[i])
        assert 2.0 * delta < 1e-2


def test_double_integrator_with_bounded_disturbance_obeys_corollary1_bounds():
    """ÿ = u + d(t), |d_i| ≤ D_i, controller unaware of d. Corollary 1 with ε bounded by the
    measured sup |ε| (= D plus the small ZOH part, checked): after the transient (second half of
    the run, several reaching times) |s| ≤ Δ, |e| ≤ 2Δ, |ė| ≤ (Δ/λ)^(1/γ)."""
    d_max = np.array([0.3, 0.8])

    def disturbance(t: float) -> np.ndarray:
        return d_max * np.sin(np.array([3.0 * t, 5.0 * t + 1.0]))

    t_end = 8.0
    traj = run_di_ntsmc(disturbance, t_end=t_end, period=1e-3)
    a = analyse(traj, di_reference, DI_GAINS)
    late = traj.t >= t_end / 2
    eps_bound = np.abs(a.epsilon[late]).max(axis=0)
    assert np.all(eps_bound <= 1.1 * d_max)  # ε is the disturbance, not a broken cancellation
    assert np.all(eps_bound >= 0.9 * d_max)
    bounds = ultimate_bounds(eps_bound, DI_GAINS, ETA)
    assert np.all(np.abs(a.s[late]).max(axis=0) <= bounds.s)
    assert np.all(np.abs(a.e[late]).max(axis=0) <= bounds.e)
    assert np.all(np.abs(a.e_dot[late]).max(axis=0) <= bounds.e_dot)
    # The disturbance is felt (so the bound is tested, not a perfect-model run in disguise).
    assert np.all(np.abs(a.s[late]).max(axis=0) >= 1e-3)


# ----------------------------------------------------------------------------------------------
# Plant 2: rigid-body attitude in ZYX Euler angles (a spacecraft-like body, no rotors)
#   x1 = η = (φ, θ, ψ), x2 = Ω (body rates), u = torque (N·m):
#   η̇ = E(η) Ω  (G1 = E, state dependent),  Ω̇ = −J⁻¹ Ω×(JΩ) + J⁻¹ u + J⁻¹ τ_d(t)
#   f2 = −J⁻¹ Ω×(JΩ), G2 = J⁻¹, drift h = (∂(EΩ)/∂η) EΩ = Ė Ω.
# ----------------------------------------------------------------------------------------------

INERTIA = np.array([[0.020, 0.0005, -0.001], [0.0005, 0.025, 0.0], [-0.001, 0.0, 0.040]])
INERTIA.setflags(write=False)
INERTIA_INV = np.linalg.inv(INERTIA)
INERTIA_INV.setflags(write=False)
# The controller's wrong model: diagonal only, each axis off by a factor in the paper's range.
INERTIA_WRONG = np.diag(np.diag(INERTIA) * np.array([0.6, 1.5, 1.2]))
INERTIA_WRONG.setflags(write=False)

RB_GAINS = SlidingModeGains.uniform(3, lambda_=0.5, gamma=5.0 / 3.0, k1=10.0, k2=4.0, rho=0.5)
RB_AMPLITUDE = np.array([0.3, 0.2, 0.5])
RB_FREQ = np.array([1.0, 0.8, 0.5])
RB_PHASE = np.array([0.0, 0.5, 0.0])
RB_OFFSET = np.array([0.05, -0.03, 0.08])


def rb_reference(t):
    phase = RB_FREQ * t + RB_PHASE
    return (
        RB_AMPLITUDE * np.sin(phase),
        RB_AMPLITUDE * RB_FREQ * np.cos(phase),
        -RB_AMPLITUDE * RB_FREQ**2 * np.sin(phase),
    )


def euler_rate_matrix(eta: np.ndarray) -> np.ndarray:
    """G1 = E(η): η̇ = E Ω for ZYX Euler angles."""
    sin_phi, cos_phi = math.sin(eta[0]), math.cos(eta[0])
    tan_theta, cos_theta = math.tan(eta[1]), math.cos(eta[1])
    return np.array(
        [
            [1.0, sin_phi * tan_theta, cos_phi * tan_theta],
            [0.0, cos_phi, -sin_phi],
            [0.0, sin_phi / cos_theta, cos_phi / cos_theta],
        ]
    )


def euler_drift(eta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """h = (∂(E Ω)/∂η) E Ω = (∂E/∂φ φ̇ + ∂E/∂θ θ̇) Ω (E does not depend on ψ)."""
    sin_phi, cos_phi = math.sin(eta[0]), math.cos(eta[0])
    sin_theta, cos_theta = math.sin(eta[1]), math.cos(eta[1])
    tan_theta, sec2 = sin_theta / cos_theta, 1.0 / cos_theta**2
    phi_dot, theta_dot = (euler_rate_matrix(eta) @ omega)[:2]
    _, q, r = omega
    d_phi = np.array(
        [(cos_phi * q - sin_phi * r) * tan_theta, -sin_phi * q - cos_phi * r, (cos_phi * q - sin_phi * r) / cos_theta]
    )
    d_theta = (sin_phi * q + cos_phi * r) * sec2 * np.array([1.0, 0.0, sin_theta])
    return d_phi * phi_dot + d_theta * theta_dot


def gyroscopic(omega: np.ndarray, inertia: np.ndarray, inertia_inv: np.ndarray) -> np.ndarray:
    """f2 = −J⁻¹ (Ω × J Ω)."""
    p, q, r = omega
    a, b, c = inertia @ omega
    return -inertia_inv @ np.array([q * c - r * b, r * a - p * c, p * b - q * a])


def rigid_body(torque_disturbance: Callable[[float], np.ndarray]) -> Plant:
    def omega_dot(t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return gyroscopic(x[3:], INERTIA, INERTIA_INV) + INERTIA_INV @ (u + torque_disturbance(t))

    return Plant(
        derivative=lambda t, x, u: np.concatenate((euler_rate_matrix(x[:3]) @ x[3:], omega_dot(t, x, u))),
        output=lambda x: (x[:3], euler_rate_matrix(x[:3]) @ x[3:]),
        output_accel=lambda t, x, u: euler_drift(x[:3], x[3:]) + euler_rate_matrix(x[:3]) @ omega_dot(t, x, u),
    )


def no_torque(t: float) -> np.ndarray:
    return np.zeros(3)


def gust_torque(t: float) -> np.ndarray:
    """A bounded external torque (N·m), ~0.5 rad/s² on this body."""
    return np.array(
        [0.01 + 0.005 * math.sin(2.0 * t), -0.008 + 0.004 * math.sin(3.0 * t + 1.0), 0.006 * math.sin(1.5 * t)]
    )


RB_X0 = np.concatenate((rb_reference(0.0)[0] + RB_OFFSET, np.zeros(3)))


def rb_errors(t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(G1, e, ė, ÿ_r) at the sample: the caller's part of the law."""
    y_r, y_r_dot, y_r_ddot = rb_reference(t)
    g1 = euler_rate_matrix(x[:3])
    return g1, x[:3] - y_r, g1 @ x[3:] - y_r_dot, y_r_ddot


def rb_ntsmc(inertia_model: np.ndarray, know_f2: bool) -> Controller:
    controller = NTSMC(RB_GAINS)
    g2_bar = np.linalg.inv(inertia_model)

    def control(k: int, t: float, x: np.ndarray) -> np.ndarray:
        g1, e, e_dot, y_r_ddot = rb_errors(t, x)
        f2_bar = gyroscopic(x[3:], inertia_model, g2_bar) if know_f2 else None  # None: f̄2 = 0
        return controller.compute(
            e, e_dot, y_r_ddot, g1=g1, g2_bar=g2_bar, f2_bar=f2_bar, drift=euler_drift(x[:3], x[3:])
        ).u

    return control


def rb_intsmc(inertia_model: np.ndarray, plant: Plant, synchronous: bool = False) -> Controller:
    """INTSMC with an ideal sensor. Paper timing (default): ÿ0 = ÿ(t_{k−1}⁺), the acceleration at
    the previous sample under u0 = u_{k−1}, with G1|0 = E(η_{k−1}). `synchronous`: ÿ0 = ÿ(t_k⁻),
    still produced by u_{k−1}, and G1|0 = E(η_k) (an IMU read just before the update).
    Before the first sample u0 = 0 and ÿ0 = ÿ(0) under u = 0."""
    controller = INTSMC(RB_GAINS)
    g2_bar = np.linalg.inv(inertia_model)
    memory: dict[str, np.ndarray] = {"u0": np.zeros(3)}

    def control(k: int, t: float, x: np.ndarray) -> np.ndarray:
        g1, e, e_dot, y_r_ddot = rb_errors(t, x)
        if synchronous or k == 0:
            y_ddot_0, g1_0 = plant.output_accel(t, x, memory["u0"]), g1
        else:
            y_ddot_0, g1_0 = memory["y_ddot_0"], memory["g1_0"]
        u = controller.compute(e, e_dot, y_r_ddot, y_ddot_0, memory["u0"], g1=g1_0, g2_bar=g2_bar).u
        memory.update(u0=u, y_ddot_0=plant.output_accel(t, x, u), g1_0=g1)
        return u

    return control


def test_euler_drift_is_the_derivative_of_g1_x2():
    """The test plant's h really is (∂(G1 x2)/∂x1) G1 x2 (central difference along η̇)."""
    eta, omega = np.array([0.3, -0.4, 1.0]), np.array([0.7, -0.2, 0.5])
    step = 1e-6
    eta_dot = euler_rate_matrix(eta) @ omega
    e_plus, e_minus = euler_rate_matrix(eta + step * eta_dot), euler_rate_matrix(eta - step * eta_dot)
    numeric = (e_plus - e_minus) @ omega / (2 * step)
    np.testing.assert_allclose(euler_drift(eta, omega), numeric, rtol=1e-7, atol=1e-9)


def rb_run(
    controller: Controller, plant: Plant, t_end: float = 3.0, period: float = 2e-3
) -> tuple[Trajectory, Analysis]:
    traj = simulate(plant, controller, RB_X0, t_end, period, substeps=2)
    return traj, analyse(traj, rb_reference, RB_GAINS)


def check_theorem1(traj: Trajectory, a: Analysis) -> np.ndarray:
    """Theorem 1 / Corollary 1 over the second half (after the transient); returns max |e|."""
    late = traj.t >= traj.t[-1] / 2
    bounds = ultimate_bounds(np.abs(a.epsilon[late]).max(axis=0), RB_GAINS, ETA)
    assert np.all(np.abs(a.s[late]).max(axis=0) <= bounds.s)
    e_max = np.abs(a.e[late]).max(axis=0)
    assert np.all(e_max <= bounds.e)
    assert np.all(np.abs(a.e_dot[late]).max(axis=0) <= bounds.e_dot)
    return e_max


def test_rigid_body_perfect_model_both_laws_track_within_sampling_limited_bounds():
    """Perfect model, no disturbance, 500 Hz: ε is only sampling (ZOH, and for INTSMC the
    one-sample-old ÿ0). Both laws satisfy Theorem 1 / Corollary 1 for that ε, and the resulting
    band 2Δ is small (< 2e-3 rad); the actual error is far inside it (< 1e-4 rad)."""
    plant = rigid_body(no_torque)
    for controller in (rb_ntsmc(INERTIA, know_f2=True), rb_intsmc(INERTIA, plant)):
        traj, a = rb_run(controller, plant)
        e_max = check_theorem1(traj, a)
        late = traj.t >= traj.t[-1] / 2
        delta = sliding_bound(np.abs(a.epsilon[late]).max(axis=0), RB_GAINS.k2, RB_GAINS.rho, ETA)
        assert np.all(2.0 * delta < 2e-3)
        assert np.all(e_max < 1e-4)


def test_rigid_body_intsmc_is_robust_where_ntsmc_is_not():
    """The paper's central claim (§2.3). Controller model: inertia diagonal only and off by
    0.6 / 1.5 / 1.2 per axis, f̄2 = 0 (gyroscopic term unknown), plus an unknown bounded torque.
    Proposition 1's condition ‖I − (G1G2)(G1Ḡ2)⁻¹‖ < 1 holds along the run (checked). INTSMC
    stays inside Theorem 1's bound; NTSMC obeys Corollary 1 too (with its own, larger ε_nt), and
    its tracking error is at least 100× INTSMC's (observed: ~10⁴×)."""
    plant = rigid_body(gust_torque)
    traj_int, a_int = rb_run(rb_intsmc(INERTIA_WRONG, plant), plant)
    traj_nt, a_nt = rb_run(rb_ntsmc(INERTIA_WRONG, know_f2=False), plant)
    g2_bar = np.linalg.inv(INERTIA_WRONG)
    for eta in traj_int.y[::50]:
        g1 = euler_rate_matrix(eta)
        mismatch = np.eye(3) - (g1 @ INERTIA_INV) @ np.linalg.inv(g1 @ g2_bar)
        assert np.linalg.norm(mismatch, 2) < 1.0
    e_int = check_theorem1(traj_int, a_int)
    e_nt = check_theorem1(traj_nt, a_nt)
    assert np.max(e_nt) >= 100.0 * np.max(e_int), (e_nt, e_int)
    assert np.max(e_nt) > 1e-3  # NTSMC's error is real, not a numerical artefact
    # sup |ε| itself is not compared: at 500 Hz both laws' sup |ε| is dominated by the hold of
    # sig(ė)^(2−γ), which is only Hölder-1/3 at ė = 0 (γ = 5/3), not by the model error.


def test_intsmc_equals_ntsmc_on_a_perfect_model_to_first_order_in_the_sampling_period():
    """Perfect model, no disturbance. With the paper's timing (ÿ0 one sample old) the INTSMC
    residual is δ_b of Eq. (19), O(Δx) = O(Δt), so the two closed-loop trajectories differ by
    O(Δt): halving Δt must roughly halve the gap. With ÿ0 read at t_k⁻ (same u0) Eq. (14) is
    algebraically Eq. (7) for a perfect model, and the runs agree to round-off."""
    plant = rigid_body(no_torque)
    gaps = []
    for period in (2e-3, 1e-3):
        nt = simulate(plant, rb_ntsmc(INERTIA, know_f2=True), RB_X0, 1.0, period, substeps=1)
        it = simulate(plant, rb_intsmc(INERTIA, plant), RB_X0, 1.0, period, substeps=1)
        gaps.append(np.abs(nt.sample_y - it.sample_y).max())
    assert 1.6 <= gaps[0] / gaps[1] <= 2.5, gaps
    assert gaps[1] < 1e-4
    nt = simulate(plant, rb_ntsmc(INERTIA, know_f2=True), RB_X0, 1.0, 2e-3, substeps=1)
    it = simulate(plant, rb_intsmc(INERTIA, plant, synchronous=True), RB_X0, 1.0, 2e-3, substeps=1)
    assert np.abs(nt.sample_y - it.sample_y).max() < 1e-10


# ----------------------------------------------------------------------------------------------
# Numerics at the singular-looking points, NaN, and the algebra of Eq. (7) / (14)
# ----------------------------------------------------------------------------------------------


def random_case(n: int, seed: int):
    rng = np.random.default_rng(seed)
    gains = SlidingModeGains(
        lambda_=rng.uniform(0.5, 2.0, n), gamma=rng.uniform(1.1, 1.9, n), k1=rng.uniform(1, 10, n),
        k2=rng.uniform(1, 5, n), rho=rng.uniform(0.2, 0.8, n),
    )
    g1 = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    g2_bar = np.diag(rng.uniform(0.5, 2.0, n)) + 0.2 * rng.standard_normal((n, n))
    return gains, g1, g2_bar, rng


@pytest.mark.parametrize("n", [3, 4])
def test_no_warning_and_finite_at_zero_rate_and_on_the_surface(n):
    gains, g1, g2_bar, rng = random_case(n, seed=n)
    f2_bar, drift, y_r_ddot, y_ddot_0, u_0 = (rng.standard_normal(n) for _ in range(5))
    e_dot_on = rng.standard_normal(n)
    cases = {
        "e_dot = 0": (rng.standard_normal(n), np.zeros(n)),
        "e_dot = -0": (rng.standard_normal(n), -np.zeros(n)),
        "s = 0, e_dot != 0": (-gains.lambda_ * sig(e_dot_on, gains.gamma), e_dot_on),
        "e = e_dot = 0": (np.zeros(n), np.zeros(n)),
    }
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        for label, (e, e_dot) in cases.items():
            nt = NTSMC(gains).compute(e, e_dot, y_r_ddot, g1=g1, g2_bar=g2_bar, f2_bar=f2_bar, drift=drift)
            it = INTSMC(gains).compute(e, e_dot, y_r_ddot, y_ddot_0, u_0, g1=g1, g2_bar=g2_bar)
            for name, value in (*nt._asdict().items(), *it._asdict().items()):
                assert np.all(np.isfinite(value)), (label, name)
            if not np.any(e_dot):
                np.testing.assert_array_equal(nt.v_eq, y_r_ddot)  # sig(0)^(2−γ) = 0 exactly
            if not np.any(nt.s):
                np.testing.assert_array_equal(nt.v_s, np.zeros(n))
        assert np.all(np.abs(sliding_variable(*cases["s = 0, e_dot != 0"], gains)) < 1e-12)
        np.testing.assert_array_equal(sig(np.array([0.0, -0.0, 4.0, -4.0]), 0.5), [0.0, 0.0, 2.0, -2.0])
        assert np.all(surface_gain(np.zeros(n), gains.lambda_, gains.gamma) == 0.0)


@pytest.mark.parametrize("n", [3, 4])
def test_control_laws_match_eq7_and_eq14_written_out(n):
    """Independent evaluation of Eq. (3), (6), (7), (14) with matrix inverses, non-commuting G1, Ḡ2."""
    gains, g1, g2_bar, rng = random_case(n, seed=10 + n)
    e, e_dot, y_r_ddot, f2_bar, drift, y_ddot_0, u_0 = (rng.standard_normal(n) for _ in range(7))
    lam, gam = np.diag(gains.lambda_), np.diag(gains.gamma)
    s = e + lam @ (np.abs(e_dot) ** gains.gamma * np.sign(e_dot))
    sig_2_minus_gamma = np.abs(e_dot) ** (2 - gains.gamma) * np.sign(e_dot)
    v_eq = y_r_ddot - np.linalg.inv(gam) @ np.linalg.inv(lam) @ sig_2_minus_gamma
    v_s = -np.diag(gains.k1) @ s - np.diag(gains.k2) @ (np.abs(s) ** gains.rho * np.sign(s))
    b_inv = np.linalg.inv(g1 @ g2_bar)
    nt = NTSMC(gains).compute(e, e_dot, y_r_ddot, g1=g1, g2_bar=g2_bar, f2_bar=f2_bar, drift=drift)
    np.testing.assert_allclose(nt.s, s, rtol=1e-12)
    np.testing.assert_allclose(nt.v_eq, v_eq, rtol=1e-12)
    np.testing.assert_allclose(nt.v_s, v_s, rtol=1e-12)
    np.testing.assert_allclose(nt.u, b_inv @ (v_eq + v_s - drift - g1 @ f2_bar), rtol=1e-10)
    out = INTSMCOutput.allocate(n)
    it = INTSMC(gains).compute(e, e_dot, y_r_ddot, y_ddot_0, u_0, g1=g1, g2_bar=g2_bar, out=out)
    assert it is out
    np.testing.assert_allclose(it.delta_u, b_inv @ (v_eq + v_s - y_ddot_0), rtol=1e-10)
    np.testing.assert_allclose(it.u, u_0 + it.delta_u, rtol=1e-12)
    # None means identity for G1, Ḡ2 and zero for f̄2, drift.
    plain = NTSMC(gains).compute(e, e_dot, y_r_ddot)
    np.testing.assert_allclose(plain.u, v_eq + v_s, rtol=1e-12)
    # Eq. (4) is the time derivative of Eq. (3).
    e_ddot, dt = rng.standard_normal(n), 1e-7
    s_later = sliding_variable(e + dt * e_dot, e_dot + dt * e_ddot, gains)
    numeric = (s_later - sliding_variable(e, e_dot, gains)) / dt
    analytic = sliding_variable_rate(e_dot, e_ddot, gains.lambda_, gains.gamma)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5)


VECTOR_INPUTS = ("e", "e_dot", "y_r_ddot", "f2_bar", "drift", "y_ddot_0", "u_0")


@pytest.mark.parametrize("field", [*VECTOR_INPUTS, "g1", "g2_bar"])
def test_nan_input_never_gives_a_finite_command(field):
    """NaN policy: propagate (no raise, no silent finite u)."""
    n = 4
    gains, g1, g2_bar, rng = random_case(n, seed=3)
    inputs = dict(zip(VECTOR_INPUTS, rng.standard_normal((len(VECTOR_INPUTS), n))))
    inputs.update(g1=g1, g2_bar=g2_bar)
    inputs[field] = inputs[field].copy()
    inputs[field].flat[1] = np.nan
    common = {k: inputs[k] for k in ("e", "e_dot", "y_r_ddot")}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if field not in ("y_ddot_0", "u_0"):
            nt = NTSMC(gains).compute(**common, g1=inputs["g1"], g2_bar=inputs["g2_bar"],
                                      f2_bar=inputs["f2_bar"], drift=inputs["drift"])
            assert not np.all(np.isfinite(nt.u))
        if field not in ("f2_bar", "drift"):
            it = INTSMC(gains).compute(**common, y_ddot_0=inputs["y_ddot_0"], u_0=inputs["u_0"],
                                       g1=inputs["g1"], g2_bar=inputs["g2_bar"])
            assert not np.all(np.isfinite(it.u))


# ----------------------------------------------------------------------------------------------
# Gains validation and the bound formulas
# ----------------------------------------------------------------------------------------------

GOOD = dict(lambda_=[1.0, 2.0], gamma=[1.4, 1.6], k1=[1.0, 2.0], k2=[0.5, 0.6], rho=[0.5, 0.6])


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("gamma", [2.0, 1.6]), ("gamma", [1.4, 1.0]), ("rho", [1.0, 0.6]), ("rho", [0.5, 0.0]),
        ("lambda_", [0.0, 2.0]), ("lambda_", [-1.0, 2.0]), ("k1", [0.0, 2.0]), ("k1", [-1.0, 2.0]),
        ("k2", [0.5, 0.0]), ("k2", [0.5, -0.6]), ("k2", [np.nan, 0.6]), ("lambda_", [1.0, np.inf]),
        ("rho", [0.5, 0.6, 0.7]), ("k1", [1.0]), ("gamma", [[1.4, 1.6]]), ("k2", []), ("k1", ["a", 1.0]),
    ],
)
def test_invalid_gains_are_rejected_naming_the_parameter(name, value):
    with pytest.raises(ValueError, match=name):
        SlidingModeGains(**{**GOOD, name: value})


def test_gains_are_frozen_copied_and_scalable():
    source = np.array([1.0, 2.0])
    gains = SlidingModeGains(**{**GOOD, "lambda_": source})
    source[0] = 5.0
    assert gains.lambda_[0] == 1.0
    with pytest.raises(ValueError):
        gains.k1[0] = 3.0  # read-only arrays
    with pytest.raises(AttributeError):
        gains.k1 = np.ones(2)  # type: ignore[misc]
    high = gains.scaled(c1=12.0, c2=20.0)  # §4.4's very-high-gain NTSMC
    np.testing.assert_allclose(high.k1, 12.0 * gains.k1)
    np.testing.assert_allclose(high.k2, 20.0 * gains.k2)
    assert high.lambda_ is not None and np.array_equal(high.gamma, gains.gamma)
    assert gains.scaled() == gains and high != gains
    with pytest.raises(ValueError, match="c2"):
        gains.scaled(c2=0.0)
    uniform = SlidingModeGains.uniform(4, lambda_=1.0, gamma=5 / 3, k1=[15, 15, 7.5, 15], k2=5.0, rho=0.5)
    assert uniform.n_channels == 4 and uniform.k1[2] == 7.5
    with pytest.raises(ValueError, match="k1"):
        SlidingModeGains.uniform(3, lambda_=1.0, gamma=1.5, k1=[1.0, 2.0], k2=1.0, rho=0.5)


def test_bound_formulas():
    gains = SlidingModeGains(**GOOD)
    bounds = ultimate_bounds([0.2, 0.3], gains, eta=0.1)
    np.testing.assert_allclose(bounds.s, [(0.2 / 0.4) ** 2, (0.3 / 0.5) ** (1 / 0.6)])
    np.testing.assert_allclose(bounds.e, 2 * bounds.s)
    np.testing.assert_allclose(bounds.e_dot, (bounds.s / gains.lambda_) ** (1 / gains.gamma))
    with pytest.raises(ValueError, match="eta"):
        ultimate_bounds([0.2, 0.3], gains, eta=0.5)  # η must stay below every k2
    # Lemma 2 for V = s²/2 simplifies to ln(1 + k1|s0|^(1−ρ)/k2)/(k1(1−ρ)) ...
    s0, k1, k2, rho = 0.8, 2.0, 0.7, 0.4
    expected = math.log(1 + k1 * s0 ** (1 - rho) / k2) / (k1 * (1 - rho))
    assert reaching_time_bound([s0], k1, k2, rho) == pytest.approx(expected, rel=1e-12)
    lemma2 = lemma2_reaching_time(0.5 * s0**2, 2 * k1, 2 ** ((rho + 1) / 2) * k2, (rho + 1) / 2)
    assert lemma2 == pytest.approx(expected)
    # ... and a vector s0 with the minimum gains is slower than each channel alone.
    vector = reaching_time_bound([0.8, -0.5], 1.0, 0.5, 0.5)
    two = SlidingModeGains.uniform(2, lambda_=1, gamma=1.5, k1=1, k2=0.5, rho=0.5)
    per_channel = channel_reaching_time([0.8, -0.5], two)
    assert np.all(per_channel <= vector)
    # t_s of Eq. (3) for λ = 1, γ = 1.5: 1^(2/3) |e0|^(1/3) / (1/3).
    assert settling_time_on_surface(8.0, 1.0, 1.5) == pytest.approx(6.0)
