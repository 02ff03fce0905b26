"""Roof mosaic: the paper's chained stitching, anchored on the synced telemetry and refined globally.

``chain`` places every frame on the roof plane (good features + pyramidal Lucas-Kanade with a
forward-backward check, partial-affine RANSAC, the GSD measured from GPS against the image,
lane-to-lane matches, one sparse least-squares solve); ``canvas`` sizes the canvas from the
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

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, MeasurementUnavailable, Stage, StageOutput, make_settings

from .canvas import Canvas, blend, feather_weight, fuse_masks, plan_canvas
from .chain import ChainResult, ChainSettings, stitch_chain, work_grey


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
    blend_power: float = setting(4.0, "feather weight to this power; higher: the most central frame dominates",
                                 minimum=0.0, maximum=64.0)


def chain_settings(s: StitchSettings) -> ChainSettings:
    names = {f.name for f in dataclasses.fields(ChainSettings)}
    return ChainSettings(**{k: v for k, v in dataclasses.asdict(s).items() if k in names})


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
    if undistorted or dist is None or not np.any(np.asarray(dist, float)):
        return None
    maps = cv2.initUndistortRectifyMap(K, np.asarray(dist, float), None, K, size_px, cv2.CV_16SC2)
    return lambda img: cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR)


class StitchStage(Stage):
    name = "stitch"
    description = "roof mosaic: chained LK/RANSAC stitching anchored on the telemetry, global least squares"
    version = "2"
    reads = ("frames", "frames.json")
    optional_reads = ("camera.json", "poses.json", "masks/roof_mask")
    # stitch/roof_mask.png too, but only when the roof_mask stage's masks are there (see the docstring)
    writes = ("stitch/mosaic.png", "stitch/mosaic.json", "figures/stitch_mosaic.jpg")
    modes = ("roof",)
    libraries = ("opencv-python-headless", "scipy")
    Settings = StitchSettings

    # -- the public interface -------------------------------------------------------------------

    def stitch_images(self, images: list[np.ndarray] | Callable[[int], np.ndarray], count: int | None = None,
                      fixes_en: list | None = None, yaws_deg: list | None = None, settings: Any = None,
                      progress: Callable[[float, str], None] = lambda f, m="": None,
                      gsd_prior_m: float | None = None) -> MosaicResult:
        """Mosaics of nadir frames (BGR arrays, or a callable ``k -> image`` and ``count``).

        ``fixes_en[k]``: (east_m, north_m) of frame k's camera, ``yaws_deg[k]``: its yaw (image up
        = heading); both optional (without them the mosaic is in pixels, not anchored).
        ``gsd_prior_m``: metres per pixel from the altitude, used only when too few pairs track to
        measure it from the GPS against the image."""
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
            entry = {"image": "stitch/mosaic.png" if q == 0 else f"stitch/mosaic_part{q + 1}.png",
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
        camera_info = None
        K = None
        if ds.has("camera.json"):
            cam, K, size = ds.camera()
            camera_info = (K, cam.distortion, bool(ds.read_json("camera.json").get("undistorted")))
        first = ds.frame_image(frames[0])
        undistort = _undistorter(camera_info, (first.shape[1], first.shape[0]))
        get = (lambda k: undistort(ds.frame_image(frames[k]))) if undistort else (lambda k: ds.frame_image(frames[k]))
        fixes = [(f.pose.east_m, f.pose.north_m) if f.pose is not None and f.pose.enu_m is not None else None
                 for f in frames]
        yaws = [_yaw_of(f.pose) for f in frames]
        notes = []
        if not any(fixes):
            notes.append("no synced GPS positions: the mosaic is in pixels, not anchored")
        res = self.stitch_images(get, len(frames), fixes, yaws, s, ctx.progress, altitude_gsd(frames, K))
        info = res.info
        info["frames"] = [{"file": frames[k].file, "index": frames[k].index,
                           "mosaic": next((q for q, c in enumerate(res.components) if k in c), None),
                           "canvas_from_frame": None if k not in res.matrices else np.round(res.matrices[k], 6).tolist()}
                          for k in range(len(frames))]
        roof, source = self._roof_on_mosaic(ds, frames, res, s, undistort)
        info["roof_source"] = source
        info["roof_measured"] = roof is not None
        info["roof_mask"] = ROOF_MASK if roof is not None else None
        info["roof_threshold"] = s.roof_threshold
        ds.write_image("stitch/mosaic.png", res.images[0], by=self.name)
        for q in range(1, len(res.images)):
            ds.write_image(f"stitch/mosaic_part{q + 1}.png", res.images[q], by=self.name)
        if roof is not None:
            ds.write_image(ROOF_MASK, (roof > 0).astype(np.uint8) * 255, by=self.name)
        else:  # a roof mask of an earlier run (from masks since removed) is not this mosaic's
            ds.path(ROOF_MASK).unlink(missing_ok=True)
            notes.append(f"no roof mask on the mosaic: {source}")
        ds.write_json("stitch/mosaic.json", info, by=self.name)
        preview = res.images[0]
        side = max(preview.shape[:2])
        if side > 2000:
            preview = cv2.resize(preview, None, fx=2000 / side, fy=2000 / side, interpolation=cv2.INTER_AREA)
        picture = ds.write_picture(self.name, "stitch_mosaic.jpg", preview)
        notes += list(info["notes"])
        if info["breaks"]:
            notes.append(f"the chain broke at {len(info['breaks'])} consecutive pairs (first: frames "
                         f"{info['breaks'][0]['i']}-{info['breaks'][0]['j']}: {info['breaks'][0]['reason']})")
        if len(res.images) > 1:
            notes.append(f"{len(res.images)} separate mosaics: the report's figures are for the largest "
                         f"({info['frames_used']} of {len(frames)} frames)")
        figures = {
            "frames_used": Figure(info["frames_used"], "frames", "frames in the largest mosaic"),
            "mosaics": Figure(len(res.images), "", "separate mosaics (more than one when the chain breaks)"),
            "mosaic_rmse_px": Figure(info["rmse_px"], "px", "RMS disagreement of matched points after the solve"),
            "anchored": Figure("yes" if info["anchored"] else "no", "", "placed on the GPS track and yaw"),
            "gsd_m": gsd_figure(info),
            "gps_residual_m": Figure(info["gps_residual_m"], "m", "RMS of frame centres against their GPS fixes"),
            "placement_ms": Figure(None if info["timing"]["placement_ms_median"] is None
                                   else round(info["timing"]["placement_ms_median"], 1), "ms",
                                   "median time to place a new frame on the chain"),
        }
        return StageOutput(figures=figures, pictures=[picture], notes=notes)

    def _roof_on_mosaic(self, ds, frames, res: MosaicResult, s: StitchSettings,
                        undistort) -> tuple[np.ndarray | None, str]:
        """The roof on the largest mosaic from the roof_mask stage's per-frame masks, and where it
        came from; (None, why) without enough of them (the site's footprints are a rough map: they
        never stand in for a measured roof)."""
        comp = res.components[0]
        cv_ = res.canvases[0]
        first = ds.frame_image(frames[comp[0]])
        fsize = (first.shape[1], first.shape[0])
        mats = [res.matrices[k] for k in comp]
        have = [ds.has_mask("roof_mask", frames[k]) for k in comp]
        if comp and sum(have) >= max(1, len(comp) // 3):
            # frames where the segmentation found no roof have no mask: they do not vote
            def mask(q):
                if not have[q]:
                    return None
                m = ds.read_mask("roof_mask", frames[comp[q]]).astype(np.uint8)
                return (undistort(m) if undistort else m).astype(np.float32)
            vote = fuse_masks(mask, mats, cv_, fsize)
            roof = (vote >= s.roof_threshold) & res.coverage[0]
            # a neighbour's roof segmented in a few frames is not this roof: keep the largest
            # region per building of the capture
            roof = _largest_regions(roof, max(1, len(ds.capture.get("buildings") or [])))
            return _fill_holes(roof), (f"roof_mask stage (per-frame masks warped and fused, {sum(have)} of "
                                       f"{len(comp)} frames)")
        return None, (f"none: the roof_mask stage's masks cover {sum(have)} of the mosaic's {len(comp)} frames "
                      f"(at least {max(1, len(comp) // 3)} needed; the site outline is a map and is not used)")


ROOF_MASK = "stitch/roof_mask.png"


def measured_roof_mask(ds, info: dict, stage: str) -> np.ndarray:
    """The measured roof on the mosaic (bool, the mosaic's size) for a stage that measures on it;
    ``MeasurementUnavailable`` with what to run when stitch wrote none (no roof masks) or it is
    empty. A mosaic.json of an older stitch (no ``roof_measured``) counts only a roof that its
    ``roof_source`` says came from the roof_mask stage."""
    fix = (f"run the roof_mask stage before stitch: uvrsab analyze {ds.root} --stage roof_mask --stage stitch "
           f"--stage {stage}")
    measured = info.get("roof_measured")
    if measured is None:
        measured = str(info.get("roof_source", "")).startswith("roof_mask stage")
    if not measured or not ds.has(ROOF_MASK):
        why = info.get("roof_source") or "no roof masks"
        raise MeasurementUnavailable(f"no measured roof on the mosaic ({why})", fix)
    roof = ds.read_image(ROOF_MASK, cv2.IMREAD_GRAYSCALE) > 127
    if not roof.any():
        raise MeasurementUnavailable(f"no roof on the mosaic: {ROOF_MASK} is empty (the roof masks fused to no roof)",
                                     fix + " (look at the masks in masks/roof_mask)")
    return roof


def gsd_figure(info: dict) -> Figure:
    """The mosaic's metres per pixel at the roof: measured (GPS metres over image pixels), or, when
    the flight did not measure it, assumed from the altitude above take-off and the focal length."""
    value = None if info.get("gsd_m") is None else round(info["gsd_m"], 5)
    if info.get("gsd_measured", True) or value is None:
        return Figure(value, "m/px", "measured ground-sampling distance at the roof (GPS metres over image pixels)")
    return Figure(value, "m/px", "ground-sampling distance assumed from the altitude (not measured: too few "
                  "tracked pairs)", provenance="assumed",
                  source="median height above take-off / focal length (the roof is nearer: too coarse)")


def mosaic_area_provenance(info: dict) -> dict:
    """``Figure`` keywords for an area counted on the mosaic: measured when its scale was measured,
    else assumed (the altitude's GSD, see ``gsd_figure``)."""
    if info.get("gsd_measured", True):
        return {}
    return {"provenance": "assumed", "source": "the mosaic's scale is the altitude's GSD, not measured"}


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


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """Holes inside the roof (rooftop objects the segmentation left out) are roof."""
    m = mask.astype(np.uint8)
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is not None:
        holes = [c for c, h in zip(contours, hierarchy[0]) if h[3] >= 0]
        cv2.drawContours(m, holes, -1, 1, -1)
    return m > 0
