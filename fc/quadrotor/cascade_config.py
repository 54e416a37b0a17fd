"""Configuration of the paper's cascade (§3.2, Table 2): which law, its gains, the controllers'
model uncertainty, and the implementation choices the paper is silent on (each documented in
docs/controller.md). The FC's parameters (fc/params/specs/) map onto this one-to-one
(fc/params/cascade.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from sitl_common.uncertainty import UncertaintyFactors
from fc.smc import SlidingModeGains

ControllerKind = Literal["intsmc", "ntsmc"]
AllocationKind = Literal["clip", "axis_priority"]

# Table 2.
TRANSLATIONAL_TABLE2 = dict(lambda_=(2.0, 2.0, 1.0), gamma=(1.4, 1.4, 1.4), k1=(1.0, 1.0, 1.0), k2=(0.6, 0.6, 0.6), rho=(0.6, 0.6, 0.6))
ROTATIONAL_TABLE2 = dict(
    lambda_=(1.0, 1.0, 1.0, 1.0), gamma=(5 / 3,) * 4, k1=(15.0, 15.0, 7.5, 15.0), k2=(5.0, 5.0, 2.5, 5.0), rho=(0.5,) * 4
)
# §4.4: the lowest multipliers of the rotational K1, K2 that kept NTSMC alive in Scenario 3.
VHG_C1 = 12.0
VHG_C2 = 20.0


@dataclass(frozen=True)
class LoopGains:
    """Per-channel Λ, γ, K1, K2, ρ of one loop (tuples so the config stays hashable/TOML-able)."""

    lambda_: tuple[float, ...]
    gamma: tuple[float, ...]
    k1: tuple[float, ...]
    k2: tuple[float, ...]
    rho: tuple[float, ...]

    def sliding_mode_gains(self, c1: float = 1.0, c2: float = 1.0) -> SlidingModeGains:
        gains = SlidingModeGains(
            lambda_=self.lambda_, gamma=self.gamma, k1=self.k1, k2=self.k2, rho=self.rho
        )
        return gains.scaled(c1=c1, c2=c2) if (c1, c2) != (1.0, 1.0) else gains


@dataclass(frozen=True)
class CascadeConfig:
    controller: ControllerKind = "intsmc"
    translational: LoopGains = field(default_factory=lambda: LoopGains(**TRANSLATIONAL_TABLE2))
    rotational: LoopGains = field(default_factory=lambda: LoopGains(**ROTATIONAL_TABLE2))
    # §4.4 multipliers of the rotational K1, K2 (1, 1 = Table 2; 12, 20 = very-high-gain NTSMC).
    rotational_k1_multiplier: float = 1.0
    rotational_k2_multiplier: float = 1.0
    uncertainty: UncertaintyFactors = field(default_factory=UncertaintyFactors)
    # What the paper leaves open:
    allocation: AllocationKind = "clip"  # the paper's law inverts Ḡ2; the plant clips at the limits
    sensor_filter_time_constant_s: float = 0.02  # INTSMC's ÿ0 and u0, first-order, synchronised
    attitude_filter_natural_freq_rad_s: float = 20.0  # command filter giving η̇_r, η̈_r
    attitude_filter_damping: float = 1.0
    max_tilt_rad: float = math.radians(60.0)

    def __post_init__(self) -> None:
        if self.controller not in ("intsmc", "ntsmc"):
            raise ValueError(f"controller must be intsmc or ntsmc, got {self.controller!r}")
        if self.allocation not in ("clip", "axis_priority"):
            raise ValueError(f"allocation must be clip or axis_priority, got {self.allocation!r}")
        for name in ("rotational_k1_multiplier", "rotational_k2_multiplier", "attitude_filter_natural_freq_rad_s",
                     "attitude_filter_damping", "max_tilt_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if not (math.isfinite(self.sensor_filter_time_constant_s) and self.sensor_filter_time_constant_s >= 0):
            raise ValueError("sensor_filter_time_constant_s must be ≥ 0 (0 = unfiltered)")
        if len(self.translational.lambda_) != 3 or len(self.rotational.lambda_) != 4:
            raise ValueError("the translational loop has 3 channels and the rotational loop 4")
        # Fail now, not at the first control step: build both gain sets once.
        self.translational.sliding_mode_gains()
        self.rotational.sliding_mode_gains(self.rotational_k1_multiplier, self.rotational_k2_multiplier)

    @staticmethod
    def preset(name: str) -> "CascadeConfig":
        """`intsmc`, `ntsmc` (Table 2 for both) or `vhg-ntsmc` (§4.4: c1 = 12, c2 = 20)."""
        if name == "intsmc":
            return CascadeConfig(controller="intsmc")
        if name == "ntsmc":
            return CascadeConfig(controller="ntsmc")
        if name == "vhg-ntsmc":
            return CascadeConfig(controller="ntsmc", rotational_k1_multiplier=VHG_C1, rotational_k2_multiplier=VHG_C2)
        raise ValueError(f"unknown controller {name!r}: choose intsmc, ntsmc or vhg-ntsmc")
