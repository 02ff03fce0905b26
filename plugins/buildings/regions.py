"""What stands above the ground: connected regions of the height-above-ground grid, each told a
building, a tree or neither, with its measured outline, roof planes and height.

A region is a building when it is at least ``min_area_m2`` in plan, the cloud's points on it are
mostly not green (the ExGR index of their colours, ``uvrsab_gcs.image_masks``), and most of them
lie on a few roof-like planes (sequential RANSAC, tilted at most ``max_roof_tilt_deg``). A crown
of leaves is green and rough: neither plane holds it.

The height is the top of the roof above the ground beside it: the highest roof plane's height at
its own points (the 98th percentile, so a gable's or hip's ridge, a flat roof's deck; rooftop
objects are off the planes) less the ground model's height under the region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.image_masks import exgr_index, fill_holes

from .grid import HeightGrid


@dataclass
class Region:
    """One connected region standing above the ground (``kind``: building, tree, small, rough)."""

    label: int
    cells: np.ndarray  # bool grid
    area_m2: float
    kind: str = ""
    why: str = ""
    outline_enu: Polygon | None = None
    vegetation_share: float = 0.0
    planar_share: float = 0.0
    roughness_m: float = 0.0
    planes: list[dict] = field(default_factory=list)
    points: int = 0
    height_m: float | None = None
    height_sigma_m: float | None = None
    ground_up_m: float = 0.0
    roof: str = "flat"
    outline_kind: str = "raw"  # raw (the cells' boundary) or rectangle (see rectangle_outline)


def green_cells(grid: HeightGrid, points_m: np.ndarray, rgb: np.ndarray, min_height_m: float) -> np.ndarray:
    """Cells where most of the standing points (``min_height_m`` above the ground) are green: a
    crown, even one that touches a roof."""
    standing = points_m[:, 2] - grid.ground_m.ravel()[grid.cell_of_point] >= min_height_m
    green = np.zeros(grid.ground_m.size)
    total = np.zeros(grid.ground_m.size)
    cells = grid.cell_of_point[standing]
    np.add.at(total, cells, 1.0)
    np.add.at(green, cells, vegetation_points(rgb[standing]).astype(float))
    return (total > 0).reshape(grid.shape) & (green >= 0.5 * total).reshape(grid.shape)


def standing_regions(grid: HeightGrid, min_height_m: float, close_m: float, green: np.ndarray | None = None,
                     eaves_height_m: float = 1.0, eaves_m: float = 0.0) -> tuple[np.ndarray, int]:
    """Labels of the connected regions at least ``min_height_m`` above the ground; gaps without
    points inside a roof (no texture) up to ``close_m`` closed, holes inside filled. Clusters of
    green cells (``green``, opened by a 3-cell square, grown by a cell) make regions of their own,
    so a tree beside a roof is not part of it. Each region then grows up to ``eaves_m`` into cells
    at least ``eaves_height_m`` high (hysteresis: a low pitched roof's eaves are under
    ``min_height_m``, its ridge above)."""
    hag = grid.above_ground_m()
    high = (np.isfinite(hag) & (hag >= min_height_m)).astype(np.uint8)
    k = max(1, int(round(close_m / grid.cell_m)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    veg = np.zeros_like(high)
    if green is not None:  # a crown is a cluster of green cells; a green speck on a roof is none
        crowns = cv2.morphologyEx(green.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        veg = cv2.dilate(crowns, np.ones((3, 3), np.uint8)) & high

    def regions(mask: np.ndarray) -> np.ndarray:
        m = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, disk)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        return fill_holes(m, (4.0 * close_m / grid.cell_m) ** 2).astype(np.uint8)

    built = regions(high & (1 - veg)) & (1 - veg)
    if eaves_m > 0:  # a pitched roof's eaves stand lower than its ridge: grow into them
        low = (np.isfinite(hag) & (hag >= eaves_height_m)).astype(np.uint8) & (1 - veg)
        for _ in range(int(round(eaves_m / grid.cell_m))):
            built = cv2.dilate(built, np.ones((3, 3), np.uint8)) & low
        built = regions(built) & (1 - veg)
    n, labels = cv2.connectedComponents(built, connectivity=8)
    m, trees = cv2.connectedComponents(regions(veg) & (1 - built), connectivity=8)
    labels = np.where(trees > 0, trees + n - 1, labels)
    return labels, n + m - 2


def fit_planes(pts: np.ndarray, tolerance_m: float, max_planes: int = 4, min_share: float = 0.08,
               iterations: int = 300, seed: int = 0) -> list[dict]:
    """Sequential RANSAC planes of ``pts`` (N, 3), each refined by least squares on its inliers:
    ``normal`` (up-pointing unit), ``d`` (normal . p = d), ``tilt_deg``, ``inliers`` (indices)."""
    rng = np.random.default_rng(seed)
    left = np.arange(len(pts))
    planes = []
    need = max(12, int(min_share * len(pts)))
    while len(planes) < max_planes and len(left) >= need:
        best = None
        for _ in range(iterations):
            a, b, c = pts[left[rng.choice(len(left), 3, replace=False)]]
            nrm = np.cross(b - a, c - a)
            if np.linalg.norm(nrm) < 1e-9:
                continue
            nrm /= np.linalg.norm(nrm)
            hit = np.abs((pts[left] - a) @ nrm) <= tolerance_m
            if best is None or hit.sum() > best.sum():
                best = hit
        if best is None or best.sum() < need:
            break
        idx = left[best]
        centre = pts[idx].mean(axis=0)
        nrm = np.linalg.svd(pts[idx] - centre, full_matrices=False)[2][2]
        nrm = nrm if nrm[2] >= 0 else -nrm
        d = float(nrm @ centre)
        idx = left[np.abs(pts[left] @ nrm - d) <= tolerance_m]
        planes.append({"normal": nrm, "d": d, "tilt_deg": math.degrees(math.acos(min(1.0, abs(nrm[2])))),
                       "inliers": idx, "tolerance_m": tolerance_m})
        left = np.setdiff1d(left, idx)
    return planes


FLAT_DEG = 8.0  # a roof plane tilted less than this is level (a flat roof's deck)


def roof_kind(planes: list[dict], flat_deg: float = FLAT_DEG) -> str:
    """flat (the main plane level), gable (two pitched planes) or hip (three or more)."""
    if not planes or planes[0]["tilt_deg"] <= flat_deg:
        return "flat"
    pitched = sum(p["tilt_deg"] > flat_deg for p in planes)
    return "hip" if pitched >= 3 else "gable"


def outline_polygon(cells: np.ndarray, grid: HeightGrid, simplify_m: float) -> Polygon | None:
    """The region's outer boundary in ENU (traced at 4x the grid, so on the cells' edges, not
    their centres), simplified by ``simplify_m``."""
    up = 4
    m = cv2.resize(cells.astype(np.uint8), None, fx=up, fy=up, interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(float)
    if len(c) < 3:
        return None
    cols, rows = (c[:, 0] + 0.5) / up, (c[:, 1] + 0.5) / up
    e = grid.origin_m[0] + cols * grid.cell_m
    n = grid.origin_m[1] - rows * grid.cell_m
    poly = Polygon(np.column_stack([e, n])).buffer(0)
    if poly.geom_type != "Polygon":
        poly = max(poly.geoms, key=lambda g: g.area)
    return poly.simplify(simplify_m, preserve_topology=True)


def vegetation_points(rgb: np.ndarray, threshold: float = 0.1) -> np.ndarray:
    """Points whose colour is vegetation (ExGR above ``threshold``, green at least blue)."""
    c = np.asarray(rgb, float).reshape(-1, 3)
    return (exgr_index(c[:, 0], c[:, 1], c[:, 2]) > threshold) & (c[:, 1] >= c[:, 2])


def vegetation_share(rgb: np.ndarray, threshold: float = 0.1) -> float:
    """Share of points whose colour is vegetation."""
    return float(vegetation_points(rgb, threshold).mean()) if len(rgb) else 0.0


def rectangle_outline(cells: np.ndarray, grid: HeightGrid, raw: Polygon, min_fill: float) -> Polygon | None:
    """A rectangle in place of the raw outline where the region is one: along the axes of the raw
    outline's minimum rotated rectangle, each edge where the region's width across that axis falls
    under half its median (``_half_occupancy_edges``: a ragged edge, a stray cell or a missing
    corner moves it little). None when the raw outline fills less than ``min_fill`` of
    that rectangle (an L, a T, a round plan: the raw outline stays)."""
    rect = raw.minimum_rotated_rectangle
    if rect.geom_type != "Polygon" or rect.area <= 0:
        return None
    corners = np.asarray(rect.exterior.coords)[:4]
    u = corners[1] - corners[0]
    u /= max(np.linalg.norm(u), 1e-9)
    v = np.array([-u[1], u[0]])
    rows, cols = np.nonzero(cells)
    xy = grid.cell_centres_m(rows, cols)
    a, b = xy @ u, xy @ v
    a0, a1 = _half_occupancy_edges(a, grid.cell_m)
    b0, b1 = _half_occupancy_edges(b, grid.cell_m)
    fitted = Polygon([a0 * u + b0 * v, a1 * u + b0 * v, a1 * u + b1 * v, a0 * u + b1 * v])
    if raw.intersection(fitted).area / raw.union(fitted).area < min_fill:
        return None
    return fitted


def _half_occupancy_edges(coord_m: np.ndarray, cell_m: float) -> tuple[float, float]:
    """First and last positions along an axis where the region's cells across it number at least
    half their median (a rectangle's profile is flat and drops to none at its edges)."""
    lo = float(coord_m.min())
    bins = np.floor((coord_m - lo) / cell_m).astype(int)
    counts = np.bincount(bins).astype(float)
    full = counts >= 0.5 * np.median(counts[counts > 0])
    k = np.flatnonzero(full)
    return lo + k[0] * cell_m, lo + (k[-1] + 1) * cell_m
