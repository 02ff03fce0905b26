"""SfM scale and speed: the sfm stage against pycolmap's defaults, in one process.

Scale (Strecha castle-P19 and fountain-P11, ``../shared/data/strecha``, ground-truth cameras
plus simulated GPS noise as the log): each scene is reconstructed once by each pipeline; then,
for many noise draws, the model is placed by the log and its scale compared with the scale that
maps it onto the true camera centres.

* ours: the sfm stage's reconstruction (intrinsics from camera.json fixed, SIFT capped at 4096,
  images at most ``max_image_px``) and its robust, weighted alignment;
* baseline: pycolmap defaults (camera guessed and refined, 8192 features, full resolution,
  exhaustive matching) and a plain Sim3 (Umeyama) to the noisy centres.

Speed (a rendered 60-frame 1280x720 in-between flight of the demo pair at 2 frames/s): the sfm
stage against pycolmap defaults (exhaustive matching, full resolution, 8192 features) plus a
plain Sim3 to the logged positions, wall time and accuracy against the renderer's true cameras.

    .venv/bin/python benchmarks/bench_sfm.py [--part strecha|speed|all] [--draws 50]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
STRECHA = REPO.parent / "shared" / "data" / "strecha"


def pycolmap_defaults(image_dir: Path, names: list[str], work: Path):
    """pycolmap with every option at its default; the largest model."""
    import pycolmap

    work.mkdir(parents=True, exist_ok=True)
    db = work / "database.db"
    pycolmap.extract_features(db, image_dir, image_names=names, device=pycolmap.Device.cpu)
    pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
    out = work / "sparse"
    out.mkdir()
    models = pycolmap.incremental_mapping(db, image_dir, out)
    return max(models.values(), key=lambda r: r.num_reg_images()) if models else None


def centres_of(rec, names: list[str]) -> tuple[list[int], np.ndarray, np.ndarray]:
    from plugins.sfm.reconstruct import camera_poses

    poses = camera_poses(rec)
    idx = [i for i, n in enumerate(names) if n in poses]
    return idx, np.array([poses[names[i]][0] for i in idx]), np.array([poses[names[i]][1] for i in idx])


# ---------------------------------------------------------------------------------------------
# Strecha


def reconstruct_scene(scene: str, max_image_px: int, cache: Path | None) -> dict:
    """Both pipelines' camera centres for one Strecha scene (cached as .npz when ``cache``)."""
    from plugins.sfm.reconstruct import ColmapOptions, ImageInput, reconstruct
    from strecha_data import strecha_dataset

    path = cache / f"{scene}-{max_image_px}.npz" if cache else None
    if path is not None and path.is_file():
        return dict(np.load(path))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ds, cams = strecha_dataset(STRECHA / scene, tmp / "ds")
        names = sorted(cams)
        frames = ds.frames()
        _, K, size = ds.camera()
        t0 = time.perf_counter()
        models, _ = reconstruct(tmp / "ours", [ImageInput(n, ds.frame_image(f), None) for n, f in zip(names, frames)],
                                K, [], size, ColmapOptions(max_image_px=max_image_px))
        t_ours = time.perf_counter() - t0
        print(f"{scene}: ours {t_ours:.0f} s", file=sys.stderr, flush=True)
        ours_idx, ours_c, ours_R = centres_of(models[0], names)
        t0 = time.perf_counter()
        base = pycolmap_defaults(STRECHA / scene / "images", names, tmp / "base")
        t_base = time.perf_counter() - t0
        print(f"{scene}: pycolmap defaults {t_base:.0f} s", file=sys.stderr, flush=True)
        base_idx, base_c, _ = centres_of(base, names)
    out = {"C_true": np.array([cams[n]["C"] for n in names]), "ours_idx": np.array(ours_idx), "ours_c": ours_c,
           "ours_R": ours_R, "base_idx": np.array(base_idx), "base_c": base_c, "t_ours": t_ours, "t_base": t_base}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **out)
    return out


