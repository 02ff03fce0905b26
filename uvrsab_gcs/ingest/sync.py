"""Time sync between a video and a flight log.

Convention: ``t_log_s = t_video_s + offset_s``, where ``t_video_s`` is a frame's presentation
time and ``t_log_s`` the telemetry table's ``t_s``.

Sources, in the order ``choose_offset`` prefers them (an optical-flow estimate only when its
confidence reaches ``MIN_CONFIDENCE``; the one searched near a clock hint goes first):

* ``user``: an offset the user gives (``--offset-s``);
* ``srt``: the log is the video's own DJI subtitle file, whose times *are* video times (0 s);
  checked against the video's length and motion (``srt_sync``): a subtitle log of another
  length is a ``mismatch`` (confidence 0, refused by ingest unless forced);
* ``recording-flag``: the log marks when the camera started recording (Airdata's ``isVideo``):
  the first start, good to the log's sample step;
* ``optical-flow``: ``estimate_offset`` correlates the camera's image motion (sparse
  Lucas-Kanade optical flow between consecutive frames, reduced to image shift and rotation
  rates) with the log's yaw rate, horizontal speed and climb rate over a range of lags, and
  takes the lag with the most evidence (refined to a fraction of a frame). Only physically
  plausible pairs are compared (yaw rate with sideways image motion or image rotation, speed
  with image speed, climb with vertical image motion), each with its physical sign (turning
  right slides the scene left); frame pairs whose motion no model supports well (a fast turn
  at a low frame rate, a close wall of alike windows) are left out, never read as still;
  the evidence at a lag sums, over the
  log signals, ``-log(1 - r^2)`` of the best pair (a linear fit's log-likelihood gain per
  sample), times the fraction of the video inside the log. Confidence is
  ``1 - second / best`` with ``second`` the best evidence outside the main peak: near 0 when
  two lags fit about as well (a short clip of a periodic lawnmower flight does);
* ``subtitle clock`` / ``container``: the video's DJI subtitle clock (local time) or the MP4
  ``mvhd`` creation time against the log's UTC clock; alone their confidence is low, but they
  narrow the optical-flow search (``optical-flow near ... time``). A subtitle clock is
  trusted to ``uncertainty_s`` (0.2 s for a millisecond clock, 1 s for whole seconds): the
  flow may refine it within that, move it further only with strong evidence (and a
  warning), and otherwise is searched again within it (``optical-flow within subtitle clock
  uncertainty``) or leaves the clock's own offset;
* a low-confidence optical-flow estimate, with a warning;
* ``none``: nothing to go on; 0 s with confidence 0 and a warning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..telemetry.table import TelemetryTable
from .video import iter_frames, mp4_creation_time_unix_s, probe_video

MIN_CONFIDENCE = 0.3
PRIOR_WINDOW_S = 10.0
# How far the video's own clock can be trusted against the log's (both the aircraft's clock;
# DJI stamps each subtitle within a frame or two): a millisecond clock, a whole-second one.
SUBTITLE_CLOCK_MS_UNCERTAINTY_S = 0.2
SUBTITLE_CLOCK_S_UNCERTAINTY_S = 1.0
TRUSTED_CLOCK_S = 1.0  # a clock hint this good bounds what weak optical flow may do
# flow evidence strong enough to overrule a trusted clock: one clear peak, a near-perfect fit
STRONG_FLOW_CONFIDENCE = 0.5
STRONG_FLOW_R = 0.9
FLOW_WIDTH_PX = 192
FLOW_FINE_WIDTH_PX = 320  # ORB fallback: features need more pixels than tracks
FB_MAX_PX = 1.0  # forward-backward track error allowed
MIN_TRACKS = 8
MIN_INLIER_FRACTION_LK = 0.3  # of the corners: most of the view must move as one
MIN_INLIER_FRACTION_ORB = 0.4  # of the ratio-test matches


@dataclass
class SyncResult:
    offset_s: float
    method: str
    confidence: float
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return _finite({"offset_s": float(self.offset_s), "method": self.method,
                        "confidence": float(self.confidence), **self.details})


def _finite(obj):
    """JSON-safe copy: NaN and infinities become None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


