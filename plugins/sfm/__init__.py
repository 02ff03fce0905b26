"""Structure from motion, scaled and placed in the site's ENU frame by the flight log.

The ``sfm`` stage: pycolmap on CPU (see ``reconstruct``) on frames downscaled to
``max_image_px``, SIFT capped at ``max_features``, vegetation pixels masked (``masks/vegetation``
when the vegetation stage ran), and sequential matching for video (exhaustive for small photo
sets). The camera starts from ``camera.json``'s nominal intrinsics; its focal length, principal
point and radial distortion (tangential where it pays) are refined in bundle adjustment and
checked (``selfcal``), unless ``camera.json`` is calibrated (then they are held fixed). A
refinement the flight's geometry cannot support (too few frames, a flat wall seen square on,
pure forward motion) is not kept: the nominal camera is, with the scale's uncertainty widened
by the nominal focal length's. The camera used is written to ``sfm/camera_refined.json``, which
every later stage reads through ``FlightDataset.camera()``. Then the model goes into the
site's ENU frame (see ``align``): a RANSAC similarity from the camera centres to the logged
positions rejects the frames that are metres off, and a weighted least-squares fusion of the GPS
positions, the barometric heights, the GNSS velocity integrated between frames and the gravity
direction from the gimbal attitude fixes the scale, reporting its uncertainty and its sources.

Artefacts: ``sfm/model`` (the pycolmap model in ENU metres), ``sfm/points.ply`` (the points that are
measurements, see ``cloud_filter``: enough parallax, a small reprojection error, near the scene; ENU metres,
float x/y/z, uchar RGB and ushort ``model``: the placed model a point belongs to, the ``model``
of ``cameras_enu.json``), ``sfm/cameras_enu.json`` (one entry per registered frame:
``frame`` (the frame's index, as ``frames_truth/poses.json`` numbers video frames), ``file``,
``t_s``, ``east_m``, ``north_m``, ``up_m``, ``R_world_from_camera`` (camera axes x right, y
down, z forward to ENU), ``inlier``), ``sfm/scale.json``, ``sfm/camera_refined.json`` (``CameraRefined``) and the picture
``figures/sfm_cloud.png``.

Where the sparse cloud is thin (``densify``: fewer than ``densify_below_points_per_frame`` points
per placed frame, or always), two-view stereo between neighbouring placed frames adds dense points
to ``points.ply`` (``densify``: rectified pairs, semi-global matching refined to sub-pixel, fused
on a grid where two pairs agree); dense multi-view stereo would need CUDA and is not used.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale
from uvrsab_gcs.camera_pose import pose_rotation
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, Stage, StageOutput
from uvrsab_gcs.velocity_track import integrated_track, log_velocity_enu

from . import align, selfcal
from .cloud_filter import PointFilter, dropped_note, filtered_points
from .reconstruct import (ColmapOptions, ImageInput, camera_poses, from_logged_poses, map_again, reconstruct,
                          transform_model)


@dataclass
class SfmSettings:
    max_image_px: int = setting(1280, "long side of the images given to SIFT (0: full size)", "px",
                                minimum=0, maximum=20000)
    max_features: int = setting(4096, "SIFT features per image", minimum=100, maximum=100000)
    matching: str = setting("auto", "auto (video: sequential, few photos: exhaustive), sequential or exhaustive",
                            choices=("auto", "sequential", "exhaustive"))
    sequential_overlap: int = setting(10, "neighbours matched per frame (sequential matching)", minimum=1, maximum=200)
    quadratic_overlap: bool = setting(True, "also match frames 2, 4, 8 ... apart (loops back along a pass)")
    # None: -1 for images up to 800 px on their long side, else 0 (at 960x540: 3x faster, scale 0.14 % vs 0.02 %)
    sift_first_octave: int | None = setting(None, "-1: SIFT also on the image upsampled 2x (3x slower), 0: not; "
                                            "auto: -1 up to 800 px long side, else 0", minimum=-1, maximum=0)
    intrinsics: str = setting("auto", "auto: refined in bundle adjustment from camera.json's nominal values, held "
                              "fixed when camera.json is calibrated; refine: always; fixed: never refined",
                              choices=("auto", "refine", "fixed"))
    selfcal_min_frames: int = setting(8, "self-calibration: fewest registered frames to keep a refined camera",
                                      minimum=3, maximum=10000)
    # 2 %: under half the nominal value's 5 %, so a refined focal length kept is the better one in expectation
    selfcal_max_focal_sigma_pct: float = setting(2.0, "self-calibration: a refined focal length less certain than "
                                                 "this (1 sigma) is not kept", "%", minimum=0.001, maximum=100.0)
    selfcal_max_instability_pct: float = setting(0.3, "self-calibration: a focal length that moves more than this "
                                                 "(or 3 sigma) when adjusted again from the nominal start is not kept",
                                                 "%", minimum=0.001, maximum=100.0)
    selfcal_min_view_spread_deg: float = setting(0.0, "self-calibration: a refined focal length is not kept (the "
                                                 "lens distortion still is) when the viewing directions spread less "
                                                 "than this and the camera moves across its view", "°",
                                                 minimum=0.0, maximum=90.0)
    # 4 px: the mapper's own outlier threshold (mapper.filter_max_reproj_error); a camera that moves
    # the edges by less did not make the first mapping drop them
    selfcal_remap_px: float = setting(4.0, "self-calibration: map the flight again with the refined camera when it "
                                      "moves the image edges by more than this from the nominal one (0: never)", "px",
                                      minimum=0.0, maximum=1000.0)
    nominal_focal_sigma_pct: float = setting(5.0, "1-sigma of camera.json's nominal focal length (a profile's lens, "
                                             "a video crop): widens the scale's uncertainty when it is kept", "%",
                                             minimum=0.0, maximum=100.0)
    tangential: str = setting("auto", "tangential distortion (p1, p2): auto (kept where it lowers the reprojection "
                              "error) or never", choices=("auto", "never"))
    mask_vegetation: bool = setting(True, "no features on masks/vegetation pixels")
    mask_dilate_px: int = setting(5, "the vegetation mask grown by this before features are masked", "px",
                                  minimum=0, maximum=200)
    min_frames: int = setting(5, "fewest frames in the dataset to attempt a reconstruction", minimum=3, maximum=10000)
    min_registered_frames: int = setting(5, "fewest frames the reconstruction must register", minimum=3,
                                         maximum=10000)
    min_registered_pct: float = setting(30.0, "share of the frames given that must register", "%",
                                        minimum=0.0, maximum=100.0)
    point_max_error_px: float = setting(2.0, "points kept in points.ply: mean reprojection error at most this",
                                        "px", minimum=0.1, maximum=50.0)
    point_min_track: int = setting(3, "points kept in points.ply: seen in at least this many images",
                                   minimum=2, maximum=1000)
    # 1.5 degrees: COLMAP's mapper's filter_min_tri_angle; at f = 1000 px a pixel of noise then
    # moves a point by 4 % of its depth, and below a degree it can land anywhere on its ray
    point_min_angle_deg: float = setting(1.5, "points kept in points.ply: the widest angle between the rays of "
                                         "their track (parallax) at least this", "°", minimum=0.0, maximum=90.0)
    # 20: a point twenty times further than the surveyed scene is outside it (its depth error,
    # growing with the square of the depth at a given baseline, is 400 times the scene's)
    point_max_depth_ratio: float = setting(20.0, "points kept in points.ply: their nearest observing camera at most "
                                           "this many times the model's median point depth away", "ratio",
                                           minimum=1.0, maximum=1e6)
    outlier_threshold_m: float = setting(2.0, "robust Sim3: a frame further than this (or 3 sigma) from its "
                                         "logged position is out", "m", minimum=0.01, maximum=1000.0)
    gps_sigma_m: float = setting(0.5, "horizontal GPS error per axis (white noise plus slow bias), 1 sigma", "m",
                                 minimum=0.001, maximum=100.0)
    gps_vertical_sigma_m: float = setting(1.0, "vertical GPS error, 1 sigma (when the heights are GPS altitudes)",
                                          "m", minimum=0.001, maximum=100.0)
    baro_sigma_m: float = setting(0.15, "barometric height error, 1 sigma", "m", minimum=0.001, maximum=100.0)
    velocity_sigma_m_s: float = setting(0.05, "GNSS velocity error per axis, 1 sigma (white)", "m/s",
                                        minimum=0.001, maximum=10.0)
    sync_sigma_s: float = setting(0.2, "video-to-log clock error, 1 sigma: a prior on the clock shift solved for",
                                  "s", minimum=0.001, maximum=60.0)
    centre_sigma_m: float = setting(0.02, "camera centre noise in the model, 1 sigma", "m",
                                    minimum=0.0001, maximum=10.0)
    max_log_gap_s: float = setting(1.0, "a velocity gap longer than this starts a new stretch of the track", "s",
                                   minimum=0.01, maximum=600.0)
    attitude_sigma_deg: float = setting(1.0, "camera up direction from the gimbal, 1 sigma", "°",
                                        minimum=0.01, maximum=45.0)
    reject_sigma: float = setting(5.0, "frames with residuals over this many sigmas are dropped", "sigma",
                                  minimum=1.0, maximum=100.0)
    max_extra_model_uncertainty_pct: float = setting(1.0, "a second, separate model is kept only when its scale "
                                                     "uncertainty is below this", "%", minimum=0.0, maximum=100.0)
    # the rest may be wrongly joined parts, each placed on its own
    min_inlier_share: float = setting(0.2, "share of a model's frames (and at least 10) that must agree with "
                                      "the log", "fraction", minimum=0.0, maximum=1.0)
    # auto: when the grown models leave under rebuild_below_share of the frames placed in agreement
    # with the log, or one was joined wrongly (split into parts), the model is built again on the
    # log's poses (``from_logged_poses``) and kept if it places more; always: that model in every
    # case; never
    rebuild_on_log: str = setting("auto", "build the model again on the log's poses: auto (when few frames "
                                  "agree with the log or one was joined wrongly), always (no incremental "
                                  "mapping then) or never",
                                  choices=("auto", "always", "never"))
    rebuild_below_share: float = setting(0.5, "auto rebuild when under this share of the frames agree with the log",
                                         "fraction", minimum=0.0, maximum=1.0)
    # two-view stereo between neighbouring placed frames (``densify``): auto when the sparse cloud
    # has fewer than densify_below_points_per_frame points per placed frame; always; never
    densify: str = setting("auto", "two-view stereo between neighbouring frames: auto (when the sparse cloud is "
                           "thin), always or never", choices=("auto", "always", "never"))
    densify_below_points_per_frame: float = setting(40.0, "auto densify: the sparse cloud has fewer points than "
                                                    "this per placed frame", "points/frame",
                                                    minimum=0.0, maximum=1e6)
    dense_baseline_ratio: float = setting(0.08, "stereo baseline over the scene's median depth", "ratio",
                                          minimum=0.001, maximum=1.0)
    dense_voxel_m: float = setting(0.05, "dense points fused on this grid, kept where two pairs agree", "m",
                                   minimum=0.001, maximum=5.0)
    num_threads: int = setting(-1, "threads for pycolmap (-1: every core)", minimum=-1, maximum=1024)
    seed: int = setting(0, "random seed (RANSAC, matching)", minimum=0, maximum=2**31 - 1)


class SfmStage(Stage):
    name = "sfm"
    description = "pycolmap reconstruction, robustly placed and scaled in ENU by the flight log"
    version = "9"  # 9: lens refined with a nominal focal length; 8: points without parallax dropped; 7: self-cal
    reads = ("frames", "frames.json", "poses.json", "camera.json")
    optional_reads = ("masks/vegetation", "telemetry.npz")
    writes = ("sfm/model", SfmCloud.FILE, SfmCameras.FILE, SfmScale.FILE, CameraRefined.FILE, "figures/sfm_cloud.png")
    modes = ("roof", "frontal", "in-between")
    libraries = ("pycolmap", "scipy", "opencv-python-headless")
    Settings = SfmSettings

    def run(self, ctx) -> StageOutput:
        s: SfmSettings = ctx.settings
        ds = ctx.dataset
        frames = ds.frames()
        check_inputs(frames, s)
        inp = read_inputs(ds, frames, s)
        images = [ImageInput(f"{i:05d}.jpg", load=inp.loader(f)) for i, f in enumerate(frames)]
        refine = refines_intrinsics(s, inp.calibrated)
        opt = ColmapOptions(max_image_px=s.max_image_px, max_features=s.max_features, matching=s.matching,
                            sequential_overlap=s.sequential_overlap, quadratic_overlap=s.quadratic_overlap,
                            sift_first_octave=s.sift_first_octave,
                            mask_dilate_px=s.mask_dilate_px, num_threads=s.num_threads, seed=s.seed,
                            incremental=s.rebuild_on_log != "always")
        with tempfile.TemporaryDirectory(prefix="uvrsab-sfm-") as work:
            timings: dict = {}
            models, factor = reconstruct(work, images, inp.K, inp.distortion, inp.size, opt,
                                         lambda f, m="": ctx.progress(0.8 * f, m), timings)
            if not models and opt.incremental:
                raise ValueError(f"SfM registered no images out of {len(frames)} frames; try a higher ingest "
                                 "--fps, sfm.max_features=8192 or sfm.max_image_px=0")
            ctx.progress(0.82, "aligning to the log")
            placed, notes = place_or_rebuild(Path(work), models, frames, s, inp.vertical_ref, inp.table,
                                             lambda: ctx.progress(0.84, "rebuilding on the log's poses"))
            if refine:
                ctx.progress(0.86, "self-calibration")
            cal, placed, notes = calibrate_placed(placed, notes, frames, inp, factor, s, refine, timings)
            if refine and cal.source == "refined":
                cal, placed, notes = remap_refined(Path(work), (cal, placed, notes), frames, inp, factor, s, opt,
                                                   timings, lambda: ctx.progress(0.87, "mapping again"))
            inp = dataclasses.replace(inp, K=cal.K, distortion=list(cal.distortion))
            cloud, cameras, dropped = placed_cloud(placed, s)
            notes.append(dropped_note(dropped, len(cloud), point_filter(s)))
            transform_model(placed[0].rec, placed[0].fused.scale, placed[0].fused.R, placed[0].fused.t)
            n_sparse = len(cloud)
            if wants_dense(s, n_sparse, len(cameras)):
                ctx.progress(0.9, "densifying")
                cloud, note = densify_cloud(inp, frames, cameras, cloud, s)
                notes.append(note)
            scale = SfmScale(**with_focal_uncertainty(scale_record(placed, frames, len(models)), cal),
                             timings_s=timings)
            ctx.progress(0.95, "writing")
            with ds.writing("sfm/model", folder=True, by=self.name) as folder:
                placed[0].rec.write(str(folder))
        cloud.save(ds, by=self.name)
        SfmCameras.from_records(cameras).save(ds, by=self.name)
        scale.save(ds, by=self.name)
        refined = camera_record(cal, inp.nominal, inp.size)
        refined.save(ds, by=self.name)
        picture = ds.write_picture(self.name, "sfm_cloud.png", top_view(cloud.points, cloud.rgb, cameras))
        if len(cameras) < len(frames):
            notes.append(f"{len(frames) - len(cameras)} of {len(frames)} frames are not in the placed models")
        if scale.rejected_frames:
            notes.append(f"{len(scale.rejected_frames)} registered frames rejected as outliers against the log")
        figures = sfm_figures(len(frames), len(cameras), len(placed), len(cloud), n_sparse, scale)
        figures.update(dropped_figures(dropped))
        figures.update(camera_figures(refined))
        return StageOutput(figures=figures, pictures=[picture], notes=notes)


def sfm_figures(n_frames: int, n_reg: int, n_models: int, n_points: int, n_sparse: int, scale: SfmScale) -> dict:
    return {
        "registered_frames": Figure(n_reg, "frames", f"frames registered by SfM and placed in ENU, of {n_frames}"),
        "inlier_frames": Figure(len(scale.inlier_frames), "frames", "registered frames that agree with the log"),
        "models": Figure(n_models, "models", "separate SfM models placed by the log (largest: sfm/model)"),
        "points": Figure(int(n_points), "points", f"points in {SfmCloud.FILE} (sparse and dense)"),
        "dense_points": Figure(int(n_points - n_sparse), "points",
                               "of those, from two-view stereo (sfm.densify; 0: the sparse cloud only)"),
        "scale_residual_m": Figure(round(scale.residual_m, 4), "m",
                                   "RMS of the inlier camera centres against the logged positions"),
        "scale_uncertainty_pct": Figure(round(scale.scale_uncertainty_pct, 4), "%",
                                        "1-sigma uncertainty of the metric scale (the worst placed model)"),
        "scale_sources": Figure(", ".join(scale.scale_sources), "", "measurements that fixed the scale and pose"),
    }


def dropped_figures(dropped: dict[str, int]) -> dict:
    """How many triangulated points the sparse cloud's filter dropped, in all and per reason."""
    what = {"reprojection_error": "mean reprojection error over sfm.point_max_error_px",
            "short_track": "seen in fewer than sfm.point_min_track images",
            "small_triangulation_angle": "rays of the track within sfm.point_min_angle_deg of each other",
            "far_from_cameras": "further from the cameras than sfm.point_max_depth_ratio x the median depth"}
    out = {"points_dropped": Figure(int(sum(dropped.values())), "points",
                                    f"triangulated points not written to {SfmCloud.FILE} (not measurements)")}
    for reason, n in dropped.items():
        out[f"points_dropped_{reason}"] = Figure(int(n), "points", f"of those: {what[reason]}")
    return out


