"""The commander's steady offboard step, compiled: the one ``Commander.step`` takes on every control
step of a scripted run (and of any ground station streaming full-state setpoints with heading
and heading rate), once the vehicle is armed, airborne and following in Offboard.

It is the same logic as the general Python path of `fc.vehicle.commander.Commander.step` for that
state, in the same order and with the same arithmetic (tests/test_fast_paths.py flies both
and compares every reference bit for bit):

1. remember the position (for commands between steps);
2. offboard freshness (`SetpointTimeline.fresh`): a stale stream is a mode change → Python;
3. the land detector's candidate test (Python's `LandDetector.landed` runs it after the generators,
   but with a configured hover speed it reads only the estimate, so it can be decided first):
   a candidate starts the detector's timer → Python;
4. the setpoint due now (`timeline_advance`): a full-state one with heading and rate feeds both
   followers exactly as `_apply_offboard` does (heading acceleration by backward difference of
   the streamed rate); any other kind changes the generator → Python;
5. both followers' outputs (`follower_tick`) into the reference bus.

Every Python case is detected before anything is changed (step 1 is idempotent), so the general
path then runs the whole step as if the compiled one had not been tried.
"""

from __future__ import annotations

import math

import numpy as np

from fc.jit import jit, py_hypot
from fc.state import Estimate
from fc.vehicle.reference import _T_PENDING, _T_PENDING_NOW, _T_PENDING_SP, _T_BLEND, follower_tick
from fc.vehicle.setpoints import (
    ROW_BLOCK,
    ROW_KIND,
    ROW_YAW,
    ROW_YAW_RATE,
    TL_APPLIED_SEQ,
    TL_APPLIED_TIME,
    TL_HAS_APPLIED,
    TL_HEAD,
    TL_LAST_RECEIVE,
    TL_TAIL,
    timeline_advance,
)

# Results.
STEADY = 0  # the step is done: the reference holds this step's output
STALE_STREAM = 1  # offboard loss: the general path switches mode
LAND_CANDIDATE = 2  # the land detector starts timing: the general path
OTHER_SETPOINT = 3  # the setpoint due now is not a full-state one with heading and rate

# Slots of the commander's integer vector (shared with Commander's properties).
CI_REF_TIME, CI_OFFBOARD_SEQ, CI_HAS_YAW_SP, CI_YAW_SP_TIME, CI_LOSS_TIMEOUT = range(5)
CI_SIZE = 5
# Slots of the commander's float vector.
CF_YAW_SP_RATE, CF_LAND_VZ, CF_LAND_VXY, CF_LAND_RATIO, CF_HOVER = range(5)
CF_SIZE = 5
# Where the estimate's fields are in its bus (passed in: a cached kernel must not hold another
# module's layout): position, velocity, rotor speeds.
EST_POSITION, EST_VELOCITY, EST_ROTOR = range(3)
EST_SLOTS = np.array([Estimate.RECORD.span(f"estimate.{name}").start
                      for name in ("position_ned_m", "velocity_ned_m_s", "rotor_speed_rad_s")], dtype=np.int64)
_FULL_STATE = 2.0
_YAW_ACCEL_MAX_GAP_US = 100_000


@jit
def _pend(clock, setpoint_time_us, now_us):
    """`FullStateFollower._pend` with blend (steady offboard always blends)."""
    clock[_T_PENDING] = 1
    clock[_T_PENDING_SP] = setpoint_time_us
    clock[_T_PENDING_NOW] = now_us
    clock[_T_BLEND] = 1


