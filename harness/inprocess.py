"""The plant's simulator and the FC's estimator + cascade coupled in one process, step by step,
with the same data path as over MAVLink minus the sockets and the MAVLink float32 rounding:
for control-law tests and quick studies (`python -m harness.inprocess` runs the ablations of
docs/controller.md). The scenarios themselves fly the three-process stack (`ground scenario`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fc.controllers.guard import GuardedController
from fc.estimation.estimator import Estimator
from fc.quadrotor.cascade import Cascade
from fc.quadrotor.cascade_config import CascadeConfig
from fc.state import Reference
from plant_sitl.config import PlantConfig, StartConfig
from plant_sitl.physics.wind import WindConfig, paper_gusts
from plant_sitl.simulator import RotorEffectivenessEvent, Simulator
from sitl_common.airframe import BEBOP2
from sitl_common.sim_protocol import rotor_speed_to_control

SCENARIO3_FAULTS = ((10.0, 1), (15.0, 2), (20.0, 3), (25.0, 4))


@dataclass
class Trace:
    time_s: list[float] = field(default_factory=list)
    position_error_m: list[np.ndarray] = field(default_factory=list)
    sliding_outer: list[np.ndarray] = field(default_factory=list)
    rotor_cmd: list[np.ndarray] = field(default_factory=list)
    euler_rad: list[np.ndarray] = field(default_factory=list)  # the estimate's (φ, θ, ψ)
    signals: list[np.ndarray] = field(default_factory=list)  # the bus of the paper's symbols, with `record_signals`
    crashed_at_s: float | None = None

    def max_error_after(self, t_s: float) -> float:
        return max(float(np.linalg.norm(e)) for t, e in zip(self.time_s, self.position_error_m) if t >= t_s)


def controller_step(spec: str, period_s: float = 0.002, params: dict | None = None,
                    notify=lambda level, text: None, library: bool = False):
    """The FC's step for controller `spec` (a name or module:Class, fc/controllers/registry.py)
    with the FC's parameter defaults and `params`: the cascade itself for the paper's laws, a
    baseline's compiled step, else the controller inside its guard with INTSMC as the fallback,
    as the FC builds them; `library`: a baseline's Python class inside the guard instead (the
    library path its compiled step replaces). Returns the object whose `step(est, ref)` gives
    ω (rad/s)."""
    from fc.controllers.interface import ControllerSetup
    from fc.controllers.registry import parameter_table, resolve
    from fc.params.store import ParameterStore
    from fc.quadrotor.cascade import DIAGNOSTICS
    from sitl_common.records import Bus

    choice = resolve(spec)
    store = ParameterStore(parameter_table(None if choice.builtin else choice.cls))
    store.apply_preset(choice.preset or "intsmc")
    store.update({"FC_CONTROLLER": choice.code, **(params or {})})
    signals = Bus(DIAGNOSTICS, np.zeros(DIAGNOSTICS.slots))
    cascade = Cascade(store.to_cascade_config(), BEBOP2, period_s, diagnostics=signals.values)
    if choice.code < 2:
        return cascade
    setup = ControllerSetup(BEBOP2, period_s, cascade.model, store.snapshot(), signals)
    if choice.cls.compiled and not library:
        return choice.cls.compiled_step(setup)
    return GuardedController.build(choice.cls, setup, lambda: cascade, notify, 0.0, 1)


def sense(sim: Simulator, estimator: Estimator, trajectory, ref: Reference):
    """One in-process step's inputs, as the FC builds them from the plant's messages: the
    simulator's readings into the estimator (IMU, odometry, rotor speeds), and the trajectory's
    sample at the simulator's time into `ref`. Returns the estimate and the sample."""
    r, t_us = sim.readings, sim.time_us
    estimator.update_imu(t_us, r.accel_body_m_s2, r.gyro_body_rad_s)
    o = r.odometry
    estimator.update_odometry(t_us, o.position_ned_m, o.quaternion, o.velocity_body_frd_m_s)
    for i in range(4):
        estimator.update_rotor_speed(t_us, i, r.rotor_speeds_rad_s[i])
    est = estimator.finish_step()
    s = trajectory.sample(sim.time_s)
    ref.position_ned_m[:] = s.position_ned_m
    ref.velocity_ned_m_s[:] = s.velocity_ned_m_s
    ref.accel_ned_m_s2[:] = s.accel_ned_m_s2
    ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_accel_rad_s2 = s.yaw_rad, s.yaw_rate_rad_s, s.yaw_accel_rad_s2
    est.time_us = t_us
    return est, s


