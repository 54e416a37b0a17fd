"""Run every benchmark, print a markdown summary and write bench/results.json (`make bench`).

    .venv/bin/python bench/run_all.py [--quick] [--baseline ../old-checkout] [--out bench/results.json]

- plant_step.py: the plant's step in-process with the log on, compiled vs library path;
- fc_step.py: the FC's decode + step in-process with the log on, compiled vs library, INTSMC and NTSMC;
- plant_lockstep.py: the plant process in lockstep against bench/echo_peer.py over UDP;
- stack_scenario.py: `ground scenario scenario3 --controller intsmc --no-figures` end to end
  (and the same command in --baseline, side by side);
- parallel.py: flights per minute with 1 and 2 stacks side by side, sleeping vs busy-polling;
- rotorpy_step.py: RotorPy's Multirotor.step for the same 2 ms step (needs the `bench` extra).

Every figure is a median of interleaved repeats; the machine and its load average at start and
end are recorded (this machine is shared and its speed varies: compare ratios measured side by
side in one run, not numbers from different runs).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import os
import sys
from pathlib import Path

from _common import REPO, machine

import fc_step
import parallel
import plant_lockstep
import plant_step
import rotorpy_step
import stack_scenario

# The per-step and whole-stack bars (docs/benchmarks.md). Kept here so the summary says where
# each figure stands; changing one is a decision for docs/benchmarks.md first.
BARS = {"plant_step_us": 40.0, "fc_step_us": 50.0, "flight_rtf": 15.0, "e2e_s": 4.0}


def _quiet(fn, *args, **kwargs):
    with contextlib.redirect_stdout(sys.stderr):
        return fn(*args, **kwargs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (noisier numbers)")
    ap.add_argument("--baseline", type=Path, help="another checkout for the end-to-end comparison")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results.json")
    args = ap.parse_args()
    steps, repeats = (1500, 3) if args.quick else (4000, 5)
    results: dict = {"machine": machine(), "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                     "load_average_at_start": os.getloadavg(), "bars": BARS}
    print("plant_step …", file=sys.stderr, flush=True)
    results["plant_step"] = plant_step.run("manoeuvre", steps, repeats, log=True)
    print("fc_step …", file=sys.stderr, flush=True)
    results["fc_step"] = fc_step.run(min(steps, 3000), repeats, log=True)
    print("plant_lockstep …", file=sys.stderr, flush=True)
    results["plant_lockstep"] = plant_lockstep.run(5.0 if args.quick else 20.0, 1 if args.quick else 3)
    print("stack_scenario …", file=sys.stderr, flush=True)
    stack_args = ["--repeats", "1" if args.quick else "3"]
    if args.baseline is not None:
        stack_args += ["--baseline", str(args.baseline)]
    results["stack_scenario"] = _quiet(stack_scenario.main, stack_args)
    print("parallel …", file=sys.stderr, flush=True)
    results["parallel"] = _quiet(parallel.main, ["--flights", "2" if args.quick else "4", "--rounds", "1" if args.quick else "2"])
    try:
        print("rotorpy_step …", file=sys.stderr, flush=True)
        results["rotorpy"] = rotorpy_step.run(steps=300 if args.quick else 1000, repeats=repeats)
    except ImportError as exc:
        results["rotorpy"] = {"error": f"rotorpy not installed ({exc}); pip install -e '.[bench]'"}
    results["load_average_at_end"] = os.getloadavg()
    args.out.write_text(json.dumps(results, indent=2) + "\n")

    m = results["machine"]
    print(f"\nMachine: {m['cpu_model']}, {m['nproc']} cores, Python {m['python']}; load average "
          f"{results['load_average_at_start'][0]:.2f} at start, {results['load_average_at_end'][0]:.2f} at end\n")
    ps, fs = results["plant_step"], results["fc_step"]
    print("| per step, log on (µs, median [min]) | compiled | library | bar |")
    print("|---|---|---|---|")
    c, lib = ps["us_per_step"]["compiled"], ps["us_per_step"]["library"]
    print(f"| plant, manoeuvre | {c['median']:.1f} [{c['min']:.1f}] | {lib['median']:.1f} [{lib['min']:.1f}] | "
          f"≤ {BARS['plant_step_us']:.0f} |")
    for controller in fc_step.CONTROLLERS:
        c, lib = fs["us_per_step"][f"{controller} compiled"], fs["us_per_step"][f"{controller} library"]
        print(f"| FC decode + step, {controller} | {c['median']:.1f} [{c['min']:.1f}] | "
              f"{lib['median']:.1f} [{lib['min']:.1f}] | ≤ {BARS['fc_step_us']:.0f} |")
    print("\n| `ground scenario scenario3 --controller intsmc --no-figures` | wall s | flight real-time factor | logs MB |")
    print("|---|---|---|---|")
    for name, v in results["stack_scenario"]["variants"].items():
        print(f"| {name} | {v['wall_s']['median']:.2f} | {v['rtf']['median']:.2f}× | {v['log_total_mb']:.2f} |")
    print(f"\nbars: end to end ≤ {BARS['e2e_s']:.0f} s, flight ≥ {BARS['flight_rtf']:.0f}× real time\n")
    print("| batch of Scenario 3 flights | flights per minute | real-time factor per flight |")
    print("|---|---|---|")
    for name, v in results["parallel"]["summary"].items():
        print(f"| {name} | {v['flights_per_minute']:.1f} | {v['mean_rtf']:.1f}× |")
    lk = results["plant_lockstep"]
    print("\n| plant process ↔ echo peer, loopback UDP | µs/step | real-time factor |")
    print("|---|---|---|")
    for key, _, _ in plant_lockstep.VARIANTS:
        if key in lk:
            r = lk[key]
            print(f"| {key.replace('_', ' ')} | {r['us_per_step']['median']:.1f} | {r['real_time_factor']:.1f}× |")
    rp = results["rotorpy"]
    if "us_per_step" in rp:
        print(f"\nRotorPy {rp['rotorpy_version']} Multirotor.step (2 ms, hover): {rp['us_per_step']['median']:.0f} µs "
              f"per step, {rp['us_per_step']['median'] / ps['us_per_step']['compiled']['median']:.0f}× the plant's "
              "whole compiled step with its log.")
    else:
        print(f"\nRotorPy: {rp.get('error')}")
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
