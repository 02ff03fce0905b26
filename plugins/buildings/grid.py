"""The survey's heights on a grid: the surface (per cell the median height of the cloud's points),
the lowest surface (per cell the lowest point), a ground model from the lowest surface, and the
height above the ground.

The ground model is a progressive morphological filter (Zhang et al. 2003) on the lowest surface:
grey openings with windows growing to ``max_building_m`` (wider than the widest building) take
away what stands on the ground; a cell stays ground while it rises less above each opening than
the window allows for the terrain's slope (``slope``) plus ``ground_tolerance_m``. The ground cells'
heights are then smoothed into a surface over the whole grid (normalised convolution), so the
height above ground exists under every roof, where no ground point is.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage


@dataclass
class HeightGrid:
    """Grids of ``shape`` (rows: north from ``origin_m[1]`` downwards, columns: east) of
    ``cell_m`` cells; ``surface_m`` / ``lowest_m`` NaN where no point falls."""

    origin_m: tuple[float, float]  # east, north of the grid's top-left corner
    cell_m: float
    surface_m: np.ndarray
    lowest_m: np.ndarray
    count: np.ndarray
    cell_of_point: np.ndarray  # (N,) flat cell index of each point
    ground_m: np.ndarray | None = None
    ground_cells: np.ndarray | None = None
    ground_sigma_m: float = float("nan")

    @property
    def shape(self) -> tuple[int, int]:
        return self.surface_m.shape

    def above_ground_m(self) -> np.ndarray:
        return self.surface_m - self.ground_m

    def cell_centres_m(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(N, 2) east, north of the cells' centres."""
        e = self.origin_m[0] + (np.asarray(cols, float) + 0.5) * self.cell_m
        n = self.origin_m[1] - (np.asarray(rows, float) + 0.5) * self.cell_m
        return np.column_stack([e, n])

    def to_px(self, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (column, row) of ENU points, cell corners at integers."""
        return ((np.asarray(east_m, float) - self.origin_m[0]) / self.cell_m,
                (self.origin_m[1] - np.asarray(north_m, float)) / self.cell_m)


def height_grid(points_m: np.ndarray, cell_m: float, margin_m: float = 2.0) -> HeightGrid:
    """Per-cell median and lowest height of ``points_m`` (N, 3) ENU."""
    p = np.asarray(points_m, float)
    e0, n1 = float(p[:, 0].min()) - margin_m, float(p[:, 1].max()) + margin_m
    cols = np.floor((p[:, 0] - e0) / cell_m).astype(int)
    rows = np.floor((n1 - p[:, 1]) / cell_m).astype(int)
    shape = (int(rows.max()) + 1 + int(margin_m / cell_m), int(cols.max()) + 1 + int(margin_m / cell_m))
    flat = rows * shape[1] + cols
    order = np.lexsort((p[:, 2], flat))
    f, z = flat[order], p[order, 2]
    starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
    counts = np.diff(np.r_[starts, len(f)])
    medians = z[starts + counts // 2]
    surface = np.full(shape[0] * shape[1], np.nan)
    lowest = np.full_like(surface, np.nan)
    count = np.zeros(shape[0] * shape[1], int)
    surface[f[starts]] = medians
    lowest[f[starts]] = z[starts]
    count[f[starts]] = counts
    return HeightGrid((e0, n1), cell_m, surface.reshape(shape), lowest.reshape(shape), count.reshape(shape), flat)


def _filled(values: np.ndarray) -> np.ndarray:
    """NaN cells take their nearest valued cell's value."""
    nan = np.isnan(values)
    if not nan.any():
        return values
    idx = ndimage.distance_transform_edt(nan, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def smooth_fill(values: np.ndarray, weight: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Normalised convolution of ``values`` where ``weight`` (0/1), widened until every cell has
    support: the ground under a wide roof comes from the ground around it."""
    v = np.where(weight > 0, values, 0.0).astype(np.float64)
    w = (weight > 0).astype(np.float64)
    out = np.full(values.shape, np.nan)
    sigma = sigma_cells
    for _ in range(8):
        num = ndimage.gaussian_filter(v, sigma, mode="nearest")
        den = ndimage.gaussian_filter(w, sigma, mode="nearest")
        ok = np.isnan(out) & (den > 1e-3)
        out[ok] = num[ok] / den[ok]
        if not np.isnan(out).any():
            break
        sigma *= 2.0
    return _filled(out) if np.isnan(out).any() else out


def _spread_m(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(1.4826 * np.median(np.abs(v - np.median(v)))) if len(v) else 0.0


def ground_model(grid: HeightGrid, max_building_m: float, slope: float, ground_tolerance_m: float,
                 smooth_m: float) -> HeightGrid:
    """The ground under the survey (see the module docstring), into ``grid``; raises ValueError
    when no cell is ground."""
    low = _filled(grid.lowest_m)
    # a single point under the ground (a mismatched feature) would open a pit as wide as the window
    low = ndimage.median_filter(low, size=3, mode="nearest")
    ground = np.isfinite(grid.lowest_m)
    surface = low
    window_m, previous = 1.0, 0.0
    while True:
        w = max(3, int(round(window_m / grid.cell_m)) | 1)
        # a square window: OpenCV's separable min/max filters, fast at any width
        opened = cv2.morphologyEx(surface.astype(np.float32), cv2.MORPH_OPEN, np.ones((w, w), np.uint8),
                                  borderType=cv2.BORDER_REPLICATE).astype(float)
        allow = ground_tolerance_m + slope * max(window_m - previous, grid.cell_m)
        ground &= (surface - opened) <= allow
        surface, previous = opened, window_m
        if window_m >= max_building_m:
            break
        window_m = min(2.0 * window_m, max_building_m)
    if not ground.any():
        raise ValueError("no cell of the survey's cloud looks like ground")
    # a lone roof point among cells without points: the median filter took it for ground; it
    # stands far off the smooth ground model, and leaves it
    for _ in range(2):
        g = smooth_fill(grid.surface_m, ground, smooth_m / grid.cell_m)
        off = np.abs(grid.surface_m - g)
        ground &= np.isfinite(off) & (off <= max(ground_tolerance_m, 3.0 * _spread_m(off[ground])))
    g = smooth_fill(grid.surface_m, ground, smooth_m / grid.cell_m)
    residual = (grid.surface_m - g)[ground]
    grid.ground_m, grid.ground_cells = g, ground
    grid.ground_sigma_m = _spread_m(residual)
    return grid
