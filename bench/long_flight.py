"""The long flight (issue 10 item 6; docs/benchmarks.md, "Long flight"): a realtime hover of
several minutes with telemetry streaming, for resident memory and the 500 Hz pacing.

A realtime plant, the FC and the ground's MAVLink client (GroundLink, a receiver thread; the
FC's default GCS streams plus LOCAL_POSITION_NED and ATTITUDE at 50 Hz) take off QGC-style to
2.5 m and hover for `--minutes` (default 10). Every `--sample` seconds the resident set size
(VmRSS) of the plant and the FC is read from /proc. At the end both are stopped (SIGTERM) and
their logs read.

Reported: each process's RSS at 1 minute and at the end and the growth between (the bar:
< 5 MB), with a least-squares slope [MB/min]; the plant's pacing as its own log records it
(metadata "clock": the |period error| histogram of its sensor sends, 0.1 ms bins, p50/p99/max;
the bar: p99 ≤ 0.5 ms), its overruns (ticks 0.1 s late), its "rotors stopped" events (the 0.2 s
hold ran out: the bar is none) and the longest interval between two sends; the FC's skipped
stale steps; the hover's largest excursion; the load average at start and end.

`--tracemalloc` runs both processes with tracemalloc (bench/_traced.py: tracing from 30 s on)
and dumps a snapshot of each at 1 minute and at the end, then prints the 15 biggest growths by allocation site (slower:
the numbers of such a run measure the investigation, not the product).

    python bench/long_flight.py [--minutes 10] [--sample 5] [--tracemalloc] [--fifo P] [--pin] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import hover_excursion_m, machine  # noqa: E402

HOLD = 50593792  # PX4 AUTO / LOITER
REALTIME_CONFIG = '[clock]\nmode = "realtime"\n'


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def _slope_mb_per_min(samples: list[tuple[float, float]]) -> float:
    import numpy as np

    if len(samples) < 2:
        return math.nan
    t, m = np.array(samples).T
    return float(np.polyfit(t / 60.0, m, 1)[0])


def _fifo(pid: int, priority: int) -> None:
    """Put a process's main thread (the one that steps, paces and writes the log) under
    SCHED_FIFO; other threads (the BLAS pools', idle) keep the normal policy."""
    os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))


