"""Each standing region measured and judged (see ``regions``): the points on it, its colour,
its planes, its outline, its height and that height's 1 sigma."""

from __future__ import annotations

import math

import numpy as np

from .grid import HeightGrid
from .regions import FLAT_DEG, Region, fit_planes, outline_polygon, rectangle_outline, roof_kind, vegetation_share


def region_points(grid: HeightGrid, labels: np.ndarray, label: int, points_m: np.ndarray,
                  min_height_m: float) -> np.ndarray:
    """Indices of the cloud's points in the region's cells standing at least ``min_height_m``
    above the ground (the roof, not the facade's foot)."""
    in_region = (labels.ravel() == label)[grid.cell_of_point]
    ground = grid.ground_m.ravel()[grid.cell_of_point]
    return np.flatnonzero(in_region & (points_m[:, 2] - ground >= min_height_m))


def roof_top_m(pts: np.ndarray, planes: list[dict], max_tilt_deg: float) -> tuple[float, float, int]:
    """The highest roof plane's top, that plane's residual RMS and its point count. Each point
    goes to its nearest roof plane (sequential RANSAC gives a gable's first plane the points of the
    second along the ridge, where the first plane runs on above the roof); a plane's top is the
    99th percentile of its height at its points, so a ridge's; a level plane's (a flat deck) is the
    median height of its points, and only the level plane with the most points is a deck."""
    roofs = [p for p in planes if p["tilt_deg"] <= max_tilt_deg]
    level = [p for p in roofs if p["tilt_deg"] <= FLAT_DEG]
    if len(level) > 1:  # a smaller level plane is the tops of rooftop objects (tanks, AC units), not the deck
        deck = max(level, key=lambda p: len(p["inliers"]))
        roofs = [p for p in roofs if p["tilt_deg"] > FLAT_DEG or p is deck]
    if not roofs:
        return float("nan"), float("nan"), 0
    dist = np.array([np.abs(pts @ p["normal"] - p["d"]) for p in roofs])
    nearest = np.argmin(dist, axis=0)
    best = None
    for k, p in enumerate(roofs):
        mine = (nearest == k) & (dist[k] <= 2.0 * _tolerance(p))
        if mine.sum() < 3:
            continue
        q = pts[mine]
        nrm, d = p["normal"], p["d"]
        z_model = (d - nrm[0] * q[:, 0] - nrm[1] * q[:, 1]) / nrm[2]
        # a level deck's height is its points' median; the 99th percentile of a fitted plane's height
        # would add the fit's small tilt times the roof's width (0.3 m on a 15 m deck at 1 degree)
        top = float(np.median(q[:, 2])) if p["tilt_deg"] <= FLAT_DEG else float(np.percentile(z_model, 99))
        rms = float(np.sqrt(np.mean((q[:, 2] - z_model) ** 2)))
        if best is None or top > best[0]:
            best = (top, rms, int(mine.sum()))
    return best if best is not None else (float("nan"), float("nan"), 0)


def _tolerance(plane: dict) -> float:
    return float(plane.get("tolerance_m", 0.2))


def judge(r: Region, s) -> None:
    """The region's kind and the reason (``s``: the stage's settings)."""
    if r.area_m2 < s.min_area_m2:
        r.kind, r.why = "small", f"{r.area_m2:.1f} m2 in plan, under {s.min_area_m2:g} m2"
    elif r.points < s.min_points:
        r.kind, r.why = "rough", f"{r.points} points on it, fewer than {s.min_points}"
    elif r.vegetation_share >= s.max_vegetation_share:
        r.kind, r.why = "tree", f"{100 * r.vegetation_share:.0f} % of its points are green (ExGR)"
    elif r.planar_share < s.min_planar_share:
        r.kind, r.why = "rough", (f"{100 * r.planar_share:.0f} % of its points on roof planes "
                                  f"(RMS {r.roughness_m:.2f} m off them): no roof")
    else:
        r.kind, r.why = "building", (f"{100 * r.planar_share:.0f} % of its points on {len(r.planes)} roof "
                                     f"plane(s), {100 * r.vegetation_share:.0f} % green")


