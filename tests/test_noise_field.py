"""``--noise field``: the draws in their ranges and seeded, the nominal camera shipped while the
truth holds the true one, distortion and rolling shutter measured in rendered images, wind,
multipath and drift in the flight, and the ``default`` profile unchanged bit for bit."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from simlogs.demo_site import DEMO_ORIGIN
from simlogs.kinematics import Trajectory, fly_waypoints
from simlogs.noise import (DEFAULT_NOISE, FIELD_NOISE, NO_NOISE, draw_field_terms, load_noise, multipath_offsets_m,
                           noise_from_dict, wind_of)
from simlogs.render import CameraPose, Renderer
from simlogs.synthetic import (FlightSettings, camera_poses, noisy_telemetry, rolling_shutter_row_offsets_s,
                               synthetic_flight, true_intrinsics)
from simlogs.world import LABELS, world_from_geojson
from site_helpers import enu_site_geojson
from uvrsab_gcs.camera import CAMERAS, load_camera
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError

CAM = CAMERAS["sim_720p"]


def _md5(data: bytes) -> str:
    return hashlib.md5(data).hexdigest()


# ---------------------------------------------------------------------------------------------
# the profile's values


def test_field_draws_are_in_their_ranges_and_seeded():
    draws = [draw_field_terms(FIELD_NOISE, seed, 1280) for seed in range(60)]
    for d in draws:
        assert -0.15 <= d.k1 <= 0.05 and abs(d.k2) <= 0.03 and abs(d.p1) <= 0.001 and abs(d.p2) <= 0.001
        assert 2.0 <= abs(d.focal_scale - 1.0) * 100 <= 5.0
        assert max(map(abs, d.principal_offset_px)) <= 4.0
        assert d.readout_s == pytest.approx(0.030)
        assert 0.5 <= abs(d.gimbal_roll_deg) <= 1.0 and 0.5 <= d.gimbal_jitter_rms_deg <= 1.0
        assert 2.0 <= math.hypot(*d.wind_mean_m_s) <= 6.0
        assert abs(d.altitude_drift_m_per_min) <= 0.3
    # both signs of the focal error and of the tilt occur; the lens draws spread over the range
    assert {np.sign(d.focal_scale - 1.0) for d in draws} == {-1.0, 1.0}
    assert {np.sign(d.gimbal_roll_deg) for d in draws} == {-1.0, 1.0}
    k1 = [d.k1 for d in draws]
    assert min(k1) < -0.12 and max(k1) > 0.02
    # same seed, same draw; another seed, another draw
    assert draw_field_terms(FIELD_NOISE, 5, 1280).as_dict() == draws[5].as_dict()
    assert draws[5].as_dict() != draws[6].as_dict()
    # the principal point offset is in pixels at 1280 px width, scaled with the render's width
    small = draw_field_terms(FIELD_NOISE, 5, 320)
    assert small.principal_offset_px[0] == pytest.approx(draws[5].principal_offset_px[0] / 4.0)
    # the jitter and the gusts have the RMS drawn (measured over a long stretch of time)
    t = np.arange(0.0, 600.0, 0.01)
    d = draws[0]
    assert np.sqrt(np.mean(d.jitter[1](t) ** 2)) == pytest.approx(d.gimbal_jitter_rms_deg, rel=0.2)
    assert np.sqrt(np.mean(d.wind_gusts[0](t) ** 2)) == pytest.approx(FIELD_NOISE.wind_gust_sigma_m_s, rel=0.3)


def test_default_and_none_draw_nothing():
    assert not DEFAULT_NOISE.has_field_terms and not NO_NOISE.has_field_terms and FIELD_NOISE.has_field_terms
    d = draw_field_terms(DEFAULT_NOISE, 3, 1280)
    assert d.distortion == (0.0,) * 5 and d.focal_scale == 1.0 and d.jitter is None and d.wind_gusts is None
    assert wind_of(DEFAULT_NOISE, d) is None


def test_noise_file_keys_are_the_fields(tmp_path):
    p = tmp_path / "field.json"
    p.write_text(json.dumps(FIELD_NOISE.as_dict()))
    assert load_noise(p) == FIELD_NOISE == load_noise("field")
    p.write_text(json.dumps({"lens_k1_min": -0.2, "lens_k1_max": -0.1, "readout_s": 0.02}))
    m = load_noise(p)
    assert (m.lens_k1_min, m.lens_k1_max, m.readout_s, m.gps_rate_hz) == (-0.2, -0.1, 0.02, 5.0)
    for bad, needle in [({"readout_s": -0.01}, "readout_s must be a non-negative"),
                        ({"lens_k1_min": 0.1, "lens_k1_max": 0.0}, "lens_k1_min .* is above lens_k1_max"),
                        ({"rolling_shutter_bands": 2.5}, "whole number"),
                        ({"rolling_shutter_bands": 0}, "must be positive"),
                        ({"wind_gusts": 1.0}, "unknown noise terms: wind_gusts")]:
        p.write_text(json.dumps(bad))
        with pytest.raises(UserError, match=needle):
            load_noise(p)


# ---------------------------------------------------------------------------------------------
# the default profile unchanged


# Computed from the code before the field profile was added (commit 4a0f984): the same small
# flight (demo site, in-between A/B, 160x90, 5 fps, 4 frames, seed 7) with default noise and with
# a noise file that turns motion blur on. truth.json and poses.json gained keys since; the hash
# is over the keys they had (the noise dict over the fields it had). The hashes also hold the
# planner, the world and this venv's OpenCV/FFmpeg: a change there (not in the noise) changes them
# too; recompute them then from that change's parent, never from the code under test.
BEFORE = {
    "default": {"video.mp4": "aff0ef969f2aeaec0723af528e5d784f", "flight.tlog": "c77f1ea56f8ff27dcedbac1852fd9f17",
                "flight.SRT": "151ec36d52b50f3c23b7a47551104e78", "truth": "bd27e8fa9c99fdf37f027784b141acb5",
                "poses": "9023cfaf52038b4c25c275d5a4ec2b9c"},
    "blur": {"video.mp4": "9b6e7ada0caba06cedda80ea624bdfc7", "flight.tlog": "c77f1ea56f8ff27dcedbac1852fd9f17",
             "flight.SRT": "151ec36d52b50f3c23b7a47551104e78", "truth": "bd27e8fa9c99fdf37f027784b141acb5",
             "poses": "633a8c8c8640109785747acf93d72f6e"},
}
OLD_TRUTH_KEYS = ["buildings", "frame", "pairs", "site", "wings"]
OLD_POSES_KEYS = ["K", "distortion", "fps", "frame", "frames", "height_px", "log_start_utc", "noise",
                  "video_start_logged_s", "video_start_true_s", "video_to_log_offset_s", "width_px"]
OLD_NOISE_KEYS = ["gps_rate_hz", "gps_horizontal_sigma_m", "gps_vertical_sigma_m", "gps_bias_m_at_300s",
                  "baro_rate_hz", "baro_sigma_m", "baro_drift_m_at_300s", "attitude_rate_hz", "yaw_sigma_deg",
                  "roll_pitch_sigma_deg", "gimbal_sigma_deg", "time_offset_s", "image_sigma_dn", "exposure_sigma",
                  "exposure_corr_s", "motion_blur_samples", "shutter_s"]


def _canon(obj: dict, keys) -> str:
    return _md5(json.dumps({k: obj[k] for k in keys}, sort_keys=True).encode())


@pytest.mark.flight
@pytest.mark.parametrize("case", ["default", "blur"])
def test_default_profile_is_unchanged_bit_for_bit(tmp_path, case):
    noise = "default" if case == "default" else noise_from_dict({"motion_blur_samples": 2, "exposure_sigma": 0.1})
    out = tmp_path / case
    synthetic_flight(None, "in-between", ["A", "B"], out,
                     FlightSettings(fps=5, width_px=160, height_px=90, seed=7, max_frames=4), noise)
    want = BEFORE[case]
    for name in ("video.mp4", "flight.tlog", "flight.SRT"):
        assert _md5((out / name).read_bytes()) == want[name], name
    truth = json.loads((out / "truth.json").read_text())
    poses = json.loads((out / "frames_truth" / "poses.json").read_text())
    poses["noise"] = {k: poses["noise"][k] for k in OLD_NOISE_KEYS}
    assert _canon(truth, OLD_TRUTH_KEYS) == want["truth"]
    assert _canon(poses, OLD_POSES_KEYS) == want["poses"]
    # and the new keys say that nothing was perturbed
    assert truth["field_draws"] is None and truth["gps_multipath"] == [] and not truth["wind_applied"]
    assert truth["camera"]["true"]["K"] == truth["camera"]["nominal"]["K"] and truth["camera"]["focal_change_pct"] == 0


# ---------------------------------------------------------------------------------------------
# a rendered field flight


@pytest.fixture(scope="module")
def field_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("field") / "f"
    args = ["sim", "flight", "--site", "demo", "--mode", "in-between", "-b", "A", "-b", "B", "--resolution", "160x90",
            "--fps", "5", "--max-frames", "3", "--seed", "3", "--noise", "field", "--out", str(out)]
    assert main(args) == 0
    return out


@pytest.mark.flight
def test_field_flight_ships_the_nominal_camera_and_the_truth_holds_the_true_one(field_flight):
    out = field_flight
    nominal = load_camera("sim_720p").with_video(160, 90, 5.0)
    K_nom = nominal.intrinsics("video", 160, 90)
    # what the pipeline is told: the nominal camera, in camera.json and in the mission
    shipped = load_camera(out / "camera.json")
    assert shipped.intrinsics("video", 160, 90).tolist() == K_nom.tolist() and shipped.distortion == (0.0,) * 5
    mission_cam = json.loads((out / "mission.json").read_text())["camera"]
    assert mission_cam["focal_length_mm"] == nominal.focal_length_mm and not any(mission_cam.get("distortion", []))
    assert json.loads((out / "simulated.json").read_text())["noise"] == "field"
    # the truth: the perturbed camera, the same draws as the profile makes for the seed
    truth = json.loads((out / "truth.json").read_text())
    draws = draw_field_terms(FIELD_NOISE, 3, 160)
    assert truth["field_draws"] == json.loads(json.dumps(draws.as_dict()))
    true = truth["camera"]["true"]
    assert true["focal_px"] == pytest.approx(K_nom[0, 0] * draws.focal_scale)
    assert 2.0 <= abs(truth["camera"]["focal_change_pct"]) <= 5.0
    assert true["principal_point_px"] == pytest.approx([80.0 + draws.principal_offset_px[0],
                                                        45.0 + draws.principal_offset_px[1]])
    assert true["distortion"] == pytest.approx(list(draws.distortion)) and true["distortion"][0] != 0.0
    assert true["readout_s"] == 0.03 and truth["camera"]["nominal"]["K"] == K_nom.tolist()
    assert truth["wind_applied"] and truth["video_encoding"]["h264_bitrate_bps"] == pytest.approx(0.3 * 160 * 90 * 5)
    assert {"pairs", "buildings", "site", "frame", "wings"} <= set(truth)  # the keys it always had
    poses = json.loads((out / "frames_truth" / "poses.json").read_text())
    assert poses["K"] == true["K"] and poses["distortion"] == true["distortion"]
    assert poses["rolling_shutter"]["readout_s"] == 0.03
    # the camera's true roll is the tilt plus the jitter; the logs say roll 0 (a stabilised gimbal's report)
    rolls = [f["roll_deg"] for f in poses["frames"]]
    assert all(abs(r - draws.gimbal_roll_deg) < 4 * draws.gimbal_jitter_rms_deg for r in rolls) and any(rolls)
    srt = (out / "flight.SRT").read_text()
    assert "gb_roll: 0.0" in srt and f"{true['focal_px']:.3f}" not in srt
    # nothing the analysis reads carries the true focal length
    for name in ("camera.json", "mission.json", "simulated.json", "flight.SRT"):
        assert f"{true['focal_px']:.6f}"[:9] not in (out / name).read_text(), name


@pytest.mark.flight
def test_field_flight_was_pushed_by_the_wind(field_flight):
    """The rendered path is the pushed one: it differs from the calm-air playback of the same mission."""
    from missions.model import load_mission

    poses = json.loads((field_flight / "frames_truth" / "poses.json").read_text())
    calm = fly_waypoints(load_mission(field_flight / "mission.json"))
    t = np.array([f["t_flight_s"] for f in poses["frames"]])
    calm_pos = np.column_stack([np.interp(t, calm.t_s, getattr(calm, k)) for k in ("east_m", "north_m", "up_m")])
    flown = np.array([[f["east_m"], f["north_m"], f["up_m"]] for f in poses["frames"]])
    off = np.linalg.norm(flown - calm_pos, axis=1)
    assert off.max() > 0.01 and off.max() < 2.0


def test_a_lens_that_folds_the_image_is_refused(tmp_path, capsys):
    noise = tmp_path / "bad_lens.json"
    noise.write_text(json.dumps({"lens_k1_min": -0.9, "lens_k1_max": -0.9}))
    out = tmp_path / "f"
    args = ["sim", "flight", "--site", "demo", "--mode", "in-between", "-b", "A", "-b", "B", "--resolution", "160x90",
            "--max-frames", "1", "--noise", str(noise), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "bad_lens.json" in err and "folds the image" in err and "-0.9" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [noise]


# ---------------------------------------------------------------------------------------------
# distortion and rolling shutter, measured in rendered images


@pytest.fixture(scope="module")
def slab_world():
    """One long 200 x 100 m building, 8 m high: its north roof edge is a straight line across a view."""
    return world_from_geojson(enu_site_geojson([("S", [(-100, -100), (100, -100), (100, 0), (-100, 0)], 8.0)],
                                               DEMO_ORIGIN))


def _edge_rows(labels: np.ndarray) -> np.ndarray:
    """Per column, the row (sub-pixel: the count of sky/ground rows above) where the roof starts."""
    roof = labels == LABELS["roof"]
    assert roof[-1].all() and not roof[0].any()
    return (~roof).sum(axis=0) - 0.5


def test_distortion_curves_a_straight_roof_edge(slab_world):
    w, h = 320, 180
    draws = draw_field_terms(FIELD_NOISE, 3, w)
    assert draws.k1 < -0.1  # a barrel lens (this seed's draw)
    K = true_intrinsics(CAM, w, h, draws)
    edge_n = slab_world.site.building("S").footprint_enu.bounds[3]  # the site frame is centred on the slab
    pose = CameraPose(0.0, edge_n - 8.0, 8.0 + 30.0, 0.0, -90.0)  # nadir, north up: the edge in the top part
    bent = _edge_rows(Renderer(slab_world, CAM, w, h, intrinsics=K, distortion_coeffs=draws.distortion)
                      .depth_and_labels(pose)[1])
    straight = _edge_rows(Renderer(slab_world, CAM, w, h, intrinsics=K, distortion_coeffs=(0.0,) * 5)
                          .depth_and_labels(pose)[1])
    cols = np.arange(w)

    def sagitta(rows):
        fit = np.polyval(np.polyfit(cols, rows, 1), cols)
        return float(np.abs(rows - fit).max())

    assert sagitta(straight) < 1.0
    assert sagitta(bent) > 2.0  # a few pixels of bow at 320 px: what the drawn k1 does
    # the bow is where the true camera of the truth file puts it: project the edge with it
    xs = np.linspace(-40, 40, 801)
    pts = np.column_stack([xs, np.full_like(xs, edge_n), np.full_like(xs, 8.0)])
    cam_pts = (pts - pose.position_m) @ np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float).T  # nadir, north up
    uv, _ = cv2.projectPoints(cam_pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.array(draws.distortion))
    uv = uv.reshape(-1, 2)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1)
    predicted = np.interp(cols, uv[inside, 0], uv[inside, 1])
    assert np.abs(bent - predicted).mean() < 0.5


def _moving_trajectory(speed_m_s: float) -> Trajectory:
    """East at ``speed_m_s``, 40 m up (over the slab's roof centre), nadir gimbal, heading north."""
    t = np.arange(0.0, 4.0, 0.01)
    n = len(t)
    return Trajectory(t_s=t, east_m=speed_m_s * (t - 2.0), north_m=np.zeros(n), up_m=np.full(n, 40.0),
                      yaw_deg=np.zeros(n), pitch_deg=np.zeros(n), roll_deg=np.zeros(n),
                      gimbal_pitch_deg=np.full(n, -90.0), gimbal_yaw_deg=np.zeros(n), speed_m_s=np.full(n, speed_m_s))


def test_rolling_shutter_shifts_rows_in_a_moving_frame(slab_world):
    w, h, speed = 320, 180, 12.0
    r = Renderer(slab_world, CAM, w, h)
    traj = _moving_trajectory(speed)
    noise = replace(NO_NOISE, readout_s=0.030)
    offsets = rolling_shutter_row_offsets_s(r, noise)
    assert len(offsets) == 32 and offsets[0] == pytest.approx(-offsets[-1]) and offsets[-1] < 0.015
    global_img = r.render(camera_poses(traj, [2.0])[0]).rgb
    rolling_img = r.render(camera_poses(traj, 2.0 + offsets)).rgb
    gray = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY).astype(np.float32) for x in (global_img, rolling_img)]

    def shift_px(rows):
        (dx, _), _ = cv2.phaseCorrelate(gray[0][rows], gray[1][rows])
        return dx

    top, bottom = shift_px(slice(5, 45)), shift_px(slice(135, 175))
    # the roof (8 m high) is 32 m below the camera; a row read dt later sees the scene moved by
    # speed * dt: the image content shifts by -f * speed * dt / 32 m (the camera moves east)
    f = r.K[0, 0]
    rows_dt = (np.array([25.0, 155.0]) / (h - 1) - 0.5) * 0.030
    expected = -f * speed * rows_dt / 32.0
    assert top == pytest.approx(expected[0], abs=0.25) and bottom == pytest.approx(expected[1], abs=0.25)
    assert top - bottom > 1.5  # a skew of a couple of pixels between top and bottom
    # a global shutter (no readout) has none
    assert rolling_shutter_row_offsets_s(r, NO_NOISE) is None


