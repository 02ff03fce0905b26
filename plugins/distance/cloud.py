"""The point cloud, cleaned and cut into buildings: ground, vegetation and stray points out,
DBSCAN clusters on a voxel grid, clusters named after the footprints they fall in.

Everything here works on plain arrays: ``points`` (N, 3) ENU metres in the site frame and
``colours`` (N, 3) RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def voxel_indices(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One representative point index per occupied voxel (the first in the array's order)."""
    if voxel_m <= 0 or len(points) == 0:
        return np.arange(len(points))
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def vegetation_colour(colours: np.ndarray, threshold: float = 0.1) -> np.ndarray:
    """True where a point's colour is vegetation: ExGR on chromatic coordinates above
    ``threshold`` with green above blue (the vegetation stage's index, here per point)."""
    c = np.asarray(colours, float)
    total = c.sum(axis=1) + 1e-9
    r, g, b = c[:, 0] / total, c[:, 1] / total, c[:, 2] / total
    exgr = (2 * g - r - b) - (1.4 * r - g)
    return (exgr > threshold) & (c[:, 1] >= c[:, 2]) & (c.sum(axis=1) > 0.12)


GROUND_BELOW_QUANTILE_M = 3.0  # the ground level is looked for no further below the cloud's 2 % quantile


def ground_height(points: np.ndarray, tolerance_m: float = 0.15, rng_seed: int = 0) -> float | None:
    """Height of the ground: a robust horizontal plane among the lowest points (the densest
    level within a metre and a half of the lowest), None when no level stands out."""
    if len(points) < 50:
        return None
    z = points[:, 2]
    q02 = np.quantile(z, 0.02)
    # a few points triangulated wildly below the ground (a 2 % quantile ignores them) must not
    # stretch the histogram: a point 97,000 km down once asked for 648 million bins (4.8 GiB)
    low = z[(z < q02 + 1.5) & (z > q02 - GROUND_BELOW_QUANTILE_M)]
    if len(low) < 30:
        return None
    bins = np.arange(low.min(), low.max() + 2 * tolerance_m, tolerance_m)
    hist, edges = np.histogram(low, bins=bins)
    k = int(np.argmax(hist))
    if hist[k] < 0.2 * len(low):
        return None
    sel = low[(low >= edges[k] - tolerance_m) & (low <= edges[k + 1] + tolerance_m)]
    return float(np.median(sel))


@dataclass
class CleanCloud:
    points: np.ndarray
    colours: np.ndarray
    ground_m: float | None
    removed: dict  # reason -> count


def clean_cloud(points: np.ndarray, colours: np.ndarray, ground_tolerance_m: float = 0.3,
                exgr_threshold: float = 0.1, voxel_m: float = 0.03, outlier_neighbours: int = 8,
                outlier_sigmas: float = 3.0) -> CleanCloud:
    """Ground, vegetation-coloured and isolated points removed, thinned to one point per voxel."""
    removed = {}
    finite = np.all(np.isfinite(points), axis=1)
    removed["not_finite"] = int((~finite).sum())
    points, colours = points[finite], colours[finite]
    keep = voxel_indices(points, voxel_m)
    removed["voxel_duplicates"] = int(len(points) - len(keep))
    points, colours = points[keep], colours[keep]
    ground = ground_height(points)
    if ground is not None:
        above = points[:, 2] > ground + ground_tolerance_m
        removed["ground"] = int((~above).sum())
        points, colours = points[above], colours[above]
    veg = vegetation_colour(colours, exgr_threshold)
    removed["vegetation_colour"] = int(veg.sum())
    points, colours = points[~veg], colours[~veg]
    if len(points) > 4 * outlier_neighbours:
        # statistical outlier removal: a point far from its neighbours compared with the cloud's
        # own spacing (a sparse SfM cloud and a dense one alike)
        dist, _ = cKDTree(points).query(points, k=outlier_neighbours + 1)
        mean = dist[:, 1:].mean(axis=1)
        med = float(np.median(mean))
        mad = 1.4826 * float(np.median(np.abs(mean - med)))
        dense = mean <= med + outlier_sigmas * max(mad, 0.1 * med)
        removed["isolated"] = int((~dense).sum())
        points, colours = points[dense], colours[dense]
    return CleanCloud(points, colours, ground, removed)


def cluster_labels(points: np.ndarray, voxel_m: float = 0.25, eps_m: float = 0.6, min_points: int = 8) -> np.ndarray:
    """DBSCAN cluster per point (-1: noise), computed on a voxel grid and spread back to
    every point from its voxel's representative. Labels are ordered by cluster size."""
    import open3d as o3d

    if len(points) == 0:
        return np.zeros(0, int)
    rep = voxel_indices(points, voxel_m)
    if len(rep) > 10:
        # a sparse cloud: the neighbourhood grows with its spacing (a wall must stay one piece)
        spacing, _ = cKDTree(points[rep]).query(points[rep], k=min(min_points, len(rep) - 1) + 1)
        eps_m = min(max(eps_m, 1.5 * float(np.median(spacing[:, -1]))), max(eps_m, 1.2))
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(points[rep])
    lab = np.asarray(pc.cluster_dbscan(eps=eps_m, min_points=min_points, print_progress=False))
    _, nearest = cKDTree(points[rep]).query(points, k=1)
    labels = lab[nearest]
    # renumber by size (largest first) so that "the two largest clusters" is labels 0 and 1
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    order = ids[np.argsort(-counts)]
    remap = np.full(labels.max() + 2 if len(labels) else 1, -1)
    remap[order] = np.arange(len(order))
    return np.where(labels >= 0, remap[np.maximum(labels, 0)], -1)


def name_clusters(points: np.ndarray, labels: np.ndarray, footprints: dict, margin_m: float = 2.0,
                  min_share: float = 0.5) -> dict[int, str]:
    """Cluster -> building name: the footprint (grown by ``margin_m``, a rough map) holding
    most of the cluster's points, when it holds at least ``min_share`` of them."""
    import shapely

    out = {}
    grown = {name: fp.buffer(margin_m) for name, fp in footprints.items()}
    for c in np.unique(labels[labels >= 0]):
        xy = points[labels == c, :2]
        shares = {name: float(shapely.contains_xy(g, xy[:, 0], xy[:, 1]).mean()) for name, g in grown.items()}
        best = max(shares, key=shares.get) if shares else None
        if best is not None and shares[best] >= min_share:
            out[int(c)] = best
    return out
