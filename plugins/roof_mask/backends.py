"""Pre-processing (undistortion, CLAHE), the ONNX backend and test-time augmentation.

The ONNX backend runs a LEDNet-style (or any) roof segmenter from a path the user gives: one
image input, NCHW (or NHWC with ``layout="nhwc"``) float32, RGB scaled to 0..1 then normalised by
``mean``/``std``, resized to ``input_size_px`` (width, height; default the model's fixed size or
the image's); one output (1, C, H, W) (or (1, H, W) / (1, H, W, C) with ``layout="nhwc"``).
``output``: ``sigmoid`` (one channel of logits), ``probability`` (one channel already in 0..1),
``softmax`` (C channels of logits; channel ``roof_channel`` is the roof), ``auto`` (one channel:
probability when it lies in 0..1, else sigmoid; C channels: softmax).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.models import LearnedSegmenter, image_tensor, open_onnx_session
from uvrsab_gcs.undistort import redistort_maps
from uvrsab_gcs.undistort import undistort_maps as frame_to_pinhole_maps

OUTPUT_KINDS = ("auto", "sigmoid", "probability", "softmax")


def clahe(image_bgr: np.ndarray, clip_limit: float = 2.0, tiles: int = 8) -> np.ndarray:
    """Contrast-limited histogram equalisation of the lightness (Lab L channel)."""
    lab = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2LAB)
    lab[..., 0] = cv2.createCLAHE(clipLimit=clip_limit, tileGridSize=(tiles, tiles)).apply(lab[..., 0])
    return cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)


def undistort_maps(K: np.ndarray, dist, size_px: tuple[int, int]):
    """Maps from the undistorted image to the frame and back (same K, same size), or None when
    the camera has no distortion."""
    fwd = frame_to_pinhole_maps(K, dist, size_px)
    return None if fwd is None else (fwd, redistort_maps(K, dist, size_px))


def tta_average(fn: Callable[[np.ndarray], np.ndarray], image: np.ndarray,
                prior: np.ndarray | None = None, threads: int = 1) -> np.ndarray:
    """Mean of ``fn`` over 4 rotations x (none, horizontal, vertical flip) of ``image`` (and of
    ``prior``), each result turned back: 8 distinct views of the dihedral group (a rotation by 180
    degrees of a horizontal flip is a vertical flip, so 4 rotations x 2 flips = 8 views).
    ``threads`` > 1: the views run side by side on that many threads (OpenCV and onnxruntime let
    go of Python's lock; OpenCV's random generator is per thread); the sum in the same order."""
    views = [(flip, k) for flip in (False, True) for k in range(4)]

    def one(view):
        flip, k = view
        im_f = image[:, ::-1] if flip else image
        pr_f = None if prior is None else (prior[:, ::-1] if flip else prior)
        im = np.ascontiguousarray(np.rot90(im_f, k))
        pr = None if pr_f is None else np.ascontiguousarray(np.rot90(pr_f, k))
        out = np.rot90(fn(im, pr), -k)
        return out[:, ::-1] if flip else out

    if threads > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(int(threads), len(views))) as pool:
            outs = list(pool.map(one, views))
    else:
        outs = [one(v) for v in views]
    acc = np.zeros(image.shape[:2], np.float32)
    for out in outs:
        acc += out
    return acc / len(outs)


class OnnxRoofModel:
    """An ONNX roof segmenter (see the module docstring); ``probability(image_bgr)`` -> float32 map."""

    def __init__(self, path: str | Path, input_size_px: tuple[int, int] | None = None,
                 mean: tuple[float, float, float] = (0.485, 0.456, 0.406),
                 std: tuple[float, float, float] = (0.229, 0.224, 0.225), output: str = "auto",
                 roof_channel: int = 1, layout: str = "nchw"):
        self.path = Path(path)
        if output not in OUTPUT_KINDS:
            raise UserError(f"onnx output must be one of {', '.join(OUTPUT_KINDS)}, not {output!r}")
        if layout not in ("nchw", "nhwc"):
            raise UserError(f"onnx layout must be nchw or nhwc, not {layout!r}")
        self.session = open_onnx_session(self.path, "ONNX model")
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        if len(ins) != 1 or len(ins[0].shape) != 4:
            raise UserError(f"expected one 4-D image input, the model has {len(ins)} input(s) "
                            f"{[list(i.shape) for i in ins]}", self.path)
        if "float" not in ins[0].type:
            raise UserError(f"expected a float32 image input, the model takes {ins[0].type}", self.path)
        if len(outs) < 1:
            raise UserError("the model has no output", self.path)
        self.input_name = ins[0].name
        shape = ins[0].shape
        chan = shape[1] if layout == "nchw" else shape[3]
        if isinstance(chan, int) and chan != 3:
            raise UserError(f"expected a 3-channel (RGB) input, the model's input has {chan} channels "
                            f"(shape {list(shape)}; try layout nhwc?)", self.path)
        hw = (shape[2], shape[3]) if layout == "nchw" else (shape[1], shape[2])
        fixed = (hw[1], hw[0]) if all(isinstance(x, int) for x in hw) else None
        if input_size_px and fixed and tuple(input_size_px) != fixed:
            raise UserError(f"input_size_px {tuple(input_size_px)} does not match the model's fixed input "
                            f"{fixed} (width, height)", self.path)
        self.input_size_px = tuple(input_size_px) if input_size_px else fixed
        self.mean, self.std = np.float32(mean), np.float32(std)
        self.output, self.roof_channel, self.layout = output, int(roof_channel), layout
        self.name = f"onnx:{self.path.name}"

    def probability(self, image_bgr: np.ndarray) -> np.ndarray:
        h, w = image_bgr.shape[:2]
        x = image_tensor(image_bgr, self.input_size_px, self.mean, self.std, self.layout)
        try:
            out = np.asarray(self.session.run(None, {self.input_name: x})[0], np.float32)
        except Exception as exc:
            raise UserError(f"the model failed on a {x.shape} input ({str(exc).splitlines()[0][:160]})",
                            self.path) from None
        prob = self._roof_channel(out)
        if prob.shape != (h, w):
            prob = cv2.resize(prob, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.clip(prob, 0.0, 1.0).astype(np.float32)

    def _roof_channel(self, out: np.ndarray) -> np.ndarray:
        if out.ndim == 3:  # (1, H, W): one channel
            out = out[:, None] if self.layout == "nchw" else out[..., None]
        if out.ndim != 4 or out.shape[0] != 1:
            raise UserError(f"model output has shape {list(out.shape)}, expected (1, C, H, W)"
                            f"{' or (1, H, W, C)' if self.layout == 'nhwc' else ''}", self.path)
        chans = out[0] if self.layout == "nchw" else np.moveaxis(out[0], -1, 0)
        c = chans.shape[0]
        if c == 1:
            v = chans[0]
            kind = self.output
            if kind == "softmax":
                raise UserError("output softmax needs 2 or more channels, the model gives 1", self.path)
            if kind == "auto":
                kind = "probability" if float(v.min()) >= 0.0 and float(v.max()) <= 1.0 else "sigmoid"
            return v if kind == "probability" else 1.0 / (1.0 + np.exp(-v))
        if not 0 <= self.roof_channel < c:
            raise UserError(f"roof_channel {self.roof_channel} is out of range: the model gives {c} channels",
                            self.path)
        if self.output in ("sigmoid", "probability"):
            v = chans[self.roof_channel]
            return v if self.output == "probability" else 1.0 / (1.0 + np.exp(-v))
        e = np.exp(chans - chans.max(axis=0, keepdims=True))
        return e[self.roof_channel] / e.sum(axis=0)


class LearnedRoofModel:
    """The shipped U-Net (``uvrsab_gcs.models.LearnedSegmenter``) as a roof segmenter: the roof's
    probability is that of roof plus that of a rooftop object (an object stands on the roof, and
    the roof's area and outline include it), on the image scaled to ``work_px`` at the most."""

    def __init__(self, path, work_px: int = 640):
        self.model = LearnedSegmenter(path)
        self.work_px = int(work_px)
        self.name = self.model.name

    def probability(self, image_bgr: np.ndarray) -> np.ndarray:
        p = self.model.probabilities(image_bgr, self.work_px)
        return np.clip(p[1] + p[2], 0.0, 1.0)