@dataclass
class SfmInputs:
    """What the stage reads from the dataset besides the frames: the camera (``K`` and
    ``distortion`` of the frames as written: the nominal ones, then the ones self-calibration
    settled on), the frames' pixels and vegetation masks (``loader``), the log's vertical
    reference and telemetry table."""
    K: np.ndarray
    size: tuple
    distortion: list  # (k1, k2, p1, p2, k3); zeros when ingest undistorted the frames
    undistorted: bool  # ingest undistorted the frames (camera.json's lens distortion is then not theirs)
    loader: Callable  # frame -> () -> (image, vegetation mask or None)
    vertical_ref: str | None
    table: object
    calibrated: bool = False  # camera.json is a calibration: held fixed
    nominal: selfcal.Nominal | None = None  # camera.json's camera (K, distortion) at the frames' size
    focal_sigma_pct: float | None = None  # a calibration's own 1-sigma of the focal length


def read_inputs(ds, frames, s: SfmSettings) -> SfmInputs:
    cam, K, size = ds.camera(nominal=True)  # the sfm stage starts from camera.json, never its own output
    use_masks = s.mask_vegetation and ds.has("masks/vegetation")

    def loader(f):
        return lambda: (ds.frame_image(f), ds.read_mask("vegetation", f)
                        if use_masks and ds.has_mask("vegetation", f) else None)

    return SfmInputs(K, size, list(cam.distortion), bool(ds.read_json("camera.json").get("undistorted")), loader,
                     ds.read_json("poses.json").get("vertical_reference"),
                     ds.telemetry() if ds.has("telemetry.npz") else None, calibrated=bool(cam.calibrated),
                     nominal=selfcal.Nominal(np.asarray(K, float), tuple(cam.distortion)),
                     focal_sigma_pct=calibration_focal_sigma_pct(cam))


