"""SfM scale and speed: the sfm stage against pycolmap's defaults, in one process.

Scale (Strecha castle-P19 and fountain-P11, ``../shared/data/strecha``, ground-truth cameras
plus simulated GPS noise as the log): each scene is reconstructed once by each pipeline; then,
for many noise draws, the model is placed by the log and its scale compared with the scale that
maps it onto the true camera centres.

* ours: the sfm stage's reconstruction (intrinsics from camera.json fixed, SIFT capped at 4096,
  images at most ``max_image_px``) and its robust, weighted alignment;
* baseline: pycolmap defaults (camera guessed and refined, 8192 features, full resolution,
  exhaustive matching) and a plain Sim3 (Umeyama) to the noisy centres.

The scale is printed beside its lower bound (``scale_bound``): the least error any Sim3 from
those camera centres and that GPS noise can have, so a scene too small for its noise shows as
such rather than as a weak alignment.

Flight log (``--part log``): GPS alone cannot scale fountain-P11 (its bound at 0.3 m is
1.4 %), so each scene also gets a simulated full flight log, as a drone would write it
(``tests/flight_log_sim.py``): the vehicle flies through the true centres in order (straight
legs, minimum-jerk, peak 1 m/s, hovering 1 s at each centre, the photo mid-hover), logged at
10 Hz with GPS (the column's noise per axis, Gauss-Markov with 1 s correlation: independent
from photo to photo, not averaged down within a hover), a barometric relative altitude
(0.15 m, 1 s correlation, plus a -0.8 m offset) and GNSS velocity (0.05 m/s per axis, white
per sample). The barometer's and velocity's noise are the sfm stage's default settings, not
chosen to meet a goal; note that white velocity noise is the optimistic case (a receiver's is
correlated over about a second, which integrates to a larger drift). The log is a
``TelemetryTable``; the photos' poses come from it through ingest's ``poses_at`` and the
placement through the stage's own ``log_measurements`` and ``place_in_enu``: GPS alone (the
log's fixes and GPS altitude) and the whole log fused, on the same draws, each with the
stage's reported 1-sigma. Strecha's frame has z down; the log's ENU is (x, -y, -z).

Walls (the same scenes and draws): each model's points (the tracks the sfm stage keeps)
triangulated again with the ground-truth cameras give a reference cloud in the true frame; the
dominant near-vertical planes of the two pipelines' reference clouds together are the walls;
each pipeline's distances between walls, on the same point ids in its model placed by the
noisy log, are compared with the same distances on its reference points; ours also placed by
the simulated full flight log (``fused``).

Speed (a rendered 60-frame 1280x720 in-between flight of the demo pair at 2 frames/s): the sfm
stage against pycolmap defaults (exhaustive matching, full resolution, 8192 features) plus a
plain Sim3 to the logged positions, wall time and accuracy against the renderer's true cameras.

Self-calibration (``--part selfcal``, not in ``all``): the same rendered flight (60 frames,
1280x720, 2 frames/s), its camera file's focal length scaled by ``--focal-factor`` (1.03: 3 %
high), the sfm stage run twice in one process on the same frames and vegetation masks:
``sfm.intrinsics=fixed`` (the camera file held, the baseline) and the default (refined in bundle
adjustment and checked); the wall time of each, their ratio (the goal: self-calibration adds at
most 25 %), the focal length each used against the renderer's, and the distance stage's gap.

    .venv/bin/python benchmarks/bench_sfm.py [--part strecha|log|walls|speed|selfcal|all] [--draws 50] [--cache DIR]
        [--scene castle-P19|fountain-P11] [--focal-factor 1.03]
"""

from __future__ import annotations

import argparse
import math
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
SCENES = ["castle-P19", "fountain-P11"]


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


