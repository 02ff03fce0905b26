"""Roof mosaic: the paper's chained stitching, anchored on the synced telemetry and refined globally;
a survey flown high (``survey``): every frame's own ground homography from its pose, one global
adjustment of all frames.

``chain`` places every frame on the roof plane (good features + pyramidal Lucas-Kanade with a
forward-backward check, partial-affine RANSAC, the GSD measured from GPS against the image,
lane-to-lane matches, one sparse least-squares solve); ``survey`` places the frames of a survey
(``method`` auto: a camera matrix, GPS on every frame and at least ``survey_min_height_m`` above
take-off) by one adjustment of their poses (see ``plugins.stitch.survey``: tolerances from the
attitude's and GPS's uncertainty at the flight height, neighbours along and across lanes, GPS,
height and attitude as priors, frames that match nothing left out and listed); ``canvas`` sizes the canvas from the
transforms and feather-blends the frames. Writes:

``stitch/mosaic.png``     the largest mosaic (BGR)
``stitch/mosaic.json``    per frame the 2x3 canvas-from-frame transform, ``m_per_px`` and the ENU
                          of the canvas origin (``enu_from_canvas``: east = a x + c, north = d y + f),
                          the mosaics when the chain breaks (``mosaics``, ``breaks``), ``rmse_px``
``stitch/roof_mask.png``  the roof on the mosaic (255 = roof): the per-frame roof masks of the
                          ``roof_mask`` stage warped and fused. Written only from those measured
                          masks: without them there is no roof mask on the mosaic (never the site
                          outline, a rough map), and ``mosaic.json`` says so (``roof_source``,
                          ``roof_mask``: the file or null, ``roof_measured``); the stages that
                          measure on the roof (``nse``, ``roof_layout``) then record a failure
                          with what to run (``measured_roof_mask``)
``figures/stitch_mosaic.jpg``  the mosaic for the report

Other mosaics of a broken chain go to ``stitch/mosaic_partN.png``. The public
``stitch_images(...)`` does the same on images in memory (the ``uvrsab stitch`` tool uses it).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.artefacts.mosaic import Mosaic, gsd_figure, measured_roof, mosaic_area_provenance  # noqa: F401
from uvrsab_gcs.artefacts.roof_masks import RoofMasks
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.image_masks import fill_holes
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, Stage, StageOutput, make_settings
from uvrsab_gcs.undistort import undistort_maps

from .canvas import Canvas, blend, feather_weight, fuse_masks, plan_canvas
from .chain import ChainResult, ChainSettings, stitch_chain, work_grey
from .survey import (SurveyPriors, SurveySettings, measure_placement_ms, priors_from_chain, priors_from_poses,
                     survey_mosaic)


@dataclass
class StitchSettings:
    work_width_px: int = setting(640, "width of the frames the tracker works on", "px", minimum=64, maximum=8192)
    mosaic_m_per_px: float | None = setting(None, "the mosaic's resolution (none: the frames' own GSD at the roof)",
                                            "m/px", minimum=0.0001, maximum=10.0)
    max_side_px: int = setting(8000, "the canvas is coarsened to stay within this on its long side", "px",
                               minimum=256, maximum=32000)
    use_telemetry: bool = setting(True, "anchor on the GPS track and yaw when the poses have them")
    gps_sigma_m: float = setting(1.5, "GPS position error (bias and noise), 1 sigma", "m", minimum=0.001,
                                 maximum=100.0)
    gps_relative_sigma_m: float = setting(0.4, "GPS error between two fixes a second or two apart, 1 sigma", "m",
                                          minimum=0.001, maximum=100.0)
    yaw_sigma_deg: float = setting(3.0, "compass yaw error, 1 sigma", "°", minimum=0.01, maximum=180.0)
    lane_overlap_min: float = setting(0.25, "frames of neighbouring lanes are matched when their footprints "
                                      "overlap by this share", "fraction", minimum=0.0, maximum=1.0)
    lane_pairs_per_frame: int = setting(2, "cross-lane matches per frame", minimum=0, maximum=50)
    min_inliers: int = setting(25, "fewest RANSAC inliers for a frame-to-frame match", minimum=4, maximum=10000)
    roof_threshold: float = setting(0.5, "share of the frames' roof masks that must vote roof on the mosaic",
                                    "fraction", minimum=0.0, maximum=1.0)
    method: str = setting("auto", "how frames are placed: the chain of pairwise similarities, the survey's global "
                          "adjustment of every frame's pose, or auto (survey when a camera matrix, GPS on every frame "
                          "and the height allow it)", choices=("auto", "chain", "survey"))
    survey_min_height_m: float = setting(60.0, "auto picks the survey adjustment from this median height above "
                                         "take-off (lower: a roof flight, the chain)", "m", minimum=0.0, maximum=10000.0)
    attitude_sigma_deg: float = setting(1.0, "survey: per-frame gimbal attitude error (jitter and the log's noise), "
                                        "1 sigma", "°", minimum=0.01, maximum=30.0)
    height_sigma_m: float = setting(1.0, "survey: barometric height error per frame, 1 sigma", "m", minimum=0.01,
                                    maximum=100.0)
    mount_max_deg: float = setting(6.0, "survey: how far the camera may point off what the log says (a gimbal "
                                   "mounted off nadir), solved as one rotation for the flight", "°", minimum=0.0,
                                   maximum=30.0)
    blend_power: float = setting(4.0, "feather weight to this power; higher: the most central frame dominates",
                                 minimum=0.0, maximum=64.0)


def chain_settings(s: StitchSettings) -> ChainSettings:
    names = {f.name for f in dataclasses.fields(ChainSettings)}
    return ChainSettings(**{k: v for k, v in dataclasses.asdict(s).items() if k in names})


def survey_settings(s: StitchSettings) -> SurveySettings:
    names = {f.name for f in dataclasses.fields(SurveySettings)}
    return SurveySettings(**{k: v for k, v in dataclasses.asdict(s).items() if k in names})


@dataclass
class MosaicResult:
    """What ``stitch_images`` returns: the mosaics (largest first), their canvases and matrices."""

    images: list[np.ndarray]
    coverage: list[np.ndarray]
    canvases: list[Canvas]
    components: list[list[int]]
    matrices: dict[int, np.ndarray]  # frame index -> 2x3 canvas-from-frame of its own mosaic
    chain: ChainResult
    info: dict
    timing_s: dict


def _yaw_of(pose) -> float | None:
    if pose is None:
        return None
    return pose.gimbal_yaw_deg if pose.gimbal_yaw_deg is not None else pose.yaw_deg


def _undistorter(camera_info, size_px):
    if camera_info is None:
        return None
    K, dist, undistorted = camera_info
    maps = None if undistorted else undistort_maps(K, dist, size_px, cv2.CV_16SC2)
    if maps is None:
        return None
    return lambda img: cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR)


class StitchStage(Stage):
    name = "stitch"
    description = "roof mosaic: chained LK/RANSAC stitching anchored on the telemetry, global least squares"
    version = "3"  # 3: mosaic.json carries its schema tag (uvrsab.mosaic/1)
    reads = ("frames", "frames.json")
    optional_reads = ("camera.json", CameraRefined.FILE, "poses.json", RoofMasks.MASKS)
    # Mosaic.ROOF_MASK too, but only when the roof_mask stage's masks are there (see the docstring)
    writes = (Mosaic.IMAGE, Mosaic.FILE, "figures/stitch_mosaic.jpg")
    modes = ("roof",)
    libraries = ("opencv-python-headless", "scipy")
    Settings = StitchSettings

    # -- the public interface -------------------------------------------------------------------

    def stitch_images(self, images: list[np.ndarray] | Callable[[int], np.ndarray], count: int | None = None,
                      fixes_en: list | None = None, yaws_deg: list | None = None, settings: Any = None,
                      progress: Callable[[float, str], None] = lambda f, m="": None,
                      gsd_prior_m: float | None = None, priors: SurveyPriors | None = None) -> MosaicResult:
        """Mosaics of nadir frames (BGR arrays, or a callable ``k -> image`` and ``count``).

        ``fixes_en[k]``: (east_m, north_m) of frame k's camera, ``yaws_deg[k]``: its yaw (image up
        = heading); both optional (without them the mosaic is in pixels, not anchored).
        ``gsd_prior_m``: metres per pixel from the altitude, used only when too few pairs track to
        measure it from the GPS against the image. ``priors``: the survey's per-frame poses
        (``SurveyPriors``): the frames are placed by the survey adjustment (unless ``method`` is
        chain), each by its own ground homography."""
        s = settings if isinstance(settings, StitchSettings) else make_settings(StitchSettings, settings or {}, self.name)
        get = images if callable(images) else (lambda k: images[k])
        n = count if count is not None else len(images)
        if n < 2:
            raise UserError("stitching needs at least two frames")
        t0 = time.perf_counter()
        greys, size_px, scale = [], None, 1.0
        for k in range(n):
            img = get(k)
            if img is None or img.ndim < 2:
                raise UserError(f"frame {k} is not an image")
            if size_px is None:
                size_px = (img.shape[1], img.shape[0])
            elif (img.shape[1], img.shape[0]) != size_px:
                raise UserError(f"frame {k} is {img.shape[1]}x{img.shape[0]}, the first {size_px[0]}x{size_px[1]}: "
                                "frames of one flight must share a size")
            g, scale = work_grey(img, s.work_width_px)
            greys.append(g)
        t1 = time.perf_counter()
        if not s.use_telemetry:
            fixes_en, yaws_deg = None, None
        if priors is not None and s.method != "chain":
            chain = survey_mosaic(greys, scale, size_px, priors, survey_settings(s),
                                  progress=lambda f, m="": progress(0.8 * f, m))
            chain.placement_ms = measure_placement_ms(chain, priors, greys, scale, size_px, survey_settings(s))
        else:
            chain = stitch_chain(greys, scale, size_px, fixes_en, yaws_deg, chain_settings(s),
                                 progress=lambda f, m="": progress(0.8 * f, m), gsd_prior_m=gsd_prior_m)
        t2 = time.perf_counter()
        images_out, coverage, canvases, matrices = [], [], [], {}
        weight = feather_weight(size_px, s.blend_power)
        comps = [c for c in chain.components if len(c) >= 2] or chain.components[:1]
        for comp in comps:
            upp = chain.gsd_m if chain.anchored else 1.0
            if s.mosaic_m_per_px and chain.anchored:
                upp = s.mosaic_m_per_px
            cv_ = plan_canvas([chain.transforms[k] for k in comp], size_px, upp, s.max_side_px)
            mats = [cv_.matrix(chain.transforms[k]) for k in comp]
            mosaic, cov = blend(lambda q: get(comp[q]), mats, cv_, size_px, weight)
            images_out.append(mosaic)
            coverage.append(cov)
            canvases.append(cv_)
            matrices.update({k: M for k, M in zip(comp, mats)})
            progress(0.8 + 0.2 * len(images_out) / len(comps), "blending")
        t3 = time.perf_counter()
        timing = {"read_s": t1 - t0, "place_s": t2 - t1, "blend_s": t3 - t2,
                  "placement_ms_median": float(np.median(chain.placement_ms)) if chain.placement_ms else None}
        info = self._info(chain, comps, canvases, n, timing)
        return MosaicResult(images_out, coverage, canvases, comps, matrices, chain, info, timing)

    @staticmethod
    def _info(chain: ChainResult, comps, canvases, n: int, timing: dict) -> dict:
        mosaics = []
        for q, (comp, cv_) in enumerate(zip(comps, canvases)):
            entry = {"image": Mosaic.image_name(q),
                     "frames": list(comp), "canvas_px": [cv_.width_px, cv_.height_px],
                     "units": chain.units, "m_per_px": cv_.units_per_px if chain.anchored else None}
            if chain.anchored:
                # canvas (x, y) -> east = X0 + x upp, north = -(Y0 + y upp)
                entry["enu_from_canvas"] = [[cv_.units_per_px, 0.0, cv_.origin_xy[0]],
                                            [0.0, -cv_.units_per_px, -cv_.origin_xy[1]]]
                entry["origin_enu_m"] = [cv_.origin_xy[0], -cv_.origin_xy[1]]
            mosaics.append(entry)
        left_out = sorted(set(range(n)) - {k for c in comps for k in c})
        return {
            "anchored": chain.anchored, "units": chain.units, "gsd_m": chain.gsd_m,
            "gsd_measured": chain.gsd_measured,  # False: the altitude's prior (see gsd_figure)
            "m_per_px": canvases[0].units_per_px if chain.anchored else None,
            "canvas_px": [canvases[0].width_px, canvases[0].height_px],
            "origin_enu_m": mosaics[0].get("origin_enu_m"), "enu_from_canvas": mosaics[0].get("enu_from_canvas"),
            "frames_total": n, "frames_used": len(comps[0]), "frames_left_out": left_out,
            "mosaics": mosaics, "breaks": chain.breaks, "rmse_px": round(chain.rmse_px, 4),
            "gps_residual_m": None if chain.gps_residual_m is None else round(chain.gps_residual_m, 4),
            "pairs": {"consecutive": sum(1 for p in chain.pairs if p.j == p.i + 1),
                      "lane_to_lane": sum(1 for p in chain.pairs if p.j != p.i + 1)},
            "timing": {k: (None if v is None else round(v, 4)) for k, v in timing.items()},
            "notes": chain.notes,
        }

    # -- the stage -------------------------------------------------------------------------------

    def run(self, ctx) -> StageOutput:
        s: StitchSettings = ctx.settings
        ds = ctx.dataset
        frames = ds.frames()
        if len(frames) < 2:
            raise ValueError("the dataset holds fewer than two frames: nothing to stitch (ingest at a higher --fps)")
        K, undistort = self._camera(ds, frames[0])
        get = (lambda k: undistort(ds.frame_image(frames[k]))) if undistort else (lambda k: ds.frame_image(frames[k]))
        fixes = [(f.pose.east_m, f.pose.north_m) if f.pose is not None and f.pose.enu_m is not None else None
                 for f in frames]
        notes = [] if any(fixes) else ["no synced GPS positions: the mosaic is in pixels, not anchored"]
        priors = self._survey_priors(get, frames, fixes, K, s, notes)
        res = self.stitch_images(get, len(frames), fixes, [_yaw_of(f.pose) for f in frames], s, ctx.progress,
                                 altitude_gsd(frames, K), priors=priors)
        have = [RoofMasks.has_mask(ds, frames[k]) for k in res.components[0]]

        def roof_mask_of(q: int) -> np.ndarray:  # the q-th frame of the largest mosaic, as the frames are
            m = RoofMasks.read_mask(ds, frames[res.components[0][q]]).astype(np.uint8)
            return undistort(m) if undistort else m

        first = ds.frame_image(frames[res.components[0][0]])
        roof, source = roof_on_mosaic(res, have, roof_mask_of, (first.shape[1], first.shape[0]), s.roof_threshold,
                                      max(1, len(ds.capture.get("buildings") or [])))
        mosaic = Mosaic(**res.info, frames=frame_table(frames, res, (first.shape[1], first.shape[0])), roof_source=source,
                        roof_measured=roof is not None, roof_mask=Mosaic.ROOF_MASK if roof is not None else None,
                        roof_threshold=s.roof_threshold)
        if roof is None:
            notes.append(f"no roof mask on the mosaic: {source}")
        mosaic.save(ds, by=self.name, images=res.images, roof=roof)
        picture = ds.write_picture(self.name, "stitch_mosaic.jpg", preview(res.images[0]))
        return StageOutput(figures=stitch_figures(mosaic, len(res.images)), pictures=[picture],
                           notes=notes + stitch_notes(mosaic, len(res.images), len(frames)))

    def _survey_priors(self, get, frames, fixes, K, s: StitchSettings, notes: list[str]) -> SurveyPriors | None:
        """The survey adjustment's priors from the poses (None: the chain places the frames); a
        log without yaw or height takes the chain's image directions and scale fitted to GPS."""
        if s.method == "chain":
            return None
        priors, why = priors_from_poses([f.pose for f in frames], K, s.survey_min_height_m if s.method == "auto"
                                        else 0.0)
        if why == "no yaw" and K is not None and sum(f is not None for f in fixes) >= 4:
            priors, why = self._priors_from_chain(get, len(frames), fixes, K, s)
        if priors is None and s.method == "survey":
            notes.append(f"the survey adjustment needs the poses: {why}; the chain placed the frames")
        return priors

    def _priors_from_chain(self, get, n: int, fixes, K, s: StitchSettings) -> tuple[SurveyPriors | None, str]:
        """A log without yaw (photos' EXIF): the chain's image directions and scale fitted to the
        GPS give each frame's yaw and height (``priors_from_chain``); None below the survey height."""
        if not all(f is not None for f in fixes):
            return None, "not every frame has a GPS position"
        chain = self.stitch_images(get, n, settings=dataclasses.replace(s, method="chain", use_telemetry=False))
        first = get(0)
        priors = priors_from_chain(chain.chain.transforms, chain.chain.components, fixes, K,
                                   (first.shape[1], first.shape[0]))
        if priors is None:
            return None, "no yaw logged and the chain's pieces do not span the GPS track"
        if s.method == "auto" and np.median(priors.enu_m[:, 2]) < s.survey_min_height_m:
            return None, f"the chain's scale puts the camera under {s.survey_min_height_m:g} m (a roof flight)"
        return priors, ""

    @staticmethod
    def _camera(ds, first_frame):
        """The camera matrix (None without camera.json) and an undistortion of the frames (None
        when they need none)."""
        if not ds.has("camera.json"):
            return None, None
        cam, K, _ = ds.camera()
        first = ds.frame_image(first_frame)
        # ds.camera(): the sfm stage's refined camera where it made one, the distortion the frames' own
        camera_info = (K, cam.distortion, False)
        return K, _undistorter(camera_info, (first.shape[1], first.shape[0]))


