"""Model-free pieces shared by NTSMC and INTSMC: the equivalent virtual control and ε.

v_eq (Eq. (6), reused unchanged by Eq. (13)) inserts the desired error dynamics; the residual
perturbation ε (Eq. (8) for NTSMC, Eq. (15) for INTSMC) is what is left in the closed loop.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fc.smc.gains import SlidingModeGains
from fc.smc.surface import sig

FloatArray = npt.NDArray[np.float64]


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
    v_eq = sig(e_dot, gains.two_minus_gamma, out=out)
    v_eq *= gains.inv_gamma_lambda
    return np.subtract(y_r_ddot, v_eq, out=v_eq)


def residual_perturbation(
    y_ddot_measured: npt.ArrayLike, v_eq: npt.ArrayLike, v_s: npt.ArrayLike
) -> FloatArray:
    """ε = ÿ − (v_eq + v_s): the lumped perturbation of Eq. (8) (ε_nt) or Eq. (15) (ε_int).

    Both closed loops read ÿ = v_eq + v_s + ε, so logging this with a measured ÿ shows how much
    of the model error, disturbance and sampling effect the reaching law must reject (paper
    Figs. 12, 18, 19). For Theorem 1 / Corollary 1, v_eq and v_s must be those of the same state
    at which ÿ is measured.
    """
    return np.asarray(y_ddot_measured) - (np.asarray(v_eq) + np.asarray(v_s))
