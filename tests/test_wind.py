"""Wind model: 1-cos gusts (paper §4.2, Fig. 7) and Dryden turbulence (MIL-F-8785C §3.7 /
MIL-HDBK-1797 low-altitude model).

Statistical tests use a fixed seed (so they are deterministic), but every bound is an honest
multiple (4.5) of the estimator's standard error computed from the *analytic* autocorrelation:
a correct implementation would exceed it with probability < 1e-5 for an arbitrary seed. The
turbulence discretisation is exact, so the statistics depend only on step·V/L; the long-run tests
use V = 50 m/s (L/V ≈ 1.3 s and 0.2 s) so that 200 000 samples span ~3000 correlation times.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from plant_sitl.physics.wind import (
    W20_LIGHT_M_S,
    W20_MODERATE_M_S,
    W20_SEVERE_M_S,
    DrydenConfig,
    DrydenTurbulence,
    GustConfig,
    WindConfig,
    WindModel,
    dryden_parameters,
    paper_gusts,
)

STEP_S = 0.002  # plant physics step
N_SAMPLES = 200_000
N_SIGMA = 4.5


def _rho_u(tau_s: np.ndarray, a_s: float) -> np.ndarray:
    """Normalised autocorrelation of the Dryden longitudinal component: exp(−V τ / L)."""
    return np.exp(-np.abs(tau_s) / a_s)


def _rho_vw(tau_s: np.ndarray, a_s: float) -> np.ndarray:
    """Lateral/vertical Dryden autocorrelation: (1 − V|τ|/(2L)) exp(−V|τ|/L)."""
    x = np.abs(tau_s) / a_s
    return (1.0 - 0.5 * x) * np.exp(-x)


def _lags(step_s: float, a_s: float) -> np.ndarray:
    """Symmetric lag grid long enough (40 L/V) for the correlation sums to converge."""
    k_max = int(40.0 * a_s / step_s)
    return np.arange(-k_max, k_max + 1) * step_s


def _se_std(rho: Callable[[np.ndarray, float], np.ndarray], a_s: float, step_s: float) -> float:
    """Relative standard error of the sample std of a Gaussian process: √(Σρ_k² / (2N))."""
    return math.sqrt(np.sum(rho(_lags(step_s, a_s), a_s) ** 2) / (2.0 * N_SAMPLES))


def _se_mean(rho: Callable[[np.ndarray, float], np.ndarray], a_s: float, step_s: float) -> float:
    """Standard error of the sample mean in units of σ: √(Σρ_k / N)."""
    return math.sqrt(np.sum(rho(_lags(step_s, a_s), a_s)) / N_SAMPLES)


def _se_acf(
    rho: Callable[[np.ndarray, float], np.ndarray], a_s: float, step_s: float, lag: int
) -> float:
    """Bartlett's formula for the standard error of the sample autocorrelation at `lag`."""
    tau = _lags(step_s, a_s)
    h = lag * step_s
    r_h = rho(np.array([h]), a_s)[0]
    r_k = rho(tau, a_s)
    terms = (
        rho(tau + h, a_s) ** 2
        + rho(tau - h, a_s) * rho(tau + h, a_s)
        - 4.0 * r_h * r_k * rho(tau + h, a_s)
        + 2.0 * r_h**2 * r_k**2
    )
    return math.sqrt(np.sum(terms) / N_SAMPLES)


def _acf(x: np.ndarray, lag: int) -> float:
    z = x - x.mean()
    return float(np.dot(z[:-lag], z[lag:]) / len(z) / z.var())


def _fast_dryden(seed: int = 7) -> DrydenConfig:
    return DrydenConfig(enabled=True, seed=seed, altitude_m=10.0, airspeed_m_s=50.0)


# ---------------------------------------------------------------- 1-cos gust (paper §4.2)


def _gust_series(gust: GustConfig, times_s: np.ndarray) -> np.ndarray:
    model = WindModel(WindConfig(gusts=(gust,)), step_s=STEP_S)
    return np.array([model.velocity_ned(float(t))[gust.axis_index] for t in times_s])


