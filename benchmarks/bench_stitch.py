"""Roof stitching and occupancy against baselines, in one run.

1. **Speed and geometry**: the same frames (default: the 98 frames of a synthetic 1280x720 roof
   flight of the demo site's building C) stitched by the ``stitch`` stage and by OpenCV's
   ``cv2.Stitcher_create(cv2.Stitcher_SCANS)``; wall and CPU seconds of each, the ratio, the median
   time to place a new frame on our chain, and the frame-corner error against the synthetic truth
   (corners projected on the roof plane with the true poses) in % of the mosaic's extent: after one
   best-fit similarity for both (the mosaic's own geometry), and absolute in ENU for ours.
2. **Occupancy**: ``analyze --stage roof_mask --stage roof_layout`` on synthetic roof flights (DATASET:TRUTH.json:BUILDING
   cases) against ``truth.json``: case, truth, measured, error in points.
3. **RID** (``../shared/data/rid``): occupancy of NSE (pv module, ladder, chimney, unknown) inside
   the roof outline from our classical detector against the masks, beside the empty-mask baseline.
4. **Brighton beach** (``../shared/data/brighton_beach``): mosaic frame centres against the GPS of
   the 18 photos (residual in metres after a best-fit similarity), ours (with and without the
   telemetry) beside SCANS.
5. **District survey** (``--district SEED:LANESxPER:ALT``): a synthetic district (``simlogs.district``)
   flown as a lawnmower at ALT metres with the field noise (gimbal 2-5 degrees off nadir, not in the
   log; focal length 2-5 % off; GPS bias walk and multipath): the survey adjustment against the
   chain (the stage's method before it) and the log alone, in the same run: frames in the largest
   mosaic, the ground under each frame centre against the truth (absolute, and after one best-fit
   similarity: the mosaic's own distortion), CPU seconds per frame, the live placement's ms; then
   SCANS beside ours on the first ``--scans-frames`` frames. The truth is read here only.
6. **Caliterra** (``--caliterra``, ``../shared/data/caliterra``): 75 photos with EXIF GPS and no
   attitude or height: the stage's path (the chain's directions and scale as priors, then the
   survey adjustment) against the chain alone and SCANS: frames in the mosaic, frame centres
   against the GPS (absolute and after a best-fit similarity), time.

Measured 2026-12-23 (shared 2 cores at load 20-24, OPENBLAS_NUM_THREADS=1; seed 1 tuned on, seeds 2
and 3 held out): district 2:20x20:185 (400 frames): survey 1 mosaic of 400, ground under the frame
centres 0.50 m RMS absolute (0.215 m after a similarity), 0.112 CPU s/frame with blending (adjustment
0.098), live placement median 57 ms CPU; the chain 11 mosaics of 2 frames; SCANS on the first 100:
19 frames kept, 200 m RMS, 4.2x our CPU. District 3:20x20:155: 2 mosaics, 396 of 400, 0.73 m RMS
absolute (0.511 aligned). Caliterra: 73 of 75 in one mosaic, 16.7 m RMS against the photos' GPS after a
similarity (SCANS: 75, 39.8 m; the chain alone: 29 frames, 10.7 m).

Run the survey parts with ``OPENBLAS_NUM_THREADS=1`` on shared CPUs (the sparse solver's vector
products thrash with one BLAS thread per core under load: 10 s against 2.5 s on 100 frames).

Usage::

    python benchmarks/bench_stitch.py --speed DATASET --truth-poses FLIGHT/frames_truth/poses.json \\
        --truth FLIGHT/truth.json --building C [--occupancy DATASET:TRUTH:BUILDING ...] [--rid] [--brighton]

DATASET is a flight dataset from ``uvrsab ingest`` (e.g. ``uvrsab sim flight --site demo --mode roof
-b C --fps 2 --out F`` then ``uvrsab ingest --video F/video.mp4 --log F/flight.tlog --mission
F/mission.json --fps 0.7 --camera sim_720p --out DATASET``: 98 frames).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from uvrsab_gcs.dataset import FlightDataset  # noqa: E402
from uvrsab_gcs.stages import discover_stages, run_stages  # noqa: E402

SHARED = REPO.parent / "shared" / "data"


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def umeyama(src, dst):
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(xd.T @ xs / len(src))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, d])
    R = U @ D @ Vt
    c = float((S * np.diag(D)).sum() / ((xs ** 2).sum() / len(src)))
    return np.hstack([c * R, (mu_d - c * R @ mu_s)[:, None]])


def aligned_error(ours, truth):
    S = umeyama(ours, truth)
    return np.linalg.norm(ours @ S[:, :2].T + S[:, 2] - truth, axis=1)


def true_corners(frames, truth_poses: dict, roof_z_m: float, size_px):
    """Per dataset frame: the true frame corners on the roof plane, (X east, Y south) metres."""
    K = np.asarray(truth_poses["K"], float)
    Ki = np.linalg.inv(K)
    tv = np.array([f["t_video_s"] for f in truth_poses["frames"]])
    w, h = size_px
    cs = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    out = []
    for f in frames:
        tf = truth_poses["frames"][int(np.argmin(np.abs(tv - f.t_video_s)))]
        R = np.asarray(tf["R_world_from_camera"], float)
        C = np.array([tf["east_m"], tf["north_m"], tf["up_m"]])
        d = (R @ (Ki @ np.c_[cs, np.ones(4)].T)).T
        P = C + d * ((roof_z_m - C[2]) / d[:, 2])[:, None]
        out.append(np.c_[P[:, 0], -P[:, 1]])
    return out


SCANS_COMPOSE = True


def scans(images):
    """OpenCV's SCANS stitcher: (status, panorama, per-image 3x3 transforms at registration scale or None).
    With ``SCANS_COMPOSE`` False only its registration runs (``estimateTransform``): on 98 frames of
    1280x720 its full ``stitch`` ran out of memory (23 GB) on the 2-core, 24 GB build machine."""
    st = cv2.Stitcher_create(cv2.Stitcher_SCANS)
    if SCANS_COMPOSE:
        try:
            status, pano = st.stitch(images)
        except cv2.error as exc:  # its compositing: a drifted canvas over 32767 px fails in remap
            print(f"SCANS compositing failed after its registration: {str(exc).strip().splitlines()[-1][:160]}")
            status, pano = cv2.Stitcher_OK, None
    else:
        status, pano = st.estimateTransform(images), None
    if status != cv2.Stitcher_OK:
        return status, None, None, None
    try:
        kept = list(np.asarray(st.component()).ravel())
        cams = st.cameras()
    except cv2.error:
        return status, pano, None, None
    return status, pano, {int(k): np.asarray(c.R, float) for k, c in zip(kept, cams)}, st.workScale()


def show(row):
    name, w, c, n, em, ex, er, ea = row
    print(f"{name:<28}{w:>9.2f}{c:>9.2f}{n:>8}{em:>24.3f}{ex:>8.3f}{er:>11.3f}{ea:>11.3f}", flush=True)


def speed_and_geometry(ds_path: Path, truth_poses_path: Path, truth_path: Path, building: str,
                       max_frames: int | None):
    ds = FlightDataset(ds_path)
    frames = ds.frames()[: max_frames or None]
    images = [ds.frame_image(f) for f in frames]
    size = (images[0].shape[1], images[0].shape[0])
    truth = json.loads(truth_path.read_text())
    roof_z = float(truth["buildings"][building]["height_m"])
    tcorn = true_corners(frames, json.loads(truth_poses_path.read_text()), roof_z, size)
    # which frames see the roof: the true centre ray lands inside the true footprint
    from shapely.geometry import Point, Polygon

    fp = Polygon(truth["buildings"][building]["footprint_enu"])
    on_roof = [fp.contains(Point(c.mean(0)[0], -c.mean(0)[1])) for c in tcorn]
    stitch = discover_stages()[0]["stitch"]
    fixes = [(f.pose.east_m, f.pose.north_m) if f.pose and f.pose.enu_m is not None else None for f in frames]
    yaws = [(f.pose.gimbal_yaw_deg if f.pose.gimbal_yaw_deg is not None else f.pose.yaw_deg) if f.pose else None
            for f in frames]
    load = os.getloadavg()
    t0, c0 = time.perf_counter(), cpu_s()
    res = stitch.stitch_images(images, fixes_en=fixes, yaws_deg=yaws)
    ours_wall, ours_cpu = time.perf_counter() - t0, cpu_s() - c0
    print(f"\n== speed and geometry: {len(frames)} frames {size[0]}x{size[1]} ({ds_path}); load average "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f} before ours, {os.getloadavg()[0]:.1f} after; {os.cpu_count()} cores")
    print(f"{'method':<28}{'wall s':>9}{'cpu s':>9}{'frames':>8}{'corner err % (aligned)':>24}{'max %':>8}"
          f"{'on-roof %':>11}{'abs ENU %':>11}")
    rows = []
    comp = res.components[0]
    ours = np.vstack([np.array([[0, 0], [size[0], 0], [size[0], size[1]], [0, size[1]]], float)
                      @ res.chain.transforms[k][:, :2].T + res.chain.transforms[k][:, 2] for k in comp])
    tru = np.vstack([tcorn[k] for k in comp])
    extent = float(np.max(tru.max(0) - tru.min(0)))
    e = aligned_error(ours, tru)
    roof_idx = np.concatenate([np.arange(4 * q, 4 * q + 4) for q, k in enumerate(comp) if on_roof[k]])
    e_roof = aligned_error(ours[roof_idx], tru[roof_idx]) if len(roof_idx) >= 12 else np.array([np.nan])
    e_abs = np.linalg.norm(ours - tru, axis=1)
    rows.append(("ours (stitch stage)", ours_wall, ours_cpu, len(comp), 100 * e.mean() / extent,
                 100 * e.max() / extent, 100 * e_roof.mean() / extent, 100 * e_abs.mean() / extent))
    show(rows[-1])
    pm = np.asarray(res.chain.placement_ms)
    print(f"ours: per-frame placement (features + track + RANSAC) median {np.median(pm):.1f} ms, 90th percentile "
          f"{np.percentile(pm, 90):.1f} ms; read {res.timing_s['read_s']:.2f} s, place {res.timing_s['place_s']:.2f} s, "
          f"blend {res.timing_s['blend_s']:.2f} s; mosaic {res.images[0].shape[1]}x{res.images[0].shape[0]} px; "
          f"measured GSD {res.chain.gsd_m:.5f} m/px; {len(res.components)} mosaics (largest {len(comp)} frames), "
          f"{len(res.chain.breaks)} chain breaks; rmse {res.chain.rmse_px:.2f} px; extent {extent:.1f} m", flush=True)
    t0, c0 = time.perf_counter(), cpu_s()
    status, pano, H, work_scale = scans(images)
    scans_wall, scans_cpu = time.perf_counter() - t0, cpu_s() - c0
    if H is not None:
        kept = sorted(H)
        cs = np.array([[0, 0], [size[0], 0], [size[0], size[1]], [0, size[1]]], float) * work_scale
        sc = np.vstack([(np.c_[cs, np.ones(4)] @ H[k].T)[:, :2] / (np.c_[cs, np.ones(4)] @ H[k].T)[:, 2:] for k in kept])
        st = np.vstack([tcorn[k] for k in kept])
        ext_s = float(np.max(st.max(0) - st.min(0)))
        es = aligned_error(sc, st)
        ridx = np.concatenate([np.arange(4 * q, 4 * q + 4) for q, k in enumerate(kept) if on_roof[k]] or [[]]).astype(int)
        es_roof = aligned_error(sc[ridx], st[ridx]) if len(ridx) >= 12 else np.array([np.nan])
        rows.append(("cv2 Stitcher SCANS", scans_wall, scans_cpu, len(kept), 100 * es.mean() / ext_s,
                     100 * es.max() / ext_s, 100 * es_roof.mean() / ext_s, float("nan")))
    else:
        rows.append(("cv2 Stitcher SCANS", scans_wall, scans_cpu, 0, float("nan"), float("nan"), float("nan"),
                     float("nan")))
        print(f"SCANS failed with status {status}")
    show(rows[-1])
    print(f"speed ratio SCANS/ours: wall {scans_wall / ours_wall:.1f}x, cpu {scans_cpu / ours_cpu:.1f}x; "
          f"load average now {os.getloadavg()[0]:.1f}")
    print("  (aligned: after one best-fit similarity to the true corners; on-roof: frames whose centre ray hits "
          "the roof; abs ENU: no alignment, ours only)")


def occupancy_cases(cases: list[str]):
    print("\n== occupancy against truth.json (roof_layout on the dataset)")
    print(f"{'case':<44}{'truth %':>9}{'measured %':>12}{'error pts':>11}{'roof m2 truth':>15}{'measured':>10}"
          f"{'objects':>9}{'roof from':>12}")
    for case in cases:
        ds_path, truth_path, building = case.rsplit(":", 2)
        ds = FlightDataset(ds_path)
        t0 = time.perf_counter()
        results = run_stages(ds, ["roof_mask", "roof_layout"])  # the roof measured: stitch never takes the map's
        wall = time.perf_counter() - t0
        entry = results["stages"]["roof_layout"]
        truth = json.loads(Path(truth_path).read_text())["buildings"][building]
        if entry["status"] != "ok":
            print(f"{case:<44} failed: {entry.get('error')}")
            continue
        f = {k: v["value"] for k, v in entry["figures"].items()}
        src = (ds.read_json("stitch/mosaic.json").get("roof_source") or "").split(" ")[0]
        print(f"{Path(ds_path).name + ' ' + building:<44}{truth['nse_occupancy_pct']:>9.2f}{f['occupancy_pct']:>12.2f}"
              f"{f['occupancy_pct'] - truth['nse_occupancy_pct']:>+11.2f}{truth['roof_area_m2']:>15.1f}"
              f"{f['roof_area_m2']:>10.1f}{f['objects']:>5}/{len(truth['nse']):<3}{src:>12}  ({wall:.0f} s)")


RID_NSE_CLASSES = (0, 3, 4, 7)  # pv module, ladder, chimney, unknown


def rid():
    root = SHARED / "rid"
    if not root.is_dir():
        print(f"\n== RID: skipped ({root} absent)")
        return
    nse = discover_stages()[0]["nse"]
    print(f"\n== RID occupancy of NSE (classes pv module, ladder, chimney, unknown) inside the roof outline "
          f"({root}); m_per_px 0.1 assumed")
    print(f"{'image':<10}{'truth %':>9}{'ours %':>9}{'|err|':>8}{'empty |err|':>13}{'IoU':>7}{'s':>7}")
    errs, base, times = [], [], []
    for p in sorted((root / "images").glob("*.png")):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        outline = cv2.imread(str(root / "roof_outlines" / p.name), cv2.IMREAD_GRAYSCALE) == 0
        labels = cv2.imread(str(root / "superstructure_masks" / p.name), cv2.IMREAD_GRAYSCALE)
        truth = np.isin(labels, RID_NSE_CLASSES) & outline
        t0 = time.perf_counter()
        mask = nse.detect(img, outline, m_per_px=0.1)
        times.append(time.perf_counter() - t0)
        t = 100 * truth.sum() / max(1, outline.sum())
        o = 100 * (mask & outline).sum() / max(1, outline.sum())
        iou = (mask & truth).sum() / max(1, (mask | truth).sum())
        errs.append(abs(o - t))
        base.append(t)
        print(f"{p.stem:<10}{t:>9.2f}{o:>9.2f}{abs(o - t):>8.2f}{t:>13.2f}{iou:>7.2f}{times[-1]:>7.2f}")
    print(f"{'mean':<10}{'':>9}{'':>9}{np.mean(errs):>8.2f}{np.mean(base):>13.2f}{'':>7}{np.mean(times):>7.2f}   "
          f"(goal: within 3 points; s per image, load average {os.getloadavg()[0]:.1f})")
    # a split for settings sweeps: vary a setting, judge it on the images in the 1st, 3rd, 5th ...
    # place (sorted by name), read the others as held out. (The faces and the array joining were
    # designed while looking at all 13 images: the held-out half is not independent of that; nor of
    # the tile-coloured regions read as roof, found on held-out 1246's red dormer; nor of the
    # arrays' rectangles and frames, designed on the overlays of all 13, 453 and 1556 held out.
    # The rectangle's fill threshold is on a knife edge: 811's main array fills 0.795 of its
    # rectangle, 453's right one 0.835; array_rect_fill 0.75 gives a mean of 3.26, 0.85 3.08.)
    print(f"{'tuning':<10}{'':>9}{'':>9}{np.mean(errs[0::2]):>8.2f}{np.mean(base[0::2]):>13.2f}   "
          f"(images 1, 3, 5 ... by name: {len(errs[0::2])})")
    print(f"{'held out':<10}{'':>9}{'':>9}{np.mean(errs[1::2]):>8.2f}{np.mean(base[1::2]):>13.2f}   "
          f"(images 2, 4, 6 ... by name: {len(errs[1::2])})")


def brighton():
    root = SHARED / "brighton_beach"
    if not root.is_dir():
        print(f"\n== Brighton: skipped ({root} absent)")
        return
    from uvrsab_gcs.ingest import Capture, ingest_photos

    print(f"\n== Brighton beach: mosaic frame centres against the photos' GPS ({root})")
    with tempfile.TemporaryDirectory() as tmp:
        ingest_photos(root, Path(tmp) / "ds", Capture(mode="roof"), telemetry=root / "telemetry.csv")
        ds = FlightDataset(Path(tmp) / "ds")
        frames = ds.frames()
        images = [ds.frame_image(f) for f in frames]
        size = (images[0].shape[1], images[0].shape[0])
        gps = np.array([[f.pose.east_m, -f.pose.north_m] for f in frames])
        centre = np.array([size[0] / 2, size[1] / 2])
        stitch = discover_stages()[0]["stitch"]
        fixes = [(f.pose.east_m, f.pose.north_m) for f in frames]
        yaws = [f.pose.gimbal_yaw_deg if f.pose.gimbal_yaw_deg is not None else f.pose.yaw_deg for f in frames]
        print(f"{'method':<34}{'wall s':>8}{'frames':>8}{'centre vs GPS rms m':>22}{'max m':>8}")
        from plugins.stitch import altitude_gsd

        prior = altitude_gsd(frames, ds.camera()[1])
        for name, kw in (("ours, anchored on GPS+yaw", {"fixes_en": fixes, "yaws_deg": yaws, "gsd_prior_m": prior}),
                         ("ours, images only", {})):
            t0 = time.perf_counter()
            res = stitch.stitch_images(images, **kw)
            wall = time.perf_counter() - t0
            comp = res.components[0]
            c = np.array([res.chain.transforms[k][:, :2] @ centre + res.chain.transforms[k][:, 2] for k in comp])
            e = aligned_error(c, gps[comp]) if len(comp) >= 3 else np.array([np.nan])
            print(f"{name:<34}{wall:>8.1f}{len(comp):>8}{np.sqrt(np.mean(e ** 2)):>22.2f}{e.max():>8.2f}"
                  f"   ({len(res.components)} mosaics, gsd {res.chain.gsd_m or float('nan'):.4f} m/px)")
        t0 = time.perf_counter()
        status, pano, H, ws = scans(images)
        wall = time.perf_counter() - t0
        if H is None:
            print(f"{'cv2 Stitcher SCANS':<34}{wall:>8.1f}{0:>8}   failed, status {status}")
        else:
            kept = sorted(H)
            c = np.array([(H[k] @ [centre[0] * ws, centre[1] * ws, 1])[:2] / (H[k] @ [centre[0] * ws, centre[1] * ws, 1])[2]
                          for k in kept])
            e = aligned_error(c, gps[kept]) if len(kept) >= 3 else np.array([np.nan])
            print(f"{'cv2 Stitcher SCANS':<34}{wall:>8.1f}{len(kept):>8}{np.sqrt(np.mean(e ** 2)):>22.2f}{e.max():>8.2f}")
        print("  (after one best-fit similarity from mosaic centres to the GPS track; GPS itself is good to a few metres)")


def _centres_m(transforms, frames: list[int], size_px) -> np.ndarray:
    """(N, 2) east, north of each frame centre through its plane transform (X east, Y south)."""
    c = np.array([size_px[0] / 2.0, size_px[1] / 2.0, 1.0])
    out = []
    for k in frames:
        M = transforms[k]
        q = M @ c
        xy = q[:2] / q[2] if M.shape == (3, 3) else q
        out.append([xy[0], -xy[1]])
    return np.array(out)


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else float("nan")


def _scans_centres(images, size_px):
    """SCANS on ``images``: (wall s, cpu s, kept frames, their centres in SCANS's canvas) or failure."""
    t0, c0 = time.perf_counter(), cpu_s()
    status, _, H, ws = scans(images)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    if H is None:
        return wall, cpu, [], None, status
    kept = sorted(H)
    c = np.array([size_px[0] / 2.0 * ws, size_px[1] / 2.0 * ws, 1.0])
    pts = np.array([(H[k] @ c)[:2] / (H[k] @ c)[2] for k in kept])
    return wall, cpu, kept, pts, status


def _district_flight(spec: str, cache: Path | None):
    import pickle

    from simlogs.district import district_survey

    seed, size, alt = (spec.split(":") + ["20x20", "185"])[:3]
    lanes, per = (int(v) for v in size.lower().split("x"))
    path = cache / f"district_s{seed}_{lanes}x{per}_{alt}.pkl" if cache else None
    if path and path.is_file():
        return pickle.loads(path.read_bytes()), 0.0
    t0 = time.perf_counter()
    f = district_survey(int(seed), lanes=lanes, per_lane=per, altitude_m=float(alt))
    if path:
        path.write_bytes(pickle.dumps(f))
    return f, time.perf_counter() - t0


def district(spec: str, cache: Path | None, scans_frames: int):
    from plugins.stitch.survey import Cameras, SurveyPriors

    f, render_s = _district_flight(spec, cache)
    n, size = len(f.images), (f.images[0].shape[1], f.images[0].shape[0])
    truth = f.true_ground_under_centre_m()
    print(f"\n== district survey {spec}: {n} frames {size[0]}x{size[1]}, rendered in {render_s:.0f} s "
          f"(0: from the cache); truth: gimbal {f.mount_deg[0]:.2f} deg off nadir (towards {f.mount_deg[1]:.0f} deg), "
          f"horizon {f.mount_deg[2]:+.2f} deg, focal {100 * (f.true_K[0, 0] / f.K[0, 0] - 1):+.2f} %, "
          f"height {np.median([p.up_m for p in f.true_poses]):.0f} m")
    stage = discover_stages()[0]["stitch"]
    priors = SurveyPriors(f.gps_enu_m, f.yaw_deg, f.pitch_deg, f.roll_deg, f.K)
    fixes = [tuple(g[:2]) for g in f.gps_enu_m]
    print(f"{'method':<34}{'mosaics':>8}{'largest':>8}{'abs RMS m':>11}{'max m':>8}{'aligned RMS m':>15}"
          f"{'CPU s':>8}{'CPU s/frame':>13}")
    rows = {}
    for name, kw in (("survey adjustment (stage)", {"priors": priors}),
                     ("chain (the stage before)", {"settings": {"method": "chain"}})):
        c0 = cpu_s()
        res = stage.stitch_images(f.images, fixes_en=fixes, yaws_deg=list(f.yaw_deg), **kw)
        cpu = cpu_s() - c0
        comp = res.components[0]
        est = _centres_m(res.chain.transforms, comp, size)
        e = np.linalg.norm(est - truth[comp], axis=1)
        ea = aligned_error(est, truth[comp]) if len(comp) >= 3 else np.array([np.nan])
        place = res.timing_s.get("place_s")
        adj = sum(v for k, v in getattr(res.chain, "timing_s", {}).items() if k.endswith("cpu_s"))
        rows[name] = res
        print(f"{name:<34}{len(res.components):>8}{len(comp):>8}{_rms(e):>11.2f}{e.max():>8.2f}{_rms(ea):>15.3f}"
              f"{cpu:>8.1f}{cpu / n:>13.3f}   (placing {place:.1f} s wall; adjustment CPU {adj:.1f} s)")
    cams = Cameras(priors)
    G0 = cams.ground_homographies(np.zeros(cams.size()))
    est0 = _centres_m([np.diag([1.0, -1.0, 1.0]) @ G for G in G0], range(n), size)
    e0 = np.linalg.norm(est0 - truth, axis=1)
    print(f"{'the log alone (GPS + attitude)':<34}{1:>8}{n:>8}{_rms(e0):>11.2f}{e0.max():>8.2f}"
          f"{_rms(aligned_error(est0, truth)):>15.3f}")
    sv = rows["survey adjustment (stage)"]
    ch = sv.chain
    print(f"  survey: {ch.notes}; timing {ch.timing_s}; rmse {ch.rmse_px:.2f} px; live placement of a new frame "
          f"median {np.median(ch.placement_ms):.0f} ms, max {np.max(ch.placement_ms):.0f} ms over "
          f"{len(ch.placement_ms)} frames; GSD {min(g for g in ch.gsd_per_frame_m if g):.4f}-"
          f"{max(g for g in ch.gsd_per_frame_m if g):.4f} m/px")
    if scans_frames:
        sub = list(range(min(scans_frames, n)))
        _district_scans(stage, f, sub, priors, truth, size)


def _district_scans(stage, f, sub, priors, truth, size):
    from plugins.stitch.survey import SurveyPriors

    pr = SurveyPriors(priors.enu_m[sub], priors.yaw_deg[sub], priors.pitch_deg[sub], priors.roll_deg[sub], priors.K)
    images = [f.images[k] for k in sub]
    print(f"  -- the first {len(sub)} frames: ours against cv2.Stitcher SCANS")
    t0, c0 = time.perf_counter(), cpu_s()
    res = stage.stitch_images(images, fixes_en=[tuple(g[:2]) for g in pr.enu_m], yaws_deg=list(pr.yaw_deg), priors=pr)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    comp = res.components[0]
    ea = aligned_error(_centres_m(res.chain.transforms, comp, size), truth[sub][comp])
    print(f"  {'ours (survey, incl. blending)':<32} wall {wall:7.1f} s  CPU {cpu:7.1f} s  frames {len(comp):>4}  "
          f"aligned RMS {_rms(ea):.3f} m")
    wall_s, cpu_s_, kept, pts, status = _scans_centres(images, size)
    if pts is None:
        print(f"  {'cv2 Stitcher SCANS':<32} wall {wall_s:7.1f} s  CPU {cpu_s_:7.1f} s  failed (status {status})")
        return
    es = aligned_error(pts, truth[sub][kept]) if len(kept) >= 3 else np.array([np.nan])
    print(f"  {'cv2 Stitcher SCANS':<32} wall {wall_s:7.1f} s  CPU {cpu_s_:7.1f} s  frames {len(kept):>4}  "
          f"aligned RMS {_rms(es):.3f} m   (SCANS/ours: wall {wall_s / wall:.1f}x, CPU {cpu_s_ / cpu:.1f}x)")


def caliterra(with_scans: bool):
    root = SHARED / "caliterra"
    if not root.is_dir():
        print(f"\n== Caliterra: skipped ({root} absent)")
        return
    from uvrsab_gcs.ingest import Capture, ingest_photos

    print(f"\n== Caliterra: 75 photos, EXIF GPS only; frame centres against the photos' GPS ({root})")
    with tempfile.TemporaryDirectory() as tmp:
        ingest_photos(root, Path(tmp) / "ds", Capture(mode="roof"), telemetry=root / "telemetry.csv")
        ds = FlightDataset(Path(tmp) / "ds")
        frames = ds.frames()
        images = [ds.frame_image(fr) for fr in frames]
        print(f"  ingest: {len(frames)} frames {images[0].shape[1]}x{images[0].shape[0]}")
        size = (images[0].shape[1], images[0].shape[0])
        gps = np.array([[fr.pose.east_m, fr.pose.north_m] for fr in frames])
        fixes = [tuple(g) for g in gps]
        stage = discover_stages()[0]["stitch"]
        from uvrsab_gcs.stages import make_settings

        # ~50 m above the ground (the chain's scale): under the survey_min_height_m that ``auto``
        # asks for (a roof flight's heights), so the survey adjustment is asked for by name
        s = make_settings(type(stage).Settings, {"method": "survey"}, "stitch")
        K = ds.camera()[1]
        print(f"{'method':<34}{'wall s':>8}{'CPU s':>8}{'mosaics':>8}{'frames':>8}{'abs RMS m':>11}{'aligned RMS m':>15}")
        for name in ("survey adjustment (stage path)", "chain alone, images only"):
            t0, c0 = time.perf_counter(), cpu_s()
            if name.startswith("survey"):
                notes = []
                priors = stage._survey_priors(lambda k: images[k], frames, fixes, K, s, notes)
                res = stage.stitch_images(images, fixes_en=fixes, settings=s, priors=priors)
            else:
                res = stage.stitch_images(images, settings={"method": "chain", "use_telemetry": False})
            wall, cpu = time.perf_counter() - t0, cpu_s() - c0
            comp = res.components[0]
            est = _centres_m(res.chain.transforms, comp, size)
            e = np.linalg.norm(est - gps[comp], axis=1) if res.chain.anchored else np.array([np.nan])
            ea = aligned_error(est, gps[comp]) if len(comp) >= 3 else np.array([np.nan])
            print(f"{name:<34}{wall:>8.1f}{cpu:>8.1f}{len(res.components):>8}{len(comp):>8}{_rms(e):>11.2f}"
                  f"{_rms(ea):>15.2f}")
            if name.startswith("survey"):
                print(f"  {res.chain.notes if priors is not None else notes}; GSD {res.chain.gsd_m or float('nan'):.4f} "
                      f"m/px; timing {getattr(res.chain, 'timing_s', None)}")
        if with_scans:
            wall, cpu, kept, pts, status = _scans_centres(images, size)
            if pts is None:
                print(f"{'cv2 Stitcher SCANS':<34}{wall:>8.1f}{cpu:>8.1f}   failed (status {status})")
            else:
                ea = aligned_error(pts, gps[kept]) if len(kept) >= 3 else np.array([np.nan])
                print(f"{'cv2 Stitcher SCANS':<34}{wall:>8.1f}{cpu:>8.1f}{1:>8}{len(kept):>8}{'-':>11}{_rms(ea):>15.2f}")
        print("  (GPS is the only reference: a consumer camera's fixes, good to a few metres; aligned: after one "
              "best-fit similarity from the centres to the GPS track)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed", type=Path, help="roof flight dataset for the speed/geometry comparison")
    ap.add_argument("--truth-poses", type=Path, help="the flight's frames_truth/poses.json")
    ap.add_argument("--truth", type=Path, help="the flight's truth.json")
    ap.add_argument("--building", default="C")
    ap.add_argument("--max-frames", type=int, default=98)
    ap.add_argument("--occupancy", nargs="*", default=[], help="DATASET:TRUTH.json:BUILDING cases")
    ap.add_argument("--scans-register-only", action="store_true",
                    help="time SCANS's registration (estimateTransform) only, not its compositing")
    ap.add_argument("--rid", action="store_true")
    ap.add_argument("--brighton", action="store_true")
    ap.add_argument("--district", nargs="*", default=[], help="SEED:LANESxPER:ALT synthetic district surveys")
    ap.add_argument("--cache", type=Path, help="folder to keep rendered district surveys in (pickles)")
    ap.add_argument("--scans-frames", type=int, default=0, help="SCANS beside ours on the district's first N frames")
    ap.add_argument("--caliterra", action="store_true")
    ap.add_argument("--no-scans", action="store_true", help="caliterra without SCANS")
    a = ap.parse_args()
    global SCANS_COMPOSE
    SCANS_COMPOSE = not a.scans_register_only
    if a.speed:
        speed_and_geometry(a.speed, a.truth_poses, a.truth, a.building, a.max_frames)
    if a.occupancy:
        occupancy_cases(a.occupancy)
    if a.rid:
        rid()
    if a.brighton:
        brighton()
    for spec in a.district:
        district(spec, a.cache, a.scans_frames)
    if a.caliterra:
        caliterra(not a.no_scans)


if __name__ == "__main__":
    main()
