"""Repeatability of the roof area (issue 25, item 3): a roof's area from each frame that holds it
whole, and their spread (``area_cv_pct``, goal at most 2 %), printed as a table.

Synthetic roof flights (``tests/roof_flights.py``: a straight nadir or oblique pass high enough that
frames hold the whole roof, planned on the rough footprints, rendered in the exact world, ingested
with the rough site), the roof_mask and roof_area stages as a user runs them. Per case and seed: the
frames that hold the roof whole, their CV, the CV without the frames named as disagreeing, those
frames, and the stage's area against the world's truth (for context; the spread is measured from
the frames alone). ``--baseline`` runs roof_area again without the masks' height check
(``roof_area.height_check=false``) on the same masks, beside it.

Synthetic surveys (``--surveys KEEP``, ``tests/buildings_flights.py``'s villages as
``benchmarks/bench_buildings.py --keep KEEP`` keeps them: a video lawnmower 30 m above the roofs,
640x360, ingested without a site, sfm with densify=always, then the buildings stage): the
survey's own video and log ingested again with its ``site_detected.geojson`` as the site (every
detected building named), then roof_mask and roof_area (the roof plane by parallax: the first
ingest's sfm cloud is in another local frame), per detected building. The village's truth is read
only to print the matched building's plan area beside it.

Nothing in roof_area is tuned on these flights; the seeds are only repeats (``--seeds``,
``--survey-seeds``).

Measured 2026-12-24 (stage version 10, load 5-7 on the 2 shared cores; seeds 1 and 2 for the
roof flights, villages 1 to 4 as bench_buildings kept them; nothing tuned on any):

* roof flights, 1280x720, default noise, the 7 nadir cases x 2 seeds: CV over all the frames that
  hold the roof whole 0.28 to 2.83 % (median 1.1 %), 12 of 14 within 2 % (gable G seed 2 2.83 %:
  one frame -7.5 %; hip H seed 2 2.15 %); without the frames named as disagreeing at most 1.65 %,
  14 of 14. ``--baseline`` (no height check): 8 of 14 within 2 % (max 2.87 %). Oblique -60 flat A:
  CV 18.3 and 15.9 % (the height check takes about half of one frame's roof: -48 / -39 %), 1.99
  and 1.19 % without it; and the area is -32 to -39 % off either way (the parallax roof plane 20 m up
  where the roof is 12 m: the pairs split between 11.9 and 20-22 m; not in this item's scope).
* roof flights, 1280x720, field noise, nadir x seeds 1, 2: 12 roofs with a spread (flat A 30 m and
  flat B 50 m, both seed 2, fail: no roof height without sfm), CV 0.68 to 4.79 % (median 2.35 %),
  4 of 12 within 2 %; without the named frames 0.41 to 2.37 %, 10 of 12.
* village surveys 1 to 4 (640x360, 30 m above the roofs, default noise, the detected site): 17
  roofs with a spread (4 more with no roof height from parallax, 3 held whole by 2 frames only):
  CV 0.44 to 36 % (median 1.6 %), 10 of 17 within 2 %; without the named frames 0.44 to 2.50 %,
  13 of 17 (over: 2.12, 2.32, 2.37, 2.50 %).

Usage: ``python benchmarks/bench_repeatability.py [--work DIR] [--seeds 1,2] [--noise default|field]
[--resolution 1280x720] [--cases NAME,...] [--baseline] [--surveys KEEP --survey-seeds 2,3]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_roof_area import CASES as ROOF_CASES  # noqa: E402  (name, building, height above roof, pitch, site)

CASES = [c for c in ROOF_CASES if c[0] in {
    "flat A nadir 30 m", "flat A nadir 60 m", "flat B nadir 50 m", "U plan C nadir 60 m", "gable G nadir 40 m",
    "hip H nadir 40 m", "L plan L nadir 40 m", "flat A oblique -60 40 m"}]


def flight(work: Path, case: tuple, seed: int, noise: str, resolution: tuple[int, int]) -> tuple[Path, dict]:
    """The case's rendered and ingested flight (kept in ``work`` between runs) and its truth."""
    from roof_flights import roof_flight, roof_shapes_site_geojson

    name, b, h, pitch, site = case
    out = work / f"{name.replace(' ', '_')}_{noise}_s{seed}_{resolution[0]}x{resolution[1]}"
    if not (out / "ds" / "frames.json").exists():
        shutil.rmtree(out, ignore_errors=True)
        geo = roof_shapes_site_geojson() if site == "shapes" else None
        roof_flight(out, b, h, pitch, site_geojson=geo, length_m=max(8.0, 0.16 * (h + 12.0)), noise=noise,
                    seed=seed, resolution=resolution)
    return out / "ds", json.loads((out / "sim" / "truth.json").read_text())["buildings"][b]


