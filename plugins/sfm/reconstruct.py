"""pycolmap on CPU: downscaled frames, capped SIFT, masked vegetation, the nominal camera as the start.

``reconstruct(work_dir, frames, K, settings)`` writes the frames (downscaled) and their masks
into ``work_dir``, extracts SIFT features, matches (sequentially for video, exhaustively for
small photo sets) and runs the incremental mapper with the nominal camera held fixed (refined
afterwards by ``selfcal`` on the placed model: refining it while the model is two or three
frames of forward motion lets the focal length run off and the mapping fail); it returns the
models, largest first, and the scale factor between the frames and the images it used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np


@dataclass
class ColmapOptions:
    max_image_px: int = 1280  # long side of the images given to SIFT (0: full size)
    max_features: int = 4096
    matching: str = "auto"  # auto | sequential | exhaustive
    sequential_overlap: int = 10
    quadratic_overlap: bool = True  # also match frames 2, 4, 8 ... 2^overlap apart
    sift_first_octave: int | None = None  # -1: SIFT also on the image upsampled 2x (3-4x the time), 0: not;
    # None: -1 for images up to UPSAMPLE_MAX_PX on their long side, else 0
    exhaustive_max_frames: int = 40  # auto: exhaustive matching up to this many frames
    mask_dilate_px: int = 5  # grow the vegetation mask (features on crown edges are unstable)
    num_threads: int = -1
    seed: int = 0
    incremental: bool = True  # False: features and matches only (the model is then built on the log's poses)


UPSAMPLE_MAX_PX = 800


@dataclass
class ImageInput:
    """One image for SfM: ``name`` in the work folder, and either the image (BGR) and its mask
    (True where no features may be taken: vegetation) or ``load`` returning both, called once
    when the image is written (so that a long flight is never held in memory)."""

    name: str
    image_bgr: np.ndarray | None = None
    mask: np.ndarray | None = None
    load: Callable[[], tuple[np.ndarray, np.ndarray | None]] | None = None

    def get(self) -> tuple[np.ndarray, np.ndarray | None]:
        return self.load() if self.load is not None else (self.image_bgr, self.mask)


def scale_for(size_px: tuple[int, int], max_image_px: int) -> float:
    w, h = size_px
    return 1.0 if not max_image_px or max(w, h) <= max_image_px else max_image_px / max(w, h)


def colmap_camera(K: np.ndarray, distortion, factor: float) -> tuple[str, str]:
    """(model name, params string) for pycolmap's image reader from an OpenCV K (pixel centres at
    integers) for images scaled by ``factor``; COLMAP puts pixel centres at half-integers."""
    fx, fy = K[0, 0] * factor, K[1, 1] * factor
    cx, cy = (K[0, 2] + 0.5) * factor, (K[1, 2] + 0.5) * factor
    d = [float(x) for x in (list(distortion or []) + [0.0] * 5)[:5]]
    if any(d[:4]) and not d[4]:
        return "OPENCV", ",".join(f"{v:.10g}" for v in (fx, fy, cx, cy, *d[:4]))
    if any(d):
        return "FULL_OPENCV", ",".join(f"{v:.10g}" for v in (fx, fy, cx, cy, *d[:4], d[4], 0, 0, 0))
    return "PINHOLE", ",".join(f"{v:.10g}" for v in (fx, fy, cx, cy))


def refined_model(distortion) -> str:
    """The COLMAP model self-calibration refines: RADIAL (f, cx, cy, k1, k2), or OPENCV when the
    nominal camera has tangential terms."""
    d = [float(x) for x in (list(distortion or []) + [0.0] * 5)[:5]]
    return "OPENCV" if d[2] or d[3] else "RADIAL"


def write_inputs(work: Path, images: list[ImageInput], factor: float, dilate_px: int) -> tuple[Path, Path | None]:
    img_dir, mask_dir = work / "images", work / "masks"
    img_dir.mkdir(parents=True, exist_ok=True)
    mask_dir.mkdir(exist_ok=True)
    any_mask = False
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1,) * 2) if dilate_px > 0 else None
    for item in images:
        img, mask = item.get()
        if factor != 1.0:
            img = cv2.resize(img, (round(img.shape[1] * factor), round(img.shape[0] * factor)),
                             interpolation=cv2.INTER_AREA)
        if not cv2.imwrite(str(img_dir / item.name), img, [cv2.IMWRITE_JPEG_QUALITY, 95]):
            raise RuntimeError(f"could not write {item.name} for SfM")
        m = np.zeros(img.shape[:2], np.uint8)
        if mask is not None:
            any_mask = True
            m = cv2.resize(mask.astype(np.uint8), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
            if kernel is not None:
                m = cv2.dilate(m, kernel)
        # COLMAP: features only where the mask image is non-zero
        cv2.imwrite(str(mask_dir / f"{item.name}.png"), np.where(m > 0, 0, 255).astype(np.uint8))
    return img_dir, (mask_dir if any_mask else None)


def reconstruct(work: Path, images: list[ImageInput], K: np.ndarray, distortion, size_px: tuple[int, int],
                opt: ColmapOptions, progress: Callable[[float, str], None] = lambda f, m="": None,
                timings_s: dict | None = None):
    """(the pycolmap models, largest first; image scale factor). A flight whose frames cannot
    all be chained (a turn on the spot, a view of open ground) gives several models.
    ``timings_s`` (if given) receives each step's wall time."""
    import time

    import pycolmap

    pycolmap.logging.minloglevel = max(int(pycolmap.logging.minloglevel), 2)  # its progress chatter: errors only
    work = Path(work)
    factor = scale_for(size_px, opt.max_image_px)
    timings_s = {} if timings_s is None else timings_s
    t0 = time.perf_counter()
    progress(0.02, "writing images")
    img_dir, mask_dir = write_inputs(work, images, factor, opt.mask_dilate_px)
    db = work / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model, reader.camera_params = colmap_camera(K, distortion, factor)
    if mask_dir is not None:
        reader.mask_path = str(mask_dir)
    ext = pycolmap.FeatureExtractionOptions()
    ext.sift.max_num_features = int(opt.max_features)
    octave = opt.sift_first_octave
    if octave is None:
        octave = -1 if max(size_px) * factor <= UPSAMPLE_MAX_PX else 0
    ext.sift.first_octave = int(octave)
    ext.max_image_size = -1  # the images are already the size we want
    ext.num_threads = opt.num_threads
    timings_s["write_images"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    progress(0.05, "SIFT features")
    pycolmap.extract_features(db, img_dir, image_names=[i.name for i in images],
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=ext, device=pycolmap.Device.cpu)
    timings_s["features"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    progress(0.3, "matching")
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = opt.num_threads
    mode = opt.matching
    if mode == "auto":
        mode = "exhaustive" if len(images) <= opt.exhaustive_max_frames else "sequential"
    if mode == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
    elif mode == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = int(opt.sequential_overlap)
        pairing.quadratic_overlap = bool(opt.quadratic_overlap)
        pycolmap.match_sequential(db, matching_options=match, pairing_options=pairing, device=pycolmap.Device.cpu)
    else:
        raise ValueError(f"sfm.matching must be auto, sequential or exhaustive, not {opt.matching!r}")
    timings_s["matching"] = round(time.perf_counter() - t0, 3)
    if not opt.incremental:
        return [], factor
    t0 = time.perf_counter()
    progress(0.55, "incremental mapping")
    models = incremental_mapping(work, opt, "sparse")
    timings_s["mapping"] = round(time.perf_counter() - t0, 3)
    progress(0.9, "mapping done")
    return models, factor


def incremental_mapping(work: Path, opt: ColmapOptions, out_name: str) -> list:
    """pycolmap's incremental mapper over ``work``'s database (features and matches written by
    ``reconstruct``) with the database's camera held fixed; the models, largest first."""
    import pycolmap

    pipe = pycolmap.IncrementalPipelineOptions()
    pipe.num_threads = opt.num_threads
    pipe.random_seed = opt.seed
    pipe.mapper.random_seed = opt.seed
    pipe.ba_refine_focal_length = False
    pipe.ba_refine_principal_point = False
    pipe.ba_refine_extra_params = False
    pipe.mapper.abs_pose_refine_focal_length = False
    pipe.mapper.abs_pose_refine_extra_params = False
    out = Path(work) / out_name
    out.mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(Path(work) / "database.db", Path(work) / "images", out, options=pipe)
    return sorted(models.values(), key=lambda r: -r.num_reg_images())


def map_again(work: Path, model_name: str, params, opt: ColmapOptions, out_name: str = "sparse_refined") -> list:
    """The incremental mapping again on the same features and matches, with every camera of the
    database set to ``model_name`` / ``params`` (COLMAP's, at the images' size: a self-calibrated
    camera) and held fixed: where the nominal camera was far off (a lens's radial distortion, a
    focal length a few % wrong), the first mapping dropped the observations towards the image
    edges as outliers (``mapper.filter_max_reproj_error``) and broke the flight into parts. Without
    ``opt.incremental`` only the database's cameras are set (no models: built on the log's poses)."""
    import pycolmap

    db = pycolmap.Database.open(str(Path(work) / "database.db"))
    try:
        for camera in db.read_all_cameras():
            camera.model = getattr(pycolmap.CameraModelId, model_name)
            camera.params = np.asarray(params, float)
            db.update_camera(camera)
    finally:
        db.close()
    return incremental_mapping(work, opt, out_name) if opt.incremental else []


def camera_poses(rec) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Image name -> (camera centre, R_world_from_camera) in the model's frame."""
    out = {}
    for image in rec.images.values():
        if not image.has_pose:
            continue
        cfw = image.cam_from_world()
        R_cw = np.asarray(cfw.rotation.matrix())
        t = np.asarray(cfw.translation)
        out[image.name] = (-R_cw.T @ t, R_cw.T)
    return out


def transform_model(rec, s: float, R: np.ndarray, t: np.ndarray) -> None:
    """Apply x -> s R x + t to the model in place."""
    import pycolmap

    rec.transform(pycolmap.Sim3d(float(s), pycolmap.Rotation3d(np.asarray(R, float)), np.asarray(t, float)))


LOOSE_ROUND_FUNCTION_TOLERANCE = 1e-6


def from_logged_poses(work: Path, poses: dict[str, tuple[np.ndarray, np.ndarray]], sigma_m: tuple[float, float, float],
                      max_error_px: tuple[float, ...] = (16.0, 8.0, 4.0, 2.0, 2.0)):
    """A model built on the log's poses instead of grown from an initial pair: each image (name ->
    (ENU centre, R_world_from_camera) in ``poses``) is placed where the log has it, the matched
    tracks (``work``'s database after ``reconstruct``) are triangulated loosely (the log is a metre
    off), then bundle-adjusted with the logged positions as priors (``sigma_m`` east, north, up),
    the points worst reprojected dropped between rounds (``max_error_px``). Where incremental
    mapping folds a flight (a wide flat roof, a facade seen square-on), the log holds its shape
    while the images refine it."""
    import pycolmap

    work = Path(work)
    db = pycolmap.Database.open(str(work / "database.db"))
    try:
        cameras, images = db.read_all_cameras(), db.read_all_images()
    finally:
        db.close()
    rec = pycolmap.Reconstruction()
    for camera in cameras:
        rec.add_camera_with_trivial_rig(camera)
    priors = []
    cov = np.diag(np.square(np.asarray(sigma_m, float)))
    for image in images:
        if image.name not in poses:
            continue
        centre, R_wc = (np.asarray(a, float) for a in poses[image.name])
        image.frame_id = image.image_id
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(R_wc.T), -R_wc.T @ centre))
        priors.append(pycolmap.PosePrior(position=centre, position_covariance=cov, corr_data_id=image.data_id,
                                         coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN))
    if len(priors) < 3:
        raise ValueError(f"only {len(priors)} frames have a logged pose to build on")
    opt = pycolmap.IncrementalPipelineOptions()
    opt.triangulation.create_max_angle_error = 5.0
    opt.triangulation.continue_max_angle_error = 5.0
    opt.triangulation.merge_max_reproj_error = 20.0
    opt.triangulation.complete_max_reproj_error = 20.0
    opt.mapper.filter_max_reproj_error = 30.0
    out = work / "from_log"
    out.mkdir(exist_ok=True)
    rec = pycolmap.triangulate_points(rec, work / "database.db", work / "images", out, options=opt)
    for round_no, threshold in enumerate(max_error_px):
        ba = pycolmap.BundleAdjustmentOptions()
        ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        if round_no < len(max_error_px) - 1:
            # a round that only sorts out the worst points stops when the cost stops falling (a relative change
            # under 1e-6, Ceres's default) instead of at COLMAP's gradient tolerance: on a 145-frame roof survey
            # built on its log, 12 iterations a round instead of 60 to 90, the whole build 6 s instead of 26,
            # and the cameras as close to the true ones (shape 0.137 m RMS against 0.148); the last round
            # converges fully
            ba.ceres.solver_options.function_tolerance = LOOSE_ROUND_FUNCTION_TOLERANCE
        config = pycolmap.BundleAdjustmentConfig()
        for image_id in rec.images:
            config.add_image(image_id)
        for camera_id in rec.cameras:
            config.set_constant_cam_intrinsics(camera_id)
        pycolmap.create_pose_prior_bundle_adjuster(ba, pycolmap.PosePriorBundleAdjustmentOptions(), config,
                                                   priors, rec).solve()
        rec.update_point_3d_errors()
        for point_id in [k for k, p in rec.points3D.items() if p.error > threshold or p.track.length() < 2]:
            rec.delete_point3D(point_id)
    if not rec.points3D:
        raise ValueError("no tracks could be triangulated on the log's poses")
    return rec
