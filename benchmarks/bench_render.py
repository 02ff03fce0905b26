"""Render speed and features per frame of synthetic flights, baseline against the project.

For each capture mode it plans and flies the demo site's mission, takes ``--frames`` poses
spread over the recording, and renders them at ``--resolution`` (default 1280x720) with
textures and shading:

* baseline: the renderer's pure numpy path (``backend="numpy"``),
* project: the compiled kernel (``backend="numba"``), without and with sun shadows.

It prints frames per second for each (and CPU seconds per frame, which other processes on
shared CPUs disturb less than the wall clock), and SIFT and ORB keypoints per rendered frame in each
mode (OpenCV defaults; ORB with nfeatures=5000). Run: ``.venv/bin/python benchmarks/bench_render.py``.

``--noise-profiles`` times instead a small synthetic flight (``synthetic_flight``: plan, fly, render,
write) with ``--noise default`` against the same flight with ``--noise field`` (true camera,
rolling shutter, motion blur, codec at a consumer bitrate, wind...), in the same run, warm, and
prints each one's seconds, their ratio, and the video's bitrate and PSNR against the rendered
frames (how much the codec took).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from missions.plan import plan_mission  # noqa: E402
from simlogs.demo_site import demo_site_geojson  # noqa: E402
from simlogs.kinematics import fly_waypoints  # noqa: E402
from simlogs.noise import DEFAULT_NOISE  # noqa: E402
from simlogs.render import Renderer  # noqa: E402
from simlogs.synthetic import camera_poses, frame_times_s  # noqa: E402
from simlogs.world import world_from_geojson  # noqa: E402
from uvrsab_gcs.camera import load_camera  # noqa: E402

MODES = [("roof", ["C"]), ("frontal", ["A", "B"]), ("in-between", ["A", "B"])]


def _fps(renderer: Renderer, poses) -> tuple[float, float]:
    """(frames per wall-clock second, CPU seconds per frame over all threads)."""
    renderer.render(poses[0], DEFAULT_NOISE, np.random.default_rng(0))  # warm up (compile, caches)
    t0, c0 = time.perf_counter(), time.process_time()
    for k, p in enumerate(poses):
        renderer.render(p, DEFAULT_NOISE, np.random.default_rng(k))
    return len(poses) / (time.perf_counter() - t0), (time.process_time() - c0) / len(poses)


def noise_profiles(width: int, height: int, frames: int, repeats: int = 2) -> None:
    """Seconds of one small flight with default noise and with field noise, same settings."""
    import json
    import tempfile

    from simlogs.synthetic import FlightSettings, synthetic_flight

    settings = dict(fps=10.0, width_px=width, height_px=height, seed=1, max_frames=frames)
    print(f"noise profiles: demo site in-between A/B, {width}x{height}, {frames} frames at 10 fps, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    with tempfile.TemporaryDirectory() as tmp:
        synthetic_flight(None, "in-between", ["A", "B"], Path(tmp) / "warm", FlightSettings(**settings), "field")
        best, info = {}, {}
        for r in range(repeats):
            for name in ("default", "field"):
                out = Path(tmp) / f"{name}{r}"
                t0 = time.perf_counter()
                synthetic_flight(None, "in-between", ["A", "B"], out, FlightSettings(**settings), name)
                best[name] = min(best.get(name, math.inf), time.perf_counter() - t0)
                if r == 0:
                    enc = json.loads((out / "truth.json").read_text())["video_encoding"]
                    info[name] = (enc["file_bitrate_bps"], _video_psnr(out / "video.mp4", name, settings))
    print(f"  {'profile':<9}{'seconds':>9}{'per frame':>11}{'video kbit/s':>14}{'PSNR dB':>9}")
    for name in ("default", "field"):
        print(f"  {name:<9}{best[name]:>9.2f}{best[name] / frames:>11.3f}{info[name][0] / 1000:>14.0f}"
              f"{info[name][1]:>9.1f}")
    print(f"  field / default: {best['field'] / best['default']:.2f}x (best of {repeats})")


def _video_psnr(video: Path, name: str, settings: dict) -> float:
    """PSNR of the decoded video against the frames as rendered before the codec (the same
    seeded flight rendered again, its frames kept instead of encoded)."""
    cap = cv2.VideoCapture(str(video))
    decoded = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        decoded.append(img)
    ref = _frames_before_the_codec(name, settings)
    return float(np.mean([cv2.PSNR(a, b) for a, b in zip(decoded, ref)]))


def _frames_before_the_codec(name: str, settings: dict) -> list:
    import tempfile

    from simlogs import synthetic as syn

    frames = []
    writer = cv2.VideoWriter

    class Keep:  # stands in for the video writer: keeps the frames render_video would encode
        def __init__(self, path, *args):
            Path(path).touch()

        def isOpened(self):
            return True

        def write(self, img):
            frames.append(img.copy())

        def release(self):
            pass

    cv2.VideoWriter = Keep
    try:
        with tempfile.TemporaryDirectory() as tmp:
            syn.synthetic_flight(None, "in-between", ["A", "B"], Path(tmp) / "f", syn.FlightSettings(**settings), name)
    finally:
        cv2.VideoWriter = writer
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="1280x720")
    ap.add_argument("--frames", type=int, default=10, help="frames timed per mode and renderer")
    ap.add_argument("--noise-profiles", action="store_true",
                    help="time a small flight with default noise against the same flight with field noise")
    args = ap.parse_args()
    width, height = (int(x) for x in args.resolution.split("x"))
    if args.noise_profiles:
        noise_profiles(width, height, args.frames)
        return
    world = world_from_geojson(demo_site_geojson())
    camera = load_camera("sim_720p").with_video(width, height)
    print(f"uvrsab render benchmark: {width}x{height}, {args.frames} frames per mode, {os.cpu_count()} CPUs, "
          f"{world.triangle_count()} triangles, load average {os.getloadavg()[0]:.2f} at start")
    renderers = {
        "baseline numpy": Renderer(world, camera, width, height, shadows=False, backend="numpy"),
        "project kernel": Renderer(world, camera, width, height, shadows=False, backend="numba"),
        "project kernel + shadows": Renderer(world, camera, width, height, shadows=True, backend="numba"),
    }
    sift, orb = cv2.SIFT_create(), cv2.ORB_create(nfeatures=5000)
    rows = []
    for mode, buildings in MODES:
        traj = fly_waypoints(plan_mission(world.site, mode, buildings, camera))
        times = frame_times_s(traj, 1.0)
        # golden-ratio spacing: evenly spread frames would all land at the same phase of a lawnmower lane
        pick = np.sort(times[(np.arange(args.frames) * 0.6180339887 * len(times) + 0.5 * len(times)).astype(int)
                             % len(times)])
        poses = camera_poses(traj, pick)
        fps = {name: _fps(r, poses) for name, r in renderers.items()}
        feats = []
        for k, p in enumerate(poses):
            gray = cv2.cvtColor(renderers["project kernel + shadows"].render(
                p, DEFAULT_NOISE, np.random.default_rng(k)).rgb, cv2.COLOR_RGB2GRAY)
            feats.append((len(sift.detect(gray, None)), len(orb.detect(gray, None))))
        f = np.array(feats)
        rows.append((mode, fps, f[:, 0], f[:, 1]))
    names = list(renderers)
    print(f"load average {os.getloadavg()[0]:.2f} at the end (other processes share the CPUs: compare columns, "
          "not runs)")
    print("frames per second (wall clock) / CPU seconds per frame (all threads):")
    print(f"  {'mode':<11}" + "".join(f"{n:>27}" for n in names))
    for mode, fps, _, _ in rows:
        print(f"  {mode:<11}" + "".join(f"{f'{fps[n][0]:.2f} / {fps[n][1]:.3f}':>27}" for n in names))
    print("keypoints per rendered frame (with shadows and default noise):")
    print(f"  {'mode':<11}{'SIFT mean':>10}{'SIFT min':>10}{'SIFT max':>10}{'ORB mean':>10}")
    for mode, _, s, o in rows:
        print(f"  {mode:<11}{s.mean():>10.0f}{s.min():>10}{s.max():>10}{o.mean():>10.0f}")


if __name__ == "__main__":
    main()
