"""`ground sweep SPEC.toml --out DIR`: fly a base scenario over axes of variation through the real
stack, one lockstep run per point, and tabulate what survived (docs/sweeps.md).

    base = "scenario3"                 # a shipped scenario or a .toml path (relative to the spec)
    duration_s = 30.0                  # optional: shorten every run
    keep = "all"                       # "all" (logs kept) or "results" (results.json only)
    [axes]                             # name → values; a grid is their product
    controller = ["intsmc", "ntsmc"]
    "faults.0.effectiveness" = [0.2, 0.5, 1.0]     # a dotted path into the scenario's table
    "param.FC_ALLOC" = [0, 1]                      # an FC parameter (docs/parameters.md)
    "gusts.*.peak_m_s" = [0.0, 6.0, 12.0]          # `*`: every gust at once
    "plant.sensors.imu.gyro_noise_rad_s" = [0.0, 0.01]
    "sensor_faults.0.unit, sensor_faults.0.type" = [["gyro", "stuck"], ["vio", "delayed"]]
                                       # linked axes: one value per name, taken together
    [sample]                           # optional: seeded Latin hypercube instead of the grid
    method = "lhs"; points = 20; seed = 1
    [ranges]                           # for lhs: axis = [low, high] (uniform within)
    "gusts.0.peak_m_s" = [0.0, 12.0]
    [bisect]                           # optional: the survival boundary along one axis, for every
    axis = "gusts.0.peak_m_s"          # grid point of the other axes; survival must differ
    low = 0.0                          # between `low` and `high` (both are flown first)
    high = 12.0
    tolerance = 0.5                    # scale = "log": geometric midpoints, tolerance a ratio
                                       # step = 0.002: only multiples of it (whole control steps)
    results = ["sensor_faults.max_ep_after_fault_m"]   # optional: more results.json values as columns
    [table]                            # optional: `ground sweep-table SPEC CSV` writes these columns
    page = "../docs/sensor-faults.md"  # of a results.csv as a Markdown table into the page's block
    block = "sensor-fault table"       # <!-- NAME: begin --> … <!-- NAME: end -->
    columns = ["controller", "crashed", "max_ep_after_fault_m"]
    labels = { max_ep_after_fault_m = "max ‖e_p‖ after the fault (m)" }

Every point is checked before anything flies (unknown axes, typos, values out of range are
refused with the axis and the value named). Each point's run lands in DIR/points/<id>/, where
<id> hashes its whole configuration and the code's source, so re-running a sweep skips finished
points and a code change re-flies them. A failed point (a process crashed, a timeout) is
recorded with its error, retried once, and never stops the sweep. DIR/results.csv has one row per
point: a column per axis (named as in the spec), then status, crashed, crash_time_s, the
metrics of `RESULT_COLUMNS` and the spec's own `results` (each named by its last part), then the
point's id and error; a bisection adds DIR/boundary.csv.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import shutil
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ground.batch import Flight, FlightOutcome, fly_batch
from ground.processes import StackOptions
from ground.scenario import Scenario, check_controller, scenario_data, scenario_from_data
from sitl_common.config_io import ConfigError, load_toml
from sitl_common.numba_cache import source_hash

# results.json values every row carries (dotted paths; the names are results.json's own).
RESULT_COLUMNS = ("outer.max_ep_after_5p9_m", "outer.max_sp_after_2p2_m",
                  "chattering.rotor_cmd_total_variation_rad_s_per_s", "outer.rms_ep_after_5p9_m",
                  "inner.sro_recovery_s")
# results.csv's columns after the axes' (the figures tell axes from results by these).
RESULT_CSV_COLUMNS = ("status", "crashed", "crash_time_s", *(c.rsplit(".", 1)[1] for c in RESULT_COLUMNS),
                      "point", "error")
_SPEC_KEYS = {"base", "duration_s", "keep", "axes", "sample", "ranges", "bisect", "results", "table"}


@dataclass(frozen=True)
class Bisection:
    """Search `axis` between `low` and `high` for where survival changes. Either end may be the
    surviving one (a gust survives low, a gain high); both are flown first. `scale` "linear"
    halves the interval until it is shorter than `tolerance`; "log" takes geometric midpoints
    until high/low ≤ 1 + tolerance (gains, for which a ratio is the natural resolution). `step`
    > 0: the axis takes only multiples of it (a sensor latency in whole control steps), so each
    midpoint is the multiple nearest to it, and an interval one step long is resolved."""

    axis: str
    low: float
    high: float
    tolerance: float
    scale: str = "linear"
    step: float = 0.0

    def __post_init__(self) -> None:
        if self.scale not in ("linear", "log"):
            raise ConfigError(f"[bisect] scale must be \"linear\" or \"log\", got {self.scale!r}")
        if not (self.low < self.high and self.tolerance > 0) or (self.scale == "log" and self.low <= 0):
            raise ConfigError("[bisect] needs low < high, tolerance > 0 (and low > 0 on a log scale)")
        if not (math.isfinite(self.step) and self.step >= 0):
            raise ConfigError(f"[bisect] step must be a positive number (or absent), got {self.step!r}")

    def midpoint(self, a: float, b: float) -> float:
        middle = math.sqrt(a * b) if self.scale == "log" else (a + b) / 2
        if self.step > 0:  # the nearest multiple strictly inside (a, b): resolved() says one exists
            lo, hi = min(a, b), max(a, b)
            k = min(max(round(middle / self.step), math.floor(lo / self.step + 1e-9) + 1),
                    math.ceil(hi / self.step - 1e-9) - 1)
            middle = round(k * self.step, 12)
        return middle

    def resolved(self, a: float, b: float) -> bool:
        lo, hi = min(a, b), max(a, b)
        if self.step > 0 and hi - lo <= self.step * (1 + 1e-9):
            return True
        return hi / lo <= 1 + self.tolerance if self.scale == "log" else hi - lo <= self.tolerance


def axis_group(key: str) -> tuple[str, ...]:
    """The axes an [axes] key names: one, or several linked ones ("a, b": each value is a list of
    one value per name, and the names vary together, as in pytest's parametrize)."""
    return tuple(name.strip() for name in key.split(","))


@dataclass(frozen=True)
class TableSpec:
    """[table]: which columns of a results.csv `ground sweep-table` writes as a Markdown table,
    into which page, between `<!-- BLOCK: begin -->` and `<!-- BLOCK: end -->`."""

    page: Path
    block: str
    columns: tuple[str, ...]
    labels: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SweepSpec:
    base: str
    axes: dict[str, tuple[Any, ...]] = field(default_factory=dict)  # a linked key's values: tuples
    duration_s: float | None = None
    keep_logs: bool = True
    method: str = "grid"  # grid | lhs
    points: int = 0  # lhs
    seed: int = 0  # lhs
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)  # lhs
    bisect: Bisection | None = None
    results: tuple[str, ...] = ()  # results.json paths tabulated besides RESULT_COLUMNS
    table: TableSpec | None = None
    source: Path | None = None

    @property
    def axis_names(self) -> tuple[str, ...]:
        names = [n for key in self.axes for n in axis_group(key)]
        names += [a for a in self.ranges if a not in names]
        if self.bisect is not None and self.bisect.axis not in names:
            names.append(self.bisect.axis)
        return tuple(names)


