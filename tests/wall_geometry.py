"""Geometry for checking an SfM model's walls against known cameras (tests/test_wall_geometry.py,
benchmarks/bench_sfm.py --part walls): triangulation of tracks with known projection matrices,
sequential RANSAC of the dominant planes of a cloud, and the distances between those planes.

Plain numpy (and scipy's KD-tree) on plain arrays. Not product code: the distance stage finds
its walls its own way (plugins/distance/planes.py, whose 3-point plane RANSAC and surface test
are reused here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plugins.distance.planes import _plane_ransac, fills_plane


# ---------------------------------------------------------------------------------------------
# cameras and triangulation


def projection(K: np.ndarray, R_world_from_cam: np.ndarray, C: np.ndarray) -> np.ndarray:
    """3x4 ``P = K [R^T | -R^T C]`` for a camera with centre ``C`` whose axes are
    ``R_world_from_cam`` (x_world = R x_cam + C: Strecha's and cameras_enu.json's convention)."""
    Rt = np.asarray(R_world_from_cam, float).T
    return np.asarray(K, float) @ np.hstack([Rt, -Rt @ np.asarray(C, float).reshape(3, 1)])


def pad_tracks(tracks: list[list[tuple[int, float, float]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracks (each a list of ``(camera, x_px, y_px)``) as padded arrays: camera index (N, L),
    pixel (N, L, 2) and valid (N, L)."""
    n, L = len(tracks), max((len(t) for t in tracks), default=0)
    cam = np.zeros((n, L), int)
    uv = np.zeros((n, L, 2))
    valid = np.zeros((n, L), bool)
    for i, t in enumerate(tracks):
        a = np.asarray(t, float).reshape(-1, 3)
        cam[i, :len(a)] = a[:, 0].astype(int)
        uv[i, :len(a)] = a[:, 1:]
        valid[i, :len(a)] = True
    return cam, uv, valid


