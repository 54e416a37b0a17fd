"""The guarantees of §2.2: Lemma 2's reaching time and Theorem 1 / Corollary 1's ultimate bounds.

Theorem 1 (INTSMC, ε = ε_int of Eq. (16)) and Corollary 1 (NTSMC, ε = ε_nt of Eq. (9)) give
the same bounds in terms of a bound |ε_i| on the residual perturbation:
    Δ_s,i = (|ε_i| / (k2_i − η))^(1/ρ_i)          Eq. (25)  (0 < η < k2_i)
    |e_i| ≤ 2 Δ_s,i                                Eq. (30)
    |ė_i| ≤ (Δ_s,i / λ_i)^(1/γ_i)                  Eq. (29)
(the extracted text of Theorem 1 misplaces a parenthesis in Δ; Eq. (25) fixes it).

About time: the proof's "effective gains" λ_i γ_i |ė_i|^(γ_i−1) k1_i and λ_i γ_i |ė_i|^(γ_i−1) k2_i
vanish at ė_i = 0, so Lemma 2 does not bound the reaching time in seconds. With ε = 0, Eq. (8) is
exactly ds_i/dτ_i = −k1_i s_i − k2_i sig(s_i)^ρ_i in the clock dτ_i = λ_i γ_i |ė_i|^(γ_i−1) dt
(`surface.surface_gain`), and there Lemma 2 is exact: see `channel_reaching_time`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fc.smc.gains import SlidingModeGains

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class UltimateBounds:
    """Per-channel ultimate bounds of Theorem 1 / Corollary 1."""

    s: FloatArray  # Δ_s,i, Eq. (25)
    e: FloatArray  # 2 Δ_s,i, Eq. (30)
    e_dot: FloatArray  # (Δ_s,i / λ_i)^(1/γ_i), Eq. (29)


def sliding_bound(
    epsilon_bound: npt.ArrayLike, k2: npt.ArrayLike, rho: npt.ArrayLike, eta: float
) -> FloatArray:
    """Eq. (25): Δ_s,i = (|ε_i| / (k2_i − η))^(1/ρ_i); requires 0 < η < min k2_i."""
    k2_array = np.asarray(k2, dtype=np.float64)
    if not (0.0 < eta < float(np.min(k2_array))):
        raise ValueError(f"eta must satisfy 0 < eta < min(k2) = {np.min(k2_array)}, got {eta}")
    return np.power(np.abs(epsilon_bound) / (k2_array - eta), 1.0 / np.asarray(rho, dtype=np.float64))


def ultimate_bounds(epsilon_bound: npt.ArrayLike, gains: SlidingModeGains, eta: float) -> UltimateBounds:
    """Theorem 1 part 2 / Corollary 1 part 2 for a per-channel bound on |ε|."""
    delta = sliding_bound(epsilon_bound, gains.k2, gains.rho, eta)
    return UltimateBounds(
        s=delta,
        e=2.0 * delta,
        e_dot=np.power(delta / gains.lambda_, 1.0 / gains.gamma),
    )


def lemma2_reaching_time(v0: float, alpha: float, beta: float, exponent: float) -> float:
    """Lemma 2: if V̇ + αV + βV^γ' ≤ 0 (α, β > 0, 0 < γ' < 1), V = 0 within
    T ≤ ln((α V0^(1−γ') + β) / β) / (α (1 − γ'))."""
    if not (alpha > 0.0 and beta > 0.0 and 0.0 < exponent < 1.0 and v0 >= 0.0):
        raise ValueError(
            "Lemma 2 needs alpha > 0, beta > 0, 0 < exponent < 1, v0 >= 0; "
            f"got alpha={alpha}, beta={beta}, exponent={exponent}, v0={v0}"
        )
    return float(np.log((alpha * v0 ** (1.0 - exponent) + beta) / beta) / (alpha * (1.0 - exponent)))


def reaching_time_bound(s0: npt.ArrayLike, k1_min: float, k2_min: float, rho: float) -> float:
    """Proof of Theorem 1, Eq. (23) + Lemma 2, for V = ½ sᵀs and a common ρ:
    α = 2 k1, β = 2^((ρ+1)/2) k2, γ' = (ρ+1)/2, which simplifies to
    T ≤ ln(1 + k1 ‖s0‖^(1−ρ) / k2) / (k1 (1 − ρ)).

    k1_min, k2_min are the minima of the proof's effective gains; in the clock τ of the module
    docstring they are min k1_i, min k2_i themselves.
    """
    v0 = 0.5 * float(np.sum(np.square(s0)))
    return lemma2_reaching_time(v0, 2.0 * k1_min, 2.0 ** ((rho + 1.0) / 2.0) * k2_min, (rho + 1.0) / 2.0)


def channel_reaching_time(s0: npt.ArrayLike, gains: SlidingModeGains) -> FloatArray:
    """Per channel, Lemma 2 for V_i = ½ s_i² under ds_i/dτ_i = −k1_i s_i − k2_i sig(s_i)^ρ_i:
    τ_i* = ln(1 + k1_i |s_i(0)|^(1−ρ_i) / k2_i) / (k1_i (1 − ρ_i)).

    For a scalar this bound is attained exactly (w = |s|^(1−ρ) obeys a linear ODE), so it is the
    reaching "time" in the clock τ_i of the module docstring, not merely an upper bound.
    """
    return np.array(
        [
            reaching_time_bound([s_i], k1_i, k2_i, rho_i)
            for s_i, k1_i, k2_i, rho_i in zip(np.asarray(s0, dtype=np.float64), gains.k1, gains.k2, gains.rho)
        ]
    )
