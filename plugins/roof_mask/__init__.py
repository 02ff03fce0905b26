"""Roof masks: the first step of the paper's plan-shape and roof-area pipeline.

Per frame: undistortion from the camera model and CLAHE (settings), then one of three backends
behind ``segment_image`` (the interface in ``uvrsab_gcs.segmentation``): the classical default
(GrabCut seeded and bounded by the site footprint projected into the frame with the synced
pose, or by the roof nearest the image centre without a site; see ``classical``), the shipped
U-Net (``backend="learned"``: roof and rooftop objects, trained on the project's own labelled
renders by ``train_learned``; its roof is roof plus objects; no CLAHE, it learned on images as
they come; not the default: roof IoU 0.52 against classical's 0.40 on held-out renders, but 0.22
against 0.84 on the RID roofs, see ``benchmarks/bench_learned.py``), or an ONNX model given by
path (``backend="onnx:PATH"``; see ``backends``). Optional test-time
augmentation averages 4 rotations x 2 flips before the 0.5 threshold. The footprints only seed
and bound the search; the pixels decide.

Writes ``masks/roof_mask`` (255 = roof, in the frame's own pixel grid) and ``roof_mask.json``
(per frame: backend, tta, touches_border, roof_fraction, the buildings whose prior was used).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.artefacts.detected_site import detected_note, detected_site, is_detected
from uvrsab_gcs.artefacts.roof_masks import RoofMaskFrame, RoofMasks
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.camera_pose import pose_rotation, project_enu
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.image_masks import boundary_mask, component_at, touches_border
from uvrsab_gcs.overlay_legend import tinted, with_legend
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, Stage, StageOutput, make_settings

from uvrsab_gcs.models import LEARNED_MODEL

from .backends import LearnedRoofModel, OnnxRoofModel, clahe, tta_average, undistort_maps
from .classical import classical_probability, fill_small_holes


@dataclass
class RoofMaskSettings:
    backend: str = setting("classical", "classical (GrabCut seeded by the site), learned (the shipped U-Net; "
                           "learned:PATH another of its kind), or onnx:PATH (a LEDNet-style roof segmenter)",
                           choices=("classical", "learned", "learned:PATH", "onnx:PATH"))
    tta: bool = setting(False, "test-time augmentation: 4 rotations x 2 flips averaged (8x the CPU time)")
    tta_threads: int = setting(2, "threads for the 8 augmented views (the same answer; about half the wall time "
                               "on 2 cores)", minimum=1, maximum=64)
    undistort: bool = setting(True, "undistort from the camera model (no-op without distortion or when ingest "
                              "undistorted)")
    clahe: bool = setting(True, "CLAHE equalisation of the lightness before segmentation")
    threshold: float = setting(0.5, "roof probability at or above which a pixel is roof", "fraction",
                               minimum=0.0, maximum=1.0)
    use_site: bool = setting(True, "seed and bound the search with the site footprint projected into the frame")
    work_px: int = setting(640, "longest side of the image the classical segmenter works on", "px",
                           minimum=64, maximum=8192)
    margin_frac: float = setting(0.15, "undecided band around a seed without a known scale, share of its size",
                                 "fraction", minimum=0.0, maximum=1.0)
    prior_error_m: float = setting(1.5, "how far a site footprint may be off (shift, turn, growth) ...", "m",
                                   minimum=0.0, maximum=50.0)
    prior_error_frac: float = setting(0.06, "... plus this share of its size", "fraction", minimum=0.0, maximum=1.0)
    grabcut_iterations: int = setting(4, "GrabCut iterations with a site prior", minimum=1, maximum=50)
    centre_iterations: int = setting(3, "GrabCut iterations of each of the two passes around the image centre "
                                     "(no site prior)", minimum=1, maximum=50)
    refine_edges: bool = setting(True, "sub-pixel edges at full resolution (local colour matting in a thin band)")
    fill_holes_frac: float = setting(0.15, "holes (rooftop objects) below this share of the roof are roof",
                                     "fraction", minimum=0.0, maximum=1.0)
    min_roof_frac: float = setting(0.0005, "a region below this share of the image is no roof", "fraction",
                                   minimum=0.0, maximum=1.0)
    border_px: int = setting(2, "a mask within this many pixels of the frame edge touches the border", "px",
                             minimum=1, maximum=100)
    onnx_input_size_px: tuple[int, int] | None = setting(None, "the ONNX model's input width,height; none: the "
                                                         "model's or the image's", "px", minimum=16, maximum=8192)
    onnx_mean: tuple[float, float, float] = setting((0.485, 0.456, 0.406), "the ONNX model's input mean per "
                                                    "channel (R,G,B, on 0..1)", minimum=0.0, maximum=1.0)
    onnx_std: tuple[float, float, float] = setting((0.229, 0.224, 0.225), "the ONNX model's input standard "
                                                   "deviation per channel (R,G,B, on 0..1)", minimum=1e-6,
                                                   maximum=10.0)
    onnx_output: str = setting("auto", "the ONNX model's output: auto, sigmoid (logits), probability or softmax "
                               "(C channels)", choices=("auto", "sigmoid", "probability", "softmax"))
    onnx_roof_channel: int = setting(1, "the roof's channel of a softmax output", minimum=0, maximum=1000)
    onnx_layout: str = setting("nchw", "the ONNX model's tensor layout", choices=("nchw", "nhwc"))


def example_rank(entry: RoofMaskFrame, mask: np.ndarray | None = None) -> tuple | None:
    """How well a frame shows its roof, for the stage's example picture (None: no roof), best
    highest: the mask of a building the flight is for (seeded from the site's footprint) before a
    mask seeded at the frame's centre (with no footprint in view: a roof that may not be the one
    flown, or a patch of paving); then a mask clear of the border (the whole roof in view); then
    the largest share of the frame that is roof, less the part of its outline on the frame's
    border (the roof seen big, and as much of its edge as the frame holds)."""
    if not entry.roof_fraction:
        return None
    share = float(entry.roof_fraction)
    if mask is not None and entry.touches_border:
        edge = boundary_mask(mask)
        ring = np.zeros_like(edge)
        ring[[0, -1], :] = ring[:, [0, -1]] = True
        total = int(edge.sum())
        share *= 1.0 - (int((edge & ring).sum()) / total if total else 1.0)
    return (bool(entry.buildings), not entry.touches_border, share)


def footprint_prior(building, pose, K: np.ndarray, size_px: tuple[int, int], dist=None) -> np.ndarray | None:
    """The building's footprint at its roof height projected into the frame (bool mask in the
    frame's pixel grid), or None when it is not in front of the camera or not in the frame."""
    if pose is None or pose.enu_m is None:
        return None
    R = pose_rotation(pose)
    w, h = size_px
    fp = building.footprint_enu
    rings = [np.asarray(fp.exterior.coords)[:, :2]] + [np.asarray(r.coords)[:, :2] for r in fp.interiors]
    polys = []
    for ring in rings:
        # densify so that distortion bends the outline as it bends the image
        pts = []
        for a, b in zip(ring[:-1], ring[1:]):
            n = max(1, int(np.hypot(*(b - a)) / 0.5))
            pts.extend(a + (b - a) * t for t in np.arange(n) / n)
        pts = np.asarray(pts)
        enu = np.column_stack([pts, np.full(len(pts), building.height_m)])
        uv, z = project_enu(K, R, pose.enu_m, enu)
        if np.any(z <= 0.5):
            return None
        if dist is not None and np.any(np.asarray(dist, float) != 0):
            xy = (uv - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])
            obj = np.column_stack([xy, np.ones(len(xy))])
            uv = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, np.asarray(dist, float))[0][:, 0, :]
        polys.append(np.round(uv * 4).astype(np.int32))
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, polys[:1], 1, lineType=cv2.LINE_8, shift=2)
    if len(polys) > 1:
        cv2.fillPoly(mask, polys[1:], 0, lineType=cv2.LINE_8, shift=2)
    return mask.astype(bool) if mask.any() else None