def measure(ds_dir: Path, building: str, settings: dict) -> dict:
    """roof_area (with roof_mask before it where its masks are missing) and the building's entry."""
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    ds = FlightDataset(ds_dir)
    t0 = time.perf_counter()
    res = run_stages(ds, ["roof_area"], {"roof_area": settings} if settings else {})["stages"]["roof_area"]
    if res["status"] != "ok":
        return {"error": str(res.get("error"))[:80], "wall_s": time.perf_counter() - t0}
    art = ds.read_json("roof_area.json")
    entry = art["buildings"].get(building) or art["buildings"][art["main"]]
    return {**entry, "wall_s": time.perf_counter() - t0}


def survey(work: Path, keep: Path, seed: int) -> tuple[Path, dict]:
    """The kept village survey of ``seed`` ingested again into ``work`` with its detected site;
    its village GeoJSON (the truth)."""
    from bench_buildings import _flight  # noqa: F401 (the survey and its sfm, made when not kept)
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.stages import discover_stages, run_stages

    src = keep / f"s{seed}"
    if not (src / "ds" / "site_detected.geojson").exists():
        ds_dir, _ = _flight(keep, seed, (640, 360))
        run_stages(FlightDataset(ds_dir), ["buildings"], stages=discover_stages()[0])
    out = work / f"survey_s{seed}"
    if not (out / "ds" / "frames.json").exists():
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        site = out / "site_detected.geojson"
        shutil.copy(src / "ds" / "site_detected.geojson", site)
        names = [f["properties"]["name"] for f in json.loads(site.read_text())["features"]]
        logged = json.loads((src / "sim" / "frames_truth" / "poses.json").read_text())["video_start_logged_s"]
        ingest_video(src / "sim" / "video.mp4", src / "sim" / "flight.tlog", out / "ds",
                     capture_from_options(mode="roof", site=site, buildings=names), fps_hz=0.5,
                     offset_s=float(logged))
    return out / "ds", json.loads((src / "village.geojson").read_text())


def survey_rows(ds_dir: Path, village: dict, settings: dict, tag: str, seed: int) -> list[float]:
    """roof_area over the survey; a row per detected building; their CVs."""
    from buildings_flights import truth_buildings
    from shapely.geometry import Polygon
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    ds = FlightDataset(ds_dir)
    res = run_stages(ds, ["roof_area"], {"roof_area": settings} if settings else {})["stages"]["roof_area"]
    if res["status"] != "ok":
        print(f"| survey seed {seed}{tag}: roof_area {res['status']}: {str(res.get('error'))[:100]}")
        return []
    from uvrsab_gcs.site import site_from_geojson

    truth = truth_buildings(village)
    truth_wgs84 = {n: Polygon(b.footprint_wgs84) for n, b in site_from_geojson(village).buildings.items()}
    site = ds.site()
    art = ds.read_json("roof_area.json")
    cvs = []
    for name, r in art["buildings"].items():
        det = Polygon(site.buildings[name].footprint_wgs84)
        best = max(truth.items(), key=lambda t: truth_wgs84[t[0]].intersection(det).area)
        print(row_text(f"survey s{seed} {name} ~ {best[0]} {best[1]['roof']}{tag}", r, best[1]["area_m2"]),
              flush=True)
        if not tag and r.get("area_cv_pct") is not None:
            cvs.append(r["area_cv_pct"])
    for name, why in (art.get("buildings_without_area") or {}).items():
        print(f"| survey s{seed} {name}{tag}: no area ({why[:100]})")
    return cvs


