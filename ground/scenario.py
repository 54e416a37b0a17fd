"""Scenario files (TOML): everything a run needs, so users add their own without code.

    name = "scenario3"
    title = "…"
    duration_s = 30.0
    controllers = ["intsmc", "ntsmc"]      # the FC's controllers (intsmc, ntsmc, vhg-ntsmc, indi, pid,
                                           # or a user's module:Class; fc/controllers/registry.py)
    baselines = ["indi", "pid"]            # flown beside them by `ground scenario|demo --baselines`
    [trajectory]                           # kind = spiral | hover | circle | figure8 | waypoints | csv
    kind = "spiral"
    [initial]
    error_ned_m = [-2.0, -2.0, -2.0]       # P(0) − P_r(0): the paper's initial error
    [uncertainty]                          # the controllers' model factors (paper §4.1)
    inertia_xyz = [1.5, 1.3, 0.7] …
    [[gusts]]                              # "1-cos" gusts in the plant
    axis = "north"; start_s = 8.0; duration_s = 12.0; peak_m_s = 6.0
    [[faults]]                             # sent over MAVLink with their effect time
    time_s = 10.0; rotor = 1; effectiveness = 0.5
    [[sensor_faults]]                      # PX4's failure units and types (docs/sensor-faults.md)
    time_s = 12.0; unit = "gyro"; type = "stuck"   # unit: gyro accel mag baro gps vio; type: ok off
                                           # stuck garbage wrong slow delayed intermittent; instance = 0
    [fc_params]                            # any FC parameter (docs/parameters.md)
    FC_ALLOC = 0
    [plant.sensors.imu]                    # any plant setting (plant_sitl/config.py) but start,
    gyro_noise_rad_s = 0.0                 # clock and log, which the run sets
    control_rate_hz = 500.0                # the control rate = the plant's step (whole µs periods)
    imu_noise_multiple = 0.0               # IMU noise: × the Bebop 2 IMU's datasheet density
    [paper]                                # the paper's values, for the table
    intsmc = { max_ep_after_5p9_m = 0.058 }

A scenario may extend another and say only what differs (`extends = "scenario3"`: a shipped name,
or a path relative to the file). Tables merge key by key, recursively; arrays (gusts, faults,
sensor_faults, controllers) and values replace the base's; `name` is never inherited (it defaults to the file's
stem). `[paper]` goes by controller: the scenario's own entry for a controller replaces the base's,
and the base's entries for controllers the scenario does not fly are dropped (the paper's
numbers belong to the controllers it reported them for); an empty `[paper]` drops them all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl_common.uncertainty import UncertaintyFactors
from sitl_common.config_io import ConfigError, from_dict, load_toml

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
CONTROLLERS = ("intsmc", "ntsmc", "vhg-ntsmc", "indi", "pid")  # built-in; module:Class names a user's


def check_controller(spec: str) -> str:
    """`spec` if it names a controller (a built-in one, or module:Class), else ValueError."""
    from fc.controllers.registry import check_spec

    return check_spec(spec)


@dataclass(frozen=True)
class Fault:
    time_s: float
    rotor: int  # 1..4, 0 = all
    effectiveness: float

    def __post_init__(self) -> None:
        if not (isinstance(self.rotor, int) and 0 <= self.rotor <= 4):
            raise ValueError(f"fault rotor must be 1..4 (0 = all), got {self.rotor}")
        if not (math.isfinite(self.effectiveness) and 0.0 <= self.effectiveness <= 1.0):
            raise ValueError(f"fault effectiveness must be in [0, 1], got {self.effectiveness}")
        if not (math.isfinite(self.time_s) and self.time_s > 0.0):
            raise ValueError(f"fault time must be > 0 s, got {self.time_s}")


@dataclass(frozen=True)
class SensorFault:
    """A sensor fault at a time: MAVLink's failure unit and type by name (plant_sitl/sensors/faults.py)."""

    time_s: float
    unit: str  # gyro, accel, mag, baro, gps, vio
    type: str  # ok, off, stuck, garbage, wrong, slow, delayed, intermittent
    instance: int = 0  # 0 = all, 1 = the one

    def __post_init__(self) -> None:
        from plant_sitl.sensors.faults import TYPE_BY_NAME, UNIT_BY_NAME

        if self.unit not in UNIT_BY_NAME:
            raise ValueError(f"sensor fault unit must be one of {', '.join(UNIT_BY_NAME)}, got {self.unit!r}")
        if self.type not in TYPE_BY_NAME:
            raise ValueError(f"sensor fault type must be one of {', '.join(TYPE_BY_NAME)}, got {self.type!r}")
        if not (isinstance(self.instance, int) and self.instance in (0, 1)):
            raise ValueError(f"sensor fault instance must be 0 (all) or 1, got {self.instance!r}")
        if not (math.isfinite(self.time_s) and self.time_s > 0.0):
            raise ValueError(f"sensor fault time must be > 0 s, got {self.time_s}")

    @property
    def command_params(self) -> tuple[float, float, float, float]:
        """SIM_CMD_SENSOR_FAULT's param1..4: unit, type, instance, effect time."""
        from plant_sitl.sensors.faults import TYPE_BY_NAME, UNIT_BY_NAME

        return float(UNIT_BY_NAME[self.unit]), float(TYPE_BY_NAME[self.type]), float(self.instance), self.time_s


