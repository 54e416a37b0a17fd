"""Euler-angle kinematics of the rotational loop: E(η) of the paper's Eq. (32a), its derivative,
and η̇ = E(η) Ω.

One home for these equations: the FC's inner loop (`fc.quadrotor.rotational.inner_loop_signals`,
one step) and the ground's metrics (`euler_rates`, a whole logged trajectory) call the same
compiled functions, so the metrics differentiate the attitude exactly as the controller did.
ZYX angles η = (φ, θ, ψ), body rates Ω = (p, q, r); E is singular at θ = ±90° (docs/controller.md).
"""

from __future__ import annotations

import math

import numpy as np

from sitl_common.jit import jit


@jit
def euler_rate_matrix_and_derivative(roll, pitch, roll_rate, pitch_rate, e_out, e_dot_out):
    """E(η) of Eq. (32a) and its time derivative Ė = ∂E/∂φ φ̇ + ∂E/∂θ θ̇ (both 3 × 3)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    tp = sp / cp
    sec2 = 1.0 / (cp * cp)
    e_out[0, 0], e_out[0, 1], e_out[0, 2] = 1.0, sr * tp, cr * tp
    e_out[1, 0], e_out[1, 1], e_out[1, 2] = 0.0, cr, -sr
    e_out[2, 0], e_out[2, 1], e_out[2, 2] = 0.0, sr / cp, cr / cp
    e_dot_out[0, 0] = 0.0
    e_dot_out[0, 1] = cr * tp * roll_rate + sr * sec2 * pitch_rate
    e_dot_out[0, 2] = -sr * tp * roll_rate + cr * sec2 * pitch_rate
    e_dot_out[1, 0] = 0.0
    e_dot_out[1, 1] = -sr * roll_rate
    e_dot_out[1, 2] = -cr * roll_rate
    e_dot_out[2, 0] = 0.0
    e_dot_out[2, 1] = cr / cp * roll_rate + sr * sp * sec2 * pitch_rate
    e_dot_out[2, 2] = -sr / cp * roll_rate + cr * sp * sec2 * pitch_rate


@jit
def matvec_add(m, x, offset, out):
    """out = offset + m x (3 × 3, 3-vectors); `offset` None means zero."""
    for i in range(3):
        total = m[i, 0] * x[0] + m[i, 1] * x[1] + m[i, 2] * x[2]
        out[i] = total if offset is None else offset[i] + total


@jit
def euler_rates(euler, rate, out):
    """η̇ = E(η) Ω for every row of (n, 3) arrays of angles [rad] and body rates [rad/s], into
    `out` [rad/s]: the same operations, in the same order, as the inner loop's step, so each row
    is bit-identical to the η̇ the FC computed from the same η and Ω. NaN in, NaN out."""
    e_mat = np.empty((3, 3))
    e_dot_mat = np.empty((3, 3))
    for k in range(euler.shape[0]):
        euler_rate_matrix_and_derivative(euler[k, 0], euler[k, 1], 0.0, 0.0, e_mat, e_dot_mat)
        matvec_add(e_mat, rate[k], None, out[k])
