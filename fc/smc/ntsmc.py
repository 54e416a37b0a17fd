"""Model-based nonsingular terminal sliding mode control, paper Eq. (7).

    u_nt = (G1 Ḡ2)⁻¹ (v_eq + v_s − (∂(G1 x2)/∂x1) G1 x2 − G1 f̄2)

for the system of Eq. (1) of any dimension n. The controller knows nothing of the physical system:
the caller evaluates G1(x1), the model Ḡ2, f̄2 and the drift term h = (∂(G1 x2)/∂x1) G1 x2
(= Ġ1 x2; zero when G1 is constant) at the current state and passes them in.

NaN policy: nothing is checked per call (500 Hz budget). A NaN in any input propagates into the
affected components of `u` (and, through the solve, usually into all of them); the caller must
check `np.isfinite(result.u).all()` before commanding actuators. A singular G1 Ḡ2 raises
`np.linalg.LinAlgError` (Assumption 1 violated).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from fc.jit import jit
from fc.smc.effectiveness import solve_effectiveness_kernel
from fc.smc.gains import SlidingModeGains
from fc.smc.virtual_control import virtual_control_kernel

FloatArray = npt.NDArray[np.float64]


@jit
def ntsmc_kernel(
    e, e_dot, y_r_ddot, g1, g2_bar, f2_bar, drift,
    lambda_, gamma, inv_gamma_lambda, two_minus_gamma, k1, k2, rho,
    u, s, v_eq, v_s, rhs, g1_f2_bar, work,
):  # see NTSMC.compute
    """One evaluation of Eq. (7) (what `NTSMC.compute` runs)."""
    # Eq. (3), Eq. (6) and the reaching law: rhs = v_eq + v_s.
    virtual_control_kernel(e, e_dot, y_r_ddot, lambda_, gamma, inv_gamma_lambda, two_minus_gamma, k1, k2, rho,
                           s, v_eq, v_s, rhs)
    n = rhs.size
    # Eq. (7): cancel the modelled drift and dynamics, then invert the modelled effectiveness.
    if drift is not None:
        if drift.size != n:
            raise ValueError("drift must have one entry per channel")
        for i in range(n):
            rhs[i] -= drift[i]
    if f2_bar is not None:
        if f2_bar.size != n:
            raise ValueError("f2_bar must have one entry per channel")
        if g1 is None:
            for i in range(n):
                rhs[i] -= f2_bar[i]
        else:
            for i in range(n):  # G1 f̄2
                total = 0.0
                for j in range(n):
                    total += g1[i, j] * f2_bar[j]
                g1_f2_bar[i] = total
            for i in range(n):
                rhs[i] -= g1_f2_bar[i]
    solve_effectiveness_kernel(g1, g2_bar, rhs, u, work)


class NTSMCOutput(NamedTuple):
    """One NTSMC evaluation: the command and the diagnostics worth logging."""

    u: FloatArray  # control input of Eq. (1), Eq. (7)
    s: FloatArray  # sliding variable, Eq. (3)
    v_eq: FloatArray  # equivalent virtual control, Eq. (6)
    v_s: FloatArray  # reaching-law virtual control

    @classmethod
    def allocate(cls, n_channels: int) -> NTSMCOutput:
        """A record of fresh arrays, to be reused as `out` across calls."""
        return cls(*(np.zeros(n_channels) for _ in cls._fields))


class NTSMC:
    """Eq. (7) with the gains' per-channel constants precomputed.

    Not re-entrant: the object owns scratch arrays. Use one instance per control loop.
    """

    def __init__(self, gains: SlidingModeGains) -> None:
        self.gains = gains
        n_channels = gains.n_channels
        self._gain_arrays = gains.kernel_arrays
        self._rhs = np.empty(n_channels)
        self._g1_f2_bar = np.empty(n_channels)
        self._effectiveness = np.empty((n_channels, n_channels))

    def compute(
        self,
        e: FloatArray,
        e_dot: FloatArray,
        y_r_ddot: FloatArray,
        *,
        g1: FloatArray | None = None,
        g2_bar: FloatArray | None = None,
        f2_bar: FloatArray | None = None,
        drift: FloatArray | None = None,
        out: NTSMCOutput | None = None,
    ) -> NTSMCOutput:
        """u of Eq. (7) from e = y − y_r, ė = ẏ − ẏ_r and the reference acceleration ÿ_r.

        g1, g2_bar: n × n, `None` = identity. f2_bar, drift (= (∂(G1x2)/∂x1) G1 x2): n-vectors,
        `None` = zero. `out`: a preallocated record (see `NTSMCOutput.allocate`) that is filled
        and returned; otherwise a new one is returned. Vectors are 1-D float arrays of length n.
        Output arrays must not alias inputs.
        """
        result = NTSMCOutput.allocate(self.gains.n_channels) if out is None else out
        ntsmc_kernel(e, e_dot, y_r_ddot, g1, g2_bar, f2_bar, drift, *self._gain_arrays,
                     result.u, result.s, result.v_eq, result.v_s, self._rhs, self._g1_f2_bar, self._effectiveness)
        return result
