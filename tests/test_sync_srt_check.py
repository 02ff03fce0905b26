"""A DJI subtitle log is the video's own only if it covers the video (issue 26: a 57 s video with
a 246 s SRT of another flight was synced at +0.000 s, confidence 1.00)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from test_ingest_helpers import FLIGHT_LAT0, FLIGHT_LON0, make_pan_video, yaw_profile_deg
from uvrsab_gcs.ingest.sync import choose_offset
from uvrsab_gcs.telemetry import read_telemetry

FPS = 10.0
VIDEO_OFFSET_S = 6.4  # the pan video at video time t shows the heading yaw(t + 6.4)


def uvrsab(*args):
    return subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def write_srt(path, duration_s: float, rate_hz: float, shift_s: float = 0.0):
    """P4 RTK style subtitles, one per 1/rate_hz s: positions and the heading the video shows
    ``shift_s`` later (0: the video's own subtitles)."""
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    yaw = yaw_profile_deg(t + VIDEO_OFFSET_S + shift_s)
    blocks = []
    for k in range(n):
        a, b = t[k], t[k] + 1 / rate_hz
        tc = [f"{int(x // 3600):02d}:{int(x // 60 % 60):02d}:{int(x % 60):02d},{int(round(x % 1 * 1000)) % 1000:03d}"
              for x in (a, b)]
        blocks.append(f"{k + 1}\n{tc[0]} --> {tc[1]}\nF/2.8, SS 100, ISO 100, EV 0, "
                      f"GPS ({FLIGHT_LON0 + 1e-6 * k:.7f}, {FLIGHT_LAT0:.7f}, 15), D 10.00m, H 20.00m, "
                      f"H.S 0.00m/s, V.S 0.00m/s, F.PRY (0.0°, 0.0°, {yaw[k]:.2f}°), G.PRY (-30.0°, 0.0°, 0.0°)\n")
    path.write_text("\n".join(blocks))
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return make_pan_video(tmp_path_factory.mktemp("srt_check") / "clip.mp4", VIDEO_OFFSET_S, duration_s=12.0, fps=FPS)


def test_a_longer_subtitle_log_is_refused_and_forcing_it_says_so(video, tmp_path):
    srt = write_srt(tmp_path / "other_flight.SRT", 50.0, 1.0)
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--video", video, "--log", srt, "--out", out, "--fps", "1", "--blur-ratio", "0")
    assert res.returncode == 2, res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and str(srt) in err[0] and "50.0 s" in err[0] and "12.0 s" in err[0]
    assert "--force-sync" in err[0] and not out.exists()
    assert not list(tmp_path.glob(".ds.tmp-*"))
    res = uvrsab("ingest", "--video", video, "--log", srt, "--out", out, "--fps", "1", "--blur-ratio", "0",
                 "--force-sync")
    assert res.returncode == 0, res.stderr
    assert "confidence 0.00" in res.stdout and "not recorded with this video" in res.stdout
    assert "not recorded with this video" in res.stderr
    sync = json.loads((out / "sync.json").read_text())
    assert sync["confidence"] == 0.0 and "not recorded with this video" in sync["warning"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert "not recorded with this video" in manifest["capture"]["ingest"]["sync_warning"]


def test_the_videos_own_subtitles_pass_and_shifted_ones_are_flagged(video, tmp_path):
    own = choose_offset(video, read_telemetry(write_srt(tmp_path / "own.SRT", 12.0, FPS)), flow_rate_hz=FPS)
    assert own.method == "srt" and own.confidence == 1.0 and "warning" not in own.details
    assert abs(own.details["motion_check"]["offset_s"]) < 0.2
    shifted = choose_offset(video, read_telemetry(write_srt(tmp_path / "shift.SRT", 12.0, FPS, shift_s=3.0)),
                            flow_rate_hz=FPS)
    assert shifted.offset_s == 0.0 and shifted.confidence < 1.0
    assert "fits the subtitle log best at -3" in shifted.details["warning"]
