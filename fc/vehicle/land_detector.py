"""Landing and liftoff detection, and the auto-disarm timers that follow from them (PX4: the
land_detector module publishes vehicle_land_detected; the commander disarms from it).

The FC does not know the ground height, so like PX4's multicopter land detector it judges the
vehicle's motion and thrust: landed once, for ``land_detect_time_s`` without interruption
(LNDMC_TRIG_TIME), the vertical speed is below ``land_detect_vz_max_m_s``, the horizontal below
``land_detect_vxy_max_m_s`` and the thrust is low: mean rotor ω² below
``land_detect_thrust_ratio`` of the hover ω² — a vehicle in the air cannot sit still on low
thrust. If the hover rotor speed is not configured (NaN), "low thrust" is replaced by "the
reference is at least ``land_detect_ref_gap_m`` below the vehicle" (it was commanded down and
did not follow; only while armed). The accelerometer cannot tell hover from ground contact (both
read −g), so it is not used. Liftoff: climbed ``liftoff_height_m`` above where the vehicle stood
(at arming, or where it landed). At start-up the landed state is a guess from the first
estimate: in the air if ``airborne_start`` or the rotors already turn faster than
``land_detect_thrust_ratio`` of hover.

Which of these the commander asks for, and when, is its transition table
(fc/vehicle/commander_states.py: LIFTOFF_DETECTED, LANDING_DETECTED, AUTO_DISARM; landing is
not looked for during Takeoff's climb). The compiled steady step (fc/vehicle/offboard_follow.py)
repeats the candidate test with the thrust criterion and hands over to Python when it holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fc.state import Estimate, Reference
    from fc.vehicle.commander import CommanderConfig


class LandDetector:
    def __init__(self, config: CommanderConfig) -> None:
        self._cfg = config
        self.candidate_since_us: int | None = None  # since when the landed conditions hold
        self.ground_z_m = 0.0  # NED z where the vehicle last stood (armed or landed)

    def configure(self, config: CommanderConfig) -> None:
        self._cfg = config

    def thrust_ratio(self, estimate: Estimate) -> float | None:
        """Mean rotor ω² over hover ω² (None without a hover speed)."""
        wh = self._cfg.hover_rotor_speed_rad_s
        if not (math.isfinite(wh) and wh > 0.0):
            return None
        w0, w1, w2, w3 = estimate.rotor_speed_rad_s.tolist()
        # np.mean(w * w), summed in the same order, without the numpy calls
        mean_sq = 0.0 + w0 * w0
        mean_sq += w1 * w1
        mean_sq += w2 * w2
        mean_sq += w3 * w3
        return mean_sq / 4 / (wh * wh)

    def starts_airborne(self, estimate: Estimate) -> bool:
        """The start-up guess (When.IN_AIR)."""
        ratio = self.thrust_ratio(estimate)
        return self._cfg.airborne_start or (
            ratio is not None and estimate.last_rpm_us >= 0 and ratio > self._cfg.land_detect_thrust_ratio
        )

    def stand(self, ground_z_m: float) -> None:
        """The vehicle stands here (arming): liftoff is judged from this height."""
        self.ground_z_m = ground_z_m
        self.candidate_since_us = None

    def restart(self) -> None:
        """Forget a landing under way (control starts, disarming)."""
        self.candidate_since_us = None

    def lifted_off(self, estimate: Estimate) -> bool:
        return estimate.position_ned_m[2] < self.ground_z_m - self._cfg.liftoff_height_m

    def landed(self, now_us: int, estimate: Estimate, armed: bool, reference: Reference) -> bool:
        """One step of the detector; True when landing is detected at this step (then the
        vehicle stands where it is)."""
        cfg = self._cfg
        vx, vy, vz = estimate.velocity_ned_m_s.tolist()
        ratio = self.thrust_ratio(estimate)
        if ratio is not None:
            low_thrust = ratio < cfg.land_detect_thrust_ratio
        else:
            low_thrust = armed and reference.position_ned_m[2] > estimate.position_ned_m[2] + cfg.land_detect_ref_gap_m
        candidate = (
            abs(vz) < cfg.land_detect_vz_max_m_s
            and math.hypot(vx, vy) < cfg.land_detect_vxy_max_m_s
            and low_thrust
        )
        if not candidate:
            self.candidate_since_us = None
            return False
        if self.candidate_since_us is None:
            self.candidate_since_us = now_us
        if now_us - self.candidate_since_us < cfg.land_detect_time_s * 1e6:
            return False
        self.ground_z_m = float(estimate.position_ned_m[2])
        self.candidate_since_us = None
        return True


@dataclass
class AutoDisarm:
    """COM_DISARM_LAND s after landing is detected, COM_DISARM_PRFLT s after arming without a
    takeoff (≤ 0 disables either), checked while armed on the ground (PX4's commander does the
    same from the land detector's output)."""

    taken_off: bool = False  # since arming (PX4: _have_taken_off_since_arming): which timer runs
    armed_us: int = 0
    landed_us: int = 0

    def arm(self, now_us: int, in_air: bool) -> None:
        self.armed_us = now_us
        self.taken_off = in_air

    def due(self, now_us: int, config: CommanderConfig) -> str | None:
        """The STATUSTEXT of the disarm if a timer ran out, else None."""
        if self.taken_off:
            if config.disarm_after_land_s > 0.0 and now_us - self.landed_us >= config.disarm_after_land_s * 1e6:
                return "Disarmed by landing"
        elif config.disarm_preflight_s > 0.0 and now_us - self.armed_us >= config.disarm_preflight_s * 1e6:
            return "Disarmed: no takeoff"
        return None
