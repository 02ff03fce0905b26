"""An onnxruntime NSE backend: a detector (YOLO-style boxes) or a segmenter (class masks) given by path.

Input: one NCHW float32 image (RGB scaled to 0..1), resized to the model's fixed input size (or
``input_size_px``). The output is read by its shape:

* boxes, YOLOv5/v8 style: ``(1, N, 4 + C)`` or ``(1, 4 + C, N)`` rows ``cx, cy, w, h`` (input
  pixels) then C class scores; with ``objectness=True`` (YOLOv5) a fifth column multiplies them;
* masks: ``(1, C, H, W)`` class scores or probabilities (softmax over C applied when they do
  not already sum to one).

``classes`` names the C outputs in order; a class counts as NSE when its name is in the NSE
vocabulary (``NSE_VOCABULARY``: AC units, tanks, solar/PV panels, vents, chimneys, boxes, dishes,
antennas, ladders, skylights, "unknown" superstructures ...); roof, background, tree, window,
dormer and the like do not. Boxes are filled as rectangles in the NSE mask (a detector gives no
outline), after non-maximum suppression.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.models import open_onnx_image_model

NSE_VOCABULARY = {
    "nse", "ac", "ac_unit", "air_conditioner", "airconditioner", "hvac", "water_tank", "tank", "cistern",
    "solar_panel", "solar", "pv", "pv_module", "photovoltaic", "vent", "ventilator", "exhaust", "chimney",
    "box", "cylinder", "dish", "satellite_dish", "antenna", "ladder", "skylight", "unknown", "superstructure",
    "pipe", "duct", "machine_room", "equipment",
}


def is_nse_class(name: str) -> bool:
    key = name.strip().lower().replace(" ", "_").replace("-", "_")
    return key in NSE_VOCABULARY


@dataclass
class OnnxNseDetector:
    path: str
    classes: tuple[str, ...] = ()
    score_threshold: float = 0.4
    iou_threshold: float = 0.5
    objectness: bool = False
    input_size_px: tuple[int, int] | None = None  # (width, height)
    name: str = field(default="onnx", init=False)

    def __post_init__(self):
        p = Path(self.path)
        self._session, self._input, fixed = open_onnx_image_model(p, "NSE model")
        self.input_size_px = self.input_size_px or fixed
        if not self.classes:
            raise UserError("the NSE model needs its class names (setting onnx_classes, comma-separated)", p)
        self._nse = np.array([is_nse_class(c) for c in self.classes])
        if not self._nse.any():
            raise UserError(f"none of the model's classes ({', '.join(self.classes)}) is a rooftop object", p)
        self.name = f"onnx:{p.name}"

    def _run(self, image_bgr: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
        rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
        size = self.input_size_px or (rgb.shape[1], rgb.shape[0])
        x = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        x = np.ascontiguousarray(x.transpose(2, 0, 1)[None])
        return np.asarray(self._session.run(None, {self._input: x})[0]), size

    def predict_mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """Boolean NSE mask with the image's height and width."""
        h, w = image_bgr.shape[:2]
        out, size = self._run(image_bgr)
        c = len(self.classes)
        if out.ndim == 4 and out.shape[0] == 1 and out.shape[1] == c:
            return self._from_masks(out[0], (w, h))
        if out.ndim == 3 and out.shape[0] == 1:
            extra = 5 if self.objectness else 4
            rows = out[0]
            if rows.shape[-1] != extra + c and rows.shape[0] == extra + c:
                rows = rows.T
            if rows.shape[-1] == extra + c:
                return self._from_boxes(rows, size, (w, h))
        raise UserError(f"model output has shape {tuple(out.shape)}: expected (1, {c}, H, W) masks or "
                        f"(1, N, {4 + c}) boxes for {c} classes", self.path)

    def _from_masks(self, scores: np.ndarray, size_wh) -> np.ndarray:
        s = scores.astype(np.float64)
        if not np.allclose(s.sum(0), 1.0, atol=1e-3):
            s = np.exp(s - s.max(0))
            s /= s.sum(0)
        nse_prob = s[self._nse].sum(0)
        mask = (nse_prob > 0.5).astype(np.uint8)
        return cv2.resize(mask, size_wh, interpolation=cv2.INTER_NEAREST) > 0

    def _from_boxes(self, rows: np.ndarray, in_size, size_wh) -> np.ndarray:
        extra = 5 if self.objectness else 4
        scores = rows[:, extra:] * (rows[:, 4:5] if self.objectness else 1.0)
        cls = scores.argmax(1)
        best = scores[np.arange(len(rows)), cls]
        keep = (best >= self.score_threshold) & self._nse[cls]
        w, h = size_wh
        sx, sy = w / in_size[0], h / in_size[1]
        boxes = []
        for (cx, cy, bw, bh), score in zip(rows[keep, :4], best[keep]):
            boxes.append(([float((cx - bw / 2) * sx), float((cy - bh / 2) * sy), float(bw * sx), float(bh * sy)],
                          float(score)))
        mask = np.zeros((h, w), np.uint8)
        if boxes:
            idx = cv2.dnn.NMSBoxes([b for b, _ in boxes], [sc for _, sc in boxes], self.score_threshold,
                                   self.iou_threshold)
            for i in np.asarray(idx).ravel():
                x, y, bw, bh = boxes[int(i)][0]
                x0, y0 = max(0, int(round(x))), max(0, int(round(y)))
                x1, y1 = min(w, int(round(x + bw))), min(h, int(round(y + bh)))
                mask[y0:y1, x0:x1] = 1
        return mask > 0
