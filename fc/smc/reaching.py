"""The fast-terminal-sliding-mode reaching law of §2.1 (used by Eq. (7) and Eq. (14))."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fc.jit import jit
from fc.smc.gains import SlidingModeGains
from fc.smc.surface import as_kernel_argument, fill, sig_kernel

FloatArray = npt.NDArray[np.float64]


@jit
def reaching_law_kernel(s, k1, k2, rho):  # floats or arrays
    """v_s = −K1 s − K2 sig(s)^ρ."""
    return -(k2 * sig_kernel(s, rho) + k1 * s)


def reaching_law(s: npt.ArrayLike, gains: SlidingModeGains, out: FloatArray | None = None) -> FloatArray:
    """v_s = −K1 s − K2 sig(s)^ρ, element-wise (K1, K2 diagonal; 0 < ρ < 1).

    Continuous and exactly 0 at s = 0 with no warning. ρ = 0 would be the discontinuous law that
    chatters, ρ = 1 the linear one that only converges asymptotically (§2.1). `out` must not be s.
    """
    return fill(reaching_law_kernel(as_kernel_argument(s), gains.k1, gains.k2, gains.rho), out)