def calibration_focal_sigma_pct(cam) -> float | None:
    """A calibrated camera file's 1-sigma of the focal length (``calibration.sigma.fx``), in %."""
    sigma = ((cam.calibration or {}).get("sigma") or {}).get("fx")
    if not cam.calibrated or not sigma:
        return None
    return 100.0 * float(sigma) / cam.focal_px("photo")


def refines_intrinsics(s: SfmSettings, calibrated: bool) -> bool:
    if s.intrinsics not in ("auto", "refine", "fixed"):
        raise ValueError(f"sfm.intrinsics must be auto, refine or fixed, not {s.intrinsics!r}")
    return s.intrinsics == "refine" or (s.intrinsics == "auto" and not calibrated)


def fixed_camera(inp: SfmInputs, s: SfmSettings) -> selfcal.SelfCalResult:
    """camera.json's camera held fixed: a calibration, or sfm.intrinsics=fixed."""
    source = "calibrated" if inp.calibrated else "nominal"
    sigma_pct = inp.focal_sigma_pct if inp.calibrated else s.nominal_focal_sigma_pct
    f = 0.5 * float(inp.K[0, 0] + inp.K[1, 1])
    why = ("camera.json is calibrated: its intrinsics held fixed" if inp.calibrated
           else "sfm.intrinsics=fixed: camera.json's nominal intrinsics held fixed")
    notes = [] if inp.calibrated else [f"{why}; the scale's uncertainty counts the nominal focal length's assumed "
                                       f"{s.nominal_focal_sigma_pct:g} % 1-sigma"]
    return selfcal.SelfCalResult(source, np.asarray(inp.K, float), tuple((list(inp.distortion) + [0.0] * 5)[:5]),
                                 None if sigma_pct is None else f * sigma_pct / 100.0, "fixed", None, {"why": why},
                                 notes)


