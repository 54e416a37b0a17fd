"""`ground sweep`: every point a real lockstep run, checked before anything flies, resumable."""

from __future__ import annotations

import csv
import importlib.util
import subprocess
import sys

import numpy as np
import pytest

from ground.sweep import (Bisection, PointResult, SweepSpec, _bisect, _write_csv, latin_hypercube, load_spec,
                          plan_points)
from tests.support.processes import REPO

TINY = REPO / "tests" / "sweeps" / "tiny.toml"


def ground(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.timeout(360)  # (8 processes' start-ups and 4 flights on a loaded 2-core machine)
def test_a_sweep_flies_every_point_tabulates_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    first = ground("sweep", str(TINY), "--out", str(out), "--spin", "0")
    assert first.returncode == 0, first.stderr + first.stdout
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["controller"], r["faults.0.effectiveness"]) for r in rows] == [
        ("intsmc", "0.5"), ("intsmc", "1.0"), ("ntsmc", "0.5"), ("ntsmc", "1.0")]
    # Half a rotor lost 0.5 s before the end, at 2.5 m: both laws keep the vehicle in the air.
    assert all(r["status"] == "ok" and r["crashed"] == "false" for r in rows)
    # Beside it, the same table with its types (when pyarrow is installed: the `sweep` extra).
    if importlib.util.find_spec("pyarrow") is not None:
        import pyarrow.parquet as pq

        table = pq.read_table(out / "results.parquet").to_pylist()
        assert [t["point"] for t in table] == [r["point"] for r in rows]
        assert [t["crashed"] for t in table] == [False] * 4
        assert [t["faults.0.effectiveness"] for t in table] == [0.5, 1.0, 0.5, 1.0]
        assert [t["rotor_cmd_total_variation_rad_s_per_s"] for t in table] == [
            float(r["rotor_cmd_total_variation_rad_s_per_s"]) for r in rows]
    # keep = "results": the logs are gone, the results and the point's description stay.
    for r in rows:
        point = out / "points" / r["point"]
        assert (point / "results.json").exists() and (point / "point.json").exists()
        assert not list(point.glob("*.mcap"))
    # The same sweep again: nothing flies, the table is the same.
    again = ground("sweep", str(TINY), "--out", str(out), "--spin", "0", timeout=60.0)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("(done before)") == 4
    with open(out / "results.csv") as f:
        assert list(csv.DictReader(f)) == rows