def _cached_model(folder: Path | None, build):
    """(pycolmap model, info dict) from ``folder`` (``model/`` and ``info.json``) when it holds
    one, else ``build()`` -> (model, info), written there (a finished model only)."""
    import json

    import pycolmap

    if folder is not None and (folder / "info.json").is_file():
        return pycolmap.Reconstruction(str(folder / "model")), json.loads((folder / "info.json").read_text())
    rec, info = build()
    if folder is not None and rec is not None:
        (folder / "model").mkdir(parents=True, exist_ok=True)
        rec.write(str(folder / "model"))
        (folder / "info.json").write_text(json.dumps(info))
    return rec, info


def scene_models(scene: str, max_image_px: int, cache: Path | None) -> dict:
    """Both pipelines' models of one Strecha scene: ``names`` (sorted photo names, the order of
    gt_cameras and noisy_poses), ``ours`` (the sfm stage's largest model; image names
    ``NAME``, images scaled by ``ours_factor``), ``base`` (pycolmap defaults on the full-size
    photos) and their wall times. With ``cache`` each model is kept in
    ``CACHE/SCENE-ours-PX/`` and ``CACHE/SCENE-defaults/`` and reconstructed only once."""
    from plugins.sfm.reconstruct import ColmapOptions, ImageInput, reconstruct
    from strecha_data import gt_cameras, strecha_dataset

    names = sorted(gt_cameras(STRECHA / scene))

    def build_ours():
        with tempfile.TemporaryDirectory() as tmp:
            ds, _ = strecha_dataset(STRECHA / scene, Path(tmp) / "ds")
            _, K, size = ds.camera()
            t0 = time.perf_counter()
            models, factor = reconstruct(Path(tmp) / "ours", [ImageInput(n, ds.frame_image(f), None)
                                                              for n, f in zip(names, ds.frames())],
                                         K, [], size, ColmapOptions(max_image_px=max_image_px))
            t = time.perf_counter() - t0
        print(f"{scene}: ours {t:.0f} s", file=sys.stderr, flush=True)
        return models[0], {"t_s": t, "factor": factor}

    def build_base():
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            rec = pycolmap_defaults(STRECHA / scene / "images", names, Path(tmp))
            t = time.perf_counter() - t0
        print(f"{scene}: pycolmap defaults {t:.0f} s", file=sys.stderr, flush=True)
        return rec, {"t_s": t, "factor": 1.0}

    ours, info_o = _cached_model(cache / f"{scene}-ours-{max_image_px}" if cache else None, build_ours)
    base, info_b = _cached_model(cache / f"{scene}-defaults" if cache else None, build_base)
    return {"names": names, "ours": ours, "base": base, "ours_factor": info_o["factor"],
            "t_ours": info_o["t_s"], "t_base": info_b["t_s"]}


def reconstruct_scene(scene: str, max_image_px: int, cache: Path | None) -> dict:
    """Both pipelines' camera centres for one Strecha scene (see ``scene_models``)."""
    from strecha_data import gt_cameras

    m = scene_models(scene, max_image_px, cache)
    names = m["names"]
    cams = gt_cameras(STRECHA / scene)
    ours_idx, ours_c, ours_R = centres_of(m["ours"], names)
    base_idx, base_c, _ = centres_of(m["base"], names)
    return {"C_true": np.array([cams[n]["C"] for n in names]), "ours_idx": np.array(ours_idx), "ours_c": ours_c,
            "ours_R": ours_R, "base_idx": np.array(base_idx), "base_c": base_c, "t_ours": m["t_ours"],
            "t_base": m["t_base"], "models": m}


def scale_bound(C_true: np.ndarray, sigma_m: float) -> float:
    """The least relative standard deviation of a Sim3 scale from camera centres ``C_true``
    (N, 3, metres) against positions with white isotropic noise ``sigma_m`` per axis, the
    model's own centres taken as exact (Cramer-Rao).

    The log says p_i = s R c_i + t + e_i, e_i ~ N(0, sigma^2 I). Per centre, the mean's
    derivatives are R c_i (scale), I (translation) and s [w]x R c_i (rotation w); about the
    centroid, sum R(c_i - c_mean) = 0 and (w x v) . v = 0, so the Fisher information of the
    scale decouples from the other six: I_ss = sum |R (c_i - c_mean)|^2 / sigma^2. In metres
    (s c_i = C_i), std(s) / s >= sigma / sqrt(sum |C_i - C_mean|^2). Least squares (Umeyama:
    linear in the positions once R is fixed) attains it; no estimator from those positions
    alone does better. For a normal error, mean |err| = sqrt(2/pi) x that, 95th pct 1.96 x."""
    C = np.asarray(C_true, float)
    return float(sigma_m / np.sqrt(np.sum((C - C.mean(axis=0)) ** 2)))


