"""The similarity transform from an SfM model into the site's ENU frame, and its metric scale.

Plain numpy on plain arrays; nothing here knows pycolmap or the dataset.

Measurements, each with its own noise (1 sigma, metres or radians):

* ``gps``: absolute camera positions, east and north (GPS, white noise plus a slow bias),
* ``barometer``: absolute heights (``up_m``: the barometric relative altitude), a constant
  offset absorbed by the translation,
* ``gnss_velocity``: the log's GNSS velocity integrated over time, a relative track known up
  to one offset per unbroken stretch of the log (Doppler velocities are far better than
  differenced fixes). The fit weights its frames independently (robust to a model bent over a
  long loop, and to a velocity better than its setting); the scale's uncertainty counts the
  track's error as what it is, white velocity noise integrated: a random walk, correlated from
  frame to frame and growing with the time flown, plus the model's own per-frame centre error
  (raised where the track's residuals say it is larger). Counted as independent per frame, a
  short track's scale was claimed twice as certain as it was,
* ``attitude_gravity``: each camera's up direction from the gimbal pitch (and roll): it fixes
  the rotation about a straight track, which positions on a line leave free; it carries no scale.

``robust_sim3`` rejects gross outlier frames (RANSAC over minimal triples of camera centres
against the positions, then a refit on the inliers); ``fuse_sim3`` then solves for
(scale, rotation, translation, one offset per velocity stretch and the video-to-log clock
shift, which moves each frame along its velocity) by weighted least squares over all the
measurements, drops
frames whose residuals are many sigmas off, and reports the scale's uncertainty from the
solution's covariance (inflated by the reduced chi-square when the data disagree with the noise
model).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from uvrsab_gcs.camera_pose import world_from_camera
from uvrsab_gcs.similarity import apply_similarity as apply
from uvrsab_gcs.similarity import umeyama
from uvrsab_gcs.velocity_track import integrated_track  # noqa: F401 (the track the log's measurements use)


# ---------------------------------------------------------------------------------------------
# closed-form similarity (Umeyama: uvrsab_gcs.similarity)


def kabsch(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum w_i |R a_i - b_i|^2 (vectors, no translation)."""
    H = (np.asarray(b, float) * np.asarray(weights, float)[:, None]).T @ np.asarray(a, float)
    U, _, Vt = np.linalg.svd(H)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    return U @ S @ Vt


def track_linearity(points: np.ndarray) -> float:
    """Second over first singular value of the centred points: near 0 for a straight track."""
    x = np.asarray(points, float)
    sv = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    return float(sv[1] / sv[0]) if sv[0] > 0 else 0.0


# ---------------------------------------------------------------------------------------------
# robust first guess


@dataclass
class RobustFit:
    scale: float
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray  # bool per frame
    residual_m: np.ndarray  # per frame, |s R c + t - p|