def row_text(label: str, r: dict, truth_m2: float) -> str:
    if "error" in r:
        return f"| {label:<44} | failed: {r['error']}"
    cv = "—" if r.get("area_cv_pct") is None else f"{r['area_cv_pct']:.2f}"
    cv_ok = "—" if r.get("area_cv_agreeing_pct") is None else f"{r['area_cv_agreeing_pct']:.2f}"
    bad = ", ".join(f"{Path(d['frame']).stem} {d['deviation_pct']:+.1f}%" for d in r.get("frames_disagreeing") or [])
    err = 100.0 * (r["area_m2"] / truth_m2 - 1.0)
    return (f"| {label:<44} | {len(r.get('area_per_frame') or []):3d}/{r.get('frames_seen', 0):3d} | {cv:>6} | "
            f"{cv_ok:>6} | {r['area_m2']:7.1f} | {truth_m2:7.1f} | {err:+6.2f}% | {r['method']:<11} | "
            f"{bad or 'none'}" + ("" if r.get("area_cv_pct") is not None else f" ({r.get('area_cv_why')})"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "uvrsab_bench_repeatability",
                    help="rendered flights (kept between runs)")
    ap.add_argument("--seeds", default="1,2", help="simulator seeds (repeats; nothing is tuned on them)")
    ap.add_argument("--noise", default="default", help="simulator noise model: default or field")
    ap.add_argument("--resolution", default="1280x720", help="video size WIDTHxHEIGHT")
    ap.add_argument("--cases", default=None, help="only the cases whose name holds one of these (comma-separated)")
    ap.add_argument("--baseline", action="store_true", help="also without the masks' height check, beside it")
    ap.add_argument("--surveys", type=Path, default=None, help="bench_buildings' kept village surveys (KEEP/sN)")
    ap.add_argument("--survey-seeds", default="2,3", help="the village seeds")
    a = ap.parse_args()
    w, h = (int(v) for v in a.resolution.lower().split("x"))
    cases = [c for c in CASES if a.cases != "none" and not a.cases or any(s.strip() and s.strip() in c[0] for s in a.cases.split(","))]
    print(f"load {' '.join(f'{x:.1f}' for x in os.getloadavg())}; roof flights: "
          + (f"noise {a.noise}, {w}x{h}, seeds {a.seeds}" if cases else "none")
          + (f"; village surveys {a.survey_seeds} from {a.surveys}" if a.surveys else ""))
    print(f"| {'case (seed)':<44} | whole/seen | CV % | CV % w/o disagreeing | area m2 | truth m2 | error | "
          "method | frames disagreeing")
    cvs = []
    for case in cases:
        for seed in (int(s) for s in a.seeds.split(",")):
            ds_dir, truth = flight(a.work, case, seed, a.noise, (w, h))
            variants = [("", {})] + ([(" [no height check]", {"height_check": "false"})] if a.baseline else [])
            for tag, settings in variants:
                r = measure(ds_dir, case[1], settings)
                print(row_text(f"{case[0]} (seed {seed}){tag}", r, truth["roof_area_m2"]), flush=True)
                if not tag and r.get("area_cv_pct") is not None:
                    cvs.append(r["area_cv_pct"])
    variants = [("", {})] + ([(" [no height check]", {"height_check": "false"})] if a.baseline else [])
    for seed in ((int(x) for x in a.survey_seeds.split(",")) if a.surveys else ()):
        ds_dir, village = survey(a.work, a.surveys, seed)
        for tag, settings in variants:
            cvs += survey_rows(ds_dir, village, settings, tag, seed)
    if cvs:
        within = sum(1 for v in cvs if v <= 2.0)
        print(f"CV over frames: median {sorted(cvs)[len(cvs) // 2]:.2f} %, max {max(cvs):.2f} %; "
              f"{within} of {len(cvs)} roofs within 2 %")


if __name__ == "__main__":
    main()
