"""Telemetry-anchored mosaicking of nadir frames (the paper's chain, made drift-free).

1. **Pairwise motion** between consecutive frames (the paper's chain): good-features-to-track,
   pyramidal Lucas-Kanade with a forward-backward check, a partial-affine (similarity) RANSAC;
   ORB matching when tracking fails (fast turns). A pair that cannot be matched breaks the chain.
2. **Anchoring**: each chain segment is fitted (Umeyama) to the synced GPS track: this measures the
   ground-sampling distance at the roof (metres per pixel: GPS metres over image pixels, no
   height guess needed) and places the segment in the site's ENU frame.
3. **Lane-to-lane overlaps**: frames whose predicted footprints overlap but are not neighbours in
   time (the next lane of a lawnmower pattern) are matched too, with the predicted relative
   transform as the starting flow.
4. **Global least squares** over every frame's similarity ``X = a u - b v + tx, Y = b u + a v + ty``
   (X east, Y south, metres): matched points agree, frame centres sit on their GPS fixes (weak),
   ``(a, b)`` follow the telemetry yaw and the measured GSD (weak). It is linear, solved sparse,
   reweighted twice (Huber) so that a bad fix or a bad pair cannot pull the mosaic.
5. **Components**: frames connected by matches form one mosaic each; a broken chain yields
   separate mosaics, reported, never one silently wrong one.

Everything works on plain arrays: greyscale images, optional (east, north) fixes and yaw
degrees per frame. The canvas and blending live in ``plugins.stitch.canvas``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np


@dataclass
class ChainSettings:
    work_width_px: int = 640  # tracking resolution
    max_corners: int = 500
    fb_max_px: float = 1.0  # forward-backward error allowed (work pixels)
    ransac_px: float = 2.0  # RANSAC reprojection threshold (work pixels)
    min_inliers: int = 25
    min_inliers_guided: int = 20  # a match started from the telemetry's guess and checked against it
    min_inlier_ratio: float = 0.3
    gps_sigma_m: float = 1.5  # absolute (bias and noise)
    gps_relative_sigma_m: float = 0.4  # between two fixes a second or two apart
    yaw_sigma_deg: float = 3.0  # absolute (compass)
    yaw_relative_sigma_deg: float = 1.5  # between two frames a second or two apart
    scale_sigma: float = 0.05  # relative
    match_sigma_px: float = 0.7
    lane_overlap_min: float = 0.25  # share of a frame's footprint
    lane_pairs_per_frame: int = 2
    points_per_pair: int = 24


@dataclass
class PairMatch:
    i: int  # earlier frame
    j: int  # later frame
    pts_i: np.ndarray  # (K, 2) full-resolution pixels in frame i
    pts_j: np.ndarray  # (K, 2) the same points in frame j
    M_ji: np.ndarray  # 2x3 similarity taking frame j pixels to frame i pixels
    inliers: int
    rmse_px: float
    method: str  # lk | lk-guided | orb


@dataclass
class ChainResult:
    transforms: list[np.ndarray | None]  # per frame 2x3 similarity pixel -> plane (X east, Y south)
    units: str  # "m" (anchored on GPS) or "px" (frame pixels of the component's first frame)
    gsd_m: float | None  # measured metres per pixel at the roof (anchored only)
    components: list[list[int]]  # frame indices, largest first
    pairs: list[PairMatch]
    breaks: list[dict]  # consecutive pairs that failed: {"i", "j", "reason"}
    rmse_px: float  # RMS disagreement of matched points after the solve, frame pixels
    anchored: bool
    gps_residual_m: float | None  # RMS of frame centres vs GPS fixes after the solve
    placement_ms: list[float] = field(default_factory=list)  # per consecutive pair: track + RANSAC + compose
    notes: list[str] = field(default_factory=list)
    # False when the scale is the altitude's prior (height above take-off over the focal length):
    # too few pairs measured it and the largest component's GPS track did not either
    gsd_measured: bool = True


# ---------------------------------------------------------------------------------------------
# pairwise matching


def work_grey(image: np.ndarray, width_px: int) -> tuple[np.ndarray, float]:
    """A greyscale copy at about ``width_px`` wide, and its scale (work px per full px)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    scale = min(1.0, width_px / grey.shape[1])
    if scale < 1.0:
        grey = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return grey, scale


class CornerFrame:
    """A grey frame's corners to track (``pts``) and its ORB keypoints and descriptors, made on
    demand (the fallback when tracking fails)."""

    def __init__(self, grey: np.ndarray, max_corners: int, min_distance_px: float):
        self.grey = grey
        pts = cv2.goodFeaturesToTrack(grey, max_corners, 0.01, min_distance_px, blockSize=7)
        self.pts = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)
        self._orb = None

    def orb(self):
        if self._orb is None:
            self._orb = cv2.ORB_create(1500).detectAndCompute(self.grey, None)
        return self._orb


class FrameFeatures(CornerFrame):
    """A frame prepared once for tracking: work-scale grey and its corners (ORB on demand)."""

    def __init__(self, grey: np.ndarray, s: "ChainSettings"):
        super().__init__(grey, s.max_corners, 8)
        self.win = (21, 21)
        self.pyr = grey  # OpenCV 5's Python binding takes no prebuilt pyramid