def calibrate_placed(placed: list["PlacedModel"], notes: list[str], frames, inp: SfmInputs, factor: float,
                     s: SfmSettings, refine: bool, timings: dict, from_mapped: bool = False):
    """The camera the placed models end with, the placements and the notes: camera.json's held
    fixed (``refine`` false), or self-calibrated on the largest model's frames that agree with the
    log (``selfcal.self_calibrate``) and, when kept, every model placed again with it. A refinement
    whose models no longer place is not kept."""
    import time

    if not refine:
        cal = fixed_camera(inp, s)
        return cal, placed, cal.notes + notes
    t0 = time.perf_counter()
    opts = selfcal.SelfCalOptions(min_frames=s.selfcal_min_frames, max_focal_sigma_pct=s.selfcal_max_focal_sigma_pct,
                                  max_focal_instability_pct=s.selfcal_max_instability_pct,
                                  nominal_focal_sigma_pct=s.nominal_focal_sigma_pct, tangential=s.tangential,
                                  min_view_spread_deg=s.selfcal_min_view_spread_deg)
    recs = list({id(p.rec): p.rec for p in placed}.values())  # largest (placed[0]'s) first
    main, inliers = placed[0].rec, placed[0].inlier_images
    # refined on a copy of the largest model that holds only its frames in agreement with the log
    work = selfcal.copy_reconstruction(main)
    ids = [i for i, im in work.images.items() if im.has_pose and im.name in inliers]
    selfcal.keep_only_images(work, ids)
    refined = [work]
    cal = selfcal.self_calibrate(refined, inp.nominal, factor, opts, image_ids=ids, from_mapped=from_mapped)
    if cal.source == "refined":
        camera = refined[0].cameras[next(iter(refined[0].cameras))]
        adjusted = [selfcal.copy_reconstruction(r) for r in recs]
        for rec in adjusted:  # every model, all its frames, with the refined camera
            selfcal.adopt_camera(rec, camera.model_name, camera.params)
        try:
            again, again_notes = place_models(adjusted, frames, s, inp.vertical_ref, inp.table)
        except ValueError as exc:
            reason = f"the models with the refined camera could not be placed by the log ({exc})"
            cal = selfcal.fall_back([None], None, inp.nominal, reason, cal.checks, opts)
        else:
            timings["self_calibration"] = round(time.perf_counter() - t0, 3)
            kept = [n for n in notes if "log's poses" in n and n not in again_notes]  # how the model was built
            return cal, again, cal.notes + kept + again_notes
    timings["self_calibration"] = round(time.perf_counter() - t0, 3)
    return cal, placed, cal.notes + notes


def edge_shift_px(cal: selfcal.SelfCalResult, nominal: selfcal.Nominal, size) -> float:
    """How far the refined camera moves the image's corners and edge midpoints from where the
    nominal camera puts the same rays, in pixels of the frames (the larger of the two)."""
    w, h = size
    pts = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [w / 2, 0], [0, h / 2], [w - 1, h / 2],
                    [w / 2, h - 1]], np.float64)
    rays = cv2.undistortPoints(pts.reshape(-1, 1, 2), np.asarray(nominal.K, float),
                               np.asarray((list(nominal.distortion) + [0.0] * 5)[:5], float))
    ray3 = np.concatenate([rays.reshape(-1, 2), np.ones((len(pts), 1))], axis=1)
    moved, _ = cv2.projectPoints(ray3, np.zeros(3), np.zeros(3), np.asarray(cal.K, float),
                                 np.asarray((list(cal.distortion) + [0.0] * 5)[:5], float))
    return float(np.linalg.norm(moved.reshape(-1, 2) - pts, axis=1).max())


def remap_refined(work: Path, first, frames, inp: SfmInputs, factor: float, s: SfmSettings, opt: ColmapOptions,
                  timings: dict, on_remap=lambda: None):
    """After a kept self-calibration that moves the image edges by more than ``selfcal_remap_px``:
    the incremental mapping again with the refined camera held fixed (``map_again``; the first
    mapping, with the nominal camera, dropped the observations towards the edges and split the
    flight), placed and self-calibrated again from that camera. Kept when it places at least as
    many frames in agreement with the log and its calibration is kept; else the first result."""
    import time

    cal, placed, notes = first
    shift = edge_shift_px(cal, inp.nominal, inp.size)
    if s.selfcal_remap_px <= 0 or shift <= s.selfcal_remap_px:
        return first
    on_remap()
    t0 = time.perf_counter()
    camera = placed[0].rec.cameras[next(iter(placed[0].rec.cameras))]
    try:
        models = map_again(work, camera.model_name, list(camera.params), opt)
        again, again_notes = place_or_rebuild(work, models, frames, s, inp.vertical_ref, inp.table)
        cal2, again, again_notes = calibrate_placed(again, again_notes, frames, inp, factor, s, True, timings,
                                                    from_mapped=True)
    except ValueError as exc:
        cal2, again_notes = None, [str(exc)]
    timings["mapping_again"] = round(time.perf_counter() - t0, 3)
    if cal2 is None or cal2.source != "refined" or _agreeing(again) < _agreeing(placed):
        why = (again_notes[-1] if cal2 is None else cal2.degenerate_reason if cal2.source != "refined"
               else f"it placed {_agreeing(again)} frames in agreement with the log, the first {_agreeing(placed)}")
        return cal, placed, notes + [f"mapped again with the refined camera (it moves the image edges by "
                                     f"{shift:.1f} px): not kept ({why})"]
    return cal2, again, again_notes + [f"mapped again with the refined camera (it moves the image edges by "
                                       f"{shift:.1f} px from the nominal one): {_agreeing(again)} frames agree "
                                       f"with the log (first mapping: {_agreeing(placed)})"]


