"""Synthetic roof flights for tests/test_roof_area.py and benchmarks/bench_roof_area.py: a slow straight pass over one
building at a chosen height above its roof and gimbal pitch, planned on a rough copy of the site
(footprints grown, shifted, heights off) and flown and rendered in the exact world, then
ingested with the rough site, as a user's flight would be.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from simlogs.gen_sites import rough_site_geojson  # noqa: F401 (tests/test_roof_area.py imports it from here)


def pass_mission(site, building: str, height_above_roof_m: float, gimbal_pitch_deg: float = -90.0,
                 length_m: float = 8.0, speed_m_s: float = 2.0, camera: str = "sim_720p"):
    """A straight northward pass over ``building`` of ``site`` (a ``Site``) at ``height_above_roof_m``
    above its roof, recording video from start to end; oblique passes (pitch above -90) keep the
    roof centre on the optical axis at the pass's midpoint."""
    from missions.geometry import refresh_wgs84
    from missions.plan import plan_mission

    base = plan_mission(site, "roof", [building], camera, {"height_above_roof_m": height_above_roof_m,
                                                             "capture": "video", "min_clearance_m": 0.0})
    b = site.building(building)
    x0, y0, x1, y1 = b.footprint_enu.bounds
    ce, cn = (x0 + x1) / 2, (y0 + y1) / 2
    up = b.height_m + height_above_roof_m
    back = height_above_roof_m * math.tan(math.radians(90.0 + gimbal_pitch_deg))
    proto = base.waypoints[0]
    start = (ce, cn - back - length_m / 2)
    end = (ce, cn - back + length_m / 2)
    pts = [(start[0], start[1] - 3.0, None, "approach"), (start[0], start[1], "start_video", "lane"),
           (end[0], end[1], "stop_video", "lane"), (end[0], end[1] + 3.0, None, "lane")]
    wps = [dataclasses.replace(proto, east_m=e, north_m=n, up_m=up, yaw_deg=0.0, gimbal_pitch_deg=gimbal_pitch_deg,
                               speed_m_s=speed_m_s, camera_action=act, segment=seg)
           for e, n, act, seg in pts]
    wps.append(dataclasses.replace(base.waypoints[-1]))
    refresh_wgs84(site, 0.0, wps)
    base.waypoints = wps
    return base


def roof_flight(out_dir: Path, building: str, height_above_roof_m: float, gimbal_pitch_deg: float = -90.0,
                resolution: tuple[int, int] = (1280, 720), fps: float = 2.0, max_frames: int = 0,
                rough: bool = True, site_geojson: dict | None = None, noise: str = "default",
                length_m: float = 8.0, shadows: bool = True, seed: int = 0) -> tuple[Path, dict]:
    """Plan (on the rough site), render (the exact world) and ingest one pass; returns the
    dataset folder and ``truth.json``."""
    from missions.model import save_mission
    from simlogs.demo_site import demo_site_geojson
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from simlogs.world import world_from_geojson
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.site import site_from_geojson

    out_dir = Path(out_dir)
    exact = site_geojson or demo_site_geojson()
    plan_geo = rough_site_geojson(exact) if rough else exact
    plan_site = site_from_geojson(plan_geo, name="rough")
    mission = pass_mission(plan_site, building, height_above_roof_m, gimbal_pitch_deg, length_m)
    mission.site = plan_geo
    out_dir.mkdir(parents=True, exist_ok=True)
    save_mission(mission, out_dir / "mission.json")
    world = world_from_geojson(exact, seed=seed, name="exact")
    s = FlightSettings(fps=fps, width_px=resolution[0], height_px=resolution[1], max_frames=max_frames or None,
                       shadows=shadows, seed=seed)
    synthetic_flight(None, "roof", [building], out_dir / "sim", settings=s, noise=noise, world=world,
                     mission=mission)
    ds_dir = out_dir / "ds"
    # a straight pass has no turn for the optical-flow sync to lock on: the video's start as the
    # log records it gives the offset (what a user reads from the log's recording flag)
    logged = json.loads((out_dir / "sim" / "frames_truth" / "poses.json").read_text())["video_start_logged_s"]
    ingest_video(out_dir / "sim" / "video.mp4", out_dir / "sim" / "flight.tlog", ds_dir,
                 capture_from_options(out_dir / "mission.json"), fps_hz=fps, offset_s=float(logged))
    truth = json.loads((out_dir / "sim" / "truth.json").read_text())
    return ds_dir, truth


def roof_shapes_site_geojson() -> dict:
    """A site with a gable (G), a hip (H) and an L-shaped flat (L) building, well apart, around the
    demo site's origin (WGS84 GeoJSON, as users give sites)."""
    from simlogs.demo_site import DEMO_ORIGIN

    buildings = [
        ("G", [(-40.0, -6.0), (-26.0, -6.0), (-26.0, 4.0), (-40.0, 4.0)], 8.0, "gable"),
        ("H", [(-6.0, -6.0), (7.0, -6.0), (7.0, 5.0), (-6.0, 5.0)], 7.5, "hip"),
        ("L", [(25.0, -8.0), (45.0, -8.0), (45.0, 0.0), (33.0, 0.0), (33.0, 10.0), (25.0, 10.0)], 9.0, "flat"),
    ]
    feats = []
    for name, ring, height, roof in buildings:
        coords = []
        for e, n in ring + ring[:1]:
            lat, lon, _ = DEMO_ORIGIN.to_wgs84(e, n, 0.0)
            coords.append([round(float(lon), 9), round(float(lat), 9)])
        feats.append({"type": "Feature", "properties": {"name": name, "height_m": height, "roof": roof,
                                                        "ground_alt_m": DEMO_ORIGIN.alt0_m},
                      "geometry": {"type": "Polygon", "coordinates": [coords]}})
    for e, n, r, h in [(-33.0, 12.0, 2.5, 8.0), (15.0, -14.0, 2.0, 6.0), (0.0, 14.0, 2.2, 7.0)]:
        lat, lon, _ = DEMO_ORIGIN.to_wgs84(e, n, 0.0)
        feats.append({"type": "Feature", "properties": {"kind": "tree", "crown_radius_m": r, "height_m": h},
                      "geometry": {"type": "Point", "coordinates": [round(float(lon), 9), round(float(lat), 9)]}})
    return {"type": "FeatureCollection", "name": "roof shapes", "features": feats}