def test_gust_zero_outside_window_and_peak_exactly_at_mid() -> None:
    gust = GustConfig(axis="north", start_s=3.0, duration_s=4.0, peak_m_s=5.0)
    before = np.linspace(0.0, 3.0 - 1e-9, 200)
    after = np.linspace(7.0 + 1e-9, 20.0, 200)
    assert np.all(_gust_series(gust, before) == 0.0)
    assert np.all(_gust_series(gust, after) == 0.0)
    assert gust.speed_m_s(5.0) == pytest.approx(5.0, abs=1e-12)
    inside = np.linspace(3.0, 7.0, 4001)
    values = _gust_series(gust, inside)
    assert values.max() == pytest.approx(5.0, abs=1e-12)
    assert inside[np.argmax(values)] == pytest.approx(5.0, abs=1e-9)
    assert values.min() >= 0.0


@pytest.mark.parametrize("axis", ["north", "east", "down"])
def test_gust_continuous_with_zero_slope_at_both_ends(axis: str) -> None:
    peak, t0, tg = -6.0, 2.0, 12.0
    gust = GustConfig(axis=axis, start_s=t0, duration_s=tg, peak_m_s=peak)
    omega = 2.0 * math.pi / tg
    delta = 1e-4
    # 1 − cos x ≤ x²/2: within δ of either end the gust is O(δ²), so value → 0 (continuity) and
    # the one-sided slope ≤ |V_m| ω² δ / 4 → 0, against the interior maximum slope |V_m| ω / 2.
    slope_bound = abs(peak) * omega**2 * delta / 4.0 * (1.0 + 1e-6)
    for end in (t0, t0 + tg):
        values = _gust_series(gust, np.array([end - delta, end, end + delta]))
        assert abs(values[1]) <= 1e-12
        assert abs(values[0] - values[1]) / delta <= slope_bound
        assert abs(values[2] - values[1]) / delta <= slope_bound
    assert slope_bound < 1e-3 * abs(peak) * omega / 2.0


def test_paper_gusts_reach_6_m_s_on_x_and_y_separately() -> None:
    x_gust, y_gust = paper_gusts()
    assert (x_gust.axis, y_gust.axis) == ("north", "east")
    model = WindModel(WindConfig(gusts=paper_gusts()), step_s=STEP_S)
    times = np.arange(0, 20_001) * STEP_S  # 0 … 40 s
    wind = np.array([model.velocity_ned(float(t)).copy() for t in times])
    # Fig. 7: ‖V_w‖∞ = 6 m/s, reached by each horizontal component on its own.
    assert np.max(np.abs(wind)) == pytest.approx(6.0, abs=1e-12)
    assert wind[:, 0].max() == pytest.approx(6.0, abs=1e-12)
    assert wind[:, 1].max() == pytest.approx(6.0, abs=1e-12)
    assert np.all(wind[:, 2] == 0.0)
    # Peaks where the reconstruction puts them (docs/plant.md, "Gusts": 14.0 s and 21.5 s).
    assert times[np.argmax(wind[:, 0])] == pytest.approx(14.0, abs=1e-9)
    assert times[np.argmax(wind[:, 1])] == pytest.approx(21.5, abs=1e-9)


def test_constant_and_gusts_superpose() -> None:
    constant = (1.5, -2.0, 0.25)
    gusts = (
        GustConfig(axis="north", start_s=1.0, duration_s=2.0, peak_m_s=3.0),
        GustConfig(axis="north", start_s=1.5, duration_s=2.0, peak_m_s=-1.0),
        GustConfig(axis="down", start_s=0.5, duration_s=1.0, peak_m_s=0.5),
    )
    model = WindModel(WindConfig(constant_ned_m_s=constant, gusts=gusts), step_s=STEP_S)
    times = np.arange(0, 2500) * STEP_S
    actual = np.array([model.velocity_ned(float(t)).copy() for t in times])
    expected = np.tile(np.array(constant, dtype=float), (len(times), 1))
    for g in gusts:
        expected[:, g.axis_index] += [g.speed_m_s(float(t)) for t in times]
    assert np.abs(expected[:, 0] - constant[0]).max() > 2.0  # the gusts were really exercised
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- Dryden parameters


