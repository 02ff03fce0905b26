"""Accuracy of the distance stage against the synthetic world's truth.

Cases: the demo pair A/B (3 m gap) in the three capture modes, the demo's U-shaped building C
(its wings, 16 m apart), and generated pairs with gaps from 2 to 15 m at different
orientations (a 2 m gap is too narrow to fly in-between: roof and frontal). Every mission is
planned on a ROUGH copy of the site (footprints 1 m east and 0.5 m south, grown 2 %, heights
0.8 m off: 4 % closes the demo gap below what the in-between planner flies) and flown in the
EXACT world; the dataset carries the rough site.

Two levels:

* ``cloud`` (default): the point cloud is sampled from the world as the flown mission's cameras
  see it (``simlogs.cloud``: visibility, noise, leaking vegetation, outliers) and handed to the
  distance stage as the sfm stage's artefacts. Seconds per case.
* ``full``: the real chain, ``uvrsab sim flight --site EXACT --mission PLANNED_ON_ROUGH`` ->
  ``ingest`` -> ``analyze --stage distance`` (vegetation, sfm, distance). Minutes per case.

Prints: case, truth, measured, error (m and %), uncertainty (1 sigma), wall time (full: also the
video-to-gap time, ingest plus analysis; `--fps 2 --ingest-fps 2 --max-video-s 30` is the issue's
60-frame budget of 4 minutes); then the mean
absolute error per level. Run: ``python benchmarks/bench_distance.py [--level full] [--cases ...]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from simlogs.demo_site import demo_site_geojson  # noqa: E402
from simlogs.gen_sites import pair_site_geojson, rough_site_geojson  # noqa: E402

CASES = {
    # name: (site geojson factory, mode, buildings)
    "demo-in-between": (demo_site_geojson, "in-between", ["A", "B"]),
    "demo-frontal": (demo_site_geojson, "frontal", ["A", "B"]),
    "demo-roof": (demo_site_geojson, "roof", ["A", "B"]),
    "demo-U-wings-roof": (demo_site_geojson, "roof", ["C"]),
    "gap2.0-turn25-roof": (lambda: pair_site_geojson(2.0, 25.0), "roof", ["P", "Q"]),
    "gap2.0-turn25-frontal": (lambda: pair_site_geojson(2.0, 25.0), "frontal", ["P", "Q"]),
    "gap4.2-turn-35-in-between": (lambda: pair_site_geojson(4.2, -35.0), "in-between", ["P", "Q"]),
    "gap7.5-turn80-roof": (lambda: pair_site_geojson(7.5, 80.0, offset_b_m=-1.5), "roof", ["P", "Q"]),
    "gap15-turn-50-in-between": (lambda: pair_site_geojson(15.0, -50.0), "in-between", ["P", "Q"]),
    "gap15-turn-50-frontal": (lambda: pair_site_geojson(15.0, -50.0), "frontal", ["P", "Q"]),
}
ROUGH = {"shift_m": (1.0, -0.5), "grow_pct": 2.0, "height_error_m": 0.8}
SCALE = {"scale": 1.0, "scale_uncertainty_pct": 0.3, "scale_sources": ["gps", "baro", "velocity"],
         "residual_m": 0.0, "inlier_frames": 0, "rejected_frames": 0, "method": "bench: cloud sampled in ENU"}


def truth_gap(world, buildings) -> float:
    from simlogs.world import world_truth

    if len(buildings) == 1:
        return next(w["gap_m"] for w in world_truth(world, pairs=[])["wings"] if w["building"] == buildings[0])
    return world_truth(world, pairs=[tuple(buildings)])["pairs"][0]["gap_m"]


def plan_on_rough(rough: dict, mode: str, buildings: list[str]):
    from missions.plan import plan_mission
    from uvrsab_gcs.camera import load_camera
    from uvrsab_gcs.site import site_from_geojson

    cam = load_camera("sim_720p").with_video(1280, 720, 10.0)
    return plan_mission(site_from_geojson(rough, name="rough"), mode, buildings, cam)


def run_cloud_case(name: str, work: Path) -> dict:
    from plugins.distance import DistanceStage
    from uvrsab_gcs.artefacts.point_cloud import SfmCloud
    from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale
    from simlogs.cloud import world_cloud
    from simlogs.world import world_from_geojson
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    make, mode, buildings = CASES[name]
    exact = make()
    rough = rough_site_geojson(exact, **ROUGH)
    world = world_from_geojson(exact)
    truth = truth_gap(world, buildings)
    mission = plan_on_rough(rough, mode, buildings)
    pts, cols, _, poses = world_cloud(world, mode, buildings, density_per_m2=60.0, views=30, mission=mission)
    ds = FlightDataset.create(work / name, capture={"mode": mode, "site": rough, "buildings": buildings})
    SfmCloud.from_colours(pts, cols).save(ds)
    SfmCameras.from_records(poses).save(ds)
    SfmScale(**SCALE).save(ds)
    t0 = time.perf_counter()
    e = run_stages(ds, ["distance"], stages={"distance": DistanceStage()})["stages"]["distance"]
    return _row(name, mode, truth, e, time.perf_counter() - t0, f"{len(pts)} pts")


def run_full_case(name: str, work: Path, fps: float, resolution: str, ingest_fps: float | None = None,
                  max_video_s: float = 0.0) -> dict:
    from missions.model import save_mission
    from simlogs.world import world_from_geojson
    from uvrsab_gcs.dataset import FlightDataset

    make, mode, buildings = CASES[name]
    exact, d = make(), work / name
    rough = rough_site_geojson(exact, **ROUGH)
    d.mkdir(parents=True)
    (d / "exact.geojson").write_text(json.dumps(exact))
    (d / "rough.geojson").write_text(json.dumps(rough))
    save_mission(plan_on_rough(rough, mode, buildings), d / "mission.json")
    truth = truth_gap(world_from_geojson(exact), buildings)
    uv = [str(ROOT / ".venv/bin/uvrsab")] if (ROOT / ".venv/bin/uvrsab").exists() else ["uvrsab"]
    bflags = [x for b in buildings for x in ("-b", b)]
    rate = ["--fps", str(ingest_fps)] if ingest_fps else []  # else the mode's default rate
    steps = [
        uv + ["sim", "flight", "--site", str(d / "exact.geojson"), "--mode", mode, *bflags, "--mission",
              str(d / "mission.json"), "--out", str(d / "flight"), "--fps", str(fps), "--resolution", resolution,
              "--max-frames", str(int(round(max_video_s * fps)))],
        uv + ["ingest", "--video", str(d / "flight/video.mp4"), "--log", str(d / "flight/flight.tlog"),
              "--mission", str(d / "mission.json"), "--out", str(d / "ds"), *rate],
    ]
    times = []
    for cmd in steps:
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if r.returncode != 0:
            return {"case": name, "mode": mode, "truth": truth, "error": r.stderr.strip()[-300:]}
    t1 = time.perf_counter()
    r = subprocess.run(uv + ["analyze", str(d / "ds"), "--stage", "distance"], capture_output=True, text=True)
    wall = time.perf_counter() - t1
    ds = FlightDataset(d / "ds")
    res = ds.read_results()["stages"]
    e = res.get("distance", {"status": "missing", "error": r.stderr.strip()[-300:]})
    sfm = res.get("sfm", {})
    if e.get("status") != "ok" and sfm.get("status") not in (None, "ok"):
        e = {"status": e.get("status"), "error": f"sfm: {sfm.get('error')}"}  # the cause, not "needs sfm/..."
    extra = f"render {times[0]:.0f} s; video to gap {times[1] + wall:.0f} s (ingest {times[1]:.0f}); " \
            f"sfm {sfm.get('wall_s', 0):.0f} s, " \
            f"{(sfm.get('figures', {}).get('registered_frames') or {}).get('value')} of {len(ds.frames())} frames"
    return _row(name, mode, truth, e, wall, extra)


def _row(name, mode, truth, e, wall, extra) -> dict:
    row = {"case": name, "mode": mode, "truth": truth, "wall_s": wall, "extra": extra}
    if e.get("status") != "ok":
        row["error"] = e.get("error", e.get("status"))
        return row
    f = {k: v["value"] for k, v in e["figures"].items()}
    row.update(measured=f["gap_m"], sigma=f["uncertainty_m"], err=f["gap_m"] - truth,
               err_pct=100 * (f["gap_m"] - truth) / truth, min=f["min_gap_m"], max=f["max_gap_m"])
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--level", choices=("cloud", "full"), default="cloud")
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--fps", type=float, default=6.0, help="full: rendered video frame rate")
    ap.add_argument("--resolution", default="1280x720", help="full: rendered video size")
    ap.add_argument("--ingest-fps", type=float, help="full: frames sampled per second (default: the mode's)")
    ap.add_argument("--max-video-s", type=float, default=0.0,
                    help="full: render only the first N seconds of each flight (0: all), e.g. 30 s at "
                         "--ingest-fps 2 for the issue's 60-frame video-to-gap budget")
    ap.add_argument("--keep", help="full/cloud: work folder to keep (default: a temporary one)")
    args = ap.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_distance_"))
    load = os.getloadavg()[0]
    print(f"level {args.level}, load average {load:.1f}, {os.cpu_count()} CPUs, work {work}")
    print(f"{'case':28s} {'mode':10s} {'truth m':>8s} {'measured':>9s} {'error m':>8s} {'err %':>7s} "
          f"{'1 sigma':>8s} {'wall s':>7s}  notes")
    rows = []
    for name in args.cases:
        row = (run_cloud_case(name, work) if args.level == "cloud" else
               run_full_case(name, work, args.fps, args.resolution, args.ingest_fps, args.max_video_s))
        rows.append(row)
        if "error" in row:
            print(f"{name:28s} {row['mode']:10s} {row['truth']:8.3f} {'FAILED':>9s}  {row['error']}", flush=True)
        else:
            print(f"{name:28s} {row['mode']:10s} {row['truth']:8.3f} {row['measured']:9.3f} {row['err']:+8.3f} "
                  f"{row['err_pct']:+7.2f} {row['sigma']:8.3f} {row['wall_s']:7.1f}  {row['extra']}", flush=True)
    ok = [r for r in rows if "error" not in r]
    if ok:
        e = np.abs([r["err_pct"] for r in ok])
        print(f"mean |error| {e.mean():.2f} %, max {e.max():.2f} %, over {len(ok)} of {len(rows)} cases "
              f"(load average now {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