# ---------------------------------------------------------------------------------------------
# wind, multipath, drift


def test_wind_pushes_the_vehicle_and_it_tilts_into_the_wind(demo):
    from missions.plan import plan_mission

    mission = plan_mission(demo, "in-between", ["A", "B"], CAM)
    calm = fly_waypoints(mission)
    assert np.array_equal(calm.east_m, fly_waypoints(mission, wind=None).east_m)
    draws = draw_field_terms(FIELD_NOISE, 0, 1280)
    windy = fly_waypoints(mission, wind=wind_of(FIELD_NOISE, draws))
    assert len(windy) == len(calm)  # the mission logic follows the calm-air path it aims along
    off = np.hypot(windy.east_m - calm.east_m, windy.north_m - calm.north_m)
    rms = float(np.sqrt(np.mean(off ** 2)))
    assert 0.05 < rms < 1.0 and off.max() < 2.0  # tenths of a metre in gusts, as a consumer drone holds
    # a steady wind costs a steady tilt: in the air the thrust leans into the wind
    air = windy.up_m > 2.0
    yaw = np.radians(windy.yaw_deg[air])
    # horizontal thrust direction from roll/pitch (pitch down = forward), in ENU
    fwd, right = -np.tan(np.radians(windy.pitch_deg[air])), np.tan(np.radians(windy.roll_deg[air]))
    thrust_e = fwd * np.sin(yaw) + right * np.cos(yaw)
    thrust_n = fwd * np.cos(yaw) - right * np.sin(yaw)
    calm_air = calm.up_m > 2.0
    yaw_c = np.radians(calm.yaw_deg[calm_air])
    fwd_c, right_c = -np.tan(np.radians(calm.pitch_deg[calm_air])), np.tan(np.radians(calm.roll_deg[calm_air]))
    calm_e = (fwd_c * np.sin(yaw_c) + right_c * np.cos(yaw_c)).mean()
    calm_n = (fwd_c * np.cos(yaw_c) - right_c * np.sin(yaw_c)).mean()
    lean = np.array([thrust_e.mean() - calm_e, thrust_n.mean() - calm_n])
    wind = np.array(draws.wind_mean_m_s)
    assert lean @ wind / (np.linalg.norm(lean) * np.linalg.norm(wind)) < -0.9  # against the wind's push