def camera_record(cal: selfcal.SelfCalResult, nominal: selfcal.Nominal, size) -> CameraRefined:
    f_nom = 0.5 * float(nominal.K[0, 0] + nominal.K[1, 1])
    k1, k2, p1, p2, _ = cal.distortion
    return CameraRefined(
        focal_px=round(cal.focal_px, 4), fx_px=round(float(cal.K[0, 0]), 4), fy_px=round(float(cal.K[1, 1]), 4),
        cx_px=round(float(cal.K[0, 2]), 4), cy_px=round(float(cal.K[1, 2]), 4), k1=float(k1), k2=float(k2),
        p1=float(p1), p2=float(p2), frame_width_px=int(size[0]), frame_height_px=int(size[1]),
        nominal_focal_px=round(f_nom, 4), nominal_cx_px=float(nominal.K[0, 2]), nominal_cy_px=float(nominal.K[1, 2]),
        nominal_distortion=[float(x) for x in nominal.distortion],
        focal_change_pct=round(100.0 * (cal.focal_px / f_nom - 1.0), 4),
        focal_sigma_px=None if cal.focal_sigma_px is None or not math.isfinite(cal.focal_sigma_px)
        else round(float(cal.focal_sigma_px), 4),
        intrinsics_source=cal.source, degenerate_reason=cal.degenerate_reason, camera_model=cal.camera_model,
        checks=cal.checks)


def with_focal_uncertainty(record: dict, cal: selfcal.SelfCalResult) -> dict:
    """The scale record with each model's 1-sigma widened (in quadrature) by the focal length's
    relative 1-sigma: a focal length off by 1 % scales the lengths measured across the view (or
    the depths) by up to 1 %, whatever fixed the scale of the camera track."""
    sig = cal.focal_sigma_px
    pct = 100.0 * sig / cal.focal_px if sig is not None and math.isfinite(sig) else 0.0
    for m in record["models"]:
        m["scale_uncertainty_without_focal_pct"] = m["scale_uncertainty_pct"]
        m["focal_uncertainty_pct"] = pct
        m["scale_uncertainty_pct"] = math.hypot(m["scale_uncertainty_pct"], pct)
    record["scale_uncertainty_pct"] = max(m["scale_uncertainty_pct"] for m in record["models"])
    return record


def camera_figures(cam: CameraRefined) -> dict:
    measured = cam.intrinsics_source == "refined"
    prov = "measured" if measured else "assumed"
    src = {"refined": "bundle adjustment of this flight's images, from camera.json's nominal values",
           "calibrated": "camera.json (a calibration), held fixed",
           "nominal": "camera.json's nominal values" + (f" (not refined: {cam.degenerate_reason})"
                                                         if cam.degenerate_reason else "")}[cam.intrinsics_source]
    sigma = f" +- {cam.focal_sigma_px:.2f} px (1 sigma)" if cam.focal_sigma_px is not None else ""
    held = (cam.checks or {}).get("distortion_only") or {}
    f_prov, f_src = (("assumed", "camera.json's nominal value, held (not determined by this flight: "
                      f"{held.get('focal_not_kept')}); the lens distortion refined with it")
                     if measured and held.get("kept") else (prov, src))
    return {
        "focal_px": Figure(cam.focal_px, "px", f"focal length at the frames' {cam.frame_width_px} px width{sigma}",
                           f_prov, f_src),
        "focal_change_pct": Figure(cam.focal_change_pct, "%", "focal length used against camera.json's nominal "
                                   f"{cam.nominal_focal_px:.1f} px", f_prov, f_src),
        "k1": Figure(round(cam.k1, 6), "", "radial distortion k1 (OpenCV, normalised coordinates)", prov, src),
        "k2": Figure(round(cam.k2, 6), "", "radial distortion k2 (OpenCV, normalised coordinates)", prov, src),
        "intrinsics_source": Figure(cam.intrinsics_source, "", "where the camera's intrinsics came from: refined "
                                    "(from this flight), calibrated (camera.json's calibration) or nominal "
                                    "(camera.json's, not refined)", prov, src),
    }


def point_filter(s: SfmSettings) -> PointFilter:
    return PointFilter(max_error_px=s.point_max_error_px, min_track=s.point_min_track,
                       min_angle_deg=s.point_min_angle_deg, max_depth_ratio=s.point_max_depth_ratio)


def placed_cloud(placed: list["PlacedModel"], s: SfmSettings) -> tuple[SfmCloud, list[dict], dict[str, int]]:
    """Every placed part's points that are measurements (``cloud_filter``) in ENU (before the
    written model is transformed) with their model ids, one camera placement per frame in flight
    order, and how many points were dropped for each reason (summed over the parts)."""
    xyz, rgb, model_ids, cameras = [], [], [], []
    dropped: dict[str, int] = {}
    for p in placed:
        x, c, why = filtered_points(p.rec, point_filter(s), p.inlier_images)
        dropped = {r: dropped.get(r, 0) + n for r, n in why.items()}
        xyz.append(align.apply(p.fused.scale, p.fused.R, p.fused.t, x) if len(x) else x)
        rgb.append(c)
        model_ids.append(np.full(len(x), p.model, np.uint16))
        cameras += cameras_enu(p.frames, p.centres, p.R_cams, p.fused, p.model)
    cameras = merge_placements(cameras)  # one placement per frame (models may share frames)
    cameras.sort(key=lambda c: (c["t_s"] if c["t_s"] is not None else 0.0, c["frame"]))
    return SfmCloud(np.vstack(xyz), np.vstack(rgb), np.concatenate(model_ids)), cameras, dropped


@dataclass
class PlacedModel:
    """A reconstruction, or a consistent part of one, placed in ENU by the log."""
    model: int  # the id written with its cameras and points
    rec: object
    frames: list  # the registered dataset frames, in model order
    centres: np.ndarray
    R_cams: np.ndarray
    fused: align.FusedFit
    names: list[str]  # the reconstruction's image names of ``frames``
    part_of: int | None = None  # the reconstruction this part was split from

    @property
    def inlier_images(self) -> set[str]:
        return {n for n, ok in zip(self.names, self.fused.inliers) if ok}


def place_models(models, frames, s: SfmSettings, vertical_ref, table) -> tuple[list[PlacedModel], list[str]]:
    """Each model with enough frames placed in ENU by the log on its own (the largest must be;
    a smaller one is kept only when its scale is known to ``max_extra_model_uncertainty_pct``)."""
    if not models:
        raise ValueError(f"SfM registered no images out of {len(frames)} frames; try a higher ingest "
                         "--fps, sfm.max_features=8192 or sfm.max_image_px=0")
    placed, notes = [], []
    for k, rec in enumerate(models):
        poses = camera_poses(rec)
        order = [i for i in range(len(frames)) if f"{i:05d}.jpg" in poses]
        if k == 0:
            check_registered(len(order), len(frames), s, pct=False)
        elif len(order) < s.min_registered_frames:
            notes.append(f"model {k} ({len(order)} frames) left out: too small")
            continue
        centres = np.array([poses[f"{i:05d}.jpg"][0] for i in order])
        R_cams = np.array([poses[f"{i:05d}.jpg"][1] for i in order])
        reg = [frames[i] for i in order]
        try:
            fused = place_in_enu(centres, R_cams, log_measurements(reg, s, vertical_ref, table), s,
                                 s.min_inlier_share)
        except ValueError as exc:
            if k == 0:
                raise
            notes.append(f"model {k} ({len(order)} frames) left out: {exc}")
            continue
        if k > 0 and 100 * fused.scale_sigma_rel > s.max_extra_model_uncertainty_pct:
            notes.append(f"model {k} ({len(order)} frames) left out: scale uncertainty "
                         f"{100 * fused.scale_sigma_rel:.2f} % over {s.max_extra_model_uncertainty_pct:g} %")
            continue
        names = [f"{i:05d}.jpg" for i in order]
        placed.append(PlacedModel(k, rec, reg, centres, R_cams, fused, names))
        for _ in range(3):  # a model joined wrongly three times has four parts
            parts = sum(q.part_of is not None for q in placed)
            split = split_off_rejected(placed[-1], s, vertical_ref, table, len(models) + parts, notes)
            if not split:
                break
            placed += split
    check_registered(len({fr.file for p in placed if p.part_of is None for fr in p.frames}), len(frames), s)
    return placed, notes


