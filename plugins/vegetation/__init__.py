"""Vegetation masks: the first step of the paper's gap pipeline (trees in the gap corrupt the
point cloud, so their pixels are masked before SfM and plane fitting).

The default backend is classical and needs no weights: the excess-green-minus-excess-red index
(Meyer and Neto 2008) on chromatic coordinates, ``ExGR = (2g - r - b) - (1.4r - g) > threshold`` (0.1) with green above blue,
with a small morphological opening, a closing and hole filling. ``backend="onnx:PATH"`` switches to an
ONNX segmenter (see ``uvrsab_gcs.models.OnnxMaskModel``), as in the other stages; ``model_path=PATH``, the
older spelling, is still taken (with a note) and means the same.
"""

from __future__ import annotations

from dataclasses import dataclass
import cv2
import numpy as np

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.image_masks import fill_holes, vegetation_mask
from uvrsab_gcs.models import OnnxMaskModel
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.overlay_legend import tinted, with_legend
from uvrsab_gcs.stages import Figure, Stage, StageOutput


def exgr_mask(image_bgr: np.ndarray, threshold: float = 0.1, open_px: int = 3, close_px: int = 7,
              fill_holes_frac: float = 0.01) -> np.ndarray:
    """Boolean vegetation mask from the ExGR index of a BGR image (``uvrsab_gcs.image_masks``).

    An opening removes isolated green pixels; a closing and the filling of holes smaller than
    ``fill_holes_frac`` of the image restore the dark gaps between leaves inside a crown (they
    fail the colour test but belong to the tree, and would otherwise leak into the point cloud).
    """
    mask = vegetation_mask(image_bgr, threshold).astype(np.uint8)
    if open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px)))
    if close_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE,
                                cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px)))
    if fill_holes_frac > 0:
        mask = fill_holes(mask, fill_holes_frac * mask.size)
    return mask > 0


@dataclass
class VegetationSettings:
    exgr_threshold: float = setting(0.1, "ExGR index above which a pixel is vegetation (higher: fewer pixels)",
                                    "index", minimum=-3.0, maximum=3.0)
    open_px: int = setting(3, "morphological opening that removes isolated green pixels (0 or 1: off)", "px",
                           minimum=0, maximum=101)
    close_px: int = setting(7, "morphological closing that joins the gaps between leaves (0 or 1: off)", "px",
                            minimum=0, maximum=101)
    fill_holes_frac: float = setting(0.01, "holes in a mask region smaller than this share of the frame are "
                                     "filled (0: off)", "fraction", minimum=0.0, maximum=1.0)
    backend: str = setting("classical", "classical (the ExGR index), or onnx:PATH (an ONNX segmenter)",
                           choices=("classical", "onnx:PATH"))
    model_path: str | None = setting(None, "deprecated: use backend=onnx:PATH (the same ONNX segmenter)")
    model_threshold: float = setting(0.5, "the ONNX segmenter's probability above which a pixel is vegetation",
                                     "fraction", minimum=0.0, maximum=1.0)


class VegetationStage(Stage):
    name = "vegetation"
    description = "vegetation mask per frame (ExGR index, or an ONNX segmenter)"
    version = "1"
    reads = ("frames", "frames.json")
    writes = ("masks/vegetation", "figures/vegetation_overlay.jpg")
    libraries = ("opencv-python-headless", "onnxruntime")
    Settings = VegetationSettings

    def run(self, ctx) -> StageOutput:
        s: VegetationSettings = ctx.settings
        backend, notes = backend_of(s)
        model = OnnxMaskModel(backend.partition(":")[2], threshold=s.model_threshold) if backend != "classical" else None
        frames = ctx.dataset.frames()
        if not frames:
            raise ValueError("the dataset holds no kept frames")
        fractions = []
        with ctx.dataset.writing_masks(self.name) as masks:
            for i, frame in enumerate(frames):
                img = ctx.dataset.frame_image(frame)
                mask = model.predict_mask(img) if model else exgr_mask(img, s.exgr_threshold, s.open_px, s.close_px, s.fill_holes_frac)
                masks.write(frame, mask)
                fractions.append(float(mask.mean()))
                ctx.progress((i + 1) / len(frames), frame.file)
        # the picture: the frame with the most vegetation, masked pixels tinted magenta
        k = int(np.argmax(fractions))
        img = ctx.dataset.frame_image(frames[k])
        mask = ctx.dataset.read_mask(self.name, frames[k])
        overlay = img.copy()
        overlay[mask] = (0.5 * overlay[mask] + 0.5 * np.array([255, 0, 255])).astype(np.uint8)
        legend = [(tinted((128, 128, 128), (255, 0, 255), 0.5), "vegetation mask (right half; left: the frame)")]
        picture = ctx.dataset.write_picture(self.name, "vegetation_overlay.jpg",
                                            with_legend(np.hstack([img, overlay]), legend))
        mean = float(np.mean(fractions))
        return StageOutput(figures={
            "frames_masked": Figure(len(frames), "frames", "frames with a vegetation mask"),
            "vegetation_fraction_mean": Figure(round(100 * mean, 2), "%", "mean share of vegetation pixels"),
            "backend": Figure(model.name if model else "exgr", "", "mask backend"),
        }, pictures=[picture], notes=notes)


def backend_of(s: VegetationSettings) -> tuple[str, list[str]]:
    """The backend to run (``classical`` or ``onnx:PATH``) and a note when it came from the
    deprecated ``model_path`` (the same as ``backend=onnx:PATH``; both naming different models is
    a mistake)."""
    if not s.model_path:
        return s.backend, []
    mapped = f"onnx:{s.model_path}"
    if s.backend not in ("classical", mapped):
        raise UserError(f"vegetation: model_path {s.model_path!r} and backend {s.backend!r} name different "
                        "models; give only backend=onnx:PATH")
    return mapped, [f"vegetation.model_path is deprecated: use vegetation.backend={mapped}"]