@dataclass
class VideoMotion:
    """Image motion between consecutive analysed frames, as rates (per second of video)."""

    t_s: np.ndarray
    dx_px_s: np.ndarray
    dy_px_s: np.ndarray
    rot_deg_s: np.ndarray
    width_px: int

    def signals(self) -> dict[str, np.ndarray]:
        return {"image_dx": self.dx_px_s, "image_dy": self.dy_px_s, "image_rotation": self.rot_deg_s,
                "image_speed": np.hypot(self.dx_px_s, self.dy_px_s),
                "image_abs_dx": np.abs(self.dx_px_s), "image_abs_dy": np.abs(self.dy_px_s)}


def _affine_centre_motion(m: np.ndarray, w: int, h: int) -> tuple[float, float, float]:
    """Shift of the image centre and the in-plane rotation (degrees) of a 2x3 similarity."""
    c = np.array([w / 2.0, h / 2.0])
    moved = m[:, :2] @ c + m[:, 2]
    return float(moved[0] - c[0]), float(moved[1] - c[1]), float(np.degrees(np.arctan2(m[1, 0], m[0, 0])))


def _lk_similarity(prev: np.ndarray, cur: np.ndarray, pts: np.ndarray, guess_px) -> tuple[np.ndarray | None, int]:
    """Lucas-Kanade tracks kept by a forward-backward check, then a RANSAC similarity:
    (2x3 matrix or None, inlier count). ``guess_px`` (x, y) seeds the tracks."""
    init, flags = None, 0
    if guess_px is not None:
        init, flags = (pts + np.float32(guess_px)).astype(np.float32), cv2.OPTFLOW_USE_INITIAL_FLOW
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, init, winSize=(21, 21), maxLevel=3, flags=flags)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, pts.copy(), winSize=(21, 21), maxLevel=3,
                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
    good = (st.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < FB_MAX_PX)
    if good.sum() < MIN_TRACKS:
        return None, 0
    m, inl = cv2.estimateAffinePartial2D(pts[good], nxt[good], method=cv2.RANSAC, ransacReprojThreshold=1.5)
    return (m, int(inl.sum())) if m is not None else (None, 0)


_ORB = None


