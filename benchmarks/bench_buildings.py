"""Buildings found by their height (issue 25 item 2): detection F1 (buildings of 20 m2 and more),
footprint IoU and height error against the world's truth, on rendered nadir surveys of generated
villages (tests/buildings_flights.py: 6 buildings of 3.5-15 m, flat/gable/hip, a shed under 20 m2,
5-8 trees, grass, asphalt and paving), ingested without a site, sfm (densify=always) then the
buildings stage. The truth is read here only, never by the stage.

Beside the stage, in the same run on the same cloud, the ablation without the tree and roof
tests (every region >= 2.5 m and >= 20 m2 a building): what the vegetation index and the roof
planes buy.

    nice -n 10 .venv/bin/python benchmarks/bench_buildings.py --seeds 1 --heldout 2 3 --keep /tmp/bld

Seeds: 1 tuned the settings; 2 and 3 held out (not looked at before the settings were fixed).
Goals: F1 >= 0.95, IoU >= 0.85, |height error| <= 0.5 m, no field/road/tree as a building.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _flight(keep: Path, seed: int, resolution: tuple[int, int]) -> tuple[Path, dict]:
    """The seed's rendered, ingested survey with sfm run (reused from ``keep`` when there)."""
    from buildings_flights import survey_flight
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import discover_stages, run_stages

    out = keep / f"s{seed}"
    if not (out / "ds" / "manifest.json").exists():
        survey_flight(out, seed=seed, resolution=resolution)
    ds = FlightDataset(out / "ds")
    done = ds.read_results().get("stages", {}).get("sfm", {})
    if done.get("status") != "ok" or done.get("settings", {}).get("densify") != "always":
        # kept flights are not run again (pycolmap's threads make each run's cloud a little different)
        run_stages(ds, ["sfm"], settings={"sfm": {"densify": "always"}}, stages=discover_stages()[0])
    return out / "ds", json.loads((out / "village.geojson").read_text())


def _detect(ds_dir: Path, settings: dict) -> tuple[list[dict], dict, float]:
    from uvrsab_gcs.artefacts.site_detected import SiteDetected
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import discover_stages, run_stages

    ds = FlightDataset(ds_dir)
    t0 = time.process_time()
    res = run_stages(ds, ["buildings"], settings={"buildings": settings}, stages=discover_stages()[0], force=True)
    cpu = time.process_time() - t0
    entry = res["stages"]["buildings"]
    if entry["status"] != "ok":
        raise SystemExit(f"seed {ds_dir}: buildings {entry['status']}: {entry.get('error')}")
    det = SiteDetected.load(ds)
    return det.features, det.to_json(), cpu


def _row(split: str, seed: int, method: str, features: list[dict], site_geo: dict, cpu_s: float,
         rejected: list[dict]) -> dict:
    from buildings_flights import score_detections

    sc = score_detections(features, site_geo)
    ious = [m["iou"] for m in sc["matched"].values()]
    dh = [m["dh_m"] for m in sc["matched"].values()]
    sig = [m["sigma_m"] for m in sc["matched"].values() if m["sigma_m"] is not None]
    return {"split": split, "seed": seed, "method": method, "true": sc["true"], "detected": sc["detected"],
            "f1": round(sc["f1"], 3), "iou_min": round(min(ious), 3) if ious else None,
            "iou_mean": round(sum(ious) / len(ious), 3) if ious else None,
            "dh_max_m": round(max(abs(x) for x in dh), 3) if dh else None,
            "dh_mean_m": round(sum(dh) / len(dh), 3) if dh else None,
            "sigma_mean_m": round(sum(sig) / len(sig), 3) if sig else None,
            "false": sc["false"], "trees_rejected": sum(r["kind"] == "tree" for r in rejected),
            "cpu_s": round(cpu_s, 2), "per_building": sc["matched"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1], help="tuning seeds")
    ap.add_argument("--heldout", type=int, nargs="*", default=[2, 3], help="held-out seeds")
    ap.add_argument("--keep", type=Path, default=Path("/tmp/uvrsab_bench_buildings"), help="flights kept here")
    ap.add_argument("--resolution", default="640x360")
    ap.add_argument("--json", type=Path, help="write the rows here")
    a = ap.parse_args(argv)
    res = tuple(int(x) for x in a.resolution.split("x"))
    a.keep.mkdir(parents=True, exist_ok=True)
    rows = []
    for split, seeds in (("tune", a.seeds), ("held-out", a.heldout)):
        for seed in seeds:
            ds_dir, geo = _flight(a.keep, seed, res)
            for method, st in (("ablation: no tree/roof test", {"max_vegetation_share": 1.0, "min_planar_share": 0.0}),
                               ("buildings stage", {})):
                feats, art, cpu = _detect(ds_dir, st)
                rows.append(_row(split, seed, method, feats, geo, cpu, art["rejected"]))
    print(f"{'split':<9}{'seed':>5}  {'method':<28}{'true':>5}{'det':>5}{'F1':>7}{'IoU min':>9}{'IoU mean':>9}"
          f"{'|dh| max':>9}{'dh mean':>8}{'1 sigma':>8}{'trees':>6}{'false':>6}{'CPU s':>7}")
    for r in rows:
        print(f"{r['split']:<9}{r['seed']:>5}  {r['method']:<28}{r['true']:>5}{r['detected']:>5}{r['f1']:>7.3f}"
              f"{r['iou_min'] or 0:>9.3f}{r['iou_mean'] or 0:>9.3f}{r['dh_max_m'] or 0:>9.3f}{r['dh_mean_m'] or 0:>8.3f}"
              f"{r['sigma_mean_m'] or 0:>8.3f}{r['trees_rejected']:>6}{len(r['false']):>6}{r['cpu_s']:>7.2f}")
        for f in r["false"]:
            print(f"{'':16}false detection {f['name']}: {f['area_m2']} m2 on {f['on']}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
