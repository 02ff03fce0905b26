"""Two-view stereo between neighbouring frames with known poses: a denser cloud where the sparse
one is too thin for plane fitting (a wall seen from far, a flight with few features).

For each reference frame the partner is the next frame of the same placed model whose baseline
is ``baseline_ratio`` of the scene's depth there (the median depth of the sparse points it
sees). The pair is rectified (``cv2.stereoRectify``; a baseline along the image's rows or its
columns alike: the rectified images are transposed for a vertical one), matched by semi-global
block matching in the disparity range that the sparse depths allow, and every ``step_px``-th
pixel triangulated from the two cameras' rays (the midpoint of their closest approach), so no
sign convention of the rectification enters. Vegetation pixels (the frames' masks) are left out.

Single pairs mismatch on repetitive or blank texture, so the points are fused on a
``voxel_m`` grid and a voxel is kept only when ``min_pairs`` different pairs put a point in it;
its point is their mean. All positions are ENU metres in the site frame, like the cameras.

Dense multi-view stereo (COLMAP's PatchMatch) needs CUDA; this needs only OpenCV on the CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np


@dataclass
class View:
    """A placed frame: centre (ENU m), R_world_from_camera (x right, y down, z forward), the
    intrinsics at the image's size, the model it belongs to, and a loader of (BGR, mask or None)."""
    frame: int
    model: int
    centre_m: np.ndarray
    R_wc: np.ndarray
    K: np.ndarray
    load: Callable[[], tuple[np.ndarray, np.ndarray | None]]
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV's k1 k2 p1 p2 k3 of the frames as stored


@dataclass
class DenseOptions:
    baseline_ratio: float = 0.08  # stereo baseline / median depth of the scene
    max_angle_deg: float = 20.0  # partners' optical axes at most this far apart
    min_sideways: float = 0.8  # share of the baseline across the view (sine of its angle to the axis)
    image_px: int = 640  # long side the images are matched at
    step_px: int = 2  # every n-th pixel of the reference is triangulated
    voxel_m: float = 0.05
    min_pairs: int = 2  # pairs that must agree on a voxel
    max_pairs: int = 150  # reference frames, evenly spread
    max_points: int = 400_000


def median_depths(views: list[View], sparse_xyz: np.ndarray, size_px: tuple[int, int], max_points: int = 20000,
                  min_seen: int = 20) -> np.ndarray:
    """The median depth (m) of the sparse points in front of each view and inside its frame (NaN
    where it sees fewer than ``min_seen``)."""
    pts = np.asarray(sparse_xyz, float)
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    w, h = size_px
    out = np.full(len(views), np.nan)
    for k, v in enumerate(views):
        x = (pts - v.centre_m) @ v.R_wc  # camera coordinates
        z = x[:, 2]
        front = z > 0.1
        uv = x[front, :2] / z[front, None] * np.diag(v.K)[:2] + v.K[:2, 2]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        if inside.sum() >= min_seen:
            out[k] = float(np.median(z[front][inside]))
    return out


def stereo_pairs(views: list[View], depths: np.ndarray, o: DenseOptions) -> list[tuple[int, int]]:
    """(reference, partner) index pairs: per reference, the first later view of its model at a
    baseline of ``baseline_ratio`` of its depth (up to twice that), looking the same way, the
    baseline across the view (a forward camera moving forward gives no pairs)."""
    cos_max = math.cos(math.radians(o.max_angle_deg))
    pairs = []
    for i, v in enumerate(views):
        if not np.isfinite(depths[i]):
            continue
        want = o.baseline_ratio * depths[i]
        for j in range(i + 1, len(views)):
            u = views[j]
            if u.model != v.model:
                continue
            if float(v.R_wc[:, 2] @ u.R_wc[:, 2]) < cos_max:
                break  # the camera turned: the pass ended
            step = u.centre_m - v.centre_m
            b = float(np.linalg.norm(step))
            if b >= want:
                # rectified stereo needs a sideways baseline: moving along the view puts the
                # epipoles in the frame and the rectified images degenerate
                sideways = math.sqrt(max(0.0, 1.0 - (float(step @ v.R_wc[:, 2]) / b) ** 2))
                if b <= 2.0 * want and sideways >= o.min_sideways:
                    pairs.append((i, j))
                break
    if len(pairs) > o.max_pairs:
        keep = np.linspace(0, len(pairs) - 1, o.max_pairs).round().astype(int)
        pairs = [pairs[k] for k in np.unique(keep)]
    return pairs