def _orb_similarity(prev: np.ndarray, cur: np.ndarray) -> np.ndarray | None:
    """ORB matches (ratio test) and a RANSAC similarity, or None when too few agree: the
    fallback for motions too large for Lucas-Kanade (a fast turn at a low frame rate)."""
    global _ORB
    if _ORB is None:
        _ORB = cv2.ORB_create(nfeatures=800, fastThreshold=10)
    k1, d1 = _ORB.detectAndCompute(prev, None)
    k2, d2 = _ORB.detectAndCompute(cur, None)
    if d1 is None or d2 is None or len(k1) < 15 or len(k2) < 15:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(d1, d2, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
    if len(good) < 12:
        return None
    p1 = np.float32([k1[g.queryIdx].pt for g in good])
    p2 = np.float32([k2[g.trainIdx].pt for g in good])
    m, inl = cv2.estimateAffinePartial2D(p1, p2, method=cv2.RANSAC, ransacReprojThreshold=3.0)
    if m is None or inl.sum() < max(15, MIN_INLIER_FRACTION_ORB * len(good)):
        return None
    return m


def _frame_motion(prev: np.ndarray, cur: np.ndarray, guess_px=None, prev_fine: np.ndarray | None = None,
                  cur_fine: np.ndarray | None = None) -> tuple[float, float, float]:
    """(dx, dy, rotation) between two grey frames, in ``prev``'s pixels and degrees; NaN when
    no motion model has enough support.

    A wrong number here is worse than none: a turn whose middle frames read as "no motion"
    looks shorter than it is, and correlating it with the log's turn shifts the offset by
    about half the missing part (the in-between flights' 0.6 s). So tracks must survive a
    forward-backward check and most of them must agree on one similarity; Lucas-Kanade is
    tried from rest and from the previous pair's motion (``guess_px``), then ORB matching on
    the finer frames (``prev_fine``/``cur_fine``), and otherwise the pair is unknown.
    """
    h, w = prev.shape
    pts = cv2.goodFeaturesToTrack(prev, maxCorners=200, qualityLevel=0.01, minDistance=5)
    if pts is not None and len(pts) >= MIN_TRACKS:
        need = max(MIN_TRACKS, MIN_INLIER_FRACTION_LK * len(pts))
        for g in (None, guess_px) if guess_px is not None else (None,):
            m, n = _lk_similarity(prev, cur, pts, g)
            if m is not None and n >= need:
                return _affine_centre_motion(m, w, h)
    if prev_fine is not None and cur_fine is not None:
        m = _orb_similarity(prev_fine, cur_fine)
        if m is not None:
            s = w / prev_fine.shape[1]
            fh, fw = prev_fine.shape
            dx, dy, rot = _affine_centre_motion(m, fw, fh)
            return dx * s, dy * s, rot
    return np.nan, np.nan, np.nan


def _grey(image: np.ndarray, width_px: int) -> np.ndarray:
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    if w > width_px:
        grey = cv2.resize(grey, (width_px, round(h * width_px / w)), interpolation=cv2.INTER_AREA)
    return grey


def video_motion(path: str | Path, rate_hz: float | None = 30.0, max_s: float | None = None) -> VideoMotion:
    """Optical-flow motion of the video at up to ``rate_hz`` (its own frame rate when lower),
    over its first ``max_s`` seconds (all of it when None); pairs whose motion cannot be
    measured reliably are NaN (see ``_frame_motion``)."""
    info = probe_video(path)
    step = 1 if not rate_hz or rate_hz >= info.fps else max(1, int(round(info.fps / rate_hz)))
    scale = min(1.0, FLOW_WIDTH_PX / info.width_px)
    ts, dx, dy, rot = [], [], [], []
    prev = prev_fine = prev_t = None
    guess = None
    for i, t, image in iter_frames(path, lambda i, t: i % step == 0):
        if max_s is not None and t > max_s:
            break
        if image is None:
            continue
        grey, fine = _grey(image, FLOW_WIDTH_PX), _grey(image, FLOW_FINE_WIDTH_PX)
        if prev is not None and t > prev_t:
            mx, my, mr = _frame_motion(prev, grey, guess, prev_fine, fine)
            guess = (mx, my) if np.isfinite(mx) else None
            dt = t - prev_t
            ts.append(0.5 * (t + prev_t))
            dx.append(mx / scale / dt)
            dy.append(my / scale / dt)
            rot.append(mr / dt)
        prev, prev_fine, prev_t = grey, fine, t
    return VideoMotion(np.asarray(ts), np.asarray(dx), np.asarray(dy), np.asarray(rot), info.width_px)


LOG_GRID_HZ = 20.0
# which image motion each log motion shows up in, and with which sign of the correlation
# (0: either). Forward camera: yaw slides the image against the turn (turning right moves the
# scene left), climbing or tilting up moves it down; nadir camera: yaw turns it, speed slides
# it. A sign matters: in a forward flight the vehicle stops to turn and climb, so image speed
# (all yaw) is high exactly where ground speed is low, and an unsigned |r| would take that
# anti-correlation, and a climb that overlaps the turn, as evidence at the wrong lag.
PLAUSIBLE_PAIRS = {
    "yaw_rate": (("image_dx", -1), ("image_rotation", 0)),
    "gimbal_yaw_rate": (("image_dx", -1), ("image_rotation", 0)),
    "gimbal_pitch_rate": (("image_dy", +1),),
    "speed": (("image_speed", +1), ("image_abs_dx", +1), ("image_abs_dy", +1)),
    "climb": (("image_dy", +1),),
}
ROTATION_LOG_SIGNALS = ("yaw_rate", "gimbal_yaw_rate", "gimbal_pitch_rate")
MAX_PAIR_R = 0.999999  # caps one pair's evidence, -log(1 - r^2) <= 13.1


def _smooth(v: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return v
    k = np.ones(n) / n
    ok = np.isfinite(v)
    num = np.convolve(np.where(ok, v, 0.0), k, mode="same")
    den = np.convolve(ok.astype(float), k, mode="same")
    out = np.where(den > 0.5, num / np.maximum(den, 1e-12), np.nan)
    return out


def log_signals(table: TelemetryTable) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The log's motion on a uniform ``LOG_GRID_HZ`` grid: yaw rate (vehicle and gimbal), gimbal
    pitch rate, horizontal speed and climb rate (rates from lightly smoothed resampled angles,
    so stamps that nearly coincide cannot blow a derivative up)."""
    t0, t1 = float(table.t_s[0]), float(table.t_s[-1])
    grid = np.arange(t0, t1 + 0.5 / LOG_GRID_HZ, 1.0 / LOG_GRID_HZ)
    vals = table.at(grid, max_gap_s=2.0)
    out = {}
    for name, col in (("yaw_rate", "yaw_deg"), ("gimbal_yaw_rate", "gimbal_yaw_deg"),
                      ("gimbal_pitch_rate", "gimbal_pitch_deg")):
        y = vals[col]
        ok = np.isfinite(y)
        if ok.sum() < 10:
            continue
        un = np.full(len(y), np.nan)
        un[ok] = np.degrees(np.unwrap(np.radians(y[ok]))) if col != "gimbal_pitch_deg" else y[ok]
        out[name] = _smooth(np.gradient(un, grid), 3)
    vn, ve = vals["vel_n_m_s"], vals["vel_e_m_s"]
    if np.isfinite(vn).sum() > 10:
        out["speed"] = np.hypot(vn, ve)
    elif np.isfinite(vals["lat"]).sum() > 10:
        lat0 = float(np.nanmedian(vals["lat"]))
        n_m = (vals["lat"] - lat0) * 111_320.0
        e_m = (vals["lon"] - float(np.nanmedian(vals["lon"]))) * 111_320.0 * np.cos(np.radians(lat0))
        out["speed"] = _smooth(np.hypot(np.gradient(n_m, grid), np.gradient(e_m, grid)), 5)
    vd = vals["vel_d_m_s"]
    if np.isfinite(vd).sum() > 10:
        out["climb"] = -vd
    if "yaw_rate" in out and "gimbal_yaw_rate" in out:
        # a gimbal that turns with the vehicle adds no evidence of its own: count it once
        r = _ncc(out["yaw_rate"], out["gimbal_yaw_rate"])
        if np.isfinite(r) and r > 0.95:
            del out["gimbal_yaw_rate"]
    return grid, {k: v for k, v in out.items() if np.isfinite(v).sum() > 10 and np.nanstd(v) > 1e-6}


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return np.nan
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else np.nan


def _scores(motion_t, vsig, log_t, lsig, lags, sign: int = 0) -> np.ndarray:
    """Correlation of one video signal with one log signal at each lag, times the expected
    ``sign`` (the wrong sign counts as none); ``|r|`` when ``sign`` is 0."""
    out = np.full(len(lags), np.nan)
    for j, lag in enumerate(lags):
        r = _ncc(vsig, np.interp(motion_t + lag, log_t, lsig, left=np.nan, right=np.nan))
        out[j] = abs(r) if sign == 0 else max(sign * r, 0.0)
    return out


def _evidence(curves: dict, overlap: np.ndarray) -> np.ndarray:
    """Combined evidence per lag: for each log signal, its best plausible video signal's
    ``-log(1 - r^2)`` (a linear fit's log-likelihood gain per sample), summed over log signals
    and scaled by the fraction of the video that overlaps the log (the gain grows with the
    number of samples, so a short overlap cannot win by a lucky fit)."""
    total = np.zeros(len(overlap))
    for lk in sorted({k[1] for k in curves}):
        stack = np.vstack([curves[k] for k in curves if k[1] == lk])
        per = np.max(np.nan_to_num(stack, nan=0.0), axis=0)
        r = np.clip(per, 0.0, MAX_PAIR_R)
        total += -np.log1p(-r * r)
    return total * overlap


def _overlap(motion_t: np.ndarray, log_t: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Fraction of the video's motion samples that fall inside the log at each lag."""
    return np.asarray([np.mean((motion_t + lag >= log_t[0]) & (motion_t + lag <= log_t[-1])) for lag in lags])


def _second_peak(scores: np.ndarray, exclude: int) -> float:
    """The highest local maximum of a curve other than the one at index ``exclude`` (0 if none)."""
    sc = np.where(np.isfinite(scores), scores, -np.inf)
    if len(sc) < 3:
        return 0.0
    idx = [i for i in range(1, len(sc) - 1) if sc[i] >= sc[i - 1] and sc[i] >= sc[i + 1]]
    idx += [i for i, nb in ((0, 1), (len(sc) - 1, len(sc) - 2)) if sc[i] > sc[nb]]
    # the main lobe: walk down from the peak while the curve keeps falling
    lo = hi = exclude
    while lo > 0 and sc[lo - 1] <= sc[lo]:
        lo -= 1
    while hi < len(sc) - 1 and sc[hi + 1] <= sc[hi]:
        hi += 1
    others = [sc[i] for i in idx if not lo <= i <= hi and np.isfinite(sc[i])]
    return float(max(others)) if others else 0.0


def estimate_offset(motion: VideoMotion, table: TelemetryTable, search_s: tuple[float, float] | None = None,
                    min_overlap: float = 0.5) -> SyncResult:
    """Offset that best aligns the video's image motion with the log's motion (see the module doc).

    Lags are searched (within ``search_s`` when given) where at least ``min_overlap`` of the
    video lies inside the log.
    """
    log_t, lsigs = log_signals(table)
    vsigs = {k: v for k, v in motion.signals().items() if np.isfinite(v).sum() > 10 and np.nanstd(v) > 1e-6}
    signs = {(vk, lk): sg for lk, vks in PLAUSIBLE_PAIRS.items() if lk in lsigs for vk, sg in vks if vk in vsigs}
    pairs = list(signs)
    if len(motion.t_s) < 10 or not pairs:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "not enough image motion or log motion to correlate"})
    dur_v = float(motion.t_s[-1] - motion.t_s[0])
    slack = (1 - min_overlap) * dur_v
    lo = float(log_t[0] - motion.t_s[0] - slack)
    hi = float(log_t[-1] - motion.t_s[-1] + slack)
    if search_s is not None:
        lo, hi = max(lo, search_s[0]), min(hi, search_s[1])
    if hi < lo:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "the log is shorter than the video"})
    dt_v = float(np.median(np.diff(motion.t_s)))
    coarse = max(dt_v, 0.1)
    lags = np.arange(lo, hi + coarse / 2, coarse)
    curves = {(vk, lk): _scores(motion.t_s, vsigs[vk], log_t, lsigs[lk], lags, signs[(vk, lk)]) for vk, lk in pairs}
    ev = _evidence(curves, _overlap(motion.t_s, log_t, lags))
    if ev is None or not np.isfinite(ev).any() or np.nanmax(ev) <= 0:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "no overlap between the video and the log"})
    j0 = int(np.nanargmax(ev))
    centre = lags[j0]
    fine = np.arange(centre - 2 * coarse, centre + 2 * coarse + dt_v / 20, dt_v / 10)
    fine = fine[(fine >= lo - 1e-9) & (fine <= hi + 1e-9)]
    if len(fine) == 0:
        fine = np.asarray([centre])
    fcurves = {k: _scores(motion.t_s, vsigs[k[0]], log_t, lsigs[k[1]], fine, signs[k]) for k in pairs}
    fev = _evidence(fcurves, _overlap(motion.t_s, log_t, fine))
    j = int(np.nanargmax(fev))
    offset = float(fine[j])
    if 0 < j < len(fine) - 1 and np.isfinite(fev[j - 1:j + 2]).all():
        a, b, c = fev[j - 1], fev[j], fev[j + 1]
        den = a - 2 * b + c
        if den < 0:
            offset += float(np.clip(0.5 * (a - c) / den, -1, 1)) * (fine[1] - fine[0])
    offset = float(np.clip(offset, lo, hi))
    peak = float(ev[j0])  # compare like with like: both from the coarse grid
    # rivals of the turning signals may fit with either sign: rotation moves the image the same
    # whatever the scene, so a lag where it fits as well, only mirrored, is as much a sign of
    # chance as one that fits the right way round. Translation keeps its sign: a flight that
    # stops to turn makes image speed high where ground speed is low at every turn, and that
    # mirrored fit is no evidence of another lag
    ucurves = {k: _scores(motion.t_s, vsigs[k[0]], log_t, lsigs[k[1]], lags,
                          0 if k[1] in ROTATION_LOG_SIGNALS else signs[k]) for k in pairs}
    second = _second_peak(_evidence(ucurves, _overlap(motion.t_s, log_t, lags)), j0)
    confidence = float(np.clip(1.0 - second / peak, 0.0, 1.0)) if peak > 0 else 0.0
    at = {f"{vk}~{lk}": round(float(fcurves[(vk, lk)][j]), 4) for vk, lk in pairs}
    best_pair = max(at, key=at.get)
    return SyncResult(offset, "optical-flow", confidence, {
        "evidence": round(peak, 4), "second_evidence": round(second, 4), "correlations": at,
        "video_signal": best_pair.split("~")[0], "log_signal": best_pair.split("~")[1],
        "peak_correlation": at[best_pair], "search_s": [round(lo, 3), round(hi, 3)],
    })


