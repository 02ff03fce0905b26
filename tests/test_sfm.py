"""The sfm stage: the robust, fused similarity into ENU (unit tests on made-up tracks), the stage on
a rendered in-between flight against the renderer's true camera poses, and on Strecha's
fountain-P11 photographs with their ground-truth cameras plus simulated GPS noise as the log."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plugins.sfm import SfmStage
from uvrsab_gcs.point_cloud import ply_colours, ply_points, read_ply_vertices
from uvrsab_gcs.dataset import FlightDataset
from plugins.sfm import align
from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale


def _rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return align._rotvec_to_R(a * math.radians(deg))


def _track(n=60, seed=0, straight=False):
    """A made-up in-between flight: passes along north at three heights (or one straight pass)."""
    t = np.arange(n) * 0.5
    north = np.concatenate([np.linspace(-20, 0, n // 3), np.linspace(0, -20, n // 3), np.linspace(-20, 0, n - 2 * (n // 3))])
    up = np.repeat([2.0, 5.0, 8.0], [n // 3, n // 3, n - 2 * (n // 3)])
    if straight:
        north, up = np.linspace(-20, 0, n), np.full(n, 3.0)
    enu = np.column_stack([np.full(n, 0.5), north, up])
    R_cams = np.array([align.world_from_camera(0.0 if k % 2 == 0 else 180.0, -5.0) for k in range(n)])
    return t, enu, R_cams


def _measure(t, enu, R_cams, rng, gps_sigma=0.3, bias=(0.4, -0.3, 0.0)):
    n = len(t)
    gps = enu + rng.normal(size=enu.shape) * [gps_sigma, gps_sigma, 0.1] + np.asarray(bias)
    track = enu - enu[0] + rng.normal(size=enu.shape) * 0.01  # the integrated velocity: offset unknown
    up = np.array([R.T @ [0, 0, 1] for R in R_cams]) + rng.normal(size=(n, 3)) * math.radians(0.3)
    return align.Measurements(enu_m=gps, sigma_enu_m=np.tile([0.5, 0.5, 0.15], (n, 1)), track_m=track,
                              track_segment=np.zeros(n, int), sigma_track_m=np.full(n, 0.02), up_cam=up,
                              sigma_up_rad=math.radians(0.5),
                              sources=["gps", "barometer", "gnss_velocity", "attitude_gravity"])


def _model_of(enu, R_cams, s_true=0.37, seed=1):
    """The track as an SfM model would have it: another scale, rotation and origin."""
    R = _rot([0.3, -0.5, 0.8], 70.0)
    t = np.array([3.0, -1.0, 10.0])
    centres = ((enu - t) @ R) / s_true  # inverse of x -> s R c + t
    cams = np.einsum("ji,njk->nik", R, R_cams)
    return centres, cams


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    R = _rot([1, 2, 3], 40)
    dst = 2.5 * src @ R.T + [1, 2, 3]
    s, R_est, t = align.umeyama(src, dst)
    assert s == pytest.approx(2.5, rel=1e-9) and np.allclose(R_est, R) and np.allclose(t, [1, 2, 3])


def test_outlier_frames_are_rejected_and_the_fused_scale_beats_gps_alone():
    rng = np.random.default_rng(3)
    t, enu, R_cams = _track()
    centres, cams = _model_of(enu, R_cams)
    meas = _measure(t, enu, R_cams, rng)
    bad = [0, 1, 59]  # pass ends: metres off in the model
    centres = centres.copy()
    centres[bad] += np.array([4.0, -3.0, 2.0]) / 0.37
    fit = align.robust_sim3(centres, meas.enu_m, 2.0)
    assert not fit.inliers[bad].any() and fit.inliers.sum() >= 55
    fused = align.fuse_sim3(centres, cams, meas, fit)
    assert not fused.inliers[bad].any()
    err_fused = abs(fused.scale / 0.37 - 1)
    err_gps = abs(align.umeyama(centres[fit.inliers], meas.enu_m[fit.inliers])[0] / 0.37 - 1)
    # 2 cm on a 20 m by 6 m track: a few hundredths of a percent from the velocity, far more from GPS
    assert 0.0 < fused.scale_sigma_rel < 0.001
    assert err_fused < 3 * fused.scale_sigma_rel and err_fused < err_gps
    C = align.apply(fused.scale, fused.R, fused.t, centres)
    assert np.sqrt(np.mean(np.sum((C[fused.inliers] - enu[fused.inliers]) ** 2, axis=1))) < 0.6
    assert "gnss_velocity" in fused.sources


def test_a_model_joined_wrongly_is_split_into_two_placed_parts(monkeypatch):
    """SfM joined the lowest pass one facade bay (11 m) off the others: the log rejects those 20
    frames, and they agree among themselves, so they are placed on their own (their points kept
    with them, not smeared into the rest)."""
    import dataclasses
    from types import SimpleNamespace

    import plugins.sfm as sfm

    rng = np.random.default_rng(4)
    t, enu, R_cams = _track(n=60)
    centres, cams = _model_of(enu, R_cams)
    centres = centres.copy()
    centres[:20] += np.array([11.0, 0.0, 0.0]) / 0.37
    meas = _measure(t, enu, R_cams, rng)

    def log_of(frames, *_):
        idx = [f.index for f in frames]
        return dataclasses.replace(meas, **{k: getattr(meas, k)[idx] for k in (
            "enu_m", "sigma_enu_m", "track_m", "track_segment", "sigma_track_m", "up_cam")})

    monkeypatch.setattr(sfm, "log_measurements", log_of)
    frames = [SimpleNamespace(index=i, file=f"frames/frame_{i:06d}.jpg") for i in range(60)]
    s = sfm.SfmSettings()
    whole = sfm.PlacedModel(0, None, frames, centres, cams, sfm.place_in_enu(centres, cams, log_of(frames), s),
                            [f"{i:05d}.jpg" for i in range(60)])
    assert not whole.fused.inliers[:20].any() and whole.fused.inliers[20:].all()
    notes = []
    parts = sfm.split_off_rejected(whole, s, None, None, 1, notes)
    assert len(parts) == 1 and parts[0].model == 1 and parts[0].part_of == 0, notes
    part = parts[0]
    assert part.fused.inliers.sum() >= 18 and part.inlier_images <= {f"{i:05d}.jpg" for i in range(20)}
    def rms_m(p):  # placed frames against the true track (the GPS bias, 0.5 m, stays in both)
        C = align.apply(p.fused.scale, p.fused.R, p.fused.t, p.centres)
        return np.sqrt(np.mean(np.sum((C - enu[[f.index for f in p.frames]]) ** 2, axis=1)))

    whole_part = dataclasses.replace(whole, frames=frames[:20], centres=centres[:20])
    assert rms_m(part) < 0.8 and rms_m(whole_part) > 10.0
    assert "placed on their own as model 1" in notes[0]
    # a model the log agrees with everywhere is not split
    assert sfm.split_off_rejected(parts[0], s, None, None, 2, []) == []


def test_straight_track_rotation_from_gravity():
    """Centres on a line leave the roll about it free; the cameras' up direction fixes it."""
    rng = np.random.default_rng(5)
    t, enu, R_cams = _track(straight=True)
    centres, cams = _model_of(enu, R_cams)
    meas = _measure(t, enu, R_cams, rng, gps_sigma=0.2, bias=(0, 0, 0))
    assert align.track_linearity(centres) < 1e-6
    fit = align.robust_sim3(centres, meas.enu_m, 2.0)
    fused = align.fuse_sim3(centres, cams, meas, fit)
    R_est = fused.R @ cams[0]
    angle = math.degrees(math.acos(np.clip((np.trace(R_est.T @ R_cams[0]) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert abs(fused.scale / 0.37 - 1) < 3 * fused.scale_sigma_rel < 0.003


def test_integrated_track_of_a_known_velocity():
    t_tel = np.concatenate([np.arange(0.0, 10.0001, 0.1), np.arange(13.0, 15.0001, 0.1)])  # a 3 s log gap
    vel = np.column_stack([np.sin(t_tel), np.ones_like(t_tel), np.zeros_like(t_tel)])
    track, seg = align.integrated_track(t_tel, vel, np.array([1.03, 4.57, 11.0, 13.5, 20.0]))
    d = track[1] - track[0]
    assert d == pytest.approx([math.cos(1.03) - math.cos(4.57), 3.54, 0.0], abs=2e-3)
    assert list(seg) == [0, 0, -1, 1, -1] and np.isnan(track[[2, 4]]).all()


def test_ply_reads_back_with_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    xyz = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 9.0]])
    rgb = np.array([[255, 0, 10], [1, 2, 3]], np.uint8)
    data = SfmCloud(xyz, rgb, np.array([0, 3], np.uint16)).to_bytes()  # the schema comment line too
    (tmp_path / "p.ply").write_bytes(data)
    pc = o3d.io.read_point_cloud(str(tmp_path / "p.ply"))  # the model property does not bother other readers
    assert np.allclose(np.asarray(pc.points), xyz, atol=1e-6)
    assert np.allclose(np.asarray(pc.colors) * 255, rgb, atol=0.5)
    v = read_ply_vertices(data)
    assert np.allclose(ply_points(v), xyz, atol=1e-6) and np.allclose(ply_colours(v) * 255, rgb, atol=1e-6)
    assert list(v["model"]) == [0, 3]
    with pytest.raises(ValueError, match="truncated"):
        read_ply_vertices(data[:-3])
    with pytest.raises(ValueError, match="not a PLY"):
        read_ply_vertices(b"\x89PNG not a cloud")


# ---------------------------------------------------------------------------------------------
# the stage


def _stages():
    from uvrsab_gcs.stages import discover_stages

    stages, _ = discover_stages()
    assert isinstance(stages["sfm"], SfmStage)
    return stages


def _similarity_to(cams: list[dict], truth_by_frame: dict[int, np.ndarray]):
    est = np.array([[c["east_m"], c["north_m"], c["up_m"]] for c in cams])
    true = np.array([truth_by_frame[c["frame"]] for c in cams])
    s, R, t = align.umeyama(est, true)
    shape_rms = float(np.sqrt(np.mean(np.sum((align.apply(s, R, t, est) - true) ** 2, axis=1))))
    abs_rms = float(np.sqrt(np.mean(np.sum((est - true) ** 2, axis=1))))
    return s, shape_rms, abs_rms


def _angle_deg(Ra, Rb) -> float:
    return math.degrees(math.acos(np.clip((np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def rendered_sfm(rendered_inbetween_sfm):
    """The session's rendered in-between flight with the vegetation and sfm stages run
    (``rendered_inbetween_sfm`` in tests/conftest.py, shared with tests/test_distance.py)."""
    return rendered_inbetween_sfm


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
def test_rendered_flight_registers_and_matches_the_true_cameras(rendered_sfm):
    ds, results, truth, _ = rendered_sfm
    entry = results["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    n_frames = len(ds.frames())
    figures = entry["figures"]
    assert figures["registered_frames"]["value"] >= 0.8 * n_frames
    assert figures["registered_frames"]["unit"] == "frames" and figures["scale_uncertainty_pct"]["unit"] == "%"
    cams = SfmCameras.load(ds).records()
    inliers = [c for c in cams if c["inlier"]]
    assert len(inliers) >= 0.75 * n_frames
    by_frame = {f["index"]: np.array([f["east_m"], f["north_m"], f["up_m"]]) for f in truth["frames"]}
    s, shape_rms, abs_rms = _similarity_to(inliers, by_frame)
    assert shape_rms < 0.10  # the shape of the model at 640x360: camera centres within 10 cm RMS
    scale_err = abs(s - 1.0)
    sigma = figures["scale_uncertainty_pct"]["value"] / 100
    assert scale_err < 0.01 and scale_err < 3 * sigma + 0.002
    assert abs_rms < 1.0  # absolute placement: bounded by the GPS bias
    R_true = {f["index"]: f["R_world_from_camera"] for f in truth["frames"]}
    angles = [_angle_deg(c["R_world_from_camera"], R_true[c["frame"]]) for c in inliers]
    print(f"rotation error: median {np.median(angles):.3f}, max {max(angles):.3f} deg")
    assert max(angles) < 2.0
    scale = SfmScale.load(ds).to_json()
    assert {"gps", "barometer", "gnss_velocity", "attitude_gravity"} <= set(scale["scale_sources"])
    assert len(scale["inlier_frames"]) == len(inliers)
    assert ds.has("sfm/model") and ds.has("figures/sfm_cloud.png")


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
def test_model_built_on_the_logged_poses_matches_the_true_cameras(rendered_sfm, tmp_path):
    """The fallback for flights that incremental mapping folds (sfm.rebuild_on_log, forced here
    with "always"): every frame placed at its logged pose, the tracks triangulated and adjusted
    with the positions as priors; the shape comes from the images, not the log's 0.3 m noise."""
    import shutil

    from uvrsab_gcs.stages import run_stages

    ds0, _, truth, _ = rendered_sfm
    shutil.copytree(ds0.root, tmp_path / "ds")
    ds = FlightDataset(tmp_path / "ds")
    entry = run_stages(ds, ["sfm"], {"sfm": {"num_threads": 1, "rebuild_on_log": "always"}}, stages=_stages(),
                       force=True)["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    assert any("built on the log's poses" in n for n in entry["notes"]), entry["notes"]
    inliers = [c for c in SfmCameras.load(ds).records() if c["inlier"]]
    assert len(inliers) >= 0.75 * len(ds.frames())
    by_frame = {f["index"]: np.array([f["east_m"], f["north_m"], f["up_m"]]) for f in truth["frames"]}
    s, shape_rms, abs_rms = _similarity_to(inliers, by_frame)
    frames = {f.index: f for f in ds.frames()}
    logged = [dict(zip(("frame", "east_m", "north_m", "up_m"), (c["frame"], *frames[c["frame"]].pose.enu_m)))
              for c in inliers]
    _, log_shape_rms, _ = _similarity_to(logged, by_frame)
    print(f"built on the log: shape {shape_rms:.3f} m (the log's own {log_shape_rms:.3f} m), scale {s:.4f}")
    assert shape_rms < 0.10 and shape_rms < 0.5 * log_shape_rms
    assert abs(s - 1.0) < 0.01 and abs_rms < 1.0
    R_true = {f["index"]: f["R_world_from_camera"] for f in truth["frames"]}
    assert max(_angle_deg(c["R_world_from_camera"], R_true[c["frame"]]) for c in inliers) < 2.0


def test_rebuild_setting_is_checked(tmp_path):
    from plugins.sfm import SfmSettings, place_or_rebuild

    with pytest.raises(ValueError, match="rebuild_on_log must be auto, always or never"):
        place_or_rebuild(tmp_path, [], [], SfmSettings(rebuild_on_log="sometimes"), None, None)


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
def test_rendered_flight_point_cloud(rendered_sfm):
    """The sparse cloud sits on the true facades of the gap, and their separation is the true gap."""
    o3d = pytest.importorskip("open3d")
    ds, results, truth, world = rendered_sfm
    pc = o3d.io.read_point_cloud(str(ds.path(SfmCloud.FILE)))
    pts = np.asarray(pc.points)
    assert len(pts) == results["stages"]["sfm"]["figures"]["points"]["value"] > 500
    pair = world["pairs"][0]
    (a0, a1), (b0, b1) = (np.asarray(pair["facades"][k], float) for k in pair["buildings"])
    normal = np.array([-(a1 - a0)[1], (a1 - a0)[0]]) / np.linalg.norm(a1 - a0)
    off_a = (pts[:, :2] - a0) @ normal  # signed distance from facade A's line
    gap_true = float((b0 - a0) @ normal)
    near_a, near_b = np.abs(off_a) < 0.3, np.abs(off_a - gap_true) < 0.3
    assert (near_a | near_b).mean() > 0.3
    gap_cloud = abs(float(np.median(off_a[near_b]) - np.median(off_a[near_a])))
    assert gap_cloud == pytest.approx(abs(pair["gap_m"]), rel=0.03)


@pytest.mark.slow
@pytest.mark.sfm
def test_strecha_fountain_scale(shared_data, tmp_path):
    from strecha_data import strecha_dataset
    from uvrsab_gcs.stages import run_stages

    scene = shared_data / "strecha" / "fountain-P11"
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent")
    ds, cams = strecha_dataset(scene, tmp_path / "fountain", gps_sigma_m=0.3, seed=1)
    results = run_stages(ds, ["sfm"], stages=_stages(),
                         settings={"sfm": {"gps_sigma_m": 0.3, "gps_vertical_sigma_m": 0.3, "max_image_px": 1024}})
    entry = results["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    assert entry["figures"]["registered_frames"]["value"] == 11
    est = SfmCameras.load(ds).records()
    names = sorted(cams)
    by_frame = {i: cams[n]["C"] for i, n in enumerate(names)}
    s, shape_rms, _ = _similarity_to(est, by_frame)
    assert shape_rms < 0.02  # metres, spread 4.7 m
    sigma = entry["figures"]["scale_uncertainty_pct"]["value"] / 100
    # GPS alone at 0.3 m over an 11-photo arc: a few percent, and the reported uncertainty covers it
    assert abs(s - 1.0) < 3 * sigma and sigma < 0.06
    assert SfmScale.load(ds).scale_sources == ["gps", "gps_altitude"]


# ---------------------------------------------------------------------------------------------
# bad input: recorded failures with what to try


def _tiny_dataset(tmp_path, n=3, positions=True):
    from strecha_data import camera_json

    rng = np.random.default_rng(0)
    ds = FlightDataset.create(tmp_path / "tiny", capture={"mode": "frontal"})
    images = [(f"f{i}.jpg", (rng.random((120, 160, 3)) * 255).astype(np.uint8)) for i in range(n)]
    poses = [{"east_m": float(i), "north_m": 0.0, "up_m": 5.0, "has_position": positions} for i in range(n)]
    ds.write_frames(images, poses=poses)
    ds.write_json("camera.json", camera_json(np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]]), (160, 120)))
    return ds


@pytest.mark.sfm
def test_too_few_frames_is_a_recorded_failure(tmp_path):
    from uvrsab_gcs.stages import run_stages

    ds = _tiny_dataset(tmp_path, n=3)
    entry = run_stages(ds, ["sfm"], stages=_stages())["stages"]["sfm"]
    assert entry["status"] == "failed" and "only 3 frames" in entry["error"] and "--fps" in entry["error"]
    assert entry["figures"] == {} and not SfmScale.exists(ds)


@pytest.mark.sfm
def test_no_positions_is_a_recorded_failure(tmp_path):
    from uvrsab_gcs.stages import run_stages

    ds = _tiny_dataset(tmp_path, n=6, positions=False)
    entry = run_stages(ds, ["sfm"], stages=_stages())["stages"]["sfm"]
    assert entry["status"] == "failed" and "logged position" in entry["error"]
    assert not SfmCameras.exists(ds)


@pytest.mark.sfm
def test_unregistrable_frames_are_a_recorded_failure(tmp_path):
    """Noise images: nothing matches, so nothing is measured."""
    from uvrsab_gcs.stages import run_stages

    ds = _tiny_dataset(tmp_path, n=6)
    entry = run_stages(ds, ["sfm"], stages=_stages())["stages"]["sfm"]
    assert entry["status"] == "failed" and "registered" in entry["error"] and "try" in entry["error"]
    assert entry["figures"] == {} and not ds.has("sfm/model")


def test_frames_registered_by_two_models_count_once():
    """Two SfM models that registered some of the same frames (as a held-out flight's did: 105
    'inlier frames' of 99, 94 registered): each frame is counted once, inlier when some placement
    agrees with the log, and inlier_frames <= registered_frames <= frames."""
    from types import SimpleNamespace

    import plugins.sfm as sfm

    frames = [SimpleNamespace(index=i, file=f"frames/frame_{i:06d}.jpg", t_s=0.5 * i) for i in range(30)]

    def placed(model, idx, bad):
        fused = SimpleNamespace(scale=1.0, R=np.eye(3), t=np.zeros(3), scale_sigma_rel=0.001,
                                inliers=np.array([i not in bad for i in idx]), residual_m=0.2, chi2_dof=1.0,
                                time_shift_s=0.0, sources=["gps"], per_source_scale={},
                                rejected_reasons={k: "far from the log" for k, i in enumerate(idx) if i in bad},
                                track_frame_sigma_m=math.nan, track_walk_m2_s=math.nan)
        return sfm.PlacedModel(model, None, [frames[i] for i in idx], np.zeros((len(idx), 3)),
                               np.tile(np.eye(3), (len(idx), 1, 1)), fused, [f"{i:05d}.jpg" for i in idx])

    # model 0: frames 0..23, 3 rejected; model 1: frames 14..27 (10 shared), frame 2 is not in it
    models = [placed(0, list(range(0, 24)), {2, 20, 21}), placed(1, list(range(14, 28)), {15, 26})]
    cameras = sfm.merge_placements([c for p in models for c in sfm.cameras_enu(p.frames, p.centres, p.R_cams,
                                                                                p.fused, p.model)])
    record = sfm.scale_record(models, frames, 2)
    registered = {c["file"] for c in cameras}
    assert len(cameras) == len(registered) == 28
    assert len(record["inlier_frames"]) == len(set(record["inlier_frames"])) == sum(c["inlier"] for c in cameras)
    assert len(record["inlier_frames"]) <= len(registered) <= len(frames)
    # 20 and 21 agree in model 1, 15 in model 0: only 2 and 26 agree nowhere
    assert sorted(r["frame"] for r in record["rejected_frames"]) == [2, 26]
    assert len(record["inlier_frames"]) == 26
    assert sfm._agreeing(models) == 26
