"""Video: frame sampling at a rate, blur rejection, undistortion and histogram equalisation.

``sample_frames`` walks the video front to back and decodes as little as it can: it seeks
(frame-exact) over long stretches between sample windows, so FFmpeg decodes only from the
keyframe before the next window, and merely ``grab()``-s (decodes without converting to BGR)
the few frames it cannot skip; only frames inside a window are converted
(see ``benchmarks/bench_ingest.py`` for the speed against a plain ``read()`` loop).
Around each sample time it looks at the frames within ``window_s`` and keeps the sharpest
(variance of the Laplacian); ``reject_blurred`` then marks a sample as blurred when its
sharpness is well below that of its neighbouring samples (motion blur comes and goes within a
flight, so a fixed threshold would not do). Each frame keeps its presentation timestamp.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from ..camera import Camera
from ..errors import UserError
from ..undistort import undistort_maps as undistort_frame_maps

SHARPNESS_WIDTH_PX = 480


@dataclass(frozen=True)
class VideoInfo:
    path: str
    width_px: int
    height_px: int
    fps: float
    frame_count: int

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps if self.fps > 0 else 0.0


@dataclass
class SampledFrame:
    """One sampled frame: its index in the video, presentation time, pixels and sharpness."""

    index: int
    t_video_s: float
    image: np.ndarray
    sharpness: float
    target_s: float


def _open(path: str | Path) -> cv2.VideoCapture:
    path = Path(path)
    if not path.is_file():
        raise UserError("video file not found", path)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError("not a readable video (OpenCV/FFmpeg cannot open it)", path)
    return cap


def probe_video(path: str | Path) -> VideoInfo:
    """Size, frame rate and frame count; ``UserError`` when it cannot be decoded."""
    cap = _open(path)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise UserError("the video has no decodable frames", path)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if not np.isfinite(fps) or fps <= 0 or fps > 1000:
            fps = 30.0
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        h, w = frame.shape[:2]
        return VideoInfo(str(path), int(w), int(h), fps, max(count, 1))
    finally:
        cap.release()


def sharpness(image: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image, shrunk by a whole factor to about
    ``SHARPNESS_WIDTH_PX`` wide (whole factors take OpenCV's fast area-averaging path)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = grey.shape
    factor = w // SHARPNESS_WIDTH_PX
    if factor >= 2:
        grey = cv2.resize(grey, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
    _, std = cv2.meanStdDev(cv2.Laplacian(grey, cv2.CV_32F))
    return float(std[0, 0] ** 2)


def iter_frames(path: str | Path, every: Callable[[int, float], bool] | None = None
                ) -> Iterator[tuple[int, float, np.ndarray | None]]:
    """(index, presentation time, image or None) for every frame; images only where ``every`` says.

    Skipped frames are grabbed, not retrieved. Times come from the container's timestamps, or
    from the frame rate when those are missing or go backwards.
    """
    cap = _open(path)
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    if not np.isfinite(fps) or fps <= 0 or fps > 1000:
        fps = 30.0
    last_t = -np.inf
    i = 0
    try:
        while cap.grab():
            t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if not np.isfinite(t) or t <= last_t or (i > 0 and t == 0):
                t = i / fps
            last_t = t
            image = None
            if every is None or every(i, t):
                ok, image = cap.retrieve()
                if not ok:
                    image = None
            yield i, t, image
            i += 1
    finally:
        cap.release()


def sample_frames(path: str | Path, rate_hz: float = 1.0, window_s: float = 0.05,
                  progress: Callable[[float, str], None] | None = None,
                  seek_min_gap_frames: int | None = 12) -> list[SampledFrame]:
    """The sharpest frame within ``window_s`` of each sample time ``k / rate_hz``.

    Between sample windows the decoder jumps ahead with a frame-exact seek when the next
    window is more than ``seek_min_gap_frames`` away (FFmpeg then decodes only from the
    keyframe before it), and otherwise grabs frames without converting them;
    ``seek_min_gap_frames=None`` never seeks.
    """
    if not (rate_hz > 0 and np.isfinite(rate_hz)):
        raise UserError(f"--fps must be a positive rate in Hz, got {rate_hz}")
    info = probe_video(path)
    fps = info.fps
    half = max(window_s, 0.5 / fps)
    period = 1.0 / rate_hz
    total = info.frame_count if info.frame_count > 1 else 10 ** 9  # unknown count: read to the end
    n_targets = int(np.floor(((total - 1) / fps + half) / period + 1e-9)) + 1
    cap = _open(path)
    out: list[SampledFrame] = []
    pos = 0  # index of the next frame grab() returns
    last_t = -np.inf
    try:
        for k in range(n_targets):
            target = k * period
            first = max(int(np.ceil((target - half) * fps - 1e-6)), 0)
            last = int(np.floor((target + half) * fps + 1e-6))
            if first >= total:
                break
            if seek_min_gap_frames is not None and first - pos > seek_min_gap_frames:
                if cap.set(cv2.CAP_PROP_POS_FRAMES, first):
                    pos = first
            best = None
            while pos <= last:
                if not cap.grab():
                    total = pos  # the real end (the container's count can be off)
                    break
                t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                if not np.isfinite(t) or t <= last_t or (pos > 0 and t == 0):
                    t = pos / fps
                last_t = t
                i = pos
                pos += 1
                if i < first or abs(t - target) > half + 1e-6:
                    continue
                ok, image = cap.retrieve()
                if not ok or image is None:
                    continue
                sh = sharpness(image)
                # ties go to the frame closest to the sample time
                if best is None or sh > best.sharpness * (1 + 1e-9) or (
                        abs(sh - best.sharpness) <= 1e-9 * max(sh, 1) and abs(t - target) < abs(best.t_video_s - target)):
                    best = SampledFrame(i, t, image, sh, target)
            if best is not None:
                out.append(best)
            if progress and total < 10 ** 9:
                progress(min(1.0, (k + 1) / n_targets), f"sample {k + 1}/{n_targets}")
            if pos >= total:
                break
    finally:
        cap.release()
    if not out:
        raise UserError("no frames could be decoded from the video", path)
    return out


def reject_blurred(sharpness_values, ratio: float = 0.5, neighbours: int = 2) -> np.ndarray:
    """Boolean mask, True = keep: a frame is blurred when its sharpness is below ``ratio`` times
    the median sharpness of the ``neighbours`` samples on each side."""
    s = np.asarray(sharpness_values, float)
    keep = np.ones(len(s), bool)
    for i in range(len(s)):
        lo, hi = max(0, i - neighbours), min(len(s), i + neighbours + 1)
        others = np.concatenate([s[lo:i], s[i + 1:hi]])
        if len(others) and s[i] < ratio * float(np.median(others)):
            keep[i] = False
    return keep


def undistort_maps(camera: Camera, width_px: int, height_px: int):
    """OpenCV remap tables that undistort frames of this size (same K in and out); None when the
    camera has no distortion."""
    K = camera.intrinsics("video", width_px, height_px)
    return undistort_frame_maps(K, camera.distortion, (width_px, height_px), cv2.CV_16SC2)


def prepare_frame(image: np.ndarray, maps=None, equalize: bool = False, max_width_px: int | None = None) -> np.ndarray:
    """Optional undistortion (``maps`` from ``undistort_maps``), resizing and histogram
    equalisation (CLAHE on the lightness channel, colours kept)."""
    out = image
    if maps is not None:
        out = cv2.remap(out, maps[0], maps[1], cv2.INTER_LINEAR)
    if max_width_px and out.shape[1] > max_width_px:
        h, w = out.shape[:2]
        out = cv2.resize(out, (max_width_px, round(h * max_width_px / w)), interpolation=cv2.INTER_AREA)
    if equalize:
        lab = cv2.cvtColor(out, cv2.COLOR_BGR2LAB)
        clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
        lab[:, :, 0] = clahe.apply(lab[:, :, 0])
        out = cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)
    return out


MP4_EPOCH_TO_UNIX_S = 2082844800  # seconds from 1904-01-01 (the MP4 epoch) to 1970-01-01
MAX_MOOV_BYTES = 256 << 20


def _mp4_boxes(read, start: int, end: int | None):
    """(kind, payload start, box end) of the boxes in [start, end); ``read(pos, n)`` reads bytes.
    Sizes 1 (64-bit) and 0 (to the end) are handled; a truncated header ends the walk."""
    import struct

    pos = start
    while end is None or pos + 8 <= end:
        head = read(pos, 16)
        if len(head) < 8:
            return
        size, kind = struct.unpack(">I4s", head[:8])
        header = 8
        if size == 1:
            if len(head) < 16:
                return
            size, header = struct.unpack(">Q", head[8:16])[0], 16
        elif size == 0:
            yield kind, pos + header, end
            return
        if size < header:
            return
        yield kind, pos + header, pos + size if end is None else min(pos + size, end)
        pos += size


def mp4_creation_time_unix_s(path: str | Path) -> float | None:
    """The ``mvhd`` creation time of an MP4/MOV as Unix seconds (None when absent or zero).

    The top-level boxes are walked by seeking, so ``moov`` is found wherever it lies (cameras
    usually write it after gigabytes of ``mdat``); only ``moov`` itself is read. Cameras write the
    time in UTC or in local time, so it is a hint, not proof.
    """
    import struct

    try:
        fh = open(path, "rb")
    except OSError:
        return None
    with fh:
        def read(pos: int, n: int) -> bytes:
            fh.seek(pos)
            return fh.read(n)

        for kind, s, e in _mp4_boxes(read, 0, None):
            if kind != b"moov":
                continue
            e = e if e is not None else s + MAX_MOOV_BYTES
            moov = read(s, min(e - s, MAX_MOOV_BYTES))
            for k2, s2, e2 in _mp4_boxes(lambda p, n: moov[p:p + n], 0, len(moov)):
                if k2 == b"mvhd" and e2 - s2 >= 12:
                    version = moov[s2]
                    ct = struct.unpack(">Q", moov[s2 + 4:s2 + 12])[0] if version == 1 else \
                        struct.unpack(">I", moov[s2 + 4:s2 + 8])[0]
                    return float(ct - MP4_EPOCH_TO_UNIX_S) if ct else None
            return None
    return None