def _scaled(img: np.ndarray, mask, K: np.ndarray, long_px: int):
    h, w = img.shape[:2]
    f = min(1.0, long_px / max(h, w)) if long_px else 1.0
    if mask is not None:
        mask = (np.asarray(mask) > 0).astype(np.uint8)
    if f < 1.0:
        img = cv2.resize(img, (round(w * f), round(h * f)), interpolation=cv2.INTER_AREA)
        if mask is not None:
            mask = cv2.resize(mask, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST)
        K = np.diag([f, f, 1.0]) @ K
    return img, mask, K


def pair_points(a: View, b: View, depth_m: float, o: DenseOptions) -> tuple[np.ndarray, np.ndarray]:
    """Points (ENU m) and their colours (RGB 0..255) from one rectified, block-matched pair."""
    img_a, mask_a, K = _scaled(*a.load(), a.K, o.image_px)
    img_b, _, _ = _scaled(*b.load(), b.K, o.image_px)  # only the reference's mask is used
    h, w = img_a.shape[:2]
    R = b.R_wc.T @ a.R_wc  # camera a's coordinates to camera b's
    T = b.R_wc.T @ (a.centre_m - b.centre_m)
    dist = np.asarray(a.distortion, float)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K, dist, K, dist, (w, h), R, T.reshape(3, 1), alpha=0)
    maps = [cv2.initUndistortRectifyMap(K, dist, Ri, Pi, (w, h), cv2.CV_32FC1) for Ri, Pi in ((R1, P1), (R2, P2))]
    ra, rb = (cv2.remap(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), mx, my, cv2.INTER_LINEAR)
              for img, (mx, my) in ((img_a, maps[0]), (img_b, maps[1])))
    valid = cv2.remap(np.full((h, w), 255, np.uint8), *maps[0], cv2.INTER_NEAREST) > 0
    if mask_a is not None:
        valid &= cv2.remap(mask_a, *maps[0], cv2.INTER_NEAREST) == 0
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    # the disparity of a point at depth z on a's axis, with its sign: x_a - x_b in the rectified images
    X = R1 @ np.array([0.0, 0.0, depth_m])
    pa, pb = P1 @ np.append(X, 1.0), P2 @ np.append(X, 1.0)
    axis = 1 if vertical else 0
    d_mid = float(pa[axis] / pa[2] - pb[axis] / pb[2])
    if vertical:
        ra, rb, valid = ra.T.copy(), rb.T.copy(), valid.T.copy()
    d_lo, d_hi = sorted((d_mid / 2.5, d_mid * 2.5))  # depths 0.4 to 2.5 times the median
    min_d = int(math.floor(d_lo))
    num = int(math.ceil((d_hi - min_d) / 16.0)) * 16
    if num < 16 or num > 256:
        return np.zeros((0, 3)), np.zeros((0, 3))
    block = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=min_d, numDisparities=num, blockSize=block, P1=8 * block * block,
                                 P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM)
    disp = sgbm.compute(ra, rb).astype(np.float32) / 16.0
    ok = (disp >= min_d) & valid
    refined = refine_disparity(ra, rb, np.where(ok, disp, 0.0).astype(np.float32))
    ok &= np.abs(refined - disp) <= 1.0  # a refinement that wandered off its match is no match
    disp = refined
    sub = np.zeros_like(ok)
    sub[::max(o.step_px, 1), ::max(o.step_px, 1)] = True
    ys, xs = np.nonzero(ok & sub)
    d = disp[ys, xs]
    if vertical:  # back to the rectified images' own (x, y): the disparity runs along y
        xa, ya, xb, yb = ys.astype(float), xs.astype(float), ys.astype(float), xs - d
    else:
        xa, ya, xb, yb = xs.astype(float), ys.astype(float), xs - d, ys.astype(float)
    Kr = P1[:, :3]
    rays_a = _rays(Kr, R1, xa, ya) @ a.R_wc.T  # world directions
    rays_b = _rays(Kr, R2, xb, yb) @ b.R_wc.T
    pts, good = _midpoints(a.centre_m, rays_a, b.centre_m, rays_b, depth_m)
    colour_img = cv2.remap(img_a, *maps[0], cv2.INTER_LINEAR)
    if vertical:
        colour = colour_img[xs, ys]
    else:
        colour = colour_img[ys, xs]
    return pts[good], colour[good][:, ::-1].astype(float)


