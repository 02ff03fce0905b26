"""Roof area and roof segmentation: accuracy and speed against baselines, printed as tables.

1. Synthetic roof flights (default noise; planned on rough footprints grown 4 %, shifted 1 m,
   heights 0.8 m off; rendered in the exact world; ingested with the rough site): flat, gable,
   hip, L and U plans, nadir at 30 to 100 m above the roof and oblique (gimbal -60 degrees);
   table: case, truth, measured, error, method.
2. RID (``../shared/data/rid``, roof outlines as truth, the roof at the image centre): IoU of the
   classical backend without a site beside a plain GrabCut on a centred rectangle (the middle
   half of the image), both on the same images.
3. Brighton (``../shared/data/brighton_beach``, nadir photos, no buildings): the ground-sampling
   distance D/f from the EXIF focal length and the XMP relative altitude beside the GSD measured
   from the imagery (the GPS distance between overlapping photos over their image shift).
4. Speed: one 1280x720 frame, classical backend, without and with test-time augmentation,
   beside the plain GrabCut baseline; the load average is printed with the timings.

Usage: ``python benchmarks/bench_roof_area.py [--quick] [--sfm] [--work DIR] [--only synthetic,rid,rid_tta,brighton,speed]
[--baseline REV]`` (``--sfm``: the synthetic flights with the sfm stage first, the roof plane from its cloud;
``--baseline REV``: RID and speed also with the classical segmenter of git revision REV
(``plugins/roof_mask/classical.py`` as it was there), in the same process, printed beside ours.)
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import math
import os
import sys
import subprocess
import tempfile
import time
import types
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
DATA = ROOT.parent / "shared" / "data"

CASES = [  # name, building, height above roof (m), gimbal pitch (deg), site
    ("flat A nadir 30 m", "A", 30.0, -90.0, "demo"),
    ("flat A nadir 60 m", "A", 60.0, -90.0, "demo"),
    ("flat A nadir 100 m", "A", 100.0, -90.0, "demo"),
    ("flat B nadir 50 m", "B", 50.0, -90.0, "demo"),
    ("U plan C nadir 60 m", "C", 60.0, -90.0, "demo"),
    ("U plan C nadir 100 m", "C", 100.0, -90.0, "demo"),
    ("gable G nadir 40 m", "G", 40.0, -90.0, "shapes"),
    ("gable G nadir 80 m", "G", 80.0, -90.0, "shapes"),
    ("hip H nadir 40 m", "H", 40.0, -90.0, "shapes"),
    ("L plan L nadir 40 m", "L", 40.0, -90.0, "shapes"),
    ("flat A oblique -60 40 m", "A", 40.0, -60.0, "demo"),
    ("gable G oblique -60 40 m", "G", 40.0, -60.0, "shapes"),
    ("hip H oblique -60 50 m", "H", 50.0, -60.0, "shapes"),
    ("U plan C oblique -60 80 m", "C", 80.0, -60.0, "demo"),
]
QUICK = {"flat A nadir 30 m", "flat A nadir 100 m", "gable G nadir 40 m", "U plan C nadir 60 m",
         "flat A oblique -60 40 m", "gable G oblique -60 40 m"}


def load_avg() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def baseline_classical(rev: str) -> types.ModuleType:
    """``plugins/roof_mask/classical.py`` as it was at git revision ``rev``, as a module."""
    path = "plugins/roof_mask/classical.py"
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True, text=True)
    if src.returncode != 0:
        raise SystemExit(f"--baseline {rev}: {src.stderr.strip()}")
    mod = types.ModuleType(f"classical_at_{rev}")
    exec(compile(src.stdout, f"{rev}:{path}", "exec"), mod.__dict__)
    return mod


@contextlib.contextmanager
def classical_from(mod: types.ModuleType | None):
    """The roof_mask stage's classical backend replaced by ``mod``'s while inside (None: ours)."""
    import plugins.roof_mask as rm

    saved = rm.classical_probability
    if mod is not None:
        import inspect

        known = set(inspect.signature(mod.classical_probability).parameters)

        def old(*args, **kwargs):  # the settings it did not have yet are left out
            return mod.classical_probability(*args, **{k: v for k, v in kwargs.items() if k in known})

        rm.classical_probability = old
    try:
        yield
    finally:
        rm.classical_probability = saved


# -- 1. synthetic --------------------------------------------------------------------------------


def synthetic(work: Path, quick: bool, with_sfm: bool = False, cases: str | None = None,
              baseline: types.ModuleType | None = None) -> list[dict]:
    from roof_flights import roof_flight, roof_shapes_site_geojson
    from uvrsab_gcs.dataset import FlightDataset

    rows = []
    for name, b, h, pitch, site in CASES:
        if quick and name not in QUICK:
            continue
        if cases and not any(c.strip() and c.strip() in name for c in cases.split(",")):
            continue
        out = work / name.replace(" ", "_")
        geo = roof_shapes_site_geojson() if site == "shapes" else None
        if not (out / "ds" / "frames.json").exists():
            import shutil

            shutil.rmtree(out, ignore_errors=True)
            # a longer pass from higher up, so that frame pairs have a baseline for the parallax
            roof_flight(out, b, h, pitch, site_geojson=geo, length_m=max(8.0, 0.16 * (h + 12.0)))
        truth = json.loads((out / "sim" / "truth.json").read_text())["buildings"][b]
        ds = FlightDataset(out / "ds")
        for mod in ([baseline] if baseline is not None else []) + [None]:
            rows.append(_synthetic_case(ds, name, truth, with_sfm, mod))
            print(_synthetic_line(rows[-1]), flush=True)
    return rows


def _synthetic_case(ds, name: str, truth: dict, with_sfm: bool, mod: types.ModuleType | None) -> dict:
    from uvrsab_gcs.stages import run_stages

    t0 = time.perf_counter()
    # with_sfm: the roof plane from the reconstruction (the sfm stage first), else by parallax
    with classical_from(mod):
        res = run_stages(ds, ["sfm", "roof_area"] if with_sfm else ["roof_area"], {}, force=True)["stages"]
    wall = time.perf_counter() - t0
    ra = res["roof_area"]
    if mod is not None:
        name = f"{name} [{mod.__name__}]"
    row = {"case": name, "roof": truth["roof"], "truth_m2": truth["roof_area_m2"], "wall_s": round(wall, 1)}
    if ra["status"] != "ok":
        row.update(measured_m2=None, error_pct=None, method=ra.get("error", ra["status"])[:60])
    else:
        f = {k: v["value"] for k, v in ra["figures"].items()}
        plane = ds.read_json("roof_area.json")["roof_plane"]["source"]
        row.update(measured_m2=f["area_m2"], unc_m2=f["area_uncertainty_m2"],
                   error_pct=100.0 * (f["area_m2"] / truth["roof_area_m2"] - 1.0), method=f["method"],
                   plane=plane, d_m=f["d_m"], frames=f["frames_used"], shape=f["shape_class"],
                   reentrant=f["reentrant_ratio"], irregular=f["plan_irregular"])
    return row


def _synthetic_line(r: dict) -> str:
    if r["measured_m2"] is None:
        return f"| {r['case']:<26} | {r['truth_m2']:8.1f} | {'failed':>8} | {'':>7} | {r['method']}"
    return (f"| {r['case']:<26} | {r['truth_m2']:8.1f} | {r['measured_m2']:8.1f} | {r['error_pct']:+6.2f}% | "
            f"{r['method']:<11} | ±{r['unc_m2']:5.1f} | D {r['d_m']:6.2f} m ({r['plane']}) | {r['frames']} frames | "
            f"{r['shape']} re-entrant {r['reentrant']:.2f}{' irregular' if r['irregular'] else ''} | {r['wall_s']} s")


# -- 2. RID --------------------------------------------------------------------------------------


def _centre_component(mask: np.ndarray) -> np.ndarray:
    from plugins.roof_mask.classical import component_at

    return component_at(mask)


def grabcut_centred_rectangle(img: np.ndarray, iterations: int = 5) -> np.ndarray:
    """The baseline: GrabCut initialised with the middle half of the image as the rectangle."""
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.grabCut(img, mask, (w // 4, h // 4, w // 2, h // 2), bgd, fgd, iterations, cv2.GC_INIT_WITH_RECT)
    return _centre_component((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD))


def rid(settings: dict | None = None, baseline: types.ModuleType | None = None) -> dict | None:
    folder = DATA / "rid"
    if not folder.is_dir():
        print(f"RID: skipped ({folder} is absent)")
        return None
    from uvrsab_gcs.segmentation import roof_segmenter

    seg = roof_segmenter()
    rows = []
    for f in sorted(glob.glob(str(folder / "images" / "*.png"))):
        img = cv2.imread(f, cv2.IMREAD_COLOR)
        outline = cv2.imread(f.replace("images", "roof_outlines"), cv2.IMREAD_GRAYSCALE)
        truth = _centre_component(outline == 0)  # 0 = roof; the roof at the image centre
        cv2.setRNGSeed(0)
        t0 = time.perf_counter()
        try:
            ours = seg.roof_mask_image(img, settings or {})
        except Exception:  # no roof found: IoU 0
            ours = np.zeros_like(truth)
        t_ours = time.perf_counter() - t0
        old = None
        if baseline is not None:
            cv2.setRNGSeed(0)
            t0 = time.perf_counter()
            try:
                with classical_from(baseline):
                    old = seg.roof_mask_image(img, settings or {})
            except Exception:
                old = np.zeros_like(truth)
            t_old = time.perf_counter() - t0
        cv2.setRNGSeed(0)
        t0 = time.perf_counter()
        base = grabcut_centred_rectangle(img)
        t_base = time.perf_counter() - t0
        iou = lambda a: float((a & truth).sum() / max(1, (a | truth).sum()))  # noqa: E731
        rows.append({"image": Path(f).name, "ours": iou(ours), "grabcut_rect": iou(base), "ours_s": t_ours,
                     "grabcut_s": t_base})
        if old is not None:
            rows[-1].update(baseline=iou(old), baseline_s=t_old)
        print(f"| {Path(f).name:<9} | {rows[-1]['ours']:.3f} | {rows[-1]['grabcut_rect']:.3f} |"
              + (f" {rows[-1]['baseline']:.3f} |" if old is not None else ""), flush=True)
    keys = ("ours", "grabcut_rect", "ours_s", "grabcut_s") + (("baseline", "baseline_s") if baseline else ())
    mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    print(f"RID mean IoU: classical (no site) {mean['ours']:.3f}, plain GrabCut centred rectangle "
          f"{mean['grabcut_rect']:.3f} ({len(rows)} images; {mean['ours_s']:.2f} s vs {mean['grabcut_s']:.2f} s "
          f"per image, load {load_avg()})")
    # the classical backend's settings were chosen on the odd indices (by name) only: the even ones
    # are held out, so that a gain there is not one fitted to these images
    halves = {k: {h: float(np.mean([r[k] for r in rows[i::2]])) for h, i in (("tuning", 1), ("held_out", 0))}
              for k in ("ours", "grabcut_rect") + (("baseline",) if baseline else ())}
    print(f"RID halves: tuning (odd indices, {len(rows[1::2])} images) classical {halves['ours']['tuning']:.3f}, "
          f"GrabCut {halves['grabcut_rect']['tuning']:.3f}; held out (even indices, {len(rows[0::2])} images) "
          f"classical {halves['ours']['held_out']:.3f}, GrabCut {halves['grabcut_rect']['held_out']:.3f}")
    if baseline is not None:
        print(f"RID baseline classical ({baseline.__name__}): all {mean['baseline']:.3f}, tuning "
              f"{halves['baseline']['tuning']:.3f}, held out {halves['baseline']['held_out']:.3f} "
              f"({mean['baseline_s']:.2f} s per image); ours all {mean['ours']:.3f}, tuning "
              f"{halves['ours']['tuning']:.3f}, held out {halves['ours']['held_out']:.3f} ({mean['ours_s']:.2f} s)")
    return {"rows": rows, "mean": mean, "halves": halves}


# -- 3. Brighton ---------------------------------------------------------------------------------


def brighton(work: Path) -> dict | None:
    folder = DATA / "brighton_beach"
    if not folder.is_dir():
        print(f"Brighton: skipped ({folder} is absent)")
        return None
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import capture_from_options, ingest_photos

    out = work / "brighton_ds"
    if not (out / "frames.json").exists():
        import shutil

        shutil.rmtree(out, ignore_errors=True)
        ingest_photos(folder, out, capture_from_options(None, "roof"))
    ds = FlightDataset(out)
    cam, K, (w, h) = ds.camera()
    f_px = float(K[0, 0])
    f_exif_px = cam.focal_length_mm / cam.sensor_width_mm * w
    frames = ds.frames()
    orb = cv2.ORB_create(4000)
    rows = []
    for a, b in zip(frames[:-1], frames[1:]):
        pa, pb = a.pose, b.pose
        if pa.enu_m is None or pb.enu_m is None:
            continue
        base_m = float(np.hypot(*(pb.enu_m[:2] - pa.enu_m[:2])))
        if base_m < 3.0:
            continue
        ia = cv2.cvtColor(ds.frame_image(a), cv2.COLOR_BGR2GRAY)
        ib = cv2.cvtColor(ds.frame_image(b), cv2.COLOR_BGR2GRAY)
        ka, da = orb.detectAndCompute(ia, None)
        kb, db = orb.detectAndCompute(ib, None)
        if da is None or db is None:
            continue
        matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
        if len(matches) < 30:
            continue
        src = np.float32([ka[m.queryIdx].pt for m in matches])
        dst = np.float32([kb[m.trainIdx].pt for m in matches])
        M, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=3.0)
        if M is None or inl.sum() < 30:
            continue
        # the image shift of the ground, rotation removed: where the first image's centre goes
        c = np.array([w / 2, h / 2, 1.0])
        shift_px = float(np.hypot(*(M @ c - c[:2])))
        d_m = 0.5 * (pa.alt_rel_m + pb.alt_rel_m)
        rows.append({"pair": f"{Path(a.file).name}-{Path(b.file).name}", "baseline_m": base_m, "shift_px": shift_px,
                     "gsd_image_m": base_m / shift_px, "gsd_formula_m": d_m / f_px, "d_m": d_m,
                     "inliers": int(inl.sum())})
    if not rows:
        print("Brighton: no overlapping pairs")
        return None
    g_img = float(np.median([r["gsd_image_m"] for r in rows]))
    g_formula = float(np.median([r["gsd_formula_m"] for r in rows]))
    d = float(np.median([r["d_m"] for r in rows]))
    print(f"Brighton: f {f_px:.1f} px (EXIF {cam.focal_length_mm} mm on {cam.sensor_width_mm} mm sensor at {w} px: "
          f"{f_exif_px:.1f} px), D {d:.2f} m (XMP relative altitude); GSD D/f {100 * g_formula:.3f} cm/px, "
          f"camera formula {100 * cam.gsd_m(d, 'photo') * cam.image_width_px / w:.3f} cm/px, measured from "
          f"{len(rows)} photo pairs (GPS baseline / image shift) {100 * g_img:.3f} cm/px: "
          f"{100 * (g_formula / g_img - 1):+.2f} % (GPS and ground height limit this check)")
    return {"rows": rows, "gsd_image_m": g_img, "gsd_formula_m": g_formula, "f_px": f_px, "d_m": d}


# -- 4. speed ------------------------------------------------------------------------------------


def speed(work: Path, baseline: types.ModuleType | None = None) -> dict:
    """Seconds per 1280x720 frame (wall and CPU, best of 5, one OpenCV thread): the rendered
    frame over A (no site and with its footprint prior) and RID images 700, 453, 1246 scaled up to
    1280x720 (no site); with ``baseline``, the same with its classical segmenter, in this process."""
    from uvrsab_gcs.segmentation import roof_segmenter

    seg = roof_segmenter()
    path = work / "flat_A_nadir_60_m" / "ds" / "frames"
    frames = sorted(path.glob("*.jpg")) if path.is_dir() else []  # the same frame as _speed_prior's
    images = {}
    if frames:
        images["rendered A 60 m"] = cv2.imread(str(frames[len(frames) // 2]))
    for name in ("700", "453", "1246"):  # 1246: the slowest RID roof (several materials)
        f = DATA / "rid" / "images" / f"{name}.png"
        if f.exists():
            images[f"RID {name} scaled"] = cv2.imread(str(f))
    if not images:
        print("speed: no image")
        return {}
    images = {k: cv2.resize(v, (1280, 720)) if v.shape[:2] != (720, 1280) else v for k, v in images.items()}
    prior = _speed_prior(work, (720, 1280)) if frames else None

    def best_of(fn, n=3):
        """Best wall time and best CPU time of n runs (CPU time is what a loaded machine leaves honest)."""
        walls, cpus = [], []
        for _ in range(n):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        return min(walls), min(cpus)

    def timed(img, pr=None, mod=None, tta=False, n=3, tta_threads=2):
        with classical_from(mod):
            return best_of(lambda: seg.segment_image(img, {"tta": tta, "tta_threads": tta_threads}, prior=pr), n)

    def timed_pair(img, pr=None, n=5):
        """Ours and the baseline's best of n, run in turns (a load that comes and goes hits both)."""
        runs = [(timed(img, pr, n=1), timed(img, pr, baseline, n=1)) for _ in range(n)]
        return tuple(tuple(min(r[k][j] for r in runs) for j in (0, 1)) for k in (0, 1))

    cv2.setNumThreads(1)
    out = {"load_before": load_avg(), "frames": {}}
    print(f"speed (1280x720, classical, one OpenCV thread, best of 5), wall / CPU seconds; load average "
          f"{out['load_before']} on {os.cpu_count()} CPUs")
    for name, img in images.items():
        with_site = prior is not None and name.startswith("rendered")
        cases = [("no site", None)] + ([("site prior", prior)] if with_site else [])
        for label, pr in cases:
            if baseline is not None:
                ours, base = timed_pair(img, pr)
                row = {"ours": ours, "baseline": base}
            else:
                row = {"ours": timed(img, pr, n=5)}
            out["frames"][f"{name}, {label}"] = row
            line = f"  {name + ', ' + label:<28} ours {row['ours'][0]:.3f} / {row['ours'][1]:.3f} s"
            if baseline is not None:
                b = row["baseline"]
                line += (f", {baseline.__name__} {b[0]:.3f} / {b[1]:.3f} s (CPU {b[1] / row['ours'][1]:.2f}x "
                         f"ours)")
            print(line + f"  [load {load_avg()}]", flush=True)
    first = next(iter(images.values()))
    t_plain, c_plain = out["frames"][next(iter(out["frames"]))]["ours"]
    t_tta, c_tta = timed(first, tta=True, n=2)  # the 8 views on 2 threads (tta_threads, the default)
    t_tta1, c_tta1 = timed(first, tta=True, n=2, tta_threads=1)
    t_base, c_base = best_of(lambda: grabcut_centred_rectangle(first))
    cv2.setNumThreads(-1)
    print(f"  with TTA (no site, {next(iter(images))}): the 8 views on 2 threads {t_tta:.3f} / {c_tta:.3f} s, on one "
          f"{t_tta1:.3f} / {c_tta1:.3f} s ({c_tta1 / c_plain:.1f}x the CPU without, {t_tta / t_plain:.1f}x the wall "
          f"on 2 threads); plain GrabCut on a centred rectangle at full size {t_base:.3f} / {c_base:.3f} s; load average "
          f"{load_avg()}")
    out.update(no_tta_s=t_plain, no_tta_cpu_s=c_plain, tta_s=t_tta, tta_cpu_s=c_tta, tta_one_thread_s=t_tta1,
               tta_one_thread_cpu_s=c_tta1, grabcut_rect_s=t_base, grabcut_rect_cpu_s=c_base, load=load_avg())
    return out


