"""Geometry shared by the planners: headings, grid frames, lawnmower lanes, waypoint building.

Headings (``*_heading_deg``, ``yaw_deg``) are compass degrees, clockwise from north; ENU vectors
are (east, north). A *grid frame* is a unit vector ``u`` along the lanes and ``v`` across them
(``v`` is ``u`` turned 90 degrees counter-clockwise); ``s = p . u`` and ``t = p . v`` are a
point's coordinates in it.
"""

from __future__ import annotations

import math

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from uvrsab_gcs.site import Site

from .model import Waypoint


def heading_deg(vec) -> float:
    """Compass heading (0..360, clockwise from north) of an ENU direction."""
    h = round(float(math.degrees(math.atan2(vec[0], vec[1]))), 6) % 360.0
    return 0.0 if h >= 360.0 - 1e-9 else h


def heading_vector(heading_deg_: float) -> np.ndarray:
    """Unit ENU (east, north) vector for a compass heading."""
    r = math.radians(heading_deg_)
    return np.array([math.sin(r), math.cos(r)])


def left_normal(u: np.ndarray) -> np.ndarray:
    """``u`` turned 90 degrees counter-clockwise."""
    return np.array([-u[1], u[0]])


def dominant_heading_deg(poly: Polygon) -> float:
    """Heading (0..180) of the long side of the polygon's minimum-area bounding rectangle."""
    rect = poly.minimum_rotated_rectangle
    pts = np.asarray(rect.exterior.coords)[:4, :2]
    sides = [pts[(i + 1) % 4] - pts[i] for i in range(2)]
    longest = max(sides, key=lambda s: float(np.hypot(*s)))
    return heading_deg(longest) % 180.0


def to_grid(poly, u: np.ndarray):
    """The geometry in grid coordinates (s along ``u``, t along its left normal)."""
    v = left_normal(u)
    return affinity.affine_transform(poly, [u[0], u[1], v[0], v[1], 0.0, 0.0])


def from_grid(s: float, t: float, u: np.ndarray) -> np.ndarray:
    """ENU point for grid coordinates (s, t)."""
    return s * u + t * left_normal(u)


def lawnmower_lanes(region, u: np.ndarray, lane_spacing_m: float, half_width_m: float,
                    across_margin_m: float, along_margin_m: float) -> list[tuple[float, float, float]]:
    """Lanes (t, s_start, s_end) covering ``region`` with a camera footprint ``2*half_width_m`` wide.

    Lanes run along ``u`` at exactly ``lane_spacing_m``, centred on the region, and reach
    ``across_margin_m`` past its edges on both sides (half the footprint width gives the edges
    the full side overlap). Each lane spans the part of the region inside its own footprint strip
    (``t +- half_width_m``) plus ``along_margin_m`` at both ends, so an L-shape's lanes stop where
    the roof does. Lanes whose footprint misses the region are dropped.
    """
    g = to_grid(region, u)
    s0, t0, s1, t1 = g.bounds
    need = t1 - t0 + 2 * across_margin_m
    n = int(math.ceil(need / lane_spacing_m - 1e-9)) + 1
    span = (n - 1) * lane_spacing_m
    mid = 0.5 * (t0 + t1)
    lanes = []
    for k in range(n):
        t = mid - span / 2 + k * lane_spacing_m
        strip = box(s0 - 1.0, t - half_width_m, s1 + 1.0, t + half_width_m)
        part = g.intersection(strip)
        if part.is_empty or part.area < 1e-9:
            continue
        a, _, b, _ = part.bounds
        lanes.append((t, a - along_margin_m, b + along_margin_m))
    return lanes


def serpentine(lanes: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    """Alternate lane directions: (t, s_from, s_to)."""
    return [(t, a, b) if i % 2 == 0 else (t, b, a) for i, (t, a, b) in enumerate(lanes)]


def stations(s_from: float, s_to: float, step_m: float) -> np.ndarray:
    """Positions from ``s_from`` towards ``s_to`` at exactly ``step_m``, reaching or passing ``s_to``."""
    length = abs(s_to - s_from)
    n = int(math.ceil(length / step_m - 1e-9)) + 1
    sign = 1.0 if s_to >= s_from else -1.0
    return s_from + sign * step_m * np.arange(n)


def footprints_union(site: Site, names: list[str]):
    return unary_union([site.buildings[n].footprint_enu for n in names])


def refresh_wgs84(site: Site, home_up_m: float, wps: list[Waypoint]) -> None:
    """Recompute lat/lon/alt_rel of waypoints from their ENU positions (vectorised)."""
    if not wps:
        return
    e = np.array([w.east_m for w in wps])
    n = np.array([w.north_m for w in wps])
    u = np.array([w.up_m for w in wps])
    lat, lon, _ = site.frame.to_wgs84(e, n, u)
    for w, la, lo in zip(wps, np.atleast_1d(lat), np.atleast_1d(lon)):
        w.lat, w.lon, w.alt_rel_m = float(la), float(lo), w.up_m - home_up_m
