"""The mosaic canvas: sized from the frame transforms, frames warped and feather-blended.

A component's plane transforms (pixel -> X east, Y south, in metres or pixels) become canvas
transforms ``canvas_px = (plane - origin) / units_per_px``; the canvas covers the warped frame
corners, at the frames' native resolution unless told otherwise, capped at ``max_side_px``.
Blending weighs each frame by its distance to its own border (feathering), so seams fade out.
A transform is a 2x3 similarity (the chain) or a 3x3 homography (the survey adjustment: a frame's
own tilt and height); both are warped the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Canvas:
    width_px: int
    height_px: int
    origin_xy: tuple[float, float]  # plane coordinates (X east, Y south) of the canvas's (0, 0)
    units_per_px: float  # metres per canvas pixel when anchored

    def matrix(self, M_plane: np.ndarray) -> np.ndarray:
        """Frame pixel -> canvas pixel (2x3 for a 2x3 plane transform, 3x3 for a homography)."""
        if M_plane.shape == (3, 3):
            T = np.array([[1.0, 0, -self.origin_xy[0]], [0, 1.0, -self.origin_xy[1]], [0, 0, self.units_per_px]])
            return T @ M_plane / self.units_per_px
        out = M_plane.astype(float).copy() / self.units_per_px
        out[0, 2] = (M_plane[0, 2] - self.origin_xy[0]) / self.units_per_px
        out[1, 2] = (M_plane[1, 2] - self.origin_xy[1]) / self.units_per_px
        return out


def corners_of(M: np.ndarray, size_px) -> np.ndarray:
    """A frame's four corners through a 2x3 or 3x3 transform."""
    w, h = size_px
    c = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    if M.shape == (3, 3):
        q = c @ M[:, :2].T + M[:, 2]
        return q[:, :2] / q[:, 2:3]
    return c @ M[:, :2].T + M[:, 2]


def _warp(img: np.ndarray, M: np.ndarray, dsize, flags: int = cv2.INTER_LINEAR) -> np.ndarray:
    if M.shape == (3, 3):
        return cv2.warpPerspective(img, M, dsize, flags=flags, borderMode=cv2.BORDER_CONSTANT)
    return cv2.warpAffine(img, M, dsize, flags=flags, borderMode=cv2.BORDER_CONSTANT)


def plan_canvas(transforms: list[np.ndarray], size_px: tuple[int, int], units_per_px: float,
                max_side_px: int = 12000, margin_px: int = 2) -> Canvas:
    pts = np.vstack([corners_of(M, size_px) for M in transforms])
    lo, hi = pts.min(0), pts.max(0)
    upp = units_per_px
    side = float(max(hi - lo)) / upp
    if side > max_side_px:
        upp *= side / max_side_px
    origin = (float(lo[0] - margin_px * upp), float(lo[1] - margin_px * upp))
    width = int(math.ceil((hi[0] - lo[0]) / upp)) + 2 * margin_px
    height = int(math.ceil((hi[1] - lo[1]) / upp)) + 2 * margin_px
    return Canvas(width, height, origin, upp)


def feather_weight(size_px: tuple[int, int], power: float = 1.0) -> np.ndarray:
    """Per-pixel blending weight: distance to the frame border, normalised to 1 at the centre, to
    the ``power`` (above 1: the frame whose centre is nearest dominates a canvas pixel, so
    an object standing above the roof, seen shifted from view to view, is not blended into ghosts;
    seams still blend over the frames' equal-weight line)."""
    w, h = size_px
    inner = np.ones((h, w), np.uint8)
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = 0
    d = cv2.distanceTransform(inner, cv2.DIST_L2, 3)
    return ((d / max(float(d.max()), 1.0)) ** power).astype(np.float32)


def _roi(C: np.ndarray, size_px, canvas: Canvas):
    corners = corners_of(C, size_px)
    x0, y0 = np.floor(corners.min(0)).astype(int)
    x1, y1 = np.ceil(corners.max(0)).astype(int) + 1
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, canvas.width_px), min(y1, canvas.height_px)
    if x1 <= x0 or y1 <= y0:
        return None
    if C.shape == (3, 3):
        shifted = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]]) @ C
    else:
        shifted = C.copy()
        shifted[0, 2] -= x0
        shifted[1, 2] -= y0
    return x0, y0, x1, y1, shifted


def blend(images, matrices: list[np.ndarray], canvas: Canvas, size_px, weight: np.ndarray | None = None):
    """Feather-blended mosaic (uint8 BGR) and its coverage (bool) from frames and canvas matrices.

    ``images`` may be a list or a callable ``k -> image`` (frames are read one at a time)."""
    weight = feather_weight(size_px) if weight is None else weight
    acc = np.zeros((canvas.height_px, canvas.width_px, 3), np.float32)
    wsum = np.zeros((canvas.height_px, canvas.width_px), np.float32)
    for k, C in enumerate(matrices):
        roi = _roi(C, size_px, canvas)
        if roi is None:
            continue
        x0, y0, x1, y1, S = roi
        img = images(k) if callable(images) else images[k]
        dsize = (x1 - x0, y1 - y0)
        warped = _warp(img, S, dsize)
        ww = _warp(weight, S, dsize)
        acc[y0:y1, x0:x1] += warped.astype(np.float32) * ww[..., None]
        wsum[y0:y1, x0:x1] += ww
    covered = wsum > 1e-6
    out = np.zeros_like(acc, dtype=np.uint8)
    out[covered] = np.clip(acc[covered] / wsum[covered, None] + 0.5, 0, 255).astype(np.uint8)
    return out, covered


def fuse_masks(masks, matrices: list[np.ndarray], canvas: Canvas, size_px, weight: np.ndarray | None = None) -> np.ndarray:
    """Feather-weighted vote of per-frame masks (or probabilities) on the canvas: float 0..1."""
    weight = feather_weight(size_px) if weight is None else weight
    acc = np.zeros((canvas.height_px, canvas.width_px), np.float32)
    wsum = np.zeros_like(acc)
    for k, C in enumerate(matrices):
        m = masks(k) if callable(masks) else masks[k]
        if m is None:
            continue
        roi = _roi(C, size_px, canvas)
        if roi is None:
            continue
        x0, y0, x1, y1, S = roi
        dsize = (x1 - x0, y1 - y0)
        wm = _warp(np.asarray(m, np.float32), S, dsize)
        ww = _warp(weight, S, dsize)
        acc[y0:y1, x0:x1] += wm * ww
        wsum[y0:y1, x0:x1] += ww
    out = np.zeros_like(acc)
    ok = wsum > 1e-6
    out[ok] = acc[ok] / wsum[ok]
    return out
