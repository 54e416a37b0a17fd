"""What a point costs through Ray against the local pool, on this machine.

The same sweep (`tests/sweeps/tiny.toml`: 4 points of 2 s, both controllers, a rotor fault)
flown by `ground.sweep.run_sweep` with the local pool and with the Ray backend (a local Ray
instance started once, 127.0.0.1, one CPU per core), each into a fresh directory, the two
variants in ABBA order round by round so that a drift of the shared machine hits both alike.
Reported: the wall time of each sweep, per point, the difference per point (Ray's overhead:
task submission, the worker's imports and the result's round trip), and ray.init's own time
(paid once per sweep). The results must be identical (every results.json byte for byte). Both
start plant and FC as `ground sweep` does, forked from a warm starter (ground/warm_start.py:
the local pool's one per ground, each Ray worker's its own), or as fresh interpreters with
`--fresh-processes`.

    python bench/ray_overhead.py [--rounds 2] [--fresh-processes] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import REPO, machine  # noqa: E402

SPEC = REPO / "tests" / "sweeps" / "tiny.toml"


def fly(spec, out: Path, warm: bool, backend=None) -> tuple[float, dict[str, bytes]]:
    from ground.processes import StackOptions
    from ground.sweep import run_sweep

    t0 = time.perf_counter()
    result = run_sweep(spec, out, workers=2, options=StackOptions(spin_s=0.0, warm_start=warm),
                       **({} if backend is None else {"backend": backend}))
    wall = time.perf_counter() - t0
    failed = [r.error for r in result.rows if r.status != "ok"]
    if failed:
        raise RuntimeError(f"failed points: {failed}")
    return wall, {r.point.key: (out / "points" / r.point.key / "results.json").read_bytes() for r in result.rows}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2, help="ABBA rounds (each: local, ray, ray, local)")
    parser.add_argument("--fresh-processes", action="store_true", help="no warm start (see ground/warm_start.py)")
    parser.add_argument("--json", type=Path, help="write the raw numbers here")
    args = parser.parse_args(argv)
    from ground.ray_backend import RayBackend
    from ground.sweep import load_spec, plan_points

    spec = load_spec(SPEC)
    points = len(plan_points(spec))
    load_before = machine()["load_average"]
    t0 = time.perf_counter()
    backend = RayBackend(num_cpus=2)
    init_s = time.perf_counter() - t0
    walls: dict[str, list[float]] = {"local": [], "ray": []}
    reference: dict[str, bytes] | None = None
    try:
        with tempfile.TemporaryDirectory(prefix="bench-ray-") as tmp:
            for r in range(args.rounds):
                for k, variant in enumerate(("local", "ray", "ray", "local")):
                    wall, results = fly(spec, Path(tmp) / f"{r}-{k}-{variant}", not args.fresh_processes,
                                         backend if variant == "ray" else None)
                    if reference is None:
                        reference = results
                    elif results != reference:
                        raise RuntimeError(f"{variant} gave other results than the first sweep")
                    walls[variant].append(wall)
                    print(f"round {r + 1} {variant}: {wall:.1f} s for {points} points", flush=True)
    finally:
        backend.close()
    local, ray = statistics.median(walls["local"]), statistics.median(walls["ray"])
    out = {"machine": machine(), "load_average_before": load_before, "points_per_sweep": points,
           "warm_start": not args.fresh_processes,
           "ray_init_s": init_s, "wall_s": walls, "median_wall_s": {"local": local, "ray": ray},
           "per_point_s": {"local": local / points, "ray": ray / points},
           "ray_overhead_per_point_s": (ray - local) / points, "identical_results": True}
    print(json.dumps({k: v for k, v in out.items() if k != "machine"}, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