def robust_sim3(src: np.ndarray, dst: np.ndarray, threshold_m: float, iterations: int = 400,
                seed: int = 0) -> RobustFit:
    """RANSAC over triples of frames, the consensus refit by Umeyama, then one re-classification.

    The consensus score is the count of frames within ``threshold_m``, ties broken by the sum of
    truncated squared residuals (MSAC), so a sample that fits one pass end cannot win."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    n = len(src)
    if n < 3:
        raise ValueError(f"a similarity needs at least 3 frames with positions, got {n}")
    rng = np.random.default_rng(seed)
    best, best_cost = None, math.inf
    for _ in range(iterations if n > 3 else 1):
        idx = rng.choice(n, 3, replace=False)
        # collinear triples are fine: the rotation about their line is arbitrary, the scale
        # and the residuals along and across it are not
        s, R, t = umeyama(src[idx], dst[idx])
        if not np.isfinite(s) or s <= 0:
            continue
        r2 = np.sum((apply(s, R, t, src) - dst) ** 2, axis=1)
        cost = float(np.minimum(r2, threshold_m ** 2).sum())
        if cost < best_cost:
            best, best_cost = r2 < threshold_m ** 2, cost
    if best is None or best.sum() < 3:
        best = np.ones(n, bool)
    inl = best
    for _ in range(3):  # refit on the consensus, re-classify
        s, R, t = umeyama(src[inl], dst[inl])
        res = np.linalg.norm(apply(s, R, t, src) - dst, axis=1)
        new = res < threshold_m
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
    return RobustFit(s, R, t, inl, res)


# ---------------------------------------------------------------------------------------------
# fused least squares


@dataclass
class Measurements:
    """What the log says about the frames (rows parallel to the SfM frames).

    ``enu_m`` (N, 3) positions, NaN where unknown; ``sigma_enu_m`` (N, 3) their noise;
    ``track_m`` (N, 3) the integrated velocity at each frame, NaN where unknown, with
    ``track_segment`` (N,) the stretch it belongs to (each has its own unknown offset) and
    ``sigma_track_m`` (N,); ``up_cam`` (N, 3) the world's up direction in each camera's axes
    (NaN where the log has no attitude) with ``sigma_up_rad``; ``vel_m_s`` (N, 3) the velocity at
    each frame, with which a clock error ``shift_s`` (solved for, prior ``sigma_shift_s``) moves
    both the positions and the track; ``sources`` names what is present."""

    enu_m: np.ndarray
    sigma_enu_m: np.ndarray
    track_m: np.ndarray | None = None
    track_segment: np.ndarray | None = None
    sigma_track_m: np.ndarray | None = None
    up_cam: np.ndarray | None = None
    sigma_up_rad: float = math.radians(0.5)
    vel_m_s: np.ndarray | None = None  # (N, 3) velocity at each frame: a clock error moves it along this
    sigma_shift_s: float = 0.2  # prior on the video-to-log clock error
    sources: list[str] = field(default_factory=list)
    # the fit weights the track's frames independently by sigma_track_m; with track_walk_m2_s > 0
    # and track_t_s (N,) the frames' log times, the scale's uncertainty counts its errors as what
    # they are: white velocity noise integrated, a random walk along each stretch (variance
    # growing by track_walk_m2_s per second: the velocity's noise squared times its sample
    # interval), correlated from frame to frame, plus track_white_m per frame (the model's own
    # centre noise, raised where the track's residuals say so)
    track_t_s: np.ndarray | None = None
    track_walk_m2_s: float = 0.0
    track_white_m: float = 0.0

    def track_covariance(self, idx: np.ndarray) -> np.ndarray:
        """The covariance (per axis, m^2) of the track errors of the frames ``idx`` of one stretch."""
        tau = self.track_t_s[idx] - self.track_t_s[idx].min()  # the offset is free: counted from the first frame
        return self.track_walk_m2_s * np.minimum.outer(tau, tau) + max(self.track_white_m, 1e-3) ** 2 * np.eye(len(idx))

    def track_whiteners(self, segs: list[np.ndarray]) -> list[np.ndarray]:
        """Per stretch, W with W^T W the inverse of ``track_covariance``."""
        return [np.linalg.inv(np.linalg.cholesky(self.track_covariance(idx))) for idx in segs]

    def segments(self, use: np.ndarray) -> list[np.ndarray]:
        """Frame indices of each track stretch with at least 2 used frames."""
        if self.track_m is None:
            return []
        ok = use & np.isfinite(self.track_m).all(axis=1) & (self.track_segment >= 0)
        return [idx for g in np.unique(self.track_segment[ok]) if len(idx := np.flatnonzero(ok & (self.track_segment == g))) >= 2]


@dataclass
class FusedFit:
    scale: float
    R: np.ndarray
    t: np.ndarray
    scale_sigma_rel: float  # 1 sigma, relative
    inliers: np.ndarray  # bool per frame
    residual_m: float  # RMS of the inlier frames' position residuals against the log
    chi2_dof: float
    time_shift_s: float  # the clock error solved for (frame log times are this much early)
    sources: list[str]
    per_source_scale: dict[str, float]
    rejected_reasons: dict[int, str]
    track_frame_sigma_m: float = math.nan  # the model's per-frame error beside the track's walk (set or estimated)
    track_walk_m2_s: float = math.nan  # the track's random-walk rate: velocity_sigma^2 x the log's interval


def _rotvec_to_R(v: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(v))
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _residuals(x, R0, centres, R_cams, m: Measurements, use: np.ndarray, segs: list[np.ndarray]):
    s = math.exp(x[0])
    R = _rotvec_to_R(x[1:4]) @ R0
    t = x[4:7]
    shift = x[7]
    vel = m.vel_m_s if m.vel_m_s is not None else np.zeros_like(m.enu_m)
    out = [np.array([shift / m.sigma_shift_s])]
    pos = m.enu_m[use] + vel[use] * shift
    ok = np.isfinite(pos)
    pred = apply(s, R, t, centres[use])
    out.append(((pred - np.nan_to_num(pos)) / m.sigma_enu_m[use])[ok])
    for k, idx in enumerate(segs):  # the velocity track, with this stretch's own offset
        t_k = x[8 + 3 * k: 11 + 3 * k]
        pred = apply(s, R, t_k, centres[idx])
        out.append(((pred - m.track_m[idx] - vel[idx] * shift) / m.sigma_track_m[idx, None]).ravel())
    if m.up_cam is not None:
        g = use & np.isfinite(m.up_cam).all(axis=1)
        if g.any():
            # the world's up in each camera's axes, as the model (rotated by R) has it
            up_model = np.einsum("nij,i->nj", np.einsum("ij,njk->nik", R, R_cams[g]), np.array([0.0, 0.0, 1.0]))
            out.append(((up_model - m.up_cam[g]) / m.sigma_up_rad).ravel())
    return np.concatenate(out) if out else np.zeros(0)


def initial_rotation(centres, R_cams, m: Measurements, fit: RobustFit, use: np.ndarray) -> np.ndarray:
    """The robust fit's rotation, or (with attitude) a rotation aligning both the centred track
    and each camera's up direction, which stays defined on a straight track."""
    if m.up_cam is None:
        return fit.R
    g = use & np.isfinite(m.up_cam).all(axis=1)
    if g.sum() < 2:
        return fit.R
    ok = use & np.isfinite(m.enu_m).all(axis=1)
    a = (centres[ok] - centres[ok].mean(axis=0)) * fit.scale
    b = m.enu_m[ok] - m.enu_m[ok].mean(axis=0)
    up_sfm = np.einsum("nij,nj->ni", R_cams[g], m.up_cam[g])  # world up in the model's axes, per camera
    spread = max(float(np.sqrt((b ** 2).sum(axis=1).mean())), 1e-6)
    vecs_a = np.vstack([a, up_sfm * spread])
    vecs_b = np.vstack([b, np.tile([0.0, 0.0, 1.0], (g.sum(), 1)) * spread])
    w = np.concatenate([np.ones(len(a)), np.full(g.sum(), 4.0 * len(a) / g.sum())])
    return kabsch(vecs_a, vecs_b, w)


