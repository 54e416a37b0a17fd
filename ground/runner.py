"""`ground scenario`: one scenario, one controller, the real three-process stack in lockstep."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import threading
import time
from pathlib import Path

from sitl_common.uncertainty import UncertaintyFactors
from ground.processes import StackOptions, launch_stack
from ground.scenario import Scenario
from ground.trajectories import make_trajectory
from sitl_common.config_io import toml_text
from sitl_common.mavlink_io import LOOPBACK, UdpEndpoint

# This module imports nothing that loads numba: the plant and FC are launched first, and the
# ground's own compiled code (link, log, session) loads while they boot (see run_scenario).

# The physics' integration step stays at most this long whatever the control rate, so that a
# sampling-rate study varies the controller's sampling, not the simulator's accuracy.
MAX_PHYSICS_STEP_US = 1000


def uncertainty_params(factors: UncertaintyFactors) -> dict[str, float]:
    ix, iy, iz = factors.inertia_xyz
    return {"UNC_IXX": ix, "UNC_IYY": iy, "UNC_IZZ": iz, "UNC_B": factors.arm_lateral, "UNC_L": factors.arm_longitudinal,
            "UNC_MASS": factors.mass, "UNC_LAMBDA": factors.torque_coeff, "UNC_K": factors.thrust_coeff}


def plant_settings(scenario: Scenario) -> dict:
    """The scenario's plant tables with what its rate and noise multiple imply: RK4 substeps of
    at most MAX_PHYSICS_STEP_US (500 Hz: the plant's default 2 per step, written only at other
    rates; a scenario's own `physics.substeps` wins), and the IMU's per-sample noise at the
    control rate (plant_sitl/sensors/datasheet.py; the scenario check refuses both ways at once)."""
    plant = copy.deepcopy(scenario.plant)
    if scenario.control_period_us != 2000:
        physics = plant.setdefault("physics", {})
        physics.setdefault("substeps", -(-scenario.control_period_us // MAX_PHYSICS_STEP_US))
    if scenario.imu_noise_multiple > 0:
        from plant_sitl.sensors.datasheet import imu_noise_per_sample

        gyro, accel = imu_noise_per_sample(scenario.imu_noise_multiple, scenario.control_rate_hz)
        imu = plant.setdefault("sensors", {}).setdefault("imu", {})
        imu.update(gyro_noise_rad_s=gyro, accel_noise_m_s2=accel)
    return plant


def plant_config_text(scenario: Scenario, trajectory) -> str:
    start = trajectory.sample(0.0)
    p0 = [float(a + b) for a, b in zip(start.position_ned_m, scenario.initial.error_ned_m)]
    lines = [
        "# Written by `ground scenario` for this run.",
        "[start]", "in_air = true", f"position_ned_m = [{p0[0]!r}, {p0[1]!r}, {p0[2]!r}]",
        f"yaw_deg = {math.degrees(start.yaw_rad)!r}", "",
        "[clock]", 'mode = "lockstep"', f"control_period_s = {scenario.control_period_s!r}", "",
    ]
    plant = plant_settings(scenario)
    if plant:  # the scenario's own plant settings (ground.scenario: validated at load)
        lines += [toml_text(plant), ""]
    for g in scenario.gusts:
        lines += ["[[wind.gusts]]", f'axis = "{g.axis}"', f"start_s = {g.start_s!r}", f"duration_s = {g.duration_s!r}",
                  f"peak_m_s = {g.peak_m_s!r}", ""]
    return "\n".join(lines)


class RunCancelled(Exception):
    """The run was stopped from outside (`cancel` set) before its end."""


def run_scenario(scenario: Scenario, controller: str, run_dir: Path, *, duration_s: float | None = None,
                 extra_params: dict[str, float] | None = None, progress=None,
                 options: StackOptions = StackOptions(), cancel: threading.Event | None = None) -> dict:
    """Fly one run; returns a summary (wall time etc.). Metrics come later, from the logs.

    progress: called as progress(simulated s, position error m, crashed) from the session's
    loop (ground.session.ProgressCallback). cancel: once set, the run stops (both processes
    ended, logs closed) and RunCancelled is raised."""
    duration = scenario.duration_s if duration_s is None else duration_s
    run_dir.mkdir(parents=True, exist_ok=True)
    trajectory = make_trajectory(**scenario.trajectory)
    plant_toml = run_dir / "plant.toml"
    plant_toml.write_text(plant_config_text(scenario, trajectory))
    params = {**uncertainty_params(scenario.uncertainty), **scenario.fc_params, **(extra_params or {})}
    run_info = {"scenario": scenario.name, "controller": controller, "duration_s": duration,
                "fc_params": params, "faults": [dataclasses.asdict(f) for f in scenario.faults],
                "gusts": [dataclasses.asdict(g) for g in scenario.gusts], "trajectory": scenario.trajectory,
                "initial_error_ned_m": list(scenario.initial.error_ned_m), "source": scenario.source,
                **({"plant": scenario.plant} if scenario.plant else {}),
                **({"control_rate_hz": scenario.control_rate_hz} if scenario.control_period_us != 2000 else {}),
                **({"imu_noise_multiple": scenario.imu_noise_multiple} if scenario.imu_noise_multiple else {}),
                **({"sensor_faults": [dataclasses.asdict(f) for f in scenario.sensor_faults]}
                   if scenario.sensor_faults else {})}
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))
    wall0 = time.monotonic()
    endpoint = UdpEndpoint(LOOPBACK, 0)  # the FC's GCS link sends here from its start
    # The plant simulates exactly the run and the step that follows its last answered one, then
    # ends by itself: every run's plant log ends at the same step.
    period_s = scenario.control_period_s
    stack = launch_stack(run_dir, plant_toml, endpoint.address[1], controller, params, options,
                         plant_duration_s=duration + period_s, control_period_us=scenario.control_period_us)
    link = log = None
    codes: dict[str, int] = {}
    try:
        # Imported now, not at the top: numba's start-up and the kernel loads below overlap
        # the plant's and the FC's own (docs/benchmarks.md, start-up).
        from ground.link import GroundLink
        from ground.log import GroundLog
        from ground.session import ScriptedSession, TimedFault

        link = GroundLink(endpoint=endpoint)
        live = None
        if options.live_url is not None:
            from sitl_common.live import LiveTap, open_live

            live = LiveTap(open_live(options.live_url, "ground"))
        log = GroundLog(run_dir / "ground.mcap", live)
        log.metadata("run", {"json": json.dumps(run_info)})
        from fc.params.table import PARAMETERS

        loss_timeout_s = params.get("COM_OF_LOSS_T", next(p.default for p in PARAMETERS if p.name == "COM_OF_LOSS_T"))
        session = ScriptedSession(link, trajectory, duration, period_s, log, progress,
                                  offboard_loss_timeout_s=float(loss_timeout_s))
        faults = tuple(TimedFault(f.time_s, f.rotor, f.effectiveness) for f in scenario.faults if f.time_s < duration)
        stack.wait_ready(options.ready_timeout_s)
        link.connect(timeout_s=60.0)
        sensor_faults = tuple(f for f in scenario.sensor_faults if f.time_s < duration)
        session.start(faults, sensor_faults)
        report = session.run(finished=lambda: stack.plant.proc.poll() is not None
                             or (cancel is not None and cancel.is_set()))
        if cancel is not None and cancel.is_set():
            raise RunCancelled(f"{run_dir}: cancelled at {report.end_time_s:.2f} s")
        stack.plant.wait(30.0)
    finally:
        codes = stack.stop()
        if log is not None:
            log.close()
        if link is not None:
            link.close()
        else:
            endpoint.sock.close()
    wall = time.monotonic() - wall0
    timing = {"wall_s": wall, "session_wall_s": report.wall_s, "simulated_s": report.end_time_s,
              "real_time_factor": report.end_time_s / report.wall_s if report.wall_s > 0 else math.nan,
              "exit_codes": codes}
    # Wall-clock numbers are kept apart: results.json must be identical between runs.
    (run_dir / "timing.json").write_text(json.dumps(timing, indent=2))
    return {"report": report, "timing": timing}
