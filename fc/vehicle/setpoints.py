"""Offboard setpoints from SET_POSITION_TARGET_LOCAL_NED (84), and a timeline that applies them at
the right FC time.

Parsing follows PX4's mavlink_receiver (``handle_message_set_position_target_local_ned``): a set
``type_mask`` bit means *ignore* (x 1, y 2, z 4, vx 8, vy 16, vz 32, ax 64, ay 128, az 256,
force 512, yaw 1024, yaw_rate 2048); ignored fields become NaN. Supported frames:
MAV_FRAME_LOCAL_NED (1) and MAV_FRAME_BODY_NED (8) for velocity setpoints (PX4 reads only
velocity/acceleration in BODY_NED; it is what MAVSDK's ``set_velocity_body`` sends). Anything PX4 rejects, or that this FC cannot turn into
a continuous reference, raises ``SetpointError(reason)``; the FC sends the reason as STATUSTEXT.

Accepted combinations (each of position, velocity, acceleration is used on all three axes or on
none — PX4's position controller also refuses a NaN x with a finite y):

* position (mask 2552 from MAVSDK ``set_position_ned``: x, y, z, yaw) → ``POSITION``;
* velocity (mask 2503 from MAVSDK ``set_velocity_ned``: vx, vy, vz, yaw; 1479 in BODY_NED from
  ``set_velocity_body``: vx, vy, vz, yaw_rate) → ``VELOCITY``;
* position + velocity (mask 2496 from MAVSDK ``set_position_velocity_ned``) or position +
  velocity + acceleration (mask 2048 or 3072) → ``FULL_STATE``: the velocity (and acceleration)
  are the feed-forward of a streamed trajectory; a missing acceleration is taken as 0.

Rejected with a reason: acceleration without position and velocity (PX4 accepts acceleration-only
and velocity+acceleration setpoints and integrates nothing; this FC's outer loop tracks a position
reference, and integrating a commanded acceleration open loop into one would drift — use
velocity or full-state setpoints), position + acceleration without velocity, the force bit with
acceleration used (PX4: "force not supported"; without acceleration the bit means nothing and,
as in PX4, is ignored), NaN/inf in a used field, partial groups, no position/velocity/accel at all,
other frames, and position in BODY_NED (PX4 drops it silently; an error is clearer).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fc.jit import jit
from sitl_common.rotations import quat_to_euler

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

IGNORE_X = 1
IGNORE_Y = 2
IGNORE_Z = 4
IGNORE_VX = 8
IGNORE_VY = 16
IGNORE_VZ = 32
IGNORE_AX = 64
IGNORE_AY = 128
IGNORE_AZ = 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

# Masks MAVSDK's offboard plugin sends (src/mavsdk/plugins/offboard/offboard_impl.cpp).
MAVSDK_POSITION_NED_MASK = 2552  # vx vy vz ax ay az yaw_rate ignored
MAVSDK_VELOCITY_NED_MASK = 2503  # x y z ax ay az yaw_rate ignored
MAVSDK_POSITION_VELOCITY_NED_MASK = 2496  # ax ay az yaw_rate ignored
MAVSDK_VELOCITY_BODY_MASK = 1479  # x y z ax ay az yaw ignored (frame BODY_NED)
MAVSDK_ACCELERATION_NED_MASK = 3135  # x y z vx vy vz yaw yaw_rate ignored

_POSITION_BITS = (IGNORE_X, IGNORE_Y, IGNORE_Z)
_VELOCITY_BITS = (IGNORE_VX, IGNORE_VY, IGNORE_VZ)
_ACCEL_BITS = (IGNORE_AX, IGNORE_AY, IGNORE_AZ)


class SetpointError(ValueError):
    """A setpoint the FC refuses; ``reason`` is short enough for a STATUSTEXT (50 chars)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class SetpointKind(enum.Enum):
    POSITION = "position"  # p (+ yaw / yaw rate): smoothed toward p
    VELOCITY = "velocity"  # v (+ yaw / yaw rate): smoothed toward v
    FULL_STATE = "full_state"  # p, v, a: followed (extrapolated), see reference.FullStateFollower
    # SET_ATTITUDE_TARGET (82): the rows of the block hold, instead of p, v, a, the attitude
    # (φ, θ, ψ; NaN for BODY_RATE), the body rates (p, q, r; NaN where ignored) and
    # [thrust ∈ [0, 1], 0, 0] (`attitude_euler_rad`, `body_rate_rad_s`, `thrust`).
    ATTITUDE = "attitude"  # φ, θ, ψ (+ body yaw rate) and thrust → the inner loop, no outer loop
    BODY_RATE = "body_rate"  # p, q, r and thrust, integrated into an attitude (Commander)


