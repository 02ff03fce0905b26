"""Optional learned-model backends behind one small interface: image in, mask out.

The defaults are classical and need no weights. A learned model (a LEDNet or U-Net roof
segmenter, a vegetation segmenter exported from any framework) is an ONNX file the user gives by
path; it is run with onnxruntime on the CPU. Nothing is ever downloaded.

``OnnxMaskModel`` expects one image input, NCHW float32 (RGB scaled to 0..1, optionally
normalised by ``mean``/``std``), and one output of shape (1, 1, H, W) or (1, C, H, W) (for C
classes the mask is ``argmax == positive_class``; for one channel, ``> threshold``). The output
is resized back to the input image.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from .errors import UserError


def open_onnx_session(path: str | Path, what: str = "model"):
    """An onnxruntime CPU session for the ONNX file at ``path``; ``UserError`` naming the file
    (``what`` names the model) when it is missing or not a loadable model."""
    import onnxruntime as ort

    p = Path(path)
    if not p.is_file():
        raise UserError(f"{what} file not found", p)
    try:
        return ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for bad files
        raise UserError(f"not a loadable ONNX model ({str(exc).splitlines()[0][:200]})", p) from None


def open_onnx_image_model(path: str | Path, what: str = "model"):
    """An onnxruntime CPU session for a model with one NCHW image input: ``(session, input name,
    (width, height) of a fixed input or None)``; ``UserError`` naming the file otherwise."""
    p = Path(path)
    session = open_onnx_session(p, what)
    inputs = session.get_inputs()
    if len(inputs) != 1 or len(inputs[0].shape) != 4:
        raise UserError("expected an ONNX model with one NCHW image input", p)
    shape = inputs[0].shape
    fixed = (shape[3], shape[2]) if isinstance(shape[2], int) and isinstance(shape[3], int) else None
    return session, inputs[0].name, fixed


def image_tensor(image_bgr: np.ndarray, size_px: tuple[int, int] | None, mean, std, layout: str = "nchw") -> np.ndarray:
    """An image as a model's input: RGB scaled to 0..1, resized to ``size_px`` (width, height;
    None: as it is), less ``mean`` over ``std``; a contiguous float32 (1, 3, H, W) array, or
    (1, H, W, 3) for ``layout="nhwc"``."""
    rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
    if size_px:
        rgb = cv2.resize(rgb, size_px, interpolation=cv2.INTER_AREA)
    x = (rgb.astype(np.float32) / 255.0 - np.float32(mean)) / np.float32(std)
    return np.ascontiguousarray(x[None] if layout == "nhwc" else x.transpose(2, 0, 1)[None])


class MaskModel(Protocol):
    name: str

    def predict_mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """A boolean mask with the image's height and width."""


@dataclass
class OnnxMaskModel:
    path: str
    input_size_px: tuple[int, int] | None = None  # (width, height); None: the model's or the image's
    threshold: float = 0.5
    positive_class: int = 1
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    name: str = field(default="onnx", init=False)

    def __post_init__(self):
        p = Path(self.path)
        self._session, self._input, fixed = open_onnx_image_model(p)
        self.input_size_px = self.input_size_px or fixed
        self.name = f"onnx:{p.name}"

    def predict_mask(self, image_bgr: np.ndarray) -> np.ndarray:
        h, w = image_bgr.shape[:2]
        x = image_tensor(image_bgr, self.input_size_px, self.mean, self.std)
        out = np.asarray(self._session.run(None, {self._input: x})[0])
        if out.ndim != 4 or out.shape[0] != 1:
            raise UserError(f"model output has shape {out.shape}, expected (1, C, H, W)", self.path)
        if out.shape[1] == 1:
            mask = out[0, 0] > self.threshold
        else:
            mask = np.argmax(out[0], axis=0) == self.positive_class
        if mask.shape != (h, w):
            mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        return mask


# -- the shipped learned segmenter (issue 28): roof and rooftop objects in one small U-Net ----------

LEARNED_DIR = Path(__file__).with_name("learned")
LEARNED_MODEL = LEARNED_DIR / "roof_nse_unet.onnx"  # rebuilt by python -m plugins.roof_mask.train_learned
LEARNED_CLASSES = ("other", "roof", "nse")
LEARNED_STRIDE_PX = 8  # the net halves its input three times: sides padded to a multiple of this


class LearnedSegmenter:
    """The shipped U-Net (or one of its kind at ``path``): one NCHW float32 input (RGB on 0..1, any
    height and width that are multiples of ``LEARNED_STRIDE_PX``), one (1, 3, H, W) output of logits
    over ``LEARNED_CLASSES``. ``probabilities(image_bgr, max_side_px)`` runs it on the image scaled
    down so its longest side is at most ``max_side_px`` (never up), padded by reflection, and returns
    the softmax (3, H, W) at the image's size. A file that is not such a model is a ``UserError``
    naming it (the CLI's exit 2)."""

    def __init__(self, path: str | Path = LEARNED_MODEL):
        self.path = Path(path)
        self.session, self.input_name, _ = open_onnx_image_model(self.path, "learned segmenter")
        inp = self.session.get_inputs()[0]
        if "float" not in inp.type or (isinstance(inp.shape[1], int) and inp.shape[1] != 3):
            raise UserError(f"expected a float RGB input (1, 3, H, W), the model takes {inp.type} {list(inp.shape)}",
                            self.path)
        outs = self.session.get_outputs()
        chans = outs[0].shape[1] if outs and len(outs[0].shape) == 4 else None
        if chans != len(LEARNED_CLASSES):
            raise UserError(f"expected one output (1, {len(LEARNED_CLASSES)}, H, W) over "
                            f"{', '.join(LEARNED_CLASSES)}, the model gives {[list(o.shape) for o in outs]}", self.path)
        self.name = "learned" if self.path == LEARNED_MODEL else f"learned:{self.path.name}"

    def probabilities(self, image_bgr: np.ndarray, max_side_px: int | None = None) -> np.ndarray:
        h, w = image_bgr.shape[:2]
        scale = min(1.0, max_side_px / max(h, w)) if max_side_px else 1.0
        img = image_bgr if scale == 1.0 else cv2.resize(image_bgr, (max(8, round(w * scale)), max(8, round(h * scale))),
                                                        interpolation=cv2.INTER_AREA)
        sh, sw = img.shape[:2]
        s = LEARNED_STRIDE_PX
        padded = cv2.copyMakeBorder(img, 0, -sh % s, 0, -sw % s, cv2.BORDER_REFLECT_101)
        x = image_tensor(padded, None, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        try:
            logits = np.asarray(self.session.run(None, {self.input_name: x})[0], np.float32)[0, :, :sh, :sw]
        except Exception as exc:  # onnxruntime's own exception types
            raise UserError(f"the model failed on a {x.shape} input ({str(exc).splitlines()[0][:160]})",
                            self.path) from None
        e = np.exp(logits - logits.max(axis=0, keepdims=True))
        p = e / e.sum(axis=0, keepdims=True)
        if (sh, sw) != (h, w):
            p = np.stack([cv2.resize(c, (w, h), interpolation=cv2.INTER_LINEAR) for c in p])
        return p.astype(np.float32)