def measure_region(grid: HeightGrid, labels: np.ndarray, label: int, points_m: np.ndarray, rgb: np.ndarray,
                   s, scale_sigma_pct: float) -> Region:
    """One region measured (outline, colour, planes, height with 1 sigma) and judged."""
    cells = labels == label
    r = Region(label=label, cells=cells, area_m2=float(cells.sum()) * grid.cell_m ** 2)
    idx = region_points(grid, labels, label, points_m, min(s.eaves_height_m, s.min_height_m) - s.plane_tolerance_m)
    r.points = len(idx)
    r.ground_up_m = float(np.median(grid.ground_m[cells]))
    if r.area_m2 >= s.min_area_m2 and r.points >= s.min_points:
        pts = points_m[idx]
        r.vegetation_share = vegetation_share(rgb[idx])
        planes = fit_planes(pts, s.plane_tolerance_m, seed=label)
        roofish = [p for p in planes if p["tilt_deg"] <= s.max_roof_tilt_deg]
        on = np.unique(np.concatenate([p["inliers"] for p in roofish])) if roofish else np.array([], int)
        r.planar_share = len(on) / len(pts)
        off = np.setdiff1d(np.arange(len(pts)), on)
        r.roughness_m = _off_plane_rms(pts[off], roofish)
        r.planes = [{"tilt_deg": round(p["tilt_deg"], 1), "points": int(len(p["inliers"]))} for p in roofish]
        r.roof = roof_kind(roofish)
        top, rms, n = roof_top_m(pts, roofish, s.max_roof_tilt_deg)
        if n:
            r.height_m = top - r.ground_up_m
            r.height_sigma_m = _height_sigma_m(rms, n, grid, cells, r.height_m, scale_sigma_pct)
    judge(r, s)
    if r.kind == "building":
        r.outline_enu = outline_polygon(cells, grid, s.simplify_m)
        rect = rectangle_outline(cells, grid, r.outline_enu, s.rectangle_min_iou) if s.rectangle_min_iou < 1 else None
        r.outline_kind = "raw" if rect is None else "rectangle"
        r.outline_enu = rect or r.outline_enu
    return r


def _off_plane_rms(pts: np.ndarray, planes: list[dict]) -> float:
    """RMS distance of the points off every roof plane to the nearest (0 without such points)."""
    if not len(pts) or not planes:
        return 0.0
    dist = np.min([np.abs(pts @ p["normal"] - p["d"]) for p in planes], axis=0)
    return float(np.sqrt(np.mean(dist ** 2)))


def _height_sigma_m(plane_rms_m: float, plane_points: int, grid: HeightGrid, cells: np.ndarray, height_m: float,
                    scale_sigma_pct: float) -> float:
    """1 sigma of the height: the roof plane's top (its residual over the root of its points, at
    least a tenth of it: the points' errors are correlated), the ground model near the region
    (the ground cells' spread over the root of those within 10 m, the same floor), and the cloud's
    scale (the sfm stage's 1 sigma) times the height."""
    roof = plane_rms_m * max(1.0 / math.sqrt(plane_points), 0.1)
    rows, cols = np.nonzero(cells)
    pad = int(10.0 / grid.cell_m)
    r0, r1 = max(0, rows.min() - pad), rows.max() + pad + 1
    c0, c1 = max(0, cols.min() - pad), cols.max() + pad + 1
    near = int(grid.ground_cells[r0:r1, c0:c1].sum())
    ground = grid.ground_sigma_m * max(1.0 / math.sqrt(max(near, 1)), 0.1)
    scale = abs(height_m) * scale_sigma_pct / 100.0
    return float(math.sqrt(roof ** 2 + ground ** 2 + scale ** 2))
