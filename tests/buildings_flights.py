"""Synthetic nadir surveys for tests/test_buildings*.py and benchmarks/bench_buildings.py: a small
village (several buildings of different heights and roofs, a shed under 20 m2, trees) drawn from a
seed, flown in roof mode (a video lawnmower over all of it) and rendered at a small resolution,
then ingested WITHOUT a site file (the survey must find the buildings itself).

The exact village GeoJSON is the truth the test and the benchmark score against; the analysis
never reads it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

ROOFS = ("flat", "gable", "hip")


def _ring(cx: float, cy: float, w: float, length: float, turn_deg: float) -> list[tuple[float, float]]:
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    pts = [(-w / 2, -length / 2), (w / 2, -length / 2), (w / 2, length / 2), (-w / 2, length / 2)]
    return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts]


def village_site_geojson(seed: int = 0, n_buildings: int = 6, extent_m: float = 70.0) -> dict:
    """``n_buildings`` rectangular buildings (6-18 m by 6-22 m, 3.5-15 m high, flat/gable/hip,
    turned up to 35 degrees) at least 6 m apart inside ``extent_m`` square, one 3.5 x 4 m shed
    (under 20 m2), and 5-8 trees in the open ground between them."""
    from shapely.geometry import Point, Polygon

    from simlogs.demo_site import DEMO_ORIGIN
    from simlogs.gen_sites import _feature

    rng = np.random.default_rng([int(seed), 25])
    half = extent_m / 2
    polys: list[Polygon] = []
    feats = []
    tries = 0
    while len(polys) < n_buildings and tries < 2000:
        tries += 1
        w, length = rng.uniform(6, 18), rng.uniform(6, 22)
        ring = _ring(rng.uniform(-half, half), rng.uniform(-half, half), w, length, rng.uniform(-35, 35))
        p = Polygon(ring)
        if any(p.distance(q) < 6.0 for q in polys):
            continue
        polys.append(p)
        roof = ROOFS[len(polys) % 3] if w * length > 60 else "flat"
        feats.append(_feature(f"B{len(polys):02d}", ring, round(float(rng.uniform(3.5, 15.0)), 2), DEMO_ORIGIN,
                              roof))
    while True:  # the shed: too small to count as a building
        ring = _ring(rng.uniform(-half, half), rng.uniform(-half, half), 3.5, 4.0, rng.uniform(-30, 30))
        p = Polygon(ring)
        if all(p.distance(q) > 5.0 for q in polys):
            polys.append(p)
            feats.append(_feature("SHED", ring, 2.8, DEMO_ORIGIN, "flat"))
            break
    trees = 0
    while trees < int(rng.integers(5, 9)):
        e, n = rng.uniform(-half, half), rng.uniform(-half, half)
        r = float(rng.uniform(2.0, 4.0))
        if any(Point(e, n).distance(q) < r + 2.0 for q in polys):
            continue
        lat, lon, _ = DEMO_ORIGIN.to_wgs84(e, n, 0.0)
        feats.append({"type": "Feature", "properties": {"kind": "tree", "crown_radius_m": r,
                                                        "height_m": float(rng.uniform(6, 11))},
                      "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]}})
        polys.append(Point(e, n).buffer(r))
        trees += 1
    return {"type": "FeatureCollection", "name": f"village seed {seed}", "features": feats}


def truth_buildings(site_geojson: dict) -> dict[str, dict]:
    """The village's buildings as the world builds them: name -> {footprint_enu (shapely),
    height_m, roof, area_m2} (the truth a test or benchmark scores against)."""
    from uvrsab_gcs.site import site_from_geojson

    site = site_from_geojson(site_geojson, name="truth")
    return {n: {"footprint_enu": b.footprint_enu, "height_m": b.height_m, "roof": b.roof,
                "area_m2": float(b.footprint_enu.area)} for n, b in site.buildings.items()}


def survey_flight(out_dir: Path, seed: int = 0, resolution: tuple[int, int] = (640, 360), fps: float = 0.5,
                  height_above_roof_m: float = 30.0, noise: str = "default", shadows: bool = True,
                  n_buildings: int = 6, extent_m: float = 70.0) -> tuple[Path, dict]:
    """Plan a roof-mode video lawnmower over every building of the village of ``seed``, render it
    in the exact world, ingest it with no site; returns the dataset folder and the village GeoJSON."""
    from missions.model import save_mission
    from missions.plan import plan_mission
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from simlogs.world import world_from_geojson
    from uvrsab_gcs.ingest import Capture, ingest_video
    from uvrsab_gcs.site import site_from_geojson

    out_dir = Path(out_dir)
    geo = village_site_geojson(seed, n_buildings, extent_m)
    site = site_from_geojson(geo, name="village")
    names = list(site.buildings)
    mission = plan_mission(site, "roof", names, "sim_720p",
                           {"height_above_roof_m": height_above_roof_m, "capture": "video", "front_overlap": 0.8,
                            "side_overlap": 0.6, "min_clearance_m": 0.0, "fps": fps})
    mission.site = None
    out_dir.mkdir(parents=True, exist_ok=True)
    save_mission(mission, out_dir / "mission.json")
    world = world_from_geojson(geo, seed=seed, name="village")
    s = FlightSettings(fps=fps, width_px=resolution[0], height_px=resolution[1], shadows=shadows, seed=seed)
    synthetic_flight(None, "roof", names, out_dir / "sim", settings=s, noise=noise, world=world, mission=mission)
    (out_dir / "village.geojson").write_text(json.dumps(geo))
    ds_dir = out_dir / "ds"
    logged = json.loads((out_dir / "sim" / "frames_truth" / "poses.json").read_text())["video_start_logged_s"]
    ingest_video(out_dir / "sim" / "video.mp4", out_dir / "sim" / "flight.tlog", ds_dir,
                 Capture(mode="roof"), fps_hz=fps, offset_s=float(logged))
    return ds_dir, geo


def score_detections(detected_features: list[dict], site_geojson: dict, min_area_m2: float = 20.0) -> dict:
    """Detections against the village's truth: per true building of ``min_area_m2`` or more the
    detection it overlaps best (IoU above 0.3 matches), its IoU and height error; the detection F1;
    ``false``: detections matching no such building (a tree, the shed, a field or road), each with
    what truth lies under it (``on``: a building's name, ``SHED``-like small ones, or ``open``)."""
    from shapely.geometry import Polygon

    from uvrsab_gcs.site import site_from_geojson

    frame = site_from_geojson(site_geojson).frame
    truth = truth_buildings(site_geojson)
    polys = []
    for f in detected_features:
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], 0.0)
        polys.append((Polygon(np.column_stack([e, n])).buffer(0), f["properties"]))
    big = {k: t for k, t in truth.items() if t["area_m2"] >= min_area_m2}
    matched, rows = set(), {}
    for name, t in big.items():
        fp = t["footprint_enu"]
        best = max(((p.intersection(fp).area / p.union(fp).area, k) for k, (p, _) in enumerate(polys)
                    if k not in matched), default=(0.0, -1))
        if best[0] > 0.3:
            matched.add(best[1])
            props = polys[best[1]][1]
            rows[name] = {"iou": best[0], "dh_m": props["height_m"] - t["height_m"], "height_m": t["height_m"],
                          "sigma_m": props.get("height_sigma_m"), "roof": t["roof"], "roof_found": props.get("roof")}
    false = []
    for k, (p, props) in enumerate(polys):
        if k in matched:
            continue
        on = [n for n, t in truth.items() if p.intersection(t["footprint_enu"]).area > 0.3 * p.area]
        on += ["tree" for c in _tree_crowns(site_geojson, frame) if p.intersection(c).area > 0.3 * p.area]
        false.append({"name": props.get("name"), "area_m2": round(p.area, 1), "on": on[0] if on else "open"})
    tp = len(rows)
    f1 = 2 * tp / (len(big) + len(polys)) if (big or polys) else 1.0
    return {"true": len(big), "detected": len(polys), "f1": f1, "matched": rows, "false": false}


def _tree_crowns(site_geojson: dict, frame) -> list:
    from shapely.geometry import Point

    out = []
    for f in site_geojson["features"]:
        if f["geometry"]["type"] == "Point" and f["properties"].get("kind") in ("tree", "shrub"):
            lon, lat = f["geometry"]["coordinates"][:2]
            e, n, _ = frame.to_enu(lat, lon, 0.0)
            out.append(Point(float(e), float(n)).buffer(float(f["properties"].get("crown_radius_m", 2.5))))
    return out
