"""Model-free pieces shared by NTSMC and INTSMC: the equivalent virtual control and ε.

v_eq (Eq. (6), reused unchanged by Eq. (13)) inserts the desired error dynamics; the residual
perturbation ε (Eq. (8) for NTSMC, Eq. (15) for INTSMC) is what is left in the closed loop.
`virtual_control_kernel` evaluates, for one sample, everything both laws have in common.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fc.jit import jit
from fc.smc.gains import SlidingModeGains
from fc.smc.reaching import reaching_law_kernel
from fc.smc.surface import as_kernel_argument, fill, sig_kernel, sliding_variable_kernel

FloatArray = npt.NDArray[np.float64]


@jit
def equivalent_virtual_control_kernel(y_r_ddot, e_dot, inv_gamma_lambda, two_minus_gamma):
    """Eq. (6) / (13): v_eq = ÿ_r − Γ⁻¹Λ⁻¹ sig(ė)^(2−γ) (floats or arrays)."""
    return y_r_ddot - inv_gamma_lambda * sig_kernel(e_dot, two_minus_gamma)


@jit
def residual_perturbation_kernel(y_ddot_measured, v_eq, v_s):
    """ε = ÿ − (v_eq + v_s) (floats or arrays)."""
    return y_ddot_measured - (v_eq + v_s)


@jit
def residual_perturbation_into(y_ddot_measured, v_eq, v_s, out):  # 1-D arrays
    """out_i = ε_i, per channel (`residual_perturbation` with `out`, without temporaries)."""
    if not (y_ddot_measured.size == v_eq.size == v_s.size == out.size):
        raise ValueError("y_ddot_measured, v_eq, v_s and out must have one entry per channel")
    for i in range(out.size):
        out[i] = residual_perturbation_kernel(y_ddot_measured[i], v_eq[i], v_s[i])


@jit
def virtual_control_kernel(
    e, e_dot, y_r_ddot, lambda_, gamma, inv_gamma_lambda, two_minus_gamma, k1, k2, rho, s, v_eq, v_s, v
):  # 1-D float arrays of one length n
    """One sample of what Eq. (7) and Eq. (14) share, per channel i: s_i (Eq. (3)), v_eq,i
    (Eq. (6)/(13)), v_s,i (reaching law) and v_i = v_eq,i + v_s,i (the acceleration both laws
    ask for). Writes s, v_eq, v_s, v; raises ValueError if an array is not of length n."""
    n = lambda_.size
    if not (e.size == e_dot.size == y_r_ddot.size == s.size == v_eq.size == v_s.size == v.size == n):
        raise ValueError("every vector of the law must have one entry per channel")
    for i in range(n):
        s[i] = sliding_variable_kernel(e[i], e_dot[i], lambda_[i], gamma[i])  # Eq. (3)
        v_eq[i] = equivalent_virtual_control_kernel(y_r_ddot[i], e_dot[i], inv_gamma_lambda[i], two_minus_gamma[i])
        v_s[i] = reaching_law_kernel(s[i], k1[i], k2[i], rho[i])
        v[i] = v_eq[i] + v_s[i]


def equivalent_virtual_control(
    y_r_ddot: npt.ArrayLike,
    e_dot: npt.ArrayLike,
    gains: SlidingModeGains,
    out: FloatArray | None = None,
) -> FloatArray:
    """Eq. (6) / (13): v_eq = ÿ_r − Γ⁻¹Λ⁻¹ sig(ė)^(2−γ).

    The exponent 2 − γ lies in (0, 1), so v_eq is finite (and continuous) at ė = 0: this is the
    "nonsingular" of NTSMC. Γ⁻¹Λ⁻¹ and 2 − γ are precomputed in `gains`. `out` must not be e_dot.
    """
    return fill(
        equivalent_virtual_control_kernel(
            as_kernel_argument(y_r_ddot), as_kernel_argument(e_dot), gains.inv_gamma_lambda, gains.two_minus_gamma
        ),
        out,
    )


def residual_perturbation(
    y_ddot_measured: npt.ArrayLike, v_eq: npt.ArrayLike, v_s: npt.ArrayLike, out: FloatArray | None = None
) -> FloatArray:
    """ε = ÿ − (v_eq + v_s): the lumped perturbation of Eq. (8) (ε_nt) or Eq. (15) (ε_int).

    Both closed loops read ÿ = v_eq + v_s + ε, so logging this with a measured ÿ shows how much
    of the model error, disturbance and sampling effect the reaching law must reject (paper
    Figs. 12, 18, 19). For Theorem 1 / Corollary 1, v_eq and v_s must be those of the same state
    at which ÿ is measured. With `out` (a 1-D float array), all inputs must be 1-D float arrays.
    """
    if out is not None and out.ndim == 1:
        residual_perturbation_into(y_ddot_measured, v_eq, v_s, out)
        return out
    return fill(
        residual_perturbation_kernel(
            as_kernel_argument(y_ddot_measured), as_kernel_argument(v_eq), as_kernel_argument(v_s)
        ),
        out,
    )