@dataclass(frozen=True)
class Point:
    """One configuration of the sweep: the axes' values and the run they describe."""

    values: tuple[tuple[str, Any], ...]  # (axis, value) in the spec's axis order
    scenario: Scenario
    controller: str
    params: dict[str, float]
    duration_s: float | None
    key: str  # the hash of the configuration and the code

    def value(self, axis: str) -> Any:
        return dict(self.values)[axis]


@dataclass
class PointResult:
    point: Point
    status: str  # ok | failed
    results: dict | None = None
    error: str | None = None
    attempts: int = 0
    reused: bool = False

    @property
    def survived(self) -> bool:
        return self.status == "ok" and self.results is not None and not self.results.get("crashed")


# ---------------------------------------------------------------------------- the spec
def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep file (ConfigError naming what is wrong)."""
    data = load_toml(path)
    unknown = sorted(set(data) - _SPEC_KEYS)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_SPEC_KEYS))}")
    if not isinstance(data.get("base"), str):
        raise ConfigError(f"{path}: `base` must name the scenario to vary (a shipped name or a .toml path)")
    base = data["base"]
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str((path.parent / base).resolve())
    axes = data.get("axes", {})
    if not isinstance(axes, dict):
        raise ConfigError(f"{path}: [axes] must be a table of axis = [values]")
    named: list[str] = []
    for name, values in axes.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: axis {name!r} needs a non-empty list of values")
        names = axis_group(name)
        if not all(names):
            raise ConfigError(f"{path}: axis {name!r} has an empty name (linked axes are \"a, b\")")
        if len(names) > 1:
            for v in values:
                if not (isinstance(v, list) and len(v) == len(names)):
                    raise ConfigError(f"{path}: linked axes {name!r}: each value must be a list of {len(names)} "
                                      f"(one per name, in order), got {v!r}")
        named += names
    twice = sorted({n for n in named if named.count(n) > 1})
    if twice:
        raise ConfigError(f"{path}: axis {', '.join(map(repr, twice))} is listed more than once in [axes]")
    keep = data.get("keep", "all")
    if keep not in ("all", "results"):
        raise ConfigError(f"{path}: keep must be \"all\" or \"results\", got {keep!r}")
    duration = data.get("duration_s")
    if duration is not None and not (isinstance(duration, (int, float)) and 0 < duration <= 3600):
        raise ConfigError(f"{path}: duration_s must be in (0, 3600] s, got {duration!r}")
    sample = data.get("sample", {})
    method = sample.get("method", "grid")
    if set(sample) - {"method", "points", "seed"} or method not in ("grid", "lhs"):
        raise ConfigError(f"{path}: [sample] takes method = \"grid\" | \"lhs\", points, seed")
    ranges = {}
    for name, bounds in data.get("ranges", {}).items():
        if not (isinstance(bounds, list) and len(bounds) == 2 and all(isinstance(b, (int, float)) for b in bounds)
                and bounds[0] < bounds[1]):
            raise ConfigError(f"{path}: range {name!r} must be [low, high] with low < high")
        ranges[name] = (float(bounds[0]), float(bounds[1]))
    if method == "lhs":
        points = sample.get("points")
        if not (isinstance(points, int) and points >= 1) or not ranges:
            raise ConfigError(f"{path}: a Latin hypercube needs [sample] points ≥ 1 and at least one [ranges] axis")
    elif ranges:
        raise ConfigError(f"{path}: [ranges] is for method = \"lhs\"; a grid lists its values in [axes]")
    bisect = None
    if "bisect" in data:
        b = data["bisect"]
        if set(b) - {"axis", "low", "high", "tolerance", "scale", "step"} or not isinstance(b.get("axis"), str):
            raise ConfigError(f"{path}: [bisect] takes axis, low, high, tolerance, scale, step")
        try:
            bisect = Bisection(b["axis"], float(b["low"]), float(b["high"]), float(b["tolerance"]),
                               str(b.get("scale", "linear")), float(b.get("step", 0.0)))
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"{path}: [bisect] needs numbers low, high and tolerance") from None
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        if bisect.axis in named or bisect.axis in ranges:
            raise ConfigError(f"{path}: the bisection axis {bisect.axis!r} may not also be listed in [axes]")
    if not axes and not ranges and bisect is None:
        raise ConfigError(f"{path}: nothing to vary: give [axes], [ranges] or [bisect]")
    axis_names = [*named, *(a for a in ranges if a not in named), *([bisect.axis] if bisect else [])]
    results = _load_results(path, data.get("results", []), axis_names)
    table = _load_table(path, data["table"], [*axis_names, *result_csv_columns(results)]) if "table" in data else None
    return SweepSpec(base=base, axes={k: tuple(tuple(x) if len(axis_group(k)) > 1 else x for x in v)
                                      for k, v in axes.items()},
                     duration_s=duration, keep_logs=keep == "all", method=method, points=int(sample.get("points", 0)),
                     seed=int(sample.get("seed", 0)), ranges=ranges, bisect=bisect, results=results, table=table,
                     source=path)


def result_csv_columns(results: Sequence[str] = ()) -> tuple[str, ...]:
    """results.csv's columns after the axes', with a spec's own `results` before the point's id."""
    return (*RESULT_CSV_COLUMNS[:-2], *(r.rsplit(".", 1)[-1] for r in results), *RESULT_CSV_COLUMNS[-2:])


def _load_results(path: Path, results: Any, axis_names: Sequence[str]) -> tuple[str, ...]:
    if not (isinstance(results, list) and all(isinstance(r, str) and r and all(r.split(".")) for r in results)):
        raise ConfigError(f"{path}: results must be a list of dotted paths into results.json (\"outer.max_sp_m\")")
    names = [r.rsplit(".", 1)[-1] for r in results]
    taken = set(RESULT_CSV_COLUMNS) | set(axis_names)
    for r, n in zip(results, names):
        if n in taken or names.count(n) > 1:
            raise ConfigError(f"{path}: results {r!r}: its column {n!r} is already a column of results.csv")
    return tuple(results)


def _load_table(path: Path, table: Any, columns: Sequence[str]) -> TableSpec:
    if not isinstance(table, dict) or set(table) - {"page", "block", "columns", "labels"}:
        raise ConfigError(f"{path}: [table] takes page, block, columns and labels")
    page, block, cols, labels = (table.get(k) for k in ("page", "block", "columns", "labels"))
    labels = {} if labels is None else labels
    if not (isinstance(page, str) and isinstance(block, str) and block and "-->" not in block):
        raise ConfigError(f"{path}: [table] needs page (a path, relative to the sweep file) and block (a name)")
    if not (isinstance(cols, list) and cols and all(isinstance(c, str) for c in cols)):
        raise ConfigError(f"{path}: [table] columns must be a list of results.csv columns")
    unknown = [c for c in [*cols, *labels] if c not in columns]
    if unknown:
        raise ConfigError(f"{path}: [table] {', '.join(map(repr, unknown))}: not a column of this sweep's results.csv "
                          f"({', '.join(columns)})")
    if not all(isinstance(v, str) for v in labels.values()):
        raise ConfigError(f"{path}: [table] labels must be column = \"label\"")
    page_path = Path(page) if Path(page).is_absolute() else (path.parent / page).resolve()
    return TableSpec(page_path, block, tuple(cols), dict(labels))


def grid(axes: dict[str, Sequence[Any]]) -> list[tuple[tuple[str, Any], ...]]:
    """Every combination of the axes' values (the first axis varies slowest); linked axes
    (`axis_group`) contribute their values together."""
    groups = [(axis_group(key), [tuple(v) if len(axis_group(key)) > 1 else (v,) for v in values])
              for key, values in axes.items()]
    return [tuple(pair for (names, _), chosen in zip(groups, combo) for pair in zip(names, chosen))
            for combo in itertools.product(*(values for _, values in groups))]


def latin_hypercube(ranges: dict[str, tuple[float, float]], points: int, seed: int) -> list[dict[str, float]]:
    """`points` samples, each axis's range cut into `points` equal strata with one sample in
    each, the strata paired at random (McKay et al. 1979); seeded, so a spec gives the same
    points on every machine."""
    rng = np.random.default_rng(seed)
    out: list[dict[str, float]] = [{} for _ in range(points)]
    for name, (low, high) in ranges.items():
        strata = (rng.permutation(points) + rng.random(points)) / points
        for i, u in enumerate(strata.tolist()):
            out[i][name] = low + u * (high - low)
    return out


# ---------------------------------------------------------------------------- points
def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set `a.b.0.c` in the scenario table in place: tables may gain keys (the scenario check
    then refuses unknown ones), arrays are indexed and must have the entry; `*` in place of an
    index sets that field in every entry (`gusts.*.peak_m_s`: all gusts at once)."""
    parts = dotted.split(".")

    def walk(node: Any, i: int) -> None:
        part, last = parts[i], i == len(parts) - 1
        if isinstance(node, list):
            if part == "*":
                if not node:
                    raise ConfigError(f"axis {dotted!r}: {'.'.join(parts[:i])} is empty")
                indices = range(len(node))
            elif part.isdigit() and int(part) < len(node):
                indices = [int(part)]
            else:
                raise ConfigError(f"axis {dotted!r}: {'.'.join(parts[:i]) or 'the scenario'} has {len(node)} "
                                  f"entries (indices 0..{len(node) - 1}), not {part!r}")
            for k in indices:
                if last:
                    node[k] = value
                else:
                    walk(node[k], i + 1)
        elif isinstance(node, dict):
            if last:
                node[part] = value
            elif part not in node and (parts[i + 1].isdigit() or parts[i + 1] == "*"):
                raise ConfigError(f"axis {dotted!r}: the base scenario has no {'.'.join(parts[:i + 1])} entries "
                                  f"to index (give it one, e.g. a [[{part}]] table, to vary it)")
            else:
                walk(node.setdefault(part, {}), i + 1)
        else:
            raise ConfigError(f"axis {dotted!r}: {'.'.join(parts[:i])} is a value, not a table or an array")

    walk(data, 0)