def _agreeing(placed: list[PlacedModel]) -> int:
    """Frames some placement puts in agreement with the log, each once (models may share frames)."""
    return len({fr.file for p in placed for fr, ok in zip(p.frames, p.fused.inliers) if ok})


def place_or_rebuild(work: Path, models, frames, s: SfmSettings, vertical_ref, table,
                     on_rebuild=lambda: None) -> tuple[list[PlacedModel], list[str]]:
    """``place_models`` on the grown models; where they leave most frames disagreeing with the log,
    one was joined wrongly, or none could be placed: the model built on the log's poses instead,
    when it places more."""
    if s.rebuild_on_log not in ("auto", "always", "never"):
        raise ValueError(f"sfm.rebuild_on_log must be auto, always or never, not {s.rebuild_on_log!r}")
    placed, notes, failure = [], [], None
    if s.rebuild_on_log == "always" and not models:  # no incremental mapping was run: straight to the log's poses
        on_rebuild()
        rebuilt, notes = log_model(work, frames, s, vertical_ref, table)
        return rebuilt, notes + ["sfm.rebuild_on_log=always (no incremental mapping): the model was built on the log's "
                                 f"poses (triangulated, then adjusted with the positions as priors): "
                                 f"{_agreeing(rebuilt)} frames agree"]
    try:
        placed, notes = place_models(models, frames, s, vertical_ref, table)
    except ValueError as exc:
        failure = exc
    grown = _agreeing(placed)
    joined_wrongly = any(p.part_of is not None for p in placed)  # a model split into parts placed apart
    if s.rebuild_on_log == "never" or (s.rebuild_on_log == "auto" and not joined_wrongly
                                       and grown >= s.rebuild_below_share * len(frames)):
        if failure is not None:
            raise failure
        return placed, notes
    on_rebuild()
    try:
        rebuilt, rebuilt_notes = log_model(work, frames, s, vertical_ref, table)
    except (ValueError, RuntimeError) as exc:
        if failure is not None:
            raise ValueError(f"{failure}; built on the log's poses instead: {exc}") from None
        return placed, notes + [f"building the model on the log's poses failed ({exc}): the grown models are kept"]
    if s.rebuild_on_log == "auto" and _agreeing(rebuilt) <= grown:
        return placed, notes + [f"a model built on the log's poses placed no more frames ({_agreeing(rebuilt)})"]
    why = (f"failed ({failure})" if failure is not None else
           f"placed {grown} of {len(frames)} frames in agreement with the log"
           + (" (one was joined wrongly and split)" if joined_wrongly else ""))
    return rebuilt, rebuilt_notes + [f"the grown models {why}; the model was built on the log's poses instead "
                                     f"(triangulated, then adjusted with the positions as priors): "
                                     f"{_agreeing(rebuilt)} frames agree"]


def log_model(work: Path, frames, s: SfmSettings, vertical_ref, table) -> tuple[list[PlacedModel], list[str]]:
    """The model built on the log's poses (``from_logged_poses``), placed by the log."""
    poses = {f"{i:05d}.jpg": (np.asarray(f.pose.enu_m, float), pose_rotation(f.pose))
             for i, f in enumerate(frames) if f.pose is not None and f.pose.enu_m is not None}
    rec = from_logged_poses(work, poses, (s.gps_sigma_m, s.gps_sigma_m, s.gps_vertical_sigma_m))
    return place_models([rec], frames, s, vertical_ref, table)


def split_off_rejected(p: PlacedModel, s: SfmSettings, vertical_ref, table, new_id: int,
                       notes: list[str]) -> list[PlacedModel]:
    """The frames of a model that the log rejects, placed on their own when they agree among
    themselves: a model joined wrongly (a repetitive facade matched one window bay off) is two
    consistent parts with different placements, and each part's points are kept with it."""
    out = np.flatnonzero(~p.fused.inliers)
    if len(out) < max(s.min_registered_frames, 10):
        return []
    reg = [p.frames[i] for i in out]
    try:
        fused = place_in_enu(p.centres[out], p.R_cams[out], log_measurements(reg, s, vertical_ref, table), s,
                             s.min_inlier_share)
    except ValueError as exc:
        notes.append(f"model {p.model}: {len(out)} rejected frames do not place on their own either ({exc})")
        return []
    if 100 * fused.scale_sigma_rel > s.max_extra_model_uncertainty_pct:
        notes.append(f"model {p.model}: {len(out)} rejected frames placed on their own have a scale uncertainty "
                     f"of {100 * fused.scale_sigma_rel:.2f} %: left out")
        return []
    part = PlacedModel(new_id, p.rec, reg, p.centres[out], p.R_cams[out], fused, [p.names[i] for i in out],
                       p.model if p.part_of is None else p.part_of)
    notes.append(f"model {p.model}: {int(fused.inliers.sum())} of its {len(out)} rejected frames agree among "
                 f"themselves and are placed on their own as model {new_id} (the model joined two parts wrongly)")
    return [part]


# ---------------------------------------------------------------------------------------------
# checks (a failed check is a recorded failure with what to try)


def check_inputs(frames, s: SfmSettings) -> None:
    if len(frames) < s.min_frames:
        raise ValueError(f"only {len(frames)} frames in the dataset (sfm needs {s.min_frames}); ingest the video "
                         "with a higher --fps (2 to 3 frames/s for SfM)")
    with_pos = sum(1 for f in frames if f.pose is not None and f.pose.enu_m is not None)
    if with_pos < 3:
        raise ValueError(f"only {with_pos} of {len(frames)} frames have a logged position: the log does not cover "
                         "the video or has no GPS; check the log and the sync (ingest --offset-s)")


def check_registered(n_reg: int, n_frames: int, s: SfmSettings, pct: bool = True) -> None:
    need = max(s.min_registered_frames, math.ceil(s.min_registered_pct / 100.0 * n_frames) if pct else 0)
    if n_reg < need:
        raise ValueError(f"SfM registered only {n_reg} of {n_frames} frames (needs {need}); try a higher ingest "
                         "--fps, sfm.max_features=8192, sfm.max_image_px=0 or sfm.sequential_overlap=20")