def placements(r: dict, cams: dict, sigma: float, draws: int):
    """Per GPS noise draw: (ours (s, R, t) or None when the stage's alignment fails, defaults
    (s, R, t)): our sfm stage's robust, weighted placement of its model by the noisy log, and a
    plain Sim3 (Umeyama) of the defaults' model to the same noisy positions."""
    from plugins.sfm import SfmSettings, log_measurements, place_in_enu
    from plugins.sfm.align import umeyama
    from strecha_data import noisy_poses
    from uvrsab_gcs.dataset import Frame, _frame_pose

    ours_idx, base_idx = list(r["ours_idx"]), list(r["base_idx"])
    settings = SfmSettings(gps_sigma_m=sigma, gps_vertical_sigma_m=sigma)
    out = []
    for seed in range(draws):
        poses = noisy_poses(cams, sigma, 1000 + seed)
        noisy = np.array([[p["east_m"], p["north_m"], p["up_m"]] for p in poses])
        reg = [Frame(int(i), f"frames/{i:04d}.jpg", None, float(i), _frame_pose(poses[i])) for i in ours_idx]
        try:
            f = place_in_enu(r["ours_c"], r["ours_R"], log_measurements(reg, settings, None, None), settings)
            ours = (f.scale, f.R, f.t, f.scale_sigma_rel)
        except ValueError:
            ours = None
        out.append((ours, umeyama(r["base_c"], noisy[base_idx])))
    return out


def log_placements(r: dict, cams: dict, sigma: float, draws: int, noise=None):
    """Per simulated flight log (``tests/flight_log_sim.py``: the vehicle flies through the true
    centres, GPS ``sigma`` per axis, barometer and GNSS velocity at the sfm stage's default
    noise): (GPS only, fused), each the sfm stage's own placement of our model (``FusedFit``,
    None when the stage's alignment fails): GPS only from the log's GPS fixes alone (as ingest
    gives them without a barometer: GPS altitude), fused from the whole log through the stage's
    ``log_measurements`` (barometric heights, the integrated GNSS velocity) and ``place_in_enu``."""
    from flight_log_sim import STRECHA_TO_ENU, LogNoise, gps_only, log_frames, simulated_log
    from plugins.sfm import SfmSettings, log_measurements, place_in_enu

    noise = noise or LogNoise()
    noise = LogNoise(**{**noise.__dict__, "gps_sigma_m": sigma})
    # the GPS's whole error (white and slow bias) as the stage's GPS sigma; barometer, velocity: defaults
    gps_m = math.hypot(sigma, noise.gps_bias_sigma_m)
    settings = SfmSettings(gps_sigma_m=gps_m, gps_vertical_sigma_m=gps_m)
    enu = r["C_true"] @ STRECHA_TO_ENU.T
    out = []
    for seed in range(draws):
        table, photo_t = simulated_log(enu, noise, 2000 + seed)
        fits = []
        for tab, given in ((gps_only(table), None), (table, table)):
            frames, vertical = log_frames(tab, photo_t, r["ours_idx"])
            try:
                fits.append(place_in_enu(r["ours_c"], r["ours_R"], log_measurements(frames, settings, vertical, given),
                                         settings))
            except ValueError:
                fits.append(None)
        out.append(tuple(fits))
    return out


