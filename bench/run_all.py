"""Run every benchmark, print a markdown table and write bench/results.json (`make bench`).

    .venv/bin/python bench/run_all.py [--quick] [--out bench/results.json]

- plant_step.py: in-process cost of one 2 ms period (hover and manoeuvre, with and without the
  MCAP log) and its breakdown;
- plant_lockstep.py: the plant process in lockstep against bench/echo_peer.py over UDP;
- rotorpy_step.py: RotorPy's Multirotor.step for the same 2 ms step (needs the `bench` extra);
- fc_step.py (the flight controller's own benchmark), when it runs, for the whole-stack picture.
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

import plant_lockstep
import plant_step
import rotorpy_step

BUDGET_US = 80.0


def _fmt(x: float) -> str:
    return f"{x:.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (noisier numbers)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results.json")
    args = ap.parse_args()
    steps, repeats = (1500, 3) if args.quick else (4000, 5)
    lock_s, lock_repeats = (5.0, 1) if args.quick else (20.0, 3)

    results: dict = {"machine": machine(), "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                     "load_average_at_start": os.getloadavg(), "budget_us": BUDGET_US, "plant_step": {}}
    for flight in plant_step.FLIGHTS:
        for log in (False, True):
            key = f"{flight}_{'with' if log else 'without'}_log"
            print(f"plant_step {key} …", file=sys.stderr, flush=True)
            results["plant_step"][key] = plant_step.run(flight, steps, repeats, log=log)
    print("plant_lockstep …", file=sys.stderr, flush=True)
    results["plant_lockstep"] = plant_lockstep.run(lock_s, lock_repeats)
    try:
        print("rotorpy_step …", file=sys.stderr, flush=True)
        results["rotorpy"] = rotorpy_step.run(steps=300 if args.quick else 1000, repeats=repeats)
    except ImportError as exc:
        results["rotorpy"] = {"error": f"rotorpy not installed ({exc}); pip install -e '.[bench]'"}

    try:
        print("fc_step …", file=sys.stderr, flush=True)
        import fc_step

        with contextlib.redirect_stdout(sys.stderr):
            fc = fc_step.main(["--steps", "1000" if args.quick else "3000", "--repeats", str(repeats)])
        results["fc_step"] = {"results": fc["results"], "intsmc_over_ntsmc": fc.get("intsmc_over_ntsmc")}
    except Exception as exc:  # the FC's benchmark is another team's: report, do not fail
        results["fc_step"] = {"error": f"{type(exc).__name__}: {exc}"}
    results["load_average_at_end"] = os.getloadavg()

    ps = results["plant_step"]
    physics_us = ps["hover_without_log"]["parts_us"]["physics"]
    rp = results.get("rotorpy", {})
    if "us_per_step" in rp:
        rp_us = rp["us_per_step"]["median"]
        results["ratios"] = {
            "rotorpy_step_over_plant_physics": rp_us / physics_us,
            "rotorpy_step_over_plant_step_without_log": rp_us / ps["hover_without_log"]["total_us"]["median"],
            "rotorpy_step_over_plant_step_with_log": rp_us / ps["hover_with_log"]["total_us"]["median"],
        }
    args.out.write_text(json.dumps(results, indent=2) + "\n")

    m = results["machine"]
    print(f"\nMachine: {m['cpu_model']}, {m['nproc']} cores (nproc), Python {m['python']}\n")
    print("In-process cost of one 2 ms control period (µs; median of repeats, min in brackets)\n")
    parts = plant_step.PARTS + ("other",)
    print("| flight | log | total | " + " | ".join(parts) + " |")
    print("|---|---|---|" + "---|" * len(parts))
    for key, r in ps.items():
        t = r["total_us"]
        cells = " | ".join(_fmt(r["parts_us"][p]) for p in parts)
        print(f"| {r['flight']} | {'on' if r['log'] else 'off'} | {_fmt(t['median'])} ({_fmt(t['min'])}) | {cells} |")
    print(f"\nBudget: {BUDGET_US:.0f} µs per period.\n")
    lk = results["plant_lockstep"]
    print("Lockstep, plant process ↔ echo peer process over loopback UDP (hover)\n")
    print("| variant | µs/step | steps/s | real-time factor |")
    print("|---|---|---|---|")
    for key, _, _ in plant_lockstep.VARIANTS:
        if key in lk:
            r = lk[key]
            print(f"| {key.replace('_', ' ')} | {_fmt(r['us_per_step']['median'])} "
                  f"({_fmt(r['us_per_step']['min'])}) | {r['steps_per_s']:.0f} | {r['real_time_factor']:.1f}× |")
    if "us_per_step" in rp:
        ratios = results["ratios"]
        print(f"\nRotorPy {rp['rotorpy_version']} Multirotor.step (2 ms, Crazyflie params, hover): "
              f"{_fmt(rp['us_per_step']['median'])} µs per step = "
              f"{ratios['rotorpy_step_over_plant_physics']:.0f}× the plant's physics, "
              f"{ratios['rotorpy_step_over_plant_step_without_log']:.0f}× its whole step without log, "
              f"{ratios['rotorpy_step_over_plant_step_with_log']:.0f}× with log.")
    else:
        print(f"\nRotorPy: {rp.get('error')}")
    fcr = results["fc_step"]
    if "results" in fcr:
        print("\nFlight controller, in-process (bench/fc_step.py: decode + control step, µs, median)\n")
        print("| controller | µs/step |")
        print("|---|---|")
        for key, r in fcr["results"].items():
            print(f"| {key} | {_fmt(r['decode+step']['median'])} |")
    else:
        print(f"\nfc_step: {fcr.get('error')}")
    la0, la1 = results["load_average_at_start"], results["load_average_at_end"]
    print(f"\nLoad average (1 min) at start / end: {la0[0]:.2f} / {la1[0]:.2f}")
    print(f"\nwritten: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
