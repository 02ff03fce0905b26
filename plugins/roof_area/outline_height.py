"""The height of a roof's outline, point by point, for the perspective-correct area.

Back-projecting a roof outline onto one horizontal plane at the eaves is right only where the
outline lies at the eaves. A gable roof's ends rise to the ridge: seen obliquely, the apex of
each gable end lies ``rise`` above that plane, so its ray meets the plane ``rise / tan(depression)``
farther from the camera, and the plan grows two triangles (the -60 degree pass over the
benchmark's gable: +0.4 m at each end of a 14 m roof, +3 % of its area). Here each outline
vertex gets its own height from the imagery: a plane sweep (the horizontal plane's homography
between frame i and partner frames, ``height_mask.plane_homography_px``) over a small window just
inside the outline, the height whose warp matches best over all partners; the outline is then
back-projected vertex by vertex onto those heights. Windows without texture or without a clear
best height keep the roof plane's height. The footprint plays no part.
"""

from __future__ import annotations

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.camera_pose import rays_enu

from .height_mask import plane_homography_px


def densify_ring(ring_px: np.ndarray, step_px: float = 3.0) -> np.ndarray:
    """The closed ring's vertices (N, 2, first not repeated) with points added every ``step_px``."""
    pts = np.asarray(ring_px, float)
    if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]
    out = []
    for a, b in zip(pts, np.roll(pts, -1, axis=0)):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_px)))
        out.extend(a + (b - a) * t for t in np.arange(n) / n)
    return np.asarray(out)


