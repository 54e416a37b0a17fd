"""Cost of one flight-controller control step, in-process, with the MCAP log on.

A step is `FlightController.handle_plant_datagram`, what the FC's loop does for each plant
datagram: decode the sensor datagram (HIL_SENSOR, ODOMETRY, RAW_RPM), the commander (offboard
full-state follower), both loops of the cascade, the HIL_ACTUATOR_CONTROLS answer sent (a real
loopback `sendto`), telemetry (ATTITUDE, LOCAL_POSITION_NED at 50 Hz, to a real socket) and the
log record. The plant is a `PlantProcess` in the same process whose work is not timed; the
ground's setpoints arrive as a scripted session sends them (0.5 s chunks of 100-setpoint
datagrams through `handle_gcs_datagram`), timed apart and reported per step.

Paths, interleaved repeat by repeat so all see the same machine load: the FC's compiled steady
step (fc/fast_step.py, the default) and the library path (`--no-fast-step`), for INTSMC and
NTSMC (and with `--baselines` INDI and the PX4 cascade, whose library path is their Python
class's step: fc/controllers/compiled.py). The flight is the paper's spiral from a 3.5 m
initial error, as in Scenario 1; both paths of each controller must end in the same state.

    python bench/fc_step.py [--steps 3000] [--repeats 5] [--no-log] [--json] [--baselines]
    python bench/fc_step.py --laws     # INTSMC vs NTSMC: the cascade step alone, tight loop
    python bench/fc_step.py --controllers  # the controller step alone, baselines compiled and library
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import machine, summary  # noqa: E402

CHUNK_STEPS = 250  # a scripted session's 0.5 s of setpoints
CONTROLLERS = ("intsmc", "ntsmc")
PATHS = ("compiled", "library")
BASELINES = ("indi", "pid")


class Rig:
    """One FC and the plant it flies, in this process, stepped one datagram at a time."""

    def __init__(self, controller: str, compiled: bool, log_dir: Path | None) -> None:
        """`compiled`: the FC's compiled steady step on (else every step through Python)."""
        import numpy as np

        from fc.app import FcConfig, FlightController
        from fc.links.udp_link import LinkConfig
        from ground.session import SetpointStream
        from ground.trajectories import Spiral, sample_rows
        from plant_sitl.app import PlantProcess
        from plant_sitl.config import PlantConfig, StartConfig
        from sitl_common.mavlink_io import UdpEndpoint, make_codec, mavlink

        self.np, self.mavlink, self.sample_rows = np, mavlink, sample_rows
        self.trajectory = Spiral()
        p0 = self.trajectory.sample(0.0).position_ned_m + np.array([-2.0, -2.0, -2.0])
        self.plant = PlantProcess(PlantConfig(start=StartConfig(in_air=True, position_ned_m=tuple(p0))),
                                  "127.0.0.1", 0, None, quiet=True)
        self.ground = UdpEndpoint()  # where the FC's telemetry goes (drained, not timed)
        self.fc = FlightController(FcConfig(
            plant_address=self.plant.endpoint.address, gcs=LinkConfig("gcs", 0, None), api=LinkConfig("api", 0, None),
            controller=controller, log_path=(log_dir / f"{controller}-{'c' if compiled else 'l'}.mcap") if log_dir else None,
            quiet=True, hold_at_start=True, fast_step=compiled))
        self.codec = make_codec(255, 190)
        self.stream = SetpointStream()
        self.sent_steps = 0
        self.setpoint_s = 0.0
        self.datagram = self.plant.sensor_datagram()
        self.fc.handle_plant_datagram(self.datagram)  # (the FC learns its origin, leaves BOOT)
        self._send_setpoints()
        for command, params in ((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20_000)),
                                (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)),
                                (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 21196)),
                                (mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)),
                                (31014, (1, 10**9))):  # FC_CMD_SCRIPT_HOLD: the horizon out of the way
            msg = mavlink.MAVLink_command_long_message(1, 1, command, 0, *params, *([0.0] * (7 - len(params))))
            self.fc.handle_gcs_datagram("gcs", msg.pack(self.codec), self.ground.address)

    def _send_setpoints(self) -> None:
        k0 = self.sent_steps
        times = [k * 0.002 for k in range(k0, k0 + CHUNK_STEPS)]
        rows = self.sample_rows(self.trajectory, self.np.array(times))
        t0 = time.perf_counter()
        for data in self.stream.datagrams(self.codec, times, rows):
            self.fc.handle_gcs_datagram("gcs", data, self.ground.address)
        self.setpoint_s += time.perf_counter() - t0
        self.sent_steps += CHUNK_STEPS

    def _drain(self) -> bytes | None:
        answer = None
        while (got := self.plant.endpoint.receive_raw()) is not None:
            answer = got[0]
        while self.ground.receive_raw() is not None:
            pass
        return answer

    def fly(self, steps: int) -> float:
        """`steps` control steps; returns the seconds spent in handle_plant_datagram."""
        spent = 0.0
        plant, fc = self.plant, self.fc
        clock = time.perf_counter
        for _ in range(steps):
            answer = self._drain()
            if answer is None:
                raise RuntimeError(f"the FC did not answer the step at {plant.sim.time_us} µs")
            datagram = plant.take_answer(answer, plant.sim.time_us)
            if plant.sim.time_us // 2000 + CHUNK_STEPS // 2 >= self.sent_steps:
                self._send_setpoints()
            t0 = clock()
            fc.handle_plant_datagram(datagram)
            spent += clock() - t0
        return spent

    def close(self) -> tuple[bool, list[float]]:
        crashed, position = self.plant.sim.model.crashed, [float(v) for v in self.plant.sim.model.state[:3]]
        self.fc.close()
        self.plant.close()
        self.ground.sock.close()
        return crashed, position