def flight_log_part(draws: int, max_image_px: int, cache: Path | None, noise=None) -> None:
    """The sfm stage's scale on each Strecha scene from a simulated full flight log: GPS alone
    against GPS, barometer and GNSS velocity fused, on the same draws."""
    from flight_log_sim import LogNoise, flight_path
    from plugins.sfm import SfmSettings
    from plugins.sfm.align import umeyama

    if not STRECHA.is_dir():
        print(f"skipped: {STRECHA} is absent")
        return
    noise = noise or LogNoise()
    d = SfmSettings()
    rows = []
    for scene in SCENES:
        r = reconstruct_scene(scene, max_image_px, cache)
        cams = _strecha_cams(scene)
        C_true, idx = r["C_true"], list(r["ours_idx"])
        s_true = umeyama(r["ours_c"], C_true[idx])[0]
        ts, _, _, photo_t = flight_path(C_true, noise)
        path_m = float(np.linalg.norm(np.diff(C_true, axis=0), axis=1).sum())
        for sigma in (0.3, 1.0):
            err = {"gps": [], "fused": []}
            unc = {"gps": [], "fused": []}
            sources, failed = {}, {"gps": 0, "fused": 0}
            for fits in log_placements(r, cams, sigma, draws, noise):
                for key, f in zip(("gps", "fused"), fits):
                    if f is None:
                        failed[key] += 1
                        continue
                    err[key].append(100 * abs(f.scale / s_true - 1))
                    unc[key].append(100 * f.scale_sigma_rel)
                    sources[key] = "+".join(f.sources)
            bound = 100 * scale_bound(C_true[idx], sigma)
            rows.append((scene, sigma, len(idx), float(photo_t[-1] - photo_t[0]), path_m, err, unc, sources, failed,
                         math.sqrt(2 / math.pi) * bound, 1.96 * bound))
    print(f"\nStrecha scale error from a simulated full flight log, {draws} draws each: the sfm stage's "
          "log_measurements + place_in_enu on our model")
    print(f"noise: {noise.describe()} (white velocity noise is the optimistic case: a receiver's is correlated "
          "over about a second)")
    print(f"stage settings: gps_sigma_m = gps_vertical_sigma_m = the GPS noise (with a bias: hypot of both), "
          f"baro_sigma_m {d.baro_sigma_m:g}, "
          f"velocity_sigma_m_s {d.velocity_sigma_m_s:g} (defaults); GPS only: the log's GPS fixes and GPS altitude")
    print("1sig: the stage's own reported 1-sigma (mean over draws); bound: the least error any Sim3 from "
          "GPS alone can have (scale_bound), mean |err| and 95th pct")
    print(f"{'scene':13s} {'gps_m':>5s} {'frames':>6s} {'photos_s':>8s} {'path_m':>6s} {'gps mean%':>9s} "
          f"{'gps p95%':>8s} {'gps 1sig%':>9s} {'fused mean%':>11s} {'fused p95%':>10s} {'fused 1sig%':>11s} "
          f"{'bound mean%':>11s} {'bound p95%':>10s} {'failed g/f':>10s}  fused sources")
    for (scene, sigma, n, dur, path_m, err, unc, sources, failed, b_mean, b_p95) in rows:
        g, f = np.array(err["gps"]), np.array(err["fused"])
        print(f"{scene:13s} {sigma:5.1f} {n:6d} {dur:8.1f} {path_m:6.1f} {g.mean():9.3f} {np.percentile(g, 95):8.3f} "
              f"{np.mean(unc['gps']):9.3f} {f.mean():11.3f} {np.percentile(f, 95):10.3f} {np.mean(unc['fused']):11.3f} "
              f"{b_mean:11.3f} {b_p95:10.3f} {failed['gps']:>4d}/{failed['fused']:<5d}  {sources.get('fused', '-')}")


def _strecha_cams(scene: str) -> dict:
    from strecha_data import gt_cameras

    return gt_cameras(STRECHA / scene)