def test_dryden_parameters_follow_mil_f_8785c_low_altitude_formulas() -> None:
    # At the 1000 ft top of the low-altitude model the formulas give isotropic turbulence
    # (0.177 + 0.823 = 1): L_u = L_v = L_w = h and σ_u = σ_v = σ_w = 0.1 W20.
    top = dryden_parameters(DrydenConfig(altitude_m=304.8, wind_speed_at_6m_m_s=W20_MODERATE_M_S))
    assert top.length_u_m == pytest.approx(304.8, rel=1e-12)
    assert top.length_w_m == pytest.approx(304.8, rel=1e-12)
    assert top.sigma_u_m_s == pytest.approx(0.1 * 30 * 1852 / 3600, rel=1e-12)
    assert top.sigma_w_m_s == pytest.approx(top.sigma_u_m_s, rel=1e-12)
    # 10 ft clamp: anything lower uses h = 10 ft, where by hand L_u = 10/0.18523^1.2 = 75.64 ft,
    # σ_u/σ_w = 1/0.18523^0.4 = 1.963, L_w = 10 ft.
    for altitude_m in (0.0, 1.0, 3.048):
        low = dryden_parameters(DrydenConfig(altitude_m=altitude_m))
        assert low.length_w_m == pytest.approx(3.048, rel=1e-12)
        assert low.length_u_m == pytest.approx(75.64 * 0.3048, rel=1e-3)
        assert low.sigma_u_m_s / low.sigma_w_m_s == pytest.approx(1.963, rel=1e-3)
        assert low.sigma_w_m_s == pytest.approx(0.1 * W20_LIGHT_M_S, rel=1e-12)
    assert W20_SEVERE_M_S == pytest.approx(45 * 0.514444, rel=1e-5)
    explicit = dryden_parameters(DrydenConfig(sigma_m_s=(1.0, 2.0, 3.0)))
    assert (explicit.sigma_u_m_s, explicit.sigma_v_m_s, explicit.sigma_w_m_s) == (1.0, 2.0, 3.0)


# ---------------------------------------------------------------- Dryden statistics


def test_dryden_same_seed_identical_different_seed_different() -> None:
    def run(seed: int) -> np.ndarray:
        model = WindModel(WindConfig(dryden=DrydenConfig(enabled=True, seed=seed)), STEP_S)
        return np.array([model.velocity_ned(k * STEP_S).copy() for k in range(10_000)])

    first, again, other = run(11), run(11), run(12)
    assert np.array_equal(first, again)
    assert np.all(np.abs(first - other).max(axis=0) > 0.1)
    assert np.all(first.std(axis=0) > 0.0)


def test_wind_model_turbulence_is_the_dryden_stream() -> None:
    config = DrydenConfig(enabled=True, seed=5)
    model = WindModel(WindConfig(dryden=config), STEP_S)
    per_call = np.array([model.velocity_ned(k * STEP_S).copy() for k in range(9000)])
    assert np.array_equal(per_call, DrydenTurbulence(config, STEP_S).take(9000))


