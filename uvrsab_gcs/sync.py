"""Time sync between a video and a flight log.

Convention: ``t_log_s = t_video_s + offset_s``, where ``t_video_s`` is a frame's presentation
time and ``t_log_s`` the telemetry table's ``t_s``.

Sources, in the order ``choose_offset`` prefers them (an optical-flow estimate only when its
confidence reaches ``MIN_CONFIDENCE``; the one searched near a clock hint goes first):

* ``user``: an offset the user gives (``--offset-s``);
* ``srt``: the log is the video's own DJI subtitle file, whose times *are* video times (0 s);
* ``recording-flag``: the log marks when the camera started recording (Airdata's ``isVideo``):
  the first start, good to the log's sample step;
* ``optical-flow``: ``estimate_offset`` correlates the camera's image motion (sparse
  Lucas-Kanade optical flow between consecutive frames, reduced to image shift and rotation
  rates) with the log's yaw rate, horizontal speed and climb rate over a range of lags, and
  takes the lag with the most evidence (refined to a fraction of a frame). Only physically
  plausible pairs are compared (yaw rate with sideways image motion or image rotation, speed
  with image speed, climb with vertical image motion); the evidence at a lag sums, over the
  log signals, ``-log(1 - r^2)`` of the best pair (a linear fit's log-likelihood gain per
  sample), times the fraction of the video inside the log. Confidence is
  ``1 - second / best`` with ``second`` the best evidence outside the main peak: near 0 when
  two lags fit about as well (a short clip of a periodic lawnmower flight does);
* ``subtitle clock`` / ``container``: the video's DJI subtitle clock (local time) or the MP4
  ``mvhd`` creation time against the log's UTC clock; alone their confidence is low, but they
  narrow the optical-flow search (``optical-flow near ... time``);
* a low-confidence optical-flow estimate, with a warning;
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
PRIOR_WINDOW_S = 10.0
FLOW_WIDTH_PX = 192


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


LOG_GRID_HZ = 20.0
# which image motion each log motion shows up in (forward camera: yaw slides the image
# sideways; nadir camera: yaw turns it, speed slides it)
PLAUSIBLE_PAIRS = {
    "yaw_rate": ("image_dx", "image_rotation"),
    "gimbal_yaw_rate": ("image_dx", "image_rotation"),
    "gimbal_pitch_rate": ("image_dy",),
    "speed": ("image_speed", "image_dx", "image_dy"),
    "climb": ("image_dy", "image_speed"),
}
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


def _scores(motion_t, vsig, log_t, lsig, lags) -> np.ndarray:
    """|correlation| of one video signal with one log signal at each lag."""
    out = np.full(len(lags), np.nan)
    for j, lag in enumerate(lags):
        out[j] = abs(_ncc(vsig, np.interp(motion_t + lag, log_t, lsig, left=np.nan, right=np.nan)))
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
    pairs = [(vk, lk) for lk, vks in PLAUSIBLE_PAIRS.items() if lk in lsigs for vk in vks if vk in vsigs]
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
    curves = {(vk, lk): _scores(motion.t_s, vsigs[vk], log_t, lsigs[lk], lags) for vk, lk in pairs}
    ev = _evidence(curves, _overlap(motion.t_s, log_t, lags))
    if ev is None or not np.isfinite(ev).any() or np.nanmax(ev) <= 0:
        return SyncResult(0.0, "optical-flow", 0.0, {"reason": "no overlap between the video and the log"})
    j0 = int(np.nanargmax(ev))
    centre = lags[j0]
    fine = np.arange(centre - 2 * coarse, centre + 2 * coarse + dt_v / 20, dt_v / 10)
    fcurves = {k: _scores(motion.t_s, vsigs[k[0]], log_t, lsigs[k[1]], fine) for k in pairs}
    fev = _evidence(fcurves, _overlap(motion.t_s, log_t, fine))
    j = int(np.nanargmax(fev))
    offset = float(fine[j])
    if 0 < j < len(fine) - 1 and np.isfinite(fev[j - 1:j + 2]).all():
        a, b, c = fev[j - 1], fev[j], fev[j + 1]
        den = a - 2 * b + c
        if den < 0:
            offset += float(np.clip(0.5 * (a - c) / den, -1, 1)) * (fine[1] - fine[0])
    peak = float(ev[j0])  # compare like with like: both from the coarse grid
    second = _second_peak(ev, j0)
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

    from .errors import UserError
    from .telemetry.srt import read_srt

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
    return SyncResult(float(start - table.utc_start_s), "subtitle clock", 0.2, {
        "subtitle": str(srt), "subtitle_clock_start_local": sub.clock_start_local,
        "log_utc_start_unix_s": table.utc_start_s,
        "note": "DJI clocks are local time: the offset is right up to whole quarter hours of time zone"})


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
        return SyncResult(0.0, "srt", 1.0, {"note": "the subtitle records carry the video's own times"})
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


def _with_candidates(chosen: SyncResult, candidates: list[SyncResult]) -> SyncResult:
    others = [c.as_dict() for c in candidates if c is not chosen]
    return SyncResult(chosen.offset_s, chosen.method, chosen.confidence,
                      {**chosen.details, **({"other_candidates": others} if others else {})})
