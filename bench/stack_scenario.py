"""The whole stack in lockstep: Scenario 3 (INTSMC) through the real plant, FC and ground
processes, as `ground scenario` flies it. Reports simulated seconds per wall second and where
the time goes: CPU time of the plant and FC processes (from /proc, read just before they are
stopped), the ground's own CPU time, and the rest (waiting on each other: messaging and
process wake-ups, since in lockstep the two processes take turns).

    python bench/stack_scenario.py [--duration 30] [--controller intsmc]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import machine  # noqa: E402

TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


def run(duration: float, controller: str) -> dict:
    import ground.processes as gp
    from ground.runner import run_scenario
    from ground.scenario import load_scenario

    cpu: dict[str, float] = {}
    original_stop = gp.Managed.stop

    def stop(self, timeout_s: float = 15.0) -> int:
        try:
            cpu[self.name] = _cpu_s(self.proc.pid)
        except OSError:
            pass
        return original_stop(self, timeout_s)

    gp.Managed.stop = stop
    try:
        run_dir = Path(tempfile.mkdtemp()) / "stack"
        ground_cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        out = run_scenario(load_scenario("scenario3"), controller, run_dir, duration_s=duration)
        ground_cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    finally:
        gp.Managed.stop = original_stop
    timing = out["timing"]
    session = timing["session_wall_s"]
    ground_cpu = (ground_cpu1.ru_utime - ground_cpu0.ru_utime) + (ground_cpu1.ru_stime - ground_cpu0.ru_stime)
    steps = round(timing["simulated_s"] / 0.002)
    return {
        "controller": controller, "simulated_s": timing["simulated_s"], "session_wall_s": session,
        "real_time_factor": timing["real_time_factor"], "total_wall_s_with_startup": timing["wall_s"],
        "cpu_s": {"plant": cpu.get("plant"), "fc": cpu.get("fc"), "ground": ground_cpu},
        "per_step_us": {
            "wall": session / steps * 1e6,
            "plant_cpu": cpu.get("plant", 0) / steps * 1e6, "fc_cpu": cpu.get("fc", 0) / steps * 1e6,
            "ground_cpu": ground_cpu / steps * 1e6,
        },
        "note": "process CPU includes start-up (imports, numba cache load: about 1-2 s each)",
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--controller", default="intsmc")
    args = parser.parse_args(argv)
    result = {"machine": machine(), **run(args.duration, args.controller)}
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
