"""The paper's uncertainty factors (§4.1): how far the controllers' model is from the airframe.

Configuration shared by the ground (scenario files, sweeps, the launcher, which turns them into
the FC's UNC_* parameters) and the FC (`fc.quadrotor.controller_model` builds Ḡ2 and f̄2 from
them), so it lives with the other shared pieces, not in the controller's internals.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


def _check_positive_finite(name: str, value: float) -> None:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and value > 0.0):
        raise ValueError(f"uncertainty factor {name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class UncertaintyFactors:
    """Multipliers turning the nominal parameters into the controllers' ones (paper §4.1).

    The defaults are the paper's; `UncertaintyFactors.nominal()` gives the exact model.
    """

    inertia_xyz: tuple[float, float, float] = (1.5, 1.3, 0.7)  # Ī_v = diag(·)·I_v
    arm_lateral: float = 0.8  # b̄ = 0.8 b
    arm_longitudinal: float = 0.6  # l̄ = 0.6 l
    mass: float = 1.5  # m̄ = 1.5 m
    torque_coeff: float = 0.6  # λ̄_i = 0.6 λ_i
    thrust_coeff: float = 1.5  # k̄_i = 1.5 k_i

    def __post_init__(self) -> None:
        inertia = tuple(self.inertia_xyz)
        if len(inertia) != 3:
            raise ValueError(f"inertia_xyz needs 3 factors, got {len(inertia)}")
        for axis, value in zip("xyz", inertia):
            _check_positive_finite(f"inertia_{axis}", value)
        # Accept lists/arrays but store a tuple of floats so the dataclass stays hashable.
        object.__setattr__(self, "inertia_xyz", tuple(float(v) for v in inertia))
        for name in ("arm_lateral", "arm_longitudinal", "mass", "torque_coeff", "thrust_coeff"):
            _check_positive_finite(name, getattr(self, name))

    @classmethod
    def nominal(cls) -> UncertaintyFactors:
        """All factors 1: the controller knows the nominal airframe exactly."""
        return cls(inertia_xyz=(1.0, 1.0, 1.0), arm_lateral=1.0, arm_longitudinal=1.0, mass=1.0,
                   torque_coeff=1.0, thrust_coeff=1.0)


PAPER_FACTORS = UncertaintyFactors()
