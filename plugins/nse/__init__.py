"""Rooftop non-structural elements (NSE: AC units, water tanks, solar panels, vents, boxes) on the mosaic.

One interface, ``NseStage.detect(image_bgr, roof_mask, settings=None, m_per_px=None,
height_above_roof_m=None, valid=None) -> bool mask``, two backends:

* ``classical`` (default, no weights, see ``classical``): colour outliers inside the roof
  segment, shadows excluded, solar-panel colours, plus (when the ``sfm`` stage has run) points
  standing more than ``min_height_m`` and their roof's own noise above that roof's plane (each
  roof region of the mosaic its own plane, see ``height_map_from_points``);
* ``learned``: the shipped U-Net's object class (see ``learned``), trained on the project's own
  labelled renders (``python -m plugins.roof_mask.train_learned``);
* ``onnx:PATH``: a detector (YOLO-style boxes) or a segmenter (class masks) run with onnxruntime,
  its classes (``onnx_classes``) mapped onto NSE (see ``onnx_backend``).

The stage reads the mosaic and its roof mask from ``stitch`` and writes ``stitch/nse_mask.png``
(255 = NSE, the mosaic's size), ``nse.json`` (with each object's kind, outline, area and height
above the roof where the SfM points give one: ``objects``) and ``figures/nse_overlay.jpg``. The roof mask must be
measured (the ``roof_mask`` stage's masks fused by ``stitch``): without one the stage records a
failure saying what to run, never a figure on the site outline (a rough map).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from uvrsab_gcs.artefacts import ArtefactError
from uvrsab_gcs.artefacts.mosaic import Mosaic
from uvrsab_gcs.artefacts.nse_objects import NseObjects
from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.image_masks import boundary_px, edge_sigma_px  # the outline's error: the area's 1 sigma
from uvrsab_gcs.overlay_legend import tinted, with_legend
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, Stage, StageOutput, make_settings

from .classical import ClassicalNseSettings, detect_classical
from .learned import WORK_M_PER_PX, LearnedNseDetector
from .objects import nse_object_list
from .onnx_backend import OnnxNseDetector


@dataclass
class NseSettings:
    backend: str = setting("classical", "classical (colour, shadow and height tests), learned (the shipped U-Net; "
                           "learned:PATH another of its kind), or onnx:PATH (a detector or segmenter)",
                           choices=("classical", "learned", "learned:PATH", "onnx:PATH"))
    onnx_classes: tuple[str, ...] = setting((), "the ONNX model's class names in output order, comma-separated")
    onnx_score_threshold: float = setting(0.4, "the ONNX model's score above which an object counts", "fraction",
                                          minimum=0.0, maximum=1.0)
    onnx_objectness: bool = setting(False, "the ONNX model's rows carry an objectness column (YOLOv5)")
    colour_sigmas: float = setting(4.0, "robust sigmas from the roof's colour that make an object", "sigma",
                                   minimum=0.5, maximum=50.0)
    min_sigma: float = setting(3.0, "floor on the roof lightness's spread", "CIELAB L", minimum=0.0, maximum=100.0)
    min_chroma_sigma: float = setting(1.5, "floor on the spread of CIELAB a and b (a uniform roof's MAD can be 0)",
                                      "CIELAB", minimum=0.0, maximum=100.0)
    shadow_ratio_range: tuple[float, float] = setting((0.35, 0.85), "lightness of a shadow over the lit roof's "
                                                      "(low,high)", "ratio", minimum=0.0, maximum=1.0)
    shadow_chroma_sigmas: float = setting(3.0, "a shadow's colour within this many robust sigmas of the roof's",
                                          "sigma", minimum=0.0, maximum=50.0)
    min_area_m2: float = setting(0.15, "smallest object", "m²", minimum=0.0, maximum=1000.0)
    smooth_m: float = setting(0.02, "Gaussian sigma of the smoothing before the colour test", "m", minimum=0.0,
                              maximum=1.0)
    open_m: float = setting(0.2, "parts narrower than this are not objects (slivers along the roof edge)", "m",
                            minimum=0.0, maximum=5.0)
    close_m: float = setting(0.12, "gaps narrower than this inside an object are closed", "m", minimum=0.0,
                             maximum=5.0)
    edge_margin_m: float = setting(0.10, "the roof's own border (parapet, segmentation edge) is not an object", "m",
                                   minimum=0.0, maximum=5.0)
    use_height: bool = setting(True, "points of sfm/points.ply above the roof plane are objects")
    min_height_m: float = setting(0.3, "height test: points this far above their roof's plane (and its noise) are "
                                  "objects", "m", minimum=0.0, maximum=20.0)
    blue_margin: float | None = setting(2.0, "solar-panel cue: CIELAB b this far below the roof's and neutral's "
                                        "(none: off)", "CIELAB b", minimum=0.0, maximum=100.0)
    neutral_roof_chroma: float | None = setting(4.0, "solar-panel cue on roofs at least this chromatic (none: off)",
                                                "CIELAB", minimum=0.0, maximum=150.0)
    neutral_frac: float = setting(0.35, "chroma per lightness, relative to the roof's, below which a pixel is "
                                  "neutral", "fraction", minimum=0.0, maximum=1.0)
    tile_region_m2: float | None = setting(4.0, "a found region this large of tile/brick colour is roof (a dormer; "
                                           "none: off)", "m²", minimum=0.0, maximum=10000.0)
    outline_tolerance_m: float | None = setting(0.3, "a solar array's outline: a polygon this close to its found "
                                                "parts (none: off)", "m", minimum=0.0, maximum=5.0)
    array_rect_fill: float | None = setting(0.8, "an array filling this share of its minimum-area rectangle is "
                                            "that rectangle (none: off)", "fraction", minimum=0.0, maximum=1.0)
    array_edge_m: float | None = setting(0.2, "an array grows this far into pixels off the roof's colour (its "
                                         "frame; none: off)", "m", minimum=0.0, maximum=5.0)


def classical_settings(s: NseSettings) -> ClassicalNseSettings:
    names = {f.name for f in dataclasses.fields(ClassicalNseSettings)}
    vals = {k: v for k, v in dataclasses.asdict(s).items() if k in names}
    vals["shadow_ratio_range"] = tuple(vals["shadow_ratio_range"])
    return ClassicalNseSettings(**vals)


def roof_plane_fit(e: np.ndarray, n: np.ndarray, z: np.ndarray, iterations: int = 5) -> tuple[np.ndarray, float]:
    """Robust plane z = a e + b n + c through one roof's points: least squares on the points within
    three robust sigmas of the current plane, started from the median height (objects and stray
    points do not pull it). Returns the coefficients (a, b, c) and the residuals' robust sigma (m)."""
    coef = np.array([0.0, 0.0, float(np.median(z))])
    design = np.column_stack([e, n, np.ones_like(e)])
    resid = z - design @ coef
    sigma = max(0.01, 1.4826 * float(np.median(np.abs(resid))))
    for _ in range(iterations):
        keep = np.abs(resid) < 3.0 * sigma
        if keep.sum() < 10:
            break
        coef = np.linalg.lstsq(design[keep], z[keep], rcond=None)[0]
        resid = z - design @ coef
        sigma = max(0.01, 1.4826 * float(np.median(np.abs(resid[np.abs(resid) < 3.0 * sigma]))))
    return coef, sigma