def triangulate(P: np.ndarray, cam: np.ndarray, uv: np.ndarray, valid: np.ndarray,
                iterations: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points seen by known cameras ``P`` (M, 3, 4) at pixels ``uv`` (N, L, 2) of cameras
    ``cam`` (N, L) where ``valid``: linear DLT on each track, then Gauss-Newton steps on the
    reprojection error in pixels. Returns (points (N, 3), RMS reprojection error (N,) px, in
    front of every camera (N,) bool); a track with fewer than 2 views gives NaN."""
    P = np.asarray(P, float)
    Pn = P[cam]  # (N, L, 3, 4)
    w = valid[..., None].astype(float)
    rows = np.concatenate([(uv[..., 0:1] * Pn[..., 2, :] - Pn[..., 0, :]) * w,
                           (uv[..., 1:2] * Pn[..., 2, :] - Pn[..., 1, :]) * w], axis=1)  # (N, 2L, 4)
    rows /= np.maximum(np.linalg.norm(rows, axis=2, keepdims=True), 1e-12)  # each equation to unit norm
    X_h = np.linalg.svd(rows)[2][:, -1, :]
    X = X_h[:, :3] / np.where(np.abs(X_h[:, 3:]) > 1e-12, X_h[:, 3:], 1e-12)
    for _ in range(iterations):
        h = np.einsum("nlij,nj->nli", Pn[..., :3], X) + Pn[..., 3]  # (N, L, 3)
        z = np.where(np.abs(h[..., 2]) > 1e-9, h[..., 2], 1e-9)
        proj = h[..., :2] / z[..., None]
        r = (proj - uv) * w  # (N, L, 2)
        J = (Pn[..., :2, :3] - proj[..., None] * Pn[..., 2:3, :3]) / z[..., None, None] * w[..., None]  # (N,L,2,3)
        J = J.reshape(len(X), -1, 3)
        JtJ = np.einsum("nki,nkj->nij", J, J) + 1e-9 * np.eye(3)
        Jtr = np.einsum("nki,nk->ni", J, r.reshape(len(X), -1))
        X = X - np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
    h = np.einsum("nlij,nj->nli", Pn[..., :3], X) + Pn[..., 3]
    depth_ok = np.where(valid, h[..., 2] > 0, True).all(axis=1)
    proj = h[..., :2] / np.where(np.abs(h[..., 2]) > 1e-9, h[..., 2], 1e-9)[..., None]
    err2 = (((proj - uv) ** 2).sum(axis=2) * valid).sum(axis=1) / np.maximum(valid.sum(axis=1), 1)
    few = valid.sum(axis=1) < 2
    X[few] = np.nan
    return X, np.sqrt(err2), depth_ok & ~few


# ---------------------------------------------------------------------------------------------
# planes


@dataclass
class Plane:
    normal: np.ndarray  # (3,) unit
    offset_m: float  # normal . p on the plane
    inliers: np.ndarray  # indices into the cloud
    centroid: np.ndarray  # (3,) of the inliers
    rms_m: float


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
    """Least-squares plane: (unit normal, offset, centroid, RMS distance)."""
    c = points.mean(axis=0)
    normal = np.linalg.svd(points - c, full_matrices=False)[2][2]
    res = (points - c) @ normal
    return normal, float(normal @ c), c, float(np.sqrt(np.mean(res ** 2)))


def dominant_planes(points: np.ndarray, tol_m: float, max_planes: int = 5, min_inliers: int = 200,
                    min_share: float = 0.03, seed: int = 0) -> list[Plane]:
    """The cloud's dominant planes, largest first, by sequential RANSAC: the plane with the most
    points within ``tol_m`` among the points not yet taken, refined by least squares (twice),
    kept when it holds at least ``min_inliers`` and ``min_share`` of the cloud and its points
    cover it like a surface (not a curve through a rounded object); its points are then taken
    away and the next plane searched. A rejected candidate's points are set aside too; the
    search stops after ``2 * max_planes`` candidates."""
    pts = np.asarray(points, float)
    ok = np.isfinite(pts).all(axis=1)
    free = ok.copy()
    need = max(min_inliers, int(min_share * ok.sum()))
    rng = np.random.default_rng(seed)
    planes: list[Plane] = []
    for _ in range(2 * max_planes):
        if len(planes) >= max_planes or free.sum() < need:
            break
        idx_free = np.flatnonzero(free)
        found = _plane_ransac(pts[idx_free], tol_m, rng, iterations=500)
        if found is None:
            break
        inl = idx_free[found[2]]
        for _ in range(2):
            if len(inl) < 3:
                break
            normal, off, _, _ = fit_plane(pts[inl])
            inl = idx_free[np.abs(pts[idx_free] @ normal - off) < tol_m]
        free[inl] = False
        if len(inl) < need:
            break  # the best plane left is too small: so is every other
        normal, off, c, rms = fit_plane(pts[inl])
        e1 = np.linalg.svd(pts[inl] - c, full_matrices=False)[2][0]
        uv = np.column_stack([(pts[inl] - c) @ e1, (pts[inl] - c) @ np.cross(normal, e1)])
        if not fills_plane(uv, 0.2):
            continue
        planes.append(Plane(normal, off, inl, c, rms))
    return planes


def assign_to_planes(points: np.ndarray, planes: list[Plane], reference: np.ndarray, tol_m: float,
                     radius_m: float) -> list[np.ndarray]:
    """For another cloud in the same frame as ``reference`` (the cloud ``planes`` were found
    on): per plane, the indices of ``points`` within ``tol_m`` of it and within ``radius_m`` of
    one of its inliers (the same patch of wall, not the plane's extension); a point near two
    planes goes to the nearer."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, float)
    d = np.full((len(planes), len(pts)), np.inf)
    for k, p in enumerate(planes):
        dist = np.abs(pts @ p.normal - p.offset_m)
        near = cKDTree(reference[p.inliers]).query(np.nan_to_num(pts), distance_upper_bound=radius_m)[0] < radius_m
        d[k, (dist < tol_m) & near] = dist[(dist < tol_m) & near]
    best = np.argmin(d, axis=0) if len(planes) else np.zeros(len(pts), int)
    return [np.flatnonzero((best == k) & np.isfinite(d[k])) for k in range(len(planes))]


PARALLEL_DEG = 15.0


def plane_distances(points: np.ndarray, inliers: list[np.ndarray], parallel_deg: float = PARALLEL_DEG) -> list[dict]:
    """Distances between planes, each fitted (least squares) on ``points[inliers[k]]``.

    For each pair (i < j): when the normals are within ``parallel_deg`` (``kind`` parallel),
    the separation of the two centroids along the mean normal (the plane-to-plane distance
    where the walls are); otherwise (``kind`` cross) the mean of the distance from plane i to
    j's centroid and from plane j to i's centroid. Both are distances between points of the
    cloud along directions the cloud defines, so a similarity scales them by exactly its scale;
    only the model's shape and scale change them."""
    fits = [fit_plane(points[idx]) for idx in inliers]
    cos_par = math.cos(math.radians(parallel_deg))
    out = []
    for i in range(len(fits)):
        for j in range(i + 1, len(fits)):
            ni, _, ci, _ = fits[i]
            nj, _, cj, _ = fits[j]
            dot = float(ni @ nj)
            if abs(dot) >= cos_par:
                n = ni + math.copysign(1.0, dot) * nj
                n /= np.linalg.norm(n)
                kind, metres = "parallel", abs(float(n @ (cj - ci)))
            else:
                kind, metres = "cross", 0.5 * (abs(float(ni @ (cj - ci))) + abs(float(nj @ (ci - cj))))
            out.append({"pair": (i, j), "kind": kind, "metres": metres,
                        "angle_deg": math.degrees(math.acos(min(1.0, abs(dot))))})
    return out


# ---------------------------------------------------------------------------------------------
# a pycolmap model's tracks


def model_tracks(rec, names: list[str], factor: float, max_error_px: float = 2.0, min_track: int = 3):
    """The points of a pycolmap model that the sfm stage keeps (mean reprojection error at most
    ``max_error_px``, seen in ``min_track`` images): (xyz (N, 3) in the model's frame, tracks:
    per point a list of (photo index in ``names``, x_px, y_px) in the full-size photos' OpenCV
    pixels). The model's images were the photos scaled by ``factor``; COLMAP puts pixel centres
    at half-integers."""
    index = {n: i for i, n in enumerate(names)}
    xy = {iid: np.array([p.xy for p in im.points2D]) for iid, im in rec.images.items()}
    photo = {iid: index[im.name] for iid, im in rec.images.items()}
    xyz, tracks = [], []
    for p in rec.points3D.values():
        if p.error > max_error_px or p.track.length() < min_track:
            continue
        xyz.append(p.xyz)
        tracks.append([(photo[e.image_id], *(xy[e.image_id][e.point2D_idx] / factor - 0.5))
                       for e in p.track.elements])
    return np.asarray(xyz, float).reshape(-1, 3), tracks
