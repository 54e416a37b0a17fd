"""Local NED ↔ geodetic conversion, shared by the plant's GPS model and the FC's global
position: the tangent plane at an origin with the WGS-84 radii of curvature at its latitude
(plus its altitude). Exact for the metres-scale flights here; both sides must agree, so there is
one implementation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def wgs84_radii_m(lat_deg: float) -> tuple[float, float]:
    """Meridian (M) and prime-vertical (N) radii of curvature at a geodetic latitude."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    w = math.sqrt(1.0 - WGS84_E2 * s2)
    return WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w), WGS84_A_M / w


@dataclass(frozen=True)
class LocalTangentPlane:
    """The geodetic position of a local NED origin, and conversions around it."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    north_radius_m: float = field(init=False, repr=False)  # (M + h0): m of northing per rad
    east_radius_m: float = field(init=False, repr=False)  # (N + h0) cos φ0: m of easting per rad

    def __post_init__(self) -> None:
        meridian, prime_vertical = wgs84_radii_m(self.lat_deg)
        object.__setattr__(self, "north_radius_m", meridian + self.alt_amsl_m)
        object.__setattr__(self, "east_radius_m", (prime_vertical + self.alt_amsl_m) * math.cos(math.radians(self.lat_deg)))

    def geodetic_from_ned(self, position_ned_m) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a local NED position."""
        return (math.degrees(math.radians(self.lat_deg) + float(position_ned_m[0]) / self.north_radius_m),
                math.degrees(math.radians(self.lon_deg) + float(position_ned_m[1]) / self.east_radius_m),
                self.alt_amsl_m - float(position_ned_m[2]))

    def ned_from_geodetic(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        return ((math.radians(lat_deg) - math.radians(self.lat_deg)) * self.north_radius_m,
                (math.radians(lon_deg) - math.radians(self.lon_deg)) * self.east_radius_m,
                self.alt_amsl_m - alt_amsl_m)