def height_map_by_model(xyz: np.ndarray, models: np.ndarray, roof: np.ndarray,
                        enu_from_canvas: np.ndarray) -> np.ndarray | None:
    """``height_map_from_points`` for each SfM model of the cloud (``models``: each point's) on its
    own (models placed apart by the log's noise put one roof at slightly different heights:
    together, the higher copy would read as objects), then the highest reading per pixel."""
    maps = [height_map_from_points(xyz[models == k], roof, enu_from_canvas) for k in np.unique(models)]
    maps = [m for m in maps if m is not None]
    if not maps:
        return None
    with np.errstate(invalid="ignore"):
        return np.fmax.reduce(maps) if len(maps) > 1 else maps[0]


def height_map_from_points(xyz: np.ndarray, roof: np.ndarray, enu_from_canvas: np.ndarray,
                           splat_m: float = 0.25, noise_sigmas: float = 4.0, min_points: int = 3,
                           support_m: float = 0.6, edge_margin_m: float = 0.5) -> np.ndarray | None:
    """Height above the roof plane (metres) per mosaic pixel from ENU points, NaN where no point.

    Each roof region (a connected part of ``roof``: two roofs of a pair stand at different
    heights) has its own plane, fitted robustly to the points that fall on it. A point counts as
    standing on the roof only when it is above the plane by more than ``noise_sigmas`` times that
    roof's own scatter (a sparse cloud from small frames is noisy) and at least ``min_points``
    such points lie within ``support_m`` of each other (one stray point is not an object); points
    within ``edge_margin_m`` of the roof's border (parapets, facade tops, the mask's edge) are
    left out. Those points are splatted over ``splat_m`` around them; the other roof points
    read 0 (on the plane)."""
    A = np.asarray(enu_from_canvas, float)
    x = (xyz[:, 0] - A[0, 2]) / A[0, 0]
    y = (xyz[:, 1] - A[1, 2]) / A[1, 1]
    h, w = roof.shape
    inside = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    if inside.sum() < 20:
        return None
    mpp = abs(float(A[0, 0]))
    margin = int(round(edge_margin_m / mpp))
    core = roof.astype(np.uint8)
    if margin > 0:
        core = cv2.erode(core, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1)))
    n_regions, regions = cv2.connectedComponents(roof.astype(np.uint8), connectivity=8)
    xi, yi, pts = x[inside].astype(int), y[inside].astype(int), xyz[inside]
    region = regions[yi, xi]
    in_core = core[yi, xi] > 0
    out = np.full((h, w), np.nan, np.float32)
    r = max(1, int(round(splat_m / mpp)))
    fitted = 0
    for k in range(1, n_regions):
        on = (region == k) & in_core
        if on.sum() < 20:
            continue
        fitted += 1
        e, nn, z = pts[on, 0], pts[on, 1], pts[on, 2]
        coef, sigma = roof_plane_fit(e, nn, z)
        height = z - (coef[0] * e + coef[1] * nn + coef[2])
        u, v = xi[on], yi[on]
        out[v, u] = np.fmax(out[v, u], 0.0)
        tall = height > noise_sigmas * sigma
        if tall.sum() < min_points:
            continue
        near = cKDTree(np.column_stack([e[tall], nn[tall]]))
        supported = np.array([len(c) for c in near.query_ball_point(near.data, support_m)]) >= min_points
        for uu, vv, hh in zip(u[tall][supported], v[tall][supported], height[tall][supported]):
            win = out[max(0, vv - r):vv + r + 1, max(0, uu - r):uu + r + 1]
            np.fmax(win, hh, out=win)
    return out if fitted else None