def test_dryden_std_mean_and_autocorrelation_match_the_spectra() -> None:
    step_s = 0.02
    turbulence = DrydenTurbulence(_fast_dryden(), step_s)
    p = turbulence.parameters
    samples = turbulence.take(N_SAMPLES)
    channels = (
        (samples[:, 0], p.sigma_u_m_s, p.length_u_m / p.airspeed_m_s, _rho_u),
        (samples[:, 1], p.sigma_v_m_s, p.length_v_m / p.airspeed_m_s, _rho_vw),
        (samples[:, 2], p.sigma_w_m_s, p.length_w_m / p.airspeed_m_s, _rho_vw),
    )
    for x, sigma, a_s, rho in channels:
        assert abs(x.std() / sigma - 1.0) <= N_SIGMA * _se_std(rho, a_s, step_s)
        assert abs(x.mean()) <= N_SIGMA * sigma * _se_mean(rho, a_s, step_s)
        # Lags L/V and 2L/V: the u correlation e^{-1}, e^{-2}; for v, w the Dryden form
        # (1 − τV/2L)e^{−τV/L} is 0.5e^{-1} and exactly 0 (its zero crossing).
        for lag_time_s in (a_s, 2.0 * a_s):
            lag = round(lag_time_s / step_s)
            expected = rho(np.array([lag * step_s]), a_s)[0]
            assert abs(_acf(x, lag) - expected) <= N_SIGMA * _se_acf(rho, a_s, step_s, lag)


def test_dryden_at_plant_step_has_the_right_variance_and_increments() -> None:
    # At 2 ms, step·V/L is ~1e-4 for the default 5 m/s: checks the discretisation where the
    # process-noise covariance is nearly singular. One-step increments of these processes are
    # almost independent (their lag-1 correlation is O(step·V/L)), so their sample variance has
    # relative standard error √(2/N); their expectation is 2(R(0) − R(step)).
    turbulence = DrydenTurbulence(DrydenConfig(enabled=True, seed=3), STEP_S)
    p = turbulence.parameters
    increments = np.diff(turbulence.take(N_SAMPLES), axis=0)
    se_rel = math.sqrt(2.0 / len(increments))
    for column, sigma, length_m, rho in (
        (0, p.sigma_u_m_s, p.length_u_m, _rho_u),
        (1, p.sigma_v_m_s, p.length_v_m, _rho_vw),
        (2, p.sigma_w_m_s, p.length_w_m, _rho_vw),
    ):
        a_s = length_m / p.airspeed_m_s
        expected = 2.0 * sigma**2 * (1.0 - rho(np.array([STEP_S]), a_s)[0])
        assert abs(increments[:, column].var() / expected - 1.0) <= N_SIGMA * se_rel
    # And the stationary σ at the plant step (fast time scales so the run spans many L/V).
    fast = DrydenTurbulence(_fast_dryden(seed=4), STEP_S)
    q = fast.parameters
    samples = fast.take(N_SAMPLES)
    for column, sigma, length_m, rho in (
        (0, q.sigma_u_m_s, q.length_u_m, _rho_u),
        (2, q.sigma_w_m_s, q.length_w_m, _rho_vw),
    ):
        a_s = length_m / q.airspeed_m_s
        assert abs(samples[:, column].std() / sigma - 1.0) <= N_SIGMA * _se_std(rho, a_s, STEP_S)


# ---------------------------------------------------------------- runtime behaviour


def test_reset_reproduces_the_sequence_across_block_boundaries() -> None:
    config = WindConfig(gusts=paper_gusts(), dryden=DrydenConfig(enabled=True, seed=9))
    model = WindModel(config, STEP_S)
    first = np.array([model.velocity_ned(k * STEP_S).copy() for k in range(10_000)])
    model.reset()
    again = np.array([model.velocity_ned(k * STEP_S).copy() for k in range(10_000)])
    assert np.array_equal(first, again)


def test_changing_constant_wind_and_gusts_mid_run_keeps_turbulence() -> None:
    dryden = DrydenConfig(enabled=True, seed=21)
    reference = WindModel(WindConfig(dryden=dryden), STEP_S)
    changed = WindModel(WindConfig(dryden=dryden), STEP_S)
    new_gust = GustConfig(axis="east", start_s=6.0, duration_s=2.0, peak_m_s=4.0)
    new_config = WindConfig(constant_ned_m_s=(3.0, -2.0, 1.0), gusts=(new_gust,), dryden=dryden)
    times = np.arange(10_000) * STEP_S
    expected = np.empty((len(times), 3))
    actual = np.empty((len(times), 3))
    for k, t in enumerate(times):
        if k == 2500:
            changed.set_config(new_config, now_s=float(t))
        expected[k] = reference.velocity_ned(float(t))
        actual[k] = changed.velocity_ned(float(t))
        if k >= 2500:
            expected[k] += new_config.constant_ned_m_s
            expected[k, 1] += new_gust.speed_m_s(float(t))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-12)


