"""The nonsingular terminal sliding surface: paper Eq. (3), its derivative Eq. (4), and t_s.

All functions are element-wise over channels. Inputs may carry leading axes (a whole trajectory
of shape (N, n)); the per-channel gains broadcast against the last axis.

Numerics: `sig(x, a)` for a > 0 is exactly 0 at x = ±0 with no floating-point warning, because
0.0 ** a = 0 for a > 0 and no negative power is ever formed. NaN propagates (NaN ** a = NaN and
copysign keeps the NaN), so a NaN input never turns into a finite output.

`out` arguments, where offered, let callers write into preallocated arrays; an `out` array must
not be one of the inputs.

Each equation the 500 Hz laws evaluate is one numba function (`*_kernel`, see `fc.jit`) that
takes floats (one channel, as the laws' kernels call it) or arrays (broadcasting, as the public
functions call it for whole trajectories): the same source for both.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fc.jit import jit
from fc.smc.gains import SlidingModeGains

FloatArray = npt.NDArray[np.float64]


@jit
def sig_kernel(x, exponent):  # floats or arrays
    """sig(x)^a = copysign(|x|^a, x): equal to |x|^a sign(x) for every x (both ±0 at x = ±0)."""
    return np.copysign(np.abs(x) ** exponent, x)


@jit
def sliding_variable_kernel(e, e_dot, lambda_, gamma):  # floats or arrays
    """Eq. (3): s = e + Λ sig(ė)^γ."""
    return e + lambda_ * sig_kernel(e_dot, gamma)


def as_kernel_argument(x: npt.ArrayLike) -> float | FloatArray:
    """A float64 array for the `*_kernel` functions, or a float for a 0-d input."""
    array = np.asarray(x, dtype=np.float64)
    return float(array) if array.ndim == 0 else array


def fill(result: float | FloatArray, out: FloatArray | None) -> FloatArray:
    """`result` as an array, written into `out` if one is given."""
    if out is None:
        return result if isinstance(result, np.ndarray) else np.float64(result)
    out[...] = result
    return out


def sig(x: npt.ArrayLike, exponent: npt.ArrayLike, out: FloatArray | None = None) -> FloatArray:
    """sig(x)^a = |x|^a · sign(x), element-wise (paper, below Eq. (3)); requires a > 0."""
    return fill(sig_kernel(as_kernel_argument(x), as_kernel_argument(exponent)), out)


def sliding_variable(
    e: npt.ArrayLike, e_dot: npt.ArrayLike, gains: SlidingModeGains, out: FloatArray | None = None
) -> FloatArray:
    """Eq. (3): s = e + Λ sig(ė)^γ, with e = y − y_r and ė = ẏ − ẏ_r."""
    return fill(sliding_variable_kernel(as_kernel_argument(e), as_kernel_argument(e_dot), gains.lambda_, gains.gamma), out)


def surface_gain(e_dot: npt.ArrayLike, lambda_: npt.ArrayLike, gamma: npt.ArrayLike) -> FloatArray:
    """The diagonal of ΛΓ diag(|ė|^(γ−1)) in Eq. (4), (8), (15).

    It multiplies the reaching dynamics and vanishes at ė = 0 (γ − 1 ∈ (0, 1)). That is why the
    "effective gains" in the proof of Theorem 1 are not uniformly positive, and why Lemma 2's
    bound holds in the clock τ_i = ∫ surface_gain_i dt rather than in t (see `bounds`).
    """
    gamma_array = np.asarray(gamma, dtype=np.float64)
    return np.asarray(lambda_) * gamma_array * np.power(np.abs(e_dot), gamma_array - 1.0)


def sliding_variable_rate(
    e_dot: npt.ArrayLike, e_ddot: npt.ArrayLike, lambda_: npt.ArrayLike, gamma: npt.ArrayLike
) -> FloatArray:
    """Eq. (4): ṡ = ė + ΛΓ diag(|ė|^(γ−1)) ë."""
    return np.asarray(e_dot) + surface_gain(e_dot, lambda_, gamma) * np.asarray(e_ddot)


def settling_time_on_surface(
    e0: npt.ArrayLike, lambda_: npt.ArrayLike, gamma: npt.ArrayLike
) -> FloatArray:
    """Time for e_i to reach 0 once s_i = 0 holds, from e_i(t0) = e0 (paper, below Eq. (3)).

    t_s,i = λ_i^(1/γ_i) |e_i(t0)|^(1 − 1/γ_i) / (1 − 1/γ_i). On s = 0, ė = −sig(e/λ)^(1/γ), and
    integrating d|e|/dt = −(|e|/λ)^(1/γ) gives this. If instead only |s_i| ≤ Δ holds throughout,
    |e_i| ≤ 2Δ is still reached within t_s,i(|e0|): with z = |e| − Δ, dz/dt ≤ −(z/λ)^(1/γ).
    """
    gamma_array = np.asarray(gamma, dtype=np.float64)
    one_minus_inv_gamma = 1.0 - 1.0 / gamma_array
    return (
        np.power(np.asarray(lambda_, dtype=np.float64), 1.0 / gamma_array)
        * np.power(np.abs(e0), one_minus_inv_gamma)
        / one_minus_inv_gamma
    )