def test_multipath_steps_and_altitude_drift_in_the_logged_telemetry():
    traj = _moving_trajectory(2.0)
    traj = replace(traj, t_s=traj.t_s * 100.0)  # 400 s
    noise = replace(NO_NOISE, gps_multipath_per_min=2.0, gps_multipath_step_m=1.5, gps_multipath_duration_s=15.0,
                    altitude_drift_max_m_per_min=0.3)
    draws = draw_field_terms(noise, 11, 1280)
    tel = noisy_telemetry(traj, noise, np.random.default_rng(0), draws, seed=11)
    assert 4 <= len(tel.multipath) <= 30
    truth_en = np.column_stack([np.interp(tel.gps_t_s, traj.t_s, traj.east_m),
                                np.interp(tel.gps_t_s, traj.t_s, traj.north_m)])
    err = tel.gps_enu_m[:, :2] - truth_en  # no white noise, no bias walk: the steps alone
    steps = multipath_offsets_m(tel.multipath, tel.gps_t_s)
    assert np.abs(err - steps).max() < 1e-9
    assert np.all(err[tel.gps_t_s < tel.multipath[0]["start_s"]] == 0.0)
    stepped = np.hypot(*err.T) > 0.05
    assert 0.05 < stepped.mean() < 0.95  # on for a share of the flight, off for the rest
    drift = tel.baro_up_m - np.interp(tel.baro_t_s, traj.t_s, traj.up_m)
    slope_m_per_min = np.polyfit(tel.baro_t_s, drift, 1)[0] * 60.0
    assert slope_m_per_min == pytest.approx(draws.altitude_drift_m_per_min, abs=1e-6) and draws.altitude_drift_m_per_min
    # the default profile's telemetry consumes the same draws as before: no field term, no change
    a = noisy_telemetry(traj, DEFAULT_NOISE, np.random.default_rng(1))
    b = noisy_telemetry(traj, DEFAULT_NOISE, np.random.default_rng(1), draw_field_terms(DEFAULT_NOISE, 1, 1280), 1)
    assert np.array_equal(a.gps_enu_m, b.gps_enu_m) and np.array_equal(a.baro_up_m, b.baro_up_m)




