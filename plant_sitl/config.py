"""Configuration of one plant run: airframe, physics, initial state, wind, sensors, clock.

A run is configured by a TOML file (`--config`, see `plant_sitl/configs/`) and flags; the ground's
scenario runner starts the plant the same way. Every key is checked: an unknown or ill-typed key
is an error naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from plant_sitl.physics.model import InitialState, PhysicsConfig
from plant_sitl.physics.wind import WindConfig
from plant_sitl.sensors.config import SensorConfig
from sitl_common.config_io import from_dict, load_toml


@dataclass(frozen=True)
class StartConfig:
    """Initial state: on the ground at home, or in the air at rest with rotors at hover speed."""

    in_air: bool = False
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (*self.position_ned_m, self.yaw_deg)):
            raise ValueError("start position and yaw must be finite")
        if not self.in_air and self.position_ned_m[2] != 0.0:
            raise ValueError("a start on the ground needs position_ned_m z = 0 (set in_air = true to start in the air)")
        if self.in_air and self.position_ned_m[2] >= 0.0:
            raise ValueError("a start in the air needs position_ned_m z < 0 (NED: up is negative)")

    def initial_state(self) -> InitialState:
        if self.in_air:
            return InitialState.in_air(self.position_ned_m, math.radians(self.yaw_deg))
        return InitialState.on_ground(self.position_ned_m[0], self.position_ned_m[1], math.radians(self.yaw_deg))


@dataclass(frozen=True)
class ClockConfig:
    """lockstep: time advances only when the FC has answered the current step.
    realtime: paced to the wall clock × speed_factor; the FC's silence does not stop time."""

    mode: Literal["lockstep", "realtime"] = "lockstep"
    control_period_s: float = 0.002
    speed_factor: float = 1.0
    resend_after_s: float = 0.02  # lockstep: re-send the step's sensors when unanswered this long
    peer_timeout_s: float = 0.0  # lockstep: give up after this long without an answer (0 = never)
    command_hold_s: float = 0.2  # realtime: last actuator command held this long, then rotors stop
    ground_truth_rate_hz: float = 50.0  # HIL_STATE_QUATERNION
    spin_s: float = 0.0  # lockstep: busy-poll for the answer this long before sleeping (0 = never)
    # lockstep: take the common step in one compiled call (plant_sitl/bridge/fast_step.py; the
    # same results, tests/test_fast_paths.py); false runs every step through Python.
    fast_step: bool = True

    def __post_init__(self) -> None:
        period_us = self.control_period_s * 1e6
        if not (math.isfinite(period_us) and period_us >= 100 and abs(period_us - round(period_us)) < 1e-6):
            raise ValueError(
                f"control_period_s must be a whole number of microseconds ≥ 100 µs, got {self.control_period_s}"
            )
        if not (math.isfinite(self.speed_factor) and 0.01 <= self.speed_factor <= 1000):
            raise ValueError(f"speed_factor must be in [0.01, 1000], got {self.speed_factor}")
        for name in ("resend_after_s", "command_hold_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be positive")
        if not (math.isfinite(self.peer_timeout_s) and self.peer_timeout_s >= 0):
            raise ValueError("peer_timeout_s must be ≥ 0")
        if not (math.isfinite(self.spin_s) and 0 <= self.spin_s < self.resend_after_s):
            raise ValueError("spin_s must be ≥ 0 and shorter than resend_after_s")
        if not (0 < self.ground_truth_rate_hz <= 1.0 / self.control_period_s):
            raise ValueError("ground_truth_rate_hz must be positive and at most the control rate")

    @property
    def control_period_us(self) -> int:
        return round(self.control_period_s * 1e6)


@dataclass(frozen=True)
class LogConfig:
    """Which records the plant logs how often (plant_sitl/log.py): "default" logs the state every
    step, the force breakdown every 5th, the sensor messages, actuators and /tf every 10th;
    "full" logs everything every step."""

    profile: Literal["default", "full"] = "default"

    def __post_init__(self) -> None:
        if self.profile not in ("default", "full"):
            raise ValueError(f"log profile must be default or full, got {self.profile!r}")

    @property
    def forces_every(self) -> int:
        return 1 if self.profile == "full" else 5

    @property
    def echo_every(self) -> int:
        """Steps between the logged sensor datagrams, actuator commands and /tf."""
        return 1 if self.profile == "full" else 10


@dataclass(frozen=True)
class PeerConfig:
    """Whom the plant listens to (docs/security.md, "One plant, one FC"). The first sender of a
    HEARTBEAT or HIL_ACTUATOR_CONTROLS becomes the peer; anyone else is a stranger whose
    actuator and simulation traffic is refused and counted, until the peer has been silent for
    `release_s` of wall time (then the next sender of peer traffic takes its place: a restarted
    flight controller is accepted)."""

    release_s: float = 1.0  # wall seconds of the peer's silence that release the lock
    # A stranger's datagrams are read (their commands answered DENIED) at most this many per
    # wall second, `stranger_burst` at once; the rest are dropped unread, counted.
    stranger_reads_per_s: float = 50.0
    stranger_burst: int = 50
    report_period_s: float = 1.0  # wall seconds between two reports of strangers (STATUSTEXT, log)

    def __post_init__(self) -> None:
        for name in ("release_s", "stranger_reads_per_s", "report_period_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be positive")
        if self.stranger_burst < 1:
            raise ValueError("stranger_burst must be ≥ 1")


@dataclass(frozen=True)
class PlantConfig:
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    start: StartConfig = field(default_factory=StartConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    log: LogConfig = field(default_factory=LogConfig)
    peer: PeerConfig = field(default_factory=PeerConfig)


def load_plant_config(path: Path | None) -> PlantConfig:
    """The defaults, overridden by the TOML file at `path` (tables named like the fields)."""
    if path is None:
        return PlantConfig()
    return from_dict(PlantConfig, load_toml(path), "")