@jit
def offboard_follow_step(now_us, est, est_slots, last_position, ints, floats,
                         tl_times, tl_seqs, tl_rows, tl_state, tl_applied,
                         f_state, f_corr, f_gains, f_work, f_clock, ref_rows,
                         y_state, y_corr, y_gains, y_work, y_clock, ref_yaw_rows):
    """One steady step (see the module docstring); returns STEADY or why the general path must
    take it."""
    pos, vel, rotor = est_slots[EST_POSITION], est_slots[EST_VELOCITY], est_slots[EST_ROTOR]
    for i in range(3):
        last_position[i] = est[pos + i]
    # 2. freshness, as SetpointTimeline.fresh (after applying what is due, which `current`
    #    does first; the same entry is applied again below, so peek without committing)
    head, tail = tl_state[TL_HEAD], tl_state[TL_TAIL]
    due = -1
    while head < tail and tl_times[head] <= now_us:
        due = head
        head += 1
    if due >= 0:
        applied_time = tl_times[due]
    elif tl_state[TL_HAS_APPLIED]:
        applied_time = tl_state[TL_APPLIED_TIME]
    else:
        return STALE_STREAM
    timeout = ints[CI_LOSS_TIMEOUT]
    last = tl_state[TL_LAST_RECEIVE]
    if not (now_us - applied_time <= timeout and last >= 0 and now_us - last <= timeout):
        return STALE_STREAM
    # 3. land detector candidate (LandDetector.landed with the thrust criterion)
    w0, w1, w2, w3 = est[rotor], est[rotor + 1], est[rotor + 2], est[rotor + 3]
    mean_sq = 0.0 + w0 * w0
    mean_sq += w1 * w1
    mean_sq += w2 * w2
    mean_sq += w3 * w3
    hover = floats[CF_HOVER]
    ratio = mean_sq / 4 / (hover * hover)
    low_thrust = ratio < floats[CF_LAND_RATIO]
    vx, vy, vz = est[vel], est[vel + 1], est[vel + 2]
    if abs(vz) < floats[CF_LAND_VZ] and py_hypot(vx, vy) < floats[CF_LAND_VXY] and low_thrust:
        return LAND_CANDIDATE
    # 4. the setpoint due now (Commander._apply_offboard, steady case)
    if due < 0 and tl_state[TL_APPLIED_SEQ] != ints[CI_OFFBOARD_SEQ]:
        return OTHER_SETPOINT  # the applied one is to be applied again (Offboard re-entered)
    if due >= 0 and tl_seqs[due] != ints[CI_OFFBOARD_SEQ]:
        row = tl_rows[due]
        if not (row[ROW_KIND] == _FULL_STATE and math.isfinite(row[ROW_YAW]) and math.isfinite(row[ROW_YAW_RATE])):
            return OTHER_SETPOINT
        timeline_advance(tl_times, tl_seqs, tl_rows, tl_state, tl_applied, now_us)
        apply_us = tl_state[TL_APPLIED_TIME]
        ints[CI_OFFBOARD_SEQ] = tl_seqs[due]
        sp = f_work[3]
        for k in range(3):
            for i in range(3):
                sp[k, i] = tl_applied[ROW_BLOCK + 3 * k + i]
        _pend(f_clock, apply_us, now_us)
        yaw_rate = tl_applied[ROW_YAW_RATE]
        yaw_accel = 0.0
        if ints[CI_HAS_YAW_SP] and 0 < apply_us - ints[CI_YAW_SP_TIME] <= _YAW_ACCEL_MAX_GAP_US:
            yaw_accel = (yaw_rate - floats[CF_YAW_SP_RATE]) / ((apply_us - ints[CI_YAW_SP_TIME]) * 1e-6)
        ints[CI_HAS_YAW_SP] = 1
        ints[CI_YAW_SP_TIME] = apply_us
        floats[CF_YAW_SP_RATE] = yaw_rate
        ysp = y_work[3]
        ysp[0, 0], ysp[1, 0], ysp[2, 0] = tl_applied[ROW_YAW], yaw_rate, yaw_accel
        _pend(y_clock, apply_us, now_us)
    elif due >= 0:
        timeline_advance(tl_times, tl_seqs, tl_rows, tl_state, tl_applied, now_us)  # (already applied)
    # 5. the generators' outputs (Commander._run_generators with both followers)
    follower_tick(f_state, f_corr, f_gains, f_work, f_clock, False, now_us, ref_rows)
    follower_tick(y_state, y_corr, y_gains, y_work, y_clock, True, now_us, ref_yaw_rows)
    ints[CI_REF_TIME] = now_us
    return STEADY


def warm_up() -> None:
    """Load the kernel (numba cache, or compile) before the first control step."""
    from fc.vehicle.setpoints import ROW_WIDTH, TL_STATE_SIZE

    est = np.zeros(40)
    ints, floats = np.zeros(CI_SIZE, np.int64), np.ones(CF_SIZE)
    state = np.zeros(TL_STATE_SIZE, np.int64)
    offboard_follow_step(0, est, np.array([0, 3, 6], np.int64), np.zeros(3), ints, floats,
                         np.zeros(4, np.int64), np.zeros(4, np.int64), np.zeros((4, ROW_WIDTH)), state, np.zeros(ROW_WIDTH),
                         np.zeros((8, 3)), np.zeros((9, 3)), np.ones(4), np.zeros((4, 3, 3)), np.zeros(10, np.int64),
                         np.zeros((3, 3)), np.zeros((8, 1)), np.zeros((9, 1)), np.ones(4), np.zeros((4, 3, 1)),
                         np.zeros(10, np.int64), np.zeros((3, 1)))
