"""Geodesy: a local East-North-Up frame in metres around a site origin.

All geometry in uvrsab is ENU metres; WGS84 appears only at the edges (site files, telemetry,
exports). The conversions are pymap3d's exact WGS84 ellipsoid formulas, vectorised over numpy
arrays, so a round trip is exact to well under a millimetre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True)
class LocalFrame:
    """East-North-Up frame whose origin is (lat0_deg, lon0_deg, alt0_m) on the WGS84 ellipsoid."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0

    def to_enu(self, lat_deg, lon_deg, alt_m=0.0):
        """WGS84 (degrees, metres above the ellipsoid or AMSL, consistently) to ENU metres."""
        e, n, u = pymap3d.geodetic2enu(
            np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(alt_m, float),
            self.lat0_deg, self.lon0_deg, self.alt0_m,
        )
        return e, n, u

    def to_wgs84(self, east_m, north_m, up_m=0.0):
        """ENU metres to WGS84 (lat_deg, lon_deg, alt_m)."""
        lat, lon, alt = pymap3d.enu2geodetic(
            np.asarray(east_m, float), np.asarray(north_m, float), np.asarray(up_m, float),
            self.lat0_deg, self.lon0_deg, self.alt0_m,
        )
        return lat, lon, alt

    def as_dict(self) -> dict:
        return {"lat0_deg": self.lat0_deg, "lon0_deg": self.lon0_deg, "alt0_m": self.alt0_m}

    @classmethod
    def from_dict(cls, d: dict) -> "LocalFrame":
        return cls(float(d["lat0_deg"]), float(d["lon0_deg"]), float(d.get("alt0_m", 0.0)))


def haversine_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Great-circle distance in metres on a mean-radius sphere (for quick checks, not geometry)."""
    p1, p2 = np.radians(lat1_deg), np.radians(lat2_deg)
    dp = p2 - p1
    dl = np.radians(np.asarray(lon2_deg) - np.asarray(lon1_deg))
    a = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(a))