def test_the_simulated_vehicle_publishes_its_pushed_position():
    from simlogs.kinematics import Wind
    from simlogs.noise import SumOfSines
    from simlogs.vehicle import NoiseModel as VehicleNoise
    from simlogs.vehicle import SimVehicle

    rng = np.random.default_rng(2)
    gusts = tuple(SumOfSines.draw(rng, 1.5, 2.0, corr_s=3.0) for _ in range(3))
    v = SimVehicle("udpout://127.0.0.1:14999", noise=VehicleNoise(gps_noise_m=0.0, baro_noise_m=0.0),
                   wind=Wind(mean_m_s=(4.0, 0.0, 0.0), gusts=gusts))
    c = v.copter
    c.pos_m = np.array([0.0, 0.0, 20.0])
    c.set_target((0.0, 0.0, 20.0))
    pushes = []
    for _ in range(400):  # 20 s hovering in gusts
        c.step(0.05)
        pushes.append(np.hypot(*c.push_m[:2]))
    assert max(pushes) > 0.05
    lat, lon, up = v._noisy_position()
    e, n, _ = v.frame.to_enu(lat, lon, 0.0)
    assert [float(e), float(n), up] == pytest.approx(list(c.true_position_m()), abs=1e-4)  # the WGS84 round trip
    assert np.hypot(e - c.pos_m[0], n - c.pos_m[1]) == pytest.approx(pushes[-1], abs=1e-4)