def _similarity(src: np.ndarray, dst: np.ndarray, ransac_px: float):
    if len(src) < 3:
        return None, None
    M, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=ransac_px,
                                         maxIters=2000, confidence=0.995, refineIters=10)
    if M is None:
        return None, None
    return M, inl.ravel().astype(bool)


def _nearest_plane(src: np.ndarray, dst: np.ndarray, s: "ChainSettings", centre: np.ndarray):
    """The similarity of the plane nearest the camera when two planes move differently.

    A nadir frame over a roof sees the roof and the ground beside it; their image motions differ
    by the ratio of their distances, and RANSAC takes whichever has more corners. The roof is the
    nearer plane, so of two well-supported motions the one that moves the image centre more wins."""
    M, inl = _similarity(src, dst, s.ransac_px)
    if M is None:
        return None, None
    rest = ~inl
    if rest.sum() >= s.min_inliers:
        M2, inl2 = _similarity(src[rest], dst[rest], s.ransac_px)
        if M2 is not None and inl2.sum() >= max(s.min_inliers, 0.25 * inl.sum()):
            shift1 = np.linalg.norm(_apply(M, centre[None])[0] - centre)
            shift2 = np.linalg.norm(_apply(M2, centre[None])[0] - centre)
            if shift2 > 1.05 * shift1:
                full = np.zeros_like(inl)
                full[np.flatnonzero(rest)[inl2]] = True
                return M2, full
    return M, inl


