"""The plant's physics against analytic cases (issue: plant physics tests)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_sitl.physics.aerodynamics import aero_forces_moments, make_tables
from plant_sitl.physics.dynamics import (
    BD_ANGULAR_ACCEL,
    BD_AERO_FORCE,
    BD_AERO_MOMENT,
    BD_GYRO_MOMENT,
    BD_ROTOR_FORCE,
    BD_ROTOR_MOMENT,
    BREAKDOWN_SIZE,
    STATE_SIZE,
    derivative,
)
from plant_sitl.physics.model import InitialState, PhysicsConfig, QuadrotorModel
from sitl_common.airframe import BEBOP2
from sitl_common.rotations import euler_to_quat, quat_to_dcm, quat_to_euler

STEP_S = 0.002
G = BEBOP2.gravity_m_s2


def make_model(**physics) -> QuadrotorModel:
    return QuadrotorModel(PhysicsConfig(**physics), STEP_S)


def evaluate(model: QuadrotorModel, rotor_cmd: np.ndarray | None = None, wind=(0.0, 0.0, 0.0)):
    """State derivative and force breakdown at the model's current state."""
    dx = np.zeros(STATE_SIZE)
    bd = np.zeros(BREAKDOWN_SIZE)
    cmd = model.rotor_speed_rad_s.copy() if rotor_cmd is None else np.asarray(rotor_cmd, float)
    derivative(model.state, cmd, model.effectiveness, np.asarray(wind, float), model.constants, dx, bd)
    return dx, bd


def test_free_fall_is_exact_without_aerodynamics():
    model = make_model(aerodynamics=False)
    model.reset(InitialState.in_air((0.0, 0.0, -100.0)))
    model.state[13:17] = 0.0
    steps = 1000  # 2 s
    for _ in range(steps):
        model.step(np.zeros(4), np.zeros(3))
    t = steps * STEP_S
    # RK4 integrates a constant acceleration exactly.
    assert model.position_ned_m[2] == pytest.approx(-100.0 + 0.5 * G * t * t, abs=1e-9)
    assert model.velocity_ned_m_s[2] == pytest.approx(G * t, abs=1e-9)
    assert np.allclose(model.position_ned_m[:2], 0.0, atol=1e-12)
    # In free fall the accelerometer reads zero.
    assert np.allclose(model.specific_force_body_m_s2, 0.0, atol=1e-12)


def test_free_fall_with_airframe_drag_is_slower_but_finite():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -200.0)))
    model.state[13:17] = 0.0
    for _ in range(1000):
        model.step(np.zeros(4), np.zeros(3))
    vz = model.velocity_ned_m_s[2]
    assert math.isfinite(vz) and 0.0 < vz < G * 2.0


def test_hover_trim_near_708_rad_s_holds_still():
    model = make_model()
    assert model.hover_rotor_speed_rad_s == pytest.approx(708.0, abs=2.0)
    model.reset(InitialState.in_air((0.0, 0.0, -2.0)))
    _, bd = evaluate(model)
    # Equal rotor speeds: zero roll, pitch and yaw moment; thrust equals weight.
    assert np.allclose(bd[BD_ROTOR_MOMENT], 0.0, atol=1e-15)
    assert -bd[BD_ROTOR_FORCE][2] == pytest.approx(BEBOP2.mass_kg * G, rel=1e-12)
    cmd = np.full(4, model.hover_rotor_speed_rad_s)
    for _ in range(2500):  # 5 s
        model.step(cmd, np.zeros(3))
    assert np.allclose(model.position_ned_m, (0.0, 0.0, -2.0), atol=1e-9)
    assert np.allclose(model.rate_body_rad_s, 0.0, atol=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_pure_axis_command_follows_eq33(axis):
    """ω² from G_m⁻¹[M, T = mg] gives Ω̇ = I⁻¹ M (Eq. (33) with the identified hover k, λ)."""
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -2.0)))
    tables = make_tables()
    radius = BEBOP2.rotor_radius_aero_m
    dyn = 1.225 * radius**2 * math.pi * radius**2
    k = tables.k_ct[0] * dyn
    lam = -tables.k_cq[0] * dyn * radius
    gm = BEBOP2.control_effectiveness(np.full(4, k), np.full(4, lam))
    moment = np.zeros(3)
    moment[axis] = (0.02, 0.02, 0.002)[axis]
    w2 = np.linalg.solve(gm, np.append(moment, BEBOP2.mass_kg * G))
    rotor = np.sqrt(w2)
    model.state[13:17] = rotor
    _, bd = evaluate(model, rotor)
    total_moment = bd[BD_ROTOR_MOMENT] + bd[BD_AERO_MOMENT] + bd[BD_GYRO_MOMENT]
    expected = np.linalg.solve(BEBOP2.inertia_matrix, moment)
    # The gyroscopic term vanishes at Ω = 0 and ω̇ = 0, and aero terms at V = 0: exact.
    assert np.allclose(total_moment, moment, atol=1e-12)
    assert np.allclose(bd[BD_ANGULAR_ACCEL], expected, rtol=1e-9, atol=1e-12)
    # The commanded axis dominates (Ixz couples roll and yaw slightly).
    assert abs(bd[BD_ANGULAR_ACCEL][axis]) == pytest.approx(np.max(np.abs(expected)))
    # And the vehicle rotates about that axis with that sign.
    for _ in range(50):
        model.step(rotor, np.zeros(3))
    assert np.sign(model.rate_body_rad_s[axis]) == np.sign(moment[axis])