def container_offset(video: str | Path, table: TelemetryTable) -> SyncResult | None:
    """Offset from the MP4 creation time and the log's UTC start (None when either is missing)."""
    created = mp4_creation_time_unix_s(video)
    if created is None or table.utc_start_s is None:
        return None
    info = probe_video(video)
    # mvhd usually stamps the end or the start of recording; take the start
    offset = created - table.utc_start_s
    return SyncResult(float(offset), "container", 0.2, {
        "video_created_unix_s": created, "log_utc_start_unix_s": table.utc_start_s,
        "video_duration_s": info.duration_s,
        "note": "camera clocks and time zones make this a hint; check it or give --offset-s"})


def subtitle_clock_offset(srt: str | Path, table: TelemetryTable) -> SyncResult | None:
    """Offset from a DJI subtitle file's clock at the video's start (local time, zone unknown)
    and the log's UTC start; None when either is missing or unreadable."""
    import datetime as dt

    from ..errors import UserError
    from ..telemetry.srt import read_srt

    if table.utc_start_s is None:
        return None
    try:
        sub = read_srt(srt)
    except (UserError, OSError):
        return None
    if not sub.clock_start_local:
        return None
    local = dt.datetime.fromisoformat(sub.clock_start_local).replace(tzinfo=dt.timezone.utc).timestamp()
    start = local - float(sub.t_s[0])  # the clock at video time 0
    sigma = SUBTITLE_CLOCK_MS_UNCERTAINTY_S if _has_subsecond_clock(srt) else SUBTITLE_CLOCK_S_UNCERTAINTY_S
    if sigma == SUBTITLE_CLOCK_S_UNCERTAINTY_S:
        start += 0.5  # a whole-second clock reads up to a second early
    return SyncResult(float(start - table.utc_start_s), "subtitle clock", 0.2, {
        "subtitle": str(srt), "subtitle_clock_start_local": sub.clock_start_local,
        "log_utc_start_unix_s": table.utc_start_s, "uncertainty_s": sigma,
        "note": "DJI clocks are local time: the offset is right up to whole quarter hours of time zone"})


