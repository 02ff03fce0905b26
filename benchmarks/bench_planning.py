"""Planning time, coverage and clearance of the three modes on the demo's 2-building pair.

Baseline: a QGroundControl-style Survey over the same roofs (overlap computed at the height
above HOME, as QGC's Survey does, lanes and photos only over the polygon, no edge margins),
run through the same camera model in the same process. It shows what the roof-referenced
overlap and the edge margins buy.

Run: ``.venv/bin/python benchmarks/bench_planning.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from missions.coverage import count_views, polygon_samples, required_views  # noqa: E402
from missions.geometry import dominant_heading_deg, footprints_union, from_grid, heading_vector, stations, to_grid  # noqa: E402
from missions.plan import plan_mission  # noqa: E402
from shapely.geometry import LineString, MultiPoint  # noqa: E402
from simlogs.demo_site import demo_site_geojson  # noqa: E402
from uvrsab_gcs.camera import CAMERAS  # noqa: E402
from uvrsab_gcs.site import site_from_geojson  # noqa: E402

CASES = [
    ("roof", ["A", "B"], {}),
    ("roof", ["A", "B"], {"trigger": "distance"}),
    ("roof", ["A", "B"], {"preset": "layout"}),
    ("frontal", ["A", "B"], {}),
    ("frontal", ["A", "B"], {"passes": "columns"}),
    ("in-between", ["A", "B"], {}),
    ("in-between", ["A", "B"], {"capture": "photo"}),
]


def qgc_style_survey(site, names, camera, height_above_roof_m, front, side):
    """Shots of a QGC-like survey: spacing from the altitude above home, photos over the polygon."""
    roofs = [site.building(n) for n in names]
    alt = max(b.height_m for b in roofs) + height_above_roof_m
    lane = camera.lane_spacing_m(alt, side)  # QGC: distance = altitude above home (ground)
    trig = camera.trigger_distance_m(alt, front)
    region = footprints_union(site, names)
    hull = MultiPoint([p for b in roofs for p in b.footprint_enu.exterior.coords]).convex_hull
    u = heading_vector(dominant_heading_deg(hull))
    g = to_grid(region, u)
    s0, t0, s1, t1 = g.bounds
    n = int(np.ceil((t1 - t0) / lane - 1e-9)) + 1  # first transect on the polygon's edge
    shots = []
    yaw = float(np.degrees(np.arctan2(u[0], u[1])))
    for k in range(n):
        t = min(t0 + k * lane, t1)
        seg = g.intersection(LineString([(s0 - 1, t), (s1 + 1, t)]))
        if seg.is_empty:
            continue
        a, _, b, _ = seg.bounds
        for x in stations(a, b, trig):
            e, nn = from_grid(x, t, u)
            shots.append((np.array([e, nn, alt]), yaw, -90.0))
    return shots, lane, trig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    site = site_from_geojson(demo_site_geojson())
    cam = CAMERAS["mavic_mini"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"site: demo pair A (12 m) / B (9 m), 3.0 m gap; camera {cam.name}; median of {args.repeat} runs; "
          f"load average {load:.1f} on {os.cpu_count()} CPUs\n")
    head = (f"{'mode':<11}{'options':<22}{'wps':>5}{'items':>6}{'imgs':>6}{'len m':>8}{'dur s':>7}{'GSD cm':>8}"
            f"{'clear m':>8}{'views min/need':>15}{'covered':>9}{'wall ms':>9}{'cpu ms':>8}")
    print(head)
    print("-" * len(head))
    for mode, names, opts in CASES:
        times, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            m = plan_mission(site, mode, names, cam, opts)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        s, c = m.summary, m.summary["coverage"]
        imgs = s.get("frame_count", s["photo_count"]) or s["photo_count"]
        label = ",".join(f"{k}={v}" for k, v in opts.items()) or "defaults"
        print(f"{mode:<11}{label:<22}{len(m.waypoints):>5}{s['mission_item_count']:>6}{imgs:>6}{s['length_m']:>8.0f}"
              f"{s['duration_s']:>7.0f}{s['gsd_cm_px']:>8.3f}{s['min_clearance_m']:>8.2f}"
              f"{c['min_views']:>8}/{c['required_views']:<6}{100 * c['fraction_at_required']:>8.1f}%"
              f"{1000 * statistics.median(times):>9.1f}{1000 * statistics.median(cpu):>8.1f}")
    # baseline against the project's roof plan, same camera model
    print("\nroof overlap: QGC-style survey (overlap at height above home) vs uvrsab (at the roof)")
    ours = plan_mission(site, "roof", ["A", "B"], cam)
    t0 = time.perf_counter()
    base_shots, lane, trig = qgc_style_survey(site, ["A", "B"], cam, 15.0, 0.8, 0.7)
    base_ms = 1000 * (time.perf_counter() - t0)
    need = required_views(0.8, 0.7)
    from missions.coverage import shots as mission_shots

    for label, shot_list, ls, td, ms in (
        ("QGC-style", base_shots, lane, trig, base_ms),
        ("uvrsab", mission_shots(ours), ours.summary["lane_spacing_m"], ours.summary["trigger_distance_m"],
         1000 * ours.summary["planning_time_s"]),
    ):
        parts = []
        for n in ("A", "B"):
            b = site.building(n)
            views = count_views(polygon_samples(b.footprint_enu, b.height_m), shot_list, cam)
            parts.append(f"{n}: min {views.min():>2} views, {100 * np.mean(views >= need):5.1f}% at >= {need}, "
                         f"{100 * np.mean(views >= 1):5.1f}% seen")
        print(f"  {label:<10} lanes {ls:5.2f} m, trigger {td:5.2f} m, {len(shot_list):>3} photos, "
              f"{'; '.join(parts)}; {ms:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
