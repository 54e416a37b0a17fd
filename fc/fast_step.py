"""The FC's compiled control step: from the plant's sensor datagram to the answer's bytes and the
step's log records in one call, on the steps where the vehicle only follows its reference.

The library path of a step (fc/app.py) is: `PlantLink.handle` (decode and ingest the sensors),
`Vehicle.step` (the commander's steady offboard step, `fc/vehicle/offboard_follow.py`, then the
cascade), `PlantLink.answer` (HIL_ACTUATOR_CONTROLS), `FcLog.step`. Through Python that is five
compiled calls and their glue; here it is one (every array it needs is held by one numba
structref, so entering costs one pointer instead of one unboxing per array). The kernels and
their order are the same, so the answers and the logs are the same bits
(tests/test_fast_paths.py flies the FC both ways).

It gives the datagram back to Python, with the sensors already ingested exactly as
`PlantLink.handle` does, whenever the step is not the steady one: not a plain new step (a
repeated step, other frames in the datagram), the session horizon reached, the estimate not
fresh, the commander not in its steady state or leaving it at this step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba.experimental import structref

from fc.jit import jit
from sitl_common.jit import step_state_type
from fc.links.plant_link import (
    _GPS,
    _NEW_STEP,
    _ODOMETRY,
    _R_OTHERS,
    _R_RPM_STAMP,
    _R_STATUS,
    _R_TIME,
    sensor_datagram_kernel,
)
from fc.controllers.compiled import KERNEL_CASCADE, KERNEL_INDI
from fc.controllers.indi import indi_kernel
from fc.controllers.pid import px4_kernel
from fc.quadrotor.cascade import cascade_kernel
from fc.vehicle.offboard_follow import STEADY, offboard_follow_step
from sitl_common.mavlink_frames import _encode_frames
from sitl_common.mcap_log import queue_records
from sitl_common.sim_protocol import ARMED_MODE_FLAG, HIL_MODE_FLAG

if TYPE_CHECKING:
    from fc.app import FlightController

# Results of `fc_step`.
DECODED = 0  # the sensors are ingested (as PlantLink.handle): the rest of the step is Python's
DONE = 1  # step run: answer in the encoder's buffer, log records queued
NEED_ROOM = 2  # nothing done: drain the log's queue, then call again

# Scalar parameters.
(IP_TIME_SLOT, IP_CONTROLS, IP_MODE, IP_DIAG_CONTROLS, IP_SYSID, IP_COMPID, IP_LOG, IP_TERMS_EVERY, IP_MAX_AGE,
 IP_FRAMES, IP_KERNEL) = range(11)
IP_SIZE = 11
_STEP_LOG_BYTES = 8192
_STEP_LOG_RECORDS = 8

FIELDS = (
    ("kinds", "i2"), ("runs", "i2"), ("scratch", "u1"), ("raw", "f1"), ("frames", "i2"), ("fields", "i1"), ("result", "i1"),
    ("est", "f1"), ("gravity", "f1"),
    ("est_slots", "i1"), ("last_position", "f1"), ("c_ints", "i1"), ("c_floats", "f1"),
    ("tl_times", "i1"), ("tl_seqs", "i1"), ("tl_rows", "f2"), ("tl_state", "i1"), ("tl_applied", "f1"),
    ("f_state", "f2"), ("f_corr", "f2"), ("f_gains", "f1"), ("f_work", "f3"), ("f_clock", "i1"), ("ref_rows", "f2"),
    ("y_state", "f2"), ("y_corr", "f2"), ("y_gains", "f1"), ("y_work", "f3"), ("y_clock", "i1"), ("ref_yaw_rows", "f2"),
    ("ref", "f1"), ("io", "i1"), ("diag", "f1"), ("mem", "f1"), ("consts", "f1"),
    ("answer", "f1"), ("enc_index", "i1"), ("enc_plan", "i2"), ("enc_runs", "i2"), ("enc_scratch", "u1"), ("enc_out", "u1"),
    ("signals", "f1"), ("rs_plan", "i2"), ("rs_index", "i1"), ("rs_runs", "i2"), ("rs_scratch", "u1"),
    ("q_buf", "u1"), ("q_meta", "i2"), ("q_counts", "i1"),
    ("ip", "i1"),
)
FC_STEP_TYPE = step_state_type(FIELDS)


@jit
def make_state(a):
    """The structref holding the arrays of `a` (in FIELDS order; a compiled, cached builder)."""
    h = structref.new(FC_STEP_TYPE)
    h.kinds, h.runs, h.scratch, h.raw, h.frames, h.fields, h.result = a[0], a[1], a[2], a[3], a[4], a[5], a[6]
    h.est, h.gravity = a[7], a[8]
    h.est_slots, h.last_position, h.c_ints, h.c_floats = a[9], a[10], a[11], a[12]
    h.tl_times, h.tl_seqs, h.tl_rows, h.tl_state, h.tl_applied = a[13], a[14], a[15], a[16], a[17]
    h.f_state, h.f_corr, h.f_gains, h.f_work, h.f_clock, h.ref_rows = a[18], a[19], a[20], a[21], a[22], a[23]
    h.y_state, h.y_corr, h.y_gains, h.y_work, h.y_clock, h.ref_yaw_rows = a[24], a[25], a[26], a[27], a[28], a[29]
    h.ref, h.io, h.diag, h.mem, h.consts = a[30], a[31], a[32], a[33], a[34]
    h.answer, h.enc_index, h.enc_plan, h.enc_runs, h.enc_scratch, h.enc_out = a[35], a[36], a[37], a[38], a[39], a[40]
    h.signals, h.rs_plan, h.rs_index, h.rs_runs, h.rs_scratch = a[41], a[42], a[43], a[44], a[45]
    h.q_buf, h.q_meta, h.q_counts = a[46], a[47], a[48]
    h.ip = a[49]
    return h


@jit
def fc_step(h, data, answered_us, horizon_us, steady, last_odometry_us, last_rpm_us, seq, log_steps):
    """One control step (see the module docstring): returns (result, answer bytes, step time µs,
    known frames, what the datagram carried: 1 odometry, 2 the rotor-speed stamp, 4 GPS). `steady`:
    the vehicle is in the state the commander's compiled step continues, with nothing pending
    for Python (fc/app.py checks it); last_*_us: the estimate's health stamps before this
    datagram; seq: the plant codec's next sequence number; log_steps: FcLog's step count."""
    ip = h.ip
    log = ip[IP_LOG] != 0
    if log and (h.q_counts[1] + _STEP_LOG_BYTES > h.q_buf.size or h.q_counts[0] + _STEP_LOG_RECORDS > h.q_meta.shape[0]):
        return NEED_ROOM, 0, 0, 0, 0
    # PlantLink.handle: decode and ingest
    r = h.result
    sensor_datagram_kernel(data, h.kinds, h.runs, h.scratch, h.raw, h.frames, h.fields, ip[IP_TIME_SLOT],
                           answered_us, h.est, h.gravity, r)
    if r[_R_STATUS] != _NEW_STEP or r[_R_OTHERS] != 0:
        return DECODED, 0, 0, 0, 0
    t = r[_R_TIME]
    if t > horizon_us or not steady:
        return DECODED, 0, 0, 0, 0
    # Estimate.valid after the stamps of this datagram (the IMU's is this step's)
    carried = (1 if h.frames[_ODOMETRY, 0] > 0 else 0) | (2 if r[_R_RPM_STAMP] != 0 else 0) | (
        4 if h.frames[_GPS, 0] > 0 else 0)
    odometry_us = t if carried & 1 else last_odometry_us
    rpm_us = t if carried & 2 else last_rpm_us
    max_age = ip[IP_MAX_AGE]
    if not (0 <= odometry_us and t - odometry_us <= max_age and 0 <= rpm_us and t - rpm_us <= max_age):
        return DECODED, 0, 0, 0, 0
    # Vehicle.step: the commander's steady step, then the cascade
    if offboard_follow_step(t, h.est, h.est_slots, h.last_position, h.c_ints, h.c_floats,
                            h.tl_times, h.tl_seqs, h.tl_rows, h.tl_state, h.tl_applied,
                            h.f_state, h.f_corr, h.f_gains, h.f_work, h.f_clock, h.ref_rows,
                            h.y_state, h.y_corr, h.y_gains, h.y_work, h.y_clock, h.ref_yaw_rows) != STEADY:
        return DECODED, 0, 0, 0, 0  # (it changed nothing: the general path takes the step)
    kernel = ip[IP_KERNEL]  # the law that flies (fc/controllers/compiled.py: KERNELS)
    if kernel == KERNEL_CASCADE:
        cascade_kernel(h.est, h.ref, h.io, h.diag, h.mem, h.consts)
    elif kernel == KERNEL_INDI:
        indi_kernel(h.est, h.ref, h.io, h.diag, h.mem, h.consts)
    else:
        px4_kernel(h.est, h.ref, h.io, h.diag, h.mem, h.consts)
    # PlantLink.answer
    a = h.answer
    a[0] = t
    c, d = ip[IP_CONTROLS], ip[IP_DIAG_CONTROLS]
    for i in range(4):
        a[c + i] = h.diag[d + i]
    a[ip[IP_MODE]] = HIL_MODE_FLAG | ARMED_MODE_FLAG
    n = _encode_frames(a, h.enc_index, h.enc_plan, h.enc_runs, h.enc_scratch, h.enc_out, seq, ip[IP_SYSID],
                       ip[IP_COMPID])
    # FcLog.step
    if log:
        mask = 0b11 if log_steps % ip[IP_TERMS_EVERY] == 0 else 0b01
        queue_records(h.q_buf, h.q_meta, h.q_counts, t * 1000, h.signals, h.rs_plan, mask, h.rs_index, h.rs_runs,
                      h.rs_scratch)
    return DONE, n, t, r[0], carried


class FastStep:
    """The compiled step of one `FlightController` (see the module docstring)."""

    def __init__(self, fc: FlightController) -> None:
        self.fc = fc
        self._state = None
        self._key = None
        self.ip = np.zeros(IP_SIZE, np.int64)
        self.used = 0  # steps this path took (for tests and benchmarks)

    def key(self) -> tuple:
        """What the structref depends on: a change means arrays were replaced."""
        fc = self.fc
        return fc.compiled_law, fc.vehicle.commander.timeline.version

    def build(self) -> None:
        fc = self.fc
        plant, log, cascade = fc.plant, fc.log, fc.compiled_law  # (the paper's cascade or a baseline's kernel)
        commander = fc.vehicle.commander
        f, y, tl = commander._follow, commander._yaw_follow, commander.timeline
        dec, enc = plant._decoder, plant._encoder
        from fc.estimation.estimator import GRAVITY_NED_M_S2
        from fc.vehicle.offboard_follow import EST_SLOTS

        ip = self.ip
        ip[IP_TIME_SLOT], ip[IP_CONTROLS], ip[IP_MODE] = plant._time_slot, plant._controls, plant._mode
        ip[IP_DIAG_CONTROLS] = cascade.controls_slot
        ip[IP_KERNEL] = cascade.kernel_code
        ip[IP_SYSID], ip[IP_COMPID] = plant.codec.srcSystem, plant.codec.srcComponent
        ip[IP_LOG] = log is not None
        ip[IP_TERMS_EVERY] = log.terms_every if log is not None else 1
        ip[IP_MAX_AGE] = 100_000  # Estimate.valid's default
        ip[IP_FRAMES] = enc._plan.shape[0]
        if log is not None:
            rs, q = log.records, log.mcap.queue
            log_arrays = (fc.signals.values, rs._plan, rs._index, rs._runs, rs._scratch, q.buf, q.meta, q.counts)
        else:
            from sitl_common.mcap_log import RecordQueue

            q = RecordQueue(64, 1)
            log_arrays = (fc.signals.values, np.zeros((1, 6), np.int64), np.zeros(1, np.int64), np.zeros((1, 4), np.int64),
                          np.zeros(1, np.uint8), q.buf, q.meta, q.counts)
        arrays = (
            dec._kinds, dec._runs, dec._scratch, dec.values, dec._frames, plant._fields.array, plant._result,
            fc.estimator.estimate.values, GRAVITY_NED_M_S2,
            EST_SLOTS, commander._last_position, commander._ints, commander._floats,
            tl.times, tl.seqs, tl.rows, tl.state, tl.applied_row,
            f._state, f._corr._axes, f._gains, f._work, f._clock, commander._ref_rows,
            y._state, y._corr._axes, y._gains, y._work, y._clock, commander._ref_yaw_rows,
            commander.reference.values, cascade.io, cascade.diagnostics, cascade._state, cascade._constants,
            plant._answer, enc._index, enc._plan, enc._runs, enc._scratch, enc._out,
            *log_arrays, ip,
        )
        self._state = make_state(arrays)
        self._key = self.key()
        self._out = memoryview(enc._out)

    def step(self, data: bytes, steady: bool) -> tuple[int, int, int, int, int]:
        """Run `fc_step` on a plant datagram (see its result)."""
        if self._key != self.key():
            self.build()  # (also the first time)
        fc = self.fc
        est = fc.estimator.estimate
        log = fc.log
        horizon = fc.vehicle.session_horizon_us
        buf = np.frombuffer(data, np.uint8)
        args = (buf, fc.plant.answered_us, (1 << 62) if horizon is None else horizon, steady, est.last_odometry_us,
                est.last_rpm_us, fc.plant.codec.seq, log._steps if log is not None else 0)
        result = fc_step(self._state, *args)
        if result[0] == NEED_ROOM:
            log.mcap.drain_queue()
            result = fc_step(self._state, *args)
        return result

    def answer(self, n: int) -> memoryview:
        """The answer `fc_step` encoded (valid until the next answer is encoded)."""
        return self._out[:n]


def warm_up(fc: FlightController) -> None:
    """Load the kernels (numba cache, or compile) before the first step: build the state and run
    it on a datagram it hands back, read-only (bytes, as recvfrom gives them) and writable (a
    bytearray, as the realtime receive path may): numba types the two apart."""
    fast = FastStep(fc)
    fast.build()
    for data in (bytes(4), bytearray(4)):
        fc_step(fast._state, np.frombuffer(data, np.uint8), -1, 0, False, -1, -1, 0, 0)