class RoofMaskStage(Stage):
    name = "roof_mask"
    description = "roof mask per frame (classical GrabCut seeded by the site, or an ONNX segmenter; optional TTA)"
    version = "4"  # 4: roof_mask.json carries its schema tag (uvrsab.roof_masks/1)
    reads = ("frames", "frames.json", "camera.json")
    # the buildings stage's detected outlines stand in for the site of a capture that has none
    optional_reads = ("poses.json", CameraRefined.FILE, SiteDetected.FILE)
    writes = (RoofMasks.MASKS, RoofMasks.FILE)
    modes = ("roof",)
    libraries = ("opencv-python-headless", "onnxruntime")
    Settings = RoofMaskSettings

    # -- the segmentation interface (uvrsab_gcs.segmentation.RoofSegmenter) ---------------------

    def settings_of(self, settings: Any) -> RoofMaskSettings:
        if settings is None:
            return RoofMaskSettings()
        if isinstance(settings, RoofMaskSettings):
            return settings
        if isinstance(settings, dict):
            return make_settings(RoofMaskSettings, settings, self.name)
        raise TypeError(f"settings must be RoofMaskSettings, a dict or None, not {type(settings).__name__}")

    def backend_of(self, s: RoofMaskSettings):
        """None for the classical backend, else the (cached) learned or ONNX model."""
        if s.backend == "classical":
            return None
        kind, sep, path = s.backend.partition(":")
        if kind == "learned" and (not sep or path):
            cache = self.__dict__.setdefault("_models", {})
            key = ("learned", path, s.work_px)
            if key not in cache:
                cache[key] = LearnedRoofModel(path or LEARNED_MODEL, s.work_px)
            return cache[key]
        if kind != "onnx" or not sep or not path:
            raise UserError(f"backend must be 'classical', 'learned', 'learned:PATH' or 'onnx:PATH', not {s.backend!r}")
        key = (path, s.onnx_input_size_px, tuple(s.onnx_mean), tuple(s.onnx_std), s.onnx_output,
               s.onnx_roof_channel, s.onnx_layout)
        cache = self.__dict__.setdefault("_models", {})
        if key not in cache:
            cache[key] = OnnxRoofModel(path, s.onnx_input_size_px, s.onnx_mean, s.onnx_std, s.onnx_output,
                                       s.onnx_roof_channel, s.onnx_layout)
        return cache[key]

    def segment_image(self, image_bgr: np.ndarray, settings: Any = None, prior: np.ndarray | None = None,
                      camera: tuple[np.ndarray, Any] | None = None, exclude: np.ndarray | None = None,
                      margin_px: float | None = None) -> np.ndarray:
        """Roof probability, float32 (H, W) in [0, 1] (see ``uvrsab_gcs.segmentation``); ``margin_px``:
        how far the prior may be off, in pixels (default: ``margin_frac`` of the prior's size)."""
        s = self.settings_of(settings)
        img = _check_image(image_bgr)
        h, w = img.shape[:2]
        model = self.backend_of(s)
        maps = None
        if camera is not None and s.undistort:
            K, dist = camera
            maps = undistort_maps(np.asarray(K, float), dist, (w, h))
        if maps is not None:
            img = cv2.remap(img, *maps[0], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            if prior is not None:
                prior = cv2.remap(np.asarray(prior).astype(np.uint8), *maps[0], cv2.INTER_NEAREST) > 0
            if exclude is not None:
                exclude = cv2.remap(np.asarray(exclude).astype(np.uint8), *maps[0], cv2.INTER_NEAREST) > 0
        if s.clahe and not isinstance(model, LearnedRoofModel):  # the U-Net learned on images as they come
            img = clahe(img)
        if prior is not None:
            prior = np.asarray(prior) > 0
            if prior.shape != (h, w):
                raise ValueError(f"prior has shape {prior.shape}, the image {(h, w)}")

        both = None if prior is None and exclude is None else np.dstack([
            np.zeros((h, w), np.uint8) if prior is None else np.asarray(prior).astype(np.uint8),
            np.zeros((h, w), np.uint8) if exclude is None else np.asarray(exclude).astype(np.uint8)])

        def one(im: np.ndarray, pe: np.ndarray | None) -> np.ndarray:
            if model is not None:
                return model.probability(im)
            pr = None if pe is None or prior is None else pe[..., 0] > 0
            ex = None if pe is None or exclude is None else pe[..., 1] > 0
            return classical_probability(im, pr, s.work_px, s.margin_frac, s.grabcut_iterations, exclude=ex,
                                         refine=s.refine_edges, margin_px=margin_px,
                                         centre_iterations=s.centre_iterations)

        prob = tta_average(one, img, both, s.tta_threads) if s.tta else one(img, both)
        if maps is not None:
            prob = cv2.remap(prob, *maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return prob.astype(np.float32)

    def roof_mask_image(self, image_bgr: np.ndarray, settings: Any = None, prior: np.ndarray | None = None,
                        camera: tuple[np.ndarray, Any] | None = None, exclude: np.ndarray | None = None) -> np.ndarray:
        """Bool (H, W) mask of the one roof; ``UserError`` when none is found."""
        s = self.settings_of(settings)
        prob = self.segment_image(image_bgr, s, prior, camera, exclude)
        mask = self.mask_from_probability(prob, s, prior)
        if not mask.any():
            raise UserError("no roof found in the image (try another backend, or give the site)")
        return mask

    def mask_from_probability(self, prob: np.ndarray, settings: Any = None, prior: np.ndarray | None = None) -> np.ndarray:
        """Threshold, keep the component under the prior (else nearest the centre), fill small holes."""
        s = self.settings_of(settings)
        mask = prob >= s.threshold
        mask = component_at(mask, None if prior is None else np.asarray(prior) > 0)
        if mask.sum() < max(25, s.min_roof_frac * mask.size):
            return np.zeros(mask.shape, bool)  # a speck is no roof
        return fill_small_holes(mask, s.fill_holes_frac)

    # -- the stage ---------------------------------------------------------------------------

    def run(self, ctx) -> StageOutput:
        s: RoofMaskSettings = ctx.settings
        ds = ctx.dataset
        frames = ds.frames()
        if not frames:
            raise ValueError("the dataset holds no kept frames")
        cam, K, size = ds.camera()  # the sfm stage's refined camera where it made one
        dist = cam.distortion  # the frames' own (zeros when ingest undistorted them)
        site = (ds.site() or detected_site(ds)) if s.use_site else None
        names = list(ds.capture.get("buildings") or (site.buildings if site else []))
        buildings = [site.buildings[n] for n in names if site and n in site.buildings]
        self.backend_of(s)  # a bad model fails here, before any frame
        backend = "classical" if s.backend == "classical" else s.backend
        per_frame, pictures_src = [], None
        with RoofMasks.writing_masks(ds) as masks:
            for i, frame in enumerate(frames):
                img = ds.frame_image(frame)
                if img.shape[1] != size[0] or img.shape[0] != size[1]:
                    raise UserError(f"frame {frame.file} is {img.shape[1]}x{img.shape[0]}, camera.json says "
                                    f"{size[0]}x{size[1]}", ds.root)
                mask, used = self._frame_mask(img, frame, buildings, K, dist, s,
                                              list(site.buildings.values()) if site else None)
                masks.write(frame, mask)
                entry = RoofMaskFrame(frame=frame.file, backend=backend, tta=bool(s.tta),
                                      touches_border=touches_border(mask, s.border_px) if mask.any() else None,
                                      roof_fraction=round(float(mask.mean()), 6), buildings=used,
                                      seed="site" if used else "centre")
                per_frame.append(entry)
                rank = example_rank(entry, mask)
                if rank is not None and (pictures_src is None or rank > pictures_src[2]):
                    pictures_src = (img, mask, rank)
                ctx.progress((i + 1) / len(frames), frame.file)
        found = [e for e in per_frame if e.roof_fraction > 0]
        RoofMasks(dataclasses.asdict(s), per_frame).save(ds, by=self.name)
        notes, pictures = [detected_note(site)] if is_detected(site) else [], []
        if not found:
            raise ValueError("no roof found in any frame (try backend onnx:PATH, or check the site footprints)")
        if pictures_src is not None:
            img, mask, _ = pictures_src
            overlay = img.copy()
            overlay[mask] = (0.5 * overlay[mask] + 0.5 * np.array([0, 0, 255])).astype(np.uint8)
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(overlay, contours, -1, (0, 255, 255), max(1, img.shape[1] // 400))
            overlay = with_legend(overlay, [(tinted((128, 128, 128), (0, 0, 255), 0.5), "roof mask"),
                                            ((0, 255, 255), "mask outline")], outline=("mask outline",))
            pictures.append(ds.write_picture(self.name, "roof_mask_overlay.jpg", overlay))
        clear = [e for e in found if not e.touches_border]
        if not clear:
            notes.append("every roof mask touches the frame border: the roof is not fully visible in any frame")
        return StageOutput(figures={
            "frames_masked": Figure(len(found), "frames", "frames with a roof mask"),
            "frames_clear": Figure(len(clear), "frames", "frames whose roof mask does not touch the border"),
            "roof_fraction_mean": Figure(round(100 * float(np.mean([e.roof_fraction for e in found])), 2), "%",
                                         "mean share of roof pixels in the frames with a roof"),
            "backend": Figure(backend, "", "segmentation backend"),
            "tta": Figure("on" if s.tta else "off", "", "test-time augmentation (4 rotations x 2 flips)"),
        }, pictures=pictures, notes=notes)

    @staticmethod
    def _margin_px(b, pose, K, s) -> float:
        """How far the footprint may be off in the frame: ``prior_error_m`` plus a share of its size,
        plus the drop from the roof top to the eaves of a pitched roof, at the roof's distance."""
        d_m = max(1.0, float(pose.enu_m[2]) - b.height_m)
        size_m = float(np.sqrt(b.footprint_enu.area))
        drop = 0.35 * b.height_m if b.roof in ("gable", "hip") else 0.0  # eaves below height_m
        grow = drop / max(1.0, d_m - drop) * size_m / 2  # the footprint drawn at height_m looks larger
        return (s.prior_error_m + s.prior_error_frac * size_m + grow) * float(K[0, 0]) / d_m

    def _frame_mask(self, img, frame, buildings, K, dist, s, site_buildings=None):
        """The frame's roof mask (union over the target buildings seen in it) and their names."""
        h, w = img.shape[:2]
        camera = (K, dist) if dist is not None else None
        priors, others = [], []
        for b in buildings:
            p = footprint_prior(b, frame.pose, K, (w, h), dist)
            if p is not None:
                priors.append((b.name, p))
        for b in (site_buildings or []):
            p = footprint_prior(b, frame.pose, K, (w, h), dist)
            if p is not None:
                others.append((b.name, p))
        if not priors:
            prob = self.segment_image(img, s, None, camera)
            return self.mask_from_probability(prob, s, None), []
        out = np.zeros((h, w), bool)
        for name, p in priors:
            margin = self._margin_px(next(b for b in buildings if b.name == name), frame.pose, K, s)
            # certain background: the other buildings' footprints, eroded (a rough map), and every
            # pixel nearer to another footprint than to this one (the search stops half-way)
            erode = max(3, int(2 * margin))
            ex = np.zeros((h, w), bool)
            theirs = np.zeros((h, w), bool)
            for other, q in others:
                if other != name:
                    theirs |= q
                    ex |= cv2.erode(q.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (erode, erode))) > 0
            if theirs.any():
                d_own = cv2.distanceTransform((~p).astype(np.uint8), cv2.DIST_L2, 3)
                d_other = cv2.distanceTransform((~theirs).astype(np.uint8), cv2.DIST_L2, 3)
                ex |= d_other < d_own
            ex &= ~p
            prob = self.segment_image(img, s, p, camera, ex if ex.any() else None, margin)
            out |= self.mask_from_probability(prob, s, p)
        return out, [n for n, _ in priors]


def _check_image(image_bgr) -> np.ndarray:
    img = np.asarray(image_bgr)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.shape[0] < 8 or img.shape[1] < 8:
        raise UserError(f"expected an 8-bit colour image, got an array of shape {img.shape}")
    if img.shape[2] == 4:
        img = img[..., :3]
    if img.dtype != np.uint8:
        raise UserError(f"expected an 8-bit image, got {img.dtype}")
    return np.ascontiguousarray(img)
