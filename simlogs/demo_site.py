"""The built-in demo site used by ``uvrsab demo`` and ``uvrsab tui --sim``.

Near IIT Kanpur (where the paper's flights were made): an adjacent pair ``A``/``B`` with a
3.0 m gap between parallel facades, trees at both ends of the gap (they hide part of the
facades and the gap from a frontal view, the paper's vegetation problem) and low shrubs inside
it (below the in-between flight's lowest pass), and a U-shaped building ``C`` (like the paper's
Building 3) with rooftop objects (NSE). Footprints are built in metres in a local
ENU frame and written as WGS84 GeoJSON, the format users give.

Besides the building Polygons the FeatureCollection holds Point features with
``"kind": "tree"`` or ``"shrub"`` (``crown_radius_m``, ``height_m``) and each building may list ``nse``
objects (``kind``, ``center_m`` offset from the footprint's bounding-box centre, ``size_m``
[width east, length north, height], ``yaw_deg``); the site loader ignores both, the synthetic
world (``simlogs.world``) builds them.
"""

from __future__ import annotations

from pathlib import Path

from uvrsab_gcs.dataset import atomic_write_json
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.site import Site, load_site, site_from_geojson

DEMO_SITE_NAME = "demo"  # the built-in demo site's name, wherever a command asks for a site file

DEMO_ORIGIN = LocalFrame(26.51230, 80.23290, 126.0)
DEMO_GAP_M = 3.0

_BUILDINGS = [
    # name, ENU ring (m), height_m, roof, nse
    ("A", [(-21.5, -8.0), (-1.5, -8.0), (-1.5, 8.0), (-21.5, 8.0)], 12.0, "flat", [
        {"kind": "water_tank", "center_m": [-4.0, 3.0], "size_m": [2.0, 2.0, 1.6], "yaw_deg": 0.0},
        {"kind": "ac_unit", "center_m": [4.0, -4.0], "size_m": [1.2, 0.8, 1.0], "yaw_deg": 0.0},
    ]),
    ("B", [(1.5, -7.0), (17.5, -7.0), (17.5, 9.0), (1.5, 9.0)], 9.0, "flat", [
        {"kind": "solar_panel", "center_m": [1.0, 2.0], "size_m": [4.0, 2.0, 0.4], "yaw_deg": 0.0},
    ]),
    ("C", [(-20.0, 25.0), (20.0, 25.0), (20.0, 50.0), (8.0, 50.0), (8.0, 35.0), (-8.0, 35.0),
           (-8.0, 50.0), (-20.0, 50.0)], 10.0, "flat", [
        {"kind": "water_tank", "center_m": [-14.0, 5.0], "size_m": [2.5, 2.5, 2.0], "yaw_deg": 0.0},
        {"kind": "water_tank", "center_m": [14.0, 5.0], "size_m": [2.5, 2.5, 2.0], "yaw_deg": 0.0},
        {"kind": "ac_unit", "center_m": [0.0, -8.0], "size_m": [1.5, 1.0, 1.1], "yaw_deg": 0.0},
        {"kind": "ac_unit", "center_m": [-4.0, -8.0], "size_m": [1.5, 1.0, 1.1], "yaw_deg": 0.0},
        {"kind": "solar_panel", "center_m": [-14.0, -6.0], "size_m": [5.0, 3.0, 0.5], "yaw_deg": 0.0},
        {"kind": "vent", "center_m": [14.0, -5.0], "size_m": [0.8, 0.8, 1.2], "yaw_deg": 0.0},
    ]),
]

_TREES = [  # (east_m, north_m, crown_radius_m, height_m): two at the ends of the A/B gap, others around
    (0.0, -12.6, 1.9, 7.0), (0.0, 14.5, 2.5, 8.0), (-27.0, 2.0, 3.0, 9.0), (24.0, -2.0, 2.8, 8.5),
    (-3.0, 18.0, 2.0, 6.0), (27.0, 40.0, 3.2, 10.0),
]
_SHRUBS = [  # (east_m, north_m, crown_radius_m, height_m): low bushes inside the A/B gap and along C
    (0.0, -3.0, 0.7, 1.2), (0.2, 3.5, 0.8, 1.4), (-12.0, 23.0, 0.9, 1.3), (12.0, 23.0, 0.9, 1.3),
]


def demo_site_geojson() -> dict:
    """The demo site as a GeoJSON FeatureCollection (lon/lat WGS84)."""
    f = DEMO_ORIGIN
    features = []
    for name, ring, height, roof, nse in _BUILDINGS:
        coords = []
        for e, n in ring + ring[:1]:
            lat, lon, _ = f.to_wgs84(e, n, 0.0)
            coords.append([round(float(lon), 9), round(float(lat), 9)])
        features.append({
            "type": "Feature",
            "properties": {"name": name, "height_m": height, "roof": roof, "ground_alt_m": f.alt0_m, "nse": nse},
            "geometry": {"type": "Polygon", "coordinates": [coords]},
        })
    for kind, plants in (("tree", _TREES), ("shrub", _SHRUBS)):
        for e, n, r, h in plants:
            lat, lon, _ = f.to_wgs84(e, n, 0.0)
            features.append({
                "type": "Feature",
                "properties": {"kind": kind, "crown_radius_m": r, "height_m": h},
                "geometry": {"type": "Point", "coordinates": [round(float(lon), 9), round(float(lat), 9)]},
            })
    return {"type": "FeatureCollection", "name": "uvrsab demo site", "features": features}


def write_demo_site(path: str | Path) -> Path:
    """Write the demo site GeoJSON to ``path`` (atomically) and return the path."""
    path = Path(path)
    atomic_write_json(path, demo_site_geojson())
    return path


def demo_site() -> Site:
    """The built-in demo site (pair A/B with a 3 m gap, U-shaped C) as a ``Site``."""
    return site_from_geojson(demo_site_geojson(), name=DEMO_SITE_NAME, source="built-in demo site")


def load_site_or_demo(path: str | Path) -> Site:
    """The site a command was given: a site file, or ``demo`` (when no such file exists) for the
    built-in demo site. (The ground floor's ``load_site`` reads files only.)"""
    if str(path) == DEMO_SITE_NAME and not Path(path).exists():
        return demo_site()
    return load_site(path)