def _has_subsecond_clock(srt: str | Path) -> bool:
    """True when the subtitle's clock has a fraction of a second (Mini 3 / Mavic 3: ms)."""
    from ..telemetry.srt import _DATETIME

    try:
        with open(srt, "rb") as fh:
            head = fh.read(8192).decode("utf-8-sig", errors="replace")
    except OSError:
        return False
    m = _DATETIME.search(head)
    return bool(m and m.group(7))


def sidecar_subtitle(video: str | Path) -> Path | None:
    """The DJI subtitle file recorded beside a video (same name, .SRT), if any."""
    video = Path(video)
    for suffix in (".SRT", ".srt"):
        p = video.with_suffix(suffix)
        if p.is_file():
            return p
    return None


def recording_starts_s(table: TelemetryTable) -> np.ndarray:
    """Log times at which the camera started recording (rising edges of ``recording``)."""
    rec = table["recording"]
    if not np.isfinite(rec).any():
        return np.zeros(0)
    on = np.nan_to_num(rec) > 0.5
    return table.t_s[np.flatnonzero(on[1:] & ~on[:-1]) + 1]


def choose_offset(video: str | Path, table: TelemetryTable, user_offset_s: float | None = None,
                  auto: bool = True, flow_rate_hz: float = 30.0, flow_max_s: float | None = 180.0,
                  subtitle: str | Path | None = None) -> SyncResult:
    """The sync report for ingest (see the module docstring for the order); the optical-flow
    estimate looks at the video's first ``flow_max_s`` seconds.

    With a clock hint (the video's DJI subtitle clock, from ``subtitle`` or a ``.SRT`` beside
    the video, or else the MP4 creation time) the flow estimate is also searched within
    ``PRIOR_WINDOW_S`` of it (and of it shifted by whole quarter hours, as a local-time clock
    would be); that estimate wins when it is confident, since a periodic flight (lawnmower
    legs) can look alike at several lags of the whole log.
    """
    if user_offset_s is not None:
        return SyncResult(float(user_offset_s), "user", 1.0, {})
    if table.time_base == "video":
        return srt_sync(video, table, auto=auto, flow_rate_hz=flow_rate_hz)
    starts = recording_starts_s(table)
    if len(starts):
        step = float(np.median(np.diff(table.t_s))) if len(table) > 1 else 0.0
        return SyncResult(float(starts[0]), "recording-flag", 0.7, {
            "recording_starts_s": [round(float(x), 3) for x in starts], "log_step_s": round(step, 3),
            "note": "the log marks when the camera started recording (Airdata isVideo); the first start is "
                    "used, give --offset-s for another clip"})
    subtitle = subtitle or sidecar_subtitle(video)
    cont = (subtitle_clock_offset(subtitle, table) if subtitle else None) or container_offset(video, table)
    candidates: list[SyncResult] = []
    if auto:
        motion = video_motion(video, flow_rate_hz, flow_max_s)
        est = estimate_offset(motion, table)
        candidates.append(est)
        if cont is not None:
            near = []
            for k in range(-56, 57):  # time zones: whole quarter hours up to +-14 h
                c = cont.offset_s + k * 900.0
                if table.t_s[0] - PRIOR_WINDOW_S <= c <= table.t_s[-1] + PRIOR_WINDOW_S:
                    r = estimate_offset(motion, table, search_s=(c - PRIOR_WINDOW_S, c + PRIOR_WINDOW_S))
                    r.details["prior_s"] = round(c, 3)
                    near.append(r)
            if near:
                best = max(near, key=lambda r: r.confidence)
                best.method = f"optical-flow near {cont.method} time"
                candidates.append(best)
                sigma = cont.details.get("uncertainty_s")
                if sigma is not None and sigma <= TRUSTED_CLOCK_S:
                    return _with_candidates(_bounded_by_clock(motion, table, cont, best, len(near), sigma), candidates)
                if best.confidence >= MIN_CONFIDENCE:
                    return _with_candidates(best, candidates)
        if est.confidence >= MIN_CONFIDENCE:
            return _with_candidates(est, candidates)
    if cont is not None:
        return _with_candidates(cont, candidates)
    if candidates and candidates[0].confidence > 0:
        c = candidates[0]
        return SyncResult(c.offset_s, c.method, c.confidence,
                          {**c.details, "warning": "low confidence: check the offset or give --offset-s"})
    return SyncResult(0.0, "none", 0.0, {"warning": "no way to sync: video and log assumed to start together; "
                                                   "give --offset-s", "candidates": [c.as_dict() for c in candidates]})


