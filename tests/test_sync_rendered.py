"""Time sync on a rendered in-between flight (simlogs' renderer and log writer): the slow,
forward-camera flight down the gap whose fast row-end turns once biased the optical flow by
0.6 s. The truth is the renderer's own record of when the video started."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest

from test_ingest_helpers import make_pan_video, yaw_profile_deg
from uvrsab_gcs.ingest.sync import (MIN_CONFIDENCE, SUBTITLE_CLOCK_MS_UNCERTAINTY_S, choose_offset, estimate_offset,
                                    video_motion)
from uvrsab_gcs.telemetry import TelemetryTable, read_telemetry

FPS = 4.0
# within one frame, asserted as half of one: the old flow (turns read as still mid-way) was
# 0.25 s off on this very clip, 0.6 s on the whole demo flight
TOLERANCE_S = 0.5 / FPS
FRAMES = 136  # 34 s of video: both row-end turns (one turn alone fits either of them)
ONE_TURN_S = 20.0


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from simlogs.synthetic import FlightSettings, synthetic_flight

    out = tmp_path_factory.mktemp("sync_rendered") / "flight"
    synthetic_flight(None, "in-between", ["A", "B"], out,
                     FlightSettings(fps=FPS, width_px=320, height_px=180, max_frames=FRAMES))
    truth = json.loads((out / "frames_truth" / "poses.json").read_text())
    table = read_telemetry(out / "flight.tlog")
    log_start_unix = dt.datetime.fromisoformat(truth["log_start_utc"]).timestamp()
    true_offset = float(truth["video_start_true_s"]) - (float(table.utc_start_s) - log_start_unix)
    return {"dir": out, "table": table, "true_offset_s": true_offset,
            "motion": video_motion(out / "video.mp4", 10.0)}


@pytest.mark.slow
@pytest.mark.flight
def test_with_the_subtitle_clock_within_one_frame(rendered):
    d = rendered["dir"]
    res = choose_offset(d / "video.mp4", rendered["table"], subtitle=d / "flight.SRT", flow_rate_hz=10.0)
    assert abs(res.offset_s - rendered["true_offset_s"]) < TOLERANCE_S
    assert res.method.startswith("optical-flow") and res.confidence >= MIN_CONFIDENCE


@pytest.mark.slow
@pytest.mark.flight
def test_without_a_hint_within_one_frame(rendered):
    res = estimate_offset(rendered["motion"], rendered["table"])
    assert abs(res.offset_s - rendered["true_offset_s"]) < TOLERANCE_S
    assert res.confidence >= MIN_CONFIDENCE
    # the turns' sideways image motion against the yaw rate, with the physical sign
    assert res.details["video_signal"] == "image_dx" and res.details["peak_correlation"] > 0.9


@pytest.mark.slow
@pytest.mark.flight
def test_one_turn_alone_is_ambiguous_and_says_so(rendered):
    """With one turn in the clip, the two identical turns of the log fit alike: no hint, no
    confidence; the subtitle clock then picks the right one, to within a frame."""
    m = rendered["motion"]
    keep = m.t_s <= ONE_TURN_S
    short = type(m)(m.t_s[keep], m.dx_px_s[keep], m.dy_px_s[keep], m.rot_deg_s[keep], m.width_px)
    assert estimate_offset(short, rendered["table"]).confidence < MIN_CONFIDENCE
    d = rendered["dir"]
    res = choose_offset(d / "video.mp4", rendered["table"], subtitle=d / "flight.SRT", flow_rate_hz=10.0,
                        flow_max_s=ONE_TURN_S)
    assert abs(res.offset_s - rendered["true_offset_s"]) < TOLERANCE_S


@pytest.mark.slow
def test_weak_flow_cannot_move_a_trusted_clock(tmp_path):
    """A log from another flight: its yaw explains the video only by chance. The subtitle's
    millisecond clock says 3.25 s; whatever the flow finds, the offset stays within the
    clock's uncertainty."""
    t = np.arange(0.0, 40.0, 0.1)
    log_start = dt.datetime(2023, 11, 14, 22, 13, 20, tzinfo=dt.timezone.utc).timestamp()
    table = TelemetryTable(t, {"lat": np.full(len(t), 26.5), "lon": np.full(len(t), 80.2),
                               "yaw_deg": yaw_profile_deg(t, seed=11)}, "tlog",
                           utc_s=t + log_start, utc_start_s=log_start)
    video = make_pan_video(tmp_path / "DJI_0001.MP4", 7.3, duration_s=12.0, fps=10.0)
    # local time UTC+5:30, 3.25 s after the log's start
    (tmp_path / "DJI_0001.SRT").write_text(
        "1\n00:00:00,000 --> 00:00:00,100\n<font size=\"28\">FrameCnt: 1\n2023-11-15 03:43:23.250\n"
        "[latitude: 26.5] [longitude: 80.2] [rel_alt: 10.0 abs_alt: 130.0] </font>\n")
    res = choose_offset(video, table, flow_rate_hz=10.0)
    assert abs(res.offset_s - 3.25) <= SUBTITLE_CLOCK_MS_UNCERTAINTY_S + 1e-9
    assert res.details["clock_uncertainty_s"] == SUBTITLE_CLOCK_MS_UNCERTAINTY_S
