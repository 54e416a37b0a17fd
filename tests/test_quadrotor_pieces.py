"""Controller model (§4.1, Eq. (33), (35)), command conversion (Eq. (34)) and rotor-limit
allocation of the quadrotor flight controller."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import linprog

from fc.quadrotor.allocation import (
    AllocationConfig,
    AllocationStage,
    ControlAllocator,
    rotor_speeds_from_squares,
)
from fc.quadrotor.command_conversion import (
    CommandConversionConfig,
    CommandConverter,
    convert_acceleration_command,
    print_eq34,
)
from fc.quadrotor.controller_model import ControllerModel
from sitl_common.uncertainty import UncertaintyFactors
from sitl_common.airframe import BEBOP2
from sitl_common.rotations import euler_to_dcm

PAPER = ControllerModel.from_airframe(BEBOP2)
NOMINAL = ControllerModel.from_airframe(BEBOP2, UncertaintyFactors.nominal(), keep_product_of_inertia=True)
W2_MIN, W2_MAX = 300.0**2, 1200.0**2
RANGE = W2_MAX - W2_MIN


# ---------------------------------------------------------------- controller model


def test_nominal_model_is_the_airframe():
    assert NOMINAL.mass_kg == BEBOP2.mass_kg
    np.testing.assert_array_equal(NOMINAL.inertia_kg_m2, BEBOP2.inertia_matrix)
    np.testing.assert_array_equal(NOMINAL.g_m, BEBOP2.control_effectiveness())
    dropped = ControllerModel.from_airframe(BEBOP2, UncertaintyFactors.nominal())
    np.testing.assert_array_equal(
        dropped.inertia_kg_m2, np.diag([BEBOP2.ixx_kg_m2, BEBOP2.iyy_kg_m2, BEBOP2.izz_kg_m2])
    )
    # Equal nominal rotor speeds hold the nominal weight: ≈ 708 rad/s (docs/plant.md, "Rigid body
    # and rotors").
    assert math.sqrt(NOMINAL.hover_rotor_speed_sq_rad2_s2) == pytest.approx(BEBOP2.hover_rotor_speed_rad_s, rel=1e-12)
    assert math.sqrt(NOMINAL.hover_rotor_speed_sq_rad2_s2) == pytest.approx(708.0, abs=1.0)


def test_paper_factors_are_applied_as_listed():
    af = BEBOP2
    assert PAPER.mass_kg == pytest.approx(1.5 * af.mass_kg, rel=1e-15)
    np.testing.assert_allclose(
        PAPER.inertia_kg_m2, np.diag([1.5 * af.ixx_kg_m2, 1.3 * af.iyy_kg_m2, 0.7 * af.izz_kg_m2]), rtol=1e-15
    )
    k, lam, b, l = 1.5 * af.thrust_coeff_n_per_rad2_s2, 0.6 * af.torque_coeff_nm_per_rad2_s2, 0.8 * af.arm_lateral_m, 0.6 * af.arm_longitudinal_m
    expected = np.array(  # Eq. (33) typed out with k̄, λ̄, b̄, l̄
        [[-b * k, b * k, b * k, -b * k], [l * k, l * k, -l * k, -l * k], [lam, -lam, lam, -lam], [k, k, k, k]]
    )
    np.testing.assert_allclose(PAPER.g_m, expected, rtol=1e-14)
    scale = np.diag([1 / (1.5 * af.ixx_kg_m2), 1 / (1.3 * af.iyy_kg_m2), 1 / (0.7 * af.izz_kg_m2), 1 / (1.5 * af.mass_kg)])
    np.testing.assert_allclose(PAPER.g2, scale @ expected, rtol=1e-14)
    # m̄/k̄ = 1.5/1.5: the paper's model hovers at the true hover speed.
    assert PAPER.hover_rotor_speed_sq_rad2_s2 == pytest.approx(af.hover_rotor_speed_rad_s**2, rel=1e-12)


@pytest.mark.parametrize("keep_ixz", [False, True])
def test_inverses_are_inverses(keep_ixz):
    model = ControllerModel.from_airframe(BEBOP2, keep_product_of_inertia=keep_ixz)
    np.testing.assert_allclose(model.g2_inv @ model.g2, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(model.g2 @ model.g2_inv, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(model.g_m_inv @ model.g_m, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(model.inertia_inv_kg_m2 @ model.inertia_kg_m2, np.eye(3), atol=1e-12)
    # Kept Ixz is scaled by √(1.5·0.7), so the matrix stays symmetric.
    np.testing.assert_array_equal(model.inertia_kg_m2, model.inertia_kg_m2.T)
    if keep_ixz:
        assert model.inertia_kg_m2[0, 2] == pytest.approx(-BEBOP2.ixz_kg_m2 * math.sqrt(1.5 * 0.7), rel=1e-14)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass": 0.0},
        {"mass": -1.5},
        {"thrust_coeff": math.nan},
        {"torque_coeff": math.inf},
        {"arm_lateral": True},
        {"arm_longitudinal": "0.6"},
        {"inertia_xyz": (1.5, 1.3)},
        {"inertia_xyz": (1.5, 0.0, 0.7)},
        {"inertia_xyz": (1.5, 1.3, math.nan)},
        {"inertia_xyz": (True, 1.3, 0.7)},
    ],
)
def test_invalid_factors_are_rejected(kwargs):
    with pytest.raises(ValueError):
        UncertaintyFactors(**kwargs)


def test_model_is_invariant():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        PAPER.g2[0, 0] = 1.0  # read-only: a fault must never leak into the controller's model
    with pytest.raises(ValueError):
        PAPER.g_m_inv[3, 3] = 1.0


@pytest.mark.parametrize("keep_ixz", [False, True])
def test_f2_bar_is_euler_gyroscopic_term(keep_ixz):
    model = ControllerModel.from_airframe(BEBOP2, keep_product_of_inertia=keep_ixz)
    inertia = model.inertia_kg_m2
    rng = np.random.default_rng(3)
    out = np.full(4, np.nan)
    for rate in rng.normal(scale=3.0, size=(20, 3)):
        expected = -np.linalg.solve(inertia, np.cross(rate, inertia @ rate))  # Eq. (32b)
        got = model.f2_bar(rate, out=out)
        assert got is out
        np.testing.assert_allclose(got[:3], expected, rtol=1e-12, atol=1e-15)
        assert got[3] == 0.0
    # Spinning about a principal axis produces no gyroscopic acceleration.
    diagonal = ControllerModel.from_airframe(BEBOP2)
    for axis in range(3):
        rate = np.zeros(3)
        rate[axis] = 7.0
        np.testing.assert_array_equal(diagonal.f2_bar(rate), np.zeros(4))


# ---------------------------------------------------------------- command conversion


def reconstruct(cmd) -> np.ndarray:
    """u_tr = L_IB(φ, θ, ψ) [0, 0, −T/m]ᵀ (§3.2)."""
    return euler_to_dcm(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad) @ np.array([0.0, 0.0, -cmd.thrust_per_mass_m_s2])


SPECIAL_HEADINGS = [0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, 0.25 * math.pi, -0.75 * math.pi]


def random_upward_u(rng, n, max_tilt_rad):
    """u_tr with magnitude 0.5–30 m/s², tilted from 'up' by less than max_tilt, any azimuth."""
    tilt = rng.uniform(0.0, max_tilt_rad, n)
    azimuth = rng.uniform(-math.pi, math.pi, n)
    mag = rng.uniform(0.5, 30.0, n)
    return np.stack([mag * np.sin(tilt) * np.cos(azimuth), mag * np.sin(tilt) * np.sin(azimuth), -mag * np.cos(tilt)], 1)


def test_heading_frame_inverse_is_exact_for_every_heading():
    converter = CommandConverter(CommandConversionConfig(max_tilt_rad=math.radians(89.5), min_thrust_per_mass_m_s2=0.01))
    rng = np.random.default_rng(7)
    headings = SPECIAL_HEADINGS + list(np.linspace(-math.pi, math.pi, 25)) + list(rng.uniform(-4.0, 4.0, 10))
    u_all = random_upward_u(rng, 40, math.radians(89.0))
    for psi in headings:
        for u in u_all:
            cmd = converter.convert(u, psi, 0.5835)
            assert np.linalg.norm(reconstruct(cmd) - u) <= 1e-12 * np.linalg.norm(u)
            assert not (cmd.tilt_limited or cmd.thrust_floored) and cmd.acceleration_error_m_s2 == 0.0
            assert abs(cmd.pitch_rad) < math.pi / 2 and abs(cmd.roll_rad) < math.pi / 2
            assert cmd.thrust_n == pytest.approx(0.5835 * np.linalg.norm(u), rel=1e-14)
            assert cmd.yaw_rad == psi


def test_agrees_with_printed_eq34_where_that_is_defined():
    # Low thrust floor so that no sample is limited (tilt ≤ 55° < 60°, upward part ≥ 0.28 m/s²).
    converter = CommandConverter(CommandConversionConfig(min_thrust_per_mass_m_s2=0.01))
    rng = np.random.default_rng(11)
    mass = PAPER.mass_kg
    u_all = random_upward_u(rng, 30, math.radians(55.0))
    checked = 0
    for psi in np.linspace(-math.pi, math.pi, 37):
        if abs(math.cos(psi)) < 0.2:  # the print divides by cos ψ
            continue
        for u in u_all:
            cmd = converter.convert(u, psi, mass)
            assert not (cmd.tilt_limited or cmd.thrust_floored)
            roll, pitch, thrust_n = print_eq34(u, psi, mass)
            assert roll == pytest.approx(cmd.roll_rad, abs=1e-10)
            assert pitch == pytest.approx(cmd.pitch_rad, abs=1e-10)
            assert thrust_n == pytest.approx(cmd.thrust_n, rel=1e-14)
            checked += 1
    assert checked > 500


def test_printed_eq34_fails_at_90_degrees_and_with_thrust_as_acceleration():
    rng = np.random.default_rng(5)
    u_all = random_upward_u(rng, 20, math.radians(55.0))
    for psi in (math.pi / 2, -math.pi / 2):
        errors = []
        for u in u_all:
            roll, pitch, thrust_n = print_eq34(u, psi, 0.389)
            rebuilt = euler_to_dcm(roll, pitch, psi) @ np.array([0.0, 0.0, -thrust_n / 0.389])
            errors.append(np.linalg.norm(rebuilt - u) / np.linalg.norm(u))  # NaN counts as failure
        assert np.isnan(errors).any() or np.nanmax(errors) > 1e-2
    # Typeset reading T_r = ‖u_tr‖ (m/s²) with m/T_r: right only when m = 1 kg.
    u = np.array([1.0, -2.0, -9.0])
    exact = convert_acceleration_command(u, 0.3, 1.0)
    assert print_eq34(u, 0.3, 1.0, thrust_as_printed=True)[0] == pytest.approx(exact.roll_rad, abs=1e-12)
    assert print_eq34(u, 0.3, 0.389, thrust_as_printed=True)[0] == pytest.approx(
        math.asin(0.389 * math.sin(exact.roll_rad)), abs=1e-12
    )
    assert abs(print_eq34(u, 0.3, 0.389, thrust_as_printed=True)[0] - exact.roll_rad) > 0.05


def tilt_of(cmd) -> float:
    return math.acos(min(1.0, math.cos(cmd.roll_rad) * math.cos(cmd.pitch_rad)))


def test_tilt_limit_keeps_vertical_part_and_horizontal_direction():
    converter = CommandConverter()  # 60°
    psi = 0.4
    u = np.array([-20.0, 12.0, -6.0])  # tilt ≈ 76° from up
    cmd = converter.convert(u, psi, 0.5)
    assert cmd.tilt_limited and not cmd.thrust_floored
    assert tilt_of(cmd) == pytest.approx(math.radians(60.0), abs=1e-12)
    achieved = reconstruct(cmd)
    assert achieved[2] == pytest.approx(u[2], rel=1e-12)  # altitude first
    horizontal, wanted = achieved[:2], u[:2]
    assert horizontal @ wanted / (np.linalg.norm(horizontal) * np.linalg.norm(wanted)) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(horizontal) == pytest.approx(6.0 * math.tan(math.radians(60.0)), rel=1e-12)
    assert cmd.acceleration_error_m_s2 == pytest.approx(np.linalg.norm(achieved - u), rel=1e-9)
    assert cmd.acceleration_error_m_s2 > 1.0  # not exact, and it says so


def test_unreachable_directions_stay_bounded_and_continuous():
    converter = CommandConverter()
    rng = np.random.default_rng(2)
    for u in rng.normal(scale=15.0, size=(300, 3)):
        cmd = converter.convert(u, rng.uniform(-math.pi, math.pi), 0.5)
        values = np.array(cmd[:6], dtype=float)
        assert np.isfinite(values).all()
        assert tilt_of(cmd) <= math.radians(60.0) + 1e-12
        assert cmd.thrust_per_mass_m_s2 >= 1.0 - 1e-12
        assert abs(cmd.roll_rad) <= math.radians(60.0) + 1e-12 and abs(cmd.pitch_rad) <= math.radians(60.0) + 1e-12
    # Straight down: level, minimum thrust, flagged.
    down = converter.convert(np.array([0.0, 0.0, 5.0]), 1.0, 0.5)
    assert (down.roll_rad, down.pitch_rad, down.thrust_per_mass_m_s2) == (0.0, 0.0, 1.0) and down.thrust_floored
    # Horizontal request forward (heading 0): nose down (θ < 0) at the tilt limit, thrust floored.
    forward = converter.convert(np.array([3.0, 0.0, 0.0]), 0.0, 0.5)
    assert forward.thrust_floored and forward.tilt_limited
    assert forward.pitch_rad == pytest.approx(-math.radians(60.0), abs=1e-12) and forward.roll_rad == 0.0
    # No jump when u_tr crosses from slightly up to slightly down.
    above = converter.convert(np.array([3.0, 1.0, -1e-9]), 0.2, 0.5)
    below = converter.convert(np.array([3.0, 1.0, 1e-9]), 0.2, 0.5)
    assert np.allclose(np.array(above[:5], float), np.array(below[:5], float), atol=1e-8)


def test_zero_command_is_level_and_zero_thrust():
    cmd = CommandConverter().convert(np.zeros(3), 0.7, 0.5)
    assert (cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_per_mass_m_s2, cmd.thrust_n) == (0.0, 0.0, 0.7, 0.0, 0.0)
    assert not (cmd.tilt_limited or cmd.thrust_floored)


@pytest.mark.parametrize(
    "kwargs",
    [{"max_tilt_rad": 0.0}, {"max_tilt_rad": math.pi / 2}, {"max_tilt_rad": math.nan}, {"min_thrust_per_mass_m_s2": 0.0}],
)
def test_invalid_conversion_config_is_rejected(kwargs):
    with pytest.raises(ValueError):
        CommandConversionConfig(**kwargs)


# ---------------------------------------------------------------- allocation

CLIP = ControlAllocator.from_model(PAPER, AllocationConfig.from_airframe(BEBOP2, "clip"))
PRIORITY = ControlAllocator.from_model(PAPER, AllocationConfig.from_airframe(BEBOP2, "axis_priority"))
G_M = PAPER.g_m
# Per-axis scale of Ḡ_m over the ω² range, for "exact up to rounding" comparisons.
AXIS_SCALE = np.abs(G_M).sum(axis=1) * W2_MAX


def virtual(w2: np.ndarray) -> np.ndarray:
    return G_M @ w2


def test_feasible_commands_pass_unchanged():
    rng = np.random.default_rng(0)
    for w2 in rng.uniform(W2_MIN, W2_MAX, size=(200, 4)):
        for allocator in (CLIP, PRIORITY):
            out, report = allocator.allocate(w2)
            np.testing.assert_array_equal(out, w2)
            # = Ḡ_m⁻¹ of the virtual command (Eq. (33) inverted).
            np.testing.assert_allclose(out, PAPER.g_m_inv @ virtual(w2), rtol=1e-9)
            assert not report.saturated and report.stage is AllocationStage.UNSATURATED
            assert (report.lost_roll_nm, report.lost_pitch_nm, report.lost_yaw_nm, report.lost_thrust_n) == (0, 0, 0, 0)
    # Exactly at a limit: still unchanged, and the report says which rotor sits there.
    w2 = np.array([W2_MIN, 5e5, W2_MAX, 6e5])
    out, report = PRIORITY.allocate(w2)
    np.testing.assert_array_equal(out, w2)
    assert not report.saturated and report.rotors_at_min() == (True, False, False, False)
    assert report.rotors_at_max() == (False, False, True, False)


def lost(report) -> np.ndarray:
    return np.array([report.lost_roll_nm, report.lost_pitch_nm, report.lost_yaw_nm, report.lost_thrust_n])


def test_infeasible_commands_within_limits_and_priorities_hold():
    rng = np.random.default_rng(1)
    stages = set()
    for w2 in rng.uniform(-1.5e6, 3.0e6, size=(400, 4)):
        wanted = virtual(w2)
        for allocator in (CLIP, PRIORITY):
            out, report = allocator.allocate(w2)
            assert np.all(out >= W2_MIN) and np.all(out <= W2_MAX)
            np.testing.assert_allclose(lost(report), wanted - virtual(out), atol=1e-12 * AXIS_SCALE.max())
            at_min = out == W2_MIN
            at_max = out == W2_MAX
            assert report.rotors_at_min() == tuple(at_min) and report.rotors_at_max() == tuple(at_max)
        stage = report.stage
        stages.add(stage)
        got = virtual(out)
        exact = np.abs(got - wanted) <= 1e-9 * AXIS_SCALE
        if stage in (AllocationStage.YAW_REDUCED, AllocationStage.THRUST_CHANGED):
            assert exact[0] and exact[1]  # roll and pitch moments kept
        if stage is AllocationStage.YAW_REDUCED:
            assert exact[3]  # thrust kept too
            # The yaw kept is a fraction α of the demand, never reversed.
            assert got[2] == pytest.approx(report.yaw_scale * wanted[2], abs=1e-9 * AXIS_SCALE[2])
        if stage is AllocationStage.ROLL_PITCH_SCALED:
            assert 0.0 <= report.roll_pitch_scale < 1.0
            np.testing.assert_allclose(got[:2], report.roll_pitch_scale * wanted[:2], atol=1e-9 * AXIS_SCALE[:2].max())
        if report.yaw_scale < 1.0 and stage != AllocationStage.UNSATURATED:
            # Yaw given up only as far as needed: a rotor sits at a limit.
            assert report.rotors_at_min_mask | report.rotors_at_max_mask
    assert {AllocationStage.YAW_REDUCED, AllocationStage.THRUST_CHANGED, AllocationStage.ROLL_PITCH_SCALED} <= stages


def closest_thrust_reference(moments: np.ndarray) -> tuple[float, float] | None:
    """Independent check with linprog: the range of T reachable with [Mx, My] = moments, Mz = 0.

    Scaled (x = ω²/ω²_max, rows by their magnitude) so HiGHS's absolute tolerances are relative.
    """
    row_scale = AXIS_SCALE[:3, None]
    a_eq = G_M[:3] * W2_MAX / row_scale
    b_eq = np.array([moments[0], moments[1], 0.0]) / AXIS_SCALE[:3]
    bounds = [(W2_MIN / W2_MAX, 1.0)] * 4
    thrust_row = G_M[3] * W2_MAX
    lo = linprog(thrust_row, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    hi = linprog(-thrust_row, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if not (lo.success and hi.success):
        return None
    return thrust_row @ lo.x, thrust_row @ hi.x


def test_thrust_and_roll_pitch_scale_match_an_lp_reference():
    rng = np.random.default_rng(4)
    checked_thrust = checked_scale = 0
    for w2 in rng.uniform(-1.0e6, 2.6e6, size=(150, 4)):
        out, report = PRIORITY.allocate(w2)
        wanted = virtual(w2)
        if report.stage is AllocationStage.THRUST_CHANGED:
            t_range = closest_thrust_reference(wanted[:2])
            assert t_range is not None
            nearest = min(max(wanted[3], t_range[0]), t_range[1])
            assert virtual(out)[3] == pytest.approx(nearest, abs=1e-9 * AXIS_SCALE[3])
            checked_thrust += 1
        elif report.stage is AllocationStage.ROLL_PITCH_SCALED:
            beta = report.roll_pitch_scale
            # β is the largest roll/pitch fraction any thrust can carry (0.01 % margin for the LP).
            assert closest_thrust_reference(wanted[:2] * beta * (1 - 1e-9)) is not None
            assert closest_thrust_reference(wanted[:2] * beta * (1 + 1e-4)) is None
            checked_scale += 1
    assert checked_thrust > 10 and checked_scale > 10


def hover_plus(moments_nm: tuple[float, float, float], thrust_n: float | None = None) -> np.ndarray:
    thrust = PAPER.mass_kg * PAPER.gravity_m_s2 if thrust_n is None else thrust_n
    return PAPER.g_m_inv @ np.array([*moments_nm, thrust])


def test_yaw_is_given_up_first_while_clip_distorts_roll_and_pitch():
    # Hover, a moderate roll demand and a yaw demand that needs ω² beyond both limits.
    w2 = hover_plus((0.01, 0.0, 0.05))
    assert w2.max() > W2_MAX and w2.min() < W2_MIN
    wanted = virtual(w2)
    out, report = PRIORITY.allocate(w2)
    assert report.stage is AllocationStage.YAW_REDUCED and 0.0 < report.yaw_scale < 1.0
    got = virtual(out)
    np.testing.assert_allclose(got[[0, 1, 3]], wanted[[0, 1, 3]], rtol=1e-12, atol=1e-15)
    assert abs(report.lost_roll_nm) < 1e-15 and abs(report.lost_pitch_nm) < 1e-15 and abs(report.lost_thrust_n) < 1e-12
    assert report.lost_yaw_nm == pytest.approx(wanted[2] * (1 - report.yaw_scale), rel=1e-9) and report.lost_yaw_nm > 0
    # Plain clipping loses part of the roll demand and changes thrust.
    clipped, clip_report = CLIP.allocate(w2)
    assert clip_report.stage is AllocationStage.CLIPPED
    assert abs(clip_report.lost_roll_nm) > 0.1 * abs(wanted[0])
    assert abs(virtual(clipped)[3] - wanted[3]) > 0.01 * wanted[3]


def test_thrust_is_moved_to_keep_roll_and_pitch():
    # Full-thrust demand with pitch: the top rotors would exceed 1200 rad/s -> thrust reduced.
    high = hover_plus((0.0, 0.02, 0.0), thrust_n=4 * PAPER.thrust_coeff_n_per_rad2_s2 * W2_MAX)
    out, report = PRIORITY.allocate(high)
    assert report.stage is AllocationStage.THRUST_CHANGED and report.lost_thrust_n > 0
    np.testing.assert_allclose(virtual(out)[:3], virtual(high)[:3], atol=1e-15)
    assert report.rotors_at_max_mask != 0 and report.rotors_at_min_mask == 0
    # Near-idle demand with roll: thrust is raised rather than clipping roll at the lower limit.
    low = hover_plus((0.02, 0.0, 0.0), thrust_n=4 * PAPER.thrust_coeff_n_per_rad2_s2 * W2_MIN)
    out, report = PRIORITY.allocate(low)
    assert report.stage is AllocationStage.THRUST_CHANGED and report.lost_thrust_n < 0
    np.testing.assert_allclose(virtual(out)[:3], virtual(low)[:3], atol=1e-15)


def test_roll_pitch_direction_kept_when_scaled():
    w2 = hover_plus((0.3, -0.2, 0.0))  # far beyond the authority (≈ 0.2 N·m roll)
    out, report = PRIORITY.allocate(w2)
    assert report.stage is AllocationStage.ROLL_PITCH_SCALED
    got, wanted = virtual(out), virtual(w2)
    assert got[0] * wanted[1] - got[1] * wanted[0] == pytest.approx(0.0, abs=1e-15)
    assert got[0] / wanted[0] == pytest.approx(report.roll_pitch_scale, rel=1e-9)
    assert report.rotors_at_min_mask and report.rotors_at_max_mask  # the whole range is used


@pytest.mark.parametrize("allocator", [CLIP, PRIORITY], ids=["clip", "axis_priority"])
def test_extreme_and_nonfinite_inputs_stay_within_limits(allocator):
    extremes = [
        [1e300, -1e300, 1e300, -1e300],
        [1.7e308, 1.7e308, -1.7e308, 0.0],
        [-1e12, -1e12, -1e12, -1e12],
        [1e-300, 0.0, -0.0, 1e12],
        [5e5, 5e5, 5e5, 1e200],
    ]
    for w2 in extremes:
        out, report = allocator.allocate(np.array(w2))
        assert np.all(out >= W2_MIN) and np.all(out <= W2_MAX)
        assert np.isfinite(lost(report)).all() and not report.nonfinite_input
    for w2 in ([math.nan, 5e5, 5e5, 5e5], [math.inf, -math.inf, 5e5, 5e5]):
        out, report = allocator.allocate(np.array(w2))
        assert np.all(out >= W2_MIN) and np.all(out <= W2_MAX) and report.nonfinite_input


def test_out_argument_is_filled_and_config_validated():
    buffer = np.full(4, np.nan)
    w2 = hover_plus((0.0, 0.0, 0.05))
    out, _ = PRIORITY.allocate(w2, out=buffer)
    assert out is buffer and np.isfinite(buffer).all()
    with pytest.raises(ValueError):
        AllocationConfig(rotor_speed_min_rad_s=1200.0, rotor_speed_max_rad_s=300.0)
    with pytest.raises(ValueError):
        AllocationConfig(strategy="wls")  # type: ignore[arg-type]


def test_rotor_speeds_from_squares():
    speeds = rotor_speeds_from_squares(np.array([4e5, -1.0, math.nan, 2e6]), 300.0, 1200.0)
    np.testing.assert_allclose(speeds, [math.sqrt(4e5), 300.0, 300.0, 1200.0], rtol=1e-15)