def strecha_part(draws: int, max_image_px: int, cache: Path | None) -> None:
    from plugins.sfm.align import umeyama
    from strecha_data import gt_cameras

    if not STRECHA.is_dir():
        print(f"skipped: {STRECHA} is absent")
        return
    rows = []
    for scene in SCENES:
        r = reconstruct_scene(scene, max_image_px, cache)
        cams = gt_cameras(STRECHA / scene)
        C_true, ours_idx, ours_c = r["C_true"], list(r["ours_idx"]), r["ours_c"]
        base_idx, base_c = list(r["base_idx"]), r["base_c"]
        s_true_ours = umeyama(ours_c, C_true[ours_idx])[0]
        s_true_base = umeyama(base_c, C_true[base_idx])[0]
        spread = float(np.ptp(C_true, axis=0).max())
        rms = float(np.sqrt(np.mean(np.sum((C_true - C_true.mean(axis=0)) ** 2, axis=1))))
        for sigma in (0.3, 1.0):
            err_ours, err_base, unc, failed = [], [], [], 0
            for ours, base in placements(r, cams, sigma, draws):
                if ours is None:
                    failed += 1
                else:
                    err_ours.append(ours[0] / s_true_ours - 1)
                    unc.append(ours[3])
                err_base.append(base[0] / s_true_base - 1)
            e_o, e_b = np.abs(err_ours) * 100, np.abs(err_base) * 100
            bound = 100 * scale_bound(C_true[ours_idx], sigma)
            rows.append((scene, spread, rms, sigma, len(ours_idx), len(base_idx), e_o.mean(), np.percentile(e_o, 95),
                         100 * np.mean(unc), e_b.mean(), np.percentile(e_b, 95), math.sqrt(2 / math.pi) * bound,
                         1.96 * bound, float(r["t_ours"]), float(r["t_base"]), failed))
    print(f"\nStrecha scale error of the aligned model, {draws} GPS noise draws each (white, per axis)")
    print("bound: the least error any Sim3 from these centres and this noise can have (Cramer-Rao, "
          "see scale_bound): its mean |err| and 95th pct")
    print(f"{'scene':13s} {'extent_m':>8s} {'rms_m':>6s} {'gps_m':>5s} {'reg ours/base':>13s} {'ours mean%':>10s} "
          f"{'ours p95%':>9s} {'ours 1sig%':>10s} {'base mean%':>10s} {'base p95%':>9s} {'bound mean%':>11s} "
          f"{'bound p95%':>10s} {'t ours s':>8s} {'t base s':>8s} {'failed':>6s}")
    for r in rows:
        print(f"{r[0]:13s} {r[1]:8.1f} {r[2]:6.2f} {r[3]:5.1f} {r[4]:>6d}/{r[5]:<6d} {r[6]:10.3f} {r[7]:9.3f} "
              f"{r[8]:10.3f} {r[9]:10.3f} {r[10]:9.3f} {r[11]:11.3f} {r[12]:10.3f} {r[13]:8.1f} {r[14]:8.1f} "
              f"{r[15]:6d}")
    print("GPS noise at which the bound's mean |err| is 0.5 %: "
          + ", ".join(f"{r[0]} {0.5 / r[11] * r[3]:.2f} m" for r in rows if r[3] == 0.3))


# ---------------------------------------------------------------------------------------------
# wall planes: the models' points against the same tracks triangulated with the true cameras


