"""Inverting the control effectiveness G1 Ḡ2 of Eq. (1), shared by Eq. (7) and Eq. (14)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.linalg import LinAlgError

from fc.jit import jit

FloatArray = npt.NDArray[np.float64]


@jit
def lu_solve_in_place(a, x):  # n × n and n float arrays
    """x ← a⁻¹ x by Gaussian elimination with partial pivoting (the LU solve LAPACK's gesv does,
    unblocked, which is what n ≤ 4 wants); `a` is overwritten by its U factor.

    An exactly zero pivot (a singular matrix) raises `LinAlgError`; NaN entries are not
    checked and propagate to x.
    """
    n = x.size
    for k in range(n):
        pivot_row = k
        largest = abs(a[k, k])
        for r in range(k + 1, n):
            if abs(a[r, k]) > largest:
                pivot_row, largest = r, abs(a[r, k])
        if a[pivot_row, k] == 0.0:
            raise LinAlgError("Singular matrix")
        if pivot_row != k:
            for c in range(k, n):
                a[k, c], a[pivot_row, c] = a[pivot_row, c], a[k, c]
            x[k], x[pivot_row] = x[pivot_row], x[k]
        for r in range(k + 1, n):
            factor = a[r, k] / a[k, k]
            for c in range(k + 1, n):
                a[r, c] -= factor * a[k, c]
            x[r] -= factor * x[k]
    for k in range(n - 1, -1, -1):
        value = x[k]
        for c in range(k + 1, n):
            value -= a[k, c] * x[c]
        x[k] = value / a[k, k]


@jit
def solve_effectiveness_kernel(g1, g2_bar, rhs, out, work):
    """out = (G1 Ḡ2)⁻¹ rhs; G1 or Ḡ2 `None` = identity; `work` (n × n) is scratch."""
    n = rhs.size
    if out.size != n or work.shape[0] != n or work.shape[1] != n:
        raise ValueError("rhs, out and work must be of size n, n and n × n")
    for i in range(n):
        out[i] = rhs[i]
    if g1 is None:
        if g2_bar is None:
            return  # G1 = Ḡ2 = I (the paper's translational loop): no matrix work at all
        work[:, :] = g2_bar
    elif g2_bar is None:
        work[:, :] = g1
    else:
        for i in range(n):  # G1 Ḡ2
            for j in range(n):
                total = 0.0
                for k in range(n):
                    total += g1[i, k] * g2_bar[k, j]
                work[i, j] = total
    lu_solve_in_place(work, out)


def solve_effectiveness(
    g1: FloatArray | None,
    g2_bar: FloatArray | None,
    rhs: FloatArray,
    out: FloatArray,
    work: FloatArray | None = None,
) -> FloatArray:
    """out = (G1 Ḡ2)⁻¹ rhs, by an LU solve with partial pivoting (cheaper and better conditioned
    than forming the inverse).

    `None` for G1 or Ḡ2 means the identity, so a loop with G1 = G2 = I (the paper's translational
    loop) skips the matrix work entirely. `work`, an n × n array, is scratch (it ends holding the
    U factor of G1 Ḡ2). A singular G1 Ḡ2 violates Assumption 1 and raises
    `np.linalg.LinAlgError`; NaN entries are not checked and propagate to `out`.
    """
    n = rhs.shape[0]
    solve_effectiveness_kernel(g1, g2_bar, rhs, out, np.empty((n, n)) if work is None else work)
    return out