_NAN3 = (math.nan, math.nan, math.nan)


class OffboardSetpoint:
    """One parsed setpoint in local NED. Ignored fields are NaN; the arrays are read-only and the
    object is immutable (an identity, not an ambiguous array comparison)."""

    __slots__ = ("kind", "block", "position_ned_m", "velocity_ned_m_s", "accel_ned_m_s2", "yaw_rad", "yaw_rate_rad_s",
                 "type_mask", "frame", "time_boot_ms")

    def __init__(self, kind: SetpointKind, position_ned_m: Any = _NAN3, velocity_ned_m_s: Any = _NAN3,
                 accel_ned_m_s2: Any = _NAN3, yaw_rad: float = math.nan, yaw_rate_rad_s: float = math.nan,
                 type_mask: int = 0, frame: int = MAV_FRAME_LOCAL_NED, time_boot_ms: int = 0) -> None:
        block = np.empty((3, 3))
        block[0], block[1], block[2] = (np.asarray(v, dtype=float).reshape(3)
                                        for v in (position_ned_m, velocity_ned_m_s, accel_ned_m_s2))
        self._init(kind, block, yaw_rad, yaw_rate_rad_s, type_mask, frame, time_boot_ms)

    @classmethod
    def from_block(cls, kind: SetpointKind, block: np.ndarray, yaw_rad: float, yaw_rate_rad_s: float,
                   type_mask: int, frame: int, time_boot_ms: int) -> OffboardSetpoint:
        """From a (3, 3) array of p, v, a rows (taken over, made read-only): the fast path's."""
        sp = cls.__new__(cls)
        sp._init(kind, block, yaw_rad, yaw_rate_rad_s, type_mask, frame, time_boot_ms)
        return sp

    def _init(self, kind, block, yaw_rad, yaw_rate_rad_s, type_mask, frame, time_boot_ms) -> None:
        block.flags.writeable = False
        put = object.__setattr__
        put(self, "kind", kind)
        put(self, "block", block)  # rows p, v, a (read-only)
        put(self, "position_ned_m", block[0])
        put(self, "velocity_ned_m_s", block[1])
        put(self, "accel_ned_m_s2", block[2])
        put(self, "yaw_rad", float(yaw_rad))
        put(self, "yaw_rate_rad_s", float(yaw_rate_rad_s))
        put(self, "type_mask", int(type_mask))
        put(self, "frame", int(frame))
        put(self, "time_boot_ms", int(time_boot_ms))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"OffboardSetpoint is immutable (cannot set {name})")

    @property
    def uses_position(self) -> bool:
        return bool(np.all(np.isfinite(self.position_ned_m)))

    @property
    def uses_velocity(self) -> bool:
        return bool(np.all(np.isfinite(self.velocity_ned_m_s)))

    @property
    def uses_accel(self) -> bool:
        return bool(np.all(np.isfinite(self.accel_ned_m_s2)))

    @property
    def uses_yaw(self) -> bool:
        return math.isfinite(self.yaw_rad)

    @property
    def uses_yaw_rate(self) -> bool:
        return math.isfinite(self.yaw_rate_rad_s)

    @property
    def attitude_euler_rad(self) -> np.ndarray:
        """ATTITUDE: (φ, θ, ψ) of the setpoint's quaternion, ZYX (block row 0)."""
        return self.block[0]

    @property
    def body_rate_rad_s(self) -> np.ndarray:
        """ATTITUDE, BODY_RATE: the body rates (p, q, r), NaN where ignored (block row 1)."""
        return self.block[1]

    @property
    def thrust(self) -> float:
        """ATTITUDE, BODY_RATE: collective thrust, a fraction of the rotors' maximum, [0, 1]."""
        return float(self.block[2, 0])


