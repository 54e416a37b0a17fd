"""Cost of one 2 ms control period of the plant, in-process, with the MCAP log on.

One step is exactly what the lockstep loop (plant_sitl/bridge/clock.py) does between two
datagrams, minus the socket calls: `PlantProcess.take_answer` (decode the FC's
HIL_ACTUATOR_CONTROLS, apply it, integrate, wind, sensors, encode the next sensor datagram) and
`PlantProcess.after_send` (the log records of the step, written while the FC computes). The
answers are pre-encoded by a pymavlink codec, one per step with the step's time_usec.

Two paths, interleaved repeat by repeat so both see the same machine load:
- compiled: the plant's compiled steady step (plant_sitl/bridge/fast_step.py), the default;
- library: every step through the Python library path (`clock.fast_step = false`).
Both give the same bits (tests/test_fast_paths.py); this measures what the compiled one saves.
With `--sensor-fault UNIT:TYPE` (e.g. gyro:stuck; docs/sensor-faults.md) a third process flies
the same answers with that fault set from the start: what a step costs while a sensor is faulted
(the compiled step stands aside; the physics, and so the final state, are the same).

Configuration: plant_sitl/configs/paper.toml (in the air, noise-free 500 Hz sensors, no
turbulence: the paper's set-up). Flights:
- hover: all rotors at the identified model's exact trim;
- manoeuvre: a recorded closed-loop flight (PD attitude + altitude loop on the true state,
  rolling ±8° and pitching ±6° at 0.4–0.7 Hz, yawing), replayed as its actuator datagrams (the
  plant is deterministic, so the replay is that flight): every logged value a generic double.

    .venv/bin/python bench/plant_step.py [--flight hover|manoeuvre] [--steps N] [--repeats R] [--no-log]
        [--sensor-fault UNIT:TYPE] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import math
import tempfile
import time
from pathlib import Path

from _common import PAPER_CONFIG, summary

from plant_sitl.app import PlantProcess
from plant_sitl.config import load_plant_config
from sitl_common.airframe import BEBOP2
from sitl_common.mavlink_io import make_codec, mavlink
from sitl_common.rotations import quat_to_euler
from sitl_common.sim_protocol import ARMED_MODE_FLAG, HIL_MODE_FLAG, LOCKSTEP_FLAG, rotor_speed_to_control

FLIGHTS = ("hover", "manoeuvre")
PATHS = ("compiled", "library")


def _make_process(log_path: Path | None, compiled: bool = True) -> PlantProcess:
    config = load_plant_config(PAPER_CONFIG)
    config = dataclasses.replace(config, clock=dataclasses.replace(config.clock, fast_step=compiled))
    # Binds a loopback UDP socket (the process owns one) but no datagram is sent or received:
    # with no peer, PlantProcess.send_to_peer / notify do no I/O.
    return PlantProcess(config, "127.0.0.1", 0, log_path, quiet=True)


def _actuator_datagram(codec, time_usec: int, controls: list[float]) -> bytes:
    msg = mavlink.MAVLink_hil_actuator_controls_message(
        time_usec, list(controls) + [0.0] * 12, HIL_MODE_FLAG | ARMED_MODE_FLAG, LOCKSTEP_FLAG)
    frame = msg.pack(codec)
    codec.seq = (codec.seq + 1) % 256
    return frame


def _run_steps(proc: PlantProcess, datagrams: list[bytes]) -> None:
    take_answer, after_send, sim = proc.take_answer, proc.after_send, proc.sim
    for data in datagrams:
        if take_answer(data, sim.time_us) is None:
            raise RuntimeError(f"the plant did not take the answer for {sim.time_us} µs")
        after_send()  # as run_lockstep does once the datagram is sent


class _Manoeuvre:
    """PD attitude and altitude loop on the true state through Eq. (33)'s allocation: a stand-in
    flight controller that makes the plant fly (used only to record actuator commands)."""

    def __init__(self) -> None:
        import numpy as np

        self.np = np
        self.alloc_inv = np.linalg.inv(BEBOP2.control_effectiveness())
        self.inertia = BEBOP2.inertia_matrix.diagonal()

    def controls(self, state, t: float) -> list[float]:
        np = self.np
        roll, pitch, yaw = quat_to_euler(state[6:10])
        p, q, r = state[10:13]
        roll_ref = math.radians(8.0) * math.sin(2 * math.pi * 0.5 * t)
        pitch_ref = math.radians(6.0) * math.sin(2 * math.pi * 0.7 * t + 1.0)
        yaw_rate_ref = 0.3 * math.sin(2 * math.pi * 0.4 * t)
        kp, kd = 100.0, 20.0
        mx = self.inertia[0] * (kp * (roll_ref - roll) - kd * p)
        my = self.inertia[1] * (kp * (pitch_ref - pitch) - kd * q)
        mz = self.inertia[2] * 5.0 * (yaw_rate_ref - r)
        z, vz = state[2], state[5]
        thrust = BEBOP2.mass_kg * (BEBOP2.gravity_m_s2 + 4.0 * (z + 4.0) + 4.0 * vz)
        thrust /= max(0.5, math.cos(roll) * math.cos(pitch))
        w2 = self.alloc_inv @ np.array([mx, my, mz, thrust])
        return [rotor_speed_to_control(math.sqrt(max(0.0, v))) for v in w2]


def _datagrams(flight: str, n_steps: int) -> list[bytes]:
    """The actuator datagrams of a whole run (warm-up and all repeats), step by step."""
    proc = _make_process(None)
    try:
        sim = proc.sim
        codec = make_codec(1, 1)
        period = sim.period_us
        if flight == "hover":
            trim = [rotor_speed_to_control(sim.model.hover_rotor_speed_rad_s)] * 4
            return [_actuator_datagram(codec, k * period, trim) for k in range(n_steps)]
        pilot = _Manoeuvre()
        out = []
        for k in range(n_steps):
            data = _actuator_datagram(codec, k * period, pilot.controls(sim.model.state, sim.time_s))
            out.append(data)
            _run_steps(proc, [data])
        if sim.model.crashed:  # the recorded flight must stay in the air
            raise RuntimeError("the manoeuvre crashed")
        return out
    finally:
        proc.close()


def run(flight: str = "manoeuvre", steps: int = 4000, repeats: int = 5, warmup: int = 500, log: bool = True,
        sensor_fault: str | None = None) -> dict:
    """Both paths on one flight (and a faulted one, `sensor_fault` = "unit:type"); returns a
    JSON-able dict (µs per step, per path)."""
    if flight not in FLIGHTS:
        raise ValueError(f"flight must be one of {FLIGHTS}")
    paths = PATHS + (("faulted",) if sensor_fault else ())
    datagrams = _datagrams(flight, warmup + repeats * steps)
    per_path: dict[str, list[float]] = {p: [] for p in paths}
    final = {}
    with tempfile.TemporaryDirectory(prefix="bench-plant-step-") as tmp:
        procs = {p: _make_process(Path(tmp) / f"{p}.mcap" if log else None, compiled=(p != "library")) for p in paths}
        if sensor_fault:
            from plant_sitl.sensors.faults import TYPE_BY_NAME, UNIT_BY_NAME

            unit, kind = sensor_fault.split(":")
            procs["faulted"].sim.sensor_faults.set(UNIT_BY_NAME[unit], TYPE_BY_NAME[kind])
        try:
            for proc in procs.values():
                _run_steps(proc, datagrams[:warmup])
            for r in range(repeats):
                chunk = datagrams[warmup + r * steps:warmup + (r + 1) * steps]
                for path, proc in procs.items():
                    gc.collect()
                    t0 = time.perf_counter_ns()
                    _run_steps(proc, chunk)
                    per_path[path].append((time.perf_counter_ns() - t0) / steps / 1000.0)
            for path, proc in procs.items():
                final[path] = [float(v) for v in proc.sim.model.state[:3]]
                if proc.sim.model.crashed:
                    raise RuntimeError(f"the {path} flight crashed")
        finally:
            for proc in procs.values():
                proc.close()
    if any(final[p] != final["compiled"] for p in paths):
        raise RuntimeError(f"the paths flew differently: {final}")
    return {
        "flight": flight, "config": "plant_sitl/configs/paper.toml", "log": log,
        "steps_per_repeat": steps, "repeats": repeats,
        "us_per_step": {path: summary(values) for path, values in per_path.items()},
        "library_over_compiled": summary([b / a for a, b in zip(per_path["compiled"], per_path["library"])]),
        **({"sensor_fault": sensor_fault,
            "faulted_over_compiled": summary([b / a for a, b in zip(per_path["compiled"], per_path["faulted"])])}
           if sensor_fault else {}),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", choices=FLIGHTS, default="manoeuvre")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-log", action="store_true")
    ap.add_argument("--sensor-fault", metavar="UNIT:TYPE", help="also fly with this sensor fault set (e.g. gyro:stuck)")
    ap.add_argument("--json", action="store_true", help="print the raw result as JSON")
    args = ap.parse_args()
    result = run(args.flight, args.steps, args.repeats, log=not args.no_log, sensor_fault=args.sensor_fault)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"plant step, {result['flight']}, {'with' if result['log'] else 'without'} log (µs per 2 ms step):")
    for path, t in result["us_per_step"].items():
        print(f"  {path:9s} median {t['median']:6.1f}   min {t['min']:6.1f}   max {t['max']:6.1f}")
    print(f"  library / compiled: {result['library_over_compiled']['median']:.2f}×")
    if args.sensor_fault:
        print(f"  faulted ({args.sensor_fault}) / compiled: {result['faulted_over_compiled']['median']:.2f}×")


if __name__ == "__main__":
    main()