def test_disabling_turbulence_at_runtime_leaves_only_the_deterministic_wind() -> None:
    model = WindModel(WindConfig(dryden=DrydenConfig(enabled=True)), STEP_S)
    assert np.abs(model.velocity_ned(1.0)).max() > 0.0
    model.set_config(WindConfig(constant_ned_m_s=(1.0, 0.0, 0.0)), now_s=1.0)
    np.testing.assert_array_equal(model.velocity_ned(1.5), [1.0, 0.0, 0.0])


def test_value_depends_on_t_only_substeps_and_skips_do_not_shift_the_sequence() -> None:
    config = WindConfig(gusts=paper_gusts(), dryden=DrydenConfig(enabled=True, seed=2))
    stepped = WindModel(config, STEP_S)
    reference = {k: stepped.velocity_ned(k * STEP_S).copy() for k in range(0, 8000)}
    probing = WindModel(config, STEP_S)
    for k in range(0, 8000, 7):  # skip ahead, and query Runge-Kutta-like stage times
        np.testing.assert_array_equal(probing.velocity_ned(k * STEP_S), reference[k])
        probing.velocity_ned((k + 0.5) * STEP_S)
        probing.velocity_ned((k + 0.5) * STEP_S)


def test_time_going_backwards_raises() -> None:
    model = WindModel(WindConfig(dryden=DrydenConfig(enabled=True)), STEP_S)
    model.velocity_ned(1.0)
    with pytest.raises(ValueError, match="backwards"):
        model.velocity_ned(0.5)
    with pytest.raises(ValueError, match="before the current time"):
        model.set_config(WindConfig(), now_s=0.5)
    with pytest.raises(ValueError, match=">= 0"):
        WindModel(WindConfig(), STEP_S).velocity_ned(-0.1)
    with pytest.raises(ValueError, match="finite"):
        model.velocity_ned(math.nan)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: GustConfig(axis="up", start_s=0.0, duration_s=1.0, peak_m_s=1.0), "axis"),
        (lambda: GustConfig(axis="north", start_s=0.0, duration_s=0.0, peak_m_s=1.0), "> 0"),
        (lambda: GustConfig(axis="north", start_s=0.0, duration_s=-2.0, peak_m_s=1.0), "> 0"),
        (lambda: GustConfig(axis="east", start_s=math.nan, duration_s=1.0, peak_m_s=1.0), "finite"),
        (lambda: GustConfig(axis="east", start_s=0.0, duration_s=1.0, peak_m_s=math.inf), "finite"),
        (lambda: DrydenConfig(seed=-1), "seed"),
        (lambda: DrydenConfig(altitude_m=400.0), "1000 ft"),
        (lambda: DrydenConfig(altitude_m=-1.0), "altitude_m"),
        (lambda: DrydenConfig(airspeed_m_s=0.0), "airspeed_m_s"),
        (lambda: DrydenConfig(wind_speed_at_6m_m_s=-1.0), "wind_speed_at_6m_m_s"),
        (lambda: DrydenConfig(sigma_m_s=(1.0, 2.0)), "sigma_m_s"),  # type: ignore[arg-type]
        (lambda: DrydenConfig(sigma_m_s=(1.0, -2.0, 1.0)), "sigma_m_s"),
        (lambda: WindConfig(constant_ned_m_s=(0.0, math.nan, 0.0)), "constant_ned_m_s"),
        (
            lambda: WindConfig(gusts=[paper_gusts()[0]]),  # type: ignore[arg-type]
            "tuple of GustConfig",
        ),
        (lambda: WindModel(WindConfig(), step_s=0.0), "step_s"),
    ],
)
def test_invalid_configuration_raises_value_error(
    build: Callable[[], object], message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        build()