def code_identity() -> str:
    """A hash of the product's source (every .py and .toml of the four packages): a point flown by
    other code is another point."""
    return source_hash((".py", ".toml"))


def _param_spec(name: str, controller: str | None = None):
    """The FC parameter `name`: a built-in one, a built-in controller's, or (with `controller` a
    module:Class) that controller's own."""
    from fc.controllers.registry import is_user_spec, parameter_table, resolve

    user = None
    if controller is not None and is_user_spec(controller):
        try:
            user = resolve(controller).cls
        except ValueError as exc:
            raise ConfigError(f"axis 'controller': {exc}") from None
    table = parameter_table(user)
    for spec in table:
        if spec.name == name:
            return spec
    close = sorted(s.name for s in table if s.name[:3] == name[:3])[:8]
    raise ConfigError(f"axis 'param.{name}': no such FC parameter" + (f" (similar: {', '.join(close)})" if close else ""))


def make_point(spec: SweepSpec, base: dict[str, Any], base_path: Path, values: tuple[tuple[str, Any], ...],
               code: str) -> Point:
    """The run of one combination of axis values, checked as `ground scenario` would check it."""
    data = copy.deepcopy(base)
    params: dict[str, float] = {}
    controller: str | None = None
    for axis, value in values:
        if axis == "controller":
            try:
                controller = check_controller(value) if isinstance(value, str) else check_controller(repr(value))
            except ValueError as exc:
                raise ConfigError(f"axis 'controller': {exc}") from None
    for axis, value in values:
        if axis == "controller":
            continue
        elif axis.startswith("param."):
            from fc.params.spec import ParamValueError

            name = axis.removeprefix("param.")
            try:
                params[name] = float(_param_spec(name, controller).coerce(value))
            except ParamValueError as exc:
                raise ConfigError(f"axis {axis!r} = {value!r}: {exc}") from None
        else:
            _set_path(data, axis, value)
    try:
        scenario = scenario_from_data(data, base_path)
    except (ConfigError, ValueError) as exc:
        shown = ", ".join(f"{a} = {v!r}" for a, v in values)
        raise ConfigError(f"point ({shown}): {exc}") from None
    if controller is None:
        if len(scenario.controllers) != 1:
            raise ConfigError(f"the base scenario flies {', '.join(scenario.controllers)}: add a `controller` axis")
        controller = scenario.controllers[0]
    if spec.duration_s is not None and spec.duration_s > scenario.duration_s:
        raise ConfigError(f"duration_s = {spec.duration_s:g} s is longer than the scenario's {scenario.duration_s:g} s")
    identity = {"scenario": {k: v for k, v in dataclasses.asdict(scenario).items() if k not in ("source", "name", "title")},
                "controller": controller, "params": params, "duration_s": spec.duration_s, "code": code}
    key = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return Point(values, scenario, controller, params, spec.duration_s, key)