def _apply(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ M[:, :2].T + M[:, 2]


def _lk(fa: FrameFeatures, fb: FrameFeatures, s: ChainSettings, guess_ab: np.ndarray | None):
    """Corners of a tracked into b (forward-backward checked): (pts_a, pts_b) in work pixels."""
    pts = fa.pts
    if len(pts) < s.min_inliers:
        return None
    kw = dict(winSize=fa.win, maxLevel=4, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    if guess_ab is not None:
        init = _apply(guess_ab, pts).astype(np.float32)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(fa.pyr, fb.pyr, pts, init, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    else:
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(fa.pyr, fb.pyr, pts, None, **kw)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(fb.pyr, fa.pyr, nxt, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    fbe = np.linalg.norm(back - pts, axis=1)
    h, w = fb.grey.shape
    inside = (nxt[:, 0] >= 0) & (nxt[:, 1] >= 0) & (nxt[:, 0] < w) & (nxt[:, 1] < h)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fbe < s.fb_max_px) & inside
    return pts[ok], nxt[ok]


def _lk_derotated(fa: FrameFeatures, fb: FrameFeatures, s: ChainSettings, guess_ab: np.ndarray):
    """Lucas-Kanade tracks only translated patches: b is first warped into a's pixels with the
    guess (undoing a lane's 180 degree turn), tracked there, and the points mapped back into b."""
    h, w = fa.grey.shape
    to_a = cv2.invertAffineTransform(guess_ab)  # b px -> a px
    warped = cv2.warpAffine(fb.grey, to_a, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    valid = cv2.warpAffine(np.full(fb.grey.shape, 255, np.uint8), to_a, (w, h), flags=cv2.INTER_NEAREST)
    pts = fa.pts
    if len(pts) < s.min_inliers_guided:
        return None
    kw = dict(winSize=fa.win, maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(fa.grey, warped, pts, None, **kw)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(warped, fa.grey, nxt, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    fbe = np.linalg.norm(back - pts, axis=1)
    xi = np.clip(nxt[:, 0].round().astype(int), 0, w - 1)
    yi = np.clip(nxt[:, 1].round().astype(int), 0, h - 1)
    inside = (nxt[:, 0] >= 0) & (nxt[:, 1] >= 0) & (nxt[:, 0] < w) & (nxt[:, 1] < h)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fbe < s.fb_max_px) & inside
    ok &= cv2.erode(valid, np.ones((11, 11), np.uint8))[yi, xi] > 0  # away from the warp's empty border
    return pts[ok], _apply(guess_ab, nxt[ok]).astype(np.float32)


def _orb(fa: FrameFeatures, fb: FrameFeatures):
    ka, da = fa.orb()
    kb, db = fb.orb()
    if da is None or db is None or len(ka) < 10 or len(kb) < 10:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(da, db, k=2)
    matches = [m[0] for m in pairs if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]  # Lowe's ratio
    if len(matches) < 10:
        return None
    pa = np.float32([ka[m.queryIdx].pt for m in matches])
    pb = np.float32([kb[m.trainIdx].pt for m in matches])
    return pa, pb


def match_pair(fi: FrameFeatures, fj: FrameFeatures, scale: float, s: ChainSettings, i: int, j: int,
               guess_ji: np.ndarray | None = None, allow_orb: bool = True,
               allow_unguided: bool = True) -> tuple[PairMatch | None, str]:
    """Match frame j onto frame i; returns the match (full-resolution pixels) or the reason."""
    tries = [("lk", None)] if allow_unguided else []
    if guess_ji is not None:
        # the guessed full-res transform j -> i at work scale, inverted to i -> j for tracking
        g = guess_ji.copy()
        g[:, 2] *= scale
        tries.insert(0, ("lk-guided", cv2.invertAffineTransform(g)))
    if allow_orb:
        tries.append(("orb", None))
    reason = "no features"
    centre = np.array([fi.grey.shape[1] / 2.0, fi.grey.shape[0] / 2.0])
    for method, guess_ij in tries:
        if method == "orb":
            got = _orb(fi, fj)
        elif method == "lk-guided":
            got = _lk_derotated(fi, fj, s, guess_ij)
        else:
            got = _lk(fi, fj, s, None)
        if got is None:
            continue
        pa, pb = got
        M, inl = _nearest_plane(pb, pa, s, centre)
        if M is None:
            reason = f"{method}: no consistent motion"
            continue
        n = int(inl.sum())
        need = s.min_inliers_guided if method == "lk-guided" else s.min_inliers
        if n < need or (method == "orb" and n < s.min_inlier_ratio * len(pa)):
            reason = f"{method}: {n} of {len(pa)} matches agree"
            continue
        k = abs(math.hypot(M[0, 0], M[1, 0]) - 1.0)
        if k > 0.25:
            reason = f"{method}: scale change {1 + k:.2f} between frames"
            continue
        pa_f, pb_f = pa[inl] / scale, pb[inl] / scale
        M_full = M.copy()
        M_full[:, 2] /= scale
        err = np.linalg.norm(_apply(M_full, pb_f) - pa_f, axis=1)
        return PairMatch(i, j, pa_f, pb_f, M_full, n, float(np.sqrt(np.mean(err ** 2))), method), ""
    return None, reason


# ---------------------------------------------------------------------------------------------
# geometry helpers


def compose(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A after B, both 2x3."""
    A3 = np.vstack([A, [0, 0, 1]])
    B3 = np.vstack([B, [0, 0, 1]])
    return (A3 @ B3)[:2]


def umeyama_2d(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Similarity (2x3, no reflection) best mapping src points onto dst in least squares."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, d])
    R = U @ D @ Vt
    var = (xs ** 2).sum() / len(src)
    c = float((S * np.diag(D)).sum() / var) if var > 0 else 1.0
    t = mu_d - c * R @ mu_s
    return np.hstack([c * R, t[:, None]])


def footprint(M: np.ndarray, size_px: tuple[int, int]) -> np.ndarray:
    w, h = size_px
    return _apply(M, np.array([[0, 0], [w, 0], [w, h], [0, h]], float))


def _overlap_share(Mi, Mj, size_px) -> float:
    a = footprint(Mi, size_px).astype(np.float32)
    b = footprint(Mj, size_px).astype(np.float32)
    area, _ = cv2.intersectConvexConvex(a, b)
    return float(area) / max(abs(cv2.contourArea(a)), 1e-9)


# ---------------------------------------------------------------------------------------------
# the solve


def _components(n: int, edges: list[tuple[int, int]], valid: list[bool]) -> list[list[int]]:
    parent = list(range(n))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for i, j in edges:
        parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for k in range(n):
        if valid[k]:
            groups.setdefault(find(k), []).append(k)
    return sorted(groups.values(), key=lambda g: (-len(g), g[0]))


def _yaw_ab(yaw_deg: float, gsd: float) -> tuple[float, float]:
    # camera x (right) -> (cos y, -sin y) in ENU; in (X east, Y south) it is (cos y, sin y)
    y = math.radians(yaw_deg)
    return gsd * math.cos(y), gsd * math.sin(y)


def _wrap(a: np.ndarray | float):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _sparse_solve(rows, cols, vals, rhs, n_unknowns):
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    A = coo_matrix((vals, (rows, cols)), shape=(len(rhs), n_unknowns)).tocsr()
    return np.atleast_1d(spsolve((A.T @ A).tocsc(), A.T @ np.asarray(rhs)))


def solve_least_squares(n: int, pairs: list[PairMatch], fixes: list, yaws: list, gsd: float | None,
                        centre_px: np.ndarray, s: ChainSettings, init: list[np.ndarray | None],
                        members: list[int], unit_m: float) -> tuple[list[np.ndarray], dict]:
    """Similarities for ``members`` minimising the weighted residuals (see the module doc).

    Solved in two linear steps so that no scale can collapse: the frames' rotations from the
    pairs' relative rotations and the telemetry yaw, then (scale fixed: the measured GSD when
    anchored, the chain's otherwise) the translations from the matched points and the GPS fixes,
    reweighted (Huber) twice. ``unit_m``: plane units per pixel, to express pixel sigmas."""
    idx = {k: c for c, k in enumerate(members)}
    anchored = gsd is not None
    mine = [p for p in pairs if p.i in idx and p.j in idx]
    R = _solve_rotations(mine, yaws, gsd, s, init, members, idx)
    return _solve_translations(mine, fixes, anchored, centre_px, s, init, members, idx, R, unit_m)


def _solve_rotations(mine: list[PairMatch], yaws: list, gsd: float | None, s: ChainSettings,
                     init: list[np.ndarray | None], members: list[int], idx: dict[int, int]) -> dict[int, np.ndarray]:
    """Each member's scaled rotation (2x2): corrections to the initial angles from the pairs'
    relative rotations and (anchored) the telemetry yaw, at the measured GSD (anchored) or the
    chain's own scale."""
    m = len(members)
    anchored = gsd is not None
    theta0 = np.array([math.atan2(init[k][1, 0], init[k][0, 0]) for k in members])
    scale = np.array([gsd if anchored else math.hypot(init[k][0, 0], init[k][1, 0]) for k in members])
    rows, cols, vals, rhs = [], [], [], []
    for p in mine:
        phi = math.atan2(p.M_ji[1, 0], p.M_ji[0, 0])
        i, j = idx[p.i], idx[p.j]
        w = 1.0 / math.radians(0.1)
        r = len(rhs)
        rows += [r, r]
        cols += [j, i]
        vals += [w, -w]
        rhs.append(w * float(_wrap(phi - (theta0[j] - theta0[i]))))
    w_yaw = 1.0 / math.radians(s.yaw_sigma_deg)
    for k in members:
        if anchored and yaws[k] is not None:
            c = idx[k]
            rows.append(len(rhs))
            cols.append(c)
            vals.append(w_yaw)
            rhs.append(w_yaw * float(_wrap(math.radians(yaws[k]) - theta0[c])))
    rows.append(len(rhs))
    cols.append(0)
    vals.append(1e-3 if anchored else 1e3)  # gauge (unanchored) or a whisper (anchored)
    rhs.append(0.0)
    theta = theta0 + _sparse_solve(rows, cols, vals, rhs, m)
    return {k: scale[idx[k]] * np.array([[math.cos(theta[idx[k]]), -math.sin(theta[idx[k]])],
                                          [math.sin(theta[idx[k]]), math.cos(theta[idx[k]])]]) for k in members}


def _solve_translations(mine: list[PairMatch], fixes: list, anchored: bool, centre_px: np.ndarray, s: ChainSettings,
                        init: list[np.ndarray | None], members: list[int], idx: dict[int, int],
                        R: dict[int, np.ndarray], unit_m: float) -> tuple[list[np.ndarray], dict]:
    """The members' translations (rotations ``R`` fixed) from the matched points and the GPS
    fixes, reweighted (Huber) so that a bad pair or fix cannot pull the mosaic; the similarities
    and the residuals."""
    m = len(members)
    rng = np.random.default_rng(0)
    sub = []
    for p in mine:
        take = np.arange(len(p.pts_i))
        if len(take) > s.points_per_pair:
            take = rng.choice(take, s.points_per_pair, replace=False)
        sub.append((p, p.pts_i[take], p.pts_j[take]))
    pair_w = np.ones(len(sub))
    gps_w = {k: 1.0 for k in members}
    info: dict = {}
    t = None
    for _ in range(4):
        rows, cols, vals, rhs = [], [], [], []
        for q, (p, pi, pj) in enumerate(sub):
            w = pair_w[q] / (s.match_sigma_px * unit_m)
            i, j = idx[p.i], idx[p.j]
            d = pj @ R[p.j].T - pi @ R[p.i].T  # t_i - t_j = R_j p_j - R_i p_i
            for dx, dy in d:
                for axis, val in ((0, dx), (1, dy)):
                    r = len(rhs)
                    rows += [r, r]
                    cols += [2 * i + axis, 2 * j + axis]
                    vals += [w, -w]
                    rhs.append(w * val)
        for k in members:
            c = idx[k]
            if anchored and fixes[k] is not None:
                w = gps_w[k] / s.gps_sigma_m
                target = np.array([fixes[k][0], -fixes[k][1]]) - R[k] @ centre_px
            elif init[k] is not None:  # a whisper towards the initial placement
                w = 1e-4
                target = init[k][:, 2]
            else:
                continue
            for axis in (0, 1):
                rows.append(len(rhs))
                cols.append(2 * c + axis)
                vals.append(w)
                rhs.append(w * target[axis])
        if not anchored:
            for axis in (0, 1):
                rows.append(len(rhs))
                cols.append(axis)
                vals.append(1e3)
                rhs.append(1e3 * init[members[0]][axis, 2])
        t = _sparse_solve(rows, cols, vals, rhs, 2 * m).reshape(m, 2)
        T = {k: np.hstack([R[k], t[idx[k]][:, None]]) for k in members}
        pair_rms = []
        for q, (p, pi, pj) in enumerate(sub):
            d = _apply(T[p.i], pi) - _apply(T[p.j], pj)
            rms_px = float(np.sqrt(np.mean(np.sum(d ** 2, 1)))) / unit_m
            pair_rms.append(rms_px)
            # Huber near the noise, then gone: a pair that tracked another plane or a repeated
            # texture disagrees with the loops that the lane-to-lane matches close
            pair_w[q] = 1.0 if rms_px < 2.0 else (2.0 / rms_px if rms_px < 6.0 else 0.0)
        gps_res = []
        for k in members:
            if anchored and fixes[k] is not None:
                xy = _apply(T[k], centre_px[None])[0]
                dist = math.hypot(xy[0] - fixes[k][0], xy[1] + fixes[k][1])
                gps_res.append(dist)
                gps_w[k] = 1.0 if dist < 2 * s.gps_sigma_m else 2 * s.gps_sigma_m / dist
        info = {"pair_rms_px": [r for r, w in zip(pair_rms, pair_w) if w > 0], "gps_residual_m": gps_res,
                "pairs_rejected": int(np.sum(pair_w == 0))}
    return [T[k] for k in members], info


# ---------------------------------------------------------------------------------------------
# the whole chain


def telemetry_transform(fix, yaw_deg: float, gsd: float, centre_px: np.ndarray) -> np.ndarray:
    """The plane similarity that the telemetry predicts for a nadir frame: image centre on the
    fix, image up along the yaw, ``gsd`` metres per pixel."""
    a, b = _yaw_ab(yaw_deg, gsd)
    R = np.array([[a, -b], [b, a]])
    t = np.array([fix[0], -fix[1]]) - R @ centre_px
    return np.hstack([R, t[:, None]])


def measure_gsd(pairs: list[PairMatch], fixes: list, yaws: list, centre_px: np.ndarray,
                relative_sigma_m: float) -> float | None:
    """Metres per pixel at the roof from consecutive pairs: the scale that best turns each pair's
    image motion (rotated by the yaw) into its GPS displacement.

    A pair that tracked the ground beside the roof moves less in the image (the ground is
    farther), so this is a consensus, not an average: the scale with the most pairs within two
    relative GPS sigmas wins (ties: the nearer plane, the smaller scale), then least squares over
    those pairs."""
    rows = []
    for p in pairs:
        if fixes[p.i] is None or fixes[p.j] is None or yaws[p.i] is None:
            continue
        d_px = _apply(p.M_ji, centre_px[None])[0] - centre_px
        a, b = _yaw_ab(yaws[p.i], 1.0)
        u = np.array([a * d_px[0] - b * d_px[1], b * d_px[0] + a * d_px[1]])  # plane units per unit scale
        g = np.array([fixes[p.j][0] - fixes[p.i][0], -(fixes[p.j][1] - fixes[p.i][1])])
        if np.linalg.norm(g) > 3 * relative_sigma_m and np.linalg.norm(u) > 5:
            rows.append((u, g))
    if len(rows) < 3:
        return None
    U = np.array([r[0] for r in rows])
    G = np.array([r[1] for r in rows])
    candidates = np.sort(np.linalg.norm(G, axis=1) / np.linalg.norm(U, axis=1))
    best, best_n = None, -1
    for c in candidates:
        n = int(np.sum(np.linalg.norm(G - c * U, axis=1) < 2 * relative_sigma_m))
        if n > best_n:
            best, best_n = c, n
    inl = np.linalg.norm(G - best * U, axis=1) < 2 * relative_sigma_m
    return float(np.sum(G[inl] * U[inl]) / np.sum(U[inl] ** 2))


@dataclass
class _ChainState:
    """What the phases of ``stitch_chain`` share: the inputs, the frames' features, the matches
    so far (insertion order matters: it is the solve's row order) and the notes."""

    s: ChainSettings
    scale: float
    size_px: tuple[int, int]
    fixes: list
    yaws: list
    centre: np.ndarray
    progress: Callable
    feats: list[FrameFeatures] = field(default_factory=list)
    pairs: dict[tuple[int, int], PairMatch] = field(default_factory=dict)
    failed: dict[int, str] = field(default_factory=dict)
    placement_ms: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.fixes)


def stitch_chain(greys: list[np.ndarray], scale: float, size_px: tuple[int, int], fixes_en: list | None = None,
                 yaws_deg: list | None = None, settings: ChainSettings | None = None,
                 progress=lambda f, m="": None, gsd_prior_m: float | None = None) -> ChainResult:
    """Place every frame (work-scale greys of full-res frames of ``size_px``) on one plane.

    ``fixes_en[k]``: (east_m, north_m) of frame k's camera or None; ``yaws_deg[k]``: the camera's
    yaw (image up = heading) or None. The phases are those of the module docstring."""
    n = len(greys)
    st = _ChainState(settings or ChainSettings(), scale, size_px,
                     list(fixes_en) if fixes_en is not None else [None] * n,
                     list(yaws_deg) if yaws_deg is not None else [None] * n,
                     np.array([size_px[0] / 2.0, size_px[1] / 2.0]), progress)
    _match_consecutive(st, greys)  # 1. the paper's chain
    gsd, gsd_measured = _anchor_scale(st, gsd_prior_m)  # 2. the scale at the roof, pairs checked on the telemetry
    breaks = [{"i": k - 1, "j": k, "reason": why} for k, why in sorted(st.failed.items())]
    init = _initial_placement(n, st.pairs, st.fixes, st.yaws, gsd, st.centre, st.notes)  # 3. chain segments placed
    _match_lanes(st, init, gsd)  # 4. lane-to-lane overlaps
    # 5. components of the match graph, each solved by least squares
    comps = _components(n, list(st.pairs), [init[k] is not None for k in range(n)])
    transforms, all_rms, all_gps, gsd_final, refined = _solve_components(st, comps, init, gsd)
    progress(0.95, "solved")
    st.notes += component_notes(comps)
    anchored = gsd is not None
    return ChainResult(
        transforms=transforms, units="m" if anchored else "px", gsd_m=gsd_final, components=comps,
        pairs=list(st.pairs.values()), breaks=breaks,
        rmse_px=float(np.sqrt(np.mean(np.square(all_rms)))) if all_rms else 0.0, anchored=anchored,
        gps_residual_m=float(np.sqrt(np.mean(np.square(all_gps)))) if all_gps else None,
        placement_ms=st.placement_ms, notes=st.notes, gsd_measured=bool(anchored and (gsd_measured or refined)))


def _match_consecutive(st: _ChainState, greys: list[np.ndarray]) -> None:
    """Each frame's features, and its match onto the frame before (started from the motion of
    the pair before); a pair that cannot be matched is a failure with its reason."""
    n = st.n
    for k in range(n):
        t0 = time.perf_counter()
        st.feats.append(FrameFeatures(greys[k], st.s))
        if k > 0:
            prev = st.pairs.get((k - 2, k - 1))
            match, reason = match_pair(st.feats[k - 1], st.feats[k], st.scale, st.s, k - 1, k,
                                       prev.M_ji if prev else None)
            if match is None:
                st.failed[k] = reason
            else:
                st.pairs[(k - 1, k)] = match
        st.placement_ms.append(1000 * (time.perf_counter() - t0))
        st.progress(0.5 * (k + 1) / n, f"tracking frame {k + 1}/{n}")


def _anchor_scale(st: _ChainState, gsd_prior_m: float | None) -> tuple[float | None, bool]:
    """The scale at the roof from GPS against the image (the altitude's prior when too few pairs
    measure it) and whether it was measured; yaws the images contradict corrected; pairs whose
    motion disagrees with the telemetry dropped, and failed pairs retried on its guess."""
    n, s, fixes = st.n, st.s, st.fixes
    st.yaws = correct_yaws(n, st.pairs, fixes, st.yaws, st.centre, s, st.notes)
    gsd = measure_gsd(list(st.pairs.values()), fixes, st.yaws, st.centre, s.gps_relative_sigma_m)
    gsd_measured = gsd is not None
    if gsd is None and gsd_prior_m and sum(f is not None for f in fixes) >= 3:
        # too few pairs to measure it: the altitude's GSD seeds the guided matching; each
        # component's scale is then measured against its GPS track
        gsd = float(gsd_prior_m)
        st.notes.append(f"too few tracked pairs to measure the GSD: started from the altitude's {gsd:.4f} m/px")
    if gsd is None and any(f is not None for f in fixes):
        st.notes.append("the GPS track does not move enough against the image to measure the scale: "
                        "mosaic in frame pixels, not anchored")
    if gsd is None:
        return None, gsd_measured
    predicted = [telemetry_transform(fixes[k], st.yaws[k], gsd, st.centre)
                 if fixes[k] is not None and st.yaws[k] is not None else None for k in range(n)]
    # a pair whose motion disagrees with the telemetry tracked another plane (the ground beside
    # the roof, a facade): it is dropped and retried from the telemetry's guess
    for k in range(1, n):
        if (k - 1, k) in st.pairs and predicted[k - 1] is not None and predicted[k] is not None:
            guess = compose(cv2.invertAffineTransform(predicted[k - 1]), predicted[k])
            if not _matches_telemetry(st.pairs[(k - 1, k)].M_ji, guess, s, gsd, st.size_px):
                st.failed[k] = "motion disagrees with the telemetry"
                del st.pairs[(k - 1, k)]
    for k in sorted(st.failed):
        if predicted[k - 1] is not None and predicted[k] is not None:
            guess = compose(cv2.invertAffineTransform(predicted[k - 1]), predicted[k])
            match, reason = match_pair(st.feats[k - 1], st.feats[k], st.scale, s, k - 1, k, guess, allow_orb=False,
                                       allow_unguided=False)
            if match is not None and _matches_telemetry(match.M_ji, guess, s, gsd, st.size_px):
                st.pairs[(k - 1, k)] = match
                del st.failed[k]
            else:
                st.failed[k] += f"; with the telemetry's guess: {reason or 'far from the guess'}"
    return gsd, gsd_measured


def _lane_candidates(st: _ChainState, init: list) -> list[tuple[int, int]]:
    """Pairs of frames at least four apart whose placed footprints overlap by ``lane_overlap_min``,
    the best ``lane_pairs_per_frame`` per frame."""
    cand = []
    for i in range(st.n):
        if init[i] is None:
            continue
        scored = []
        for j in range(i + 4, st.n):
            if init[j] is None or (i, j) in st.pairs:
                continue
            share = _overlap_share(init[i], init[j], st.size_px)
            if share >= st.s.lane_overlap_min:
                scored.append((share, j))
        scored.sort(reverse=True)
        cand += [(i, j) for _, j in scored[: st.s.lane_pairs_per_frame]]
    return cand


def _match_lanes(st: _ChainState, init: list, gsd: float | None) -> None:
    """Lane-to-lane matches from the placed footprints' guesses: kept when they land within the
    tolerance of one chain; between two chains each placed on its own fixes, kept when at least
    two of them agree on the chains' offset (``_join_chains``)."""
    s, size_px, n = st.s, st.size_px, st.n
    cand = _lane_candidates(st, init)
    lane_pairs = 0
    segment = np.cumsum([k == 0 or (k - 1, k) not in st.pairs for k in range(n)])  # chains placed on their own
    held: dict[tuple[int, int], list[tuple[PairMatch, np.ndarray]]] = {}
    for q, (i, j) in enumerate(cand):
        guess = compose(cv2.invertAffineTransform(init[i]), init[j])  # j px -> i px
        match, _ = match_pair(st.feats[i], st.feats[j], st.scale, s, i, j, guess, allow_orb=False,
                              allow_unguided=False)
        if match is not None and _agrees(match.M_ji, guess, size_px, max_px=_lane_tolerance_px(s, gsd, size_px)):
            st.pairs[(i, j)] = match
            lane_pairs += 1
        elif match is not None and gsd is not None and segment[i] != segment[j] and _agrees(
                match.M_ji, guess, size_px, max_px=_lane_tolerance_px(s, gsd, size_px, same_chain=False)):
            # two chains each placed on their own fixes are off by the GPS's absolute error: such
            # matches count when at least two of them agree on that offset
            moved = _apply(init[i], _apply(match.M_ji, st.centre[None]))[0] - _apply(init[j], st.centre[None])[0]
            held.setdefault((segment[i], segment[j]), []).append((match, moved))
        st.progress(0.5 + 0.4 * (q + 1) / max(1, len(cand)), "lane-to-lane overlaps")
    lane_pairs += _join_chains(st, held)
    st.notes.append(f"{lane_pairs} lane-to-lane matches of {len(cand)} tried")


def _join_chains(st: _ChainState, held: dict) -> int:
    """The held matches between two chains that no match within the tolerance joined, kept where
    at least two agree on the offset (within two relative GPS sigmas); how many were kept."""
    kept = 0
    joined = _components(st.n, list(st.pairs), [True] * st.n)
    part_of = {k: q for q, comp in enumerate(joined) for k in comp}
    for group in held.values():
        offsets = np.array([o for _, o in group])
        agree = np.linalg.norm(offsets[:, None] - offsets[None], axis=2) < 2 * st.s.gps_relative_sigma_m
        best = int(np.argmax(agree.sum(1)))
        a, b = part_of[group[0][0].i], part_of[group[0][0].j]
        if agree[best].sum() >= 2 and a != b:
            for (match, _), ok in zip(group, agree[best]):
                if ok:
                    st.pairs[(match.i, match.j)] = match
                    kept += 1
            part_of = {k: (a if q == b else q) for k, q in part_of.items()}
    return kept


def _solve_components(st: _ChainState, comps: list[list[int]], init: list, gsd: float | None):
    """Each component's similarities by least squares (anchored: again at the scale of the whole
    component against its GPS track). Returns the transforms, the pairs' and the fixes' residuals,
    the largest component's GSD and whether its extent measured it."""
    plist = list(st.pairs.values())
    n, anchored = st.n, gsd is not None
    transforms: list[np.ndarray | None] = [None] * n
    all_rms, all_gps = [], []
    gsd_final, refined_first = gsd, False
    for comp in comps:
        if len(comp) == 1:
            transforms[comp[0]] = init[comp[0]]
            continue
        T, info = solve_least_squares(n, plist, st.fixes, st.yaws, gsd, st.centre, st.s, init, comp,
                                      gsd if anchored else 1.0)
        if anchored:
            # the pairs' GSD is noisy (short baselines): the whole component against its GPS track
            # measures the scale over the full extent; one more solve at that scale
            refined = _component_scale(T, comp, st.fixes, st.centre, st.s)
            if refined is not None:
                T, info = solve_least_squares(n, plist, st.fixes, st.yaws, gsd * refined, st.centre, st.s, init,
                                              comp, gsd * refined)
                if comp is comps[0]:
                    gsd_final = gsd * refined
                    refined_first = True  # the component's extent against its GPS track
        for k, M in zip(comp, T):
            transforms[k] = M
        all_rms += info["pair_rms_px"]
        all_gps += info["gps_residual_m"]
    return transforms, all_rms, all_gps, gsd_final, refined_first


def component_notes(comps: list[list[int]]) -> list[str]:
    """What the chain's components mean for the mosaics: a component of two frames or more is a
    mosaic (the stage's ``mosaics`` figure counts these), a frame that matched no other is left
    out of every mosaic (said so, not counted as a mosaic)."""
    mosaics = [c for c in comps if len(c) >= 2]
    single = sorted(c[0] for c in comps if len(c) == 1)
    notes = []
    if len(mosaics) > 1:
        notes.append(f"the frames form {len(mosaics)} separate mosaics (sizes {', '.join(str(len(c)) for c in mosaics)})")
    if single and mosaics:
        shown = ", ".join(map(str, single[:10])) + (" ..." if len(single) > 10 else "")
        notes.append(f"{len(single)} frame(s) matched no other frame and are left out of the mosaic (frames {shown})")
    return notes


def correct_yaws(n: int, pairs: dict, fixes: list, yaws: list, centre: np.ndarray, s: ChainSettings,
                 notes: list[str]) -> list:
    """Yaws that the images contradict, replaced by the images' own. Each chain of consecutive
    matches is fitted to its GPS fixes (rotation from the track, not the yaw); a frame's image
    direction then follows from the chain, and a run of at least three consecutive frames whose
    logged yaw is off that direction by the same amount, more than three absolute yaw sigmas (a
    camera logged as turned for a lane flown backwards), takes the images' direction."""
    out = list(yaws)
    seg_of, chain = [], []
    for k in range(n):
        if k > 0 and (k - 1, k) in pairs:
            chain.append(compose(chain[-1], pairs[(k - 1, k)].M_ji))
            seg_of[-1].append(k)
        else:
            chain.append(np.array([[1.0, 0, 0], [0, 1.0, 0]]))
            seg_of.append([k])
    for seg in seg_of:
        have = [k for k in seg if fixes[k] is not None and yaws[k] is not None]
        if len(have) < 3:
            continue
        src = np.array([_apply(chain[k], centre[None])[0] for k in have])
        dst = np.array([[fixes[k][0], -fixes[k][1]] for k in have])
        if float(np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())) < 3 * s.gps_sigma_m:
            continue
        S = umeyama_2d(src, dst)
        theta = math.atan2(S[1, 0], S[0, 0])
        off = np.array([math.degrees(float(_wrap(theta + math.atan2(chain[k][1, 0], chain[k][0, 0])
                                                 - math.radians(yaws[k])))) for k in have])
        q = 0
        while q < len(have):
            r = q
            while r + 1 < len(have) and abs(_wrap(math.radians(off[r + 1] - off[q]))) < math.radians(
                    3 * s.yaw_sigma_deg):
                r += 1
            run = off[q:r + 1]
            mid = math.degrees(math.atan2(np.mean(np.sin(np.radians(run))), np.mean(np.cos(np.radians(run)))))
            if r - q + 1 >= 3 and abs(mid) > 3 * s.yaw_sigma_deg:
                for k in have[q:r + 1]:
                    out[k] = (yaws[k] + mid + 180.0) % 360.0 - 180.0
                notes.append(f"frames {have[q]}-{have[r]}: the logged yaw is {mid:+.0f} deg off the images' "
                             "direction along the GPS track: the images' direction used")
            q = r + 1
    return out


def _component_scale(T: list[np.ndarray], comp: list[int], fixes: list, centre: np.ndarray,
                     s: ChainSettings) -> float | None:
    """Scale correction of a solved component: its frame centres fitted (Umeyama) to their fixes,
    when they spread over more than four GPS sigmas."""
    have = [(M, fixes[k]) for M, k in zip(T, comp) if fixes[k] is not None]
    if len(have) < 5:
        return None
    src = np.array([_apply(M, centre[None])[0] for M, _ in have])
    dst = np.array([[f[0], -f[1]] for _, f in have])
    if float(np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())) < 4 * s.gps_sigma_m:
        return None
    S = umeyama_2d(src, dst)
    c = math.hypot(S[0, 0], S[1, 0])
    return c if 0.8 < c < 1.25 else None


def _initial_placement(n, pairs, fixes, yaws, gsd, centre, notes) -> list[np.ndarray | None]:
    """Chain transforms composed along consecutive matches; anchored segments fitted to the GPS
    fixes (Umeyama, scale fixed to the measured GSD), others left in their first frame's pixels."""
    init: list[np.ndarray | None] = [None] * n
    segments: list[list[int]] = []
    chain: list[np.ndarray] = []
    for k in range(n):
        if k > 0 and (k - 1, k) in pairs:
            chain.append(compose(chain[-1], pairs[(k - 1, k)].M_ji))
            segments[-1].append(k)
        else:
            chain.append(np.array([[1.0, 0, 0], [0, 1.0, 0]]))
            segments.append([k])
    for seg in segments:
        have = [k for k in seg if fixes[k] is not None]
        if gsd is None:
            for k in seg:
                init[k] = chain[k]
            continue
        if not have:
            notes.append(f"frames {seg[0]}-{seg[-1]} have no GPS fix: left out of the anchored mosaic")
            continue
        src = np.array([_apply(chain[k], centre[None])[0] for k in have])
        dst = np.array([[fixes[k][0], -fixes[k][1]] for k in have])
        if len(have) >= 3 and float(np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())) > 2.0:
            S = umeyama_2d(src, dst)
            S[:, :2] *= gsd / math.hypot(S[0, 0], S[1, 0])  # the segment's scale is the measured one
            S[:, 2] = dst.mean(0) - S[:, :2] @ src.mean(0)
        else:  # a short segment: rotation from yaw, position from the fixes
            yk = [yaws[k] for k in have if yaws[k] is not None]
            a, b = _yaw_ab(yk[0] if yk else 0.0, gsd)
            R = np.array([[a, -b], [b, a]]) @ np.linalg.inv(chain[have[0]][:, :2])
            S = np.hstack([R, (dst.mean(0) - R @ src.mean(0))[:, None]])
        for k in seg:
            init[k] = compose(S, chain[k])
    return init


def _matches_telemetry(M: np.ndarray, guess: np.ndarray, s: ChainSettings, gsd: float, size_px) -> bool:
    """A pair's motion agrees with the telemetry's prediction: the frame centre lands within three
    relative GPS sigmas, the rotation within three yaw sigmas."""
    c = np.array([[size_px[0] / 2.0, size_px[1] / 2.0]])
    shift_px = float(np.linalg.norm(_apply(M, c) - _apply(guess, c)))
    turn_deg = abs(math.degrees(math.atan2(M[1, 0], M[0, 0]) - math.atan2(guess[1, 0], guess[0, 0])))
    turn_deg = min(turn_deg, 360.0 - turn_deg)
    return shift_px < 3.0 * s.gps_relative_sigma_m / gsd and turn_deg < 3.0 * s.yaw_relative_sigma_deg


def _lane_tolerance_px(s: ChainSettings, gsd: float | None, size_px, same_chain: bool = True) -> float:
    """How far a lane-to-lane match's frame corners may land from the prediction: four relative GPS
    sigmas within one chain of matches, four absolute ones between two chains that were each
    placed on their own fixes (photo lanes flown minutes apart)."""
    if gsd is None:
        return 0.2 * size_px[0]
    return 4.0 * (s.gps_relative_sigma_m if same_chain else s.gps_sigma_m) / gsd


def _agrees(M: np.ndarray, guess: np.ndarray, size_px, max_px: float) -> bool:
    """A lane-to-lane match must land near its prediction (else it matched a repeated texture)."""
    return float(np.max(np.linalg.norm(footprint(M, size_px) - footprint(guess, size_px), axis=1))) < max_px