def fly(trajectory, cascade_config: CascadeConfig | str, duration_s: float, *, initial_error_m=(0.0, 0.0, 0.0),
        gusts: bool = False, faults=(), period_s: float = 0.002, params: dict | None = None,
        library: bool = False, record_signals: bool = False,
        attitude: Callable[[float], tuple[int, float, float, float]] | None = None) -> Trace:
    """Fly `trajectory` with the cascade of `cascade_config`, or with the controller a name or
    module:Class gives (`controller_step`, with `params` and `library`). `record_signals`: keep
    every step's diagnostics vector (fc.quadrotor.cascade.DIAGNOSTICS) in the trace.
    `attitude`: simulated time [s] → the attitude setpoint then in force, (mode, φ [rad],
    θ [rad], T/m [m/s²]) as `Reference.set_attitude` takes it."""
    start = trajectory.sample(0.0).position_ned_m + np.asarray(initial_error_m, dtype=float)
    plant = PlantConfig(start=StartConfig(in_air=True, position_ned_m=tuple(float(v) for v in start)),
                        wind=WindConfig(gusts=paper_gusts() if gusts else ()))
    sim = Simulator(plant)
    for time_s, rotor in faults:
        sim.schedule(RotorEffectivenessEvent(rotor, 0.5), time_s)
    if isinstance(cascade_config, str):
        cascade = controller_step(cascade_config, period_s, params, library=library)
    else:
        cascade = Cascade(cascade_config, BEBOP2, period_s)
    estimator = Estimator()
    ref = Reference()
    trace = Trace()
    for _ in range(round(duration_s / period_s)):
        est, s = sense(sim, estimator, trajectory, ref)
        if attitude is not None:
            ref.set_attitude(*attitude(sim.time_s))
        w = cascade.step(est, ref)
        trace.time_s.append(sim.time_s)
        trace.position_error_m.append(est.position_ned_m - s.position_ned_m)
        trace.sliding_outer.append(cascade.translational.out.s.copy() if isinstance(cascade, Cascade) else
                                   np.full(3, np.nan))
        trace.rotor_cmd.append(w.copy())
        trace.euler_rad.append(est.euler_rad.copy())
        if record_signals:
            bus = cascade._signals.values if isinstance(cascade, GuardedController) else cascade.diagnostics
            trace.signals.append(bus.copy())
        sim.set_actuators([rotor_speed_to_control(x) for x in w], armed=True)
        sim.step()
        if sim.model.crashed:
            trace.crashed_at_s = sim.time_s
            break
    return trace


def preset(name: str, **changes) -> CascadeConfig:
    return dataclasses.replace(CascadeConfig.preset(name), **changes)


def ablations() -> dict:
    """The design-choice studies of docs/controller.md (sensor filter, allocation under faults)."""
    from ground.trajectories import Spiral

    out = {}

    def summary(trace: Trace) -> dict:
        late = trace.crashed_at_s is None or trace.crashed_at_s > 5.9
        return {"crashed_at_s": trace.crashed_at_s,
                "max_ep_after_5p9_m": round(trace.max_error_after(5.9), 4) if late else None}

    for t_f in (0.0, 0.005, 0.01, 0.02, 0.04):
        trace = fly(Spiral(), preset("intsmc", sensor_filter_time_constant_s=t_f), 10.0, initial_error_m=(-2, -2, -2))
        out[f"scenario1 (10 s) intsmc, sensor filter T = {t_f} s"] = summary(trace)
    for allocation in ("clip", "axis_priority"):
        for controller in ("intsmc", "ntsmc", "vhg-ntsmc"):
            trace = fly(Spiral(), preset(controller, allocation=allocation), 30.0, initial_error_m=(-2, -2, -2),
                        gusts=True, faults=SCENARIO3_FAULTS)
            out[f"scenario3 {controller}, allocation {allocation}"] = summary(trace)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(ablations(), indent=1))