def _speed_prior(work: Path, shape) -> np.ndarray | None:
    """The footprint prior of the speed frame (the 60 m flight over A), as the stage makes it."""
    ds_dir = work / "flat_A_nadir_60_m" / "ds"
    if not (ds_dir / "frames.json").exists():
        return None
    from plugins.roof_mask import footprint_prior
    from uvrsab_gcs.dataset import FlightDataset

    ds = FlightDataset(ds_dir)
    frames = ds.frames()
    f = frames[len(frames) // 2]
    _, K, size = ds.camera()
    return footprint_prior(ds.site().building("A"), f.pose, K, size)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer synthetic cases")
    ap.add_argument("--work", type=Path, default=None, help="folder for the rendered flights (kept between runs)")
    ap.add_argument("--only", default="synthetic,rid,rid_tta,brighton,speed", help="the parts to run (rid_tta: "
                    "RID with test-time augmentation, 8 times rid's time)")
    ap.add_argument("--sfm", action="store_true", help="synthetic: run the sfm stage first (roof plane from the cloud)")
    ap.add_argument("--baseline", default=None, metavar="REV", help="rid, speed: also the classical segmenter "
                    "of this git revision, beside ours (e.g. HEAD~1)")
    ap.add_argument("--cases", default=None, help="synthetic: only the cases whose name holds one of these "
                    "comma-separated parts (e.g. 'oblique' or 'gable G oblique,nadir 30 m')")
    args = ap.parse_args()
    work = args.work or Path(tempfile.gettempdir()) / "uvrsab_bench_roof_area"
    work.mkdir(parents=True, exist_ok=True)
    parts = set(args.only.split(","))
    base = baseline_classical(args.baseline) if args.baseline else None
    out = {}
    if "synthetic" in parts:
        print("| case | truth m2 | measured m2 | error | method | 1 sigma | D | frames | plan | wall |")
        out["synthetic"] = synthetic(work, args.quick, args.sfm, args.cases, base)
        ok = [r for r in out["synthetic"] if r["error_pct"] is not None and "[" not in r["case"]]
        if ok:
            nadir = [abs(r["error_pct"]) for r in ok if "nadir" in r["case"]]
            obl = [abs(r["error_pct"]) for r in ok if "oblique" in r["case"]]
            print(f"synthetic: nadir max |error| {max(nadir, default=math.nan):.2f} % (mean "
                  f"{np.mean(nadir) if nadir else math.nan:.2f} %), oblique max |error| "
                  f"{max(obl, default=math.nan):.2f} %; "
                  f"{sum(r['error_pct'] is None for r in out['synthetic'] if '[' not in r['case'])} failed")
    if "rid" in parts:
        print("| RID image | IoU classical (no site) | IoU GrabCut centred rectangle |"
              + (f" IoU classical at {args.baseline} |" if base else ""))
        out["rid"] = rid(baseline=base)
    if "rid_tta" in parts:
        print("| RID image | IoU classical with TTA (no site) | IoU GrabCut centred rectangle |")
        out["rid_tta"] = rid({"tta": True})  # the paper's 4 rotations x 2 flips, 8 times the cost
    if "brighton" in parts:
        out["brighton"] = brighton(work)
    if "speed" in parts:
        out["speed"] = speed(work, base)
    (work / "bench_roof_area.json").write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