def walls_part(draws: int, max_image_px: int, cache: Path | None, max_planes: int = 5,
               min_distance_m: float = 0.3) -> None:
    from plugins.sfm.align import apply, umeyama
    from strecha_data import gt_cameras, reference_points, wall_planes
    from wall_geometry import assign_to_planes, model_tracks, plane_distances

    if not STRECHA.is_dir():
        print(f"skipped: {STRECHA} is absent")
        return
    lines = []
    for scene in SCENES:
        r = reconstruct_scene(scene, max_image_px, cache)
        m = r["models"]
        names, cams = m["names"], gt_cameras(STRECHA / scene)
        C_true = r["C_true"]
        clouds = {}
        for label, rec, factor in (("ours", m["ours"], m["ours_factor"]), ("defaults", m["base"], 1.0)):
            xyz, tracks = model_tracks(rec, names, factor)
            ref, ok = reference_points(tracks, [cams[n] for n in names])
            clouds[label] = (xyz[ok], ref[ok])
        # the walls of both reference clouds together (the same walls for both pipelines)
        union = np.vstack([clouds["ours"][1], clouds["defaults"][1]])
        walls, tol = wall_planes(union, C_true, max_planes, min_apart_m=min_distance_m)
        groups = {label: assign_to_planes(ref, walls, union, tol, 10 * tol) for label, (_, ref) in clouds.items()}
        keep = [k for k in range(len(walls)) if min(len(g[k]) for g in groups.values()) >= 30]
        groups = {label: [g[k] for k in keep] for label, g in groups.items()}
        ref_d = {label: plane_distances(clouds[label][1], g) for label, g in groups.items()}
        pairs = [k for k, d in enumerate(ref_d["ours"]) if d["metres"] >= min_distance_m]
        lines.append(f"\n{scene}: {len(keep)} walls (tolerance {100 * tol:.1f} cm; points ours/defaults: "
                     + ", ".join(f"{len(groups['ours'][k])}/{len(groups['defaults'][k])}" for k in range(len(keep)))
                     + f"), {len(pairs)} pairs at least {min_distance_m} m apart")
        for k in range(len(keep)):
            w = walls[keep[k]]
            lines.append(f"  wall {k}: normal {np.round(w.normal, 3).tolist()}, centre {np.round(w.centroid, 2).tolist()}, "
                         f"rms {100 * w.rms_m:.1f} cm")
        # the shape alone: each model placed on the true centres
        shape = {}
        for label, idx, c in (("ours", r["ours_idx"], r["ours_c"]), ("defaults", r["base_idx"], r["base_c"])):
            sRt = umeyama(c, C_true[list(idx)])
            shape[label] = _wall_errors(apply(*sRt, clouds[label][0]), groups[label], ref_d[label], pairs)
        res = {}
        for sigma in (0.3, 1.0):
            errs = {"ours": [], "defaults": [], "fused": []}
            for ours, base in placements(r, cams, sigma, draws):
                if ours is not None:
                    errs["ours"].append(_wall_errors(apply(*ours[:3], clouds["ours"][0]), groups["ours"],
                                                     ref_d["ours"], pairs))
                errs["defaults"].append(_wall_errors(apply(*base, clouds["defaults"][0]), groups["defaults"],
                                                     ref_d["defaults"], pairs))
            for _, f in log_placements(r, cams, sigma, draws):  # ours, placed by the full simulated log
                if f is not None:
                    errs["fused"].append(_wall_errors(apply(f.scale, f.R, f.t, clouds["ours"][0]), groups["ours"],
                                                      ref_d["ours"], pairs))
            res[sigma] = {k: np.abs(np.array(v)) * 100 for k, v in errs.items()}
        lines.append(f"  {'pair':5s} {'kind':8s} {'ref m':>7s} {'ref dflt m':>10s} {'shape ours%':>11s} "
                     f"{'shape dflt%':>11s}" + "".join(
                         f" {f'{g:g}m ours mean/p95%':>19s} {f'{g:g}m dflt mean/p95%':>19s} "
                         f"{f'{g:g}m fused mean/p95%':>20s}" for g in res))
        for j, k in enumerate(pairs):
            d = ref_d["ours"][k]
            row = (f"  {'%d-%d' % d['pair']:5s} {d['kind']:8s} {d['metres']:7.3f} {ref_d['defaults'][k]['metres']:10.3f} "
                   f"{100 * abs(shape['ours'][j]):11.3f} {100 * abs(shape['defaults'][j]):11.3f}")
            for g in res:
                o, b, f = res[g]["ours"][:, j], res[g]["defaults"][:, j], res[g]["fused"][:, j]
                row += (f" {o.mean():9.3f}/{np.percentile(o, 95):<9.3f} {b.mean():9.3f}/{np.percentile(b, 95):<9.3f}"
                        f" {f.mean():10.3f}/{np.percentile(f, 95):<9.3f}")
            lines.append(row)
        for g in res:
            o, b, f = res[g]["ours"], res[g]["defaults"], res[g]["fused"]
            lines.append(f"  all pairs, {g:g} m GPS: ours mean {o.mean():.3f} % (share of pair-draws within 1 %: "
                         f"{100 * (o <= 1).mean():.0f} %), defaults mean {b.mean():.3f} % "
                         f"({100 * (b <= 1).mean():.0f} %), ours by the full log mean {f.mean():.3f} % "
                         f"({100 * (f <= 1).mean():.0f} %); {len(o)} / {len(b)} / {len(f)} draws placed")
    from flight_log_sim import LogNoise

    print(f"\nStrecha wall-plane distances: each model's points (error <= 2 px, >= 3 views) against the same "
          f"tracks triangulated with the true cameras; {draws} GPS noise draws; relative error |d / d_ref - 1|")
    print("ours, dflt: placed by GPS alone (white per photo); fused: ours placed by the sfm stage from a simulated "
          f"full flight log ({LogNoise().describe()}; GPS at the column's noise)")
    print("kind parallel: separation of the two walls' centroids along their mean normal; cross: mean of "
          "each wall's distance to the other's centroid. shape: the model placed on the true centres.")
    print("\n".join(lines))


