"""Synthetic flights: the CLI end to end, telemetry written and read back, noise, determinism."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math

import numpy as np
import pytest

from simlogs.demo_site import write_demo_site
from simlogs.kinematics import Trajectory
from simlogs.noise import DEFAULT_NOISE, NO_NOISE, load_noise, random_walk
from simlogs.synthetic import (LOG_START_UTC, camera_poses, frame_times_s, noisy_telemetry, recording_interval_s,
                               srt_text, write_tlog)
from uvrsab_gcs.cli import main
from uvrsab_gcs.geo import LocalFrame

FRAME = LocalFrame(26.5123, 80.2329, 126.0)


def _line_trajectory(duration_s=60.0, dt_s=0.05):
    """Straight flight east at 2 m/s, 20 m up, heading east, gimbal -30, with a video window."""
    t = np.arange(0.0, duration_s + 1e-9, dt_s)
    n = len(t)
    return Trajectory(t_s=t, east_m=2.0 * t - 50.0, north_m=np.full(n, 5.0), up_m=np.full(n, 20.0),
                      yaw_deg=np.full(n, 90.0), pitch_deg=np.full(n, -3.0), roll_deg=np.zeros(n),
                      gimbal_pitch_deg=np.full(n, -30.0), gimbal_yaw_deg=np.zeros(n), speed_m_s=np.full(n, 2.0),
                      events=[(5.0, "video_start", 1), (45.0, "video_stop", 4), (10.0, "photo", 2)])


def _read_tlog(path):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    out = {}
    while True:
        m = conn.recv_match()
        if m is None:
            break
        out.setdefault(m.get_type(), []).append((m._timestamp, m))
    return out


def test_tlog_round_trip_positions_and_offset(tmp_path):
    traj = _line_trajectory()
    tel = noisy_telemetry(traj, NO_NOISE, np.random.default_rng(0))
    home = {"east_m": -50.0, "north_m": 5.0, "up_m": 0.0}
    offset_s = 0.5
    write_tlog(tmp_path / "f.tlog", traj, tel, FRAME, home, (5.0 + offset_s, 45.0 + offset_s), [10.0])
    msgs = _read_tlog(tmp_path / "f.tlog")
    epoch = LOG_START_UTC.timestamp()
    gpi = msgs["GLOBAL_POSITION_INT"]
    assert len(gpi) == pytest.approx(60 * 10 + 1, abs=1)  # 10 Hz
    t = np.array([ts for ts, _ in gpi]) - epoch
    lat = np.array([m.lat for _, m in gpi]) * 1e-7
    lon = np.array([m.lon for _, m in gpi]) * 1e-7
    e, n, _ = FRAME.to_enu(lat, lon, FRAME.alt0_m)
    # positions read back are the ones put in (to the 1e-7 degree resolution: about 1 cm)
    assert np.abs(e - (2.0 * t - 50.0)).max() < 0.02 and np.abs(n - 5.0).max() < 0.02
    assert np.abs(np.array([m.relative_alt for _, m in gpi]) / 1000.0 - 20.0).max() < 1e-3
    assert np.array([m.hdg for _, m in gpi]) == pytest.approx(9000, abs=1)
    att = msgs["ATTITUDE"]
    assert np.degrees([m.yaw for _, m in att]) == pytest.approx(90.0, abs=1e-3)
    mo = msgs["MOUNT_ORIENTATION"]
    assert [m.pitch for _, m in mo] == pytest.approx([-30.0] * len(mo), abs=1e-4)
    assert [m.yaw_absolute for _, m in mo] == pytest.approx([90.0] * len(mo), abs=1e-4)
    # the log says the video started offset_s after it truly did (the truth is 5.0 s)
    rec = [(ts - epoch, m) for ts, m in msgs["CAMERA_CAPTURE_STATUS"] if m.video_status == 1]
    assert min(ts for ts, _ in rec) == pytest.approx(5.0 + offset_s, abs=1e-3)
    assert len(msgs["GPS_RAW_INT"]) == pytest.approx(60 * 5 + 1, abs=1)  # 5 Hz
    assert [m.vel for _, m in msgs["GPS_RAW_INT"][2:-2]] == pytest.approx([200] * (len(msgs["GPS_RAW_INT"]) - 4), abs=1)
    assert [m.cog for _, m in msgs["GPS_RAW_INT"][2:-2]] == pytest.approx([9000] * (len(msgs["GPS_RAW_INT"]) - 4), abs=1)
    cap = msgs["CAMERA_IMAGE_CAPTURED"]
    assert len(cap) == 1 and cap[0][0] - epoch == pytest.approx(10.0, abs=1e-3)
    # the project's own reader agrees
    from uvrsab_gcs.telemetry.tlog import read_tlog

    table = read_tlog(tmp_path / "f.tlog")
    assert table.has_position


def test_default_noise_has_the_documented_statistics():
    rng = np.random.default_rng(1)
    traj = _line_trajectory(duration_s=300.0, dt_s=0.1)
    errs_h, errs_v, bias_end = [], [], []
    for _ in range(40):
        tel = noisy_telemetry(traj, DEFAULT_NOISE, rng)
        truth_e = 2.0 * tel.gps_t_s - 50.0
        err = tel.gps_enu_m - np.column_stack([truth_e, np.full(len(truth_e), 5.0), np.full(len(truth_e), 20.0)])
        white = np.diff(err, axis=0) / math.sqrt(2)  # the walk adds little over 0.2 s
        errs_h.append(white[:, :2].std())
        errs_v.append(white[:, 2].std())
        bias_end.append(np.hypot(*err[-50:, :2].mean(axis=0)))
        assert len(tel.gps_t_s) == pytest.approx(300 * 5 + 1, abs=1)
        assert len(tel.baro_t_s) >= 300 * 10
    assert np.mean(errs_h) == pytest.approx(0.3, rel=0.05)
    assert np.mean(errs_v) == pytest.approx(0.5, rel=0.05)
    # random-walk bias: RMS horizontal magnitude about 1 m after 5 minutes
    assert math.sqrt(np.mean(np.square(bias_end))) == pytest.approx(1.0, rel=0.3)
    walk = random_walk(np.random.default_rng(2), np.arange(0, 300.01, 0.2), 1.0, dims=2)
    assert walk.shape == (1501, 2) and walk[0] == pytest.approx([0.0, 0.0], abs=0.05)


def test_noise_file(tmp_path):
    p = tmp_path / "noise.json"
    p.write_text(json.dumps({"gps_horizontal_sigma_m": 1.5, "time_offset_s": 0.0}))
    m = load_noise(p)
    assert m.gps_horizontal_sigma_m == 1.5 and m.time_offset_s == 0.0 and m.yaw_sigma_deg == 1.0
    assert load_noise("none").gps_vertical_sigma_m == 0.0 and load_noise("none").time_offset_s == 0.0
    p.write_text(json.dumps({"gps_sigma": 1.0}))
    from uvrsab_gcs.errors import UserError

    with pytest.raises(UserError, match="unknown noise terms: gps_sigma"):
        load_noise(p)


def test_srt_is_read_back_with_the_positions(tmp_path):
    from uvrsab_gcs.telemetry.srt import parse_srt_text

    traj = _line_trajectory()
    tel = noisy_telemetry(traj, NO_NOISE, np.random.default_rng(0))
    times = frame_times_s(traj, 10.0)
    assert times[0] == 5.0 and len(times) == 401
    text = srt_text(times, 10.0, tel, FRAME, {"up_m": 0.0})
    table = parse_srt_text(text, "x.SRT")
    cols = table.columns
    assert len(table.t_s) == 401 and table.t_s[1] == pytest.approx(0.1)
    e, n, _ = FRAME.to_enu(cols["lat"], cols["lon"], FRAME.alt0_m)
    # the SRT holds the latest 5 Hz fix: up to 0.2 s (0.4 m at 2 m/s) behind, never ahead
    lag_m = (2.0 * times - 50.0) - e
    assert lag_m.min() > -0.15 and lag_m.max() < 0.4 + 0.15
    assert cols["alt_rel_m"] == pytest.approx(20.0, abs=1e-3)
    assert cols["gimbal_pitch_deg"] == pytest.approx(-30.0, abs=0.05)


def test_camera_poses_follow_the_trajectory():
    traj = _line_trajectory()
    t0, t1 = recording_interval_s(traj)
    assert (t0, t1) == (5.0, 45.0)
    poses = camera_poses(traj, np.array([5.0, 10.25]))
    assert poses[1].east_m == pytest.approx(2.0 * 10.25 - 50.0)
    assert poses[1].yaw_deg == pytest.approx(90.0) and poses[1].pitch_deg == pytest.approx(-30.0)


def cv2_imread_gray(path):
    import cv2

    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def _md5(path):
    return hashlib.md5(path.read_bytes()).hexdigest()


@pytest.mark.slow
@pytest.mark.flight
def test_sim_flight_in_between_end_to_end(tmp_path, capsys):
    site = write_demo_site(tmp_path / "demo.geojson")
    args = ["sim", "flight", "--site", str(site), "--mode", "in-between", "-b", "A", "-b", "B",
            "--resolution", "160x90", "--fps", "5", "--max-frames", "6", "--labels", "--depth", "--seed", "4"]
    assert main(args + ["--out", str(tmp_path / "one"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    one = tmp_path / "one"
    for name in ("video.mp4", "flight.tlog", "flight.SRT", "mission.json", "truth.json", "frames_truth/poses.json"):
        assert (one / name).is_file(), name
    assert summary["frames"] == 6
    truth = json.loads((one / "truth.json").read_text())
    assert truth["pairs"][0]["buildings"] == ["A", "B"]
    assert truth["pairs"][0]["gap_m"] == pytest.approx(3.0, abs=1e-3)
    poses = json.loads((one / "frames_truth" / "poses.json").read_text())
    assert len(poses["frames"]) == 6 and poses["video_to_log_offset_s"] == 0.5
    assert poses["frames"][1]["t_flight_s"] - poses["frames"][0]["t_flight_s"] == pytest.approx(0.2)
    assert len(list((one / "frames_truth" / "labels").glob("*.png"))) == 6
    depth = np.load(one / "frames_truth" / "depth" / "00000.npy")
    assert depth.shape == (90, 160) and np.isfinite(depth).mean() > 0.5
    # depth, labels, K and the pose agree with the world: facade pixels back-project onto the
    # footprint outlines (A, B, or C seen through the gap), ground pixels onto z = 0
    from shapely.geometry import Point
    from uvrsab_gcs.site import load_site

    site_obj = load_site(site)
    outlines = [b.footprint_enu.exterior for b in site_obj.buildings.values()]
    K = np.array(poses["K"])
    labels = cv2_imread_gray(one / "frames_truth" / "labels" / "00003.png")
    depth = np.load(one / "frames_truth" / "depth" / "00003.npy")
    f3 = poses["frames"][3]
    v, u = np.nonzero(np.isfinite(depth))
    rays = np.column_stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))])
    world_pts = (np.array(f3["R_world_from_camera"]) @ (rays * depth[v, u][:, None]).T).T + [
        f3["east_m"], f3["north_m"], f3["up_m"]]
    lab = labels[v, u]
    facade_pts = world_pts[lab == 2]
    assert len(facade_pts) > 100
    dist = np.array([min(o.distance(Point(p[:2])) for o in outlines) for p in facade_pts[::7]])
    assert dist.max() < 0.01
    assert np.abs(world_pts[lab == 1][:, 2]).max() < 0.01
    import cv2

    cap = cv2.VideoCapture(str(one / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6 and cap.get(cv2.CAP_PROP_FRAME_WIDTH) == 160
    # the same seed gives the same files; another seed another video
    assert main(args + ["--out", str(tmp_path / "two")]) == 0
    assert main(args[:-1] + ["5", "--out", str(tmp_path / "three")]) == 0
    for name in ("video.mp4", "flight.tlog", "flight.SRT"):
        assert _md5(one / name) == _md5(tmp_path / "two" / name), name
    assert _md5(one / "video.mp4") != _md5(tmp_path / "three" / "video.mp4")
    # the log's video start is the true one plus the hidden offset
    msgs = _read_tlog(one / "flight.tlog")
    epoch = dt.datetime.fromisoformat(poses["log_start_utc"]).timestamp()
    starts = [ts - epoch for ts, m in msgs["CAMERA_CAPTURE_STATUS"] if m.video_status == 1]
    assert min(starts) == pytest.approx(poses["video_start_true_s"] + 0.5, abs=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("mode,buildings", [("roof", ["G"]), ("frontal", ["G", "H"])])
@pytest.mark.flight
def test_sim_flight_on_a_user_site(tmp_path, mode, buildings):
    from simlogs.demo_site import DEMO_ORIGIN

    feats = []
    for name, ring, roof in [("G", [(0, 0), (14, 0), (14, 9), (0, 9)], "gable"),
                             ("H", [(0, 13), (14, 13), (14, 22), (0, 22)], "hip")]:
        coords = [[float(v) for v in DEMO_ORIGIN.to_wgs84(e, n, 0.0)[1::-1]] for e, n in ring + ring[:1]]
        feats.append({"type": "Feature", "properties": {"name": name, "height_m": 8.0, "roof": roof},
                      "geometry": {"type": "Polygon", "coordinates": [coords]}})
    site = tmp_path / "user.geojson"
    site.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    out = tmp_path / "out"
    args = ["sim", "flight", "--site", str(site), "--mode", mode, "--out", str(out), "--resolution", "96x54",
            "--max-frames", "3", "--noise", "none"]
    for b in buildings:
        args += ["-b", b]
    assert main(args) == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["buildings"]["G"]["roof"] == "gable" and truth["buildings"]["H"]["roof"] == "hip"
    assert truth["buildings"]["G"]["roof_area_m2"] == pytest.approx(126.0, rel=1e-3)
    if mode == "frontal":
        assert truth["pairs"][0]["gap_m"] == pytest.approx(4.0, abs=5e-3)
    assert (out / "video.mp4").stat().st_size > 0 and (out / "flight.tlog").stat().st_size > 0


@pytest.mark.parametrize("extra,needle", [
    (["-b", "Z"], "no building named 'Z'"),
    (["-b", "A", "--resolution", "big"], "--resolution"),
    (["-b", "A", "--noise", "missing.json"], "noise file not found"),
    (["-b", "A", "--fps", "0"], "--fps"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, extra, needle):
    site = write_demo_site(tmp_path / "demo.geojson")
    out = tmp_path / "out"
    code = main(["sim", "flight", "--site", str(site), "--mode", "roof", "--out", str(out)] + extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and needle in err[0]
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["demo.geojson"]


def test_demo_vegetation_occludes_but_stays_off_the_flight_paths():
    from missions.plan import plan_mission
    from simlogs.demo_site import demo_site_geojson
    from simlogs.kinematics import fly_waypoints
    from simlogs.world import world_from_geojson

    world = world_from_geojson(demo_site_geojson())
    a, b = world.site.building("A").footprint_enu, world.site.building("B").footprint_enu
    gap_x = 0.5 * (a.bounds[2] + b.bounds[0])
    shrubs = [v for v in world.vegetation if v.kind == "shrub"]
    in_gap = [v for v in shrubs if a.bounds[2] < v.east_m < b.bounds[0] and a.bounds[1] < v.north_m < a.bounds[3]]
    assert len(in_gap) == 2
    trees = [v for v in world.vegetation if v.kind == "tree" and abs(v.east_m - gap_x) < 0.5]
    assert len(trees) == 2
    for mode in ("in-between", "frontal"):
        traj = fly_waypoints(plan_mission(world.site, mode, ["A", "B"], "sim_720p"))
        pos = traj.positions_m()[traj.up_m > 0.5]
        for v in world.vegetation:
            d = np.hypot(pos[:, 0] - v.east_m, pos[:, 1] - v.north_m)
            inside = (d < v.crown_radius_m * 1.2) & (pos[:, 2] < v.height_m * 1.1)
            assert not inside.any(), (mode, v)


@pytest.mark.slow
@pytest.mark.flight
def test_sim_flight_renders_a_given_trajectory(tmp_path):
    """A flown trajectory (here the kinematic one, moved 1.5 m east) replaces the playback."""
    from missions.model import save_mission
    from missions.plan import plan_mission
    from simlogs.kinematics import fly_waypoints
    from uvrsab_gcs.site import load_site

    site_path = write_demo_site(tmp_path / "demo.geojson")
    mission = plan_mission(load_site(site_path), "roof", ["B"], "sim_720p")
    save_mission(mission, tmp_path / "mission.json")
    traj = fly_waypoints(mission)
    traj.east_m = traj.east_m + 1.5
    traj.save(tmp_path / "true.npz")
    out = tmp_path / "out"
    assert main(["sim", "flight", "--site", str(site_path), "--mode", "roof", "-b", "B", "--out", str(out),
                 "--mission", str(tmp_path / "mission.json"), "--trajectory", str(tmp_path / "true.npz"),
                 "--resolution", "96x54", "--max-frames", "4", "--fps", "2"]) == 0
    poses = json.loads((out / "frames_truth" / "poses.json").read_text())["frames"]
    t = np.array([f["t_flight_s"] for f in poses])
    assert t[0] == pytest.approx(recording_interval_s(traj)[0])
    assert [f["east_m"] for f in poses] == pytest.approx(np.interp(t, traj.t_s, traj.east_m), abs=1e-6)
    assert main(["sim", "flight", "--site", str(site_path), "--mode", "frontal", "-b", "A", "-b", "B",
                 "--out", str(tmp_path / "bad"), "--mission", str(tmp_path / "mission.json")]) == 2
    assert not (tmp_path / "bad").exists()


def test_exposure_and_motion_blur():
    from simlogs.noise import exposure_gains
    from simlogs.render import CameraPose, Renderer
    from simlogs.world import world_from_geojson
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.camera import CAMERAS

    t = np.arange(0, 600, 0.1)
    g = exposure_gains(np.random.default_rng(0), t, DEFAULT_NOISE)
    assert np.log(g).std() == pytest.approx(DEFAULT_NOISE.exposure_sigma, rel=0.25)
    assert np.all(exposure_gains(np.random.default_rng(0), t, NO_NOISE) == 1.0)
    world = world_from_geojson(demo_site_geojson())
    r = Renderer(world, CAMERAS["sim_720p"], 160, 90)
    c = world.site.building("A").footprint_enu.centroid
    pose = CameraPose(c.x, c.y - 20, 6, 0, 0)
    sharp = r.render(pose).rgb
    blurred = r.render(pose, blur_poses=[CameraPose(c.x + dx, c.y - 20, 6, 0, 0) for dx in (-0.3, -0.15, 0.15, 0.3)]).rgb
    lap = [cv2_lap(x) for x in (sharp, blurred)]
    assert lap[1] < 0.7 * lap[0]
    assert np.abs(r.render(pose, gain=1.2).rgb.astype(float).mean() / sharp.astype(float).mean() - 1.2) < 0.05


def cv2_lap(rgb):
    import cv2

    return float(cv2.Laplacian(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.CV_64F).var())


def test_gimbal_quaternion_in_the_tlog_decodes_to_the_angles(tmp_path):
    from uvrsab_gcs.telemetry.table import quat_to_attitude_deg

    traj = _line_trajectory(duration_s=10.0)
    traj.gimbal_yaw_deg = np.full(len(traj), 20.0)  # relative to the vehicle heading of 90
    tel = noisy_telemetry(traj, NO_NOISE, np.random.default_rng(0))
    write_tlog(tmp_path / "g.tlog", traj, tel, FRAME, {"up_m": 0.0}, None, [])
    gd = _read_tlog(tmp_path / "g.tlog")["GIMBAL_DEVICE_ATTITUDE_STATUS"]
    q = np.array([list(m.q) for _, m in gd])
    roll, pitch, yaw = quat_to_attitude_deg(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    assert pitch == pytest.approx(-30.0, abs=1e-3) and roll == pytest.approx(0.0, abs=1e-3)
    assert yaw == pytest.approx(110.0, abs=1e-3)  # earth frame: heading plus gimbal yaw
    assert all(m.flags & 64 for _, m in gd)  # GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


@pytest.mark.slow
@pytest.mark.parametrize("mode,buildings", [("roof", ["C"]), ("frontal", ["A", "B"])])
@pytest.mark.flight
def test_sim_flight_demo_modes(tmp_path, mode, buildings, capsys):
    out = tmp_path / "out"
    args = ["sim", "flight", "--site", "demo", "--mode", mode, "--out", str(out), "--resolution", "64x36",
            "--max-frames", "2", "--sun", "200,40", "--json"]
    for b in buildings:
        args += ["-b", b]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 2 and summary["mode"] == mode
    mission = json.loads((out / "mission.json").read_text())
    assert mission["mode"] == mode and mission["buildings"] == buildings
    truth = json.loads((out / "truth.json").read_text())
    if mode == "roof":
        assert truth["buildings"]["C"]["nse_occupancy_pct"] > 0 and len(truth["buildings"]["C"]["nse"]) == 6
    else:
        assert truth["pairs"][0]["gap_m"] == pytest.approx(3.0, abs=1e-3)
    srt = (out / "flight.SRT").read_text()
    assert srt.count("-->") == 2