def plan_points(spec: SweepSpec) -> list[Point]:
    """The points of a grid or Latin-hypercube sweep (for a bisection: its first round, see
    `run_sweep`), every one checked."""
    base, base_path = scenario_data(spec.base)
    code = code_identity()
    combos = grid(spec.axes) if spec.axes else [()]
    if spec.method == "lhs":
        samples = latin_hypercube(spec.ranges, spec.points, spec.seed)
        combos = [c + tuple(s.items()) for c in combos for s in samples]
    if spec.bisect is not None:
        b = spec.bisect
        combos = [c + ((b.axis, x),) for c in combos for x in (b.low, b.high)]
    return [make_point(spec, base, base_path, combo, code) for combo in combos]


# ---------------------------------------------------------------------------- running
def _point_dir(out_dir: Path, point: Point) -> Path:
    return out_dir / "points" / point.key


def _finished(out_dir: Path, point: Point) -> PointResult | None:
    d = _point_dir(out_dir, point)
    try:
        meta = json.loads((d / "point.json").read_text())
        if meta.get("status") == "ok":
            return PointResult(point, "ok", json.loads((d / "results.json").read_text()), attempts=meta["attempts"],
                               reused=True)
    except (OSError, ValueError, KeyError):
        pass
    return None


def _record(out_dir: Path, result: PointResult, keep_logs: bool) -> None:
    d = _point_dir(out_dir, result.point)
    d.mkdir(parents=True, exist_ok=True)
    if result.status == "ok" and not (d / "results.json").exists():
        # Flown on a node that does not share this directory (a Ray cluster without shared
        # storage): its results came back with the task; the same text write_results writes.
        (d / "results.json").write_text(json.dumps(result.results, indent=2, sort_keys=True))
    if not keep_logs and result.status == "ok":
        for path in d.iterdir():
            if path.suffix in (".mcap", ".port", ".ports") or path.name == "plant.toml":
                path.unlink()
    (d / "point.json").write_text(json.dumps({
        "values": dict(result.point.values), "controller": result.point.controller, "params": result.point.params,
        "status": result.status, "error": result.error, "attempts": result.attempts, "key": result.point.key,
    }, indent=2, default=str))