def fly(minutes: float, sample_s: float, traced: bool, run: Path, fifo_priority: int = 0, pin: bool = False) -> dict:
    from ground.link import GroundLink
    from ground.processes import Managed
    from sitl_common.mavlink_io import mavlink
    from sitl_common.mcap_log import LogFile

    config = run / "realtime.toml"
    config.write_text(REALTIME_CONFIG)
    wrap = (lambda name, args: ["bench._traced", str(run / name), *args]) if traced else (lambda name, args: args)
    plant = Managed("plant", wrap("plant", ["plant_sitl", "run", "--port", "0", "--port-file", str(run / "plant.port"),
                                            "--config", str(config), "--log-dir", str(run), "--quiet"]), run)
    g = GroundLink(listen_port=0).start()
    fc = None
    out: dict = {"minutes": minutes, "tracemalloc": traced, "fifo_priority": fifo_priority, "pinned": pin,
                 "load_start": os.getloadavg()}
    try:
        plant_port = int(plant.ready(run / "plant.port", 600.0))
        fc = Managed("fc", wrap("fc", ["fc", "--plant", f"127.0.0.1:{plant_port}", "--gcs-port", str(g.port),
                                       "--gcs-local-port", "0", "--api-local-port", "0", "--api-port", "0",
                                       "--ports-file", str(run / "fc.ports"), "--log-dir", str(run), "--quiet"]), run)
        fc.ready(run / "fc.ports", 600.0)
        if fifo_priority:
            _fifo(plant.proc.pid, fifo_priority)
            _fifo(fc.proc.pid, fifo_priority)
        if pin:  # the plant's stepping thread alone on CPU 0; the FC and this ground client on CPU 1
            os.sched_setaffinity(plant.proc.pid, {0})
            os.sched_setaffinity(fc.proc.pid, {1})
            os.sched_setaffinity(0, {1})
        g.connect(120.0)
        g.wait_for("ATTITUDE", 120.0)
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            g.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20_000)
        g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 7)
        arm = g.mark()
        g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        near = g.wait_for("LOCAL_POSITION_NED", 60.0, lambda m: abs(m.z + 2.5) < 0.05, since=arm)
        g.wait_fc_time(near.time_boot_ms + 2000, 60.0)
        start_ms = g.fc_time_ms
        t0 = time.monotonic()
        samples: dict[str, list[tuple[float, float]]] = {"plant": [], "fc": []}
        signals_sent = 0  # --tracemalloc: start tracing at 30 s, first snapshot at 1 min, last at the end
        while (elapsed := time.monotonic() - t0) < minutes * 60.0:
            for name, proc in (("plant", plant.proc), ("fc", fc.proc)):
                if proc.poll() is not None:
                    raise RuntimeError(f"{name} exited with {proc.returncode}")
                samples[name].append((elapsed, rss_mb(proc.pid)))
            if traced and signals_sent < 2 and elapsed >= (30.0, 60.0)[signals_sent]:
                for proc in (plant.proc, fc.proc):
                    proc.send_signal(signal.SIGUSR1)
                signals_sent += 1
            time.sleep(sample_s)
        if traced:
            for proc in (plant.proc, fc.proc):
                proc.send_signal(signal.SIGUSR1)
            time.sleep(5.0)
        end_ms = g.fc_time_ms
        hb = g.latest("HEARTBEAT")
        out["still_armed_in_hold"] = bool(hb.custom_mode == HOLD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        for name, rows in samples.items():
            after = [(t, m) for t, m in rows if t >= 60.0]
            out[f"{name}_rss_mb"] = {"start": rows[0][1], "at_1_min": after[0][1] if after else math.nan,
                                     "end": rows[-1][1], "growth_after_1_min": (rows[-1][1] - after[0][1]) if after else math.nan,
                                     "slope_mb_per_min": _slope_mb_per_min(after)}
        out["load_end"] = os.getloadavg()
    finally:
        if fc is not None:
            fc.stop()
        plant.stop()
        g.close()
    plant_log, fc_log = LogFile(run / "plant.mcap"), LogFile(run / "fc.mcap")
    clock = plant_log.metadata.get("clock", {})
    out["plant_pacing"] = json.loads(clock["pacing"]) if "pacing" in clock else None
    out["plant_overruns"] = int(clock.get("overruns", -1))
    out["rotors_stopped"] = sum("rotors stopped" in m["message"] for _, m in plant_log.topic_messages("/plant/log"))
    traffic = {k: json.loads(v) for k, v in fc_log.metadata["traffic"].items()}
    out["fc_stale_steps_skipped"] = traffic["plant"]["stale_steps_skipped"]
    out["hover_excursion_m"] = hover_excursion_m(plant_log, start_ms, end_ms)
    if traced:
        out["tracemalloc_top"] = {name: _growth(run / name) for name in ("plant", "fc")}
    return out


def _growth(prefix: Path, top: int = 15) -> list[str]:
    import tracemalloc

    first = tracemalloc.Snapshot.load(f"{prefix}-1.snap")
    last = tracemalloc.Snapshot.load(f"{prefix}-2.snap")
    stats = last.compare_to(first, "traceback")
    lines = []
    for stat in stats[:top]:
        frames = " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in list(stat.traceback)[:6])
        lines.append(f"{stat.size_diff / 1024:+9.1f} KiB {stat.count_diff:+7d} blocks  {frames}")
    return lines


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--sample", type=float, default=5.0, help="seconds between RSS samples")
    parser.add_argument("--tracemalloc", action="store_true")
    parser.add_argument("--fifo", type=int, default=0, metavar="PRIORITY",
                        help="run the plant's and the FC's stepping threads under SCHED_FIFO at this priority "
                             "(1-99; needs CAP_SYS_NICE; 0: the normal scheduler)")
    parser.add_argument("--pin", action="store_true",
                        help="pin the plant's stepping thread to CPU 0, the FC and this ground client to CPU 1 "
                             "(a 2-core machine; the scheduling candidate of docs/benchmarks.md)")
    parser.add_argument("--keep", type=Path, help="keep the run's logs in this directory")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result: dict = {"machine": machine()}
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        result["run"] = fly(args.minutes, args.sample, args.tracemalloc, args.keep, args.fifo, args.pin)
    else:
        with tempfile.TemporaryDirectory(prefix="bench-long-") as tmp:
            result["run"] = fly(args.minutes, args.sample, args.tracemalloc, Path(tmp), args.fifo, args.pin)
    if args.json:
        print(json.dumps(result, indent=2, default=str))
    else:
        _print(result["run"])
    return result


def _print(r: dict) -> None:
    for name in ("plant", "fc"):
        m = r[f"{name}_rss_mb"]
        print(f"{name}: RSS {m['start']:.1f} → {m['at_1_min']:.1f} (1 min) → {m['end']:.1f} MB, growth after 1 min "
              f"{m['growth_after_1_min']:+.2f} MB ({m['slope_mb_per_min']:+.3f} MB/min)")
    p = r["plant_pacing"]
    if p:
        print(f"plant pacing: |period error| p50 ≤ {p['p50_ms']:.1f} ms, p99 ≤ {p['p99_ms']:.1f} ms, p99.9 ≤ "
              f"{p['p999_ms']:.1f} ms, max {p['max_error_ms']:.2f} ms, mean {p['mean_error_ms']:.3f} ms, longest "
              f"interval {p['max_interval_ms']:.2f} ms over {p['intervals']} intervals")
        hist = p["histogram"]
        print("histogram (0.1 ms bins, count): " + ", ".join(f"{i * p['bin_ms']:.1f}: {n}" for i, n in enumerate(hist) if n))
    print(f"overruns {r['plant_overruns']}, rotors stopped {r['rotors_stopped']}×, FC stale steps skipped "
          f"{r['fc_stale_steps_skipped']}, hover excursion {r['hover_excursion_m'] * 1000:.1f} mm, armed in Hold "
          f"{r['still_armed_in_hold']}, load {r['load_start']} → {r['load_end']}")
    for name, lines in r.get("tracemalloc_top", {}).items():
        print(f"tracemalloc growth, {name}:")
        for line in lines:
            print("  " + line)


if __name__ == "__main__":
    main()