def _group(mask: int, bits: tuple[int, int, int], values: tuple[float, float, float], name: str) -> bool:
    """True if the group (x, y, z of one quantity) is used; all-or-nothing and finite."""
    used = [not (mask & b) for b in bits]
    if not any(used):
        return False
    if not all(used):
        raise SetpointError(f"partial {name} (use all of x,y,z or none)")
    if not all(math.isfinite(v) for v in values):
        raise SetpointError(f"non-finite {name}")
    return True


def parse_set_position_target_local_ned(msg: Any, vehicle_yaw_rad: float = 0.0) -> OffboardSetpoint:
    """Turn a pymavlink SET_POSITION_TARGET_LOCAL_NED into an ``OffboardSetpoint`` or raise.

    ``vehicle_yaw_rad`` rotates a BODY_NED velocity into NED. PX4 rotates it by the
    full attitude; this FC uses the heading only, so a pitched vehicle's "forward" stays level
    (the setpoint does not acquire a vertical component from the vehicle's own tilt).
    Target system/component filtering is the caller's job (it knows its ids).
    """
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_NED):
        raise SetpointError(f"frame {frame} unsupported (LOCAL_NED, BODY_NED)")
    use_p = _group(mask, _POSITION_BITS, (msg.x, msg.y, msg.z), "position")
    use_v = _group(mask, _VELOCITY_BITS, (msg.vx, msg.vy, msg.vz), "velocity")
    use_a = _group(mask, _ACCEL_BITS, (msg.afx, msg.afy, msg.afz), "acceleration")
    if use_a and mask & FORCE_SET:
        raise SetpointError("force setpoints not supported")
    use_yaw = not (mask & IGNORE_YAW)
    use_yaw_rate = not (mask & IGNORE_YAW_RATE)
    if use_yaw and not math.isfinite(msg.yaw):
        raise SetpointError("non-finite yaw")
    if use_yaw_rate and not math.isfinite(msg.yaw_rate):
        raise SetpointError("non-finite yaw rate")
    if frame == MAV_FRAME_BODY_NED and use_p:
        raise SetpointError("position in BODY_NED unsupported")

    if use_p and use_v:
        kind = SetpointKind.FULL_STATE
    elif use_p and use_a:
        raise SetpointError("accel feed-forward needs velocity")
    elif use_p:
        kind = SetpointKind.POSITION
    elif use_v and use_a:
        raise SetpointError("velocity+accel without position unsupported")
    elif use_v:
        kind = SetpointKind.VELOCITY
    elif use_a:
        raise SetpointError("acceleration-only setpoints unsupported")
    else:
        raise SetpointError("no position, velocity or acceleration")

    nan3 = [math.nan] * 3
    p = [msg.x, msg.y, msg.z] if use_p else nan3
    v = np.array([msg.vx, msg.vy, msg.vz], dtype=float) if use_v else np.array(nan3)
    if kind is SetpointKind.FULL_STATE:
        a = np.array([msg.afx, msg.afy, msg.afz], dtype=float) if use_a else np.zeros(3)
    else:
        a = np.array(nan3)
    if frame == MAV_FRAME_BODY_NED:
        c, s = math.cos(vehicle_yaw_rad), math.sin(vehicle_yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        if use_v:
            v = rot @ v
    return OffboardSetpoint(
        kind=kind,
        position_ned_m=p,
        velocity_ned_m_s=v,
        accel_ned_m_s2=a,
        yaw_rad=float(msg.yaw) if use_yaw else math.nan,
        yaw_rate_rad_s=float(msg.yaw_rate) if use_yaw_rate else math.nan,
        type_mask=mask,
        frame=frame,
        time_boot_ms=int(msg.time_boot_ms),
    )


# SET_ATTITUDE_TARGET type_mask bits (a set bit means ignore, except THRUST_BODY_SET).
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_THRUST_BODY_SET = 32
ATT_IGNORE_THROTTLE = 64
ATT_IGNORE_ATTITUDE = 128
MAVSDK_ATTITUDE_MASK = 7  # offboard.set_attitude: body rates ignored
MAVSDK_ATTITUDE_RATE_MASK = 128  # offboard.set_attitude_rate: attitude ignored


def parse_set_attitude_target(msg: Any) -> OffboardSetpoint:
    """Turn a pymavlink SET_ATTITUDE_TARGET into an ATTITUDE or BODY_RATE setpoint, or raise.

    As PX4's mavlink_receiver (``handle_message_set_attitude_target``): the attitude is used
    unless bit 128 is set, the body yaw rate then being its yaw feed-forward unless bit 4; with
    the attitude ignored, the body rates are used if neither roll (1) nor pitch (2) is ignored
    (an ignored yaw rate is 0). The thrust is ``thrust`` (collective, [0, 1]), or with bit 32
    ``thrust_body`` (MAVLink 2 extension, body FRD, normalised: only its −z part can be flown by
    a quadrotor). Refused where PX4 would fly something this FC cannot (or should not): the
    throttle ignored (PX4 then commands zero thrust: a vehicle in flight would fall), neither
    attitude nor roll and pitch rates, a thrust outside [0, 1], a sideways ``thrust_body``, a
    quaternion far from unit length, NaN or ±inf in a used field.
    """
    mask = int(msg.type_mask)
    use_attitude = not (mask & ATT_IGNORE_ATTITUDE)
    use_rates = not (mask & ATT_IGNORE_ROLL_RATE) and not (mask & ATT_IGNORE_PITCH_RATE)
    if not use_attitude and not use_rates:
        raise SetpointError("no attitude and no roll/pitch rates")
    if mask & ATT_IGNORE_THROTTLE:
        raise SetpointError("thrust ignored (a setpoint needs thrust)")
    if mask & ATT_THRUST_BODY_SET:
        body = [float(v) for v in getattr(msg, "thrust_body", (0.0, 0.0, 0.0))]
        if not all(math.isfinite(v) for v in body):
            raise SetpointError("non-finite thrust_body")
        if abs(body[0]) > 1e-6 or abs(body[1]) > 1e-6:
            raise SetpointError("thrust_body x/y unsupported (quadrotor)")
        thrust = -body[2]
    else:
        thrust = float(msg.thrust)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise SetpointError(f"thrust must be in [0, 1], got {thrust:.3g}")
    rates = [math.nan] * 3
    euler = [math.nan] * 3
    if use_attitude:
        q = [float(v) for v in msg.q]
        if not all(math.isfinite(v) for v in q):
            raise SetpointError("non-finite quaternion")
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > 0.05:
            raise SetpointError(f"quaternion not unit length ({norm:.3g})")
        euler = quat_to_euler(np.array(q) / norm).tolist()
        if not mask & ATT_IGNORE_YAW_RATE:
            rates[2] = float(msg.body_yaw_rate)
        kind = SetpointKind.ATTITUDE
    else:
        rates = [float(msg.body_roll_rate), float(msg.body_pitch_rate),
                 0.0 if mask & ATT_IGNORE_YAW_RATE else float(msg.body_yaw_rate)]
        kind = SetpointKind.BODY_RATE
    used = rates if kind is SetpointKind.BODY_RATE else rates[2:] if not mask & ATT_IGNORE_YAW_RATE else []
    if not all(math.isfinite(v) for v in used):
        raise SetpointError("non-finite body rate")
    block = np.array([euler, rates, [thrust, 0.0, 0.0]], dtype=float)
    return OffboardSetpoint.from_block(kind, block, euler[2], rates[2], mask, MAV_FRAME_BODY_NED,
                                       int(msg.time_boot_ms))


def apply_time_us(time_boot_ms: int, now_us: int, scripted: bool) -> int:
    """When a received setpoint applies: in a scripted session its ``time_boot_ms`` is the FC time
    it is meant for (deterministic replay, independent of transport delay); otherwise on receipt."""
    return int(time_boot_ms) * 1000 if scripted else int(now_us)


@dataclass(frozen=True)
class TimedSetpoint:
    apply_time_us: int
    sequence: int  # push order: among equal apply times the later push wins
    setpoint: OffboardSetpoint


# A setpoint as one float64 row of the timeline (what the compiled follow step reads):
# kind code, p, v, a, yaw, yaw rate, type_mask, frame, time_boot_ms.
KIND_CODES = {SetpointKind.POSITION: 0, SetpointKind.VELOCITY: 1, SetpointKind.FULL_STATE: 2,
              SetpointKind.ATTITUDE: 3, SetpointKind.BODY_RATE: 4}
_KINDS_BY_CODE = {code: kind for kind, code in KIND_CODES.items()}
ROW_KIND, ROW_BLOCK, ROW_YAW, ROW_YAW_RATE, ROW_MASK, ROW_FRAME, ROW_TIME_BOOT_MS = 0, 1, 10, 11, 12, 13, 14
ROW_WIDTH = 15
# Slots of the timeline's integer state vector.
TL_HEAD, TL_TAIL, TL_HAS_APPLIED, TL_APPLIED_TIME, TL_APPLIED_SEQ, TL_SEQUENCE, TL_LAST_RECEIVE = range(7)
TL_STATE_SIZE = 7


def setpoint_row(setpoint: OffboardSetpoint, out: np.ndarray) -> None:
    out[ROW_KIND] = KIND_CODES[setpoint.kind]
    out[ROW_BLOCK:ROW_BLOCK + 9] = setpoint.block.reshape(9)
    out[ROW_YAW], out[ROW_YAW_RATE] = setpoint.yaw_rad, setpoint.yaw_rate_rad_s
    out[ROW_MASK], out[ROW_FRAME], out[ROW_TIME_BOOT_MS] = setpoint.type_mask, setpoint.frame, setpoint.time_boot_ms


def setpoint_from_row(row: np.ndarray) -> OffboardSetpoint:
    return OffboardSetpoint.from_block(_KINDS_BY_CODE[int(row[ROW_KIND])], row[ROW_BLOCK:ROW_BLOCK + 9].reshape(3, 3).copy(),
                                       row[ROW_YAW], row[ROW_YAW_RATE], int(row[ROW_MASK]), int(row[ROW_FRAME]),
                                       int(row[ROW_TIME_BOOT_MS]))


@jit
def timeline_advance(times, seqs, rows, state, applied_row, now_us):
    """Apply the latest pending setpoint due at now_us (apply time ≤ now): it becomes the applied
    one (its row copied to `applied_row`) and it and everything older leave the queue. Returns
    True if a new setpoint was applied."""
    head, tail = state[TL_HEAD], state[TL_TAIL]
    if head >= tail or times[head] > now_us:
        return False
    while head + 1 < tail and times[head + 1] <= now_us:
        head += 1
    for k in range(rows.shape[1]):
        applied_row[k] = rows[head, k]
    state[TL_HAS_APPLIED] = 1
    state[TL_APPLIED_TIME] = times[head]
    state[TL_APPLIED_SEQ] = seqs[head]
    state[TL_HEAD] = head + 1
    return True


class SetpointTimeline:
    """Setpoints keyed by the FC time at which they apply.

    ``current(now)`` returns the latest setpoint with apply time ≤ now and drops everything older,
    so a scripted run that streams (or pre-loads) setpoints ahead of time replays identically
    whatever the transport delay.

    Freshness (the offboard-loss failsafe, `fresh`) judges what arrives and when, as PX4 does:
    the stream is alive while the last setpoint *arrived* within the timeout, and the setpoint
    in force is itself no older than the timeout. With setpoints applied on receipt both are
    PX4's "time since the last offboard message"; a scripted queue that reaches far ahead does
    not hide a link that went silent (its arrivals stop), and a queue that runs dry does not hide
    a stream that stopped covering the present.

    Storage: parallel arrays (apply times, push sequence numbers, rows in the `setpoint_row`
    layout) with the pending entries at [head, tail), kept sorted by (apply time, push order).
    Setpoints nearly always arrive in order, so a push is an append and applying pops from the
    front; the compiled follow step (fc.vehicle.commander) reads the same arrays.
    """

    def __init__(self, max_pending: int = 200_000, capacity: int = 1024):
        self._max_pending = max_pending
        self.times = np.zeros(capacity, np.int64)
        self.seqs = np.zeros(capacity, np.int64)
        self.rows = np.zeros((capacity, ROW_WIDTH))
        self.state = np.zeros(TL_STATE_SIZE, np.int64)
        self.state[TL_LAST_RECEIVE] = -1
        self.applied_row = np.zeros(ROW_WIDTH)
        self._applied: TimedSetpoint | None = None  # the object of the applied row, built on demand
        self.version = 0

    # ------------------------------------------------------------------ queue
    def _room(self, extra: int) -> None:
        """Make room for `extra` more entries at the tail (compact, or grow)."""
        st = self.state
        head, tail = int(st[TL_HEAD]), int(st[TL_TAIL])
        if tail + extra <= self.times.size:
            return
        n = tail - head
        size = self.times.size
        while n + extra > size // 2:
            size *= 2
        if size != self.times.size:
            times, seqs, rows = np.zeros(size, np.int64), np.zeros(size, np.int64), np.zeros((size, ROW_WIDTH))
            self.version += 1  # new arrays (compiled steps that hold the old ones re-read them)
        else:
            times, seqs, rows = self.times, self.seqs, self.rows
        times[:n], seqs[:n], rows[:n] = self.times[head:tail], self.seqs[head:tail], self.rows[head:tail]
        self.times, self.seqs, self.rows = times, seqs, rows
        st[TL_HEAD], st[TL_TAIL] = 0, n

    def _refusal(self, apply_time_us: int) -> str:
        st = self.state
        if st[TL_HAS_APPLIED] and apply_time_us < st[TL_APPLIED_TIME]:
            return "setpoint older than the applied one"
        if st[TL_TAIL] - st[TL_HEAD] >= self._max_pending:
            return "setpoint buffer full"
        return ""

    def push(self, setpoint: OffboardSetpoint, apply_time_us: int, receive_time_us: int | None = None) -> tuple[bool, str]:
        """Queue a setpoint. Refused: older than the one already applied (it could never apply),
        or the buffer is full."""
        apply_time_us = int(apply_time_us)
        reason = self._refusal(apply_time_us)
        if reason:
            return False, reason
        self._room(1)
        st = self.state
        head, tail = int(st[TL_HEAD]), int(st[TL_TAIL])
        st[TL_SEQUENCE] += 1
        at = tail
        if tail > head and self.times[tail - 1] > apply_time_us:  # out of order (rare): keep sorted
            at = head + int(np.searchsorted(self.times[head:tail], apply_time_us, side="right"))
            self.times[at + 1:tail + 1] = self.times[at:tail].copy()
            self.seqs[at + 1:tail + 1] = self.seqs[at:tail].copy()
            self.rows[at + 1:tail + 1] = self.rows[at:tail].copy()
        self.times[at] = apply_time_us
        self.seqs[at] = st[TL_SEQUENCE]
        setpoint_row(setpoint, self.rows[at])
        st[TL_TAIL] = tail + 1
        st[TL_LAST_RECEIVE] = apply_time_us if receive_time_us is None else int(receive_time_us)
        return True, ""

    def push_rows(self, apply_times_us: np.ndarray, rows: np.ndarray, receive_time_us: int) -> bool:
        """Queue setpoint rows in bulk (the `setpoint_row` layout) if they can all be appended as
        they are: in order, none older than the applied one or the queue's last, room for all.
        Returns False (nothing queued) otherwise; then push them one by one."""
        n = apply_times_us.shape[0]
        st = self.state
        if n == 0 or st[TL_TAIL] - st[TL_HEAD] + n > self._max_pending:
            return False
        first = int(apply_times_us[0])
        if (st[TL_HAS_APPLIED] and first < st[TL_APPLIED_TIME]) or np.any(np.diff(apply_times_us) < 0):
            return False
        if st[TL_TAIL] > st[TL_HEAD] and self.times[st[TL_TAIL] - 1] > first:
            return False
        self._room(n)
        tail = int(st[TL_TAIL])
        self.times[tail:tail + n] = apply_times_us
        self.seqs[tail:tail + n] = np.arange(st[TL_SEQUENCE] + 1, st[TL_SEQUENCE] + 1 + n)
        self.rows[tail:tail + n] = rows
        st[TL_SEQUENCE] += n
        st[TL_TAIL] = tail + n
        st[TL_LAST_RECEIVE] = int(receive_time_us)
        return True

    # ------------------------------------------------------------------ applying
    def current(self, now_us: int) -> TimedSetpoint | None:
        """Latest setpoint due at ``now_us`` (None if none ever was); older ones are dropped."""
        timeline_advance(self.times, self.seqs, self.rows, self.state, self.applied_row, now_us)
        st = self.state
        if not st[TL_HAS_APPLIED]:
            return None
        applied = self._applied
        if applied is None or applied.sequence != st[TL_APPLIED_SEQ]:
            applied = self._applied = TimedSetpoint(int(st[TL_APPLIED_TIME]), int(st[TL_APPLIED_SEQ]),
                                                    setpoint_from_row(self.applied_row))
        return applied

    def age_us(self, now_us: int) -> int | None:
        """Age of the setpoint applying at ``now_us``; None if none ever applied."""
        cur = self.current(now_us)
        return None if cur is None else now_us - cur.apply_time_us

    def fresh(self, now_us: int, timeout_us: int) -> bool:
        """The stream is alive at ``now_us`` (see the class docstring): the last setpoint arrived
        at most ``timeout_us`` ago and the one in force applies since at most that long."""
        age = self.age_us(now_us)
        last = int(self.state[TL_LAST_RECEIVE])
        return age is not None and age <= timeout_us and last >= 0 and now_us - last <= timeout_us

    @property
    def last_receive_us(self) -> int:
        """FC time at which the last setpoint arrived (−1: none yet)."""
        return int(self.state[TL_LAST_RECEIVE])

    @property
    def pending(self) -> int:
        return int(self.state[TL_TAIL] - self.state[TL_HEAD])

    def pending_entries(self) -> list[tuple[int, int, OffboardSetpoint]]:
        """(apply time, push sequence, setpoint) of every pending entry, in order."""
        head, tail = int(self.state[TL_HEAD]), int(self.state[TL_TAIL])
        return [(int(self.times[i]), int(self.seqs[i]), setpoint_from_row(self.rows[i])) for i in range(head, tail)]

    def clear(self) -> None:
        st = self.state
        st[TL_HEAD] = st[TL_TAIL] = 0
        st[TL_HAS_APPLIED] = 0
        self._applied = None