def run(steps: int = 3000, repeats: int = 5, log: bool = True, warmup: int = 500, baselines: bool = False) -> dict:
    """`baselines`: also the INDI and PX4-cascade baselines, both paths, side by side in the same run."""
    controllers = CONTROLLERS + (BASELINES if baselines else ())
    variants = [(c, p) for c in controllers for p in PATHS]
    per: dict[str, list[float]] = {f"{c} {p}": [] for c, p in variants}
    setpoints: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-fc-step-") as tmp:
        rigs = {f"{c} {p}": Rig(c, p == "compiled", Path(tmp) if log else None) for c, p in variants}
        try:
            for rig in rigs.values():
                rig.fly(warmup)
                rig.setpoint_s = 0.0
            for _ in range(repeats):
                for key, rig in rigs.items():
                    gc.collect()
                    per[key].append(rig.fly(steps) / steps * 1e6)
            for key, rig in rigs.items():
                setpoints[key] = rig.setpoint_s / (steps * repeats) * 1e6
        finally:
            ends = {key: rig.close() for key, rig in rigs.items()}
    for c in controllers:
        if ends[f"{c} compiled"] != ends[f"{c} library"]:
            raise RuntimeError(f"{c}: the two paths flew differently: {ends}")
        if ends[f"{c} compiled"][0]:
            raise RuntimeError(f"{c}: the benchmark flight crashed")
    return {
        "log": log, "steps_per_repeat": steps, "repeats": repeats,
        "us_per_step": {key: summary(values) for key, values in per.items()},
        "setpoint_intake_us_per_step": setpoints,
        "library_over_compiled": {c: summary([b / a for a, b in zip(per[f"{c} compiled"], per[f"{c} library"])])
                                  for c in controllers},
        "over_intsmc_compiled": {key: summary([b / a for a, b in zip(per["intsmc compiled"], values)])
                                 for key, values in per.items()},
    }


def laws() -> dict[str, float]:
    """µs per `Cascade.step` (both loops, incremental terms, allocation) of each controller on
    one mid-flight state, best of 9 × 4000 calls."""
    import timeit

    import numpy as np

    from fc.estimation.estimator import Estimator
    from fc.quadrotor.cascade import Cascade
    from fc.quadrotor.cascade_config import CascadeConfig
    from fc.state import Reference
    from ground.trajectories import Spiral
    from sitl_common.airframe import BEBOP2
    from sitl_common.rotations import euler_to_quat

    sample = Spiral().sample(1.0)
    out = {}
    for name in CONTROLLERS:
        cascade = Cascade(CascadeConfig.preset(name), BEBOP2, 0.002)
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
            cascade.step(est, ref, dcm)
        out[name] = min(timeit.repeat(lambda: cascade.step(est, ref, dcm), number=4000, repeat=9)) / 4000 * 1e6
    print(f"cascade step: INTSMC {out['intsmc']:.2f} µs, NTSMC {out['ntsmc']:.2f} µs, "
          f"ratio {out['intsmc'] / out['ntsmc']:.2f}", flush=True)
    return out


