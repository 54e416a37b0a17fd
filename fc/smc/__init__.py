"""Generic NTSMC / INTSMC for the second-order system of the paper's Eq. (1), any dimension n.

Nothing here knows about quadrotors. Where each equation lives:
    Eq. (3), (4), t_s  → `surface`        (sliding variable, its rate, settling time on s = 0)
    reaching law       → `reaching`       (v_s = −K1 s − K2 sig(s)^ρ)
    Eq. (6)/(13), ε    → `virtual_control` (v_eq; residual perturbation of Eq. (8)/(15))
    Eq. (7)            → `ntsmc`          (model-based NTSMC)
    Eq. (13)–(14)      → `intsmc`         (incremental, sensor-based INTSMC)
    Lemma 2, Theorem 1 → `bounds`
    gains and checks   → `gains`
    (G1 Ḡ2)⁻¹          → `effectiveness` (LU solve)

The per-step laws are numba kernels (`intsmc_kernel`, `ntsmc_kernel`, built from the equations'
`*_kernel` functions, see `fc.jit`); the public functions apply the same kernels to arrays.
"""

from fc.smc.bounds import (
    UltimateBounds,
    channel_reaching_time,
    lemma2_reaching_time,
    reaching_time_bound,
    sliding_bound,
    ultimate_bounds,
)
from fc.smc.effectiveness import solve_effectiveness
from fc.smc.gains import SlidingModeGains
from fc.smc.intsmc import INTSMC, INTSMCOutput
from fc.smc.ntsmc import NTSMC, NTSMCOutput
from fc.smc.reaching import reaching_law
from fc.smc.surface import (
    settling_time_on_surface,
    sig,
    sliding_variable,
    sliding_variable_rate,
    surface_gain,
)
from fc.smc.virtual_control import equivalent_virtual_control, residual_perturbation

__all__ = [
    "INTSMC",
    "INTSMCOutput",
    "NTSMC",
    "NTSMCOutput",
    "SlidingModeGains",
    "UltimateBounds",
    "channel_reaching_time",
    "equivalent_virtual_control",
    "lemma2_reaching_time",
    "reaching_law",
    "reaching_time_bound",
    "residual_perturbation",
    "settling_time_on_surface",
    "sig",
    "sliding_bound",
    "sliding_variable",
    "sliding_variable_rate",
    "solve_effectiveness",
    "surface_gain",
    "ultimate_bounds",
]
