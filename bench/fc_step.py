"""Cost of one flight-controller control step, in-process, with everything a step does:
decoding the plant's sensor datagram, the commander (offboard full-state follower), both
loops of the cascade, encoding HIL_ACTUATOR_CONTROLS, telemetry and the MCAP log record.

The sensor datagrams come from the real plant simulator (bridge encoding), flying the paper's
spiral under the FC's own commands, so every branch is the one a scenario takes. The FC runs
offboard, armed, with a setpoint per step as in a scripted scenario.

    python bench/fc_step.py [--steps 3000] [--repeats 3]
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


def run(controller: str, steps: int, log: bool) -> dict[str, float]:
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

    def feed_plant() -> None:
        data = bridge.sensor_datagram()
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

    feed_plant()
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
        a = time.perf_counter()
        feed_plant()
        b = time.perf_counter()
        fc._try_step()
        c = time.perf_counter()
        timers["decode"] += b - a
        timers["step"] += c - b
    fc.close()
    if sim.model.crashed:
        raise RuntimeError("the benchmark flight crashed")
    return {name: value / steps * 1e6 for name, value in timers.items() if name != "total"}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    out = {"machine": machine(), "steps": args.steps, "results": {}}
    for controller in ("intsmc", "ntsmc"):
        for log in (False, True):
            reps = [run(controller, args.steps, log) for _ in range(args.repeats)]
            key = f"{controller}{'+log' if log else ''}"
            out["results"][key] = {part: summary([r[part] for r in reps]) for part in reps[0]}
            total = [r["decode"] + r["step"] for r in reps]
            out["results"][key]["decode+step"] = summary(total)
            print(f"{key:12s} decode {out['results'][key]['decode']['median']:6.1f} µs  "
                  f"step {out['results'][key]['step']['median']:6.1f} µs  "
                  f"total {out['results'][key]['decode+step']['median']:6.1f} µs", flush=True)
    i = out["results"]["intsmc"]["decode+step"]["median"]
    n = out["results"]["ntsmc"]["decode+step"]["median"]
    out["intsmc_over_ntsmc"] = i / n
    print(f"INTSMC / NTSMC cost ratio (decode + step, no log): {i / n:.3f}")
    return out


if __name__ == "__main__":
    print(json.dumps(main()["results"], indent=1)[:0])
