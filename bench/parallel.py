"""Throughput of flights side by side: what a sweep gets out of the machine.

A batch of N Scenario 3 INTSMC flights (30 s simulated each, metrics written, no figures: what a
sweep flies) through `ground.batch.fly_batch`, the runner `ground demo` and `ground scenario`
use, with 1 stack at a time and with 2 side by side, each with the plant and FC sleeping while
they wait (`--spin 0`) and busy-polling (`--spin S`), and with plant and FC started as fresh
interpreters or forked from the warm starter (`--warm off,on`; ground/warm_start.py). The
variants are interleaved round by round, so a change in the machine's speed hits them alike. Reported per variant: flights per
minute (wall time of the whole batch, start-up included) and the flights' mean real-time factor.

    python bench/parallel.py [--flights 4] [--rounds 2] [--spin 0.002] [--jobs 1,2] [--warm off,on]
                             [--json out.json]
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

from bench._common import machine  # noqa: E402


def run_batch(flights: int, jobs: int, spin_s: float, warm: bool, duration_s: float | None) -> dict:
    from ground.batch import Flight, fly_batch
    from ground.processes import StackOptions
    from ground.scenario import load_scenario

    scenario = load_scenario("scenario3")
    with tempfile.TemporaryDirectory(prefix="bench-parallel-") as tmp:
        batch = [Flight(scenario, "intsmc", Path(tmp) / f"run{k}", duration_s) for k in range(flights)]
        t0 = time.perf_counter()
        outcomes = fly_batch(batch, jobs=jobs, figures=False, options=StackOptions(spin_s=spin_s, warm_start=warm))
        wall = time.perf_counter() - t0
    failed = [o.error for o in outcomes if o.error is not None]
    if failed:
        raise RuntimeError(f"jobs={jobs} spin={spin_s}: {failed}")
    results = {json.dumps(o.results, sort_keys=True) for o in outcomes}
    if len(results) != 1:
        raise RuntimeError("the same flight gave different results in one batch")
    return {"wall_s": wall, "flights_per_minute": 60.0 * flights / wall,
            "mean_rtf": statistics.mean(o.timing["real_time_factor"] for o in outcomes)}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=4, help="flights per batch")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--spin", type=float, default=0.002, help="the busy-poll variant's --spin (s)")
    parser.add_argument("--jobs", default="1,2", help="stacks side by side to compare (default %(default)s)")
    parser.add_argument("--spins", default=None, help="busy-poll settings to compare (default: 0 and --spin)")
    parser.add_argument("--warm", default="off", help="warm start off, on or off,on (default %(default)s)")
    parser.add_argument("--duration", type=float, help="shorten the flights (default: 30 s)")
    parser.add_argument("--json", type=Path, help="write the raw numbers here")
    args = parser.parse_args(argv)
    spins = (0.0, args.spin) if args.spins is None else tuple(float(x) for x in args.spins.split(","))
    warms = tuple({"off": False, "on": True}[w.strip()] for w in args.warm.split(","))
    variants = [(int(j), s, w) for j in args.jobs.split(",") for s in spins for w in warms]

    def name(j: int, s: float, w: bool) -> str:
        return f"jobs {j} spin {s:g}" + (" warm" if w else "")

    raw: dict[str, list[dict]] = {name(*v): [] for v in variants}
    for r in range(args.rounds):
        for v in variants:
            print(f"round {r + 1}: {name(*v)} …", file=sys.stderr, flush=True)
            raw[name(*v)].append(run_batch(args.flights, *v, args.duration))
    out = {"machine": machine(), "flights": args.flights, "rounds": args.rounds, "raw": raw, "summary": {}}
    print(f"{args.flights} flights of Scenario 3 (INTSMC, {args.duration or 30:g} s) per batch, "
          f"{args.rounds} rounds interleaved; median [min, max]:")
    for key, runs in raw.items():
        fpm = [x["flights_per_minute"] for x in runs]
        rtf = [x["mean_rtf"] for x in runs]
        out["summary"][key] = {"flights_per_minute": statistics.median(fpm), "mean_rtf": statistics.median(rtf)}
        print(f"  {key:21s} {statistics.median(fpm):5.1f} flights/min [{min(fpm):.1f}, {max(fpm):.1f}]   "
              f"real-time factor per flight {statistics.median(rtf):4.1f}×")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    main()