@dataclass(frozen=True)
class Gust:
    axis: str
    start_s: float
    duration_s: float
    peak_m_s: float


@dataclass(frozen=True)
class Initial:
    error_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    duration_s: float
    controllers: tuple[str, ...]
    trajectory: dict[str, Any]
    initial: Initial = field(default_factory=Initial)
    uncertainty: UncertaintyFactors = field(default_factory=UncertaintyFactors)
    gusts: tuple[Gust, ...] = ()
    faults: tuple[Fault, ...] = ()
    sensor_faults: tuple[SensorFault, ...] = ()
    fc_params: dict[str, float] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)  # plant config tables (validated at load)
    paper: dict[str, Any] = field(default_factory=dict)
    paper_section: str = ""
    source: str = ""
    # The FC's control rate and the plant's step, together (the paper: 500 Hz). The period must
    # be a whole number of microseconds (the simulator protocol's clock): 100, 200, 250, 400,
    # 500, 1000 Hz are; 300 Hz is not.
    control_rate_hz: float = 500.0
    # Gyroscope and accelerometer white noise as a multiple of the Bebop 2 IMU's datasheet noise
    # densities, per-sample σ = multiple · density · √rate (plant_sitl/sensors/datasheet.py).
    imu_noise_multiple: float = 0.0
    baselines: tuple[str, ...] = ()  # the comparison controllers (docs/controllers.md), beside `controllers`

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= 3600.0):
            raise ValueError(f"duration_s must be in (0, 3600], got {self.duration_s}")
        rate = self.control_rate_hz
        period_us = 1e6 / rate if isinstance(rate, (int, float)) and rate > 0 else math.nan
        if not (isinstance(rate, (int, float)) and not isinstance(rate, bool) and 50.0 <= rate <= 10_000.0
                and abs(period_us - round(period_us)) < 1e-6):
            raise ValueError(f"control_rate_hz must be in [50, 10000] Hz with a period of whole microseconds "
                             f"(100, 200, 250, 400, 500, 1000 Hz are), got {rate!r}")
        m = self.imu_noise_multiple
        if not (isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m) and 0.0 <= m <= 1000.0):
            raise ValueError(f"imu_noise_multiple must be in [0, 1000], got {m!r}")
        if not self.controllers:
            raise ValueError(f"controllers must name at least one of {', '.join(CONTROLLERS)} or a module:Class")
        for c in (*self.controllers, *self.baselines):
            check_controller(c)
        if "kind" not in self.trajectory:
            raise ValueError("[trajectory] needs kind = spiral | hover | circle | figure8 | waypoints | csv")

    @property
    def control_period_us(self) -> int:
        return round(1e6 / self.control_rate_hz)

    @property
    def control_period_s(self) -> float:
        return self.control_period_us / 1e6