def strecha_part(draws: int, max_image_px: int, cache: Path | None) -> None:
    from plugins.sfm import SfmSettings, log_measurements, place_in_enu
    from plugins.sfm.align import umeyama
    from strecha_data import gt_cameras, noisy_poses
    from uvrsab_gcs.dataset import Frame, _frame_pose

    if not STRECHA.is_dir():
        print(f"skipped: {STRECHA} is absent")
        return
    rows = []
    for scene in ("castle-P19", "fountain-P11"):
        r = reconstruct_scene(scene, max_image_px, cache)
        cams = gt_cameras(STRECHA / scene)
        C_true, ours_idx, ours_c, ours_R = r["C_true"], list(r["ours_idx"]), r["ours_c"], r["ours_R"]
        base_idx, base_c = list(r["base_idx"]), r["base_c"]
        s_true_ours = umeyama(ours_c, C_true[ours_idx])[0]
        s_true_base = umeyama(base_c, C_true[base_idx])[0]
        spread = float(np.ptp(C_true, axis=0).max())
        for sigma in (0.3, 1.0):
            err_ours, err_base, unc, failed = [], [], [], 0
            settings = SfmSettings(gps_sigma_m=sigma, gps_vertical_sigma_m=sigma)
            for seed in range(draws):
                poses = noisy_poses(cams, sigma, 1000 + seed)
                noisy = np.array([[p["east_m"], p["north_m"], p["up_m"]] for p in poses])
                reg = [Frame(int(i), f"frames/{i:04d}.jpg", None, float(i), _frame_pose(poses[i])) for i in ours_idx]
                try:
                    fused = place_in_enu(ours_c, ours_R, log_measurements(reg, settings, None, None), settings)
                except ValueError:
                    failed += 1
                    continue
                err_ours.append(fused.scale / s_true_ours - 1)
                unc.append(fused.scale_sigma_rel)
                err_base.append(umeyama(base_c, noisy[base_idx])[0] / s_true_base - 1)
            e_o, e_b = np.abs(err_ours) * 100, np.abs(err_base) * 100
            rows.append((scene, spread, sigma, len(ours_idx), len(base_idx), e_o.mean(), np.percentile(e_o, 95),
                         100 * np.mean(unc), e_b.mean(), np.percentile(e_b, 95), float(r["t_ours"]), float(r["t_base"]),
                         failed))
    print(f"\nStrecha scale error of the aligned model, {draws} GPS noise draws each (white, per axis)")
    print(f"{'scene':13s} {'extent_m':>8s} {'gps_m':>5s} {'reg ours/base':>13s} {'ours mean%':>10s} {'ours p95%':>9s} "
          f"{'ours 1sig%':>10s} {'base mean%':>10s} {'base p95%':>9s} {'t ours s':>8s} {'t base s':>8s} {'failed':>6s}")
    for r in rows:
        print(f"{r[0]:13s} {r[1]:8.1f} {r[2]:5.1f} {r[3]:>6d}/{r[4]:<6d} {r[5]:10.3f} {r[6]:9.3f} {r[7]:10.3f} "
              f"{r[8]:10.3f} {r[9]:9.3f} {r[10]:8.1f} {r[11]:8.1f} {r[12]:6d}")


# ---------------------------------------------------------------------------------------------
# speed on a rendered flight


