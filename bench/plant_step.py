"""Cost of one 2 ms control period of the plant, in-process (no socket I/O).

One step does exactly what the lockstep loop (plant_sitl/bridge/clock.py) does, minus the
sockets: encode the sensor datagram and log the sensor messages (`PlantProcess.sensor_datagram`),
decode one HIL_ACTUATOR_CONTROLS (`PlantBridge.handle_datagram`; the datagrams are pre-encoded
by a pymavlink codec, one per step with the step's time_usec), apply and log it
(`PlantProcess.apply_actuators`), integrate and sample (`PlantProcess.advance`: physics, wind,
sensors, crash check, state / forces / tf log).

Configuration: plant_sitl/configs/paper.toml (in the air at 4 m, noise-free 500 Hz sensors, no
turbulence: the paper's set-up). Two flights:
- hover: all rotors at the identified model's exact trim (what bench/plant_lockstep.py's echo
  peer sends). Many logged values stay 0.0 or constant, which JSON encodes quickly.
- manoeuvre: a recorded closed-loop flight (PD attitude + altitude loop on the true state,
  rolling ±8° and pitching ±6° at 0.4–0.7 Hz, yawing), replayed as recorded actuator
  datagrams; the plant is deterministic, so the replay is that flight. Every value is a generic
  double: the realistic cost of the log.

Measured: total = the plain loop (mean µs per step over `steps`, `repeats` times: min / median /
max); breakdown = the same loop with timing wrappers around the parts (physics = integrate +
update_outputs, wind, sensors, encode, decode, log = every PlantLog call); a wrapper's own cost
(calibrated on a no-op) is subtracted; "other" = instrumented total − Σ parts (event queue,
set_actuators, crash check, loop).

    .venv/bin/python bench/plant_step.py [--flight hover|manoeuvre] [--steps N] [--repeats R] [--no-log] [--json]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import statistics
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

PARTS = ("physics", "wind", "sensors", "encode", "decode", "log")
FLIGHTS = ("hover", "manoeuvre")


def _make_process(log_path: Path | None) -> PlantProcess:
    config = load_plant_config(PAPER_CONFIG)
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
    bridge = proc.bridge
    after_send = getattr(proc, "after_send", None) or (lambda: None)  # (absent before the log queue)
    for data in datagrams:
        proc.sensor_datagram()
        after_send()  # as run_lockstep does once the datagram is sent
        incoming = bridge.handle_datagram(data)
        proc.apply_actuators(incoming.actuators[0])
        proc.advance()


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
        out = []
        if flight == "hover":
            trim = [rotor_speed_to_control(sim.model.hover_rotor_speed_rad_s)] * 4
            return [_actuator_datagram(codec, k * period, trim) for k in range(n_steps)]
        pilot = _Manoeuvre()
        for k in range(n_steps):
            data = _actuator_datagram(codec, k * period, pilot.controls(sim.model.state, sim.time_s))
            out.append(data)
            _run_steps(proc, [data])
        if sim.model.crashed:  # pragma: no cover - the recorded flight must stay in the air
            raise RuntimeError("the manoeuvre crashed")
        return out
    finally:
        proc.close()


class _Timers:
    """Wraps bound methods of given objects with perf_counter_ns accumulators."""

    def __init__(self) -> None:
        self.ns = dict.fromkeys(PARTS, 0)
        self.calls = dict.fromkeys(PARTS, 0)
        self._undo: list[tuple[object, str]] = []

    def wrap(self, obj: object, name: str, part: str) -> None:
        inner = getattr(obj, name, None)
        if inner is None:  # a method this version of the plant does not have
            return
        ns, calls = self.ns, self.calls
        clock = time.perf_counter_ns

        def timed(*args, **kwargs):
            t0 = clock()
            out = inner(*args, **kwargs)
            ns[part] += clock() - t0
            calls[part] += 1
            return out

        setattr(obj, name, timed)
        self._undo.append((obj, name))

    def reset(self) -> None:
        for part in PARTS:
            self.ns[part] = 0
            self.calls[part] = 0

    def remove(self) -> None:
        for obj, name in self._undo:
            delattr(obj, name)  # back to the class attribute


def _wrapper_overhead_ns() -> float:
    """What one wrapped call of a no-op adds inside the timed window (timer reads, call)."""
    class Dummy:
        def f(self) -> None:
            return None

    d = Dummy()
    timers = _Timers()
    timers.wrap(d, "f", "physics")
    n = 200_000
    for _ in range(n):
        d.f()
    return timers.ns["physics"] / n


def _instrument(proc: PlantProcess) -> _Timers:
    t = _Timers()
    sim = proc.sim
    t.wrap(sim.model, "integrate", "physics")
    t.wrap(sim.model, "update_outputs", "physics")
    t.wrap(sim.wind, "velocity_ned", "wind")
    t.wrap(sim.sensors, "sample", "sensors")
    t.wrap(proc.bridge, "sensor_datagram", "encode")
    t.wrap(proc.bridge, "handle_datagram", "decode")
    if proc.log is not None:
        for name in ("step", "sensors", "actuators", "notice", "event", "command", "flush_pending"):
            t.wrap(proc.log, name, "log")
    return t


def run(flight: str = "hover", steps: int = 4000, repeats: int = 5, warmup: int = 500, log: bool = True) -> dict:
    """Benchmark one flight; returns a JSON-able dict (µs per step)."""
    if flight not in FLIGHTS:
        raise ValueError(f"flight must be one of {FLIGHTS}")
    datagrams = _datagrams(flight, warmup + 2 * repeats * steps)
    overhead_ns = _wrapper_overhead_ns()
    with tempfile.TemporaryDirectory(prefix="bench-plant-step-") as tmp:
        proc = _make_process(Path(tmp) / "plant.mcap" if log else None)
        try:
            _run_steps(proc, datagrams[:warmup])
            k = warmup
            totals, instrumented, parts_runs = [], [], []
            for _ in range(repeats):
                # Plain and instrumented runs alternate, so both see the same machine load.
                chunk = datagrams[k:k + steps]
                k += steps
                gc.collect()
                t0 = time.perf_counter_ns()
                _run_steps(proc, chunk)
                totals.append((time.perf_counter_ns() - t0) / steps / 1000.0)
                timers = _instrument(proc)
                chunk = datagrams[k:k + steps]
                k += steps
                gc.collect()
                t0 = time.perf_counter_ns()
                _run_steps(proc, chunk)
                instrumented.append((time.perf_counter_ns() - t0) / steps / 1000.0)
                parts_runs.append({
                    p: max(0.0, (timers.ns[p] - overhead_ns * timers.calls[p]) / steps / 1000.0) for p in PARTS
                })
                timers.remove()
            crashed = proc.sim.model.crashed
            final_z = float(proc.sim.model.position_ned_m[2])
        finally:
            proc.close()
    parts = {p: statistics.median(run[p] for run in parts_runs) for p in PARTS}
    instrumented_total = statistics.median(instrumented)
    parts["other"] = max(0.0, instrumented_total - sum(parts.values()))
    return {
        "flight": flight,
        "config": "plant_sitl/configs/paper.toml",
        "log": log,
        "steps_per_repeat": steps,
        "repeats": repeats,
        "total_us": summary(totals),
        "instrumented_total_us": instrumented_total,
        "parts_us": parts,
        "wrapper_overhead_ns": overhead_ns,
        "sanity": {"crashed": crashed, "final_z_m": final_z},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", choices=FLIGHTS, default="hover")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-log", action="store_true")
    ap.add_argument("--json", action="store_true", help="print the raw result as JSON")
    args = ap.parse_args()
    result = run(args.flight, args.steps, args.repeats, log=not args.no_log)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    t = result["total_us"]
    print(f"plant step, {result['flight']}, {'with' if result['log'] else 'without'} log: "
          f"median {t['median']:.1f} µs, min {t['min']:.1f} µs, max {t['max']:.1f} µs per 2 ms step")
    print(f"  breakdown (instrumented run, {result['instrumented_total_us']:.1f} µs in total):")
    for part, us in result["parts_us"].items():
        print(f"    {part:8s} {us:7.1f} µs")


if __name__ == "__main__":
    main()
