"""The vehicle's sensor checks: which sensors are healthy, what SYS_STATUS and the arming checks
say about them, and when the position source counts as lost (docs/sensor-faults.md).

PX4 judges its sensors in three ways, and so does this FC, on the data it receives:
* **timeout**: no new data for longer than the sensor's timeout (PX4's sensor voting: TIMEOUT).
  HIL_SENSOR's fields_updated says which parts are new (fc/estimation/estimator.py keeps the
  times); HIL_GPS and ODOMETRY count by arrival;
* **stale** (PX4's DataValidator, "STALE"): the value bit-identical for `stale_window_us`. A real
  sensor's noise never repeats; the plant's noise-free sensors do repeat when nothing moves, so
  a value counts as stale only if, over the same window, an independent source *did* change
  (its witness: for the gyro and magnetometer the odometry attitude, for the accelerometer the
  odometry velocity, for the barometer and GPS the odometry position, for the odometry the
  gyro), by more than the sensor's own resolution could hide (`witness_moved`: the barometer's
  float32 hPa resolve about 0.5 mm, HIL_GPS's 1e-7° about 1 cm). A vehicle at rest is therefore
  never flagged, a frozen sensor in motion always;
* **inconsistent** (PX4's EKF innovation gates and range checks): gyro rates against the
  odometry's rates beyond `rate_gate_rad_s`, a specific force beyond `accel_max_m_s2`, a
  magnetic field norm outside `mag_norm_range` of the first one seen, a barometric altitude off
  the odometry's by more than `baro_gate_m` (from the offset of the first samples), a GPS
  position off the odometry's by more than `gps_gate_m`, an odometry position jumping further
  than its velocity allows. An inconsistency must be seen in `trip_checks` rounds in a row to
  make the sensor unhealthy and be absent `clear_checks` rounds to clear it (hysteresis).

Timeouts are checked every `check_period_us` of FC time (20 ms: a few attribute reads), the
rest every `full_check_period_us` (100 ms; PX4's commander checks at 10 Hz too): a fault-free
step costs one comparison, and the rounds about 2 µs per step on average (docs/benchmarks.md). A change of health is a STATUSTEXT ("Gyro #0 fail: STALE", "Gyro #0 ok"), logged
like every text. The odometry unhealthy while flying is the position loss the commander's
failsafe acts on (fc/vehicle/failsafe.py PositionLoss: Land), flown on inertial dead reckoning
(fc/estimation/dead_reckoning.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fc.estimation.estimator import Estimator
from fc.vehicle.telemetry import Health, SensorHealth

SENSORS = ("gyro", "accel", "mag", "baro", "gps", "odometry")
# PX4's names in its sensor texts.
DISPLAY = {"gyro": "Gyro", "accel": "Accel", "mag": "Compass", "baro": "Baro", "gps": "GPS", "odometry": "Vision position"}
# Sensors whose failure refuses arming (PX4: SYS_HAS_MAG 1, SYS_HAS_BARO 1 by default; the
# odometry is the estimate itself). GPS is not among them: PX4's COM_ARM_WO_GPS 1 default arms
# without it (Mission and Return still need the global position and home).
ARMING_SENSORS = ("gyro", "accel", "mag", "baro", "odometry")


@dataclass(frozen=True)
class SensorCheckConfig:
    check_period_us: int = 20_000  # timeouts, 50 Hz
    full_check_period_us: int = 100_000  # staleness and consistency, 10 Hz
    # PX4's DataValidator flags a value repeated for 100 samples; at its 250 Hz IMU rate 0.4 s,
    # here 0.2 s of FC time (100 steps at 500 Hz).
    stale_window_us: int = 200_000
    gps_stale_window_us: int = 1_000_000  # GPS at a few Hz: several fixes
    imu_timeout_us: int = 100_000  # (fc.vehicle.telemetry.HealthTimeouts)
    baro_timeout_us: int = 100_000
    mag_timeout_us: int = 100_000
    gps_timeout_us: int = 1_000_000
    odometry_timeout_us: int = 100_000
    rate_gate_rad_s: float = 1.0  # gyro vs odometry rates (norm)
    accel_max_m_s2: float = 5.0 * 9.80665  # beyond any manoeuvre of the Bebop 2 (thrust-to-weight ≈ 2)
    mag_norm_range: tuple[float, float] = (0.5, 2.0)
    baro_gate_m: float = 5.0
    gps_gate_m: float = 5.0
    odometry_jump_m: float = 0.5  # beyond |V| Δt between two checks
    trip_checks: int = 2  # two full rounds in a row: 0.1–0.2 s
    clear_checks: int = 10  # 1 s
    # How far each witness must move over the window for a frozen value to count as stale
    # (largest component change): quaternion components, m/s, m, m, rad/s.
    witness_moved: tuple[tuple[str, float], ...] = (
        ("gyro", 1e-3), ("mag", 1e-3), ("accel", 0.01), ("baro", 0.05), ("gps", 0.2), ("odometry", 0.01))


@dataclass
class _State:
    health: Health = Health.ABSENT
    reason: str | None = None  # why unhealthy
    last_value: tuple | None = None
    same_since_us: int = -1
    witness_then: tuple | None = None
    strikes: int = 0
    clean: int = 0
    inconsistent: str | None = None


@dataclass
class RawSlots:
    """Where the last plant datagram's decoded values hold what the estimate does not keep (or,
    dead reckoning, overwrites): the magnetometer and the odometry as received."""

    values: np.ndarray
    mag: int  # HIL_SENSOR xmag, ymag, zmag
    odometry_position: int  # ODOMETRY x, y, z
    odometry_quaternion: int  # ODOMETRY q
    odometry_velocity: int  # ODOMETRY vx, vy, vz (body)
    odometry_rates: int  # ODOMETRY rollspeed, pitchspeed, yawspeed


class SensorChecks:
    def __init__(self, estimator: Estimator, config: SensorCheckConfig = SensorCheckConfig()) -> None:
        self.estimator = estimator
        self.config = config
        self.raw: RawSlots | None = None
        self.origin_ned: object = None  # callable (lat, lon, alt) → NED, once the global origin is known
        self._states = {name: _State() for name in SENSORS}
        self.due_us = 0
        self._events: list[tuple[str, str]] = []
        self._mag_norm0: float | None = None
        self._baro_offset: float | None = None
        self._odometry_prev: tuple[int, tuple] | None = None
        self._odometry_value: tuple = ()
        self._good_odometry: tuple[int, tuple] | None = None
        self._moved = dict(config.witness_moved)
        self._full_due_us = 0
        self._sound = False
        self.checks = 0

    # ------------------------------------------------------------------ results
    def health(self) -> SensorHealth:
        s = self._states
        return SensorHealth(gyro=s["gyro"].health, accel=s["accel"].health, mag=s["mag"].health,
                            baro=s["baro"].health, gps=s["gps"].health, odometry=s["odometry"].health)

    def healthy(self, name: str) -> bool:
        return self._states[name].health is Health.HEALTHY

    def reason(self, name: str) -> str | None:
        return self._states[name].reason

    def arming_refusal(self) -> str | None:
        """PX4's preflight text for the first sensor that refuses arming, or None."""
        for name in ARMING_SENSORS:
            st = self._states[name]
            if st.health is Health.UNHEALTHY:
                return f"Preflight Fail: {DISPLAY[name]} #0 {st.reason}"
        return None

    def baro_down_m(self) -> float | None:
        """The barometer's height as NED down in the odometry's frame (from the offset of the
        first samples), while the barometer is healthy; else None."""
        if self._baro_offset is None or not self.healthy("baro"):
            return None
        return -(self.estimator.estimate.pressure_alt_m - self._baro_offset)

    def drain_events(self) -> list[tuple[str, str]]:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ the check
    @property
    def good_pose(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """The last odometry accepted (time, unit quaternion, NED velocity, position): where dead
        reckoning starts when the odometry is lost or rejected; None before any."""
        if self._good_odometry is None:
            return None
        from fc.jit import quat_to_dcm

        t, v = self._good_odometry
        q = np.array(v[3:7])
        q /= math.sqrt(float(q @ q))
        return t, q, quat_to_dcm(q) @ np.array(v[7:10]), np.array(v[0:3])

    def run(self, now_us: int) -> None:
        """One round at FC time `now_us` (the caller runs it every `check_period_us`): the
        timeouts, and every `full_check_period_us` everything."""
        c = self.config
        self.due_us = now_us + c.check_period_us
        self.checks += 1
        est = self.estimator
        e = est.estimate
        if now_us < self._full_due_us:
            for name, last_us, timeout_us in (
                    ("gyro", est.sensor_part_us(1), c.imu_timeout_us), ("accel", est.sensor_part_us(0), c.imu_timeout_us),
                    ("mag", est.sensor_part_us(2) if self.raw is not None else -1, c.mag_timeout_us),
                    ("baro", est.sensor_part_us(3), c.baro_timeout_us), ("gps", e.last_gps_us, c.gps_timeout_us),
                    ("odometry", e.last_odometry_us, c.odometry_timeout_us)):
                st = self._states[name]
                if last_us >= 0 and st.health is not Health.UNHEALTHY and now_us - last_us > timeout_us:
                    self._set(name, st, "TIMEOUT")
            return
        self._full_due_us = now_us + c.full_check_period_us
        raw = self.raw
        odometry_new = e.last_odometry_us == e.time_us and e.last_odometry_us >= 0
        # what each sensor shows now, and its witness
        quat, vel, pos, rate = tuple(e.quaternion.tolist()), tuple(e.velocity_ned_m_s.tolist()), \
            tuple(e.position_ned_m.tolist()), tuple(e.rate_body_rad_s.tolist())
        mag = tuple(raw.values[raw.mag:raw.mag + 3].tolist()) if raw is not None else None
        gps = (e.lat_deg, e.lon_deg, e.alt_amsl_m)
        if odometry_new:  # the odometry as received (the estimate may be dead reckoning's)
            if raw is not None:
                v = raw.values
                self._odometry_value = tuple(v[raw.odometry_position:raw.odometry_position + 3].tolist()
                                             + v[raw.odometry_quaternion:raw.odometry_quaternion + 4].tolist()
                                             + v[raw.odometry_velocity:raw.odometry_velocity + 3].tolist())
            else:
                self._odometry_value = pos + quat + vel
        values = {
            "gyro": (rate, quat, est.sensor_part_us(1), c.imu_timeout_us, c.stale_window_us),
            "accel": (tuple(e.specific_force_body_m_s2.tolist()), vel, est.sensor_part_us(0), c.imu_timeout_us,
                      c.stale_window_us),
            "mag": (mag, quat, est.sensor_part_us(2) if mag is not None else -1, c.mag_timeout_us, c.stale_window_us),
            "baro": ((e.abs_pressure_hpa, e.pressure_alt_m), pos[2:], est.sensor_part_us(3), c.baro_timeout_us,
                     c.stale_window_us),
            "gps": (gps, pos[:2], e.last_gps_us, c.gps_timeout_us, c.gps_stale_window_us),
            "odometry": (self._odometry_value, rate, e.last_odometry_us, c.odometry_timeout_us, c.stale_window_us),
        }
        inconsistent = self._consistency(e, odometry_new, mag)
        odometry_problem = "odometry" in inconsistent
        moved = self._moved
        for name, (value, witness, last_us, timeout_us, window_us) in values.items():
            st = self._states[name]
            if last_us < 0:
                continue  # never seen: ABSENT
            if name == "mag" and est.sensor_part_us(2) != e.time_us:
                value = st.last_value  # the raw values are only the mag's when it was updated now
            reason = None
            if now_us - last_us > timeout_us:
                reason = "TIMEOUT"
            else:
                # (a witness from the odometry counts only while the estimate is the odometry's)
                if name != "odometry" and not self._sound:
                    witness = ()
                reason = self._stale(st, value, witness, now_us, window_us, moved[name])
                if reason is None:
                    reason = self._hysteresis(st, inconsistent.get(name))
            self._set(name, st, reason)
        if odometry_new and not odometry_problem and self.healthy("odometry") and self._odometry_value:
            self._good_odometry = (e.last_odometry_us, self._odometry_value)

    def _stale(self, st: _State, value, witness, now_us: int, window_us: int, moved: float) -> str | None:
        if value != st.last_value:
            st.last_value, st.same_since_us, st.witness_then = value, now_us, witness
            return None
        if now_us - st.same_since_us >= window_us and witness and st.witness_then and len(witness) == len(
                st.witness_then) and max(abs(a - b) for a, b in zip(witness, st.witness_then)) > moved:
            return "STALE"
        return None

    def _hysteresis(self, st: _State, problem: str | None) -> str | None:
        c = self.config
        if problem is not None:
            st.strikes += 1
            st.clean = 0
            if st.strikes >= c.trip_checks:
                st.inconsistent = problem
        else:
            st.strikes = 0
            st.clean += 1
            if st.clean >= c.clear_checks:
                st.inconsistent = None
        return st.inconsistent

    def _consistency(self, e, odometry_new: bool, mag) -> dict[str, str]:
        """What is inconsistent right now (before hysteresis), by sensor."""
        c = self.config
        out: dict[str, str] = {}
        raw = self.raw
        # the odometry against itself: a jump its velocity cannot explain
        t = e.last_odometry_us
        if odometry_new:
            p = self._odometry_value[0:3]
            prev = self._odometry_prev
            if prev is not None and t > prev[0]:
                dt = (t - prev[0]) * 1e-6
                jump = math.dist(p, prev[1])
                if jump > c.odometry_jump_m + math.sqrt(sum(v * v for v in self._odometry_value[7:10])) * dt:
                    out["odometry"] = f"JUMP {jump:.1f} m"
            self._odometry_prev = (t, p)
        odometry_sound = "odometry" not in out and self._odometry_sound(e)
        self._sound = odometry_sound
        if raw is not None and odometry_new and odometry_sound:
            odo_rate = raw.values[raw.odometry_rates:raw.odometry_rates + 3].tolist()
            diff = math.dist(e.rate_body_rad_s.tolist(), odo_rate)
            if diff > c.rate_gate_rad_s:
                out["gyro"] = f"INCONSISTENT {diff:.1f} rad/s"
        f = math.sqrt(sum(v * v for v in e.specific_force_body_m_s2.tolist()))
        if f > c.accel_max_m_s2:
            out["accel"] = f"RANGE {f:.0f} m/s^2"
        if mag is not None and self.estimator.sensor_part_us(2) == e.time_us:
            norm = math.sqrt(sum(v * v for v in mag))
            if self._mag_norm0 is None and norm > 0.0:
                self._mag_norm0 = norm
            elif self._mag_norm0:
                lo, hi = c.mag_norm_range
                if not lo <= norm / self._mag_norm0 <= hi:
                    out["mag"] = f"RANGE {norm:.2f} G"
        if e.last_odometry_us >= 0 and self.estimator.sensor_part_us(3) >= 0 and odometry_sound:
            baro_alt = e.pressure_alt_m
            offset = baro_alt + float(e.position_ned_m[2])  # baro altitude − odometry height
            if self._baro_offset is None:
                self._baro_offset = offset
            elif abs(offset - self._baro_offset) > c.baro_gate_m:
                out["baro"] = f"INCONSISTENT {offset - self._baro_offset:+.1f} m"
        if self.origin_ned is not None and e.last_gps_us >= 0 and odometry_sound:
            n, east, _ = self.origin_ned(e.lat_deg, e.lon_deg, e.alt_amsl_m)
            off = math.hypot(n - float(e.position_ned_m[0]), east - float(e.position_ned_m[1]))
            if off > c.gps_gate_m:
                out["gps"] = f"INCONSISTENT {off:.0f} m"
        return out

    def _odometry_sound(self, e) -> bool:
        """The odometry healthy and fresh: the estimate's pose is its, not dead reckoning's."""
        return (self._states["odometry"].reason is None and e.last_odometry_us >= 0
                and e.time_us - e.last_odometry_us <= self.config.odometry_timeout_us)

    def _set(self, name: str, st: _State, reason: str | None) -> None:
        health = Health.HEALTHY if reason is None else Health.UNHEALTHY
        previous = st.health
        st.health, st.reason = health, reason
        if previous is Health.ABSENT or previous is health:
            if previous is Health.ABSENT and health is Health.UNHEALTHY:
                self._events.append(("critical", f"{DISPLAY[name]} #0 fail: {reason}"))
            return
        if health is Health.UNHEALTHY:
            self._events.append(("critical", f"{DISPLAY[name]} #0 fail: {reason}"))
        else:
            self._events.append(("info", f"{DISPLAY[name]} #0 ok"))

