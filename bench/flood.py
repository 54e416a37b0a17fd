"""Hostile floods against a realtime hover (issue 10 item 1's bar; docs/security.md).

For each case a fresh stack (plant --mode realtime, the FC, the ground's MAVLink client on the
GCS link) takes off QGC-style to 2.5 m, settles in Hold, and then `sitl_common.hostile` sends
N seeded hostile datagrams (default 10⁵) into one port at full rate from a stranger's socket,
at normal priority: the FC's GCS port, its API port, the plant's port, or all three at once.
A "none" case hovers as long without any flood, for comparison on the same machine.

Reported per case: the flood's rate and duration; the hover's largest distance from where it
was before the flood (the bar: < 0.1 m) over the flood and one second after; the plant's
"rotors stopped" events (its 0.2 s hold ran out); the wall time until the FC answers a
COMMAND_LONG right after (re-sent every 0.1 s; the bar: < 0.5 s); the STATUSTEXTs the GCS got
during the window (per second); what the FC's links handled and dropped, what the kernel
dropped at each socket (/proc/net/udp), the stale steps the FC skipped; the bytes that came
back to the stranger per byte it sent; μ of every rotor and the simulation events (none may
happen); whether every plant step is in /plant/state and every FC step is logged or counted.

    python bench/flood.py [--frames 100000] [--cases gcs,api,plant,all,none] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import REPO, hover_excursion_m, machine  # noqa: E402

CASES = ("none", "gcs", "api", "plant", "all")
HOLD = 50593792  # PX4 AUTO / LOITER
STEP_NS = 2_000_000
REALTIME_CONFIG = '[clock]\nmode = "realtime"\n'


def _kernel_drops(ports: dict[str, int]) -> dict[str, int]:
    """Datagrams the kernel dropped at each of our loopback sockets (socket buffer full), from
    /proc/net/udp (its last column), by name."""
    by_port = {port: name for name, port in ports.items()}
    out = {}
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return out
    for line in lines:
        fields = line.split()
        port = int(fields[1].split(":")[1], 16)
        if port in by_port:
            out[by_port[port]] = int(fields[-1])
    return out


def fly(case: str, frames: int, seed: int, tmp: Path) -> dict:
    """One case on a fresh stack (module docstring); the measurements."""
    import numpy as np

    from ground.link import GroundLink
    from ground.processes import start_fc, start_plant
    from sitl_common.mavlink_io import mavlink
    from sitl_common.mcap_log import LogFile

    run = tmp / case
    run.mkdir(parents=True)
    config = run / "realtime.toml"
    config.write_text(REALTIME_CONFIG)
    plant, plant_port = start_plant(run, config)
    g = GroundLink(listen_port=0, fast_telemetry=False).start()
    fc = None
    out: dict = {"case": case}
    try:
        fc, fc_ports = start_fc(run, plant_port, g.port, "intsmc", {}, script_hold=False)
        g.connect(60.0)
        g.wait_for("ATTITUDE", 60.0)
        nan7 = (math.nan,) * 7
        g.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)
        g.command(mavlink.MAV_CMD_NAV_TAKEOFF, *nan7)
        arm = g.mark()
        g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        near = g.wait_for("LOCAL_POSITION_NED", 60.0, lambda m: math.dist((m.x, m.y, m.z), (0.0, 0.0, -2.5)) < 0.05,
                          since=arm)
        g.wait_fc_time(near.time_boot_ms + 2000, 60.0)
        start_ms = g.fc_time_ms
        cursor = g.mark()
        wall0 = time.monotonic()
        ports = {"gcs": fc_ports["gcs"], "api": fc_ports["api"], "plant": plant_port}
        targets = {} if case == "none" else (ports if case == "all" else {case: ports[case]})
        if targets:
            cmd = [sys.executable, "-m", "sitl_common.hostile", "--frames", str(frames), "--seed", str(seed)]
            for name, port in targets.items():
                cmd += [f"--{name}", str(port)]
            done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
            if done.returncode != 0:
                raise RuntimeError(done.stderr)
            out["flood"] = json.loads(done.stdout)
        else:
            time.sleep(5.0)
        end_ms = g.fc_time_ms
        asked = time.monotonic()
        try:
            g.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT, timeout_s=5.0, retries=50)
            out["answer_s"] = time.monotonic() - asked
        except Exception as exc:  # noqa: BLE001 - a measurement: reported, not raised
            out["answer_s"] = f"no answer: {exc}"
        g.wait_fc_time(end_ms + 1000, 60.0)
        window_s = time.monotonic() - wall0
        texts = g.statustexts(cursor)
        hb = g.latest("HEARTBEAT")
        out["still_armed_in_hold"] = bool(hb.custom_mode == HOLD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        out["kernel_drops"] = _kernel_drops({**ports, "fc plant link": fc_ports["plant_local"]})
        out["alive"] = {"plant": plant.proc.poll() is None, "fc": fc.proc.poll() is None}
        out["window_s"] = window_s
        out["statustexts"] = len(texts)
        out["statustexts_per_s"] = len(texts) / window_s
    finally:
        if fc is not None:
            fc.stop()
        plant.stop()
        g.close()
    fc_log, plant_log = LogFile(run / "fc.mcap"), LogFile(run / "plant.mcap")
    state = plant_log.table("/plant/state")
    out["moved_m"] = hover_excursion_m(plant_log, start_ms, end_ms + 1000)
    out["rotors_stopped"] = sum("rotors stopped" in m["message"] for _, m in plant_log.topic_messages("/plant/log"))
    out["mu_all_1"] = bool(np.all(state["effectiveness"] == 1.0))
    out["plant_events"] = plant_log.count("/plant/events")
    plant_steps = np.sort(plant_log.log_times("/plant/state"))
    out["plant_state_gapless"] = bool(np.all(np.diff(plant_steps) == STEP_NS))
    traffic = {k: json.loads(v) for k, v in fc_log.metadata["traffic"].items()}
    out["fc_traffic"] = traffic
    out["plant_strangers"] = {k: int(v) for k, v in plant_log.metadata.get("strangers", {}).items()}
    control = np.sort(fc_log.log_times("/fc/control"))
    span = int((control[-1] - control[0]) // STEP_NS + 1)
    out["fc_steps"] = {"logged": int(control.size), "skipped_stale": traffic["plant"]["stale_steps_skipped"], "span": span}
    if "flood" in out:
        sent = sum(out["flood"]["sent_bytes"].values())
        out["reply_bytes_per_sent_byte"] = sum(out["flood"]["reply_bytes"].values()) / sent if sent else 0.0
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000, help="hostile datagrams per port (default %(default)s)")
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated, of " + ", ".join(CASES))
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--json", action="store_true", help="print the raw result as JSON")
    args = parser.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    unknown = set(cases) - set(CASES)
    if unknown:
        parser.error(f"unknown cases: {', '.join(sorted(unknown))}")
    result: dict = {"machine": machine(), "frames_per_port": args.frames, "cases": []}
    with tempfile.TemporaryDirectory(prefix="bench-flood-") as tmp:
        for case in cases:
            r = fly(case, args.frames, args.seed, Path(tmp))
            result["cases"].append(r)
            if not args.json:
                _print(r)
    result["machine_after"] = machine()["load_average"]
    if args.json:
        print(json.dumps(result, indent=2, default=str))
    return result


def _print(r: dict) -> None:
    flood = r.get("flood")
    rate = f"{flood['frames_per_s']:.0f} frames/s for {flood['seconds']:.1f} s" if flood else "no flood"
    t = r["fc_traffic"]
    answer = r["answer_s"] if isinstance(r["answer_s"], str) else f"{r['answer_s'] * 1000:.0f} ms"
    print(f"{r['case']:5s} {rate}: moved {r['moved_m'] * 1000:.1f} mm, rotors stopped {r['rotors_stopped']}×, "
          f"answer {answer}, {r['statustexts']} STATUSTEXTs ({r['statustexts_per_s']:.1f}/s), "
          f"gcs {t['gcs']['handled']}/{t['gcs']['dropped']} api {t['api']['handled']}/{t['api']['dropped']} "
          f"(handled/dropped), kernel drops {r['kernel_drops']}, stale steps skipped {t['plant']['stale_steps_skipped']}, "
          f"plant strangers {r['plant_strangers']}, μ all 1: {r['mu_all_1']}, events {r['plant_events']}, "
          f"alive {r['alive']}, armed in Hold {r['still_armed_in_hold']}, "
          f"replies/sent bytes {r.get('reply_bytes_per_sent_byte', 0):.3f}, steps {r['fc_steps']}, "
          f"plant steps gapless {r['plant_state_gapless']}", flush=True)


if __name__ == "__main__":
    main()