def test_angular_momentum_conserved_without_aerodynamics():
    model = make_model(aerodynamics=False)
    model.reset(InitialState.in_air((0.0, 0.0, -50.0)))
    model.state[13:17] = 0.0
    model.state[10:13] = (3.0, -2.0, 1.5)
    inertia = BEBOP2.inertia_matrix

    def momentum_inertial():
        return quat_to_dcm(model.quaternion) @ inertia @ model.rate_body_rad_s

    def energy():
        w = model.rate_body_rad_s
        return 0.5 * w @ inertia @ w

    h0, e0 = momentum_inertial(), energy()
    for _ in range(1500):  # 3 s of tumbling
        model.step(np.zeros(4), np.zeros(3))
    assert np.allclose(momentum_inertial(), h0, rtol=1e-7, atol=1e-12)
    assert energy() == pytest.approx(e0, rel=1e-7)


def test_gyroscopic_moment_terms():
    model = make_model(aerodynamics=False)
    model.reset(InitialState.in_air((0.0, 0.0, -2.0)))
    rotor = np.array([800.0, 600.0, 800.0, 600.0])  # Σ s_i ω_i = 400 rad/s
    model.state[13:17] = rotor
    model.state[10:13] = (0.5, -0.3, 0.0)
    _, bd = evaluate(model, rotor)
    h = BEBOP2.rotor_inertia_kg_m2 * 400.0
    assert np.allclose(bd[BD_GYRO_MOMENT], (-0.3 * h, -0.5 * h, 0.0), rtol=1e-12)
    # Spin-up reaction: commanding rotors 1, 3 (s = +1) faster by 100 rad/s.
    cmd = rotor + np.array([100.0, 0.0, 100.0, 0.0])
    model.state[10:13] = 0.0
    _, bd = evaluate(model, cmd)
    expected = BEBOP2.rotor_inertia_kg_m2 * 2 * 100.0 / BEBOP2.rotor_time_constant_s
    assert bd[BD_GYRO_MOMENT][2] == pytest.approx(expected, rel=1e-12)


def test_rotor_first_order_response_and_limits():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -100.0)))
    cmd = np.full(4, 1000.0)
    start = model.rotor_speed_rad_s[0]
    steps = int(BEBOP2.rotor_time_constant_s / STEP_S)  # one time constant
    for _ in range(steps):
        model.step(cmd, np.zeros(3))
    expected = 1000.0 + (start - 1000.0) * math.exp(-1.0)
    assert model.rotor_speed_rad_s[0] == pytest.approx(expected, rel=1e-6)


def test_fault_scales_one_rotor():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -2.0)))
    _, nominal = evaluate(model)
    model.set_effectiveness(0, 0.5)
    _, faulty = evaluate(model)
    thrust_one = -nominal[BD_ROTOR_FORCE][2] / 4.0
    assert -faulty[BD_ROTOR_FORCE][2] == pytest.approx(3.5 * thrust_one, rel=1e-12)
    # Rotor 1 is front right (+l, +b): losing half of it rolls right-down? Mx = −y T → +b·T/2 lost.
    assert faulty[BD_ROTOR_MOMENT][0] == pytest.approx(BEBOP2.arm_lateral_m * 0.5 * thrust_one, rel=1e-9)
    assert faulty[BD_ROTOR_MOMENT][1] == pytest.approx(-BEBOP2.arm_longitudinal_m * 0.5 * thrust_one, rel=1e-9)
    with pytest.raises(ValueError):
        model.set_effectiveness(0, 1.7)
    with pytest.raises(ValueError):
        model.set_effectiveness(4, 0.5)
    with pytest.raises(ValueError):
        model.set_effectiveness(1, float("nan"))


def test_half_effectiveness_on_all_rotors_still_hovers_below_limit():
    model = make_model()
    for i in range(4):
        model.set_effectiveness(i, 0.5)
    needed = model.hover_rotor_speed_rad_s * math.sqrt(2.0)
    assert needed == pytest.approx(1002.0, abs=3.0)
    assert needed < BEBOP2.rotor_speed_max_rad_s


