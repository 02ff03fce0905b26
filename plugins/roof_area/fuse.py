"""A roof that no single frame holds, fused on its own roof plane.

A survey at low height sees every roof in pieces. Each frame's roof mask (the building's component)
is mapped onto the horizontal plane ``up = z_roof`` of that building with the frame's pose (the
plane-to-image homography ``K R^T [e1 e2 z e3 - C]``), onto a metric grid; per grid cell the roof
fraction is the vote of the frames that see the cell, weighted by the cell's distance from the
frame border in pixels (a roof seen at the edge of a frame is segmented less well). Roof where the
weighted vote is at least one half.

Why not the stitched mosaic: it chains the frames by their image motion, drawn at one scale. Over
a roof above the mosaic's plane the image moves faster than the GPS says, the chain follows the
image, and that roof's copies line up at too large a scale (the quick demo's higher roof A came out
+14 %, the lower B -8 %). Here every copy is placed by its logged pose on the roof's own measured
plane; pose noise blurs the edges, and the half vote of the frames on both sides of an edge keeps
it in place.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def plane_homography(K: np.ndarray, R_wc: np.ndarray, centre_m: np.ndarray, z_m: float) -> np.ndarray:
    """3x3 homography from (east, north, 1) on the plane ``up = z_m`` to the image pixel."""
    Rcw = np.asarray(R_wc, float).T
    P = np.asarray(K, float) @ np.hstack([Rcw, (-Rcw @ np.asarray(centre_m, float))[:, None]])
    return np.column_stack([P[:, 0], P[:, 1], P[:, 2] * z_m + P[:, 3]])


def border_weight(size_px: tuple[int, int], border_px: int = 2) -> np.ndarray:
    """Per pixel its distance from the frame border (0 within ``border_px`` of it)."""
    w, h = size_px
    xx = np.minimum(np.arange(w) + 0.5, w - 0.5 - np.arange(w))
    yy = np.minimum(np.arange(h) + 0.5, h - 0.5 - np.arange(h))
    wt = np.minimum(yy[:, None], xx[None, :]).astype(np.float32)
    b = max(1, int(border_px))
    wt[:b], wt[-b:], wt[:, :b], wt[:, -b:] = 0, 0, 0, 0
    return wt


def fuse_roof_plane(views: list[tuple[np.ndarray, np.ndarray, np.ndarray]], K: np.ndarray, z_roof_m: float,
                    bounds_enu: tuple[float, float, float, float], cell_m: float,
                    border_px: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted roof vote on a grid over ``bounds_enu`` (min east, min north, max east, max north).

    ``views``: (roof mask (bool, undistorted frame), R world-from-camera, camera centre ENU) per
    frame; a frame whose mask is all False votes "not roof" wherever it sees. Returns (roof
    fraction, weight seen, enu_from_grid 3x3: grid (col, row, 1) to (east, north, 1))."""
    x0, y0, x1, y1 = bounds_enu
    nx, ny = max(1, int(math.ceil((x1 - x0) / cell_m))), max(1, int(math.ceil((y1 - y0) / cell_m)))
    G = np.array([[cell_m, 0.0, x0 + cell_m / 2], [0.0, -cell_m, y1 - cell_m / 2], [0.0, 0.0, 1.0]])
    num = np.zeros((ny, nx), np.float32)
    den = np.zeros((ny, nx), np.float32)
    wimg = None
    for mask, R, C in views:
        if wimg is None or wimg.shape != mask.shape:
            wimg = border_weight((mask.shape[1], mask.shape[0]), border_px)
        if C[2] <= z_roof_m + 0.5:
            continue
        H = plane_homography(K, R, C, z_roof_m) @ G
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        wt = cv2.warpPerspective(wimg, H, (nx, ny), flags=flags)
        if not wt.any():
            continue
        m = cv2.warpPerspective(mask.astype(np.float32), H, (nx, ny), flags=flags)
        num += m * wt
        den += wt
    frac = np.where(den > 0, num / np.maximum(den, 1e-9), 0.0).astype(np.float32)
    return frac, den, G


def roof_component(frac: np.ndarray, seen: np.ndarray, prior: np.ndarray | None) -> tuple[np.ndarray, str | None]:
    """The voted roof region overlapping ``prior`` most (else the largest), and why it cannot be
    measured (None when it can): it reaches the grid's edge or cells no frame saw."""
    roof = (frac >= 0.5) & (seen > 0)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(roof.astype(np.uint8), connectivity=8)
    if n < 2:
        return np.zeros(frac.shape, bool), "no frame's roof mask votes for a roof there"
    votes = np.bincount(lab[prior].ravel(), minlength=n) if prior is not None and prior.any() else np.zeros(n, int)
    votes[0] = 0
    k = int(np.argmax(votes)) if votes.max() > 0 else 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    comp = lab == k
    if comp[0].any() or comp[-1].any() or comp[:, 0].any() or comp[:, -1].any():
        return comp, "the fused roof runs past the area searched around the footprint"
    ring = cv2.dilate(comp.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~comp
    if (seen[ring] <= 0).mean() > 0.02:
        return comp, "the fused roof reaches ground that no frame saw (not all of it was flown over)"
    return comp, None


def edge_offsets_m(views: list[tuple[np.ndarray, np.ndarray, np.ndarray]], K: np.ndarray, z_roof_m: float,
                   comp: np.ndarray, G: np.ndarray, border_px: int = 2, core_px: float = 8.0,
                   min_edge_cells: int = 12) -> np.ndarray:
    """How far each frame's own roof edge lies outside the fused roof's (metres; negative: inside),
    over the part of the outline the frame sees well (``core_px`` or more from its border): the
    frame's roof area there less the fused roof's, over the fused outline's length there. Frames
    whose mask is empty (the roof not in them) or that see under ``min_edge_cells`` of the outline
    give none. Their spread says how far the frames disagree about where the edge is, which a
    vote over them does not take away (the frames share the segmenter and the log's noise)."""
    ny, nx = comp.shape
    cell = abs(float(G[0, 0]))
    edge = comp & ~cv2.erode(comp.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    out, wimg = [], None
    for mask, R, C in views:
        if not mask.any() or C[2] <= z_roof_m + 0.5:
            continue
        if wimg is None or wimg.shape != mask.shape:
            wimg = border_weight((mask.shape[1], mask.shape[0]), border_px)
        H = plane_homography(K, R, C, z_roof_m) @ G
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        core = cv2.warpPerspective(wimg, H, (nx, ny), flags=flags) >= core_px
        n_edge = int((edge & core).sum())
        if n_edge < min_edge_cells:
            continue
        m = cv2.warpPerspective(mask.astype(np.float32), H, (nx, ny), flags=flags) >= 0.5
        diff = int((m & core).sum()) - int((comp & core).sum())
        out.append(diff * cell / n_edge)
    return np.asarray(out, float)
