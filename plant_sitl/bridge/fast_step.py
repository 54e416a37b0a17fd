"""The lockstep loop's compiled step: from the flight controller's answer to the next sensor
datagram in one call, for the steps where nothing but the physics happens.

A lockstep step of the plant (`clock.run_lockstep`) is: apply the answer (PlantBridge.
lockstep_answer, PlantProcess.answer_applied), integrate and sample (PlantProcess.advance:
Simulator.step, PlantLog.step), build the next datagram (PlantProcess.sensor_datagram). Done
through Python that is a dozen compiled calls and their glue, ~100 µs on the development VM;
here it is one call (~1 µs to enter: every array it needs is held by one numba structref, so
entering costs one pointer instead of one unboxing per array).

It runs the *same kernels in the same order* as that path, so the flight and the logs are the
same bits (tests/test_fast_paths.py runs the plant both ways and compares every log message
and every datagram). It takes only the common case and hands everything else back to Python:

* before anything changes: an answer that is not the plain lockstep one (→ the bridge's
  handling), an event due, ground contact already, turbulence on, a signing codec, a sensor
  fault in force (plant_sitl/sensors/faults.py: the faulted readings are built in Python);
* after integrating: the vehicle reached the ground (→ `QuadrotorModel.finish_integrate` and
  the rest of the step in Python).

The next datagram's GPS and ground-truth messages, when due, come from the same compiled fills
the bridge uses (`fill_gps_source`, `fill_truth_source`).

The structref is rebuilt whenever an array it holds may have been replaced (a wind change
rebuilds the gust table, a parameter change the packed constants): `FastStep.stale()`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba.experimental import structref

from plant_sitl.bridge.mavlink_bridge import (
    SOURCE_SLOTS,
    apply_answer_kernel,
    fill_gps_source,
    fill_sensor_source,
    fill_truth_source,
)
from plant_sitl.log import (
    BIT_ACTUATORS,
    BIT_FORCES,
    BIT_SENSOR0,
    BIT_TF,
    LOG_SENSORS,
    fill_log_actuators,
    fill_log_step,
    step_mask,
)
from plant_sitl.physics.dynamics import BD_SPECIFIC_FORCE, evaluate_kernel, integrate_kernel
from plant_sitl.physics.jit import jit
from sitl_common.jit import step_state_type
from plant_sitl.physics.wind import add_gusts
from plant_sitl.sensors.models import TRUTH_SPECIFIC_FORCE, TRUTH_TIME, compute_row
from plant_sitl.simulator import fill_truth
from sitl_common.mavlink_frames import _encode_frames, decode_frames_kernel
from sitl_common.mcap_log import queue_records
from sitl_common.sim_protocol import ARMED_MODE_FLAG

if TYPE_CHECKING:
    from plant_sitl.app import PlantProcess

# Results of `lockstep_step`.
NOT_HANDLED = 0  # nothing changed: the datagram is Python's
NEED_ROOM = 4  # nothing changed: drain the log's queue, then call again
DONE = 1  # answer applied, step advanced and logged, next datagram in `out` (length io[IO_BYTES])
ADVANCED = 2  # as DONE, but no next datagram (the run ends with this step)
CONTACT = 3  # answer applied and state integrated; the vehicle touches the ground: Python goes on

# Scalar parameters (ip: int64, fp: float64).
(IP_CONTROLS, IP_MODE, IP_FLAGS, IP_SUBSTEPS, IP_SLOTS, IP_LATENCY, IP_ECHO, IP_FORCES, IP_SYSID, IP_COMPID,
 IP_BD_SF, IP_TRUTH_SF, IP_TRUTH_TIME, IP_PERIOD_US, IP_ODO_PERIOD, IP_LOG, IP_GPS_PERIOD, IP_GT_PERIOD,
 IP_LOG_SENSORS, IP_NOISE_ON, IP_NOISE_BLOCK) = range(21)
FP_STEP, FP_PERIOD, FP_INV_STEP, FP_GROUND, FP_ACCEL = range(5)

# Largest log output of one step (every record once), for the room check before a step.
_STEP_LOG_BYTES = 16384
_STEP_LOG_RECORDS = 32

FIELDS = (
    ("ans_kinds", "i2"), ("ans_runs", "i2"), ("ans_scratch", "u1"), ("ans_values", "f1"), ("ans_frames", "i2"),
    ("rotor_cmd", "f1"), ("wind_now", "f1"), ("truth", "f1"),
    ("state", "f1"), ("m_rotor", "f1"), ("eff", "f1"), ("m_wind", "f1"), ("packed", "f1"), ("breakdown", "f1"),
    ("rk4", "f2"), ("free_sf", "f1"), ("dx", "f1"),
    ("wind_base", "f1"), ("gusts", "f2"),
    ("noise", "f2"), ("sparams", "f1"), ("ring", "f2"),
    ("source", "f1"), ("source_slots", "i1"), ("enc_index", "i1"), ("enc_runs", "i2"), ("enc_scratch", "u1"),
    ("out", "u1"), ("plans", "i3"), ("plan_sizes", "i1"), ("gps_params", "f1"), ("truth_params", "f1"),
    ("log_values", "f1"), ("rs_plan", "i2"), ("rs_index", "i1"), ("rs_runs", "i2"), ("rs_scratch", "u1"),
    ("q_buf", "u1"), ("q_meta", "i2"), ("q_counts", "i1"),
    ("counters", "i1"), ("ip", "i1"), ("fp", "f1"), ("io", "i1"),
)
PLANT_STEP_TYPE = step_state_type(FIELDS)


@jit
def make_state(a):
    """The structref holding the arrays of `a` (in FIELDS order; a compiled, cached builder)."""
    h = structref.new(PLANT_STEP_TYPE)
    h.ans_kinds, h.ans_runs, h.ans_scratch, h.ans_values, h.ans_frames = a[0], a[1], a[2], a[3], a[4]
    h.rotor_cmd, h.wind_now, h.truth = a[5], a[6], a[7]
    h.state, h.m_rotor, h.eff, h.m_wind, h.packed, h.breakdown = a[8], a[9], a[10], a[11], a[12], a[13]
    h.rk4, h.free_sf, h.dx = a[14], a[15], a[16]
    h.wind_base, h.gusts = a[17], a[18]
    h.noise, h.sparams, h.ring = a[19], a[20], a[21]
    h.source, h.source_slots, h.enc_index, h.enc_runs, h.enc_scratch = a[22], a[23], a[24], a[25], a[26]
    h.out, h.plans, h.plan_sizes, h.gps_params, h.truth_params = a[27], a[28], a[29], a[30], a[31]
    h.log_values, h.rs_plan, h.rs_index, h.rs_runs, h.rs_scratch = a[32], a[33], a[34], a[35], a[36]
    h.q_buf, h.q_meta, h.q_counts = a[37], a[38], a[39]
    h.counters, h.ip, h.fp, h.io = a[40], a[41], a[42], a[43]
    return h


@jit
def lockstep_step(h, data, target_us, step_index, seq, on_ground, crashed, want_datagram):
    """One lockstep step (see the module docstring): returns (result, datagram bytes, frames).
    `step_index` is the simulator's step (the answer's, t_k); `seq` the codec's next sequence
    number; on_ground, crashed: the model's flags; want_datagram False: the run ends with this
    step (no next datagram). The sensors' step and noise row are in h.counters."""
    ip, fp = h.ip, h.fp
    # 0. the state this step handles (checked before anything changes)
    if on_ground or crashed or not h.state[2] < fp[FP_GROUND]:
        return NOT_HANDLED, 0, 0
    sensor_step, noise_row = h.counters[0], h.counters[1]
    if ip[IP_NOISE_ON] and noise_row >= ip[IP_NOISE_BLOCK]:
        return NOT_HANDLED, 0, 0  # a new noise block to draw (SensorSuite.next_noise_row)
    log = ip[IP_LOG] != 0
    if log and (h.q_counts[1] + _STEP_LOG_BYTES > h.q_buf.size or h.q_counts[0] + _STEP_LOG_RECORDS > h.q_meta.shape[0]):
        return NEED_ROOM, 0, 0
    # 1. the answer (PlantBridge.lockstep_answer): exactly one plain HIL_ACTUATOR_CONTROLS
    known, n_other = decode_frames_kernel(data, data.size, h.ans_kinds, h.ans_runs, h.ans_scratch, h.ans_values,
                                          h.ans_frames)
    if known != 1 or n_other != 0:
        return NOT_HANDLED, 0, 0
    if not apply_answer_kernel(h.ans_values, target_us, ip[IP_CONTROLS], ip[IP_MODE], h.rotor_cmd):
        return NOT_HANDLED, 0, 0
    echo = step_index % ip[IP_ECHO] == 0
    if log and echo:  # (PlantProcess.answer_applied → PlantLog.answer)
        fill_log_actuators(h.log_values, h.ans_values, ip[IP_CONTROLS], ip[IP_MODE], ip[IP_FLAGS], ARMED_MODE_FLAG)
        queue_records(h.q_buf, h.q_meta, h.q_counts, target_us * 1000, h.log_values, h.rs_plan, 1 << BIT_ACTUATORS,
                      h.rs_index, h.rs_runs, h.rs_scratch)
    # 2. integrate (QuadrotorModel.integrate)
    for i in range(4):
        h.m_rotor[i] = h.rotor_cmd[i]
    for i in range(3):
        h.m_wind[i] = h.wind_now[i]
    accel_down = integrate_kernel(h.state, h.m_rotor, h.eff, h.m_wind, h.packed, fp[FP_STEP], ip[IP_SUBSTEPS],
                                  h.breakdown, h.rk4, h.free_sf)
    if not h.state[2] < fp[FP_GROUND]:  # (QuadrotorModel.airborne)
        h.fp[FP_ACCEL] = accel_down  # for finish_integrate
        return CONTACT, 0, 0
    # 3. the new time's wind (WindModel.velocity_ned, turbulence off) and outputs
    k = step_index + 1
    t_s = k * fp[FP_PERIOD]
    add_gusts(h.wind_base[0], h.wind_base[1], h.wind_base[2], h.gusts, t_s, h.wind_now)
    for i in range(3):
        h.m_wind[i] = h.wind_now[i]
    evaluate_kernel(h.state, h.m_rotor, h.eff, h.m_wind, h.packed, h.dx, h.breakdown, h.free_sf)
    # 4. the sensors (Simulator._sample, SensorSuite.sample)
    fill_truth(h.truth, h.state, h.breakdown, t_s, ip[IP_BD_SF], ip[IP_TRUTH_SF], ip[IP_TRUTH_TIME])
    n_slots = ip[IP_SLOTS]
    compute_row(h.truth, h.noise, noise_row, h.sparams, h.ring, sensor_step % n_slots)
    h.counters[0] = sensor_step + 1  # (SensorSuite.finish_sample)
    if ip[IP_NOISE_ON]:
        h.counters[1] = noise_row + 1
    delayed = sensor_step - ip[IP_LATENCY]
    row = h.ring[delayed % n_slots if delayed > 0 else 0]
    # 5. the state's log records (PlantLog.step)
    t_ns = k * ip[IP_PERIOD_US] * 1000
    if log:
        mask = step_mask(k, ip[IP_FORCES], ip[IP_ECHO])
        fill_log_step(h.log_values, h.state, h.breakdown, ip[IP_BD_SF], h.rotor_cmd, h.eff, h.wind_now, True,
                      on_ground, crashed, t_ns, (mask >> BIT_FORCES) & 1 == 1, (mask >> BIT_TF) & 1 == 1)
        queue_records(h.q_buf, h.q_meta, h.q_counts, t_ns, h.log_values, h.rs_plan, mask, h.rs_index, h.rs_runs,
                      h.rs_scratch)
    # 6. the next datagram (PlantProcess.sensor_datagram)
    if not want_datagram:
        return ADVANCED, 0, 0
    t_us = k * ip[IP_PERIOD_US]
    fill_sensor_source(h.source, row, t_us, h.source_slots)
    odometry = sensor_step % ip[IP_ODO_PERIOD] == 0
    gps = sensor_step % ip[IP_GPS_PERIOD] == 0
    truth = k % ip[IP_GT_PERIOD] == 0
    if gps:
        fill_gps_source(h.source, row, t_us, h.gps_params)
    if truth:
        fill_truth_source(h.source, t_us, h.state, h.breakdown, h.truth_params)
    pattern = (1 if odometry else 0) | (2 if gps else 0) | (4 if truth else 0)
    plan = h.plans[pattern, :h.plan_sizes[pattern]]
    n = _encode_frames(h.source, h.enc_index, plan, h.enc_runs, h.enc_scratch, h.out, seq, ip[IP_SYSID],
                       ip[IP_COMPID])
    if log and k % ip[IP_ECHO] == 0:  # (PlantLog.sensors)
        base = ip[IP_LOG_SENSORS]
        for i in range(h.source.size):
            h.log_values[base + i] = h.source[i]
        mask = (1 << BIT_SENSOR0) | (1 << (BIT_SENSOR0 + 2)) | (1 << (BIT_SENSOR0 + 3)) | (1 << (BIT_SENSOR0 + 4)) | (
            1 << (BIT_SENSOR0 + 5))
        if odometry:
            mask |= 1 << (BIT_SENSOR0 + 1)
        if gps:
            mask |= 1 << (BIT_SENSOR0 + 6)
        if truth:
            mask |= 1 << (BIT_SENSOR0 + 7)
        queue_records(h.q_buf, h.q_meta, h.q_counts, t_ns, h.log_values, h.rs_plan, mask, h.rs_index, h.rs_runs,
                      h.rs_scratch)
    return DONE, n, plan.shape[0]


