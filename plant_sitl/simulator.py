"""One simulated world: the physics, the wind, the sensors and the scheduled events, stepped on
a fixed grid of simulated time. No sockets and no clock here (see `bridge/`), so the same object
runs in lockstep, in realtime and inside tests.

Timing contract (docs/protocol.md): at step k the world is at t_k = k·T. Sensors for t_k are
sampled from the state at t_k. The actuator command for step k is held from t_k to t_{k+1}.
An event (fault, wind change, reset) scheduled for time t_e takes effect at the first step
t_k ≥ t_e: the state, forces and sensors at t_k already show it (like the paper's fault step
κ(t) = 1 for t ≥ t_f). An event "now" takes effect at the next step, the first whose sensors
have not been sent. An event at t = 0 can only be given in the configuration.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from plant_sitl.config import PlantConfig
from plant_sitl.physics.dynamics import BD_SPECIFIC_FORCE
from plant_sitl.physics.jit import jit
from plant_sitl.physics.model import QuadrotorModel
from plant_sitl.physics.wind import GustConfig, WindModel
from plant_sitl.sensors import SensorReadings, SensorSuite
from plant_sitl.sensors.faults import UNIT_NAMES, FailureType, FailureUnit, SensorFaults, fault_effect
from plant_sitl.sensors.models import TRUTH_SIZE, TRUTH_SPECIFIC_FORCE, TRUTH_TIME
from sitl_common.sim_protocol import control_to_rotor_speed

TRUTH_SPECIFIC_FORCE_START = TRUTH_SPECIFIC_FORCE.start
BD_SPECIFIC_FORCE_START = BD_SPECIFIC_FORCE.start


@jit
def fill_truth(truth: np.ndarray, state: np.ndarray, breakdown: np.ndarray, time_s: float,
               breakdown_sf: int, truth_sf: int, truth_time: int) -> None:
    """The sensors' truth vector (TRUTH_* layout): state 0:17, specific force, time (one
    compiled call instead of three numpy slice copies). The layouts' offsets come as arguments:
    a cached kernel must not hold another module's constants."""
    for i in range(17):
        truth[i] = state[i]
    for i in range(3):
        truth[truth_sf + i] = breakdown[breakdown_sf + i]
    truth[truth_time] = time_s


@dataclass(frozen=True)
class RotorEffectivenessEvent:
    rotor: int  # 1..4, 0 = all
    effectiveness: float

    def describe(self) -> str:
        which = "all rotors" if self.rotor == 0 else f"rotor {self.rotor}"
        return f"{which} effectiveness → {self.effectiveness:g}"


@dataclass(frozen=True)
class ConstantWindEvent:
    wind_ned_m_s: tuple[float, float, float]

    def describe(self) -> str:
        n, e, d = self.wind_ned_m_s
        return f"constant wind → N {n:g}, E {e:g}, D {d:g} m/s"


@dataclass(frozen=True)
class GustEvent:
    gust: GustConfig | None  # None clears all gusts

    def describe(self) -> str:
        if self.gust is None:
            return "gusts cleared"
        g = self.gust
        return f"1-cos gust {g.axis} {g.peak_m_s:g} m/s from {g.start_s:g} s for {g.duration_s:g} s"


@dataclass(frozen=True)
class SensorFaultEvent:
    """A sensor fault set or cleared (plant_sitl/sensors/faults.py); instance 0 = all, 1 = the one."""

    unit: FailureUnit
    kind: FailureType
    instance: int = 0

    def describe(self) -> str:
        return fault_effect(self.unit, self.kind)

    @property
    def unit_name(self) -> str:
        return UNIT_NAMES[self.unit]


@dataclass(frozen=True)
class ResetEvent:
    def describe(self) -> str:
        return "reset to the initial state"


Event = RotorEffectivenessEvent | ConstantWindEvent | GustEvent | SensorFaultEvent | ResetEvent


@dataclass(frozen=True)
class AppliedEvent:
    time_s: float
    event: Event


