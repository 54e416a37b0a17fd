"""The real plant process in lockstep against a minimal echo peer process, over loopback UDP.

    plant:  python -m plant_sitl run --port 0 --port-file F --quiet
            --config plant_sitl/configs/paper.toml --duration D  (--no-log | --log-dir DIR)
    peer:   python bench/echo_peer.py  (answers each HIL_SENSOR at once with fixed hover
            controls; parses only time_usec with struct, see its docstring)

Each step is one full round trip: the plant encodes and sends the sensors, the peer answers,
the plant decodes, logs, integrates. Reported: steps/s, µs per step and the real-time factor
(simulated time / wall time), measured by the peer from its answer to step `skip` to its answer
to the last step, with and without the plant's MCAP log. The number is the *whole loop* (plant
+ two UDP hops + the peer's ~5 µs): the stack's ceiling for a flight controller that costs
nothing.

    .venv/bin/python bench/plant_lockstep.py [--duration S] [--repeats R] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import PAPER_CONFIG, REPO, summary

PERIOD_US = 2000
SKIP_STEPS = 200


def _hover_control() -> float:
    from plant_sitl.config import load_plant_config
    from plant_sitl.physics.model import QuadrotorModel
    from sitl_common.sim_protocol import rotor_speed_to_control

    config = load_plant_config(PAPER_CONFIG)
    model = QuadrotorModel(config.physics, config.clock.control_period_s)
    return rotor_speed_to_control(model.hover_rotor_speed_rad_s)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _wait_for_port(path: Path, proc: subprocess.Popen, timeout_s: float = 120.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return int(path.read_text())
        if proc.poll() is not None:
            raise RuntimeError(f"plant exited with {proc.returncode}: {proc.stderr.read().decode()}")
        time.sleep(0.02)
    raise TimeoutError("plant did not write its port file")


def run_once(duration_s: float, log: bool, control: float, plant_sets: tuple[str, ...] = ()) -> dict:
    steps = round(duration_s * 1e6 / PERIOD_US)
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp:
        tmp_path = Path(tmp)
        port_file = tmp_path / "port"
        cmd = [sys.executable, "-m", "plant_sitl", "run", "--port", "0", "--port-file", str(port_file),
               "--quiet", "--config", str(PAPER_CONFIG), "--duration", repr(duration_s)]
        cmd += ["--log-dir", str(tmp_path / "run")] if log else ["--no-log"]
        for item in plant_sets:
            cmd += ["--set", item]
        plant = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            port = _wait_for_port(port_file, plant)
            peer = subprocess.run(
                [sys.executable, str(REPO / "bench" / "echo_peer.py"), "--plant-port", str(port),
                 "--steps", str(steps), "--skip", str(SKIP_STEPS), "--control", repr(control),
                 "--period-us", str(PERIOD_US)],
                cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600,
            )
            if peer.returncode != 0:
                raise RuntimeError(f"echo peer failed: {peer.stderr}")
            code = plant.wait(timeout=120)
            if code != 0:
                raise RuntimeError(f"plant exited with {code}: {plant.stderr.read().decode()}")
            log_bytes = (tmp_path / "run" / "plant.mcap").stat().st_size if log else 0
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
    result = json.loads(peer.stdout.strip().splitlines()[-1])
    us_per_step = result["wall_s"] / result["timed_steps"] * 1e6
    return {"us_per_step": us_per_step, "answered": result["answered"], "log_bytes": log_bytes}


# Variants: (key, log on, extra --set for the plant). The spin ones busy-poll for the answer for
# up to 1 ms before sleeping (clock.spin_s, off by default: it keeps a core busy).
VARIANTS = (
    ("without_log", False, ()),
    ("with_log", True, ()),
    ("without_log_spin", False, ("clock.spin_s=0.001",)),
    ("with_log_spin", True, ("clock.spin_s=0.001",)),
)


def run(duration_s: float = 20.0, repeats: int = 3, spin: bool = True) -> dict:
    control = _hover_control()
    out: dict = {"duration_s": duration_s, "repeats": repeats, "period_us": PERIOD_US,
                 "skip_steps": SKIP_STEPS, "hover_control": control}
    variants = [v for v in VARIANTS if spin or not v[2]]
    results: dict[str, list] = {key: [] for key, _, _ in variants}
    for _ in range(repeats):  # interleaved, so every variant sees the same machine load
        for key, log, sets in variants:
            results[key].append(run_once(duration_s, log, control, sets))
    for key, log, sets in variants:
        runs = results[key]
        us = summary([r["us_per_step"] for r in runs])
        out[key] = {
            "log": log,
            "plant_set": list(sets),
            "us_per_step": us,
            "steps_per_s": 1e6 / us["median"],
            "real_time_factor": PERIOD_US / us["median"],
            "log_bytes": runs[-1]["log_bytes"],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-spin", action="store_true", help="skip the busy-poll variants")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result = run(args.duration, args.repeats, spin=not args.no_spin)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for key, _, _ in VARIANTS:
        if key not in result:
            continue
        r = result[key]
        print(f"lockstep {key.replace('_', ' ')}: {r['us_per_step']['median']:.1f} µs/step "
              f"(min {r['us_per_step']['min']:.1f}), {r['steps_per_s']:.0f} steps/s, "
              f"{r['real_time_factor']:.1f}× real time")


if __name__ == "__main__":
    main()