# A video's own DJI subtitle file covers the video: one record per frame or per second from 0 s
# to its end. One that covers a length this far from the video's is another clip's.
SRT_DURATION_TOLERANCE_S = 2.0
SRT_DURATION_TOLERANCE_FRACTION = 0.1  # of the video's duration, when that is more
SRT_MOTION_MAX_S = 60.0  # the motion check looks at the video's first minute
SRT_MOTION_SEARCH_S = 5.0  # lags searched around 0 s
SRT_MOTION_MAX_LAG_S = 1.0  # a confident best fit farther than this from 0 s: not this video's times


def srt_span_s(table: TelemetryTable) -> tuple[float, float]:
    """(first record's time, end of the last record) of a subtitle log, video seconds; the last
    record is taken to last one record step."""
    t = np.asarray(table.t_s, dtype=float)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return float(t[0]), float(t[-1] + max(step, 0.0))


def srt_sync(video: str | Path, table: TelemetryTable, auto: bool = True, flow_rate_hz: float = 30.0) -> SyncResult:
    """The offset for a log that is a DJI subtitle file (its times are video times: 0 s), checked
    against the video: ``mismatch`` (in the details, with a ``warning``; confidence 0) when the
    subtitles cover a length more than ``SRT_DURATION_TOLERANCE_S`` (or
    ``SRT_DURATION_TOLERANCE_FRACTION`` of the video) away from the video's, which ingest refuses
    unless forced; and, with ``auto``, the optical flow of the video's first
    ``SRT_MOTION_MAX_S`` searched within ``SRT_MOTION_SEARCH_S`` of 0 s: a confident fit
    (``MIN_CONFIDENCE``) farther than ``SRT_MOTION_MAX_LAG_S`` from 0 s is a warning (``motion_check``)."""
    details: dict = {"note": "the subtitle records carry the video's own times"}
    video_s = float(probe_video(video).duration_s or 0.0)
    first_s, end_s = srt_span_s(table)
    details.update({"video_duration_s": round(video_s, 3), "log_first_s": round(first_s, 3),
                    "log_end_s": round(end_s, 3)})
    tol = max(SRT_DURATION_TOLERANCE_S, SRT_DURATION_TOLERANCE_FRACTION * video_s)
    if video_s > 0 and (abs(end_s - video_s) > tol or first_s > tol):
        what = (f"the subtitle log covers {first_s:.1f} to {end_s:.1f} s but the video lasts {video_s:.1f} s "
                f"(they may differ by {tol:.1f} s): it was not recorded with this video")
        return SyncResult(0.0, "srt", 0.0, {**details, "mismatch": what,
                                           "warning": what + "; the offset 0 s is a guess"})
    if auto:
        _, lsigs = log_signals(table)
        if lsigs:
            motion = video_motion(video, flow_rate_hz, SRT_MOTION_MAX_S)
            est = estimate_offset(motion, table, search_s=(-SRT_MOTION_SEARCH_S, SRT_MOTION_SEARCH_S))
            check = {"offset_s": round(est.offset_s, 3), "confidence": round(est.confidence, 3),
                     "peak_correlation": est.details.get("peak_correlation"),
                     "log_signal": est.details.get("log_signal")}
            details["motion_check"] = _finite(check)
            if est.confidence >= MIN_CONFIDENCE and abs(est.offset_s) > SRT_MOTION_MAX_LAG_S:
                details["warning"] = (f"the video's motion fits the subtitle log best at {est.offset_s:+.2f} s, not "
                                      f"0 s (confidence {est.confidence:.2f}): check that this is the video's own "
                                      "subtitle file, or give --offset-s")
                return SyncResult(0.0, "srt", min(1.0, 1.0 - est.confidence), details)
    return SyncResult(0.0, "srt", 1.0, details)


