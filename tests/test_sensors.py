"""Sensor models: physics and protocol consistency, noise statistics, latency, rates, validation.

Bounds come from the physics (ISA tables, WGS-84 geometry, rotation invariants) or from
sampling statistics; none depends on machine speed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_sitl.sensors import (
    HOME_ALT_AMSL_M,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    TRUTH_SIZE,
    BaroConfig,
    GpsConfig,
    GroundTruth,
    ImuConfig,
    MagConfig,
    OdometryConfig,
    RpmConfig,
    SensorConfig,
    SensorSuite,
)
from sitl_common.rotations import euler_to_dcm, euler_to_quat, quat_to_dcm, wrap_pi

STEP_S = 0.002
G = 9.81

ATTITUDES_RAD = [
    (0.0, 0.0, 0.0),
    (math.pi / 2, 0.0, 0.0),
    (0.3, -0.4, 2.0),
    (-1.0, 0.7, -2.8),
    (2.5, 1.2, 0.9),
]


def truth_vector(
    time_s: float = 0.0,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
    specific_force: tuple[float, float, float] | None = None,
    rotor_speeds: tuple[float, float, float, float] = (700.0, 710.0, 720.0, 730.0),
) -> np.ndarray:
    q = euler_to_quat(*euler)
    if specific_force is None:
        # At rest: f = L_IBᵀ (0 − g), g = (0, 0, g) NED — what the physics hands over.
        specific_force = tuple(quat_to_dcm(q).T @ np.array([0.0, 0.0, -G]))
    return GroundTruth(time_s, np.array(position), np.array(velocity), q, np.array(rates),
                       np.array(specific_force), np.array(rotor_speeds)).vector.copy()


def one_sample(config: SensorConfig, vec: np.ndarray):
    return SensorSuite(config, STEP_S).sample(vec)


# ------------------------------------------------------------------------------------- IMU
def test_imu_reads_specific_force_and_rates_level_and_rolled() -> None:
    level = one_sample(SensorConfig(), truth_vector(rates=(0.0, 0.0, 0.0)))
    assert np.array_equal(level.accel_body_m_s2, [0.0, 0.0, -G])
    assert np.array_equal(level.gyro_body_rad_s, [0.0, 0.0, 0.0])
    # Rolled 90° right (body y points down): f = L_IBᵀ(0, 0, −g) = (0, −g, 0).
    rolled = one_sample(SensorConfig(), truth_vector(euler=(math.pi / 2, 0.0, 0.0), rates=(0.1, -0.2, 0.3)))
    np.testing.assert_allclose(rolled.accel_body_m_s2, [0.0, -G, 0.0], atol=1e-12)
    assert np.array_equal(rolled.gyro_body_rad_s, [0.1, -0.2, 0.3])


def test_imu_biases_add_to_truth() -> None:
    cfg = SensorConfig(imu=ImuConfig(accel_bias_m_s2=(0.1, -0.2, 0.3), gyro_bias_rad_s=(0.01, 0.02, -0.03)))
    r = one_sample(cfg, truth_vector(rates=(1.0, 2.0, 3.0)))
    np.testing.assert_allclose(r.accel_body_m_s2, [0.1, -0.2, -G + 0.3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.gyro_body_rad_s, [1.01, 2.02, 2.97], rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------- magnetometer
@pytest.mark.parametrize("euler", ATTITUDES_RAD)
def test_mag_is_home_field_rotated_into_body(euler: tuple[float, float, float]) -> None:
    cfg = SensorConfig()
    field_ned = np.array(cfg.mag.field_ned_gauss)
    r = one_sample(cfg, truth_vector(euler=euler))
    expected = euler_to_dcm(*euler).T @ field_ned
    np.testing.assert_allclose(r.mag_body_gauss, expected, rtol=0, atol=1e-12)
    # A rotation preserves the field strength.
    assert np.linalg.norm(r.mag_body_gauss) == pytest.approx(np.linalg.norm(field_ned), rel=1e-12)
    # Tilt compensation (undo roll and pitch) recovers the heading: yaw = atan2(−m_y, m_x) + declination.
    roll, pitch, yaw = euler
    levelled = euler_to_dcm(roll, pitch, 0.0) @ r.mag_body_gauss
    heading = math.atan2(-levelled[1], levelled[0]) + cfg.mag.declination_rad
    assert abs(wrap_pi(heading - yaw)) < 1e-9


@pytest.mark.parametrize("yaw_deg", [0.0, 45.0, 135.0, -90.0, 179.0])
def test_mag_heading_when_level(yaw_deg: float) -> None:
    cfg = SensorConfig()
    r = one_sample(cfg, truth_vector(euler=(0.0, 0.0, math.radians(yaw_deg))))
    m = r.mag_body_gauss
    heading = math.atan2(-m[1], m[0]) + cfg.mag.declination_rad
    assert abs(wrap_pi(heading - math.radians(yaw_deg))) < 1e-9
    assert m[2] == pytest.approx(cfg.mag.field_ned_gauss[2], abs=1e-15)  # level: down stays down
    # Home field is a real WMM value: ~63° dip, ~0.48 G (Zürich).
    assert math.degrees(cfg.mag.inclination_rad) == pytest.approx(63.3, abs=0.5)


# ------------------------------------------------------------------------------- barometer
def _isa_altitude_from_physics(pressure_hpa: float) -> float:
    # Independent ISA inverse from the standard's own constants (ISO 2533): T0 = 288.15 K,
    # L = 6.5 K/km, g0 = 9.80665 m/s², R = 287.05287 J/(kg K) for dry air.
    t0_k, lapse_k_m, g0, r_air = 288.15, 0.0065, 9.80665, 287.05287
    return t0_k / lapse_k_m * (1.0 - (pressure_hpa / 1013.25) ** (r_air * lapse_k_m / g0))


def test_baro_altitude_over_0_to_1000_m_amsl() -> None:
    for alt_amsl in np.linspace(0.0, 1000.0, 21):
        z_down = HOME_ALT_AMSL_M - alt_amsl
        r = one_sample(SensorConfig(), truth_vector(position=(3.0, -4.0, z_down)))
        assert _isa_altitude_from_physics(r.abs_pressure_hpa) == pytest.approx(alt_amsl, abs=0.01)
        assert r.pressure_alt_m == pytest.approx(alt_amsl, abs=1e-9)
        assert r.temperature_c == pytest.approx(15.0 - 6.5e-3 * alt_amsl, abs=1e-9)


def test_baro_matches_isa_table() -> None:
    sea = one_sample(SensorConfig(), truth_vector(position=(0.0, 0.0, HOME_ALT_AMSL_M)))
    assert sea.abs_pressure_hpa == 1013.25
    assert sea.temperature_c == 15.0
    # ICAO standard atmosphere table: 1000 m → 898.75 hPa, 8.50 °C.
    km = one_sample(SensorConfig(), truth_vector(position=(0.0, 0.0, HOME_ALT_AMSL_M - 1000.0)))
    assert km.abs_pressure_hpa == pytest.approx(898.75, abs=0.02)
    assert km.temperature_c == pytest.approx(8.5, abs=1e-9)
    # At home (z = 0) the baro sees the home altitude.
    home = one_sample(SensorConfig(), truth_vector())
    assert home.pressure_alt_m == HOME_ALT_AMSL_M


def test_baro_bias_moves_pressure_altitude_by_scale_height() -> None:
    # dh/dp = −R T / (g p) = −(287.05 · 288.15 / 9.80665) / 1013.25 ≈ −8.32 m/hPa at sea level.
    cfg = SensorConfig(baro=BaroConfig(bias_hpa=1.0))
    r = one_sample(cfg, truth_vector(position=(0.0, 0.0, HOME_ALT_AMSL_M)))
    assert r.abs_pressure_hpa == pytest.approx(1014.25, abs=1e-12)
    assert r.pressure_alt_m == pytest.approx(-8.32, abs=0.05)


# ------------------------------------------------------------------------------------ GPS
_A, _F = 6378137.0, 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
    return np.array([(n + alt_m) * math.cos(lat) * math.cos(lon),
                     (n + alt_m) * math.cos(lat) * math.sin(lon),
                     (n * (1.0 - _E2) + alt_m) * math.sin(lat)])


def _ned_from_geodetic(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    lat0, lon0 = math.radians(HOME_LAT_DEG), math.radians(HOME_LON_DEG)
    sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    rot = np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])
    return rot @ (_ecef(lat_deg, lon_deg, alt_m) - _ecef(HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_AMSL_M))


@pytest.mark.parametrize("position", [(100.0, 0.0, 0.0), (0.0, 100.0, 0.0), (-70.0, 50.0, -30.0), (0.0, 0.0, 10.0)])
def test_gps_geodetic_round_trip_through_ecef(position: tuple[float, float, float]) -> None:
    r = one_sample(SensorConfig(), truth_vector(position=position, velocity=(1.0, -2.0, 0.5)))
    gps = r.gps
    assert gps is not None
    back = _ned_from_geodetic(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m)
    # The tangent plane leaves the curved surface by d²/(2R); allow d²/R over a 6.37e6 m radius.
    d = math.hypot(position[0], position[1])
    np.testing.assert_allclose(back, position, rtol=0, atol=d * d / 6.37e6 + 1e-6)
    assert gps.alt_amsl_m == HOME_ALT_AMSL_M - position[2]
    assert np.array_equal(gps.vel_ned_m_s, [1.0, -2.0, 0.5])
    assert (gps.fix_type, gps.satellites) == (3, 10)
    assert 0.0 < gps.eph_m < 3.0 and 0.0 < gps.epv_m < 5.0  # inside PX4's EKF2_REQ_EPH/EPV


def test_gps_degrees_per_100_m() -> None:
    north = one_sample(SensorConfig(), truth_vector(position=(100.0, 0.0, 0.0))).gps
    east = one_sample(SensorConfig(), truth_vector(position=(0.0, 100.0, 0.0))).gps
    dlat = north.lat_deg - HOME_LAT_DEG
    # 100 m / (2π · 6.37e6 m / 360°) ≈ 0.000899°; the ellipsoid's meridian radius at 47.4° (6.370e6 m)
    # differs from a mean sphere by < 0.1 %, i.e. < 1e-6°.
    assert dlat == pytest.approx(0.000899, abs=1e-6)
    assert north.lon_deg == HOME_LON_DEG
    dlon = east.lon_deg - HOME_LON_DEG
    assert east.lat_deg == HOME_LAT_DEG
    # East scales with 1/cos(lat); M/N differs from 1 by 0.3 % at this latitude.
    assert dlon * math.cos(math.radians(HOME_LAT_DEG)) == pytest.approx(dlat, rel=5e-3)


def test_geodetic_helpers_match_gps_and_invert() -> None:
    suite = SensorSuite(SensorConfig(), STEP_S)
    position = np.array([-70.0, 50.0, -30.0])
    gps = suite.sample(truth_vector(position=tuple(position))).gps
    assert suite.geodetic_from_ned(position) == (gps.lat_deg, gps.lon_deg, gps.alt_amsl_m)
    np.testing.assert_allclose(suite.ned_from_geodetic(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m), position,
                               rtol=0, atol=1e-8)  # float64 rounding of ~0.8 rad × 6.4e6 m is ~1e-9 m


# ------------------------------------------------------------------------------- odometry
@pytest.mark.parametrize("euler", ATTITUDES_RAD)
def test_odometry_velocity_is_body_frd(euler: tuple[float, float, float]) -> None:
    vel = np.array([3.0, -1.5, 0.7])
    vec = truth_vector(position=(1.0, 2.0, -3.0), velocity=tuple(vel), euler=euler, rates=(0.4, -0.5, 0.6))
    odo = one_sample(SensorConfig(), vec).odometry
    assert odo is not None
    dcm = quat_to_dcm(vec[6:10])
    np.testing.assert_allclose(odo.velocity_body_frd_m_s, dcm.T @ vel, rtol=0, atol=1e-12)
    # Rotating back into NED gives the truth velocity again.
    np.testing.assert_allclose(dcm @ odo.velocity_body_frd_m_s, vel, rtol=0, atol=1e-12)
    assert np.array_equal(odo.position_ned_m, [1.0, 2.0, -3.0])
    assert np.array_equal(odo.quaternion, vec[6:10])
    assert np.array_equal(odo.angular_rate_body_rad_s, [0.4, -0.5, 0.6])


def test_ground_truth_object_and_vector_give_same_readings() -> None:
    vec = truth_vector(position=(1.0, 2.0, -3.0), velocity=(0.1, 0.2, 0.3), euler=(0.1, 0.2, 0.3))
    a = one_sample(SensorConfig(), vec).to_vector()
    b = one_sample(SensorConfig(), GroundTruth.from_vector(vec)).to_vector()
    assert np.array_equal(a, b)


# ---------------------------------------------------------------------------------- noise
NOISY = SensorConfig(
    seed=7,
    imu=ImuConfig(accel_noise_m_s2=0.2, gyro_noise_rad_s=0.01, accel_bias_m_s2=(0.05, 0.0, 0.0)),
    mag=MagConfig(noise_gauss=0.005),
    baro=BaroConfig(noise_hpa=0.1),
    gps=GpsConfig(horizontal_noise_m=0.5, vertical_noise_m=0.8),
    odometry=OdometryConfig(attitude_noise_rad=0.02),
    rpm=RpmConfig(noise_rad_s=5.0),
)


def _run(config: SensorConfig, n: int, vec: np.ndarray | None = None) -> np.ndarray:
    suite = SensorSuite(config, STEP_S)
    vec = truth_vector() if vec is None else vec
    return np.array([suite.sample(vec).to_vector() for _ in range(n)])


def test_noise_statistics_match_config() -> None:
    n = 20000
    vec = truth_vector(rates=(0.1, 0.2, 0.3))
    suite = SensorSuite(NOISY, STEP_S)
    accel = np.empty((n, 3))
    gyro = np.empty((n, 3))
    quat_angle_sq = np.empty(n)
    pressure = np.empty(n)
    for k in range(n):
        r = suite.sample(vec)
        accel[k] = r.accel_body_m_s2
        gyro[k] = r.gyro_body_rad_s
        pressure[k] = r.abs_pressure_hpa
        dot = min(1.0, abs(float(np.dot(r.odometry.quaternion, vec[6:10]))))
        quat_angle_sq[k] = (2.0 * math.acos(dot)) ** 2
        assert abs(np.linalg.norm(r.odometry.quaternion) - 1.0) < 1e-12
    # Sample std of n normals has relative standard error 1/sqrt(2n) = 0.5 %: allow 5σ = 2.5 %.
    # Sample mean has standard error σ/sqrt(n): allow 5 of them.
    tol_std = 5.0 / math.sqrt(2 * n)
    for data, truth, sigma in ((accel, np.array([0.05, 0.0, -G]), 0.2), (gyro, np.array([0.1, 0.2, 0.3]), 0.01)):
        err = data - truth
        np.testing.assert_allclose(err.std(axis=0, ddof=1), sigma, rtol=tol_std)
        assert np.all(np.abs(err.mean(axis=0)) < 5.0 * sigma / math.sqrt(n))
    assert (pressure - 1013.25 * (1 - 2.25577e-5 * HOME_ALT_AMSL_M) ** 5.25588).std(ddof=1) == pytest.approx(0.1, rel=tol_std)
    # Independent channels: correlation of n independent pairs has standard error 1/sqrt(n).
    corr = np.corrcoef(np.column_stack([accel - accel.mean(0), gyro - gyro.mean(0)]).T)
    assert np.all(np.abs(corr - np.eye(6)) < 5.0 / math.sqrt(n))
    # Attitude noise: |δθ|² is σ² χ²(3): mean 3σ², relative std error sqrt(2/3)/sqrt(n) → 5σ ≈ 2.9 %.
    assert quat_angle_sq.mean() == pytest.approx(3.0 * 0.02**2, rel=5.0 * math.sqrt(2.0 / 3.0 / n))


def test_same_seed_identical_different_seed_different_reset_repeats() -> None:
    a = _run(NOISY, 700)  # crosses a noise-block boundary (256 steps)
    b = _run(NOISY, 700)
    assert np.array_equal(a, b)
    c = _run(dataclasses.replace(NOISY, seed=8), 700)
    assert not np.any(np.all(a[:, 1:4] == c[:, 1:4], axis=1))  # no accel sample coincides
    suite = SensorSuite(NOISY, STEP_S)
    vec = truth_vector()
    first = np.array([suite.sample(vec).to_vector() for _ in range(300)])
    suite.reset()
    again = np.array([suite.sample(vec).to_vector() for _ in range(300)])
    assert np.array_equal(first, again)
    assert suite.step_index == 300


def test_noise_off_is_exact_and_noise_channels_are_independent_of_each_other() -> None:
    vec = truth_vector(position=(1.0, -2.0, -3.0), velocity=(0.5, 0.6, 0.7), euler=(0.2, 0.1, 1.0))
    clean = _run(SensorConfig(), 5, vec)
    assert np.all(clean == clean[0])
    ref = one_sample(SensorConfig(), vec).to_vector()
    assert np.array_equal(clean[0], ref)
    assert np.array_equal(clean[0, 1:4], vec[17:20])
    # Turning gyro noise on leaves the accelerometer noise realisation unchanged (own columns).
    accel_only = _run(SensorConfig(seed=3, imu=ImuConfig(accel_noise_m_s2=0.1)), 300, vec)
    both = _run(SensorConfig(seed=3, imu=ImuConfig(accel_noise_m_s2=0.1, gyro_noise_rad_s=0.1)), 300, vec)
    assert np.array_equal(accel_only[:, 1:4], both[:, 1:4])
    assert np.array_equal(accel_only[:, 4:7], np.broadcast_to(vec[10:13], (300, 3)))
    assert not np.array_equal(both[:, 4:7], accel_only[:, 4:7])


def test_rpm_noise_never_negative() -> None:
    suite = SensorSuite(SensorConfig(rpm=RpmConfig(noise_rad_s=10.0)), STEP_S)
    vec = truth_vector(rotor_speeds=(0.0, 0.0, 1000.0, 1000.0))
    speeds = np.array([suite.sample(vec).rotor_speeds_rad_s.copy() for _ in range(500)])
    assert np.all(speeds >= 0.0)
    assert np.mean(speeds[:, 0] == 0.0) == pytest.approx(0.5, abs=0.1)  # half the draws clip
    assert speeds[:, 2].std() == pytest.approx(10.0, rel=0.2)


def test_noisy_baro_altitude_is_the_isa_inverse_of_the_noisy_pressure() -> None:
    suite = SensorSuite(SensorConfig(baro=BaroConfig(noise_hpa=0.5)), STEP_S)
    for _ in range(50):
        r = suite.sample(truth_vector())
        assert _isa_altitude_from_physics(r.abs_pressure_hpa) == pytest.approx(r.pressure_alt_m, abs=0.01)


# --------------------------------------------------------------------- latency and rates
def test_latency_delays_by_whole_steps() -> None:
    suite = SensorSuite(SensorConfig(latency_s=0.006), STEP_S)  # 0.006/0.002 = 2.9999999999999996
    assert suite.latency_steps == 3
    truths = [truth_vector(time_s=k * STEP_S, rates=(0.01 * k, 0.0, 0.0), position=(k, 0.0, 0.0)) for k in range(20)]
    for k, vec in enumerate(truths):
        r = suite.sample(vec)
        src = truths[max(k - 3, 0)]  # before three steps of truth exist: the first one
        assert r.step_index == k
        assert r.time_s == src[20]
        assert np.array_equal(r.gyro_body_rad_s, src[10:13])
        assert np.array_equal(r.odometry.position_ned_m, src[0:3])


def test_gps_due_every_50_steps_at_10_hz() -> None:
    suite = SensorSuite(SensorConfig(), STEP_S)
    assert suite.period_steps("gps") == 50
    due = [k for k in range(1000) if suite.sample(truth_vector()).gps is not None]
    assert due == list(range(0, 1000, 50))
    assert [k for k in range(1000) if suite.due("gps", k)] == due
    assert all(suite.due("odometry", k) and suite.due("imu", k) for k in range(100))


def test_odometry_rate_and_unknown_sensor() -> None:
    suite = SensorSuite(SensorConfig(odometry=OdometryConfig(rate_hz=100.0)), STEP_S)
    flags = [suite.sample(truth_vector()).odometry is not None for _ in range(20)]
    assert flags == [k % 5 == 0 for k in range(20)]
    with pytest.raises(ValueError, match="unknown sensor"):
        suite.due("lidar", 0)


def test_readings_are_read_only_views_and_copy_keeps_them() -> None:
    suite = SensorSuite(SensorConfig(), STEP_S)
    r0 = suite.sample(truth_vector(time_s=0.0))
    kept = r0.copy()
    with pytest.raises(ValueError):
        r0.accel_body_m_s2[0] = 1.0
    suite.sample(truth_vector(time_s=STEP_S))
    assert kept.time_s == 0.0 and kept.step_index == 0 and kept.gps is not None


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: ImuConfig(accel_noise_m_s2=-0.1), "accel_noise_m_s2"),
        (lambda: ImuConfig(gyro_noise_rad_s=float("nan")), "gyro_noise_rad_s"),
        (lambda: ImuConfig(accel_noise_m_s2=True), "accel_noise_m_s2"),
        (lambda: ImuConfig(accel_bias_m_s2=(0.0, float("inf"), 0.0)), "accel_bias_m_s2"),
        (lambda: ImuConfig(gyro_bias_rad_s=(0.0, 0.0)), "gyro_bias_rad_s"),
        (lambda: MagConfig(noise_gauss=-1e-3), "noise_gauss"),
        (lambda: MagConfig(field_ned_gauss=(0.0, 0.0, 0.4)), "field_ned_gauss"),
        (lambda: BaroConfig(noise_hpa=float("nan")), "noise_hpa"),
        (lambda: GpsConfig(home_lat_deg=90.0), "home_lat_deg"),
        (lambda: GpsConfig(home_lon_deg=200.0), "home_lon_deg"),
        (lambda: GpsConfig(rate_hz=0.0), "rate_hz"),
        (lambda: GpsConfig(horizontal_noise_m=-1.0), "horizontal_noise_m"),
        (lambda: GpsConfig(fix_type=9), "fix_type"),
        (lambda: OdometryConfig(rate_hz=-5.0), "rate_hz"),
        (lambda: OdometryConfig(attitude_noise_rad=float("inf")), "attitude_noise_rad"),
        (lambda: RpmConfig(noise_rad_s=-2.0), "noise_rad_s"),
        (lambda: SensorConfig(seed=-1), "seed"),
        (lambda: SensorConfig(seed=1.5), "seed"),
        (lambda: SensorConfig(latency_s=-0.002), "latency_s"),
        (lambda: SensorConfig(gps=GpsConfig(home_alt_amsl_m=0.0)), "home_alt_amsl_m"),
        (lambda: SensorSuite(SensorConfig(latency_s=0.005), STEP_S), "whole number of steps"),
        (lambda: SensorSuite(SensorConfig(gps=GpsConfig(rate_hz=3.0)), STEP_S), "whole number of steps"),
        (lambda: SensorSuite(SensorConfig(odometry=OdometryConfig(rate_hz=1000.0)), STEP_S), "faster than"),
        (lambda: SensorSuite(SensorConfig(), 0.0), "step_s"),
        (lambda: SensorSuite(SensorConfig(), float("nan")), "step_s"),
        (lambda: SensorSuite(SensorConfig(), STEP_S).sample(np.zeros(TRUTH_SIZE - 1)), "shape"),
        (lambda: GroundTruth(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(4)), "quaternion"),
    ],
)
def test_invalid_configuration_is_rejected(make, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        make()
