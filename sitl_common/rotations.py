"""Frame conventions and rotations (NED inertial, FRD body, ZYX Euler, Hamilton quaternions).

Quaternions are (w, x, y, z) and rotate body vectors into the inertial frame, as MAVLink's
ODOMETRY and HIL_STATE_QUATERNION expect. Functions take and return plain numpy arrays and use
only operations numba supports, so the plant's compiled physics calls the same code.
"""

from __future__ import annotations

import math

import numpy as np


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """L_IB (body → inertial) from a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty((3, 3))
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """L_IB = Rz(ψ) Ry(θ) Rx(φ) (docs/plant.md, "Frames")."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out = np.empty((3, 3))
    out[0, 0] = cp * cy
    out[0, 1] = sr * sp * cy - cr * sy
    out[0, 2] = cr * sp * cy + sr * sy
    out[1, 0] = cp * sy
    out[1, 1] = sr * sp * sy + cr * cy
    out[1, 2] = cr * sp * sy - sr * cy
    out[2, 0] = -sp
    out[2, 1] = sr * cp
    out[2, 2] = cr * cp
    return out


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the ZYX Euler angles."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    out = np.empty(4)
    out[0] = cr * cp * cy + sr * sp * sy
    out[1] = sr * cp * cy - cr * sp * sy
    out[2] = cr * sp * cy + sr * cp * sy
    out[3] = cr * cp * sy - sr * sp * cy
    return out


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) in rad; pitch clamped to ±90° at the singularity."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty(3)
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = 2.0 * (w * y - z * x)
    out[1] = math.asin(min(1.0, max(-1.0, sin_pitch)))
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


def euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """E(η) of Eq. (32a): η̇ = E(η) Ω. Singular at pitch = ±90°."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    out = np.empty((3, 3))
    out[0, 0] = 1.0
    out[0, 1] = sr * tp
    out[0, 2] = cr * tp
    out[1, 0] = 0.0
    out[1, 1] = cr
    out[1, 2] = -sr
    out[2, 0] = 0.0
    out[2, 1] = sr / cp
    out[2, 2] = cr / cp
    return out


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
