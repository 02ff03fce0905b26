"""Survey-scale mosaicking: every frame placed on the ground plane by one global adjustment.

The chain (``plugins.stitch.chain``) composes pairwise similarities and breaks where a pair fails
its test; at 150-200 m a fraction of a degree of attitude moves the image centre by metres, so a
fixed metre tolerance rejects true motions. Here each frame is a camera: its position (GPS east,
north; height above the ground from the barometer), its attitude (the logged gimbal yaw, pitch,
roll) and the focal length give its own homography from pixels to the ground plane (tilt and
height included, its own GSD). Three global unknowns take what the log does not say: the focal
length's scale (the nominal profile is a few percent off) and the gimbal's mount rotation (a
camera 2-5 degrees off nadir that the log reports as nadir).

1. **Neighbours** by the predicted footprints' overlap (along the lane and across lanes).
2. **Matches**: frame j warped into frame i's pixels with the predicted homography, the
   residual shift found by phase correlation, corners tracked (Lucas-Kanade, forward-backward),
   a RANSAC homography; a match is kept when it lands within what the telemetry's uncertainty
   allows at this height: relative GPS sigma, attitude sigma times the height, the mount's
   unknown rotation for frames flown in other headings (``tolerance_m``).
3. **Adjustment**: ``scipy.optimize.least_squares`` (sparse jacobian, soft-L1 loss) over the
   per-frame position and attitude corrections and the three globals: matched points meet on the
   ground, GPS, height and attitude as priors. Pairs that still disagree are dropped and the
   solve repeated once.
4. **Components**: frames tied by kept matches; the largest is the mosaic, frames that matched
   nothing are left out and listed.
5. **Incremental placement** (``place_new_frame``): a new frame's six corrections solved against
   its placed neighbours (the globals and the others fixed), so the same code can mosaic live.

Plane coordinates are those of the chain: X east, Y south, metres.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from uvrsab_gcs.camera_pose import world_from_camera

from .chain import CornerFrame


@dataclass
class SurveySettings:
    max_corners: int = 300
    fb_max_px: float = 1.0  # forward-backward error allowed (work pixels)
    ransac_px: float = 3.0  # RANSAC reprojection threshold (work pixels)
    min_inliers: int = 25
    gps_sigma_m: float = 1.5  # absolute (bias and noise)
    gps_relative_sigma_m: float = 0.4  # between neighbouring fixes
    height_sigma_m: float = 1.0  # barometric height, per frame
    attitude_sigma_deg: float = 1.0  # per-frame gimbal roll/pitch error (jitter, log noise)
    yaw_sigma_deg: float = 3.0
    mount_max_deg: float = 6.0  # the gimbal's mount may be this far off what the log says
    focal_sigma: float = 0.06  # relative
    match_sigma_px: float = 1.0
    neighbours: int = 6  # most neighbours matched per frame
    overlap_min: float = 0.3  # share of the smaller footprint
    points_per_pair: int = 20
    drop_pair_rms_px: float = 4.0  # after the solve, a pair worse than this is dropped
    orb_fallback: bool = True  # an unguided ORB match where the guided one fails


@dataclass
class SurveyPriors:
    """What the log says per frame: camera ``enu_m`` (N, 3: east, north, height above the ground
    plane), ``yaw_deg``/``pitch_deg``/``roll_deg`` (camera, ``world_from_camera`` convention) and
    the nominal ``K`` (full-resolution pixels)."""

    enu_m: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    K: np.ndarray
    # None: the settings' sigmas; priors from the chain (no attitude logged) are looser
    yaw_sigma_deg: float | None = None
    attitude_sigma_deg: float | None = None
    height_sigma_m: float | None = None
    gps_sigma_m: float | None = None  # per axis, absolute and between neighbours (a noisy GPS)

    def headings_deg(self) -> np.ndarray:
        """Where each frame's image up points on the ground (clockwise from north): the yaw of a
        nadir camera, but well defined whatever the decomposition of its attitude."""
        up = np.array([-world_from_camera(y, p, r)[:, 1] for y, p, r in zip(self.yaw_deg, self.pitch_deg,
                                                                             self.roll_deg)])
        return np.degrees(np.arctan2(up[:, 0], up[:, 1]))


@dataclass
class SurveyMatch:
    i: int
    j: int
    pts_i: np.ndarray  # (K, 2) full-resolution pixels
    pts_j: np.ndarray
    inliers: int
    method: str = "survey"
    rmse_px: float = 0.0


@dataclass
class SurveyResult:
    transforms: list[np.ndarray | None]  # per frame 3x3 homography pixel -> plane (X east, Y south), metres
    components: list[list[int]]
    pairs: list[SurveyMatch]
    breaks: list[dict]
    rmse_px: float
    gps_residual_m: float | None
    gsd_m: float  # median of the frames' own GSDs
    gsd_per_frame_m: list[float | None]
    focal_scale: float
    mount_deg: list[float]
    placement_ms: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timing_s: dict = field(default_factory=dict)
    units: str = "m"
    anchored: bool = True
    gsd_measured: bool = True
    params: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# camera geometry


def _rodrigues_many(w: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors -> (N, 3, 3) rotations."""
    th = np.linalg.norm(w, axis=1)
    k = w / np.maximum(th, 1e-12)[:, None]
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], (1 - np.cos(th))[:, None, None]
    return np.eye(3)[None] + s * Kx + c * (Kx @ Kx)