def fuse_sim3(centres: np.ndarray, R_cams: np.ndarray, m: Measurements, fit: RobustFit,
              reject_sigma: float = 5.0, max_rounds: int = 10) -> FusedFit:
    """Weighted least squares over every measurement from the robust fit's inliers, dropping
    frames whose position or velocity-track residuals exceed ``reject_sigma`` and refitting."""
    from scipy.optimize import least_squares

    centres = np.asarray(centres, float)
    use = fit.inliers.copy()
    reasons: dict[int, str] = {int(i): "outlier against the log positions (robust Sim3)"
                               for i in np.flatnonzero(~fit.inliers)}
    R0 = initial_rotation(centres, R_cams, m, fit, use)
    # translation consistent with the new rotation: the weighted centroid of the positions
    ok = use & np.isfinite(m.enu_m).all(axis=1)
    t0 = m.enu_m[ok].mean(axis=0) - fit.scale * R0 @ centres[ok].mean(axis=0)
    x_sim = np.concatenate([[math.log(fit.scale)], np.zeros(3), t0, [0.0]])
    for _ in range(max_rounds):
        segs = m.segments(use)
        s, R = math.exp(x_sim[0]), _rotvec_to_R(x_sim[1:4]) @ R0
        x0 = np.concatenate([x_sim] + [np.mean(m.track_m[idx] - s * centres[idx] @ R.T, axis=0) for idx in segs])
        n_res = _n_res(m, use, segs)
        try:
            sol = least_squares(_residuals, x0, args=(R0, centres, R_cams, m, use, segs),
                                method="lm" if n_res >= len(x0) else "trf", x_scale="jac")
        except OverflowError:  # the scale ran off (exp of its log): a part the log cannot place
            raise ValueError(f"the fit to the log diverged ({int(use.sum())} frames: the scale ran off)") from None
        x_sim = sol.x[:8]
        if not abs(sol.x[0]) < 50.0:
            raise ValueError(f"the fit to the log diverged ({int(use.sum())} frames: the scale ran off)")
        s, R, t, shift = math.exp(sol.x[0]), _rotvec_to_R(sol.x[1:4]) @ R0, sol.x[4:7], float(sol.x[7])
        bad = _frames_off(centres, m, use, s, R, t, shift, sol.x[8:].reshape(-1, 3), segs, reject_sigma)
        if not bad:
            break
        for i, why in bad.items():
            use[i] = False
            reasons[i] = why
        if use.sum() < 3:
            raise ValueError("fewer than 3 frames agree with the log after outlier rejection")
    r = sol.fun
    dof = max(len(r) - len(sol.x), 1)
    chi2_dof = float(r @ r / dof)
    J = sol.jac
    try:
        A_inv = np.linalg.inv(J.T @ J)
        # the working weights' estimate, its covariance under the noise as it is (the track's errors
        # a random walk, correlated from frame to frame: a sandwich), inflated where the data
        # disagree with that noise
        B, chi2_model, m = _walk_sandwich(J, r, m, use, segs, len(sol.x))
        cov = A_inv @ B @ A_inv * max(1.0, chi2_model) if B is not None else A_inv * max(1.0, chi2_dof)
        sigma_log_s = float(math.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        sigma_log_s = math.inf
    pos = m.enu_m[use]
    okp = np.isfinite(pos).all(axis=1)
    vel = m.vel_m_s[use][okp] if m.vel_m_s is not None else 0.0
    res = np.linalg.norm(apply(s, R, t, centres[use][okp]) - pos[okp] - vel * shift, axis=1)
    sources = [src for src in m.sources if src != "gnss_velocity" or segs]
    return FusedFit(s, R, t, sigma_log_s, use, float(np.sqrt(np.mean(res ** 2))) if len(res) else math.nan,
                    chi2_dof, shift, sources, per_source_scale(centres, m, use), reasons,
                    *((m.track_white_m, m.track_walk_m2_s) if segs and m.track_walk_m2_s > 0 else (math.nan, math.nan)))


def _walk_sandwich(J, r, m: Measurements, use, segs, n_params: int):
    """For a walk-weighted track (``m.track_walk_m2_s``): (B = J^T C J, with C the covariance of the
    working-weighted residuals ``r`` under the random walk plus per-frame noise, the reduced
    chi-square of the residuals whitened by that covariance, ``m`` with ``track_white_m`` raised
    to what the track's residuals say where they disagree with the setting: a model bent by
    decimetres over a long loop). (None, nan, m) when the track is not walk-weighted."""
    if not segs or m.track_walk_m2_s <= 0 or m.track_t_s is None:
        return None, math.nan, m
    start = 1 + int(np.isfinite(m.enu_m[use]).sum())  # the clock prior, then the positions
    blocks, k0 = [], start
    for idx in segs:  # each stretch's residuals, (frames, 3), in metres again
        blocks.append((k0, idx, r[k0:k0 + 3 * len(idx)].reshape(-1, 3) * m.sigma_track_m[idx, None]))
        k0 += 3 * len(idx)
    m = dataclasses.replace(m, track_white_m=_track_frame_sigma(m, segs, [b[2] for b in blocks]))
    B = J.T @ J
    chi2 = float(r @ r) - sum(float(np.sum(r[k:k + 3 * len(idx)] ** 2)) for k, idx, _ in blocks)
    for W, (k, idx, res) in zip(m.track_whiteners(segs), blocks):
        d = 1.0 / m.sigma_track_m[idx]
        C = d[:, None] * m.track_covariance(idx) * d[None]  # the walk's covariance, in working units
        rows = k + 3 * np.arange(len(idx))
        for a in range(3):
            Ja = J[rows + a]
            B += Ja.T @ (C - np.eye(len(idx))) @ Ja
        chi2 += float(np.sum((W @ res) ** 2))
    return B, chi2 / max(len(r) - n_params, 1), m


def _track_frame_sigma(m: Measurements, segs, res: list[np.ndarray]) -> float:
    """The per-frame error (metres) beside the velocity's random walk at which the track's
    residuals ``res`` (per stretch, (frames, 3)), whitened by the walk, have a reduced
    chi-square of 1; ``m.track_white_m`` where they already fit."""
    dof = 3 * sum(len(idx) for idx in segs) - 3 * len(segs) - 4  # each stretch's offsets; scale, rotation
    if dof < 3:
        return m.track_white_m

    def chi2_dof(sigma_m: float) -> float:
        total = 0.0
        for W, r in zip(dataclasses.replace(m, track_white_m=sigma_m).track_whiteners(segs), res):
            wr, w1 = W @ r, W @ np.ones(len(r))
            total += float(np.sum((wr - np.outer(w1, w1 @ wr / (w1 @ w1))) ** 2))  # the offset refitted, weighted
        return total / dof

    lo, hi = max(m.track_white_m, 1e-3), 100.0
    if chi2_dof(lo) <= 1.0:
        return m.track_white_m
    for _ in range(30):  # chi-square falls as the frame error grows: bisect on its logarithm
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if chi2_dof(mid) > 1.0 else (lo, mid)
    return hi


def _n_res(m, use, segs) -> int:
    n = 1 + int(np.isfinite(m.enu_m[use]).sum()) + 3 * sum(len(idx) for idx in segs)
    if m.up_cam is not None:
        n += 3 * int((use & np.isfinite(m.up_cam).all(axis=1)).sum())
    return n


def _frames_off(centres, m: Measurements, use, s, R, t, shift, t_segs, segs, k: float) -> dict[int, str]:
    """Frames whose position residual (any axis) or velocity-track residual is over k sigma;
    only the worst few at a time (one bad frame drags the fit towards itself)."""
    z_all = np.zeros(len(centres))
    why: dict[int, str] = {}
    vel = m.vel_m_s if m.vel_m_s is not None else np.zeros_like(m.enu_m)
    z = np.abs(apply(s, R, t, centres) - m.enu_m - vel * shift) / m.sigma_enu_m
    for i in np.flatnonzero(use):
        zi = z[i][np.isfinite(z[i])]
        if len(zi) and zi.max() > k:
            z_all[i], why[int(i)] = zi.max(), f"position {zi.max():.1f} sigma off the log"
    for t_k, idx in zip(t_segs, segs):
        zt = np.linalg.norm(apply(s, R, t_k, centres[idx]) - m.track_m[idx] - vel[idx] * shift, axis=1) \
            / m.sigma_track_m[idx]
        for i, zi in zip(idx, zt):
            if zi > k and zi > z_all[i]:
                z_all[i], why[int(i)] = zi, f"{zi:.1f} sigma off the log's integrated velocity"
    if not why:
        return {}
    worst = np.argsort(-z_all)[:max(1, int(np.sum(z_all > k)) // 3)]
    return {int(i): why[int(i)] for i in worst if z_all[i] > k}


def per_source_scale(centres, m: Measurements, use) -> dict[str, float]:
    """Each scale source alone (diagnostics): Umeyama on the logged positions, and on the longest
    stretch of the integrated velocity track."""
    out: dict[str, float] = {}
    pos = m.enu_m[use]
    c = centres[use]
    ok = np.isfinite(pos).all(axis=1)
    if ok.sum() >= 3:
        out["gps+height"] = float(umeyama(c[ok], pos[ok])[0])
    segs = [idx for idx in m.segments(use) if len(idx) >= 3]
    if segs:
        idx = max(segs, key=len)
        out["gnss_velocity"] = float(umeyama(centres[idx], m.track_m[idx])[0])
    return out


# ---------------------------------------------------------------------------------------------
# from the log


def up_in_camera(pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """The world's up direction in camera axes (independent of the heading)."""
    return world_from_camera(0.0, pitch_deg, roll_deg).T @ np.array([0.0, 0.0, 1.0])
