"""``uvrsab ingest`` end to end: synthetic video + .tlog with a known offset, the Brighton photos,
and bad inputs that must leave nothing behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_ingest_helpers import (ALT_REL_M, GIMBAL_PITCH_DEG, GIMBAL_YAW_REL_DEG, flight_truth, make_pan_video,
                                 write_tlog)
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.telemetry import TelemetryTable

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TRUE_OFFSET_S = 6.4
FPS = 30.0


def uvrsab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from simlogs.demo_site import write_demo_site

    d = tmp_path_factory.mktemp("ingest_in")
    # every frame within 0.1 s of video time 5 s is blurred
    video = make_pan_video(d / "flight.mp4", TRUE_OFFSET_S, duration_s=12.0, fps=FPS,
                           blur_frames=tuple(range(147, 154)))
    return {"video": video, "tlog": write_tlog(d / "flight.tlog", duration_s=30.0),
            "site": write_demo_site(d / "site.geojson"), "dir": d}


@pytest.fixture(scope="module")
def dataset(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("ingest_out") / "ds"
    res = uvrsab("ingest", "--video", inputs["video"], "--log", inputs["tlog"], "--mode", "in-between",
                 "--site", inputs["site"], "--building", "A", "--building", "B", "--camera", "sim_720p",
                 "--fps", "1", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    return out, json.loads(res.stdout)


@pytest.mark.slow
def test_video_ingest_sync_and_poses(dataset, inputs):
    out, summary = dataset
    ds = FlightDataset(out)
    sync = ds.read_json("sync.json")
    assert sync["method"] == "optical-flow" and abs(sync["offset_s"] - TRUE_OFFSET_S) < 1 / FPS
    frames = ds.read_json("frames.json")["frames"]
    # 12 s at 30 fps, 1 Hz: targets 0..12 s (the last frame, 11.967 s, is within 0.1 s of 12)
    assert [f["target_s"] for f in frames] == [float(k) for k in range(13)]
    rejected = [f["target_s"] for f in frames if not f["kept"]]
    assert rejected == [5.0] and summary["frames_kept"] == 12
    kept = [f for f in frames if f["kept"]]
    assert all((out / f["file"]).is_file() for f in kept)
    assert sorted(p.name for p in (out / "frames").iterdir()) == sorted(Path(f["file"]).name for f in kept)
    from uvrsab_gcs.site import load_site

    frame = load_site(inputs["site"]).frame
    poses = ds.read_json("poses.json")
    assert poses["frame"] == frame.as_dict()  # the SITE's ENU frame
    p = poses["poses"]
    assert len(p) == 12 and all(q["has_position"] for q in p)
    t_log = np.array([q["t_video_s"] for q in p]) + TRUE_OFFSET_S
    truth = flight_truth(t_log)
    e_true, n_true, _ = frame.to_enu(truth["lat"], truth["lon"], truth["alt_amsl_m"])
    np.testing.assert_allclose([q["east_m"] for q in p], e_true, atol=0.08)
    np.testing.assert_allclose([q["north_m"] for q in p], n_true, atol=0.08)
    np.testing.assert_allclose([q["up_m"] for q in p], ALT_REL_M, atol=1e-6)
    yaw_err = (np.array([q["yaw_deg"] for q in p]) - truth["yaw_deg"] + 180) % 360 - 180
    assert np.abs(yaw_err).max() < 1.5  # 40 deg/s at most, sync error well under a frame
    # the gimbal logs its yaw relative to the vehicle: the pose carries it in the earth frame
    np.testing.assert_allclose([q["gimbal_pitch_deg"] for q in p], GIMBAL_PITCH_DEG, atol=1e-3)
    g_err = (np.array([q["gimbal_yaw_deg"] for q in p]) - truth["yaw_deg"] - GIMBAL_YAW_REL_DEG + 180) % 360 - 180
    assert np.abs(g_err).max() < 1.5


@pytest.mark.slow
def test_video_ingest_camera_capture_and_table(dataset, inputs):
    out, _ = dataset
    ds = FlightDataset(out)
    cam = ds.read_json("camera.json")
    assert (cam["frame_width_px"], cam["frame_height_px"]) == (320, 240)
    f_px = 4.49 / 6.17 * 320
    assert cam["K"][0][0] == pytest.approx(f_px) and cam["K"][0][2] == 160 and cam["K"][1][2] == 120
    cap = ds.capture
    assert cap["mode"] == "in-between" and cap["buildings"] == ["A", "B"] and cap["mission"] is None
    assert {f["properties"]["name"] for f in cap["site"]["features"]} >= {"A", "B", "C"}
    assert cap["sources"]["log_format"] == "tlog" and cap["camera"]["name"] == "sim_720p"
    table = TelemetryTable.from_arrays(ds.read_arrays("telemetry.npz"))
    # 30 s at 25 Hz; every message of a tick shares its stamp, so the union axis has 750 rows
    assert table.format == "tlog" and len(table) == 750
    for name in ("frames", "frames.json", "poses.json", "camera.json", "sync.json", "telemetry.npz"):
        assert ds.has(name), name


@pytest.mark.slow
def test_user_offset_and_mission(inputs, tmp_path):
    from missions.model import Mission, Waypoint, save_mission
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.camera import CAMERAS

    mission = Mission(mode="roof", waypoints=[Waypoint(26.5124, 80.2330, 30.0, 0.0, 10.0, 30.0)],
                      buildings=["C"], site=demo_site_geojson(),
                      camera={**CAMERAS["mini_2"].as_dict(), "planner_note": "fields ingest does not know"},
                      home={"lat": 26.5123, "lon": 80.2329, "alt_amsl_m": 127.5, "east_m": 0.0, "north_m": 0.0,
                            "up_m": 1.5})
    save_mission(mission, tmp_path / "mission.json")
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--video", inputs["video"], "--log", inputs["tlog"], "--offset-s", "2.0",
                 "--fps", "2", "--mission", tmp_path / "mission.json", "--out", out)
    assert res.returncode == 0, res.stderr
    ds = FlightDataset(out)
    assert ds.read_json("sync.json") == {"offset_s": 2.0, "method": "user", "confidence": 1.0}
    assert ds.capture["mode"] == "roof" and ds.capture["buildings"] == ["C"]
    assert ds.capture["site"] == json.loads((tmp_path / "mission.json").read_text())["site"]
    assert ds.capture["mission"]["home"]["up_m"] == 1.5
    cam = ds.read_json("camera.json")  # the mission's camera, recording this video's size
    assert cam["name"] == "mini_2" and (cam["video_width_px"], cam["frame_width_px"]) == (320, 320)
    assert cam["K"][0][0] == pytest.approx(4.49 / 6.17 * 320)
    poses = ds.read_json("poses.json")["poses"]
    # 2 Hz: targets 0, 0.5, 1 s ...; each frame is the sharpest within 0.1 s of its target
    frames = ds.read_json("frames.json")["frames"]
    assert [f["target_s"] for f in frames[:3]] == [0.0, 0.5, 1.0] and len(frames) == 25
    assert all(abs(f["t_video_s"] - f["target_s"]) <= 0.1 + 1e-6 for f in frames)
    assert [q["t_s"] for q in poses] == pytest.approx([q["t_video_s"] + 2.0 for q in poses])
    truth = flight_truth(np.array([q["t_s"] for q in poses]))
    np.testing.assert_allclose([q["up_m"] for q in poses], ALT_REL_M + 1.5, atol=1e-6)  # home 1.5 m up
    np.testing.assert_allclose([q["lat"] for q in poses], truth["lat"], atol=2e-7)


@pytest.mark.slow
def test_bad_inputs_leave_nothing(inputs, tmp_path):
    out = tmp_path / "ds"
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 1000)
    cases = [
        ("--video", inputs["video"], "--log", junk),
        ("--video", inputs["video"], "--log", tmp_path / "missing.ulg"),
        ("--video", tmp_path / "missing.mp4", "--log", inputs["tlog"]),
        ("--video", inputs["video"], "--log", inputs["tlog"], "--mode", "sideways"),
        ("--video", inputs["video"], "--log", inputs["tlog"], "--mode", "roof", "--site", inputs["site"],
         "--building", "Z"),
        ("--video", inputs["video"], "--log", inputs["tlog"], "--offset-s", "500"),  # no overlap at all
        ("--video", inputs["video"]),
    ]
    for args in cases:
        res = uvrsab("ingest", *args, "--out", out)
        assert res.returncode == 2, (args, res.stderr)
        assert "Traceback" not in res.stderr and res.stderr.count("\n") == 1, res.stderr
        assert not out.exists(), args
        assert not any(p.name.startswith(".ds") for p in tmp_path.iterdir()), args
    stale = tmp_path / ".ds.tmp-deadbeef"  # what a killed ingest leaves beside --out
    stale.mkdir()
    res = uvrsab("ingest", "--video", inputs["video"], "--log", inputs["tlog"], "--offset-s", "7", "--fps", "0.5",
                 "--out", out)
    assert res.returncode == 0, res.stderr
    # 0.5 Hz over 12 s: targets 0, 2, ... 12 s (the last frame, 11.967 s, is within 0.05 s of 12)
    assert not stale.exists() and len(FlightDataset(out).read_json("poses.json")["poses"]) == 7
    import shutil

    shutil.rmtree(out)
    out.mkdir()
    (out / "keep.txt").write_text("x")
    res = uvrsab("ingest", "--video", inputs["video"], "--log", inputs["tlog"], "--out", out)
    assert res.returncode == 2 and "not an empty folder" in res.stderr
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.slow
def test_default_rate_follows_the_mode(inputs, tmp_path):
    # in the gap the walls sweep fast through the image: 3 frames/s by default (SfM needs the overlap)
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--video", inputs["video"], "--log", inputs["tlog"], "--offset-s", "7",
                 "--mode", "in-between", "--out", out)
    assert res.returncode == 0, res.stderr
    frames = FlightDataset(out).read_json("frames.json")
    assert frames["sample_rate_hz"] == 3.0
    assert [f["target_s"] for f in frames["frames"][:4]] == pytest.approx([0.0, 1 / 3, 2 / 3, 1.0])


@pytest.fixture
def brighton() -> Path:
    """The brighton_beach photo folder of the shared data (skip when it is absent)."""
    folder = DATA / "brighton_beach"
    if not folder.exists():
        pytest.skip("brighton_beach is absent (../shared/data not mounted)")
    return folder


@pytest.mark.realdata
def test_photo_ingest_brighton(tmp_path, brighton):
    folder = brighton
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--photos", folder, "--mode", "roof", "--out", out, "--json")
    assert res.returncode == 0, res.stderr
    ds = FlightDataset(out)
    poses = ds.read_json("poses.json")["poses"]
    assert len(poses) == 18
    assert all(abs(p["alt_rel_m"] - 40.0) < 0.5 and abs(p["up_m"] - p["alt_rel_m"]) < 1e-9 for p in poses)
    # no site: the ENU frame sits at the first photo, and the photos span about 100 m by 100 m
    e = np.array([p["east_m"] for p in poses])
    n = np.array([p["north_m"] for p in poses])
    assert e[0] == pytest.approx(0.0, abs=1e-6) and n[0] == pytest.approx(0.0, abs=1e-6)
    from uvrsab_gcs.geo import haversine_m

    d_true = haversine_m(poses[0]["lat"], poses[0]["lon"], poses[5]["lat"], poses[5]["lon"])
    assert np.hypot(e[5], n[5]) == pytest.approx(d_true, rel=2e-3)
    assert all(p["gimbal_pitch_deg"] == pytest.approx(-90, abs=0.2) for p in poses)
    cam = ds.read_json("camera.json")
    assert cam["name"] == "phantom3_fc300s" and (cam["frame_width_px"], cam["frame_height_px"]) == (2000, 1125)
    assert cam["K"][0][0] == pytest.approx(3.61 / 6.17 * 2000)
    assert (out / "frames" / "DJI_0018.JPG").read_bytes() == (folder / "DJI_0018.JPG").read_bytes()
    # the same poses from the documented CSV
    out2 = tmp_path / "ds2"
    res = uvrsab("ingest", "--photos", folder, "--telemetry", folder / "telemetry.csv", "--out", out2)
    assert res.returncode == 0, res.stderr
    poses2 = FlightDataset(out2).read_json("poses.json")["poses"]
    assert [p["file"] for p in poses2] == [p["file"] for p in poses]
    np.testing.assert_allclose([p["lat"] for p in poses2], [p["lat"] for p in poses], atol=1e-7)


@pytest.mark.realdata
def test_photo_ingest_reencodes_when_asked(tmp_path, brighton):
    folder = brighton
    import shutil

    src = tmp_path / "photos"
    src.mkdir()
    for p in sorted(folder.glob("*.JPG"))[:3]:
        shutil.copyfile(p, src / p.name)
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--photos", src, "--equalize", "--max-width", "800", "--camera", "phantom3_fc300s",
                 "--out", out)
    assert res.returncode == 0, res.stderr
    ds = FlightDataset(out)
    cam = ds.read_json("camera.json")
    assert (cam["frame_width_px"], cam["frame_height_px"], cam["equalized"]) == (800, 450, True)
    assert cam["K"][0][0] == pytest.approx(3.61 / 6.17 * 800) and cam["K"][1][2] == pytest.approx(225)
    import cv2

    img = cv2.imread(str(ds.path("frames") / "DJI_0018.jpg"))
    assert img.shape == (450, 800, 3)
    assert len(ds.read_json("poses.json")["poses"]) == 3


@pytest.mark.slow
def test_video_with_its_srt(inputs, tmp_path):
    """A DJI-style subtitle file written for the synthetic video: its times are the video's."""
    truth = flight_truth(np.arange(0, 13) + 0.0)
    blocks = []
    for k in range(13):
        blocks.append(f"{k + 1}\n00:00:{k:02d},000 --> 00:00:{k + 1:02d},000\n"
                      f"F/2.8, SS 100, ISO 100, EV 0, GPS ({truth['lon'][k]:.7f}, {truth['lat'][k]:.7f}, 15), "
                      f"D 10.00m, H {ALT_REL_M:.2f}m, H.S 2.00m/s, V.S 0.00m/s \n")
    srt = tmp_path / "flight.SRT"
    srt.write_text("\n".join(blocks))
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--video", inputs["video"], "--log", srt, "--out", out, "--blur-ratio", "0", "--fps", "1")
    assert res.returncode == 0, res.stderr
    ds = FlightDataset(out)
    assert ds.read_json("sync.json")["method"] == "srt"
    poses = ds.read_json("poses.json")["poses"]
    assert len(poses) == 13
    np.testing.assert_allclose([p["lat"] for p in poses], truth["lat"], atol=1e-7)