class Cameras:
    """The frames' cameras from the priors and a parameter vector
    ``[log focal scale, mount rotation (3), per frame (dE, dN, dH, rotation (3))]``."""

    GLOBALS = 4
    PER_FRAME = 6

    def __init__(self, priors: SurveyPriors):
        self.p = priors
        self.n = len(priors.enu_m)
        self.R0 = np.array([world_from_camera(y, p, r) for y, p, r in zip(priors.yaw_deg, priors.pitch_deg,
                                                                          priors.roll_deg)])
        self.Kinv = np.linalg.inv(priors.K)

    def size(self) -> int:
        return self.GLOBALS + self.PER_FRAME * self.n

    def unpack(self, x: np.ndarray):
        f = x[self.GLOBALS:].reshape(self.n, self.PER_FRAME)
        C = self.p.enu_m + f[:, :3]
        Rm = _rodrigues_many(x[None, 1:4])[0]
        R = self.R0 @ Rm[None] @ _rodrigues_many(f[:, 3:])
        return math.exp(x[0]), C, R

    def ground_homographies(self, x: np.ndarray) -> np.ndarray:
        """(N, 3, 3): pixel (u, v, 1) -> ground (east, north, 1) for the plane z = 0."""
        scale, C, R = self.unpack(x)
        Kinv = self.Kinv.copy()
        Kinv[:2, :2] /= scale
        Kinv[:2, 2] = -self.p.K[:2, 2] / (self.p.K[0, 0] * scale)
        A = np.zeros((self.n, 3, 3))
        A[:, 0, 0] = A[:, 1, 1] = -C[:, 2]
        A[:, 0, 2], A[:, 1, 2], A[:, 2, 2] = C[:, 0], C[:, 1], 1.0
        return A @ R @ Kinv[None]