def refine_disparity(left: np.ndarray, right: np.ndarray, disp: np.ndarray, window_px: int = 7,
                     iterations: int = 3) -> np.ndarray:
    """Sub-pixel disparities by Gauss-Newton on the window's intensities: semi-global matching
    locks onto whole pixels (a wall 8 m off read 41.0 px where 40.69 px is true: 6 cm nearer), so
    each disparity is moved by ``sum(g (R(x - d) - L)) / sum(g^2)`` over a ``window_px`` box,
    ``g`` the right image's gradient there, a few times."""
    L, R = left.astype(np.float32), right.astype(np.float32)
    gx = cv2.Sobel(R, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    h, w = L.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    d = disp.copy()
    box = (window_px, window_px)
    for _ in range(iterations):
        mx = xs - d
        rw = cv2.remap(R, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g = cv2.remap(gx, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        num = cv2.boxFilter(g * (rw - L), -1, box, normalize=False)
        den = cv2.boxFilter(g * g, -1, box, normalize=False)
        d += np.clip(num / np.maximum(den, 1e-3), -1.0, 1.0)
    return d


def _rays(Kr: np.ndarray, Ri: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Unit rays in the original camera's coordinates of rectified pixels (x, y)."""
    pix = np.column_stack([x, y, np.ones_like(x)])
    r = np.linalg.solve(Kr, pix.T).T @ Ri  # rectified camera to original: R_i^T
    return r / np.linalg.norm(r, axis=1, keepdims=True)


def _midpoints(ca, ra, cb, rb, depth_m: float, min_angle_deg: float = 1.0):
    """The midpoints of the closest approach of rays ``ca + s ra`` and ``cb + t rb``, and which are
    in front of both cameras, at least ``min_angle_deg`` apart and within 4 median depths."""
    w = ca - cb
    a, b, c = 1.0, np.einsum("ij,ij->i", ra, rb), 1.0
    d, e = ra @ w, rb @ w
    den = a * c - b * b
    den = np.where(np.abs(den) < 1e-12, np.nan, den)
    s = (b * e - c * d) / den
    t = (a * e - b * d) / den
    pts = 0.5 * ((ca + s[:, None] * ra) + (cb + t[:, None] * rb))
    angle_ok = b < math.cos(math.radians(min_angle_deg))
    good = np.isfinite(s) & (s > 0) & (t > 0) & angle_ok & (s < 4.0 * depth_m)
    return pts, good


def fuse(chunks: list[tuple[np.ndarray, np.ndarray]], o: DenseOptions) -> tuple[np.ndarray, np.ndarray]:
    """The mean point and colour of each ``voxel_m`` voxel that ``min_pairs`` pairs agree on."""
    if not chunks:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    pts = np.vstack([p for p, _ in chunks])
    cols = np.vstack([c for _, c in chunks])
    pair = np.concatenate([np.full(len(p), k) for k, (p, _) in enumerate(chunks)])
    if not len(pts):
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    keys = np.floor(pts / o.voxel_m).astype(np.int64)
    _, vox = np.unique(keys, axis=0, return_inverse=True)
    vox = vox.ravel()
    n_vox = int(vox.max()) + 1
    # pairs per voxel: unique (voxel, pair) combinations counted per voxel
    vp = np.unique(vox * len(chunks) + pair)
    pairs_per = np.bincount(vp // len(chunks), minlength=n_vox)
    count = np.bincount(vox, minlength=n_vox).astype(float)
    mean = np.column_stack([np.bincount(vox, pts[:, k], n_vox) for k in range(3)]) / count[:, None]
    colour = np.column_stack([np.bincount(vox, cols[:, k], n_vox) for k in range(3)]) / count[:, None]
    keep = pairs_per >= o.min_pairs
    mean, colour = mean[keep], colour[keep]
    if len(mean) > o.max_points:
        idx = np.random.default_rng(0).choice(len(mean), o.max_points, replace=False)
        mean, colour = mean[idx], colour[idx]
    return mean, np.clip(colour, 0, 255).astype(np.uint8)


def dense_cloud(views: list[View], sparse_xyz: np.ndarray, size_px: tuple[int, int], o: DenseOptions,
                progress=lambda f: None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(points ENU m, RGB uint8, model id per point, stereo pairs used) for ``views`` (in flight
    order) around the sparse cloud ``sparse_xyz``."""
    depths = median_depths(views, sparse_xyz, size_px)
    pairs = stereo_pairs(views, depths, o)
    by_model: dict[int, list] = {}
    for k, (i, j) in enumerate(pairs):
        p, c = pair_points(views[i], views[j], float(depths[i]), o)
        by_model.setdefault(views[i].model, []).append((p, c))
        progress((k + 1) / max(len(pairs), 1))
    xyz, rgb, ids = [np.zeros((0, 3))], [np.zeros((0, 3), np.uint8)], [np.zeros(0, np.uint16)]
    for model, chunks in by_model.items():
        p, c = fuse(chunks, o)
        xyz.append(p)
        rgb.append(c)
        ids.append(np.full(len(p), model, np.uint16))
    return np.vstack(xyz), np.vstack(rgb), np.concatenate(ids), len(pairs)