class FastStep:
    """The compiled step of one `PlantProcess` (see the module docstring): `step(data, target)`
    returns the next datagram, None when Python's path must take the datagram (nothing
    changed), or ... (Ellipsis) when the answer was applied and the step is done but no
    datagram was built (ADVANCED: the run ends, or CONTACT: the vehicle touched the ground and
    this finished the step through Python), so the caller builds it if it wants one."""

    def __init__(self, proc: PlantProcess) -> None:
        self.proc = proc
        self._state = None
        self._versions = None
        self._usable = False
        self.io = np.zeros(1, np.int64)
        self.ip = np.zeros(21, np.int64)
        self.fp = np.zeros(5)
        self.used = 0  # steps this path took (for tests and benchmarks)

    def _versions_now(self) -> tuple:
        sim = self.proc.sim
        return sim.wind.version, sim.model.version, sim.sensor_faults.version

    def _build(self) -> None:
        proc = self.proc
        sim, bridge, log = proc.sim, proc.bridge, proc.log
        model, sensors, wind = sim.model, sim.sensors, sim.wind
        codec = bridge.codec
        self._versions = self._versions_now()
        self._usable = not wind.turbulent and codec.signing.secret_key is None and codec.callback is None \
            and not codec.signing.sign_outgoing and not sim.sensor_faults.active
        dec, enc = bridge._actuators, bridge.encoder
        noise, sparams, ring = sensors.kernel_arrays
        # The datagram's plan for each pattern of odometry (1), GPS (2), ground truth (4).
        patterns = [enc.plan([True, bool(p & 1), True, True, True, True, bool(p & 2), bool(p & 4)]) for p in range(8)]
        plans = np.zeros((8, max(p.shape[0] for p in patterns), patterns[0].shape[1]), np.int64)
        for p, plan in enumerate(patterns):
            plans[p, :plan.shape[0]] = plan
        plan_sizes = np.array([plan.shape[0] for plan in patterns], dtype=np.int64)
        ip, fp = self.ip, self.fp
        ip[IP_CONTROLS], ip[IP_MODE], ip[IP_FLAGS] = bridge.controls_slot, bridge.mode_slot, bridge.flags_slot
        ip[IP_SUBSTEPS], ip[IP_SLOTS], ip[IP_LATENCY] = model._substeps, sensors.ring_slots, sensors.latency_steps
        ip[IP_ECHO] = log.echo_every if log is not None else 1
        ip[IP_FORCES] = log.forces_every if log is not None else 1
        ip[IP_SYSID], ip[IP_COMPID] = codec.srcSystem, codec.srcComponent
        ip[IP_BD_SF], ip[IP_TRUTH_SF], ip[IP_TRUTH_TIME] = BD_SPECIFIC_FORCE.start, TRUTH_SPECIFIC_FORCE.start, TRUTH_TIME
        ip[IP_PERIOD_US], ip[IP_ODO_PERIOD] = sim.period_us, sensors.period_steps("odometry")
        ip[IP_GPS_PERIOD], ip[IP_GT_PERIOD] = sensors.period_steps("gps"), bridge.ground_truth_period_steps
        ip[IP_LOG], ip[IP_LOG_SENSORS] = log is not None, LOG_SENSORS
        ip[IP_NOISE_ON], ip[IP_NOISE_BLOCK] = sensors.noise_on, noise.shape[0]
        fp[FP_STEP], fp[FP_PERIOD], fp[FP_INV_STEP] = model.step_s, sim.period_s, wind.inverse_step
        fp[FP_GROUND] = model.config.ground.height_ned_m
        if log is not None:
            rs, q, values = log.records, log.mcap.queue, log.values
            rs_arrays = (values, rs._plan, rs._index, rs._runs, rs._scratch, q.buf, q.meta, q.counts)
        else:
            from plant_sitl.log import LOG_SIZE
            from sitl_common.mcap_log import RecordQueue

            q = RecordQueue(64, 1)
            rs_arrays = (np.zeros(LOG_SIZE), np.zeros((1, 6), np.int64), np.zeros(1, np.int64), np.zeros((1, 4), np.int64),
                         np.zeros(1, np.uint8), q.buf, q.meta, q.counts)
        arrays = (
            dec._kinds, dec._runs.reshape(-1, 4), dec._scratch, dec.values, dec._frames,
            sim.rotor_command_rad_s, sim.wind_now_ned_m_s, sim._truth,
            model.state, model.rotor_command, model.effectiveness, model.wind_ned_m_s, model._packed_constants,
            model.breakdown, model._rk4_work, model._free_specific_force, model._scratch,
            wind.base_array, wind.gust_table,
            noise, sparams, ring,
            bridge.source, SOURCE_SLOTS, enc._index, enc._runs, enc._scratch, enc._out, plans, plan_sizes,
            bridge.gps_params, bridge.truth_params,
            *rs_arrays, sensors.counters, ip, fp, self.io,
        )
        self._state = make_state(arrays)
        self._out = memoryview(enc._out)

    def step(self, data: bytes, target_us: int, want_datagram: bool = True):
        """See the class docstring (want_datagram False: the run ends with this step)."""
        sim = self.proc.sim
        events = sim._events
        if events and events[0][0] <= sim.step_index + 1:
            return None  # an event is due: Simulator.step applies it
        if self._versions != (sim.wind.version, sim.model.version, sim.sensor_faults.version):
            self._build()  # (also the first time)
        if not self._usable:
            return None
        model = sim.model
        codec = self.proc.bridge.codec
        buf = np.frombuffer(data, np.uint8)
        code, n, frames = lockstep_step(self._state, buf, target_us, sim.step_index, codec.seq, model.on_ground,
                                        model.crashed, want_datagram)
        if code == NEED_ROOM:
            self.proc.log.mcap.drain_queue()
            code, n, frames = lockstep_step(self._state, buf, target_us, sim.step_index, codec.seq, model.on_ground,
                                            model.crashed, want_datagram)
        if code == NOT_HANDLED:
            return None
        # The Python side of what the kernel did (the wind's grid index is left behind: without
        # turbulence it only guards against going back in time, and velocity_ned catches up).
        codec.total_packets_received += 1
        codec.total_bytes_received += len(data)
        sim.armed = True
        if code == CONTACT:
            model.finish_integrate(float(self.fp[FP_ACCEL]))
            sim.after_integrate()
            self.proc.finish_advance()
            return ...
        model.step_index += 1
        model.time_s = model.step_index * model.step_s
        sim.step_index += 1
        self.used += 1
        if code == ADVANCED:
            return ...
        codec.seq = (codec.seq + frames) % 256
        codec.total_packets_sent += frames
        codec.total_bytes_sent += n
        return self._out[:n]


def warm_up(proc: PlantProcess) -> None:
    """Load the kernels (numba cache, or compile) before the first step: build the state of a
    throwaway process's step and run it on a datagram it does not handle."""
    fast = FastStep(proc)
    fast._build()
    # (a read-only buffer, as np.frombuffer of a received datagram: numba types it apart)
    lockstep_step(fast._state, np.frombuffer(bytes(4), np.uint8), 0, 0, 0, False, False, True)
