"""Time sync: on a synthetic flight with a known offset the optical-flow estimate is within one frame."""

from __future__ import annotations

import numpy as np
import pytest

from test_ingest_helpers import make_nadir_video, make_pan_video, write_tlog, yaw_profile_deg
from uvrsab_gcs.ingest.sync import choose_offset, estimate_offset, video_motion
from uvrsab_gcs.telemetry import TelemetryTable, read_telemetry

FPS = 30.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("sync")
    return {"tlog": write_tlog(d / "flight.tlog", duration_s=40.0),
            "late": make_pan_video(d / "late.mp4", 7.3, duration_s=14.0, fps=FPS),
            "early": make_pan_video(d / "early.mp4", -2.45, duration_s=14.0, fps=FPS)}


@pytest.mark.slow
@pytest.mark.parametrize("name, true_offset_s", [("late", 7.3), ("early", -2.45)])
def test_optical_flow_offset_within_one_frame(flight, name, true_offset_s):
    table = read_telemetry(flight["tlog"])
    res = estimate_offset(video_motion(flight[name], rate_hz=FPS), table)
    assert abs(res.offset_s - true_offset_s) < 1.0 / FPS
    assert res.confidence > 0.5
    assert res.details["log_signal"] in ("yaw_rate", "gimbal_yaw_rate")  # the gimbal turns with the vehicle


@pytest.mark.slow
def test_nadir_camera_offset_within_one_frame(flight, tmp_path):
    """Roof captures look straight down: yaw turns the image instead of sliding it."""
    video = make_nadir_video(tmp_path / "nadir.mp4", 4.7, duration_s=12.0, fps=FPS)
    res = estimate_offset(video_motion(video, rate_hz=FPS), read_telemetry(flight["tlog"]))
    assert abs(res.offset_s - 4.7) < 1.0 / FPS and res.confidence > 0.5
    assert res.details["video_signal"] == "image_rotation"
    assert res.details["log_signal"] in ("yaw_rate", "gimbal_yaw_rate")


@pytest.mark.slow
def test_unrelated_log_has_low_confidence(flight):
    table = read_telemetry(flight["tlog"])
    other = yaw_profile_deg(table.t_s, seed=11)  # another flight's headings, no speed signal
    cols = {c: table[c] for c in ("lat", "lon", "alt_rel_m")}
    cols["yaw_deg"] = other
    fake = TelemetryTable(table.t_s, cols, "tlog")
    res = estimate_offset(video_motion(flight["late"], rate_hz=10.0), fake)
    assert res.confidence < 0.3


def test_srt_and_user_offsets(flight):
    srt = TelemetryTable(np.arange(10.0), {"lat": np.full(10, 1.0), "lon": np.full(10, 2.0)}, "dji-srt",
                         time_base="video")
    assert choose_offset(flight["late"], srt).method == "srt"
    assert choose_offset(flight["late"], srt, user_offset_s=1.5).as_dict()["offset_s"] == 1.5
    # no attitude, no velocity and no UTC: nothing to sync on
    flat = TelemetryTable(np.arange(10.0), {"lat": np.full(10, 1.0), "lon": np.full(10, 2.0)}, "csv")
    res = choose_offset(flight["late"], flat, auto=False)
    assert (res.method, res.offset_s, res.confidence) == ("none", 0.0, 0.0)


def test_recording_flag_gives_the_offset(flight):
    t = np.arange(0, 20, 0.1)
    rec = ((t >= 3.2) & (t < 9.0)) | (t >= 14.5)
    table = TelemetryTable(t, {"lat": np.full(len(t), 1.0), "lon": np.full(len(t), 2.0),
                               "recording": rec.astype(float)}, "airdata-csv")
    res = choose_offset(flight["late"], table)
    assert res.method == "recording-flag" and res.offset_s == pytest.approx(3.2)
    assert res.details["recording_starts_s"] == pytest.approx([3.2, 14.5])