def test_aero_model_finite_everywhere():
    tables = make_tables()
    constants = make_model().constants
    rng = np.random.default_rng(1)
    outs = [np.zeros(3) for _ in range(4)]
    cases = []
    for speed in (0.0, 1e-12, 0.005, 0.01, 1.0, 30.0):
        for rotor in (0.0, 1e-9, 300.0, 1200.0):
            for _ in range(20):
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                cases.append((direction * speed, rng.normal(size=3) * 5.0, np.full(4, rotor)))
    cases.append((np.array([0.0, 0.0, 20.0]), np.zeros(3), np.full(4, 700.0)))  # pure axial
    cases.append((np.array([0.0, 0.0, -20.0]), np.zeros(3), np.full(4, 700.0)))
    for airspeed, rate, rotor in cases:
        aero_forces_moments(
            airspeed, rate, rotor, np.ones(4), constants.rotor_pos, constants.model_spin_sign,
            constants.radius_m, constants.frame_area_m2, tables, *outs,
        )
        for out in outs:
            assert np.all(np.isfinite(out))
        assert outs[0][2] <= 0.0  # rotors never pull down (Ct clamped at 0)
    # ω = 0 and V = 0: nothing at all.
    aero_forces_moments(
        np.zeros(3), np.zeros(3), np.zeros(4), np.ones(4), constants.rotor_pos,
        constants.model_spin_sign, constants.radius_m, constants.frame_area_m2, tables, *outs,
    )
    assert all(np.all(out == 0.0) for out in outs)


def test_any_attitude_stays_finite_and_unit_quaternion():
    model = make_model()
    rng = np.random.default_rng(7)
    for _ in range(20):
        model.reset(InitialState.in_air((0.0, 0.0, -50.0)))
        q = rng.normal(size=4)
        model.state[6:10] = q / np.linalg.norm(q)
        model.state[3:6] = rng.normal(size=3) * 5
        model.state[10:13] = rng.normal(size=3) * 3
        for _ in range(100):
            model.step(rng.uniform(300, 1200, size=4), rng.normal(size=3))
        assert np.all(np.isfinite(model.state))
        assert np.linalg.norm(model.quaternion) == pytest.approx(1.0, abs=1e-12)


def test_wind_equals_opposite_ground_velocity():
    """Only airspeed matters to the aerodynamics: V = 0 with wind W ≡ V = −W in still air."""
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -2.0), yaw_rad=0.4))
    _, with_wind = evaluate(model, wind=(3.0, -2.0, 0.5))
    model.state[3:6] = (-3.0, 2.0, -0.5)
    _, with_motion = evaluate(model)
    assert np.allclose(with_wind[BD_AERO_FORCE], with_motion[BD_AERO_FORCE], rtol=1e-12)
    assert np.linalg.norm(with_wind[BD_AERO_FORCE]) > 1e-3  # and the wind does push


def test_headwind_drags_the_vehicle_downwind():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -2.0)))
    _, bd = evaluate(model, wind=(6.0, 0.0, 0.0))  # air moving north at 6 m/s
    assert bd[BD_AERO_FORCE][0] > 0.0  # pushed north, with the air


def test_rests_on_ground_and_reads_minus_g():
    model = make_model()
    model.reset(InitialState.on_ground(yaw_rad=0.3))
    for _ in range(500):
        model.step(np.zeros(4), np.zeros(3))
    assert model.on_ground and not model.crashed
    assert model.position_ned_m[2] == 0.0
    assert np.allclose(model.specific_force_body_m_s2, (0.0, 0.0, -G), atol=1e-12)
    assert quat_to_euler(model.quaternion)[2] == pytest.approx(0.3)
    # Idle rotors (below hover) do not lift it.
    for _ in range(500):
        model.step(np.full(4, 500.0), np.zeros(3))
    assert model.on_ground and model.position_ned_m[2] == 0.0


def test_takes_off_and_lands_softly():
    model = make_model()
    model.reset(InitialState.on_ground())
    for _ in range(500):
        model.step(np.full(4, 1.1 * model.hover_rotor_speed_rad_s), np.zeros(3))
    assert not model.on_ground and model.position_ned_m[2] < -0.1
    for _ in range(3000):
        if model.on_ground:
            break
        model.step(np.full(4, 0.97 * model.hover_rotor_speed_rad_s), np.zeros(3))
    assert model.on_ground and not model.crashed


def test_hard_impact_is_a_crash():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -10.0)))
    for _ in range(2000):
        model.step(np.zeros(4), np.zeros(3))
        if model.on_ground:
            break
    assert model.crashed and "hit the ground" in model.crash_reason
    assert 0.5 < model.crash_time_s < 2.0
    # A crashed vehicle stays down, even at full throttle.
    for _ in range(100):
        model.step(np.full(4, 1200.0), np.zeros(3))
    assert model.on_ground and model.position_ned_m[2] == 0.0


def test_tipping_over_is_a_crash():
    model = make_model()
    model.reset(InitialState.in_air((0.0, 0.0, -0.05)))
    model.state[6:10] = euler_to_quat(math.radians(60), 0.0, 0.0)
    for _ in range(500):
        model.step(np.full(4, 300.0), np.zeros(3))
        if model.on_ground:
            break
    assert model.crashed and "tilted" in model.crash_reason


def test_config_validation():
    with pytest.raises(ValueError):
        PhysicsConfig(substeps=0)
    with pytest.raises(ValueError):
        QuadrotorModel(PhysicsConfig(), 0.0)
    heavier = dataclasses.replace(BEBOP2, mass_kg=0.5)
    assert QuadrotorModel(PhysicsConfig(airframe=heavier), STEP_S).hover_rotor_speed_rad_s > 708.5
