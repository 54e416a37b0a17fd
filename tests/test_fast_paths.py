"""Every compiled fast path gives the same bits as the library path it stands in for (the FC's
commander and setpoint intake, the ground's trajectories; the codecs' are in
tests/test_mavlink_frames.py, the records' in tests/test_records.py).

A fast path that disagreed in the last bit would fly a different flight (the closed loop
amplifies it), so each is checked by running the same inputs both ways and comparing exactly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fc.vehicle.commander import Commander, CommanderConfig, EventKind
from ground.trajectories import Circle, FigureEight, Hover, Spiral, SmoothStep, sample_rows
from fc.vehicle.modes import FlightMode
from fc.vehicle.setpoints import OffboardSetpoint, SetpointKind
from sitl_common.rotations import wrap_pi
from tests.support.commander_sim import DT_S, DT_US, HOVER_RAD_S, Sim

CFG = CommanderConfig(hover_rotor_speed_rad_s=HOVER_RAD_S, airborne_start=True)


def _helix(t_s: float, z0: float = -3.0, climb: float = 0.0) -> OffboardSetpoint:
    w = 0.6
    p = [2.0 * math.cos(w * t_s), 2.0 * math.sin(w * t_s), z0 + climb * t_s]
    v = [-2.0 * w * math.sin(w * t_s), 2.0 * w * math.cos(w * t_s), climb]
    a = [-2.0 * w * w * math.cos(w * t_s), -2.0 * w * w * math.sin(w * t_s), 0.0]
    yaw, yaw_rate = 3.0 + 0.4 * t_s + 0.3 * (1.0 - math.cos(t_s)), 0.4 + 0.3 * math.sin(t_s)
    return OffboardSetpoint(SetpointKind.FULL_STATE, p, v, a, yaw_rad=wrap_pi(yaw), yaw_rate_rad_s=yaw_rate)


def _fly(sim: Sim) -> None:
    """Offboard through every case of the steady step: scripted setpoints queued ahead, a 20 Hz
    stream, other setpoint kinds, offboard loss and re-entry, a descent to touchdown."""
    cmd = sim.cmd
    assert cmd.arm(sim.t, sim.est)[0]
    cmd.offboard_setpoint(_helix(0.0), sim.t)
    assert cmd.set_mode(FlightMode.OFFBOARD, sim.t, sim.est)[0]
    # Scripted: a setpoint for every step, sent 0.1 s ahead in batches, applying at its time.
    for _ in range(30):
        for k in range(50):
            t = sim.t + 100_000 + k * DT_US
            cmd.offboard_setpoint(_helix(t * 1e-6), sim.t, apply_time_us=t)
        sim.run(50 * DT_S)
    # Applied on receipt at 20 Hz: the follower extrapolates and blends in between.
    for _ in range(20):
        cmd.offboard_setpoint(_helix(sim.t * 1e-6), sim.t)
        sim.run(0.05)
    # A position setpoint switches the generator; full state takes over again.
    cmd.offboard_setpoint(OffboardSetpoint(SetpointKind.POSITION, position_ned_m=[1.0, 1.0, -3.0]), sim.t)
    sim.run(0.5)
    for _ in range(10):
        cmd.offboard_setpoint(_helix(sim.t * 1e-6), sim.t)
        sim.run(0.05)
    # Silence: offboard loss → Hold, then Offboard again on a fresh stream.
    sim.run(1.5)
    assert cmd.mode is FlightMode.HOLD
    cmd.offboard_setpoint(_helix(sim.t * 1e-6), sim.t)
    assert cmd.set_mode(FlightMode.OFFBOARD, sim.t, sim.est)[0]
    for _ in range(10):
        cmd.offboard_setpoint(_helix(sim.t * 1e-6), sim.t)
        sim.run(0.05)
    # Down to the ground on the stream: the land detector starts and lands the vehicle.
    t0 = sim.t * 1e-6
    for _ in range(150):
        cmd.offboard_setpoint(_helix(sim.t * 1e-6, z0=-3.0 + 0.8 * t0, climb=0.8), sim.t)
        sim.run(0.05)


def _run(steady: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[Sim, int]:
    used = 0
    real = Commander._steady_step

    def counted(self, now_us, estimate):
        nonlocal used
        code = real(self, now_us, estimate)
        used += code == 0
        return code

    with monkeypatch.context() as m:
        m.setattr(Commander, "_steady_step", counted)
        if not steady:
            m.setattr(Commander, "_is_steady", lambda self: False)
        sim = Sim(CFG, p=(2.0, 0.0, -3.0), airborne=True)
        sim.run(0.01)
        _fly(sim)
    return sim, used


def test_the_compiled_steady_offboard_step_is_the_general_step(monkeypatch):
    fast, used = _run(True, monkeypatch)
    slow, unused = _run(False, monkeypatch)
    assert unused == 0 and used > 2000  # the compiled step took most of the flight
    assert len(fast.refs) == len(slow.refs)
    for a, b in zip(fast.refs, slow.refs):
        assert a[0] == b[0]
        for x, y in zip(a[1:7], b[1:7]):
            assert np.array_equal(x, y), a[0]  # bit for bit, every field, every step
        assert a[7] is b[7]
    assert [(e.time_us, e.kind, e.text) for e in fast.events] == [(e.time_us, e.kind, e.text) for e in slow.events]
    kinds = [e.kind for e in fast.events]
    assert EventKind.OFFBOARD_LOST in kinds and EventKind.LANDED in kinds  # every exit was taken


def test_a_queue_far_ahead_does_not_hide_a_silent_link():
    """Offboard loss judges arrivals (PX4): 5 s of setpoints queued at once keep the vehicle in
    Offboard only for COM_OF_LOSS_T after the last of them arrived."""
    sim = Sim(CFG, p=(2.0, 0.0, -3.0), airborne=True)
    sim.run(0.01)
    cmd = sim.cmd
    assert cmd.arm(sim.t, sim.est)[0]
    arrival = sim.t
    for k in range(2500):
        t = sim.t + k * DT_US
        cmd.offboard_setpoint(_helix(t * 1e-6), arrival, apply_time_us=t)
    assert cmd.set_mode(FlightMode.OFFBOARD, sim.t, sim.est)[0]
    timeout_us = round(CFG.offboard_loss_timeout_s * 1e6)
    sim.run((arrival + timeout_us - sim.t) / 1e6 + DT_S)
    assert cmd.mode is FlightMode.OFFBOARD
    sim.run(DT_S)
    assert cmd.mode is FlightMode.HOLD and cmd.failsafe_active
    assert next(e for e in sim.events if e.kind is EventKind.OFFBOARD_LOST).time_us == arrival + timeout_us + DT_US
    assert cmd.timeline.pending > 1000  # the queue still reached far ahead


def test_steady_step_needs_a_configured_hover_speed():
    """Without a hover speed the land detector compares the reference with the estimate, which
    the compiled step does not do: the general path runs every step."""
    sim = Sim(dataclasses.replace(CFG, hover_rotor_speed_rad_s=math.nan), p=(2.0, 0.0, -3.0), airborne=True)
    sim.run(0.01)
    sim.cmd.arm(sim.t, sim.est)
    sim.cmd.offboard_setpoint(_helix(0.0), sim.t)
    sim.cmd.set_mode(FlightMode.OFFBOARD, sim.t, sim.est)
    for _ in range(5):
        sim.cmd.offboard_setpoint(_helix(sim.t * 1e-6), sim.t)
        sim.run(0.05)
        assert not sim.cmd._steady


@pytest.mark.parametrize("trajectory", [Spiral(), Circle(radius_m=3.0, period_s=7.0), Hover(), FigureEight(),
                                        Spiral(yaw_steps=(SmoothStep(1.0, 3.0, 2.0),), climb_rate_m_s=-0.3)])
def test_compiled_trajectory_rows_are_the_samples(trajectory):
    times = np.concatenate([np.arange(0.0, 30.0, 0.002), np.random.default_rng(2).uniform(-5.0, 60.0, 500)])
    rows = sample_rows(trajectory, times)
    for row, t in zip(rows, times.tolist()):
        s = trajectory.sample(t)
        expected = [*s.position_ned_m, *s.velocity_ned_m_s, *s.accel_ned_m_s2, s.yaw_rad, s.yaw_rate_rad_s,
                    s.yaw_accel_rad_s2]
        assert row.tolist() == expected, t


# ---------------------------------------------------------------------------- the plant's step


def _plant_flight(tmp_path, fast: bool, latency_s: float) -> tuple[list[bytes], list]:
    """A plant flown by scripted answers through `PlantProcess.take_answer` (what the lockstep
    loop calls): gusts, noisy sensors with latency, a scheduled fault and a runtime gust (both
    rebuild the compiled step's arrays), then rotors cut until it hits the ground."""
    import dataclasses as dc

    from plant_sitl.app import PlantProcess
    from plant_sitl.config import PlantConfig, StartConfig
    from plant_sitl.physics.wind import GustConfig, WindConfig
    from plant_sitl.sensors.config import ImuConfig, SensorConfig
    from plant_sitl.simulator import GustEvent, RotorEffectivenessEvent
    from sitl_common.mavlink_io import make_codec, mavlink
    from sitl_common.mcap_log import read_messages
    from sitl_common.sim_protocol import rotor_speed_to_control

    base = PlantConfig(start=StartConfig(in_air=True, position_ned_m=(0.0, 0.0, -3.0)),
                       wind=WindConfig(gusts=(GustConfig("north", 0.1, 0.6, 4.0),)),
                       sensors=SensorConfig(seed=5, latency_s=latency_s, imu=ImuConfig(accel_noise_m_s2=0.05)))
    config = dc.replace(base, clock=dc.replace(base.clock, fast_step=fast))
    path = tmp_path / f"plant-{fast}-{latency_s}.mcap"
    proc = PlantProcess(config, "127.0.0.1", 0, path, quiet=True)
    proc.sim.schedule(RotorEffectivenessEvent(2, 0.6), 0.5)
    codec = make_codec(1, 1)
    hover = rotor_speed_to_control(proc.sim.model.hover_rotor_speed_rad_s)
    datagrams = [bytes(proc.sensor_datagram())]
    for k in range(1200):
        if k == 300:
            proc.sim.schedule(GustEvent(GustConfig("east", 0.7, 0.5, 3.0)))
        u = hover + 0.03 * math.sin(0.02 * k) if k < 700 else 0.05  # then the rotors nearly stop
        controls = [u, hover - 0.01, u, hover + 0.01] + [0.0] * 12
        answer = mavlink.MAVLink_hil_actuator_controls_message(proc.sim.time_us, controls, 129, 1).pack(codec)
        nxt = proc.take_answer(answer, proc.sim.time_us)
        assert nxt is not None
        datagrams.append(bytes(nxt))
    assert proc.sim.model.on_ground  # (the last steps went through ground contact)
    used = proc.fast_step.used if proc.fast_step is not None else 0
    proc.close()
    return datagrams, list(read_messages(path)), used


@pytest.mark.parametrize("latency_s", [0.0, 0.004])
def test_the_plants_compiled_step_is_the_library_step(tmp_path, latency_s):
    fast, fast_log, used = _plant_flight(tmp_path, True, latency_s)
    slow, slow_log, _ = _plant_flight(tmp_path, False, latency_s)
    assert used > 500  # most steps of the flight took the compiled one
    assert len(fast) == len(slow)
    for k, (a, b) in enumerate(zip(fast, slow)):
        assert a == b, f"datagram {k}"
    assert fast_log == slow_log  # every record and JSON message, in order


# ---------------------------------------------------------------------------- the FC's telemetry


def test_estimate_streams_are_the_builders_packed_by_pymavlink():
    from fc.state import Estimate
    from fc.vehicle.telemetry import ESTIMATE_STREAMS, EstimateStreams, VehicleStatus, build_message
    from sitl_common.mavlink_frames import pack_message
    from sitl_common.mavlink_io import make_codec

    rng = np.random.default_rng(7)
    est = Estimate()
    streams = EstimateStreams(est)
    fast, slow = make_codec(1, 1), make_codec(1, 1)
    for k in range(300):
        est.values[:] = rng.standard_normal(est.values.size) * 10.0 ** rng.uniform(-3, 3)
        t_us = int(rng.integers(0, 2**34))  # time_boot_ms wraps at 32 bits
        status = VehicleStatus(time_us=t_us, estimate=est)
        for msg_id in ESTIMATE_STREAMS:
            assert streams.frame(msg_id, fast, t_us) == pack_message(build_message(msg_id, status), slow), msg_id
    assert fast.seq == slow.seq


@pytest.mark.parametrize("spec", ["indi", "pid"])
def test_the_fcs_compiled_step_flies_each_baseline_as_its_python_step(spec):
    """The FC and its plant in one process (bench/fc_step.py's rig), the spiral from a 3.5 m
    error: the FC's compiled steady step running the baseline's kernel (fc/fast_step.py) and
    every step through Python end in the same plant state, bit for bit."""
    from bench.fc_step import Rig
    from fc.controllers.compiled import CompiledStep

    ends, used = [], []
    for compiled in (True, False):
        rig = Rig(spec, compiled, None)
        rig.fly(600)
        assert isinstance(rig.fc.compiled_law, CompiledStep) and rig.fc.guard is None
        used.append(rig.fc._fast.used if rig.fc._fast is not None else 0)
        state = rig.plant.sim.model.state.copy()
        ends.append((rig.close(), state))
    assert used[0] > 500 and used[1] == 0  # the compiled step took the flight; the other path never
    assert not ends[0][0][0] and np.array_equal(ends[0][1], ends[1][1])