def test_container_creation_time_against_log_utc(flight, tmp_path):
    raw = bytearray(flight["late"].read_bytes())
    at = raw.find(b"mvhd")
    assert at > 0 and raw[at + 4] == 0  # version 0: 32-bit seconds since 1904
    video_start_unix = 1_700_000_123
    raw[at + 8:at + 12] = (video_start_unix + 2082844800).to_bytes(4, "big")
    stamped = tmp_path / "stamped.mp4"
    stamped.write_bytes(bytes(raw))
    t = np.arange(0, 30, 0.5)
    table = TelemetryTable(t, {"lat": np.full(len(t), 1.0), "lon": np.full(len(t), 2.0)}, "ulog",
                           utc_s=t + 1_700_000_100.0, utc_start_s=1_700_000_100.0)
    res = choose_offset(stamped, table, auto=False)
    assert res.method == "container" and res.offset_s == pytest.approx(23.0)
    assert res.confidence < 0.5  # camera clocks and time zones: a hint only



def periodic_yaw_deg(t):
    """Lawnmower-like: the same turns every 24 s, so a short clip fits several lags alike."""
    return 60.0 + 60.0 * np.sin(2 * np.pi * t / 24.0) + 20.0 * np.sin(2 * np.pi * t / 12.0)


@pytest.mark.slow
def test_periodic_flight_is_ambiguous_alone_and_resolved_near_the_container_time(tmp_path):
    true_offset = 41.3
    tlog = write_tlog(tmp_path / "periodic.tlog", duration_s=100.0, utc0_s=1_700_000_000.0, yaw_fn=periodic_yaw_deg)
    video = make_pan_video(tmp_path / "periodic.mp4", true_offset, duration_s=10.0, yaw_fn=periodic_yaw_deg)
    table = read_telemetry(tlog)
    alone = estimate_offset(video_motion(video, 10.0), table)
    assert alone.confidence < 0.3  # honest: several lags fit as well as the true one
    # the camera clock is 3 s off and in local time 5 h 30 min ahead of UTC
    raw = bytearray(video.read_bytes())
    at = raw.find(b"mvhd")
    stamp = int(1_700_000_000 + true_offset + 3.0 + 19800)
    raw[at + 8:at + 12] = (stamp + 2082844800).to_bytes(4, "big")
    video.write_bytes(bytes(raw))
    res = choose_offset(video, table, flow_rate_hz=10.0)
    assert res.method == "optical-flow near container time"
    assert abs(res.offset_s - true_offset) < 1.0 / FPS and res.confidence >= 0.3


def test_subtitle_clock_hint(flight, tmp_path):
    import datetime as dt

    from uvrsab_gcs.ingest.sync import sidecar_subtitle, subtitle_clock_offset

    # the log starts at 2023-11-14 22:13:20 UTC; the camera's local clock (UTC+5:30) reads
    # 2023-11-15 03:43:27.500 at video time 0
    log_start = dt.datetime(2023, 11, 14, 22, 13, 20, tzinfo=dt.timezone.utc).timestamp()
    t = np.arange(0, 30, 0.5)
    table = TelemetryTable(t, {"lat": np.full(len(t), 1.0), "lon": np.full(len(t), 2.0)}, "tlog",
                           utc_s=t + log_start, utc_start_s=log_start)
    video = tmp_path / "DJI_0001.MP4"
    video.write_bytes(flight["late"].read_bytes())
    srt = video.with_suffix(".SRT")
    srt.write_text("1\n00:00:00,000 --> 00:00:00,033\n<font size=\"28\">FrameCnt: 1\n2023-11-15 03:43:27.500\n"
                   "[latitude: 26.5] [longitude: 80.2] [rel_alt: 10.0 abs_alt: 130.0] </font>\n")
    assert sidecar_subtitle(video) == srt
    hint = subtitle_clock_offset(srt, table)
    # 7.5 s after the log start, plus the 5.5 h zone that a quarter-hour search takes out
    assert hint.offset_s == pytest.approx(7.5 + 19800.0)
    assert (hint.offset_s - 7.5) % 900 == pytest.approx(0.0)
