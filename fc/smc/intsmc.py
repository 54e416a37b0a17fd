"""Incremental (sensor-based) nonsingular terminal sliding mode control, paper Eq. (13)–(14).

    Δu_int = ((G1 Ḡ2)|0)⁻¹ (v_eq + v_s − ÿ0)          (Eq. (14); its v_eq − ÿ0 part is Eq. (13))
    u_int  = u0 + Δu_int

ÿ0 is the measured (or estimated) output acceleration and u0 the measured actuator state, both
at t − Δt and synchronised with each other. Unlike Eq. (7), no f̄2 and no drift term are needed:
their effect, and that of disturbances and faults, is inside ÿ0 (Remark 1). Only the
effectiveness model G1 Ḡ2 at the previous sample is used, and Proposition 1 asks only that
‖I − (G1 G2)(G1 Ḡ2)⁻¹‖ < 1.

NaN policy as in `fc.smc.ntsmc`: NaN in any input (including ÿ0 or u0) propagates into `u`;
check `np.isfinite(result.u).all()`. A singular G1 Ḡ2 raises `np.linalg.LinAlgError`.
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
def intsmc_kernel(
    e, e_dot, y_r_ddot, y_ddot_0, u_0, g1, g2_bar,
    lambda_, gamma, inv_gamma_lambda, two_minus_gamma, k1, k2, rho,
    u, delta_u, s, v_eq, v_s, rhs, work,
):  # see INTSMC.compute
    """One evaluation of Eq. (14) (what `INTSMC.compute` runs)."""
    # Eq. (3), Eq. (13) and the reaching law: rhs = v_eq + v_s.
    virtual_control_kernel(e, e_dot, y_r_ddot, lambda_, gamma, inv_gamma_lambda, two_minus_gamma, k1, k2, rho,
                           s, v_eq, v_s, rhs)
    if y_ddot_0.size != rhs.size or u_0.size != rhs.size or u.size != rhs.size:
        raise ValueError("y_ddot_0, u_0 and u must have one entry per channel")
    # Eq. (14): only the acceleration still missing relative to the last sample is inverted.
    for i in range(rhs.size):
        rhs[i] -= y_ddot_0[i]
    solve_effectiveness_kernel(g1, g2_bar, rhs, delta_u, work)
    for i in range(u.size):
        u[i] = u_0[i] + delta_u[i]


class INTSMCOutput(NamedTuple):
    """One INTSMC evaluation: the command, its increment and the diagnostics worth logging."""

    u: FloatArray  # u_int = u0 + Δu_int
    delta_u: FloatArray  # Δu_int, Eq. (14)
    s: FloatArray  # sliding variable, Eq. (3)
    v_eq: FloatArray  # equivalent virtual control, Eq. (13) (same as Eq. (6))
    v_s: FloatArray  # reaching-law virtual control

    @classmethod
    def allocate(cls, n_channels: int) -> INTSMCOutput:
        """A record of fresh arrays, to be reused as `out` across calls."""
        return cls(*(np.zeros(n_channels) for _ in cls._fields))


class INTSMC:
    """Eq. (14) with the gains' per-channel constants precomputed.

    Stateless between calls (u0 and ÿ0 come from the caller's measurements), but not
    re-entrant: the object owns scratch arrays. Use one instance per control loop.
    """

    def __init__(self, gains: SlidingModeGains) -> None:
        self.gains = gains
        n_channels = gains.n_channels
        self._gain_arrays = gains.kernel_arrays
        self._rhs = np.empty(n_channels)
        self._effectiveness = np.empty((n_channels, n_channels))

    def compute(
        self,
        e: FloatArray,
        e_dot: FloatArray,
        y_r_ddot: FloatArray,
        y_ddot_0: FloatArray,
        u_0: FloatArray,
        *,
        g1: FloatArray | None = None,
        g2_bar: FloatArray | None = None,
        out: INTSMCOutput | None = None,
    ) -> INTSMCOutput:
        """u of Eq. (14) from e, ė, ÿ_r and the measurements ÿ0, u0 at t − Δt.

        g1, g2_bar: G1 and Ḡ2 evaluated at t − Δt (n × n, `None` = identity). `out`: a
        preallocated record (see `INTSMCOutput.allocate`) that is filled and returned; otherwise
        a new one is returned. Vectors are 1-D float arrays of length n. Output arrays must not
        alias inputs.
        """
        result = INTSMCOutput.allocate(self.gains.n_channels) if out is None else out
        intsmc_kernel(e, e_dot, y_r_ddot, y_ddot_0, u_0, g1, g2_bar, *self._gain_arrays,
                      result.u, result.delta_u, result.s, result.v_eq, result.v_s, self._rhs, self._effectiveness)
        return result