# Where flights fly: given the flights, how many at once, the stacks' options and the callback
# each landed flight is reported to (from any thread), returns once every flight has landed.
Backend = Callable[[list[Flight], int, StackOptions, Callable[[FlightOutcome], None]], None]


def local_backend(flights: list[Flight], jobs: int, options: StackOptions,
                  on_done: Callable[[FlightOutcome], None]) -> None:
    """The default: `jobs` stacks side by side on this machine (ground.batch.fly_batch)."""
    fly_batch(flights, jobs=jobs, figures=False, options=options, on_done=on_done)


def fly_points(points: list[Point], out_dir: Path, *, workers: int, options: StackOptions, keep_logs: bool,
               report: Callable[[PointResult], None] | None = None,
               backend: Backend = local_backend) -> list[PointResult]:
    """Fly the points not already finished in out_dir (a failed one once more), recording each as
    it lands; returns the results in the points' order."""
    results: dict[str, PointResult] = {}
    todo = []
    for p in points:
        done = _finished(out_dir, p)
        if done is not None:
            results[p.key] = done
            if report is not None:
                report(done)
        elif p.key not in {q.key for q in todo}:
            todo.append(p)
    lock = threading.Lock()
    for attempt in (1, 2):
        if not todo:
            break
        by_dir = {_point_dir(out_dir, p): p for p in todo}
        for d in by_dir:
            if d.exists():
                shutil.rmtree(d)  # a failed attempt's leftovers

        def landed(outcome: FlightOutcome, attempt: int = attempt) -> None:
            p = by_dir[outcome.flight.run_dir]
            ok = outcome.error is None
            r = PointResult(p, "ok" if ok else "failed", outcome.results, outcome.error, attempt)
            if ok or attempt == 2:
                _record(out_dir, r, keep_logs)
            with lock:
                results[p.key] = r
                if report is not None and (ok or attempt == 2):
                    report(r)

        flights = [Flight(p.scenario, p.controller, d, p.duration_s, p.params) for d, p in by_dir.items()]
        backend(flights, max(1, min(workers, len(flights))), options, landed)
        todo = [p for p in todo if results[p.key].status != "ok"]
    return [results[p.key] for p in points]