class NseStage(Stage):
    name = "nse"
    description = "rooftop objects (NSE) on the roof mosaic: classical colour/shadow/height test, or an ONNX model"
    version = "9"  # 9: nse.json schema 2, the objects (kind, outline, area, height above the roof)
    reads = (Mosaic.IMAGE, Mosaic.FILE)
    optional_reads = (Mosaic.ROOF_MASK, SfmCloud.FILE)  # no measured roof mask: a recorded failure
    writes = (NseObjects.MASK, NseObjects.FILE, "figures/nse_overlay.jpg")
    modes = ("roof",)
    libraries = ("opencv-python-headless", "onnxruntime")
    Settings = NseSettings

    def settings_of(self, settings: Any) -> NseSettings:
        if settings is None:
            return NseSettings()
        if isinstance(settings, NseSettings):
            return settings
        return make_settings(NseSettings, dict(settings), self.name)

    def model_of(self, s: NseSettings):
        if s.backend == "classical":
            return None
        kind, sep, path = s.backend.partition(":")
        cache = self.__dict__.setdefault("_models", {})
        if kind == "learned" and (not sep or path):
            if ("learned", path) not in cache:
                cache[("learned", path)] = LearnedNseDetector(path or None)
            return cache[("learned", path)]
        if kind != "onnx" or not sep or not path:
            raise UserError(f"nse backend must be 'classical', 'learned', 'learned:PATH' or 'onnx:PATH', "
                            f"not {s.backend!r}")
        key = (path, tuple(s.onnx_classes), s.onnx_score_threshold, s.onnx_objectness)
        if key not in cache:
            cache[key] = OnnxNseDetector(path, tuple(s.onnx_classes), s.onnx_score_threshold,
                                         objectness=s.onnx_objectness)
        return cache[key]

    def detect(self, image_bgr: np.ndarray, roof_mask: np.ndarray | None, settings: Any = None,
               m_per_px: float | None = None, height_above_roof_m: np.ndarray | None = None,
               valid: np.ndarray | None = None) -> np.ndarray:
        """Bool NSE mask of the image's size, inside ``roof_mask`` (None: the whole image)."""
        s = self.settings_of(settings)
        img = np.asarray(image_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise UserError("the NSE detector takes an 8-bit BGR image")
        roof = np.ones(img.shape[:2], bool) if roof_mask is None else np.asarray(roof_mask) > 0
        if roof.shape != img.shape[:2]:
            raise UserError(f"the roof mask is {roof.shape[1]}x{roof.shape[0]}, the image "
                            f"{img.shape[1]}x{img.shape[0]}")
        model = self.model_of(s)
        if isinstance(model, LearnedNseDetector):
            found = model.predict_mask(img, m_per_px, s.min_area_m2) & roof
            return found if valid is None else found & np.asarray(valid, bool)
        if model is not None:
            found = model.predict_mask(img) & roof
            return found if valid is None else found & np.asarray(valid, bool)
        return detect_classical(img, roof, m_per_px, classical_settings(s),
                                height_above_roof_m if s.use_height else None, valid)

    def run(self, ctx) -> StageOutput:
        s: NseSettings = ctx.settings
        ds = ctx.dataset
        mosaic = Mosaic.load(ds)
        roof = mosaic.measured_roof(ds, self.name)
        image = Mosaic.read_image(ds)
        notes = []
        height = None
        if s.use_height and SfmCloud.exists(ds) and mosaic.enu_from_canvas:
            try:
                cloud = SfmCloud.load(ds)
                height = height_map_by_model(cloud.points, cloud.model_ids(), roof, np.asarray(mosaic.enu_from_canvas))
            except ArtefactError as exc:
                notes.append(f"{exc}: colour test only")
            if height is None:
                notes.append("too few SfM points on the roof for the height test: colour test only")
        ctx.progress(0.2, "detecting")
        nse = self.detect(image, roof, s, mosaic.m_per_px, height, image.any(axis=2))
        # an object's edge: quantisation, the mosaic's misfit and the detector's own scale (classical: its
        # closing radius; learned: half a pixel of the scale it worked at)
        mpp = mosaic.m_per_px
        edge_sigma = edge_sigma_px(mosaic.rmse_px, self.detector_edge_px(s, mpp))
        found = self.objects_found(nse, roof, mosaic, s, height is not None, edge_sigma)
        found.items = nse_object_list(nse, image, roof, mpp, mosaic.enu_from_canvas, height)
        found.save(ds, by=self.name, mask=nse)
        picture = ds.write_picture(self.name, "nse_overlay.jpg", overlay_picture(image, roof, nse))
        return StageOutput(figures=nse_figures(found, mosaic, edge_sigma), pictures=[picture], notes=notes)

    def detector_edge_px(self, s: NseSettings, mpp: float | None) -> float:
        if s.backend == "classical":
            return s.close_m / mpp if mpp else 0.0
        if isinstance(self.model_of(s), LearnedNseDetector) and mpp:
            return 0.5 * max(1.0, WORK_M_PER_PX / mpp)
        return 0.0

    def objects_found(self, nse: np.ndarray, roof: np.ndarray, mosaic: Mosaic, s: NseSettings,
                      height_test: bool, edge_sigma: float) -> NseObjects:
        """What the NSE mask holds: objects, pixels, outlines and their 1-sigma edge error."""
        mpp = mosaic.m_per_px
        area_px = int(nse.sum())
        return NseObjects(backend="classical" if s.backend == "classical" else self.model_of(s).name,
                          height_test=height_test,
                          objects=cv2.connectedComponents(nse.astype(np.uint8), connectivity=8)[0] - 1,
                          nse_px=area_px, nse_boundary_px=boundary_px(nse), edge_sigma_px=round(edge_sigma, 3),
                          roof_px=int(roof.sum()), roof_boundary_px=boundary_px(roof),
                          nse_area_m2=None if mpp is None else area_px * mpp * mpp)


def nse_figures(found: NseObjects, mosaic: Mosaic, edge_sigma: float) -> dict[str, Figure]:
    mpp = mosaic.m_per_px
    return {
        "objects": Figure(found.objects, "objects", "connected NSE regions on the roof"),
        "nse_area_m2": Figure(None if mpp is None else round(found.nse_px * mpp * mpp, 3), "m2", "NSE area on the roof",
                              **mosaic.area_provenance()),
        "nse_area_uncertainty_m2": Figure(None if mpp is None else round(edge_sigma * found.nse_boundary_px * mpp * mpp,
                                                                          3),
                                          "m2", "1 sigma: the objects' outlines (their boundary pixels) each "
                                          f"{edge_sigma:.1f} px off (half a pixel, the mosaic's misfit, the "
                                          "detector's closing)"),
        "backend": Figure(found.backend, "", "NSE backend"),
        "height_test": Figure("yes" if found.height_test else "no", "", "SfM height above the roof used"),
    }


def overlay_picture(mosaic: np.ndarray, roof: np.ndarray, nse: np.ndarray) -> np.ndarray:
    """The mosaic with the objects tinted red and the roof's outline in green, and a legend."""
    overlay = mosaic.copy()
    overlay[nse] = (0.4 * overlay[nse] + 0.6 * np.array([0, 0, 255])).astype(np.uint8)
    contours, _ = cv2.findContours(roof.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(overlay, contours, -1, (0, 255, 0), max(2, overlay.shape[1] // 800))
    side = max(overlay.shape[:2])
    if side > 2000:
        overlay = cv2.resize(overlay, None, fx=2000 / side, fy=2000 / side, interpolation=cv2.INTER_AREA)
    return with_legend(overlay, [(tinted((128, 128, 128), (0, 0, 255), 0.6), "rooftop objects (NSE) found"),
                                 ((0, 255, 0), "roof outline (measured roof mask)")],
                       outline=("roof outline (measured roof mask)",))
