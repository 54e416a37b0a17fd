"""Sensor faults: what a failed sensor sends instead of its reading (docs/sensor-faults.md).

The failure units and types are PX4's (MAVLink FAILURE_UNIT / FAILURE_TYPE, injected with
MAV_CMD_INJECT_FAILURE): gyro, accelerometer, magnetometer, barometer, GPS and VIO, the last
being the plant's motion-capture ODOMETRY (the FC's position and attitude source). Each unit
has one instance here (a Bebop 2 has one IMU, one magnetometer, one barometer, one GPS).

A fault acts on the readings *as sent*: the sensor models (models.py) compute the true reading
row every step as before, and while any fault is set, `SensorFaults.apply` builds the row that
goes out from it (its own buffer; the models' ring is untouched) together with what is
*not* sent: which of the HIL_SENSOR parts are updated (accel, gyro, mag, baro: the bridge turns
them into `fields_updated` bits) and whether the GPS fix and the odometry go out at all. With
no fault set nothing here runs: the per-step cost and every bit of a fault-free run are those
of the plant without this module (the compiled lockstep step is used only then).

What each type does (magnitudes are the `FaultMagnitudes` defaults, all stated in the docs):
  OK            the unit's fault is cleared;
  OFF           no data: the HIL_SENSOR part is not marked updated (its values are sent as 0),
                HIL_GPS / ODOMETRY are not sent;
  STUCK         the values of the first faulted sample, sent unchanged (as updated data);
  GARBAGE       uniform random values over the sensor's range, a new draw each sample;
  WRONG         the true reading plus a constant offset;
  SLOW          one sample in `slow_factor` goes out (the others as OFF);
  DELAYED       the reading of `delay_s` earlier (from the fault on: the first sample is held
                until that much history exists);
  INTERMITTENT  on/off drop-outs: a two-state chain, each state lasting `intermittent_mean_s`
                on average (geometric), drawn per sample; off samples as OFF.
Random draws come from one PCG64 stream per unit, seeded from the sensor seed and the unit, so
a run with the same seed and the same fault times sends the same bits.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from plant_sitl.sensors.models import (
    READING_ACCEL,
    READING_ALT,
    READING_GPS_VEL,
    READING_GYRO,
    READING_LAT,
    READING_LON,
    READING_MAG,
    READING_ODO_POS,
    READING_ODO_QUAT,
    READING_ODO_RATE,
    READING_ODO_VEL,
    READING_PRESSURE,
    READING_PRESSURE_ALT,
    READING_SIZE,
    READING_TEMPERATURE,
    UPDATED_ACCEL,
    UPDATED_ALL,
    UPDATED_BARO,
    UPDATED_GYRO,
    UPDATED_MAG,
    SensorReadings,
    isa_altitude_m,
)
from sitl_common.mavlink_io import mavlink


class FailureUnit(enum.IntEnum):
    """MAVLink FAILURE_UNIT values of the sensors the plant simulates."""

    GYRO = mavlink.FAILURE_UNIT_SENSOR_GYRO  # 0
    ACCEL = mavlink.FAILURE_UNIT_SENSOR_ACCEL  # 1
    MAG = mavlink.FAILURE_UNIT_SENSOR_MAG  # 2
    BARO = mavlink.FAILURE_UNIT_SENSOR_BARO  # 3
    GPS = mavlink.FAILURE_UNIT_SENSOR_GPS  # 4
    VIO = mavlink.FAILURE_UNIT_SENSOR_VIO  # 6: the motion-capture ODOMETRY


class FailureType(enum.IntEnum):
    """MAVLink FAILURE_TYPE."""

    OK = mavlink.FAILURE_TYPE_OK
    OFF = mavlink.FAILURE_TYPE_OFF
    STUCK = mavlink.FAILURE_TYPE_STUCK
    GARBAGE = mavlink.FAILURE_TYPE_GARBAGE
    WRONG = mavlink.FAILURE_TYPE_WRONG
    SLOW = mavlink.FAILURE_TYPE_SLOW
    DELAYED = mavlink.FAILURE_TYPE_DELAYED
    INTERMITTENT = mavlink.FAILURE_TYPE_INTERMITTENT


# The units' names in scenario files, logs and texts.
UNIT_NAMES = {FailureUnit.GYRO: "gyro", FailureUnit.ACCEL: "accel", FailureUnit.MAG: "mag",
              FailureUnit.BARO: "baro", FailureUnit.GPS: "gps", FailureUnit.VIO: "vio"}
UNIT_BY_NAME = {name: unit for unit, name in UNIT_NAMES.items()}
TYPE_BY_NAME = {t.name.lower(): t for t in FailureType}

_UPDATED_BIT = {FailureUnit.ACCEL: UPDATED_ACCEL, FailureUnit.GYRO: UPDATED_GYRO, FailureUnit.MAG: UPDATED_MAG,
                FailureUnit.BARO: UPDATED_BARO}

# The reading-row slots each unit owns.
_SLOTS = {
    FailureUnit.GYRO: np.arange(READING_GYRO, READING_GYRO + 3),
    FailureUnit.ACCEL: np.arange(READING_ACCEL, READING_ACCEL + 3),
    FailureUnit.MAG: np.arange(READING_MAG, READING_MAG + 3),
    FailureUnit.BARO: np.array([READING_PRESSURE, READING_PRESSURE_ALT, READING_TEMPERATURE]),
    FailureUnit.GPS: np.array([READING_LAT, READING_LON, READING_ALT, READING_GPS_VEL, READING_GPS_VEL + 1,
                               READING_GPS_VEL + 2]),
    FailureUnit.VIO: np.arange(READING_ODO_POS, READING_ODO_RATE + 3),
}

# The Bebop 2's sensor ranges (its MPU-6050 at ±2000 °/s and ±16 g; a magnetometer's ±4 G; a
# MEMS barometer's 300–1100 hPa, −40…85 °C): where GARBAGE draws from.
GYRO_RANGE_RAD_S = math.radians(2000.0)
ACCEL_RANGE_M_S2 = 16.0 * 9.80665
MAG_RANGE_GAUSS = 4.0
PRESSURE_RANGE_HPA = (300.0, 1100.0)
TEMPERATURE_RANGE_C = (-40.0, 85.0)


@dataclass(frozen=True)
class FaultMagnitudes:
    """The sizes of the fault types (docs/sensor-faults.md). WRONG offsets are in the sensor's
    own frame and units; GPS horizontal offsets in metres north/east of the true fix."""

    gyro_offset_rad_s: float = 0.1  # on each axis (5.7 °/s: far beyond a calibrated bias)
    accel_offset_m_s2: float = 1.0  # on each axis
    mag_offset_gauss: float = 0.3  # on the body x axis (comparable to the horizontal field)
    baro_offset_hpa: float = 1.2  # ≈ 10 m lower pressure altitude at sea level
    gps_offset_m: float = 10.0  # north and east (14 m off)
    vio_offset_m: float = 1.0  # north: the motion-capture position 1 m off
    slow_factor: int = 10  # SLOW: one sample in ten
    delay_s: float = 0.1  # DELAYED: 100 ms older
    intermittent_mean_s: float = 0.25  # INTERMITTENT: mean length of an on and of an off spell
    gps_garbage_deg: float = 0.01  # GARBAGE GPS: within ±0.01° (≈ 1 km) of home
    vio_garbage_m: float = 50.0  # GARBAGE VIO position: within ±50 m
    garbage_speed_m_s: float = 20.0  # GARBAGE velocities: within ±20 m/s


def fault_effect(unit: FailureUnit, kind: FailureType, m: FaultMagnitudes = FaultMagnitudes()) -> str:
    """What the fault does to what is sent (the event log's words)."""
    name = UNIT_NAMES[unit]
    sent_as = "HIL_SENSOR fields not updated" if unit in _UPDATED_BIT else (
        "HIL_GPS not sent" if unit is FailureUnit.GPS else "ODOMETRY not sent")
    offsets = {FailureUnit.GYRO: f"+{m.gyro_offset_rad_s:g} rad/s on each axis",
               FailureUnit.ACCEL: f"+{m.accel_offset_m_s2:g} m/s² on each axis",
               FailureUnit.MAG: f"+{m.mag_offset_gauss:g} G on body x",
               FailureUnit.BARO: f"+{m.baro_offset_hpa:g} hPa",
               FailureUnit.GPS: f"+{m.gps_offset_m:g} m north and east",
               FailureUnit.VIO: f"+{m.vio_offset_m:g} m north"}
    return {
        FailureType.OK: f"{name} fault cleared",
        FailureType.OFF: f"{name} off: {sent_as}",
        FailureType.STUCK: f"{name} stuck: the first faulted sample sent from then on",
        FailureType.GARBAGE: f"{name} garbage: uniform random values over the sensor's range",
        FailureType.WRONG: f"{name} wrong: {offsets[unit]}",
        FailureType.SLOW: f"{name} slow: one sample in {m.slow_factor} sent",
        FailureType.DELAYED: f"{name} delayed by {m.delay_s * 1000:g} ms",
        FailureType.INTERMITTENT: f"{name} intermittent: on/off spells of {m.intermittent_mean_s:g} s mean",
    }[kind]


class _UnitState:
    __slots__ = ("unit", "kind", "held", "history", "history_steps", "on", "rng", "count")

    def __init__(self, unit: FailureUnit, kind: FailureType, rng: np.random.Generator, history_steps: int) -> None:
        self.unit, self.kind, self.rng = unit, kind, rng
        self.held: np.ndarray | None = None  # STUCK: the values held; OFF/SLOW: the last sent
        self.history = None if kind is not FailureType.DELAYED else np.zeros((history_steps, len(_SLOTS[unit])))
        self.history_steps = history_steps
        self.on = True  # INTERMITTENT's state
        self.count = 0  # faulted samples so far


class SensorFaults:
    """The sensor faults in force (one per unit) and what they make of a reading."""

    def __init__(self, seed: int, step_s: float, periods: dict[FailureUnit, int],
                 magnitudes: FaultMagnitudes = FaultMagnitudes()) -> None:
        self.seed = seed
        self.step_s = step_s
        self.magnitudes = magnitudes
        self._periods = periods  # steps between two samples of each unit
        self._units: dict[FailureUnit, _UnitState] = {}
        self.version = 0  # bumped at every change (the plant's compiled step checks it)
        self._row = np.zeros(READING_SIZE)
        self._out: SensorReadings | None = None
        self._out_step = -1
        self._streams = {unit: 0 for unit in FailureUnit}

    @property
    def active(self) -> bool:
        return bool(self._units)

    def in_force(self) -> dict[str, str]:
        """{unit name: type name} of the faults in force."""
        return {UNIT_NAMES[u]: s.kind.name for u, s in sorted(self._units.items())}

    def set(self, unit: FailureUnit, kind: FailureType) -> None:
        """Set (or with OK clear) the fault of one unit, from the next sample on."""
        self.version += 1
        self._out_step = -1
        if kind is FailureType.OK:
            self._units.pop(unit, None)
            return
        # One stream per unit and per injection: the same seed and fault times, the same draws.
        self._streams[unit] += 1
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, 7001, int(unit),
                                                                          self._streams[unit]])))
        # DELAYED: the delay in the unit's own samples (GPS and odometry come every few steps).
        delay_samples = max(1, round(self.magnitudes.delay_s / (self._periods[unit] * self.step_s)))
        self._units[unit] = _UnitState(unit, kind, rng, delay_samples + 1)

    def clear(self) -> None:
        if self._units:
            self._units.clear()
            self.version += 1
            self._out_step = -1

    def apply(self, readings: SensorReadings) -> SensorReadings:
        """The readings as sent, for the step of `readings` (the models' true readings). Called
        once per step or more; the faults act once per step (the result is kept)."""
        k = readings.step_index
        if k == self._out_step and self._out is not None:
            return self._out
        row = self._row
        row[:] = readings.row
        if self._out is None:
            g = readings._gps
            self._out = SensorReadings(row, (g.fix_type, g.eph_m, g.epv_m, g.satellites))
        out = self._out
        out.step_index = k
        out.gps_due, out.odometry_due = readings.gps_due, readings.odometry_due
        out.updated = UPDATED_ALL
        for unit, state in self._units.items():
            due = {FailureUnit.GPS: readings.gps_due, FailureUnit.VIO: readings.odometry_due}.get(unit, True)
            if due:
                self._apply_unit(state, row, out)
        self._out_step = k
        return out

    # ------------------------------------------------------------------ one unit
    def _apply_unit(self, s: _UnitState, row: np.ndarray, out: SensorReadings) -> None:
        slots = _SLOTS[s.unit]
        kind, m = s.kind, self.magnitudes
        true = row[slots].copy()
        s.count += 1
        send = True
        if kind is FailureType.OFF:
            send = False
        elif kind is FailureType.STUCK:
            if s.held is None:
                s.held = true
            row[slots] = s.held
        elif kind is FailureType.GARBAGE:
            row[slots] = self._garbage(s.unit, s.rng, true)
        elif kind is FailureType.WRONG:
            row[slots] = self._wrong(s.unit, true)
        elif kind is FailureType.SLOW:
            send = (s.count - 1) % m.slow_factor == 0
        elif kind is FailureType.DELAYED:
            h = s.history
            n = h.shape[0]
            if s.count == 1:
                h[:] = true  # no history before the fault: the first sample is held
            h[(s.count - 1) % n] = true
            row[slots] = h[s.count % n]  # the oldest of n = delay + 1 samples
        elif kind is FailureType.INTERMITTENT:
            period_s = self._periods[s.unit] * self.step_s
            if s.count > 1 and s.rng.random() < min(1.0, period_s / m.intermittent_mean_s):
                s.on = not s.on
            send = s.on
        if send:
            return
        if s.unit in _UPDATED_BIT:
            out.updated &= ~_UPDATED_BIT[s.unit]
            row[slots] = 0.0
        elif s.unit is FailureUnit.GPS:
            out.gps_due = False
        else:
            out.odometry_due = False

    def _wrong(self, unit: FailureUnit, true: np.ndarray) -> np.ndarray:
        m = self.magnitudes
        v = true.copy()
        if unit is FailureUnit.GYRO:
            v += m.gyro_offset_rad_s
        elif unit is FailureUnit.ACCEL:
            v += m.accel_offset_m_s2
        elif unit is FailureUnit.MAG:
            v[0] += m.mag_offset_gauss
        elif unit is FailureUnit.BARO:
            v[0] += m.baro_offset_hpa
            v[1] = isa_altitude_m(v[0])
        elif unit is FailureUnit.GPS:
            lat = math.radians(v[0])
            v[0] += math.degrees(m.gps_offset_m / 6_378_137.0)
            v[1] += math.degrees(m.gps_offset_m / (6_378_137.0 * math.cos(lat)))
        else:  # VIO: position north (row order: position, quaternion, velocity, rates)
            v[0] += m.vio_offset_m
        return v

    def _garbage(self, unit: FailureUnit, rng: np.random.Generator, true: np.ndarray) -> np.ndarray:
        m = self.magnitudes
        if unit is FailureUnit.GYRO:
            return rng.uniform(-GYRO_RANGE_RAD_S, GYRO_RANGE_RAD_S, 3)
        if unit is FailureUnit.ACCEL:
            return rng.uniform(-ACCEL_RANGE_M_S2, ACCEL_RANGE_M_S2, 3)
        if unit is FailureUnit.MAG:
            return rng.uniform(-MAG_RANGE_GAUSS, MAG_RANGE_GAUSS, 3)
        if unit is FailureUnit.BARO:
            p = rng.uniform(*PRESSURE_RANGE_HPA)
            return np.array([p, isa_altitude_m(p), rng.uniform(*TEMPERATURE_RANGE_C)])
        if unit is FailureUnit.GPS:
            v = np.empty(6)
            v[0:2] = true[0:2] + rng.uniform(-m.gps_garbage_deg, m.gps_garbage_deg, 2)
            v[2] = true[2] + rng.uniform(-100.0, 100.0)
            v[3:6] = rng.uniform(-m.garbage_speed_m_s, m.garbage_speed_m_s, 3)
            return v
        v = np.empty(13)  # VIO: position, unit quaternion, body velocity, rates
        v[0:3] = rng.uniform(-m.vio_garbage_m, m.vio_garbage_m, 3)
        q = rng.standard_normal(4)
        v[3:7] = q / np.linalg.norm(q)
        v[7:10] = rng.uniform(-m.garbage_speed_m_s, m.garbage_speed_m_s, 3)
        v[10:13] = rng.uniform(-GYRO_RANGE_RAD_S, GYRO_RANGE_RAD_S, 3)
        return v


assert (READING_ODO_QUAT, READING_ODO_VEL) == (READING_ODO_POS + 3, READING_ODO_POS + 7)
