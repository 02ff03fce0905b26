"""Time sync between a video and a flight log.

Convention: ``t_log_s = t_video_s + offset_s``, where ``t_video_s`` is a frame's presentation
time and ``t_log_s`` the telemetry table's ``t_s``.

Sources, in the order ``choose_offset`` prefers them:

* ``user``: an offset the user gives (``--offset-s``);
* ``srt``: the log is the video's own DJI subtitle file, whose times *are* video times (0 s);
* ``recording-flag``: the log marks when the camera started recording (Airdata's ``isVideo``):
  the first start, good to the log's sample step;
* ``optical-flow``: ``estimate_offset`` correlates the camera's image motion (sparse
  Lucas-Kanade optical flow between consecutive frames, reduced to image shift and rotation
  rates) with the log's yaw rate, horizontal speed and climb rate over a range of lags, and
  takes the best peak (refined to a fraction of a frame). Its confidence is the peak
  correlation ``r1`` times ``1 - (1 - r1^2) / (1 - r2^2)``, where ``r2`` is the best other
  local peak of the correlation curve: near 1 when the best lag explains almost all the motion
  and the runner-up leaves much unexplained, near 0 when two lags fit about as well;
* ``container``: the MP4 ``mvhd`` creation time against the log's UTC clock (cameras write it
  in UTC or local time, so its confidence is low);
* ``none``: nothing to go on; 0 s with confidence 0 and a warning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .telemetry.table import TelemetryTable
from .video import iter_frames, mp4_creation_time_unix_s, probe_video

MIN_CONFIDENCE = 0.3
FLOW_WIDTH_PX = 192


@dataclass
class SyncResult:
    offset_s: float
    method: str
    confidence: float
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"offset_s": float(self.offset_s), "method": self.method, "confidence": float(self.confidence),
                **self.details}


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
                "image_speed": np.hypot(self.dx_px_s, self.dy_px_s)}


def _frame_motion(prev: np.ndarray, cur: np.ndarray) -> tuple[float, float, float]:
    pts = cv2.goodFeaturesToTrack(prev, maxCorners=150, qualityLevel=0.01, minDistance=6)
    if pts is None or len(pts) < 6:
        return np.nan, np.nan, np.nan
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, None, winSize=(21, 21), maxLevel=3)
    good = status.reshape(-1) == 1
    if good.sum() < 6:
        return np.nan, np.nan, np.nan
    m, _ = cv2.estimateAffinePartial2D(pts[good], nxt[good], method=cv2.RANSAC, ransacReprojThreshold=2.0)
    if m is None:
        d = (nxt[good] - pts[good]).reshape(-1, 2)
        return float(np.median(d[:, 0])), float(np.median(d[:, 1])), 0.0
    # motion of the image centre plus the in-plane rotation
    h, w = prev.shape
    c = np.array([w / 2.0, h / 2.0])
    moved = m[:, :2] @ c + m[:, 2]
    return float(moved[0] - c[0]), float(moved[1] - c[1]), float(np.degrees(np.arctan2(m[1, 0], m[0, 0])))


def video_motion(path: str | Path, rate_hz: float | None = 30.0, max_s: float | None = None) -> VideoMotion:
    """Optical-flow motion of the video at up to ``rate_hz`` (its own frame rate when lower),
    over its first ``max_s`` seconds (all of it when None)."""
    info = probe_video(path)
    step = 1 if not rate_hz or rate_hz >= info.fps else max(1, int(round(info.fps / rate_hz)))
    scale = min(1.0, FLOW_WIDTH_PX / info.width_px)
    ts, dx, dy, rot = [], [], [], []
    prev, prev_t = None, None
    for i, t, image in iter_frames(path, lambda i, t: i % step == 0):
        if max_s is not None and t > max_s:
            break
        if image is None:
            continue
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if scale < 1.0:
            grey = cv2.resize(grey, (round(info.width_px * scale), round(info.height_px * scale)),
                              interpolation=cv2.INTER_AREA)
        if prev is not None and t > prev_t:
            mx, my, mr = _frame_motion(prev, grey)
            dt = t - prev_t
            ts.append(0.5 * (t + prev_t))
            dx.append(mx / scale / dt)
            dy.append(my / scale / dt)
            rot.append(mr / dt)
        prev, prev_t = grey, t
    return VideoMotion(np.asarray(ts), np.asarray(dx), np.asarray(dy), np.asarray(rot), info.width_px)


def log_signals(table: TelemetryTable) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The log's motion signals on its own time axis: yaw rate, horizontal speed, climb rate."""
    t = table.t_s
    out = {}
    for name, col in (("yaw_rate", "yaw_deg"), ("gimbal_yaw_rate", "gimbal_yaw_deg")):
        y = table[col]
        ok = np.isfinite(y)
        if ok.sum() > 3:
            un = np.degrees(np.unwrap(np.radians(y[ok])))
            rate = np.gradient(un, t[ok])
            out[name] = np.interp(t, t[ok], rate, left=np.nan, right=np.nan)
    for name, col in (("pitch_rate", "gimbal_pitch_deg"),):
        y = table[col]
        ok = np.isfinite(y)
        if ok.sum() > 3 and np.nanstd(y) > 0.5:
            out[name] = np.interp(t, t[ok], np.gradient(y[ok], t[ok]), left=np.nan, right=np.nan)
    vn, ve = table["vel_n_m_s"], table["vel_e_m_s"]
    if np.isfinite(vn).sum() > 3:
        out["speed"] = np.hypot(vn, ve)
    elif len(table.position_rows()) > 3:
        rows = table.position_rows()
        lat0, lon0 = table["lat"][rows[0]], table["lon"][rows[0]]
        n_m = (table["lat"][rows] - lat0) * 111_320.0
        e_m = (table["lon"][rows] - lon0) * 111_320.0 * np.cos(np.radians(lat0))
        tr = t[rows]
        if len(np.unique(tr)) == len(tr):
            sp = np.hypot(np.gradient(n_m, tr), np.gradient(e_m, tr))
            out["speed"] = np.interp(t, tr, sp, left=np.nan, right=np.nan)
    vd = table["vel_d_m_s"]
    if np.isfinite(vd).sum() > 3:
        out["climb"] = -vd
    return t, {k: v for k, v in out.items() if np.isfinite(v).sum() > 3 and np.nanstd(v) > 1e-6}


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return np.nan
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else np.nan


