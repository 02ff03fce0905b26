"""NSE as objects, not only pixels: each connected region of the NSE mask with its kind, outline,
area and (where the flight gave parallax: the ``sfm`` stage's points) height above its roof.

The kind is read from the object's own pixels by a rule, whichever backend found it (the
simulator's labels and RID's masks carry no kind the learned model could learn from one class):

* ``solar_panel``: its median colour bluer than the roof's and than neutral grey (CIELAB b at
  least ``BLUE_MARGIN`` below both), or at least ``PANEL_MIN_M2`` that fills its minimum-area
  rectangle (``RECT_FILL``) and is flat (no measured height over ``FLAT_M``): PV modules are laid
  in rectangles and stand a few centimetres off the roof;
* ``cylinder``: round (its area at least ``ROUND_FILL`` of its smallest enclosing circle's): a water
  tank, a vent, a round duct;
* ``box``: the rest (an AC unit, a box, a chimney, a machine room).

The outline is the region's outer contour simplified (Douglas-Peucker) to ``outline_tolerance_m``,
in mosaic pixels and, where the mosaic is anchored, in site ENU metres. The area counts the
region's pixels (the figure ``nse_area_m2`` sums). The height is the 90th percentile of the SfM
height map (``height_map_from_points``: points above the roof's plane by more than its noise) over
the object's pixels, where at least ``MIN_HEIGHT_PX`` of them hold a reading above zero; else None
with the reason.
"""

from __future__ import annotations

import cv2
import numpy as np

KINDS = ("solar_panel", "cylinder", "box")
BLUE_MARGIN = 10.0  # CIELAB b (a bluish metal box reads about -6)
PANEL_MIN_M2 = 3.0
RECT_FILL = 0.85
FLAT_M = 0.6
ROUND_FILL = 0.75
MIN_HEIGHT_PX = 3


def object_kind(region: np.ndarray, lab: np.ndarray, roof_b: float, area_m2: float | None,
                height_m: float | None) -> str:
    """``solar_panel``, ``cylinder`` or ``box`` for one object (``region``: its bool mask; ``lab``:
    OpenCV 8-bit CIELAB of the image; ``roof_b``: the roof's median CIELAB b, offset removed)."""
    b = float(np.median(lab[region][:, 2])) - 128.0
    if b < min(0.0, roof_b) - BLUE_MARGIN:
        return "solar_panel"
    ys, xs = np.nonzero(region)
    pts = np.column_stack([xs, ys]).astype(np.float32)
    (_, _), (rw, rh), _ = cv2.minAreaRect(pts)
    rect_fill = len(xs) / max(1.0, (rw + 1) * (rh + 1))
    flat = height_m is None or height_m < FLAT_M
    if area_m2 is not None and area_m2 >= PANEL_MIN_M2 and rect_fill >= RECT_FILL and flat:
        return "solar_panel"
    _, radius = cv2.minEnclosingCircle(pts)
    if len(xs) >= ROUND_FILL * np.pi * (radius + 0.5) ** 2:
        return "cylinder"
    return "box"


def object_height(region: np.ndarray, height_map: np.ndarray | None) -> tuple[float | None, str]:
    """The object's height above its roof (m) from the SfM height map, and where it came from."""
    if height_map is None:
        return None, "no SfM height map (the sfm stage did not run or found too few roof points)"
    vals = height_map[region]
    vals = vals[np.isfinite(vals) & (vals > 0)]
    if len(vals) < MIN_HEIGHT_PX:
        return None, "no SfM point above the roof's noise on it"
    return round(float(np.percentile(vals, 90)), 3), "SfM points above the roof plane (90th percentile)"


def outline_of(region: np.ndarray, tolerance_px: float) -> np.ndarray:
    """The region's outer contour, simplified: N x 2 pixel coordinates (x, y)."""
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=cv2.contourArea)
    poly = cv2.approxPolyDP(c, max(0.5, tolerance_px), True)
    return (poly if len(poly) >= 3 else c).reshape(-1, 2)


def nse_object_list(nse: np.ndarray, image_bgr: np.ndarray, roof: np.ndarray, m_per_px: float | None,
                    enu_from_canvas=None, height_map: np.ndarray | None = None,
                    outline_tolerance_m: float = 0.05) -> list[dict]:
    """One dict per connected NSE region, largest first (see the module's doc for each key)."""
    n, regions, stats, _ = cv2.connectedComponentsWithStats(np.asarray(nse, np.uint8), connectivity=8)
    if n <= 1:
        return []
    lab = cv2.cvtColor(np.asarray(image_bgr), cv2.COLOR_BGR2LAB)
    bare = np.asarray(roof, bool) & ~np.asarray(nse, bool)
    roof_b = float(np.median(lab[bare][:, 2])) - 128.0 if bare.any() else 0.0
    A = None if enu_from_canvas is None else np.asarray(enu_from_canvas, float)
    tol_px = outline_tolerance_m / m_per_px if m_per_px else 1.0
    out = []
    for k in range(1, n):
        x, y, w, h, area_px = (int(v) for v in stats[k])
        sub = regions[y:y + h, x:x + w] == k
        area_m2 = None if m_per_px is None else round(area_px * m_per_px * m_per_px, 4)
        height, height_source = object_height(sub, None if height_map is None else height_map[y:y + h, x:x + w])
        poly = outline_of(sub, tol_px) + [x, y]
        obj = {"id": 0, "kind": object_kind(sub, lab[y:y + h, x:x + w], roof_b, area_m2, height),
               "area_px": area_px, "area_m2": area_m2, "height_above_roof_m": height,
               "height_source": height_source, "outline_px": poly.astype(int).tolist(), "outline_enu": None}
        if A is not None:
            enu = poly.astype(float) @ A[:2, :2].T + A[:2, 2]
            obj["outline_enu"] = np.round(enu, 3).tolist()
        out.append(obj)
    out.sort(key=lambda o: -o["area_px"])
    for i, o in enumerate(out, 1):
        o["id"] = i
    return out