def frame_table(frames, res: MosaicResult, size_px=None) -> list[dict]:
    """Per frame its file, index, mosaic (None: left out) and 2x3 canvas-from-frame transform
    (the survey's homography: its best affine fit over the frame, and the homography itself in
    ``canvas_from_frame_h``)."""
    rows = []
    for k in range(len(frames)):
        M = res.matrices.get(k)
        row = {"file": frames[k].file, "index": frames[k].index,
               "mosaic": next((q for q, c in enumerate(res.components) if k in c), None),
               "canvas_from_frame": None if M is None else np.round(affine_fit(M, size_px), 6).tolist()}
        if M is not None and M.shape == (3, 3):
            row["canvas_from_frame_h"] = np.round(M / M[2, 2], 9).tolist()
        rows.append(row)
    return rows


def affine_fit(M: np.ndarray, size_px) -> np.ndarray:
    """A 2x3 transform as is; a homography's least-squares affine over a grid of the frame."""
    if M.shape == (2, 3):
        return M
    w, h = size_px
    g = np.array([[x, y] for x in np.linspace(0, w, 5) for y in np.linspace(0, h, 5)])
    q = np.c_[g, np.ones(len(g))] @ M.T
    dst = q[:, :2] / q[:, 2:3]
    A, *_ = np.linalg.lstsq(np.c_[g, np.ones(len(g))], dst, rcond=None)
    return A.T


