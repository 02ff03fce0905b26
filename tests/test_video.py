"""Frame sampling, blur rejection, undistortion and equalisation on synthetic OpenCV videos."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from test_ingest_helpers import make_pan_video
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.ingest.video import (mp4_creation_time_unix_s, prepare_frame, probe_video, reject_blurred,
                                     sample_frames, sharpness, undistort_maps)


@pytest.fixture(scope="module")
def pan_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "pan.mp4"
    # frames 57..63 (all within 0.1 s of t = 2 s) blurred, and frame 120 alone (t = 4 s)
    return make_pan_video(path, 0.0, duration_s=6.0, fps=30.0, blur_frames=tuple(range(57, 64)) + (120,))


def test_probe(pan_video):
    info = probe_video(pan_video)
    assert (info.width_px, info.height_px, info.frame_count) == (320, 240, 180)
    assert info.fps == pytest.approx(30.0)


def test_sample_count_and_timestamps(pan_video):
    frames = sample_frames(pan_video, rate_hz=1.0, window_s=0.0)
    # 180 frames at 30 fps: last at 5.967 s; targets 0..6 s have a frame within half a frame
    # interval except t = 6 s (0.033 s away > 0.0167 s)
    assert [f.target_s for f in frames] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert [f.index for f in frames] == [0, 30, 60, 90, 120, 150]
    assert [f.t_video_s for f in frames] == pytest.approx([i / 30.0 for i in (0, 30, 60, 90, 120, 150)], abs=1e-6)


def test_seeking_gives_the_same_frames_as_grabbing(pan_video):
    seek = sample_frames(pan_video, rate_hz=0.5, window_s=0.1, seek_min_gap_frames=4)
    walk = sample_frames(pan_video, rate_hz=0.5, window_s=0.1, seek_min_gap_frames=None)
    assert [f.index for f in seek] == [f.index for f in walk] and len(seek) == 4  # targets 0, 2, 4, 6 s
    assert all(np.array_equal(a.image, b.image) for a, b in zip(seek, walk))
    assert [f.t_video_s for f in seek] == [f.t_video_s for f in walk]


def test_ten_hz_sampling(pan_video):
    frames = sample_frames(pan_video, rate_hz=10.0, window_s=0.0)
    assert len(frames) == 60 and [f.index for f in frames[:4]] == [0, 3, 6, 9]


def test_window_picks_sharpest_and_blur_is_rejected(pan_video):
    frames = sample_frames(pan_video, rate_hz=1.0, window_s=0.1)
    by_target = {f.target_s: f for f in frames}
    # frame 120 is blurred but its neighbours are sharp: the window picks another frame near 4 s
    assert by_target[4.0].index != 120 and abs(by_target[4.0].index - 120) <= 3
    # every frame within 0.1 s of 2 s is blurred: that sample is picked but is much less sharp
    assert 57 <= by_target[2.0].index <= 63
    keep = reject_blurred([f.sharpness for f in frames], ratio=0.5)
    assert [f.target_s for f, k in zip(frames, keep) if not k] == [2.0]


def test_reject_blurred_relative_to_neighbours():
    keep = reject_blurred([100.0, 110.0, 30.0, 95.0, 105.0, 9.0, 10.0, 11.0])
    # 30 < 0.5 * median(100, 110, 95, 105) = 51.25; 9 < 0.5 * median(95, 105, 10, 11) = 26.5;
    # 10 and 11 sit among their like (medians 11 and 9.5), so they are kept
    assert keep.tolist() == [True, True, False, True, True, False, True, True]


def test_sharpness_drops_with_blur():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    assert sharpness(cv2.blur(img, (9, 9))) < 0.1 * sharpness(img)


def test_undistort_moves_a_distorted_dot_to_its_pinhole_position():
    cam = CAMERAS["sim_720p"]
    from dataclasses import replace

    cam = replace(cam, distortion=(-0.25, 0.08, 0.0, 0.0, 0.0))
    w, h = 640, 360
    K = cam.intrinsics("video", w, h)
    ideal = np.array([[520.0, 300.0]])
    ray = np.linalg.solve(K, np.array([ideal[0, 0], ideal[0, 1], 1.0]))
    distorted, _ = cv2.projectPoints(ray.reshape(1, 1, 3), np.zeros(3), np.zeros(3), K, np.asarray(cam.distortion))
    u, v = distorted.reshape(2)
    img = np.zeros((h, w, 3), np.uint8)
    cv2.circle(img, (int(round(u)), int(round(v))), 3, (255, 255, 255), -1)
    out = prepare_frame(img, undistort_maps(cam, w, h))
    ys, xs = np.nonzero(out[:, :, 0] > 60)
    assert abs(u - ideal[0, 0]) > 5  # the distortion really moves the dot
    assert xs.mean() == pytest.approx(ideal[0, 0], abs=1.0) and ys.mean() == pytest.approx(ideal[0, 1], abs=1.0)


def test_equalise_raises_contrast():
    rng = np.random.default_rng(1)
    img = (100 + rng.integers(0, 20, (200, 200, 3))).astype(np.uint8)
    out = prepare_frame(img, equalize=True)
    assert out.shape == img.shape
    assert cv2.cvtColor(out, cv2.COLOR_BGR2GRAY).std() > 2 * cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).std()


def test_resize_keeps_aspect():
    img = np.zeros((1080, 1920, 3), np.uint8)
    assert prepare_frame(img, max_width_px=960).shape == (540, 960, 3)


def test_not_a_video(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"this is no video" * 100)
    with pytest.raises(UserError):
        sample_frames(p, 1.0)
    with pytest.raises(UserError, match="not found"):
        probe_video(tmp_path / "missing.mp4")
    with pytest.raises(UserError, match="positive"):
        sample_frames(p, 0.0)


def test_mp4_creation_time(tmp_path):
    created_unix = 1_700_000_000
    mvhd_body = struct.pack(">B3xII", 0, created_unix + 2082844800, 0) + b"\0" * 88
    mvhd = struct.pack(">I4s", 8 + len(mvhd_body), b"mvhd") + mvhd_body
    moov = struct.pack(">I4s", 8 + len(mvhd), b"moov") + mvhd
    ftyp = struct.pack(">I4s", 16, b"ftyp") + b"isom\0\0\0\0"
    p = tmp_path / "stamped.mp4"
    p.write_bytes(ftyp + moov)
    assert mp4_creation_time_unix_s(p) == created_unix
    p.write_bytes(ftyp)
    assert mp4_creation_time_unix_s(p) is None


def test_mp4_creation_time_found_after_a_large_mdat(tmp_path):
    """Cameras write ``moov`` after ``mdat``: a 200 MiB ``mdat`` (sparse, 64-bit size) and ``moov``
    at the end, with a version-1 (64-bit times) ``mvhd``."""
    created_unix = 1_655_827_581  # 2022-06-21 16:06:21 UTC
    mvhd_body = struct.pack(">B3xQQ", 1, created_unix + 2082844800, 0) + b"\0" * 88
    mvhd = struct.pack(">I4s", 8 + len(mvhd_body), b"mvhd") + mvhd_body
    moov = struct.pack(">I4s", 8 + len(mvhd), b"moov") + mvhd
    ftyp = struct.pack(">I4s", 16, b"ftyp") + b"isom\0\0\0\0"
    mdat_size = 200 << 20
    p = tmp_path / "long.mp4"
    with open(p, "wb") as fh:
        fh.write(ftyp + struct.pack(">I4sQ", 1, b"mdat", mdat_size))
        fh.seek(len(ftyp) + mdat_size)  # a hole: the file is sparse on disk
        fh.write(moov)
    assert p.stat().st_size > 64 << 20
    assert mp4_creation_time_unix_s(p) == created_unix
    with open(p, "r+b") as fh:  # a file cut inside mdat: no moov, no time, no error
        fh.truncate(len(ftyp) + (100 << 20))
    assert mp4_creation_time_unix_s(p) is None