def speed_part(frames_n: int) -> None:
    import json

    from plugins.sfm.align import apply, umeyama
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.stages import discover_stages, run_stages

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sim = tmp / "flight"
        synthetic_flight(None, "in-between", ["A", "B"], sim, FlightSettings(fps=2.0, max_frames=frames_n))
        ingest_video(sim / "video.mp4", sim / "flight.tlog", tmp / "ds", capture_from_options(mission=sim / "mission.json"),
                     fps_hz=2.0)
        ds = FlightDataset(tmp / "ds")
        truth = {f["index"]: np.array([f["east_m"], f["north_m"], f["up_m"]])
                 for f in json.loads((sim / "frames_truth" / "poses.json").read_text())["frames"]}
        stages, _ = discover_stages()
        run_stages(ds, ["vegetation"], stages=stages)
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_stages(ds, ["sfm"], stages=stages)["stages"]["sfm"]
        t_ours, cpu_ours = time.perf_counter() - t0, time.process_time() - c0
        if res["status"] != "ok":
            print(f"ours failed: {res.get('error')}")
            return
        cams = [c for c in ds.read_json("sfm/cameras_enu.json") if c["inlier"]]
        timings = ds.read_json("sfm/scale.json").get("timings_s")
        est = np.array([[c["east_m"], c["north_m"], c["up_m"]] for c in cams])
        tru = np.array([truth[c["frame"]] for c in cams])
        ours = _accuracy(est, tru, umeyama, apply) + (res["figures"]["registered_frames"]["value"],)

        frames = ds.frames()
        names = [Path(f.file).name for f in frames]
        t0, c0 = time.perf_counter(), time.process_time()
        with tempfile.TemporaryDirectory() as work:
            rec = pycolmap_defaults(ds.path("frames"), names, Path(work))
            idx, c, _ = centres_of(rec, names)
            logged = np.array([frames[i].pose.enu_m for i in idx])
            s, R, t = umeyama(c, logged)  # plain Sim3 to the log, every frame
            est_b = apply(s, R, t, c)
        t_base, cpu_base = time.perf_counter() - t0, time.process_time() - c0
        base = _accuracy(est_b, np.array([truth[frames[i].index] for i in idx]), umeyama, apply) + (len(idx),)
    load = os.getloadavg()
    print(f"\nSpeed: rendered in-between flight, {len(frames)} frames 1280x720 at 2 frames/s "
          f"(load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}, {os.cpu_count()} CPUs)")
    print(f"{'pipeline':42s} {'wall s':>7s} {'cpu s':>7s} {'registered':>10s} {'shape rms m':>11s} {'abs rms m':>9s} "
          f"{'scale err %':>11s}")
    for label, t, c, a in (("ours (sfm stage)", t_ours, cpu_ours, ours),
                           ("pycolmap defaults + plain Sim3 to the log", t_base, cpu_base, base)):
        print(f"{label:42s} {t:7.1f} {c:7.1f} {a[3]:>10d} {a[0]:11.3f} {a[1]:9.3f} {a[2]:11.3f}")
    print(f"ours, steps (wall s): {timings}")
    print(f"speed ratio (defaults / ours): wall {t_base / t_ours:.2f}x, cpu {cpu_base / cpu_ours:.2f}x "
          "(cpu: all threads of this process, less sensitive to other load)")


def _accuracy(est, tru, umeyama, apply):
    s, R, t = umeyama(est, tru)
    shape = float(np.sqrt(np.mean(np.sum((apply(s, R, t, est) - tru) ** 2, axis=1))))
    absolute = float(np.sqrt(np.mean(np.sum((est - tru) ** 2, axis=1))))
    return shape, absolute, 100 * abs(s - 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("strecha", "speed", "all"), default="all")
    ap.add_argument("--draws", type=int, default=50, help="GPS noise draws per Strecha case")
    ap.add_argument("--max-image-px", type=int, default=1280, help="ours: long side of the SfM images")
    ap.add_argument("--frames", type=int, default=60, help="frames of the rendered flight")
    ap.add_argument("--cache", type=Path, default=None, help="keep the Strecha reconstructions here (.npz)")
    args = ap.parse_args()
    if args.part in ("strecha", "all"):
        strecha_part(args.draws, args.max_image_px, args.cache)
    if args.part in ("speed", "all"):
        speed_part(args.frames)


if __name__ == "__main__":
    main()