class Simulator:
    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        self.period_us = config.clock.control_period_us
        self.period_s = self.period_us * 1e-6
        self.model = QuadrotorModel(config.physics, self.period_s)
        self.wind = WindModel(config.wind, self.period_s)
        self.sensors = SensorSuite(config.sensors, self.period_s)
        periods = {unit: 1 for unit in FailureUnit}
        periods[FailureUnit.GPS] = self.sensors.period_steps("gps")
        periods[FailureUnit.VIO] = self.sensors.period_steps("odometry")
        self.sensor_faults = SensorFaults(config.sensors.seed, self.period_s, periods)
        self.step_index = 0
        self.rotor_command_rad_s = np.zeros(4)
        self.armed = False
        self.wind_now_ned_m_s = np.zeros(3)
        self._truth = np.zeros(TRUTH_SIZE)
        self._events: list[tuple[int, int, Event]] = []  # (effect step, sequence, event)
        self._event_seq = 0
        self.on_event: Callable[[AppliedEvent], None] | None = None
        self._crash_reported = False
        self._reset_model()
        self.wind_now_ned_m_s[:] = self.wind.velocity_ned(0.0)
        self._sample()

    # ------------------------------------------------------------------ time
    @property
    def time_us(self) -> int:
        return self.step_index * self.period_us

    @property
    def time_s(self) -> float:
        return self.step_index * self.period_s

    def step_for_time(self, time_s: float) -> int:
        """The first step at or after time_s; "now" (NaN or past) is the next step, the first
        whose sensors have not been sent yet.

        Times within 0.05 steps (0.1 ms at 500 Hz) of a step count as that step: MAVLink command
        parameters are float32, so "0.1 s" arrives as 0.10000000149 s."""
        if not math.isfinite(time_s):
            return self.step_index + 1
        return max(self.step_index + 1, math.ceil(time_s / self.period_s - 0.05))

    # ------------------------------------------------------------------ inputs
    def set_actuators(self, controls: np.ndarray | list[float], armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS contract: armed, controls[i] ∈ [0, 1] → 300 + 900·c rad/s;
        disarmed, rotors stop. Validation (NaN, range) is the bridge's job; this clamps."""
        self.armed = armed
        if armed:
            for i in range(4):
                self.rotor_command_rad_s[i] = control_to_rotor_speed(float(controls[i]))
        else:
            self.rotor_command_rad_s[:] = 0.0

    def stop_rotors(self) -> None:
        self.armed = False
        self.rotor_command_rad_s[:] = 0.0

    def schedule(self, event: Event, effect_time_s: float = math.nan) -> float:
        """Queue an event; returns the simulated time at which it takes effect (≥ the next step)."""
        step = self.step_for_time(effect_time_s)
        heapq.heappush(self._events, (step, self._event_seq, event))
        self._event_seq += 1
        return step * self.period_s

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        """Apply the events due at t_k, integrate to t_{k+1}, sample the sensors there."""
        self.model.integrate(self.rotor_command_rad_s, self.wind_now_ned_m_s)
        self.after_integrate()

    def after_integrate(self) -> None:
        """`step` once the model has integrated to t_{k+1}: events, wind, outputs, sensors."""
        self.step_index += 1
        if self._events and self._events[0][0] <= self.step_index:
            self._apply_due_events()
        # The wind of the new current time: it acts on the outputs sampled now, is logged with
        # this state and is held over the next step.
        self.wind_now_ned_m_s[:] = self.wind.velocity_ned(self.time_s)
        self.model.update_outputs(self.wind_now_ned_m_s)
        self._sample()

    def _apply_due_events(self) -> None:
        while self._events and self._events[0][0] <= self.step_index:
            _, _, event = heapq.heappop(self._events)
            self._apply(event)
            if self.on_event is not None:
                self.on_event(AppliedEvent(self.time_s, event))

    def _apply(self, event: Event) -> None:
        if isinstance(event, RotorEffectivenessEvent):
            rotors = range(4) if event.rotor == 0 else (event.rotor - 1,)
            for i in rotors:
                self.model.set_effectiveness(i, event.effectiveness)
        elif isinstance(event, ConstantWindEvent):
            new = dataclasses.replace(self.wind.config, constant_ned_m_s=event.wind_ned_m_s)
            self.wind.set_config(new, self.time_s)
        elif isinstance(event, GustEvent):
            gusts = () if event.gust is None else (*self.wind.config.gusts, event.gust)
            self.wind.set_config(dataclasses.replace(self.wind.config, gusts=gusts), self.time_s)
        elif isinstance(event, SensorFaultEvent):
            self.sensor_faults.set(event.unit, event.kind)
        elif isinstance(event, ResetEvent):
            self.wind.set_config(self.config.wind, self.time_s)
            self.sensor_faults.clear()
            self._reset_model()

    def _reset_model(self) -> None:
        """Initial state again; the model's own clock is not used (time keeps running here)."""
        self.model.reset(self.config.start.initial_state())
        self.rotor_command_rad_s[:] = self.model.rotor_command
        self._crash_reported = False

    def _sample(self) -> SensorReadings:
        model = self.model
        fill_truth(self._truth, model.state, model.breakdown, self.step_index * self.period_s,
                   BD_SPECIFIC_FORCE_START, TRUTH_SPECIFIC_FORCE_START, TRUTH_TIME)
        return self.sensors.sample(self._truth)

    @property
    def readings(self) -> SensorReadings:
        """The sensors' readings of the current step as sent (valid until the next step): the
        models' readings, through the sensor faults in force, if any."""
        r = self.sensors.readings()
        faults = self.sensor_faults
        return faults.apply(r) if faults.active else r

    def new_crash(self) -> str | None:
        """The crash reason the first time a crash is seen, else None."""
        if self.model.crashed and not self._crash_reported:
            self._crash_reported = True
            return self.model.crash_reason
        return None