def to_ground(G: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Pixels (M, 2) through per-point homographies G (M, 3, 3) -> ground (M, 2)."""
    h = np.einsum("mij,mj->mi", G, np.c_[pts, np.ones(len(pts))])
    return h[:, :2] / h[:, 2:3]


def plane_from_ground(G: np.ndarray) -> np.ndarray:
    """A ground homography (east, north) as the chain's plane (X east, Y south)."""
    return np.diag([1.0, -1.0, 1.0]) @ G


def gsd_of(G: np.ndarray, centre_px: np.ndarray) -> float:
    """Metres per pixel at the image centre (mean of the two axes)."""
    p = np.array([centre_px, centre_px + [1, 0], centre_px + [0, 1]], float)
    g = to_ground(np.repeat(G[None], 3, 0), p)
    return 0.5 * (np.linalg.norm(g[1] - g[0]) + np.linalg.norm(g[2] - g[0]))


# ---------------------------------------------------------------------------------------------
# neighbours and matching


def footprints(G: np.ndarray, size_px) -> np.ndarray:
    w, h = size_px
    c = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    return np.array([to_ground(np.repeat(Gk[None], 4, 0), c) for Gk in G])


def neighbour_pairs(G: np.ndarray, size_px, s: SurveySettings) -> list[tuple[int, int, float]]:
    """(i, j, share) of frames whose predicted footprints overlap by ``overlap_min`` of the
    smaller one, the ``neighbours`` best per frame (each pair once, i < j)."""
    from scipy.spatial import cKDTree

    fp = footprints(G, size_px).astype(np.float32)
    centres = fp.mean(1)
    radius = float(np.median(np.linalg.norm(fp[:, 0] - fp[:, 2], axis=1)))
    tree = cKDTree(centres)
    areas = np.array([abs(cv2.contourArea(f)) for f in fp])
    best: dict[int, list[tuple[float, int]]] = {k: [] for k in range(len(G))}
    for i, j in sorted(tree.query_pairs(radius)):
        inter, _ = cv2.intersectConvexConvex(fp[i], fp[j])
        share = float(inter) / max(min(areas[i], areas[j]), 1e-9)
        if share >= s.overlap_min:
            best[i].append((share, j))
            best[j].append((share, i))
    keep = set()
    for k, lst in best.items():
        lst.sort(reverse=True)
        for share, q in lst[: s.neighbours]:
            keep.add((min(k, q), max(k, q), share))
    return sorted(keep)


def tolerance_m(s: SurveySettings, height_m: float, yaw_i_deg: float, yaw_j_deg: float,
                attitude_sigma_deg: float | None = None, gps_relative_sigma_m: float | None = None) -> float:
    """How far a match may move frame j's centre from the telemetry's prediction, in metres on
    the ground: three sigmas of the relative GPS and both frames' attitude at this height, plus
    the mount's unknown rotation seen from the two headings (2 h tan(mount) |sin(dyaw / 2)|)."""
    att = height_m * math.tan(math.radians(attitude_sigma_deg or s.attitude_sigma_deg))
    yaw_turn = abs(math.sin(math.radians(yaw_i_deg - yaw_j_deg) / 2))
    mount = 2 * height_m * math.tan(math.radians(s.mount_max_deg)) * yaw_turn
    rel = max(gps_relative_sigma_m or 0.0, s.gps_relative_sigma_m)
    return 3.0 * math.sqrt(2 * rel ** 2 + 2 * att ** 2) + mount


class WorkFrame(CornerFrame):
    """A frame at work scale with its corners (ORB on demand: the fallback when the guided match fails)."""

    def __init__(self, grey: np.ndarray, s: SurveySettings):
        super().__init__(grey, s.max_corners, 7)


def match_orb(fi: WorkFrame, fj: WorkFrame, s: SurveySettings):
    """Unguided: ORB matches (Lowe's ratio) and a RANSAC homography, for a pair whose prediction
    is too far off for the guided tracker (a noisy GPS); (pts_i, pts_j, H j -> i) or None."""
    ki, di = fi.orb()
    kj, dj = fj.orb()
    if di is None or dj is None or len(ki) < s.min_inliers or len(kj) < s.min_inliers:
        return None, "too few ORB features"
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(di, dj, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    if len(good) < s.min_inliers:
        return None, f"{len(good)} ORB matches"
    pi = np.float32([ki[m.queryIdx].pt for m in good])
    pj = np.float32([kj[m.trainIdx].pt for m in good])
    H, inl = cv2.findHomography(pj, pi, cv2.RANSAC, s.ransac_px, maxIters=2000, confidence=0.995)
    if H is None or inl.sum() < s.min_inliers:
        return None, f"{0 if inl is None else int(inl.sum())} of {len(pi)} ORB matches agree on a homography"
    inl = inl.ravel().astype(bool)
    return (pi[inl], pj[inl], H), ""


def _phase_shift(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> tuple[float, float]:
    """The shift of b against a (work pixels) over their common area, by phase correlation at
    half the work scale (a coarse shift: the tracker refines it)."""
    ys, xs = np.nonzero(valid[::4, ::4])
    if len(xs) < 16 * 16:
        return 0.0, 0.0
    x0, x1, y0, y1 = 4 * xs.min(), 4 * xs.max() + 1, 4 * ys.min(), 4 * ys.max() + 1
    A = cv2.pyrDown(a[y0:y1, x0:x1]).astype(np.float32)
    B = cv2.pyrDown(b[y0:y1, x0:x1]).astype(np.float32)
    m = cv2.resize(valid[y0:y1, x0:x1].astype(np.uint8), (A.shape[1], A.shape[0]), interpolation=cv2.INTER_NEAREST)
    m = m.astype(np.float32)
    A = (A - A[m > 0].mean()) * m
    B = (B - B[m > 0].mean()) * m
    win = cv2.createHanningWindow((A.shape[1], A.shape[0]), cv2.CV_32F)
    (dx, dy), resp = cv2.phaseCorrelate(A, B, win)
    return (2 * float(dx), 2 * float(dy)) if resp > 0.05 else (0.0, 0.0)


def match_guided(fi: WorkFrame, fj: WorkFrame, H_ij_work: np.ndarray, s: SurveySettings):
    """Frame j's points matching frame i's corners: (pts_i, pts_j, H measured j -> i) in work
    pixels, or None with the reason."""
    h, w = fi.grey.shape
    H_ji = np.linalg.inv(H_ij_work)  # i px -> j px
    # warped(x) = grey_j(H_ji x): frame j in frame i's pixels as the telemetry predicts
    warped = cv2.warpPerspective(fj.grey, H_ij_work, (w, h), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.full(fj.grey.shape, 255, np.uint8), H_ij_work, (w, h), flags=cv2.INTER_NEAREST)
    valid = cv2.erode(valid, np.ones((9, 9), np.uint8)) > 0
    dx, dy = _phase_shift(fi.grey, warped, valid)
    xi = np.clip(fi.pts[:, 0].round().astype(int), 0, w - 1)
    yi = np.clip(fi.pts[:, 1].round().astype(int), 0, h - 1)
    pts = fi.pts[valid[yi, xi]]
    if len(pts) < s.min_inliers:
        return None, f"{len(pts)} corners in the predicted overlap"
    init = (pts + [dx, dy]).astype(np.float32)
    kw = dict(winSize=(15, 15), maxLevel=2, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(fi.grey, warped, pts, init, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(warped, fi.grey, nxt, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm(back - pts, axis=1) < s.fb_max_px)
    nx = np.clip(nxt[:, 0].round().astype(int), 0, w - 1)
    ny = np.clip(nxt[:, 1].round().astype(int), 0, h - 1)
    ok &= valid[ny, nx]
    if ok.sum() < s.min_inliers:
        return None, f"{int(ok.sum())} corners tracked"
    pi = pts[ok]
    pj = cv2.perspectiveTransform(nxt[ok].reshape(-1, 1, 2), H_ji).reshape(-1, 2)
    H, inl = cv2.findHomography(pj, pi, cv2.RANSAC, s.ransac_px, maxIters=1000, confidence=0.995)
    if H is None or inl.sum() < s.min_inliers:
        return None, f"{0 if inl is None else int(inl.sum())} of {len(pi)} tracks agree on a homography"
    inl = inl.ravel().astype(bool)
    return (pi[inl], pj[inl], H), ""


def _subsample(pi: np.ndarray, pj: np.ndarray, count: int, rng) -> tuple[np.ndarray, np.ndarray]:
    if len(pi) <= count:
        return pi, pj
    take = rng.choice(len(pi), count, replace=False)
    return pi[take], pj[take]


def match_pair(feats: list[WorkFrame], scale: float, G: np.ndarray, priors: SurveyPriors, size_px,
               s: SurveySettings, i: int, j: int, rng, headings: np.ndarray | None = None) -> tuple[SurveyMatch | None, str]:
    """Match j onto i from the priors' homographies ``G``; checked against the tolerance."""
    S = np.diag([scale, scale, 1.0])
    H_ij = np.linalg.inv(G[i]) @ G[j]  # j px -> i px (full resolution)
    got, why = match_guided(feats[i], feats[j], S @ H_ij @ np.linalg.inv(S), s)
    if got is None and s.orb_fallback:
        got, why_orb = match_orb(feats[i], feats[j], s)
        why = why if got is None else ""
    if got is None:
        return None, why
    pi, pj, H = got
    c = np.array([[[size_px[0] * scale / 2, size_px[1] * scale / 2]]], np.float32)
    measured = cv2.perspectiveTransform(c, H).reshape(2) / scale
    predicted = cv2.perspectiveTransform(c / scale, H_ij).reshape(2)
    gm = to_ground(G[i][None], measured[None])[0]
    gp = to_ground(G[i][None], predicted[None])[0]
    headings = priors.headings_deg() if headings is None else headings
    tol = tolerance_m(s, float(priors.enu_m[i, 2]), headings[i], headings[j], priors.attitude_sigma_deg,
                      priors.gps_sigma_m)
    if np.linalg.norm(gm - gp) > tol:
        return None, f"lands {np.linalg.norm(gm - gp):.1f} m from the telemetry's prediction (allowed {tol:.1f} m)"
    pi, pj = _subsample(pi / scale, pj / scale, s.points_per_pair, rng)
    return SurveyMatch(i, j, pi.astype(float), pj.astype(float), len(got[0])), ""


# ---------------------------------------------------------------------------------------------
# the adjustment


class Problem:
    """The residuals of the adjustment and their sparsity."""

    def __init__(self, cams: Cameras, pairs: list[SurveyMatch], s: SurveySettings, free: np.ndarray | None = None):
        self.cams, self.s = cams, s
        self.fi = np.concatenate([np.full(len(p.pts_i), p.i) for p in pairs]) if pairs else np.zeros(0, int)
        self.fj = np.concatenate([np.full(len(p.pts_j), p.j) for p in pairs]) if pairs else np.zeros(0, int)
        self.pi = np.vstack([p.pts_i for p in pairs]) if pairs else np.zeros((0, 2))
        self.pj = np.vstack([p.pts_j for p in pairs]) if pairs else np.zeros((0, 2))
        self.pair_of = np.concatenate([np.full(len(p.pts_i), q) for q, p in enumerate(pairs)]) if pairs else np.zeros(0, int)
        yaw_sig = cams.p.yaw_sigma_deg or s.yaw_sigma_deg
        att_sig = cams.p.attitude_sigma_deg or s.attitude_sigma_deg
        att = np.radians([att_sig, att_sig, yaw_sig])
        # the per-frame rotation is about the camera axes: x (right), y (down), z (optical: the yaw)
        gps = max(cams.p.gps_sigma_m or 0.0, s.gps_sigma_m)
        self.prior_sigma = np.r_[gps, gps, cams.p.height_sigma_m or s.height_sigma_m, att]
        self.global_sigma = np.r_[s.focal_sigma, np.radians([s.mount_max_deg / 2] * 2 + [yaw_sig])]
        self.frames = np.unique(np.r_[self.fi, self.fj]) if free is None else free
        self.free = np.zeros(cams.n, bool)
        self.free[self.frames] = True

    def _sigma_m(self, x: np.ndarray) -> np.ndarray:
        """Each match's sigma in ground metres: ``match_sigma_px`` at the two frames' current GSD
        (so that shrinking the mosaic does not shrink the residuals)."""
        f = x[Cameras.GLOBALS:].reshape(self.cams.n, Cameras.PER_FRAME)
        h = self.cams.p.enu_m[:, 2] + f[:, 2]
        f_px = self.cams.p.K[0, 0] * math.exp(x[0])
        return self.s.match_sigma_px * 0.5 * (h[self.fi] + h[self.fj]) / f_px

    def match_residuals(self, x: np.ndarray) -> np.ndarray:
        G = self.cams.ground_homographies(x)
        gi = to_ground(G[self.fi], self.pi)
        gj = to_ground(G[self.fj], self.pj)
        return (gi - gj) / self._sigma_m(x)[:, None]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        f = x[Cameras.GLOBALS:].reshape(self.cams.n, Cameras.PER_FRAME)[self.free]
        r_prior = (f / self.prior_sigma).ravel()
        r_glob = x[:Cameras.GLOBALS] / self.global_sigma
        return np.r_[self.match_residuals(x).ravel(), r_prior, r_glob]

    def jacobian(self, x: np.ndarray, cols: np.ndarray, eps: float = 1e-6):
        """The sparse jacobian (columns ``cols``): each match row depends on two frames and the
        globals; a frame's six columns are differenced for all frames at once (each side of a
        match through its own frame's homography; the sigma's dependence on the heights added
        analytically), so ten evaluations give the whole matrix."""
        from scipy.sparse import coo_matrix

        G = self.cams.ground_homographies(x)
        gi, gj = to_ground(G[self.fi], self.pi), to_ground(G[self.fj], self.pj)
        sig = self._sigma_m(x)[:, None]
        r0 = (gi - gj) / sig
        dsig_dh = self.s.match_sigma_px * 0.5 / (self.cams.p.K[0, 0] * math.exp(x[0]))
        n_pts, P, NG = len(self.fi), Cameras.PER_FRAME, Cameras.GLOBALS
        r2 = np.arange(2 * n_pts)
        rows, cc, vals = [], [], []
        for c in range(P):
            xp = x.copy()
            xp[NG + c::P] += eps
            Gp = self.cams.ground_homographies(xp)
            for frames, pts, g0, sign in ((self.fi, self.pi, gi, 1.0), (self.fj, self.pj, gj, -1.0)):
                d = sign * (to_ground(Gp[frames], pts) - g0) / (eps * sig)
                if c == 2:  # the height: the sigma grows with it too
                    d = d - r0 * dsig_dh / sig
                rows.append(r2)
                cc.append(NG + P * np.repeat(frames, 2) + c)
                vals.append(d.ravel())
        for c in range(NG):
            xp = x.copy()
            xp[c] += eps
            rows.append(r2)
            cc.append(np.full(2 * n_pts, c))
            vals.append(((self.match_residuals(xp) - r0) / eps).ravel())
        free = np.flatnonzero(self.free)
        r = 2 * n_pts + np.arange(P * len(free))
        rows.append(r)
        cc.append((NG + P * free[:, None] + np.arange(P)).ravel())
        vals.append(np.tile(1.0 / self.prior_sigma, len(free)))
        rows.append(2 * n_pts + P * len(free) + np.arange(NG))
        cc.append(np.arange(NG))
        vals.append(1.0 / self.global_sigma)
        m = 2 * n_pts + P * len(free) + NG
        J = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cc))),
                       shape=(m, self.cams.size())).tocsc()
        return J[:, cols]

    def pair_rms_px(self, x: np.ndarray, n_pairs: int) -> np.ndarray:
        r = self.match_residuals(x) * self.s.match_sigma_px
        d2 = (r ** 2).sum(1)
        out = np.zeros(n_pairs)
        cnt = np.bincount(self.pair_of, minlength=n_pairs)
        np.add.at(out, self.pair_of, d2)
        return np.sqrt(out / np.maximum(cnt, 1))


def solve(cams: Cameras, pairs: list[SurveyMatch], s: SurveySettings, x0: np.ndarray | None = None,
          max_nfev: int = 30) -> tuple[np.ndarray, Problem]:
    """The globals and every matched frame's corrections (soft-L1 loss, sparse jacobian)."""
    from scipy.optimize import least_squares

    x0 = np.zeros(cams.size()) if x0 is None else x0
    prob = Problem(cams, pairs, s)
    # frames with no match keep their priors: their columns are fixed (not in the problem)
    cols = np.r_[np.arange(Cameras.GLOBALS),
                 (Cameras.GLOBALS + Cameras.PER_FRAME * prob.frames[:, None] + np.arange(Cameras.PER_FRAME)).ravel()]

    def full(xs):
        x = x0.copy()
        x[cols] = xs
        return x

    xs = x0[cols]
    # a wide loss first (the log's errors put every match far off: all would be outliers), then
    # the robust one near the matches' noise
    for f_scale in (30.0, 3.0):
        xs = least_squares(lambda v: prob.residuals(full(v)), xs, jac=lambda v: prob.jacobian(full(v), cols),
                           method="trf", loss="soft_l1", f_scale=f_scale, x_scale="jac", max_nfev=max_nfev,
                           tr_solver="lsmr").x
    x = full(xs)
    return x, prob


def _components(n: int, pairs: list[SurveyMatch]) -> list[list[int]]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not pairs:
        return [[k] for k in range(n)]
    a = coo_matrix((np.ones(len(pairs)), ([p.i for p in pairs], [p.j for p in pairs])), shape=(n, n))
    _, lab = connected_components(a, directed=False)
    groups: dict[int, list[int]] = {}
    for k, q in enumerate(lab):
        groups.setdefault(int(q), []).append(k)
    return sorted(groups.values(), key=lambda g: (-len(g), g[0]))


def survey_mosaic(greys: list[np.ndarray], scale: float, size_px, priors: SurveyPriors,
                  s: SurveySettings | None = None, progress=lambda f, m="": None) -> SurveyResult:
    """Place every frame (work-scale greys of full-resolution ``size_px`` frames) on the ground."""
    s = s or SurveySettings()
    t0 = time.process_time()
    cams = Cameras(priors)
    n = cams.n
    G0 = cams.ground_homographies(np.zeros(cams.size()))
    feats = [WorkFrame(g, s) for g in greys]
    cand = neighbour_pairs(G0, size_px, s)
    t1 = time.process_time()
    rng = np.random.default_rng(0)
    pairs, breaks, failed = [], [], {}
    headings = priors.headings_deg()
    for q, (i, j, _) in enumerate(cand):
        m, why = match_pair(feats, scale, G0, priors, size_px, s, i, j, rng, headings)
        if m is not None:
            pairs.append(m)
        else:
            failed[why.split(" ")[-1] if "allowed" not in why else "far from the telemetry"] = failed.get(
                why.split(" ")[-1] if "allowed" not in why else "far from the telemetry", 0) + 1
            if j == i + 1:
                breaks.append({"i": i, "j": j, "reason": why})
        progress(0.7 * (q + 1) / max(1, len(cand)), "matching neighbours")
    t2 = time.process_time()
    x, prob = solve(cams, pairs, s)
    rms = prob.pair_rms_px(x, len(pairs))
    bad = rms > s.drop_pair_rms_px
    notes = [f"{len(pairs)} of {len(cand)} neighbour pairs matched ({sum(p.j != p.i + 1 for p in pairs)} "
             "across lanes or out of order)" + ("; failed: " + ", ".join(f"{v} {k}" for k, v in failed.items())
                                               if failed else "")]
    if bad.any():
        notes.append(f"{int(bad.sum())} pairs disagree with the adjustment (over {s.drop_pair_rms_px:g} px): dropped")
        pairs = [p for p, b in zip(pairs, bad) if not b]
        x, prob = solve(cams, pairs, s, x0=x)
        rms = prob.pair_rms_px(x, len(pairs))
    t3 = time.process_time()
    comps = _components(n, pairs)
    return _result(cams, x, pairs, comps, breaks, rms, notes, size_px,
                   {"prepare_cpu_s": t1 - t0, "match_cpu_s": t2 - t1, "solve_cpu_s": t3 - t2,
                    "pairs_tried": len(cand)})


def _result(cams: Cameras, x, pairs, comps, breaks, rms, notes, size_px, timing) -> SurveyResult:
    G = cams.ground_homographies(x)
    main = comps[0]
    centre = np.array([size_px[0] / 2.0, size_px[1] / 2.0])
    in_main = set(main)
    gsd = [gsd_of(G[k], centre) if k in in_main else None for k in range(cams.n)]
    left = sorted(set(range(cams.n)) - in_main)
    if left:
        shown = ", ".join(map(str, left[:15])) + (" ..." if len(left) > 15 else "")
        notes.append(f"{len(left)} frame(s) are tied to no frame of the mosaic and are left out (frames {shown})")
    scale, C, _ = cams.unpack(x)
    gps_res = np.linalg.norm(C[main, :2] - cams.p.enu_m[main, :2], axis=1)
    notes.append(f"focal length {100 * (scale - 1):+.2f} % against the nominal camera; gimbal mount "
                 f"{', '.join(f'{math.degrees(v):+.2f}' for v in x[1:4])} deg (camera x, y, z) off the log")
    placed = {k for c in comps if len(c) > 1 for k in c}
    transforms = [plane_from_ground(G[k]) if k in placed else None for k in range(cams.n)]
    return SurveyResult(
        transforms=transforms, components=comps, pairs=pairs, breaks=breaks,
        rmse_px=float(np.sqrt(np.mean(rms ** 2))) if len(rms) else 0.0,
        gps_residual_m=float(np.sqrt(np.mean(gps_res ** 2))), gsd_m=float(np.median([g for g in gsd if g])),
        gsd_per_frame_m=gsd, focal_scale=scale, mount_deg=[math.degrees(v) for v in x[1:4]], notes=notes,
        timing_s=timing, params=x)


def _subset(priors: SurveyPriors, frames: list[int]) -> SurveyPriors:
    return SurveyPriors(priors.enu_m[frames], priors.yaw_deg[frames], priors.pitch_deg[frames],
                        priors.roll_deg[frames], priors.K, priors.yaw_sigma_deg, priors.attitude_sigma_deg,
                        priors.height_sigma_m)


def place_new_frame(cams: Cameras, x: np.ndarray, feats: list[WorkFrame], scale: float, size_px, k: int,
                    placed: list[int], s: SurveySettings, rng=None) -> tuple[np.ndarray, int]:
    """Live placement of frame ``k``: matched to its two best-overlapping placed neighbours (by the
    predicted footprints), its six corrections solved with the globals and the others fixed (a
    problem of those frames only). Returns the updated parameters and the number of matches."""
    from scipy.optimize import least_squares

    rng = rng or np.random.default_rng(0)
    P, NG = Cameras.PER_FRAME, Cameras.GLOBALS
    G = cams.ground_homographies(x)
    fp = footprints(G[[k] + placed], size_px).astype(np.float32)
    shares = [cv2.intersectConvexConvex(fp[0], f)[0] / max(abs(cv2.contourArea(fp[0])), 1e-9) for f in fp[1:]]
    order = [placed[q] for q in np.argsort(shares)[::-1][:2] if shares[q] >= s.overlap_min]
    sub = order + [k]
    sub_cams = Cameras(_subset(cams.p, sub))
    xs = np.r_[x[:NG], np.concatenate([x[NG + P * q:NG + P * q + P] for q in sub])]
    Gs = sub_cams.ground_homographies(xs)
    pairs = []
    for a in range(len(order)):
        m, _ = match_pair([feats[q] for q in sub], scale, Gs, sub_cams.p, size_px, s, a, len(order), rng)
        if m is not None:
            pairs.append(m)
    if not pairs:
        return x, 0
    prob = Problem(sub_cams, pairs, s, free=np.array([len(order)]))
    cols = NG + P * len(order) + np.arange(P)

    def fun(v):
        y = xs.copy()
        y[cols] = v
        return prob.residuals(y)

    res = least_squares(fun, xs[cols], method="trf", loss="soft_l1", f_scale=3.0, max_nfev=20)
    out = x.copy()
    out[NG + P * k:NG + P * k + P] = res.x
    return out, len(pairs)


def measure_placement_ms(res: SurveyResult, priors: SurveyPriors, greys: list[np.ndarray], scale: float, size_px,
                         s: SurveySettings, count: int = 10) -> list[float]:
    """CPU milliseconds to place a new frame live (``place_new_frame``: its features, the matches
    to its placed neighbours, its own solve), for up to ``count`` frames of the mosaic, each placed
    as if it had just arrived after the frames before it."""
    cams = Cameras(priors)
    main = sorted(res.components[0])
    picks = main[len(main) // 4:: max(1, len(main) // (2 * count))][:count]
    feats: list[WorkFrame | None] = [None] * cams.n
    out = []
    for k in picks:
        placed = [q for q in main if q < k][-40:]
        for q in placed:
            feats[q] = feats[q] or WorkFrame(greys[q], s)
        x = res.params.copy()
        x[Cameras.GLOBALS + Cameras.PER_FRAME * k:][:Cameras.PER_FRAME] = 0.0  # the new frame: its log only
        t0 = time.process_time()
        feats[k] = WorkFrame(greys[k], s)
        place_new_frame(cams, x, feats, scale, size_px, k, placed, s)
        out.append(1000 * (time.process_time() - t0))
    return out


# ---------------------------------------------------------------------------------------------
# priors from a dataset's poses, or from the chain where the log has no attitude


def priors_from_poses(poses: list, K: np.ndarray | None, min_height_m: float) -> tuple[SurveyPriors | None, str]:
    """The survey priors from the frames' synced poses (``FramePose``: east, north, height above
    take-off, gimbal yaw and pitch), or None and why not (the chain stitches those frames)."""
    if K is None:
        return None, "no camera matrix (camera.json)"
    if any(p is None or p.enu_m is None for p in poses):
        return None, "not every frame has a GPS position"
    yaw = [p.gimbal_yaw_deg if p.gimbal_yaw_deg is not None else p.yaw_deg for p in poses]
    if any(y is None for y in yaw):
        return None, "no yaw"  # nor a trusted height: see priors_from_chain
    h = np.array([p.alt_rel_m if p.alt_rel_m is not None else (p.up_m if p.up_m is not None else np.nan)
                  for p in poses], float)
    if np.isnan(h).any() or np.median(h) < min_height_m:
        return None, f"the frames are not all {min_height_m:g} m or more above take-off (a roof flight: the chain)"
    pitch = [p.gimbal_pitch_deg if p.gimbal_pitch_deg is not None else -90.0 for p in poses]
    enu = np.array([[p.east_m, p.north_m, hk] for p, hk in zip(poses, h)])
    return SurveyPriors(enu, np.array(yaw, float), np.array(pitch, float), np.zeros(len(poses)), K), ""


def priors_from_chain(transforms: list, components: list[list[int]], fixes_en: list, K: np.ndarray,
                      size_px, yaw_sigma_deg: float = 5.0, attitude_sigma_deg: float = 3.0,
                      height_sigma_pct: float = 3.0) -> SurveyPriors | None:
    """Priors for a log without attitude or height: each chain component (similarities in its own
    pixels) fitted to its GPS fixes (Umeyama) gives each frame's image direction (its yaw) and the
    metres per pixel (its height above the ground: GSD times the focal length, nadir assumed).
    Frames of components too short to fit take the nearest fitted frame's height and the track's
    direction. The fixes' scatter about those fits is the GPS's sigma (a camera's own GPS is
    metres off). None when no component spans enough of the track."""
    from .chain import umeyama_2d

    n = len(fixes_en)
    centre = np.array([size_px[0] / 2.0, size_px[1] / 2.0])
    yaw, height = np.full(n, np.nan), np.full(n, np.nan)
    scatter = []
    for comp in components:
        have = [k for k in comp if fixes_en[k] is not None and transforms[k] is not None]
        if len(have) < 4:
            continue
        src = np.array([transforms[k][:, :2] @ centre + transforms[k][:, 2] for k in have])
        dst = np.array([[fixes_en[k][0], -fixes_en[k][1]] for k in have])
        if float(np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())) < 10.0:
            continue
        S = umeyama_2d(src, dst)
        scatter += list(np.linalg.norm(src @ S[:, :2].T + S[:, 2] - dst, axis=1))
        for k in comp:
            M = S[:, :2] @ transforms[k][:, :2]
            # plane (X east, Y south): image x axis -> (cos y, sin y) at yaw y (see chain._yaw_ab)
            yaw[k] = math.degrees(math.atan2(M[1, 0], M[0, 0]))
            height[k] = math.hypot(M[0, 0], M[1, 0]) * K[0, 0]
    ok = np.flatnonzero(~np.isnan(yaw))
    if len(ok) < max(4, n // 4):
        return None
    for k in np.flatnonzero(np.isnan(yaw)):
        q = ok[np.argmin(np.abs(ok - k))]
        yaw[k], height[k] = yaw[q], height[q]
    enu = np.array([[f[0], f[1], hk] for f, hk in zip(fixes_en, height)])
    return SurveyPriors(enu, yaw, np.full(n, -90.0), np.zeros(n), K, yaw_sigma_deg=yaw_sigma_deg,
                        attitude_sigma_deg=attitude_sigma_deg,
                        height_sigma_m=float(np.median(height)) * height_sigma_pct / 100.0,
                        # the fixes' scatter about the chain's rigid pieces: the GPS's own noise
                        gps_sigma_m=float(np.sqrt(np.mean(np.square(scatter)) / 2.0)))
