"""Generated sites for tests and benchmarks: an adjacent pair at a chosen gap and orientation,
and a rough copy of any site (the map a user would draw: shifted, grown, heights guessed).

``pair_site_geojson(gap_m, rotation_deg)`` puts two rectangular flat-roofed buildings side by
side with parallel facing facades ``gap_m`` apart, the whole pair turned ``rotation_deg``
counter-clockwise about its centre. ``rough_site_geojson(obj, shift_m, grow_pct, height_error_m)``
moves every footprint, scales it about its centroid and changes its height: the footprints are
a map, the world is built from the exact ones.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from uvrsab_gcs.geo import LocalFrame

from .demo_site import DEMO_ORIGIN


def _feature(name: str, ring_enu, height_m: float, frame: LocalFrame, roof: str = "flat") -> dict:
    coords = []
    for e, n in list(ring_enu) + [ring_enu[0]]:
        lat, lon, _ = frame.to_wgs84(e, n, 0.0)
        coords.append([round(float(lon), 10), round(float(lat), 10)])
    return {"type": "Feature", "properties": {"name": name, "height_m": height_m, "roof": roof,
                                               "ground_alt_m": frame.alt0_m},
            "geometry": {"type": "Polygon", "coordinates": [coords]}}


def pair_site_geojson(gap_m: float, rotation_deg: float = 0.0, size_a_m=(14.0, 16.0), size_b_m=(12.0, 15.0),
                      height_a_m: float = 11.0, height_b_m: float = 8.0, offset_b_m: float = 0.8,
                      frame: LocalFrame = DEMO_ORIGIN) -> dict:
    """Buildings ``P`` (west) and ``Q`` (east) with facing facades ``gap_m`` apart (before the
    rotation, the facades run north-south); ``offset_b_m`` shifts Q along the facade."""
    wa, la = size_a_m
    wb, lb = size_b_m
    a = [(-gap_m / 2 - wa, -la / 2), (-gap_m / 2, -la / 2), (-gap_m / 2, la / 2), (-gap_m / 2 - wa, la / 2)]
    b = [(gap_m / 2, -lb / 2 + offset_b_m), (gap_m / 2 + wb, -lb / 2 + offset_b_m),
         (gap_m / 2 + wb, lb / 2 + offset_b_m), (gap_m / 2, lb / 2 + offset_b_m)]
    c, s = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))

    def turn(ring):
        return [(c * x - s * y, s * x + c * y) for x, y in ring]

    return {"type": "FeatureCollection", "name": f"pair gap {gap_m:g} m turned {rotation_deg:g} deg",
            "features": [_feature("P", turn(a), height_a_m, frame), _feature("Q", turn(b), height_b_m, frame)]}


def rough_site_geojson(obj: dict, shift_m=(1.0, 0.0), grow_pct: float = 4.0, height_error_m: float = 0.8) -> dict:
    """A rough copy of a site GeoJSON: every building polygon shifted by ``shift_m`` (east,
    north metres), grown by ``grow_pct`` about its centroid, its ``height_m`` off by
    ``height_error_m``; other features (trees, rooftop objects) kept as they are."""
    out = copy.deepcopy(obj)
    ring0 = next(f for f in out["features"] if f["geometry"]["type"] == "Polygon")["geometry"]["coordinates"][0]
    frame = LocalFrame(float(ring0[0][1]), float(ring0[0][0]), 0.0)
    for f in out["features"]:
        if f["geometry"]["type"] != "Polygon":
            continue
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], 0.0)
        pts = np.column_stack([e, n])
        centre = pts[:-1].mean(axis=0)
        pts = centre + (pts - centre) * (1.0 + grow_pct / 100.0) + np.asarray(shift_m, float)
        lat, lon, _ = frame.to_wgs84(pts[:, 0], pts[:, 1], 0.0)
        f["geometry"]["coordinates"] = [[[float(lo), float(la)] for lo, la in zip(lon, lat)]]
        f["properties"]["height_m"] = float(f["properties"]["height_m"]) + height_error_m
    return out