@pytest.mark.parametrize("axes, message", [
    ('"faults.0.effectivness" = [0.5]', "unknown key"),
    ('"faults.0.effectiveness" = [1.5]', "effectiveness must be in"),
    ('"faults.3.effectiveness" = [0.5]', "has 1 entries"),
    ('"param.FC_ALOC" = [1]', "no such FC parameter"),
    ('"param.FC_ALLOC" = [7]', "param.FC_ALLOC"),
    ('controller = ["lqr"]', "unknown controller 'lqr'"),
    ('"plant.sensors.imu.no_such_setting" = [1.0]', "unknown key"),
    ('"plant.clock.spin_s" = [0.1]', "may not set clock"),
    ('"sensor_faults.0.type" = ["stuck"]', "has no sensor_faults entries"),
    ('"faults.0.rotor, faults.0.effectiveness" = [[1]]', "each value must be a list of 2"),
    ('"faults.0.rotor, faults.0.effectiveness" = [[2, 1.5]]', "effectiveness must be in"),
    ('"faults.0.rotor, faults.0.rotor" = [[2, 3]]', "listed more than once"),
])
def test_a_bad_axis_is_refused_before_anything_flies(tmp_path, axes, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(f'base = "{REPO / "tests" / "scenarios" / "short_s3.toml"}"\n[axes]\n{axes}\n')
    result = ground("sweep", str(spec), "--out", str(tmp_path / "out"), timeout=60.0)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert not (tmp_path / "out").exists()


def test_unknown_spec_keys_are_refused(tmp_path):
    spec = tmp_path / "typo.toml"
    spec.write_text('base = "scenario3"\nduraton_s = 3.0\n[axes]\ncontroller = ["intsmc"]\n')
    result = ground("sweep", str(spec), "--out", str(tmp_path / "out"), timeout=60.0)
    assert result.returncode == 2 and "unknown key(s) duraton_s" in result.stderr


def test_latin_hypercube_puts_one_sample_in_every_stratum():
    samples = latin_hypercube({"a": (0.0, 12.0), "b": (0.2, 1.0)}, 20, seed=4)
    for name, (low, high) in (("a", (0.0, 12.0)), ("b", (0.2, 1.0))):
        strata = sorted(int((s[name] - low) / (high - low) * 20) for s in samples)
        assert strata == list(range(20))
    assert samples == latin_hypercube({"a": (0.0, 12.0), "b": (0.2, 1.0)}, 20, seed=4)  # seeded


def test_bisection_brackets_the_boundary_within_its_tolerance():
    # The search alone, against a known boundary (survive iff peak < 4.3 m/s for INTSMC, < 2.2
    # for NTSMC), with the real points but a stand-in for flying them.
    spec = SweepSpec(base=str(REPO / "tests" / "scenarios" / "short_s3.toml"), axes={"controller": ("intsmc", "ntsmc")},
                     bisect=Bisection("gusts.0.peak_m_s", 0.0, 12.0, 0.25))
    boundary = {"intsmc": 4.3, "ntsmc": 2.2}
    flown = []

    def fly(points):
        flown.extend(points)
        return [PointResult(p, "ok", {"crashed": not p.value("gusts.0.peak_m_s") < boundary[p.controller]})
                for p in points]

    rows, lines = _bisect(spec, fly(plan_points(spec)), fly, None)
    assert len(rows) == len(flown)
    for line in lines:
        b = boundary[line["controller"]]
        assert line["last_survived"] < b <= line["first_crashed"]
        assert line["first_crashed"] - line["last_survived"] <= 0.25
    assert len(flown) == 2 * (2 + int(np.ceil(np.log2(12.0 / 0.25))))  # ends, then halvings


def test_shipped_sweep_files_plan(tmp_path):
    for path in sorted((REPO / "sweeps").glob("*.toml")):
        assert plan_points(load_spec(path)), path


def test_a_stepped_bisection_flies_only_multiples_of_its_step():
    """A latency is a whole number of control steps: midpoints snap to the nearest multiple
    strictly inside the interval, and an interval one step long is resolved."""
    b = Bisection("plant.sensors.latency_s", 0.0, 0.02, 0.001, step=0.002)
    assert b.midpoint(0.01, 0.02) == 0.016 and b.midpoint(0.0, 0.02) == 0.01 and b.midpoint(0.014, 0.018) == 0.016
    assert b.resolved(0.014, 0.016) and not b.resolved(0.014, 0.018)


def test_linked_axes_vary_together_and_a_sensor_fault_is_an_axis(tmp_path):
    """A sensor fault's unit and type are one axis of pairs (docs/sweeps.md), each checked by
    the scenario like any other value, before anything flies."""
    spec_path = tmp_path / "linked.toml"
    spec_path.write_text(f'base = "{REPO / "tests" / "scenarios" / "short_gyro_fault.toml"}"\n[axes]\n'
                         '"sensor_faults.0.unit, sensor_faults.0.type" = [["gyro", "stuck"], ["vio", "delayed"]]\n'
                         'controller = ["intsmc", "ntsmc"]\n')
    spec = load_spec(spec_path)
    assert spec.axis_names == ("sensor_faults.0.unit", "sensor_faults.0.type", "controller")
    points = plan_points(spec)
    assert [(p.scenario.sensor_faults[0].unit, p.scenario.sensor_faults[0].type, p.controller) for p in points] == [
        ("gyro", "stuck", "intsmc"), ("gyro", "stuck", "ntsmc"), ("vio", "delayed", "intsmc"), ("vio", "delayed", "ntsmc")]
    assert all(p.scenario.sensor_faults[1].type == "ok" for p in points)  # the base's other entry stays
    assert len({p.key for p in points}) == 4
    spec_path.write_text(spec_path.read_text().replace('"delayed"', '"late"'))
    with pytest.raises(ValueError, match="sensor fault type must be one of"):
        plan_points(load_spec(spec_path))


def test_sweep_table_writes_exactly_the_rows_of_the_results_it_is_given(tmp_path):
    """`ground sweep-table`: the [table] columns of a results.csv (with the spec's own results
    columns), one Markdown row per CSV row in its order, between the page's markers; the rest
    of the page is kept byte for byte."""
    from ground.report import block_markers, sweep_table

    page = tmp_path / "page.md"
    begin, end = block_markers("flights")
    page.write_text(f"# Title\n\nbefore | text\n{begin}\nstale\n{end}\nafter\n")
    spec_path = tmp_path / "table.toml"
    spec_path.write_text(f'base = "{REPO / "tests" / "scenarios" / "short_gyro_fault.toml"}"\n'
                         'results = ["sensor_faults.max_ep_after_fault_m", "sensor_faults.flagged"]\n[axes]\n'
                         '"sensor_faults.0.unit, sensor_faults.0.type" = [["gyro", "stuck"], ["vio", "delayed"]]\n'
                         'controller = ["intsmc", "ntsmc"]\n[table]\npage = "page.md"\nblock = "flights"\n'
                         'columns = ["sensor_faults.0.type", "controller", "crash_time_s", "max_ep_after_fault_m", "flagged"]\n'
                         'labels = { crash_time_s = "lost at (s)" }\n')
    spec = load_spec(spec_path)
    points = plan_points(spec)
    made = [{"crashed": i == 1, "crash_time_s": 11.232 if i == 1 else None,
             "sensor_faults": {"max_ep_after_fault_m": (0.0009, 1.0, 96.234, 1.6171592e8)[i],
                               "flagged": "Gyro #0 fail: STALE" if i < 2 else None}}
            for i in range(len(points))]
    _write_csv(tmp_path / "results.csv", spec.axis_names, [PointResult(p, "ok", r) for p, r in zip(points, made)],
               spec.results)
    assert sweep_table(spec_path, tmp_path / "results.csv") == page
    assert page.read_text() == (
        f"# Title\n\nbefore | text\n{begin}\n"
        "| sensor_faults.0.type | controller | lost at (s) | max_ep_after_fault_m | flagged |\n|---|---|---|---|---|\n"
        "| stuck | intsmc | — | 0.0009 | Gyro #0 fail: STALE |\n| stuck | ntsmc | 11.23 | 1.00 | Gyro #0 fail: STALE |\n"
        "| delayed | intsmc | — | 96.23 | — |\n| delayed | ntsmc | — | 1.62e8 | — |\n"
        f"{end}\nafter\n")
    spec_path.write_text(spec_path.read_text().replace('"flagged"]', '"flaged"]'))
    with pytest.raises(ValueError, match="'flaged': not a column"):
        load_spec(spec_path)


def test_the_sensor_fault_table_in_the_docs_is_the_committed_results():
    """docs/sensor-faults.md's table is what `ground sweep-table` makes of the study's results
    (docs/envelope/sensor_faults.csv): regenerate it with the command the page gives."""
    from ground.report import block_markers, csv_markdown

    spec = load_spec(REPO / "sweeps" / "sensor_faults.toml")
    begin, end = block_markers(spec.table.block)
    page = spec.table.page.read_text()
    assert page.count(begin) == 1 and page.count(end) == 1
    table = csv_markdown(REPO / "docs" / "envelope" / "sensor_faults.csv", spec.table.columns, spec.table.labels)
    assert page.partition(begin)[2].partition(end)[0] == f"\n{table}\n"
    with open(REPO / "docs" / "envelope" / "sensor_faults.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(plan_points(spec)) and all(r["status"] == "ok" for r in rows)


def test_a_boundary_over_several_conditions_is_drawn_one_panel_per_condition(tmp_path):
    # A bisection flown for two fault pairs under two conditions: one panel per (pair,
    # condition), the boundary drawn along the μ1 grid in each, INTSMC and NTSMC in every panel.
    from ground.figures import boundary_panels, sweep_figures

    header = "controller,faults.1.rotor,param.FC_ALLOC,faults.0.effectiveness,last_survived,first_crashed,note\n"
    lines = [f"{c},{rotor},{alloc},{mu1},0.3,0.28,\n" for c in ("intsmc", "ntsmc") for rotor in (2, 3)
             for alloc in (0, 1) for mu1 in (0.4, 0.6, 0.8)]
    lines.append("ntsmc,3,1,0.2,,,crashes at both ends\n")
    (tmp_path / "boundary.csv").write_text(header + "".join(lines))
    import csv

    with open(tmp_path / "boundary.csv") as f:
        rows = list(csv.DictReader(f))
    assert boundary_panels(rows) == ("faults.0.effectiveness", ["faults.1.rotor", "param.FC_ALLOC"],
                                     [("2", "0"), ("2", "1"), ("3", "0"), ("3", "1")])
    (tmp_path / "spec.json").write_text('{"bisect": {"axis": "faults.1.effectiveness", "high": 1.0}}')
    (tmp_path / "results.csv").write_text("controller,status\nintsmc,ok\n")
    assert (tmp_path / "sweep_boundary.png") in sweep_figures(tmp_path)


def test_a_grid_over_three_numeric_axes_is_mapped_over_the_two_largest(tmp_path):
    # μ1 × μ2 under both allocation laws: one μ1 × μ2 map per law (the axis with the fewest
    # values is held in turn), not nothing.
    from ground.figures import sweep_figures

    header = "controller,param.FC_ALLOC,faults.0.effectiveness,faults.1.effectiveness,status,crashed,max_ep_after_5p9_m\n"
    lines = [f"{c},{alloc},{m1},{m2},ok,{'true' if m1 + m2 < 1 else 'false'},{0.1 + m1 * m2}\n"
             for c in ("intsmc", "ntsmc") for alloc in (0, 1) for m1 in (0.0, 0.5, 1.0) for m2 in (0.0, 0.5, 1.0)]
    (tmp_path / "results.csv").write_text(header + "".join(lines))
    assert sweep_figures(tmp_path) == [tmp_path / "sweep_map_max_ep_after_5p9_m_0.png",
                                       tmp_path / "sweep_map_max_ep_after_5p9_m_1.png"]
