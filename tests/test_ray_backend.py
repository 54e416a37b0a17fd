"""`ground sweep --backend ray`: the same points give the same results as the local pool, and a
task killed in flight leaves no plant or FC process behind. One local Ray instance per module
(ray.init costs seconds); skipped only when Ray is not installed."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from ground.batch import Flight
from ground.processes import StackOptions
from ground.scenario import load_scenario
from ground.sweep import load_spec, run_sweep
from tests.support.processes import processes_naming
from tests.support.processes import REPO

ray = pytest.importorskip("ray")

PAIR = REPO / "tests" / "sweeps" / "pair.toml"
# Ray's own clean-up of a worker's children, switched off so that the kill test proves ours
# (sitl_common/lifeline.py): it would cover a graceful exit only, or is a cluster setting.
RAY_CLEANUP_OFF = {"RAY_kill_child_processes_on_worker_exit": "0", "RAY_process_group_cleanup_enabled": "0"}


@pytest.fixture(scope="module")
def backend():
    from ground.ray_backend import RayBackend

    saved = {k: os.environ.get(k) for k in RAY_CLEANUP_OFF}
    os.environ.update(RAY_CLEANUP_OFF)  # (read by the raylet and the workers ray.init starts)
    backend = RayBackend(num_cpus=2)  # a local instance, as `ground sweep --backend ray` starts it
    try:
        yield backend
    finally:
        backend.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _rows(path: Path) -> list[str]:
    return path.read_text().splitlines()


@pytest.mark.timeout(600)
def test_ray_flies_the_same_points_to_the_same_results(backend, tmp_path):
    spec = load_spec(PAIR)
    local = run_sweep(spec, tmp_path / "local", workers=2)
    remote = run_sweep(spec, tmp_path / "ray", workers=2, backend=backend)
    assert [r.status for r in remote.rows] == ["ok", "ok"], [r.error for r in remote.rows]
    # Every row identical, point ids included: the same configurations, the same lockstep runs.
    assert _rows(tmp_path / "ray" / "results.csv") == _rows(tmp_path / "local" / "results.csv")
    for r in local.rows:
        a = (tmp_path / "local" / "points" / r.point.key / "results.json").read_bytes()
        b = (tmp_path / "ray" / "points" / r.point.key / "results.json").read_bytes()
        assert a == b, r.point.values
    # Half a rotor lost at 1.5 s, at 2.5 m: both laws keep the vehicle in the air (as locally).
    assert all(not r.results["crashed"] for r in remote.rows)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the processes")
@pytest.mark.timeout(600)
def test_a_killed_task_leaves_no_plant_or_fc_behind(backend, tmp_path):
    run_dir = tmp_path / "killed"
    flight = Flight(load_scenario("scenario1"), "intsmc", run_dir)  # 30 s simulated: still flying when killed
    ref = backend.submit(flight, StackOptions())
    deadline = time.monotonic() + 240.0  # (a loaded 2-core machine starts a worker and a stack slowly)
    try:
        while not ((run_dir / "fc.ports").exists() and (run_dir / "plant.port").exists()):
            assert time.monotonic() < deadline, "the task's stack never came up"
            ready, _ = ray.wait([ref], timeout=0.2)
            assert not ready, f"the task ended before it was killed: {ray.get(ready[0])}"
        stack = processes_naming(run_dir)
        assert len(stack) == 2 and any("plant_sitl" in c for c in stack.values()) \
            and any(" -m fc " in c for c in stack.values()), stack
        ray.cancel(ref, force=True)  # the worker is killed: it cannot stop its children itself
        with pytest.raises(ray.exceptions.RayError):
            ray.get(ref, timeout=60.0)
        deadline = time.monotonic() + 30.0
        while (left := processes_naming(run_dir)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"orphans left: {left}"
    finally:
        for pid in processes_naming(run_dir):  # (the test's own clean-up if it failed)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
