"""Generated sites for tests and benchmarks: an adjacent pair at a chosen gap and orientation,
and a rough copy of any site (the map a user would draw: shifted, grown, heights guessed).

``pair_site_geojson(gap_m, rotation_deg)`` puts two rectangular flat-roofed buildings side by
side with parallel facing facades ``gap_m`` apart, the whole pair turned ``rotation_deg``
counter-clockwise about its centre. ``rough_site_geojson(obj, shift_m, grow_pct, height_error_m,
turn_deg)`` moves every footprint, turns and scales it about its centroid and changes its height: the
footprints are a map, the world is built from the exact ones. ``rough_map_geojson(obj, seed)`` does
the same with each building's own error drawn from a seed (``ROUGH_MAP``: shifted up to 1 m, turned
2 degrees, grown 4 %, heights 0.5 m off): the map ``uvrsab demo`` plans and ingests on.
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


def _rough_feature(f: dict, frame: LocalFrame, shift_m, grow_pct: float, turn_deg: float,
                   height_error_m: float) -> None:
    """Move one building Polygon in place: turned ``turn_deg`` counter-clockwise and grown
    ``grow_pct`` about its centroid (of area), then shifted ``shift_m``; its height off."""
    from shapely.geometry import Polygon

    ring = np.asarray(f["geometry"]["coordinates"][0], float)
    e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], 0.0)
    pts = np.column_stack([e, n])
    c = Polygon(pts).centroid
    centre = np.array([c.x, c.y])
    a = math.radians(turn_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    pts = centre + ((pts - centre) @ rot.T) * (1.0 + grow_pct / 100.0) + np.asarray(shift_m, float)
    lat, lon, _ = frame.to_wgs84(pts[:, 0], pts[:, 1], 0.0)
    f["geometry"]["coordinates"] = [[[float(lo), float(la)] for lo, la in zip(lon, lat)]]
    if "height_m" in f.get("properties", {}):
        f["properties"]["height_m"] = float(f["properties"]["height_m"]) + height_error_m


def _frame_of(obj: dict) -> LocalFrame:
    ring0 = next(f for f in obj["features"] if f["geometry"]["type"] == "Polygon")["geometry"]["coordinates"][0]
    return LocalFrame(float(ring0[0][1]), float(ring0[0][0]), 0.0)


def rough_site_geojson(obj: dict, shift_m=(1.0, 0.0), grow_pct: float = 4.0, height_error_m: float = 0.8,
                       turn_deg: float = 0.0) -> dict:
    """A rough copy of a site GeoJSON: every building polygon turned ``turn_deg`` (counter-clockwise)
    and grown by ``grow_pct`` (lengths) about its centroid, shifted by ``shift_m`` (east, north
    metres), its ``height_m`` off by ``height_error_m``; other features (trees, rooftop objects)
    kept as they are."""
    out = copy.deepcopy(obj)
    frame = _frame_of(out)
    for f in out["features"]:
        if f["geometry"]["type"] == "Polygon":
            _rough_feature(f, frame, shift_m, grow_pct, turn_deg, height_error_m)
    return out


# the map a user would draw of the demo site (issue 26): each footprint shifted up to 1 m, turned
# 2 degrees, grown 4 %, its height 0.5 m off
ROUGH_MAP = {"max_shift_m": 1.0, "turn_deg": 2.0, "grow_pct": 4.0, "height_error_m": 0.5}


def rough_map_geojson(obj: dict, seed: int = 0, max_shift_m: float = ROUGH_MAP["max_shift_m"],
                      turn_deg: float = ROUGH_MAP["turn_deg"], grow_pct: float = ROUGH_MAP["grow_pct"],
                      height_error_m: float = ROUGH_MAP["height_error_m"]) -> tuple[dict, dict]:
    """A rough map of a site, each building wrong in its own way (drawn from ``seed``: the same seed,
    the same map): shifted between half of ``max_shift_m`` and ``max_shift_m`` in a random direction,
    turned ``turn_deg`` either way, grown ``grow_pct``, its height ``height_error_m`` too high or too
    low. Returns (GeoJSON, {building: {"shift_m": [east, north], "turn_deg", "grow_pct",
    "height_error_m"}})."""
    rng = np.random.default_rng([int(seed), 26])
    out = copy.deepcopy(obj)
    frame = _frame_of(out)
    errors = {}
    for k, f in enumerate(out["features"]):
        if f["geometry"]["type"] != "Polygon":
            continue
        r = max_shift_m * rng.uniform(0.5, 1.0)
        a = rng.uniform(0.0, 2.0 * math.pi)
        shift = [round(r * math.cos(a), 3), round(r * math.sin(a), 3)]
        turn = float(turn_deg) * (1.0 if rng.random() < 0.5 else -1.0)
        dh = float(height_error_m) * (1.0 if rng.random() < 0.5 else -1.0)
        _rough_feature(f, frame, shift, grow_pct, turn, dh)
        errors[str(f.get("properties", {}).get("name", k))] = {"shift_m": shift, "turn_deg": turn,
                                                              "grow_pct": float(grow_pct), "height_error_m": dh}
    return out, errors