# ---------------------------------------------------------------------------------------------
# the log's measurements and the fusion


def log_measurements(frames, s: SfmSettings, vertical_reference: str | None, table) -> align.Measurements:
    """Positions, the integrated velocity track and camera up directions from the log for the
    registered frames."""
    n = len(frames)
    enu = np.full((n, 3), np.nan)
    for k, f in enumerate(frames):
        p = f.pose.enu_m if f.pose is not None else None
        if p is not None:
            enu[k] = p
    # ingest says where up_m came from; a dataset made otherwise has barometric heights when
    # every pose carries a relative altitude
    if vertical_reference:
        baro = vertical_reference.startswith("alt_rel_m")
    else:
        baro = all(f.pose is not None and f.pose.alt_rel_m is not None for f in frames)
    sigma = np.tile([s.gps_sigma_m, s.gps_sigma_m, s.baro_sigma_m if baro else s.gps_vertical_sigma_m], (n, 1))
    sources = ["gps", "barometer" if baro else "gps_altitude"]
    m = align.Measurements(enu_m=enu, sigma_enu_m=sigma, sources=sources)
    _add_velocity(m, frames, s, table)
    _add_gravity(m, frames, s)
    return m


def _add_velocity(m: align.Measurements, frames, s: SfmSettings, table) -> None:
    """The GNSS velocity integrated to each frame's log time (all three axes needed)."""
    vel = log_velocity_enu(table)
    if vel is None:
        return
    t = np.array([f.t_s if f.t_s is not None else np.nan for f in frames], float)
    track, seg = integrated_track(table.t_s, vel, t, s.max_log_gap_s)
    if (seg >= 0).sum() < 3:
        return
    tel_dt = float(np.median(np.diff(table.t_s))) if len(table) > 1 else 0.1
    sigma = np.full(len(frames), np.inf)
    for g in np.unique(seg[seg >= 0]):
        idx = np.flatnonzero(seg == g)
        span_s = float(t[idx].max() - t[idx].min())
        # white velocity noise integrates to a random walk: about half the stretch's spread about its
        # middle (the fit's weights and outlier test; the scale's uncertainty counts the walk itself, below)
        sigma[idx] = np.sqrt(s.centre_sigma_m ** 2 + s.velocity_sigma_m_s ** 2 * max(tel_dt, 1e-3) * span_s / 4)
    ok_v = np.isfinite(vel).all(axis=1)
    v_at = np.column_stack([np.interp(np.nan_to_num(t), table.t_s[ok_v], vel[ok_v, k]) for k in range(3)])
    m.track_m, m.track_segment, m.sigma_track_m = track, seg, sigma
    # the scale's uncertainty counts the track's error as a random walk, correlated from frame to frame
    m.track_t_s, m.track_walk_m2_s, m.track_white_m = t, s.velocity_sigma_m_s ** 2 * max(tel_dt, 1e-3), s.centre_sigma_m
    m.vel_m_s, m.sigma_shift_s = v_at, s.sync_sigma_s
    m.sources.append("gnss_velocity")


def _add_gravity(m: align.Measurements, frames, s: SfmSettings) -> None:
    up = np.full((len(frames), 3), np.nan)
    for k, f in enumerate(frames):
        p = f.pose
        if p is not None and p.gimbal_pitch_deg is not None:
            up[k] = align.up_in_camera(p.gimbal_pitch_deg, 0.0)  # a stabilised gimbal holds the roll level
    if np.isfinite(up).all(axis=1).sum() >= 2:
        m.up_cam, m.sigma_up_rad = up, math.radians(s.attitude_sigma_deg)
        m.sources.append("attitude_gravity")


def place_in_enu(centres, R_cams, meas: align.Measurements, s: SfmSettings, min_share: float = 0.5) -> align.FusedFit:
    ok = np.isfinite(meas.enu_m).all(axis=1)
    if ok.sum() < 3:
        raise ValueError(f"only {int(ok.sum())} registered frames have a logged position (3 needed); check that "
                         "the log covers the video (ingest --offset-s)")
    # a frame is out when further off than the setting, or than 3 sigma of the logged position's noise
    sig = np.sqrt(np.nanmean(np.sum(meas.sigma_enu_m[ok] ** 2, axis=1)))
    threshold_m = max(s.outlier_threshold_m, 3.0 * float(sig))
    robust = align.robust_sim3(centres[ok], meas.enu_m[ok], threshold_m, seed=s.seed)
    inl = np.zeros(len(centres), bool)
    inl[np.flatnonzero(ok)[robust.inliers]] = True
    n_ok = int(ok.sum())
    if inl.sum() < (max(3, 0.5 * n_ok) if n_ok < 20 else max(10, min_share * n_ok)):
        raise ValueError(f"only {int(inl.sum())} of {int(ok.sum())} registered frames lie within "
                         f"{threshold_m:.2g} m of their logged positions: the model and the log disagree "
                         "(check the sync, or raise sfm.outlier_threshold_m for a poor GPS)")
    fit = align.RobustFit(robust.scale, robust.R, robust.t, inl, np.full(len(centres), np.nan))
    if meas.up_cam is None and align.track_linearity(centres[inl]) < 0.02:
        raise ValueError("the camera centres lie on a straight line and the log has no gimbal attitude: the "
                         "rotation about the track is free; fly altitude steps or log the gimbal")
    fused = align.fuse_sim3(centres, R_cams, meas, fit, reject_sigma=s.reject_sigma)
    for i in np.flatnonzero(~ok):
        fused.rejected_reasons[int(i)] = "no logged position at this frame's time"
    if not math.isfinite(fused.scale_sigma_rel):
        raise ValueError("the scale is not determined by the log (degenerate geometry)")
    return fused


# ---------------------------------------------------------------------------------------------
# artefacts


def wants_dense(s: SfmSettings, n_points: int, n_cameras: int) -> bool:
    if s.densify not in ("auto", "always", "never"):
        raise ValueError(f"sfm.densify must be auto, always or never, not {s.densify!r}")
    thin = n_points < s.densify_below_points_per_frame * max(n_cameras, 1)
    return s.densify == "always" or (s.densify == "auto" and thin)