def _scores(motion_t, vsig, log_t, lsig, lags) -> np.ndarray:
    out = np.full(len(lags), np.nan)
    for j, lag in enumerate(lags):
        out[j] = abs(_ncc(vsig, np.interp(motion_t + lag, log_t, lsig, left=np.nan, right=np.nan)))
    return out


def _second_peak(scores: np.ndarray) -> float:
    """The highest local maximum of a correlation curve other than its main one (0 if none)."""
    sc = np.where(np.isfinite(scores), scores, -np.inf)
    if len(sc) < 3:
        return 0.0
    inner = (sc[1:-1] >= sc[:-2]) & (sc[1:-1] >= sc[2:])
    peaks = np.sort(sc[1:-1][inner])[::-1]
    edge = [v for v, nb in ((sc[0], sc[1]), (sc[-1], sc[-2])) if v > nb]
    peaks = np.sort(np.concatenate([peaks, edge]))[::-1]
    peaks = peaks[np.isfinite(peaks)]
    return float(max(peaks[1], 0.0)) if len(peaks) > 1 else 0.0


def estimate_offset(motion: VideoMotion, table: TelemetryTable, search_s: tuple[float, float] | None = None,
                    min_overlap: float = 0.6) -> SyncResult:
    """Offset that best aligns the video's image motion with the log's motion (see the module doc)."""
    log_t, lsigs = log_signals(table)
    vsigs = {k: v for k, v in motion.signals().items() if np.isfinite(v).sum() > 10 and np.nanstd(v) > 1e-6}
    if len(motion.t_s) < 10 or not lsigs or not vsigs:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "not enough image motion or log motion to correlate"})
    dur_v = float(motion.t_s[-1] - motion.t_s[0])
    if search_s is None:
        lo = float(log_t[0] - motion.t_s[0] - (1 - min_overlap) * dur_v)
        hi = float(log_t[-1] - motion.t_s[-1] + (1 - min_overlap) * dur_v)
    else:
        lo, hi = search_s
    if hi < lo:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "the log is much shorter than the video"})
    dt_v = float(np.median(np.diff(motion.t_s)))
    coarse = max(dt_v, 0.1)
    lags = np.arange(lo, hi + coarse / 2, coarse)
    best = None
    for vk, vs in vsigs.items():
        for lk, ls in lsigs.items():
            sc = _scores(motion.t_s, vs, log_t, ls, lags)
            if not np.isfinite(sc).any():
                continue
            j = int(np.nanargmax(sc))
            if best is None or sc[j] > best[0]:
                best = (float(sc[j]), vk, lk, sc)
    if best is None:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "no overlap between the video and the log"})
    _, vk, lk, coarse_scores = best
    centre = lags[int(np.nanargmax(coarse_scores))]
    fine = np.arange(centre - 2 * coarse, centre + 2 * coarse + dt_v / 20, dt_v / 10)
    fsc = _scores(motion.t_s, vsigs[vk], log_t, lsigs[lk], fine)
    j = int(np.nanargmax(fsc))
    offset = float(fine[j])
    if 0 < j < len(fine) - 1 and np.isfinite(fsc[j - 1:j + 2]).all():
        a, b, c = fsc[j - 1], fsc[j], fsc[j + 1]
        den = a - 2 * b + c
        if den < 0:
            offset += float(0.5 * (a - c) / den) * (fine[1] - fine[0])
    peak = float(fsc[j])
    second = _second_peak(coarse_scores)
    # how much of the variance the best lag leaves unexplained, against the runner-up's
    residual_ratio = (1 - min(peak, 1.0) ** 2) / max(1 - min(second, peak) ** 2, 1e-12)
    confidence = float(np.clip(peak * (1 - residual_ratio), 0, 1)) if peak > 0 else 0.0
    return SyncResult(float(offset), "optical-flow", confidence, {
        "peak_correlation": round(peak, 4), "second_peak_correlation": round(second, 4),
        "video_signal": vk, "log_signal": lk, "search_s": [round(lo, 3), round(hi, 3)],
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


def recording_starts_s(table: TelemetryTable) -> np.ndarray:
    """Log times at which the camera started recording (rising edges of ``recording``)."""
    rec = table["recording"]
    if not np.isfinite(rec).any():
        return np.zeros(0)
    on = np.nan_to_num(rec) > 0.5
    return table.t_s[np.flatnonzero(on[1:] & ~on[:-1]) + 1]


def choose_offset(video: str | Path, table: TelemetryTable, user_offset_s: float | None = None,
                  auto: bool = True, flow_rate_hz: float = 30.0, flow_max_s: float | None = 180.0) -> SyncResult:
    """The sync report for ingest (see the module docstring for the order); the optical-flow
    estimate looks at the video's first ``flow_max_s`` seconds."""
    if user_offset_s is not None:
        return SyncResult(float(user_offset_s), "user", 1.0, {})
    if table.time_base == "video":
        return SyncResult(0.0, "srt", 1.0, {"note": "the subtitle records carry the video's own times"})
    starts = recording_starts_s(table)
    if len(starts):
        step = float(np.median(np.diff(table.t_s))) if len(table) > 1 else 0.0
        return SyncResult(float(starts[0]), "recording-flag", 0.7, {
            "recording_starts_s": [round(float(x), 3) for x in starts], "log_step_s": round(step, 3),
            "note": "the log marks when the camera started recording (Airdata isVideo); the first start is "
                    "used, give --offset-s for another clip"})
    candidates = []
    if auto:
        est = estimate_offset(video_motion(video, flow_rate_hz, flow_max_s), table)
        candidates.append(est)
        if est.confidence >= MIN_CONFIDENCE:
            return SyncResult(est.offset_s, est.method, est.confidence,
                              {**est.details, "candidates": [c.as_dict() for c in candidates]})
    cont = container_offset(video, table)
    if cont is not None:
        return SyncResult(cont.offset_s, cont.method, cont.confidence,
                          {**cont.details, "candidates": [c.as_dict() for c in candidates]})
    if candidates and candidates[0].confidence > 0:
        c = candidates[0]
        return SyncResult(c.offset_s, c.method, c.confidence,
                          {**c.details, "warning": "low confidence: check the offset or give --offset-s"})
    return SyncResult(0.0, "none", 0.0, {"warning": "no way to sync: video and log assumed to start together; "
                                                   "give --offset-s", "candidates": [c.as_dict() for c in candidates]})
