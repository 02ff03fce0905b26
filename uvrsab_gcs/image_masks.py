"""Image masks and colour indices that several stages share: one copy each, on plain arrays.

* ``exgr_index(red, green, blue)``: the excess-green-minus-excess-red index (Meyer and Neto 2008)
  on chromatic coordinates, ``ExGR = (2g - r - b) - (1.4r - g)``, for pixels or point colours;
* ``vegetation_mask(image_bgr, threshold)``: ExGR above ``threshold`` with green above blue (ExGR
  alone passes sky and cyan glass) and, by default, a pixel bright enough to have a colour;
* ``fill_holes(mask, max_hole_px)``: the holes of a mask filled (only those below a size);
* ``touches_border(mask, border_px)``: whether a mask reaches within ``border_px`` of the edge;
* ``component_at(mask, prior, point_xy)``: the connected part under a prior, else the nearest
  to a point (the image centre);
* ``boundary_px(mask)`` and ``edge_sigma_px(...)``: a mask's outline length in pixels and the 1
  sigma of its edge on a mosaic (an area's uncertainty is the one times the other).
"""

from __future__ import annotations

import cv2
import numpy as np


def exgr_index(red: np.ndarray, green: np.ndarray, blue: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """ExGR on chromatic coordinates (each channel over the three's sum plus ``eps``)."""
    total = red + green + blue + eps
    r, g, b = red / total, green / total, blue / total
    return (2 * g - r - b) - (1.4 * r - g)


def vegetation_mask(image_bgr: np.ndarray, threshold: float = 0.1, min_brightness: float | None = 30.0) -> np.ndarray:
    """Boolean vegetation mask of a BGR image: ExGR above ``threshold``, green at least blue, and
    (unless ``min_brightness`` is None) the channels' sum above ``min_brightness``: a dark pixel
    has no colour to judge."""
    img = image_bgr.astype(np.float32)
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    mask = (exgr_index(r, g, b) > threshold) & (g >= b)
    if min_brightness is not None:
        mask &= b + g + r + 1e-6 > min_brightness
    return mask


def fill_holes(mask: np.ndarray, max_hole_px: float | None = None) -> np.ndarray:
    """``mask`` (bool) with its holes filled: every hole, or those whose contour encloses less
    than ``max_hole_px`` pixels."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is not None:
        holes = [c for c, h in zip(contours, hierarchy[0])
                 if h[3] >= 0 and (max_hole_px is None or cv2.contourArea(c) < max_hole_px)]
        cv2.drawContours(m, holes, -1, 1, -1)
    return m > 0


def touches_border(mask: np.ndarray, border_px: int = 2) -> bool:
    """Whether ``mask`` has a pixel within ``border_px`` (at least 1) of the image's edge."""
    b = max(1, int(border_px))
    return bool(mask[:b].any() or mask[-b:].any() or mask[:, :b].any() or mask[:, -b:].any())


def component_at(mask: np.ndarray, prior: np.ndarray | None = None,
                 point_xy: tuple[float, float] | None = None) -> np.ndarray:
    """The connected component (8-connected) of ``mask`` that overlaps ``prior`` most, else the
    one under or nearest ``point_xy`` (default: the image centre; a tie: the lower label). Empty
    when the mask is empty."""
    n, lab, _, _ = cv2.connectedComponentsWithStats(np.asarray(mask).astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(np.shape(mask), bool)
    if prior is not None and np.asarray(prior).any():
        overlap = np.bincount(lab[np.asarray(prior) > 0].ravel(), minlength=n)
        overlap[0] = 0
        if overlap.max() > 0:
            return lab == int(np.argmax(overlap))
    h, w = lab.shape
    cx, cy = point_xy if point_xy is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
    if 0 <= int(cy) < h and 0 <= int(cx) < w and lab[int(cy), int(cx)] > 0:
        return lab == lab[int(cy), int(cx)]
    best, best_d = 1, np.inf
    for k in range(1, n):
        ys, xs = np.nonzero(lab == k)
        d = float(np.min((xs - cx) ** 2 + (ys - cy) ** 2))
        if d < best_d:
            best, best_d = k, d
    return lab == best


def boundary_mask(mask: np.ndarray) -> np.ndarray:
    """The pixels of ``mask`` with a 4-neighbour outside it (the image's edge counts as outside)."""
    m = np.pad(np.asarray(mask, bool), 1)
    inner = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    return np.asarray(mask, bool) & ~inner


def boundary_px(mask: np.ndarray) -> int:
    """How many pixels of ``mask`` have a 4-neighbour outside it (``boundary_mask``)."""
    return int(boundary_mask(mask).sum())


def edge_sigma_px(mosaic_rmse_px: float | None = None, detector_px: float = 0.0) -> float:
    """How far (1 sigma, mosaic pixels) a mask's edge on the mosaic may lie from the true edge:
    half a pixel of quantisation, the mosaic's registration misfit (``rmse_px``: a frame's edge
    lands that far from another frame's) and the detector's own edge scale (``detector_px``: for
    the classical NSE detector its closing radius, within which the morphology moves an edge),
    taken as independent."""
    return float(np.sqrt(0.25 + float(mosaic_rmse_px or 0.0) ** 2 + float(detector_px) ** 2))