def _scenario_path(name_or_path: str, relative_to: Path | None = None) -> Path:
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    elif relative_to is not None and not path.is_absolute():
        path = relative_to.parent / path
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(f"unknown scenario {name_or_path!r} (shipped: {known}; or give a .toml path)")
    return path


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Tables merged key by key (recursively); anything else in `override` replaces the base's."""
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _resolved_data(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The file's table with its `extends` chain applied (see the module docstring)."""
    if path.resolve() in chain:
        raise ConfigError(f"{path}: extends itself through {' → '.join(p.name for p in chain)}")
    data = load_toml(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends must be a scenario name or a path")
    base = _resolved_data(_scenario_path(parent, path), chain + (path.resolve(),))
    base.pop("name", None)
    base_paper = base.pop("paper", {})
    merged = _merge(base, data)
    controllers = merged.get("controllers", ())
    own_paper = data.get("paper")
    if own_paper == {}:
        merged["paper"] = {}  # an empty [paper]: none of the base's numbers apply
    elif isinstance(base_paper, dict) and isinstance(own_paper or {}, dict):
        inherited = {c: v for c, v in base_paper.items() if c in controllers}
        merged["paper"] = {**inherited, **(own_paper or {})}
    return merged


def scenario_data(name_or_path: str) -> tuple[dict[str, Any], Path]:
    """A scenario's table with its `extends` chain applied, and its file: what `load_scenario`
    builds the Scenario from (a sweep changes this table, then builds each point from it)."""
    path = _scenario_path(name_or_path)
    return _resolved_data(path), path


# Plant settings a scenario may not set: the run writes them (start state, lockstep clock, log).
_PLANT_RESERVED = ("start", "clock", "log")


def scenario_from_data(data: dict[str, Any], path: Path) -> Scenario:
    """The Scenario a (resolved) scenario table describes; `path` for messages and relative paths.
    Every value is checked here, the plant tables against the plant's own configuration."""
    data = dict(data)
    for key in ("trajectory", "fc_params", "paper", "plant"):
        if key in data and not isinstance(data[key], dict):
            raise ConfigError(f"{path}: [{key}] must be a table")
    trajectory = data.pop("trajectory", None)
    fc_params = data.pop("fc_params", {})
    paper = data.pop("paper", {})
    plant = data.pop("plant", {})
    if trajectory is None:
        raise ConfigError(f"{path}: a [trajectory] table is required")
    if "csv" == trajectory.get("kind") and "path" in trajectory:
        trajectory = dict(trajectory, path=str((path.parent / trajectory["path"]).resolve()))
    data.setdefault("name", path.stem)
    data.setdefault("title", data["name"])
    data["source"] = str(path)
    base = from_dict(Scenario, {**data, "trajectory": {"kind": "hover"}}, path.name)
    for name, value in fc_params.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: fc_params.{name} must be a number")
    reserved = [k for k in plant if k in _PLANT_RESERVED]
    if isinstance(plant.get("wind"), dict) and "gusts" in plant["wind"]:
        reserved.append("wind.gusts (use [[gusts]])")
    if reserved:
        raise ConfigError(f"{path}: [plant] may not set {', '.join(reserved)} (the run sets them)")
    if plant:
        from plant_sitl.config import PlantConfig

        from_dict(PlantConfig, plant, f"{path.name} [plant]")  # typos and bad values fail here
    sensors = plant.get("sensors") if isinstance(plant.get("sensors"), dict) else {}
    if sensors.get("latency_s"):  # the plant takes only whole steps of this scenario's rate
        from plant_sitl.sensors.models import _whole_steps

        try:
            _whole_steps(float(sensors["latency_s"]), base.control_period_s, "plant.sensors.latency_s")
        except ValueError as exc:
            raise ConfigError(f"{path}: {exc} (at control_rate_hz = {base.control_rate_hz:g})") from None
    imu = sensors.get("imu", {})
    if base.imu_noise_multiple > 0 and isinstance(imu, dict) and ({"gyro_noise_rad_s", "accel_noise_m_s2"} & set(imu)):
        raise ConfigError(f"{path}: imu_noise_multiple and [plant.sensors.imu] gyro_noise_rad_s / accel_noise_m_s2 "
                          "both set the IMU's noise: give one")
    import dataclasses

    return dataclasses.replace(base, trajectory=trajectory, fc_params=dict(fc_params), plant=plant, paper=paper)


def load_scenario(name_or_path: str) -> Scenario:
    """A shipped scenario by name (ground/scenarios/<name>.toml) or a TOML file by path."""
    data, path = scenario_data(name_or_path)
    return scenario_from_data(data, path)
