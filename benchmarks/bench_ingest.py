"""Ingest speed: the frame sampler against a plain ``cv2.VideoCapture`` read loop on the same
video, and telemetry parse speed (table rows per second) for every real sample format.

    .venv/bin/python benchmarks/bench_ingest.py [--video V] [--seconds 30] [--width 1280] [--rate 1]

Without ``--video`` it writes a synthetic 30 fps mp4v video (a panned texture) to a temp folder.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from uvrsab_gcs.telemetry import read_telemetry
from uvrsab_gcs.ingest.video import probe_video, sample_frames

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def synthetic_video(path: Path, seconds: float, width: int, fps: float = 30.0) -> Path:
    height = width * 9 // 16
    rng = np.random.default_rng(0)
    pano = cv2.resize(rng.integers(0, 255, (height // 8 + 8, width // 2, 3), dtype=np.uint8),
                      (width * 4, height + 64), interpolation=cv2.INTER_CUBIC)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    for i in range(int(seconds * fps)):
        x = int(i * 3) % (width * 3)
        w.write(np.ascontiguousarray(pano[32:32 + height, x:x + width]))
    w.release()
    return path


def baseline_read_loop(path: Path, rate_hz: float) -> tuple[float, int]:
    """What one would write first: read() every frame, keep every Nth."""
    t0 = time.perf_counter()
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    step = max(1, int(round(fps / rate_hz)))
    kept, i = 0, 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if i % step == 0:
            kept += 1
        i += 1
    cap.release()
    return time.perf_counter() - t0, kept


def seek_loop(path: Path, rate_hz: float) -> tuple[float, int]:
    """Seek to every sample (CAP_PROP_POS_FRAMES) and read one frame: for comparison."""
    t0 = time.perf_counter()
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    step = max(1, int(round(fps / rate_hz)))
    kept = 0
    for i in range(0, n, step):
        cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, _ = cap.read()
        kept += ok
    cap.release()
    return time.perf_counter() - t0, kept


def timed(fn, *args, repeat: int = 3):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--video", type=Path)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--rate", type=float, default=1.0, help="sample rate in Hz")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        video = args.video or synthetic_video(Path(tmp) / "bench.mp4", args.seconds, args.width)
        info = probe_video(video)
        print(f"video: {video} {info.width_px}x{info.height_px} {info.fps:g} fps, {info.frame_count} frames; "
              f"sampling at {args.rate:g} Hz")
        print(f"{'decoder':48s} {'wall s':>8s} {'frames':>7s} {'video s/s':>10s}")
        rows = [
            ("baseline: VideoCapture.read() every frame", lambda: baseline_read_loop(video, args.rate)),
            ("seek: CAP_PROP_POS_FRAMES per sample", lambda: seek_loop(video, args.rate)),
            ("uvrsab sample_frames, window 0 (grab/retrieve)",
             lambda: (None, len(sample_frames(video, args.rate, window_s=0.0)))),
            ("uvrsab sample_frames, window 0.05 s (default)",
             lambda: (None, len(sample_frames(video, args.rate, window_s=0.05)))),
            ("uvrsab sample_frames, window 0.1 s",
             lambda: (None, len(sample_frames(video, args.rate, window_s=0.1)))),
            ("uvrsab sample_frames, window 0, never seek",
             lambda: (None, len(sample_frames(video, args.rate, window_s=0.0, seek_min_gap_frames=None)))),
        ]
        base = None
        for label, fn in rows:
            wall, (_, n) = timed(fn, repeat=3)
            base = base or wall
            print(f"{label:48s} {wall:8.3f} {n:7d} {info.duration_s / wall:10.1f}   x{base / wall:.2f} vs baseline")

    print()
    print(f"{'telemetry sample':40s} {'format':>14s} {'rows':>7s} {'wall s':>8s} {'rows/s':>10s} {'MB/s':>7s}")
    samples = ["telemetry/px4/sample_log_small.ulg", "telemetry/px4/sample_px4_events.ulg",
               "telemetry/ardupilot/test.BIN", "telemetry/ardupilot/vtol.tlog", "telemetry/dji/mavic_mini.SRT",
               "telemetry/dji/p4_rtk.SRT", "telemetry/dji/mavic_2_style.SRT", "telemetry/dji/old_format.SRT",
               "telemetry/dji/air2s.srt", "brighton_beach/telemetry.csv", "brighton_beach"]
    for s in samples:
        p = DATA / s
        if not p.exists():
            print(f"{s:40s} (absent)")
            continue
        wall, table = timed(read_telemetry, p, repeat=3)
        size = sum(f.stat().st_size for f in p.iterdir()) if p.is_dir() else p.stat().st_size
        print(f"{s:40s} {table.format:>14s} {len(table):7d} {wall:8.4f} {len(table) / wall:10.0f} "
              f"{size / wall / 1e6:7.1f}")


if __name__ == "__main__":
    main()