@dataclass
class SweepResult:
    rows: list[PointResult]
    boundaries: list[dict[str, Any]] = field(default_factory=list)


def run_sweep(spec: SweepSpec, out_dir: Path, *, workers: int, options: StackOptions = StackOptions(),
              report: Callable[[PointResult], None] | None = None,
              planned: Callable[[int], None] | None = None, backend: Backend = local_backend) -> SweepResult:
    """Plan, check and fly the sweep; write results.csv (and boundary.csv for a bisection).
    `report(result)` hears of every point as it lands, `planned(n)` of each bisection round's
    n further points before they fly; `backend` flies them (local_backend, or
    ground.ray_backend.RayBackend)."""
    points = plan_points(spec)  # raises before anything flies
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "spec.json").write_text(json.dumps(dataclasses.asdict(spec), indent=2, default=str))
    fly = lambda ps: fly_points(ps, out_dir, workers=workers, options=options, keep_logs=spec.keep_logs,  # noqa: E731
                                report=report, backend=backend)
    rows = fly(points)
    boundaries: list[dict[str, Any]] = []
    if spec.bisect is not None:
        rows, boundaries = _bisect(spec, rows, fly, planned)
    _write_csv(out_dir / "results.csv", spec.axis_names, rows, spec.results)
    if boundaries:
        names = [n for n in spec.axis_names if n != spec.bisect.axis]
        with open(out_dir / "boundary.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=names + ["last_survived", "first_crashed", "note"])
            w.writeheader()
            w.writerows(boundaries)
    return SweepResult(rows, boundaries)


def _bisect(spec: SweepSpec, first: list[PointResult], fly,
            planned: Callable[[int], None] | None) -> tuple[list[PointResult], list[dict[str, Any]]]:
    """For each combination of the other axes: from the two ends, narrow [survived, crashed]
    by midpoints until `Bisection.resolved`, one round of points (one per combination) at a time."""
    b = spec.bisect
    base, base_path = scenario_data(spec.base)
    code = code_identity()
    rows = list(first)
    lines: dict[tuple, dict[str, Any]] = {}
    for r in first:
        others = tuple((a, v) for a, v in r.point.values if a != b.axis)
        line = lines.setdefault(others, {"others": others, "ends": {}, "note": ""})
        line["ends"][r.point.value(b.axis)] = r
    for line in lines.values():
        low, high = line["ends"][b.low], line["ends"][b.high]
        line["survived"] = line["crashed"] = None
        failed = [r for r in (low, high) if r.status != "ok"]
        if failed:
            line["note"] = f"failed at {failed[0].point.value(b.axis):g}: {failed[0].error}"
        elif low.survived == high.survived:
            line["note"] = f"{'survives' if low.survived else 'crashes'} at both ends"
        else:
            line["survived"], line["crashed"] = (b.low, b.high) if low.survived else (b.high, b.low)
    while True:
        active = [ln for ln in lines.values() if not ln["note"] and not b.resolved(ln["survived"], ln["crashed"])]
        if not active:
            break
        points = [make_point(spec, base, base_path, ln["others"] + ((b.axis, b.midpoint(ln["survived"], ln["crashed"])),),
                             code) for ln in active]
        if planned is not None:
            planned(len(points))
        results = fly(points)
        rows += results
        for ln, r in zip(active, results):
            x = r.point.value(b.axis)
            if r.status != "ok":
                ln["note"] = f"failed at {x:g}: {r.error}"
            elif r.survived:
                ln["survived"] = x
            else:
                ln["crashed"] = x
    boundaries = []
    for ln in lines.values():
        row = {a: v for a, v in ln["others"]}
        row.update(last_survived=ln["survived"], first_crashed=ln["crashed"], note=ln["note"])
        boundaries.append(row)
    return rows, boundaries


def _lookup(results: dict | None, dotted: str) -> Any:
    node: Any = results
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _table(axes: Sequence[str], rows: list[PointResult], extra: Sequence[str] = ()) -> list[list[Any]]:
    """results.csv's rows as values (None where a cell is empty), in its columns' order."""
    table = []
    for r in rows:
        values = dict(r.point.values)
        res = r.results or {}
        table.append([*(values.get(a) for a in axes), r.status, None if r.status != "ok" else bool(res.get("crashed")),
                      res.get("crash_time_s"), *(_lookup(res, c) for c in (*RESULT_COLUMNS, *extra)), r.point.key,
                      r.error])
    return table


def _write_csv(path: Path, axes: Sequence[str], rows: list[PointResult], extra: Sequence[str] = ()) -> None:
    """results.csv, and beside it results.parquet when pyarrow is installed (the `sweep` extra):
    the same table with its types kept (numbers as numbers, crashed as a boolean)."""
    header = [*axes, *result_csv_columns(extra)]
    table = _table(axes, rows, extra)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in table:
            w.writerow(["" if v is None else str(v).lower() if isinstance(v, bool) else v for v in row])
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    kinds = {"status": pa.string(), "crashed": pa.bool_(), "point": pa.string(), "error": pa.string(),
             "crash_time_s": pa.float64(), **{c.rsplit(".", 1)[1]: pa.float64() for c in RESULT_COLUMNS}}
    columns = {}
    for i, name in enumerate(header):
        cells = [row[i] for row in table]
        try:
            columns[name] = pa.array(cells, type=kinds.get(name) if i >= len(axes) else None)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # an axis of mixed kinds (numbers and names): as text
            columns[name] = pa.array([None if c is None else str(c) for c in cells])
    pq.write_table(pa.table(columns), path.with_suffix(".parquet"))


class SweepProgress:
    """One line per landed point: how far, how fast, how long still (ETA from the rate so far)."""

    def __init__(self, total: int, out=print) -> None:
        self.total, self.done, self.flown = total, 0, 0
        self.start = time.monotonic()
        self.out = out

    def add(self, n: int) -> None:
        """n more points planned (a bisection's next round)."""
        self.total += n

    def __call__(self, r: PointResult) -> None:
        self.done += 1
        self.flown += not r.reused
        elapsed = time.monotonic() - self.start
        rate = 60.0 * self.flown / elapsed if elapsed > 0 and self.flown else math.nan
        left = self.total - self.done
        eta = f"{left / rate:.1f} min" if math.isfinite(rate) and rate > 0 and left > 0 else "—"
        speed = f"{rate:.1f} flights/min" if math.isfinite(rate) else "— flights/min"
        shown = ", ".join(f"{a}={v}" for a, v in r.point.values)
        if r.status != "ok":
            what = f"FAILED ({r.error})"
        elif r.results.get("crashed"):
            what = f"crashed at {r.results['crash_time_s']:.2f} s"
        else:
            what = "flew"
        tag = " (done before)" if r.reused else ""
        self.out(f"[{self.done}/{self.total}] {shown}: {what}{tag} · {speed} · ETA {eta}")
