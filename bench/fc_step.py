"""Cost of one flight-controller control step, in-process, with everything a step does:
decoding the plant's sensor datagram (the plant's encoding of it is not timed), the commander
(offboard full-state follower), both loops of the cascade, encoding HIL_ACTUATOR_CONTROLS,
telemetry and the MCAP log record.

The sensor datagrams come from the real plant simulator (bridge encoding), flying the paper's
spiral under the FC's own commands, so every branch is the one a scenario takes. The FC runs
offboard, armed, with a setpoint per step as in a scripted scenario.

    python bench/fc_step.py [--steps 3000] [--repeats 3] [--parts] [--laws]

`--parts` also times the parts of a step (commander, cascade, log record, HIL_ACTUATOR_CONTROLS
encoding, telemetry) by wrapping those methods with a timer (adds ~0.2 µs per wrapped call).
`--laws` only compares INTSMC with NTSMC on one state, in a tight loop (best of 9 × 4000 calls):
each law alone per loop, the inputs only that law needs (INTSMC: the filtered ÿ0, u0; NTSMC:
f̄2), and the whole cascade step.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import machine, summary  # noqa: E402


# (label, module, class, method) of the parts `--parts` times inside a step.
PARTS = (
    ("commander", "fc.vehicle.commander", "Commander", "step"),
    ("cascade", "fc.quadrotor.cascade", "Cascade", "step"),
    ("log", "fc.log", "FcLog", "step"),
    ("encode", "fc.links.plant_link", "PlantLink", "answer"),
    ("telemetry", "fc.app", "FlightController", "_send_telemetry"),
)


def _timed_parts(timers: dict[str, float]) -> list[tuple[type, str, object]]:
    """Wrap the PARTS methods so each call adds its duration to timers[label]; returns what to
    restore."""
    import importlib

    saved = []
    for label, module, cls_name, method in PARTS:
        cls = getattr(importlib.import_module(module), cls_name)
        original = getattr(cls, method)

        def timed(*args, _f=original, _label=label, **kwargs):
            t0 = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                timers[_label] += time.perf_counter() - t0

        saved.append((cls, method, original))
        setattr(cls, method, timed)
        timers[label] = 0.0
    return saved


def run(controller: str, steps: int, log: bool, parts: bool = False) -> dict[str, float]:
    import numpy as np

    from fc.app import FcConfig, FlightController
    from fc.links.udp_link import LinkConfig
    from ground.session import setpoint_message
    from ground.trajectories import Spiral
    from plant_sitl.bridge.mavlink_bridge import PlantBridge
    from plant_sitl.config import PlantConfig, StartConfig
    from plant_sitl.simulator import Simulator
    from sitl_common.mavlink_io import make_codec, mavlink

    traj = Spiral()
    p0 = traj.sample(0).position_ned_m + np.array([-2.0, -2.0, -2.0])
    sim = Simulator(PlantConfig(start=StartConfig(in_air=True, position_ned_m=tuple(p0))))
    bridge = PlantBridge(sim, lambda level, text: None)
    tmp = Path(tempfile.mkdtemp())
    fc = FlightController(FcConfig(
        gcs=LinkConfig("gcs", 0, None), api=LinkConfig("api", 0, None), controller=controller,
        log_path=(tmp / "fc.mcap") if log else None, quiet=True, hold_at_start=True,
    ))
    ground = make_codec(255, 190)
    parse = fc.ports["gcs"].codec
    timers = {"decode": 0.0, "step": 0.0, "total": 0.0}
    saved = _timed_parts(timers) if parts else []

    def feed_plant(data: bytes) -> None:
        traffic = fc.plant.handle(data)
        if traffic.new_step_us is not None:
            fc.pending_step_us = traffic.new_step_us
            fc.time_us = traffic.new_step_us
            fc.estimator.finish_step()

    def command(cmd: int, *p: float) -> None:
        msg = mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        for m in parse.parse_buffer(msg.pack(ground)):
            fc._handle_gcs_message("gcs", ("127.0.0.1", 9), m)

    def setpoint(t: float) -> None:
        for m in parse.parse_buffer(setpoint_message(t, traj.sample(t)).pack(ground)):
            fc._handle_gcs_message("gcs", ("127.0.0.1", 9), m)

    feed_plant(bridge.sensor_datagram())
    setpoint(0.0)
    command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    command(31014, 1, 10**9)  # open the horizon
    answer_codec = make_codec(1, 25)
    for k in range(1, steps + 1):
        # The plant side of the loop (not timed): read the last answer, integrate one step.
        msg = answer_codec.parse_buffer(fc.plant._last_answer)[0]
        sim.set_actuators(list(msg.controls[:4]), bool(msg.mode & 128))
        sim.step()
        setpoint(k * 0.002)
        data = bridge.sensor_datagram()  # the plant's encoding: not timed
        a = time.perf_counter()
        feed_plant(data)
        b = time.perf_counter()
        fc._try_step()
        c = time.perf_counter()
        timers["decode"] += b - a
        timers["step"] += c - b
    for cls, method, original in saved:
        setattr(cls, method, original)
    fc.close()
    if sim.model.crashed:
        raise RuntimeError("the benchmark flight crashed")
    return {name: value / steps * 1e6 for name, value in timers.items() if name != "total"}


def laws() -> dict[str, dict[str, float]]:
    """µs per call of each law and of the cascade, INTSMC and NTSMC, on one mid-flight state."""
    import timeit

    import numpy as np

    from fc.estimation.estimator import Estimator
    from fc.quadrotor.cascade import Cascade
    from fc.quadrotor.cascade_config import CascadeConfig
    from fc.state import Reference
    from ground.trajectories import Spiral
    from sitl_common.airframe import BEBOP2
    from sitl_common.rotations import euler_to_quat

    def best(f) -> float:
        return min(timeit.repeat(f, number=4000, repeat=9)) / 4000 * 1e6

    sample = Spiral().sample(1.0)
    out = {}
    for name in ("intsmc", "ntsmc"):
        c = Cascade(CascadeConfig.preset(name), BEBOP2, 0.002)
        estimator = Estimator()
        estimator.update_imu(0, np.array([0.1, -0.2, -11.0]), np.array([0.05, -0.03, 0.02]))
        estimator.update_odometry(0, sample.position_ned_m, euler_to_quat(0.05, -0.04, 0.3), np.array([0.3, 0.2, -0.1]))
        for i in range(4):
            estimator.update_rotor_speed(0, i, 700.0 + 10 * i)
        est, dcm = estimator.finish_step(), estimator.body_to_ned
        ref = Reference()
        ref.position_ned_m[:] = sample.position_ned_m + 0.01
        ref.velocity_ned_m_s[:], ref.accel_ned_m_s2[:] = sample.velocity_ned_m_s, sample.accel_ned_m_s2
        for _ in range(20):
            c.step(est, ref, dcm)
        tr, ro, terms, g2 = c.translational, c.rotational, c.terms, c.model.g2
        if name == "intsmc":
            outer = lambda: tr._law.compute(tr.e, tr.e_dot, ref.accel_ned_m_s2, terms.accel_ned_0,  # noqa: E731
                                            terms.thrust_vector_0, out=tr.out)
            inner = lambda: ro._law.compute(ro.e, ro.e_dot, ro.y_r_ddot, ro.y_ddot_0,  # noqa: E731
                                            terms.rotor_speed_sq_0, g1=ro.g1, g2_bar=g2, out=ro.out)
            own_inputs = lambda: terms.update(est, dcm)  # noqa: E731
        else:
            gravity = np.array([0.0, 0.0, 9.81])
            outer = lambda: tr._law.compute(tr.e, tr.e_dot, ref.accel_ned_m_s2, f2_bar=gravity, out=tr.out)  # noqa: E731
            inner = lambda: ro._law.compute(ro.e, ro.e_dot, ro.y_r_ddot, g1=ro.g1, g2_bar=g2,  # noqa: E731
                                            f2_bar=ro.f2_bar, drift=ro.drift, out=ro.out)
            own_inputs = lambda: c.model.f2_bar(est.rate_body_rad_s, out=ro.f2_bar)  # noqa: E731
        out[name] = {"outer law": best(outer), "inner law": best(inner), "own inputs": best(own_inputs),
                     "cascade step": best(lambda: c.step(est, ref, dcm))}
    for part in out["intsmc"]:
        i, n = out["intsmc"][part], out["ntsmc"][part]
        print(f"{part:13s} INTSMC {i:6.2f} µs   NTSMC {n:6.2f} µs   ratio {i / n:.2f}", flush=True)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--parts", action="store_true", help="also time commander, cascade, log, encode, telemetry")
    parser.add_argument("--laws", action="store_true", help="only compare the INTSMC and NTSMC laws (tight loop)")
    args = parser.parse_args(argv)
    if args.laws:
        return {"machine": machine(), "laws": laws(), "results": {}}
    out = {"machine": machine(), "steps": args.steps, "results": {}}
    for controller in ("intsmc", "ntsmc"):
        for log in (False, True):
            reps = [run(controller, args.steps, log, args.parts) for _ in range(args.repeats)]
            key = f"{controller}{'+log' if log else ''}"
            out["results"][key] = {part: summary([r[part] for r in reps]) for part in reps[0]}
            total = [r["decode"] + r["step"] for r in reps]
            out["results"][key]["decode+step"] = summary(total)
            print(f"{key:12s} decode {out['results'][key]['decode']['median']:6.1f} µs  "
                  f"step {out['results'][key]['step']['median']:6.1f} µs  "
                  f"total {out['results'][key]['decode+step']['median']:6.1f} µs", flush=True)
            if args.parts:
                print("             " + "  ".join(
                    f"{label} {out['results'][key][label]['median']:5.1f}"
                    for label, *_ in PARTS if label != "log" or log) + " (µs, medians)", flush=True)
    i = out["results"]["intsmc"]["decode+step"]["median"]
    n = out["results"]["ntsmc"]["decode+step"]["median"]
    out["intsmc_over_ntsmc"] = i / n
    print(f"INTSMC / NTSMC cost ratio (decode + step, no log): {i / n:.3f}")
    return out


if __name__ == "__main__":
    print(json.dumps(main()["results"], indent=1)[:0])
