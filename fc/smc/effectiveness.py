"""Inverting the control effectiveness G1 Ḡ2 of Eq. (1), shared by Eq. (7) and Eq. (14)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def solve_effectiveness(
    g1: FloatArray | None,
    g2_bar: FloatArray | None,
    rhs: FloatArray,
    out: FloatArray,
    work: FloatArray | None = None,
) -> FloatArray:
    """out = (G1 Ḡ2)⁻¹ rhs, by `np.linalg.solve` (an LU solve, cheaper and better conditioned
    than forming the inverse).

    `None` for G1 or Ḡ2 means the identity, so a loop with G1 = G2 = I (the paper's translational
    loop) skips the matrix work entirely. `work`, an n × n array, receives the product G1 Ḡ2 when
    both are given. A singular G1 Ḡ2 violates Assumption 1 and raises `np.linalg.LinAlgError`;
    NaN entries are not checked and propagate to `out`.
    """
    if g1 is None and g2_bar is None:
        np.copyto(out, rhs)
        return out
    if g1 is None:
        effectiveness = g2_bar
    elif g2_bar is None:
        effectiveness = g1
    else:
        effectiveness = np.matmul(g1, g2_bar, out=work)
    out[...] = np.linalg.solve(effectiveness, rhs)
    return out