def densify_cloud(inp: SfmInputs, frames, cameras: list[dict], sparse: SfmCloud,
                  s: SfmSettings) -> tuple[SfmCloud, str]:
    """Two-view stereo (``densify``) over the placed frames that agree with the log, in flight
    order: the sparse cloud with the dense points added, and a note saying how many."""
    from .densify import DenseOptions, View, dense_cloud

    by_file = {f.file: f for f in frames}
    dist = tuple(inp.distortion)
    views = [View(c["frame"], c["model"], np.array([c["east_m"], c["north_m"], c["up_m"]]),
                  np.array(c["R_world_from_camera"]), inp.K, inp.loader(by_file[c["file"]]), dist)
             for c in cameras if c["inlier"] and c["file"] in by_file]
    opts = DenseOptions(baseline_ratio=s.dense_baseline_ratio, voxel_m=s.dense_voxel_m)
    dxyz, drgb, dids, pairs = dense_cloud(views, sparse.points, tuple(inp.size), opts)
    cloud = SfmCloud(np.vstack([sparse.points, dxyz]), np.vstack([sparse.rgb, drgb]),
                     np.concatenate([sparse.model, dids]))
    return cloud, (f"densified: {len(dxyz)} points from {pairs} stereo pairs of neighbouring frames "
                   f"(the sparse cloud had {len(sparse) / max(len(cameras), 1):.0f} points per frame)")


def cameras_enu(frames, centres, R_cams, fused: align.FusedFit, model: int = 0) -> list[dict]:
    C = align.apply(fused.scale, fused.R, fused.t, centres)
    out = []
    for k, f in enumerate(frames):
        R = fused.R @ R_cams[k]
        out.append({"frame": f.index, "file": f.file, "t_s": f.t_s, "east_m": float(C[k, 0]),
                    "north_m": float(C[k, 1]), "up_m": float(C[k, 2]),
                    "R_world_from_camera": np.round(R, 9).tolist(), "inlier": bool(fused.inliers[k]), "model": model})
    return out


def merge_placements(cameras: list[dict]) -> list[dict]:
    """One placement per frame. Separate SfM models can register the same frame, and a split-off
    part holds frames its model was rejected on: a frame's placement is the last one that agrees
    with the log, else the last one (so a frame counts once, and ``inlier`` says whether any
    placement of it agrees with the log)."""
    out: dict = {}
    for c in cameras:
        if c["frame"] not in out or c["inlier"] or not out[c["frame"]]["inlier"]:
            out[c["frame"]] = c
    return list(out.values())


def scale_record(placed: list[PlacedModel], frames, n_models: int) -> dict:
    """The scale and placement record (``sfm/scale.json``). ``inlier_frames``: the frames (each
    once, however many models or parts registered it) that some placement puts in agreement with
    the log; ``rejected_frames``: the registered frames that none does."""
    per_model, res2, n_res = [], 0.0, 0
    inliers: dict[str, None] = {}
    reasons: dict[str, dict] = {}
    for p in placed:
        f = p.fused
        inliers.update({fr.file: None for fr, ok in zip(p.frames, f.inliers) if ok})
        reasons.update({p.frames[i].file: {"file": p.frames[i].file, "frame": p.frames[i].index, "model": p.model,
                                           "reason": why}  # a frame no model or part takes: the last reason
                        for i, why in sorted(f.rejected_reasons.items())})
    rejected = {file: r for file, r in reasons.items() if file not in inliers}
    for p in placed:
        f = p.fused
        k = int(f.inliers.sum())
        if math.isfinite(f.residual_m):
            res2, n_res = res2 + k * f.residual_m ** 2, n_res + k
        per_model.append({"model": p.model, "part_of": p.part_of, "frames": len(p.frames), "inlier_frames": k,
                          "scale": f.scale,
                          "scale_uncertainty_pct": 100 * f.scale_sigma_rel, "residual_m": f.residual_m,
                          "chi2_per_dof": f.chi2_dof, "time_shift_s": f.time_shift_s, "scale_sources": f.sources,
                          "track_frame_sigma_m": (f.track_frame_sigma_m if math.isfinite(f.track_frame_sigma_m)
                                                  else None),
                          "track_walk_m2_s": f.track_walk_m2_s if math.isfinite(f.track_walk_m2_s) else None,
                          "per_source_scale": f.per_source_scale, "R_enu_from_model": f.R.tolist(),
                          "t_enu_m": f.t.tolist()})
    main = placed[0].fused
    placed_files = {fr.file for p in placed for fr in p.frames}
    sources = list(dict.fromkeys(src for p in placed for src in p.fused.sources))
    return {
        "scale": main.scale, "scale_uncertainty_pct": max(m["scale_uncertainty_pct"] for m in per_model),
        "scale_sources": sources, "residual_m": math.sqrt(res2 / n_res) if n_res else math.nan,
        "inlier_frames": list(inliers), "rejected_frames": list(rejected.values()),
        "unregistered_frames": [f.file for f in frames if f.file not in placed_files],
        "method": "per model: RANSAC Sim3 of the camera centres to the logged positions, then weighted least "
                  "squares over " + ", ".join(sources),
        "models": per_model, "models_reconstructed": n_models,
    }


def top_view(xyz: np.ndarray, rgb: np.ndarray, cameras: list[dict], size_px: int = 900) -> np.ndarray:
    """East-north view of the cloud (points in their colours) with the camera centres (red:
    inliers, grey crosses: rejected) and a 1 m / 5 m scale bar."""
    cams = np.array([[c["east_m"], c["north_m"]] for c in cameras]) if cameras else np.zeros((0, 2))
    pts = xyz[:, :2] if len(xyz) else np.zeros((0, 2))
    allp = np.vstack([pts, cams]) if len(pts) or len(cams) else np.zeros((1, 2))
    lo, hi = np.percentile(allp, 1, axis=0) - 2.0, np.percentile(allp, 99, axis=0) + 2.0
    span = float(max(hi - lo))
    px_per_m = (size_px - 40) / max(span, 1e-6)
    img = np.full((size_px, size_px, 3), 255, np.uint8)

    def to_px(p):
        return np.column_stack([20 + (p[:, 0] - lo[0]) * px_per_m, size_px - 20 - (p[:, 1] - lo[1]) * px_per_m]).astype(int)

    if len(pts):
        q = to_px(pts)
        ok = (q[:, 0] >= 0) & (q[:, 0] < size_px) & (q[:, 1] >= 0) & (q[:, 1] < size_px)
        for dy in (0, 1):  # 2x2 pixel dots
            for dx in (0, 1):
                img[np.clip(q[ok, 1] + dy, 0, size_px - 1), np.clip(q[ok, 0] + dx, 0, size_px - 1)] = rgb[ok][:, ::-1]
    for c, q in zip(cameras, to_px(cams) if len(cams) else []):
        if c["inlier"]:
            cv2.circle(img, (int(q[0]), int(q[1])), 3, (0, 0, 255), -1)
        else:
            cv2.drawMarker(img, (int(q[0]), int(q[1])), (128, 128, 128), cv2.MARKER_CROSS, 9, 2)
    bar = 5.0 if span > 15 else 1.0
    cv2.line(img, (20, size_px - 10), (20 + int(bar * px_per_m), size_px - 10), (0, 0, 0), 2)
    cv2.putText(img, f"{bar:g} m   (east right, north up)", (24, size_px - 14),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    from uvrsab_gcs.overlay_legend import with_legend

    return with_legend(img, [((0, 0, 255), "camera centres (inliers)"), ((128, 128, 128), "rejected cameras (+)")])