def _wall_errors(points: np.ndarray, groups, ref_d: list[dict], pairs: list[int]) -> list[float]:
    from wall_geometry import plane_distances

    d = plane_distances(points, groups)
    return [d[k]["metres"] / ref_d[k]["metres"] - 1 for k in pairs]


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
        from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale

        cams = [c for c in SfmCameras.load(ds).records() if c["inlier"]]
        timings = SfmScale.load(ds).timings_s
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


def selfcal_part(frames_n: int, focal_factor: float, threads: int) -> None:
    """sfm with the camera fixed against sfm self-calibrating, same frames, same run."""
    import json

    from simlogs.synthetic import FlightSettings, synthetic_flight
    from uvrsab_gcs.artefacts.camera_refined import CameraRefined
    from uvrsab_gcs.artefacts.reconstruction import SfmScale
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.stages import discover_stages, run_stages

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sim = tmp / "flight"
        synthetic_flight(None, "in-between", ["A", "B"], sim, FlightSettings(fps=2.0, max_frames=frames_n))
        ingest_video(sim / "video.mp4", sim / "flight.tlog", tmp / "ds",
                     capture_from_options(mission=sim / "mission.json"), fps_hz=2.0)
        ds = FlightDataset(tmp / "ds")
        cam = ds.read_json("camera.json")
        cam["K"][0][0] *= focal_factor
        cam["K"][1][1] *= focal_factor
        cam["focal_length_mm"] *= focal_factor
        ds.write_json("camera.json", cam, by="ingest")
        world = json.loads((sim / "truth.json").read_text())
        f_true, gap_true = world["camera"]["true"]["focal_px"], world["pairs"][0]["gap_m"]
        stages, _ = discover_stages()
        run_stages(ds, ["vegetation"], stages=stages)
        for label, intrinsics in (("fixed (baseline)", "fixed"), ("self-calibrated", "auto")):
            settings = {"sfm": {"intrinsics": intrinsics, "num_threads": threads}}
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_stages(ds, ["sfm"], settings, stages=stages, force=True)["stages"]["sfm"]
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            if res["status"] != "ok":
                print(f"{label}: sfm failed: {res.get('error')}")
                return
            gap = run_stages(ds, ["distance"], settings, stages=stages, force=True)["stages"]["distance"]
            g = gap["figures"]["gap_m"]["value"] if gap["status"] == "ok" else math.nan
            u = gap["figures"]["uncertainty_m"]["value"] if gap["status"] == "ok" else math.nan
            refined = CameraRefined.load(ds)
            rows.append((label, wall, cpu, refined, g, u, SfmScale.load(ds).timings_s))
    load = os.getloadavg()
    print(f"\nSelf-calibration: rendered in-between flight, {frames_n} frames 1280x720 at 2 frames/s, camera file's "
          f"focal length x{focal_factor:g} ({threads} pycolmap threads; load average {load[0]:.1f} {load[1]:.1f} "
          f"{load[2]:.1f}, {os.cpu_count()} CPUs)")
    print(f"{'sfm':18s} {'wall s':>7s} {'cpu s':>7s} {'source':>9s} {'focal px':>9s} {'vs true %':>9s} "
          f"{'gap m':>7s} {'gap err %':>9s} {'1 sigma m':>9s}")
    for label, wall, cpu, r, g, u, _ in rows:
        print(f"{label:18s} {wall:7.1f} {cpu:7.1f} {r.intrinsics_source:>9s} {r.focal_px:9.2f} "
              f"{100 * (r.focal_px / f_true - 1):+9.2f} {g:7.4f} {100 * (g / gap_true - 1):+9.2f} {u:9.4f}")
    for label, _wall, _cpu, r, *_ in rows:
        if r.degenerate_reason:
            print(f"{label}: the nominal camera kept: {r.degenerate_reason}")
    print(f"true focal {f_true:.2f} px, true gap {gap_true:.4f} m; steps (wall s): "
          + "; ".join(f"{label}: {t}" for label, *_, t in rows))
    print(f"self-calibrated / fixed: wall {rows[1][1] / rows[0][1]:.3f}x, cpu {rows[1][2] / rows[0][2]:.3f}x "
          "(goal: at most 1.25x)")