def inward_points(ring_px: np.ndarray, mask: np.ndarray, offset_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex moved ``offset_px`` inside the mask along the outline's normal; and whether that
    point is in the mask."""
    t = np.roll(ring_px, -1, axis=0) - np.roll(ring_px, 1, axis=0)
    n = np.column_stack([-t[:, 1], t[:, 0]]) / np.maximum(np.linalg.norm(t, axis=1), 1e-9)[:, None]
    h, w = mask.shape

    def inside(p):
        x = np.clip(np.round(p[:, 0]).astype(int), 0, w - 1)
        y = np.clip(np.round(p[:, 1]).astype(int), 0, h - 1)
        return mask[y, x]

    a, b = ring_px + offset_px * n, ring_px - offset_px * n
    ia, ib = inside(a), inside(b)
    use_b = ib & ~ia
    pts = np.where(use_b[:, None], b, a)
    return pts, ia | ib


def _sample(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``gray`` at ``pts`` (..., 2); NaN outside the image."""
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 2).astype(np.float32)
    cols = 1024  # remap's maps are images: under 32767 rows and columns
    pad = (-len(flat)) % cols
    grid = np.vstack([flat, np.zeros((pad, 2), np.float32)]).reshape(-1, cols, 2)
    v = cv2.remap(gray, np.ascontiguousarray(grid[..., 0]), np.ascontiguousarray(grid[..., 1]), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    h, w = gray.shape
    out = v.reshape(-1)[:len(flat)].astype(np.float64)
    out[(flat[:, 0] < 0) | (flat[:, 0] > w - 1) | (flat[:, 1] < 0) | (flat[:, 1] > h - 1)] = np.nan
    return out.reshape(shape)


def vertex_heights(gray_i: np.ndarray, partners: list, K: np.ndarray, pose_i, ring_px: np.ndarray,
                   mask_und: np.ndarray, z_roof_m: float, below_m: float = 0.6, above_m: float | None = None,
                   step_m: float = 0.1, window_px: int = 7, offset_px: float = 5.0, min_contrast: float = 0.25,
                   min_texture: float = 2.0, max_offset_frac: float = 0.15) -> np.ndarray:
    """Height (ENU up, metres) at each vertex of ``ring_px`` (undistorted pixels of frame i), NaN
    where the imagery does not tell: the plane-sweep height of a ``window_px`` window centred
    ``offset_px`` inside the outline, swept from ``below_m`` under the roof plane to ``above_m``
    over it (default 0.6 of the plane's height, at least 1.5 m). ``partners``: ``(gray_j, Hn_ground,
    pose_j)`` with the ground's normalised homography from frame i to frame j. A height counts
    where the best warp's error is at least ``min_contrast`` below the median over the sweep, the
    window has texture (``min_texture`` grey levels) and the best lies inside the sweep. A partner
    whose median height along the outline is more than ``max_offset_frac`` of the plane's height
    (at least 0.5 m) off the plane is left out (its ground homography is another plane's)."""
    n = len(ring_px)
    if n == 0 or not partners:
        return np.full(n, np.nan)
    centres, ok = inward_points(ring_px, mask_und, offset_px)
    r = window_px // 2
    gy, gx = np.mgrid[-r:r + 1, -r:r + 1]
    grid = np.column_stack([gx.ravel(), gy.ravel()]).astype(float)
    pts = centres[:, None, :] + grid[None]  # (n, m, 2)
    vi = _sample(gray_i, pts)
    ok &= np.isfinite(vi).all(1)
    vi = np.where(ok[:, None], vi, 0.0)
    ok &= vi.std(axis=1) >= min_texture
    vi = vi - vi.mean(axis=1, keepdims=True)
    top = above_m if above_m is not None else max(1.5, 0.6 * z_roof_m)
    heights = z_roof_m + np.arange(-below_m, top + 0.5 * step_m, step_m)
    flat = pts.reshape(-1, 1, 2)
    errs = []
    for gray_j, Hn, pose_j in partners:
        e_j = np.full((len(heights), n), np.inf)
        for k, hk in enumerate(heights):
            H = plane_homography_px(Hn, K, pose_i, pose_j, float(hk))
            q = cv2.perspectiveTransform(flat, H).reshape(pts.shape)
            vj = _sample(gray_j, q)
            good = np.isfinite(vj).all(1)
            vj = vj[good] - vj[good].mean(axis=1, keepdims=True)
            e_j[k, good] = np.abs(vi[good] - vj).mean(axis=1)
        errs.append(e_j)
    # a partner whose ground homography locked onto another plane (a roof, a facade) puts the whole
    # outline metres off: most of an outline lies at the eaves, the plane's height, so a partner
    # whose median height along it is far from the plane is left out
    tol = max(0.5, max_offset_frac * z_roof_m)
    kept = [e for e in errs if (np.isfinite(e).all(0) & ok).any()
            and abs(float(np.median(heights[np.argmin(e[:, np.isfinite(e).all(0) & ok], axis=0)])) - z_roof_m) <= tol]
    if not kept:
        return np.full(n, np.nan)
    err = np.mean(kept, axis=0)
    full = np.isfinite(err).all(0)
    err = np.where(np.isfinite(err), err, np.inf)
    best = np.argmin(err, axis=0)
    emin = err[best, np.arange(n)]
    med = np.median(err, axis=0)
    ok &= full & (best > 0) & (best < len(heights) - 1) & (emin < (1.0 - min_contrast) * med)
    # sub-step: the parabola through the best and its neighbours
    kk = np.clip(best, 1, len(heights) - 2)
    e0, e1, e2 = err[kk - 1, np.arange(n)], err[kk, np.arange(n)], err[kk + 1, np.arange(n)]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(np.isfinite(e0 + e2) & (e0 + e2 - 2 * e1 > 0), 0.5 * (e0 - e2) / (e0 + e2 - 2 * e1), 0.0)
    z = heights[kk] + np.clip(frac, -0.5, 0.5) * step_m
    return np.where(ok, z, np.nan)


def edge_heights(gray_i: np.ndarray, partners: list, K: np.ndarray, pose_i, ring_px: np.ndarray,
                 mask_und: np.ndarray, z_roof_m: float, offsets_px: tuple[float, float] = (4.0, 9.0)) -> np.ndarray:
    """Height at each vertex of the outline itself: the plane-sweep heights (``vertex_heights``) at
    two depths inside the outline, extrapolated linearly to it (the roof rises from the eaves
    inwards: the height a few pixels in is above the eaves'; along a gable's end it is the edge's);
    the nearer one where the farther is not measured."""
    a = vertex_heights(gray_i, partners, K, pose_i, ring_px, mask_und, z_roof_m, offset_px=offsets_px[0])
    b = vertex_heights(gray_i, partners, K, pose_i, ring_px, mask_und, z_roof_m, offset_px=offsets_px[1])
    k = offsets_px[0] / (offsets_px[1] - offsets_px[0])
    return np.where(np.isfinite(b), a - k * (b - a), a)


def smooth_heights(z: np.ndarray, z_default: float, window_frac: float = 0.05, min_rise_m: float = 0.3) -> np.ndarray:
    """The outline's heights: a circular running median of the vertex heights over ``window_frac``
    of the outline (at least 7 vertices; NaN ignored: a rooftop object next to the edge is shorter
    than that, a gable's end is not), kept where it rises clearly above the roof plane ``z_default`` (by more
    than twice the vertex heights' own scatter about it, at least ``min_rise_m``: a gable's end),
    else the plane (the eaves, which the plane's height measures from many more points; a
    measured height under the plane is noise or a facade the height check did not take out)."""
    n = len(z)
    if n == 0:
        return z
    half = max(3, int(window_frac * n) // 2)
    idx = (np.arange(n)[:, None] + np.arange(-half, half + 1)[None]) % n
    vals = z[idx]
    have = np.isfinite(vals).sum(1) >= max(2, half)
    med = np.full(n, np.nan)
    med[have] = np.nanmedian(vals[have], axis=1)
    res = (z - med)[np.isfinite(z) & np.isfinite(med)]
    scatter = 1.4826 * float(np.median(np.abs(res))) if len(res) else 0.0
    rises = np.isfinite(med) & (med - z_default > max(min_rise_m, 2.0 * scatter))
    return np.where(rises, med, z_default)


def backproject_heights(ring_px: np.ndarray, z_m: np.ndarray, K: np.ndarray, R_wc: np.ndarray,
                        centre_m: np.ndarray) -> Polygon | None:
    """The pixel ring (undistorted), each vertex on its own horizontal plane ``up = z_m[k]``, as an
    ENU (east, north) polygon; None when a ray does not meet its plane in front of the camera."""
    dirs = rays_enu(K, R_wc, np.asarray(ring_px, float))
    c = np.asarray(centre_m, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.asarray(z_m, float) - c[2]) / dirs[:, 2]
    if not np.all(np.isfinite(t) & (t > 0)):
        return None
    p = c[None, :2] + t[:, None] * dirs[:, :2]
    out = Polygon(p).buffer(0)
    if out.geom_type == "MultiPolygon":
        out = max(out.geoms, key=lambda g: g.area)
    return out