def controller_steps(steps: int = 300, repeats: int = 5) -> dict[str, float]:
    """µs per controller step alone (`harness.inprocess.controller_step`, the object the FC's
    Python step calls) along the Scenario 1 spiral from its 3.5 m error: the compiled INTSMC
    cascade, each baseline's compiled step and its Python class inside the guard (the library
    path), interleaved repeat by repeat; the median of `repeats` × `steps`."""
    import numpy as np

    from ground.trajectories import Spiral
    from harness.inprocess import controller_step, sense
    from plant_sitl.config import PlantConfig, StartConfig
    from plant_sitl.simulator import Simulator
    from fc.estimation.estimator import Estimator
    from fc.state import Reference
    from sitl_common.sim_protocol import rotor_speed_to_control

    variants = {"intsmc compiled": ("intsmc", False), **{f"{b} {p}": (b, p == "library") for b in BASELINES
                                                        for p in PATHS}}
    flights = {}
    for key, (spec, library) in variants.items():
        trajectory = Spiral()
        start = trajectory.sample(0.0).position_ned_m + np.array([-2.0, -2.0, -2.0])
        sim = Simulator(PlantConfig(start=StartConfig(in_air=True, position_ned_m=tuple(start))))
        flights[key] = (sim, Estimator(), Reference(), controller_step(spec, library=library), trajectory)
    per: dict[str, list[float]] = {key: [] for key in variants}
    clock = time.perf_counter
    for _ in range(repeats):
        for key, (sim, estimator, ref, step, trajectory) in flights.items():
            spent = 0.0
            for _ in range(steps):
                est, _ = sense(sim, estimator, trajectory, ref)
                t0 = clock()
                w = step.step(est, ref)
                spent += clock() - t0
                sim.set_actuators([rotor_speed_to_control(x) for x in w], armed=True)
                sim.step()
            per[key].append(spent / steps * 1e6)
    medians = {key: float(np.median(values)) for key, values in per.items()}
    for key, value in medians.items():
        print(f"  {key:16s} {value:8.1f} µs per step   {value / medians['intsmc compiled']:6.2f}× the compiled INTSMC",
              flush=True)
    return medians


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-log", action="store_true")
    parser.add_argument("--laws", action="store_true", help="only compare the INTSMC and NTSMC cascade steps")
    parser.add_argument("--json", action="store_true", help="print the raw result as JSON")
    parser.add_argument("--baselines", action="store_true", help="also the INDI and PX4-cascade baselines (both paths)")
    parser.add_argument("--controllers", action="store_true",
                        help="only the controller steps: INTSMC, and each baseline compiled and as its Python class")
    args = parser.parse_args(argv)
    if args.controllers:
        return {"machine": machine(), "controller_steps": controller_steps()}
    if args.laws:
        return {"machine": machine(), "laws": laws()}
    result = {"machine": machine(), **run(args.steps, args.repeats, log=not args.no_log, baselines=args.baselines)}
    if args.json:
        print(json.dumps(result, indent=2))
        return result
    print(f"FC decode + step, {'with' if result['log'] else 'without'} log (µs per 2 ms step):")
    for key, t in result["us_per_step"].items():
        print(f"  {key:16s} median {t['median']:6.1f}   min {t['min']:6.1f}   max {t['max']:6.1f}   "
              f"(+ setpoint intake {result['setpoint_intake_us_per_step'][key]:.1f})")
    for c, ratio in result["library_over_compiled"].items():
        print(f"  {c}: library / compiled {ratio['median']:.2f}×")
    for key, ratio in result["over_intsmc_compiled"].items():
        print(f"  {key:16s} / intsmc compiled {ratio['median']:.2f}×")
    return result


if __name__ == "__main__":
    main()