def roof_on_mosaic(res: MosaicResult, have: list[bool], mask_of: Callable[[int], np.ndarray],
                   frame_size_px: tuple[int, int], threshold: float, buildings: int) -> tuple[np.ndarray | None, str]:
    """The roof on the largest mosaic from the roof_mask stage's per-frame masks (``mask_of(q)``
    for the q-th frame of the mosaic where ``have[q]``), and where it came from; (None, why)
    without enough of them (the site's footprints are a rough map: they never stand in for a
    measured roof)."""
    comp = res.components[0]
    if comp and sum(have) >= max(1, len(comp) // 3):
        # frames where the segmentation found no roof have no mask: they do not vote
        vote = fuse_masks(lambda q: mask_of(q).astype(np.float32) if have[q] else None,
                          [res.matrices[k] for k in comp], res.canvases[0], frame_size_px)
        roof = (vote >= threshold) & res.coverage[0]
        # a neighbour's roof segmented in a few frames is not this roof: keep the largest region
        # per building of the capture
        roof = _largest_regions(roof, buildings)
        return fill_holes(roof), (f"roof_mask stage (per-frame masks warped and fused, {sum(have)} of "
                                  f"{len(comp)} frames)")
    return None, (f"none: the roof_mask stage's masks cover {sum(have)} of the mosaic's {len(comp)} frames "
                  f"(at least {max(1, len(comp) // 3)} needed; the site outline is a map and is not used)")


def preview(image: np.ndarray, max_side_px: int = 2000) -> np.ndarray:
    side = max(image.shape[:2])
    if side > max_side_px:
        return cv2.resize(image, None, fx=max_side_px / side, fy=max_side_px / side, interpolation=cv2.INTER_AREA)
    return image


def stitch_notes(mosaic: Mosaic, n_mosaics: int, n_frames: int) -> list[str]:
    notes = list(mosaic.notes)
    if mosaic.breaks:
        b = mosaic.breaks[0]
        notes.append(f"the chain broke at {len(mosaic.breaks)} consecutive pairs (first: frames "
                     f"{b['i']}-{b['j']}: {b['reason']})")
    if n_mosaics > 1:
        notes.append(f"{n_mosaics} separate mosaics: the report's figures are for the largest "
                     f"({mosaic.frames_used} of {n_frames} frames)")
    return notes


def stitch_figures(mosaic: Mosaic, n_mosaics: int) -> dict[str, Figure]:
    placement = mosaic.timing["placement_ms_median"]
    return {
        "frames_used": Figure(mosaic.frames_used, "frames", "frames in the largest mosaic"),
        "mosaics": Figure(n_mosaics, "", "separate mosaics (more than one when the chain breaks)"),
        "mosaic_rmse_px": Figure(mosaic.rmse_px, "px", "RMS disagreement of matched points after the solve"),
        "anchored": Figure("yes" if mosaic.anchored else "no", "", "placed on the GPS track and yaw"),
        "gsd_m": mosaic.gsd_figure(),
        "gps_residual_m": Figure(mosaic.gps_residual_m, "m", "RMS of frame centres against their GPS fixes"),
        "placement_ms": Figure(None if placement is None else round(placement, 1), "ms",
                               "median time to place a new frame on the chain"),
    }


ROOF_MASK = Mosaic.ROOF_MASK


def measured_roof_mask(ds, info: dict | Mosaic, stage: str) -> np.ndarray:
    """The measured roof on the mosaic (see ``Mosaic.measured_roof``) from the mosaic or its
    JSON as a dict; a dict of an older stitch (no ``roof_measured``) counts only a roof that its
    ``roof_source`` says came from the roof_mask stage."""
    if isinstance(info, Mosaic):
        return info.measured_roof(ds, stage)
    measured = info.get("roof_measured")
    if measured is None:
        measured = str(info.get("roof_source", "")).startswith("roof_mask stage")
    return measured_roof(ds, bool(measured), info.get("roof_source"), stage)


def altitude_gsd(frames, K) -> float | None:
    """Metres per pixel at the ground from the median height above take-off and the focal length
    (a prior only: the roof is nearer than the ground)."""
    if K is None:
        return None
    h = [f.pose.alt_rel_m if f.pose.alt_rel_m is not None else f.pose.up_m for f in frames
         if f.pose is not None and (f.pose.alt_rel_m is not None or f.pose.up_m is not None)]
    h = [v for v in h if v is not None and v > 1.0]
    return float(np.median(h)) / float(K[0, 0]) if h else None


def _largest_regions(mask: np.ndarray, count: int) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1 + count:
        return mask
    keep = 1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA])[:count]
    return np.isin(labels, keep)