def _accuracy(est, tru, umeyama, apply):
    s, R, t = umeyama(est, tru)
    shape = float(np.sqrt(np.mean(np.sum((apply(s, R, t, est) - tru) ** 2, axis=1))))
    absolute = float(np.sqrt(np.mean(np.sum((est - tru) ** 2, axis=1))))
    return shape, absolute, 100 * abs(s - 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("strecha", "log", "walls", "speed", "selfcal", "all"), default="all")
    ap.add_argument("--focal-factor", type=float, default=1.03,
                    help="selfcal: the camera file's focal length is the renderer's times this")
    ap.add_argument("--threads", type=int, default=-1, help="selfcal: pycolmap threads (-1: every core)")
    ap.add_argument("--draws", type=int, default=50, help="GPS noise draws per Strecha case")
    ap.add_argument("--max-image-px", type=int, default=1280, help="ours: long side of the SfM images")
    ap.add_argument("--frames", type=int, default=60, help="frames of the rendered flight")
    ap.add_argument("--cache", type=Path, default=None, help="keep the Strecha reconstructions here (.npz)")
    ap.add_argument("--gps-bias-m", type=float, default=0.0,
                    help="log: a slowly varying GPS bias per horizontal axis (Gauss-Markov, 120 s), 1 sigma")
    ap.add_argument("--min-wall-distance-m", type=float, default=0.3,
                    help="walls: pairs of walls at least this far apart (fountain's are relief layers of one facade)")
    ap.add_argument("--scene", choices=SCENES, action="append", help="only this Strecha scene (repeatable)")
    args = ap.parse_args()
    if args.scene:
        SCENES[:] = args.scene
    if args.part in ("strecha", "all"):
        strecha_part(args.draws, args.max_image_px, args.cache)
    if args.part in ("log", "all"):
        from flight_log_sim import LogNoise

        flight_log_part(args.draws, args.max_image_px, args.cache, LogNoise(gps_bias_sigma_m=args.gps_bias_m))
    if args.part in ("walls", "all"):
        walls_part(args.draws, args.max_image_px, args.cache, min_distance_m=args.min_wall_distance_m)
    if args.part in ("speed", "all"):
        speed_part(args.frames)
    if args.part == "selfcal":
        selfcal_part(args.frames, args.focal_factor, args.threads)


if __name__ == "__main__":
    main()