def _bounded_by_clock(motion: VideoMotion, table: TelemetryTable, clock: SyncResult, flow: SyncResult,
                      n_zones: int, sigma_s: float) -> SyncResult:
    """The offset from a trusted clock hint (``clock``, good to ``sigma_s``) and the optical
    flow searched near it (``flow``): the flow may refine the clock within its uncertainty;
    it may move it further only with strong evidence (``STRONG_FLOW_CONFIDENCE`` and
    ``STRONG_FLOW_R``), and then with a warning; weak evidence is searched again within
    ``sigma_s`` of the clock, and without a peak there the clock's own offset stands."""
    prior = float(flow.details.get("prior_s", clock.offset_s))
    clock_conf = 0.7 if n_zones == 1 else 0.2  # one time zone puts the video inside the log
    info = {"prior_s": round(prior, 3), "clock_uncertainty_s": sigma_s}
    moved = flow.offset_s - prior
    if flow.confidence > 0 and abs(moved) <= sigma_s:
        return SyncResult(flow.offset_s, flow.method, max(flow.confidence, clock_conf), {**flow.details, **info})
    strong = (flow.confidence >= STRONG_FLOW_CONFIDENCE
              and float(flow.details.get("peak_correlation") or 0.0) >= STRONG_FLOW_R)
    if strong:
        return SyncResult(flow.offset_s, flow.method, flow.confidence, {
            **flow.details, **info, "warning": f"the optical flow moves the {clock.method} offset by {moved:+.3f} s, "
                                               f"more than the clock's {sigma_s:g} s: check it or give --offset-s"})
    tight = estimate_offset(motion, table, search_s=(prior - sigma_s, prior + sigma_s))
    if tight.confidence > 0 and abs(tight.offset_s - prior) < 0.95 * sigma_s:  # a peak inside the window
        tight.method = f"optical-flow within {clock.method} uncertainty"
        return SyncResult(tight.offset_s, tight.method, clock_conf, {
            **tight.details, **info, "wide_search_offset_s": round(flow.offset_s, 3),
            "note": f"the wider flow search ({flow.offset_s:+.3f} s) was weak evidence against the clock"})
    return SyncResult(prior, clock.method, clock_conf, {
        **clock.details, **info, "flow_offset_s": round(flow.offset_s, 3),
        "note": f"the optical flow ({flow.offset_s:+.3f} s, confidence {flow.confidence:.2f}, peak correlation "
                f"{float(flow.details.get('peak_correlation') or 0.0):.2f}) is too weak to move the clock's offset"})


def _with_candidates(chosen: SyncResult, candidates: list[SyncResult]) -> SyncResult:
    others = [c.as_dict() for c in candidates if c is not chosen]
    return SyncResult(chosen.offset_s, chosen.method, chosen.confidence,
                      {**chosen.details, **({"other_candidates": others} if others else {})})