def test_the_logged_gimbal_sees_the_pitch_and_yaw_jitter_not_the_roll():
    traj = _moving_trajectory(2.0)
    noise = replace(NO_NOISE, gimbal_roll_min_deg=0.5, gimbal_roll_max_deg=1.0, gimbal_jitter_min_deg=0.5,
                    gimbal_jitter_max_deg=1.0)
    draws = draw_field_terms(noise, 4, 1280)
    tel = noisy_telemetry(traj, noise, np.random.default_rng(0), draws, seed=4)
    d_roll, d_pitch, d_yaw = draws.gimbal_error_deg(tel.att_t_s)
    assert tel.gimbal_pitch_deg - tel.truth_att["gimbal_pitch_deg"] == pytest.approx(d_pitch, abs=1e-9)
    assert tel.gimbal_yaw_abs_deg - tel.truth_att["yaw_deg"] - tel.truth_att["gimbal_yaw_deg"] == pytest.approx(
        d_yaw, abs=1e-9)
    assert np.std(d_pitch) > 0.2 and np.all(np.abs(d_roll) > 0)  # the camera rolls; the report has no roll field
    # the camera poses carry all three
    poses = camera_poses(traj, tel.att_t_s[:5], draws)
    assert [p.roll_deg for p in poses] == pytest.approx(list(d_roll[:5]))
