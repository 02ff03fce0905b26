"""Self-calibration in the sfm stage (plugins/sfm/selfcal.py) and the refined camera the later
stages read (sfm/camera_refined.json through FlightDataset.camera()).

Fast: synthetic reconstructions built in pycolmap from known cameras and points (observations
made with the true focal length, the camera file's 3 % off): a scene with depth seen from an arc
gives back the true focal length; a flat wall seen square on is degenerate and keeps the nominal
camera with a widened scale uncertainty; a calibrated camera file is held fixed; the dataset
returns the refined camera. Slow: a rendered in-between flight with a 3 % wrong camera file (the
gap and the focal length against the renderer's) and Strecha's fountain-P11 with a 5 % wrong
focal length (against its ground-truth K and cameras)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from plugins.sfm import SfmSettings, calibrate_placed, camera_figures, camera_record, refines_intrinsics, selfcal
from plugins.sfm import with_focal_uncertainty
from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.dataset import FlightDataset

W, H = 640, 480
K_TRUE = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def _k_scaled(factor: float) -> np.ndarray:
    K = K_TRUE.copy()
    K[0, 0] *= factor
    K[1, 1] *= factor
    return K


def _look_at(C: np.ndarray, target: np.ndarray) -> np.ndarray:
    """R_world_from_camera (x right, y down, z forward) of a level camera at C looking at target."""
    z = (target - C) / np.linalg.norm(target - C)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _reconstruction(X: np.ndarray, poses, K_given: np.ndarray, rng, noise_px: float = 0.5):
    """A pycolmap model at the true poses and (1 cm noisy) points, observed through K_TRUE with
    pixel noise, its camera set to ``K_given`` (what a wrong camera file gives the mapper)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(
        model="PINHOLE", width=W, height=H, camera_id=1,
        params=[K_given[0, 0], K_given[1, 1], K_given[0, 2] + 0.5, K_given[1, 2] + 0.5]))
    return observed(rec, X, poses, lambda Xc: Xc[:, :2] / Xc[:, 2:] * K_TRUE[0, 0] + K_TRUE[:2, 2] + 0.5, rng, noise_px)


def observed(rec, X: np.ndarray, poses, project, rng, noise_px: float, size_px=(W, H)):
    """``rec`` (its camera 1 added) with an image per pose (R_wc, C) observing the points ``X``
    through ``project`` (camera coordinates to pixels) with pixel noise, and the points seen twice
    or more as tracks (1 cm noisy)."""
    import pycolmap

    width, height = size_px
    seen: dict[int, list] = {}
    for i, (R_wc, C) in enumerate(poses):
        Xc = (X - C) @ R_wc
        uv = project(Xc) + rng.normal(size=(len(X), 2)) * noise_px
        vis = np.flatnonzero((Xc[:, 2] > 0.1) & (uv[:, 0] > 0) & (uv[:, 0] < width) & (uv[:, 1] > 0)
                            & (uv[:, 1] < height))
        image = pycolmap.Image(name=f"{i:05d}.jpg", camera_id=1, image_id=i + 1,
                               points2D=pycolmap.Point2DList([pycolmap.Point2D(uv[j]) for j in vis]))
        image.frame_id = i + 1
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(R_wc.T), -R_wc.T @ C))
        for k, j in enumerate(vis):
            seen.setdefault(int(j), []).append((i + 1, k))
    for j, elements in seen.items():
        if len(elements) >= 2:
            track = pycolmap.Track()
            for image_id, k in elements:
                track.add_element(image_id, k)
            rec.add_point3D(X[j] + rng.normal(size=3) * 0.01, track, np.zeros(3, np.uint8))
    rec.update_point_3d_errors()
    return rec


def _arc_scene(rng, n_frames: int = 10, n_points: int = 400):
    """A box of points 8 x 8 x 4 m seen from an arc of 80 degrees, 12 m away."""
    X = rng.uniform([-4, -4, -2], [4, 4, 2], size=(n_points, 3))
    poses = []
    for a in np.radians(np.linspace(-40, 40, n_frames)):
        C = np.array([12 * math.sin(a), -12 * math.cos(a), 1.0 + rng.normal() * 0.3])
        poses.append((_look_at(C, np.zeros(3)), C))
    return X, poses


def _flat_wall_scene(rng, n_frames: int = 10, n_points: int = 400):
    """A flat wall 10 m ahead, the camera sliding along it, looking square on."""
    X = np.column_stack([rng.uniform(-6, 6, n_points), np.full(n_points, 10.0), rng.uniform(-3, 3, n_points)])
    poses = []
    for k in range(n_frames):
        C = np.array([-3.0 + 0.6 * k, 0.0, 0.2 * (k % 2)])
        poses.append((_look_at(C, C + np.array([0.0, 1.0, 0.0])), C))
    return X, poses


def test_a_scene_with_depth_gives_back_the_true_focal_length():
    rng = np.random.default_rng(0)
    K_given = _k_scaled(1.03)
    rec = _reconstruction(*_arc_scene(rng), K_given, rng)
    res = selfcal.self_calibrate([rec], selfcal.Nominal(K_given, (0.0,) * 5), 1.0, selfcal.SelfCalOptions())
    assert res.source == "refined", res.degenerate_reason
    assert res.focal_px == pytest.approx(500.0, rel=0.002)  # from 515 px
    assert 0 < res.focal_sigma_px < 0.01 * res.focal_px
    assert abs(res.focal_px - 500.0) < 4 * res.focal_sigma_px + 0.5
    assert abs(res.distortion[0]) < 0.01 and res.camera_model == "RADIAL"  # no distortion in the observations
    assert abs(res.checks["focal_restart_px"] - res.focal_px) < 0.01 * res.focal_px


def test_a_flat_wall_seen_square_on_keeps_the_nominal_camera_with_a_note_and_a_wider_sigma():
    rng = np.random.default_rng(1)
    K_given = _k_scaled(1.03)
    rec = _reconstruction(*_flat_wall_scene(rng), K_given, rng)
    opts = selfcal.SelfCalOptions(nominal_focal_sigma_pct=5.0)
    res = selfcal.self_calibrate([rec], selfcal.Nominal(K_given, (0.0,) * 5), 1.0, opts)
    assert res.source == "nominal"
    assert "flat scene seen straight on" in res.degenerate_reason, res.degenerate_reason
    assert np.allclose(res.K, K_given) and res.focal_sigma_px == pytest.approx(0.05 * 515.0)
    assert res.notes and "self-calibration not kept" in res.notes[0]
    # the scale's 1-sigma counts the nominal focal length's 5 %
    record = {"scale_uncertainty_pct": 0.5, "models": [{"scale_uncertainty_pct": 0.5}]}
    widened = with_focal_uncertainty(record, res)
    assert widened["scale_uncertainty_pct"] == pytest.approx(math.hypot(0.5, 5.0))
    cam = camera_record(res, selfcal.Nominal(K_given, (0.0,) * 5), (W, H))
    figures = camera_figures(cam)
    assert figures["intrinsics_source"].value == "nominal" and figures["focal_px"].provenance == "assumed"
    assert figures["focal_change_pct"].value == 0.0 and "flat scene" in figures["focal_px"].source


def test_too_few_frames_keep_the_nominal_camera():
    rng = np.random.default_rng(2)
    K_given = _k_scaled(1.03)
    rec = _reconstruction(*_arc_scene(rng, n_frames=5), K_given, rng)
    res = selfcal.self_calibrate([rec], selfcal.Nominal(K_given, (0.0,) * 5), 1.0, selfcal.SelfCalOptions(min_frames=8))
    assert res.source == "nominal" and "only 5 registered frames" in res.degenerate_reason


def _inputs(calibrated: bool, sigma_pct=None):
    from plugins.sfm import SfmInputs

    K = _k_scaled(1.03)
    return SfmInputs(K, (W, H), [0.0] * 5, False, None, None, None, calibrated=calibrated,
                     nominal=selfcal.Nominal(K, (0.0,) * 5), focal_sigma_pct=sigma_pct)


def test_a_calibrated_camera_is_held_fixed():
    assert not refines_intrinsics(SfmSettings(), calibrated=True)
    assert refines_intrinsics(SfmSettings(), calibrated=False)
    assert refines_intrinsics(SfmSettings(intrinsics="refine"), calibrated=True)
    assert not refines_intrinsics(SfmSettings(intrinsics="fixed"), calibrated=False)
    inp = _inputs(calibrated=True, sigma_pct=0.1)
    cal, placed, notes = calibrate_placed([], [], [], inp, 1.0, SfmSettings(), refine=False, timings={})
    assert cal.source == "calibrated" and placed == [] and notes == [] and np.array_equal(cal.K, inp.K)
    assert cal.focal_sigma_px == pytest.approx(0.001 * 515.0)
    rec = camera_record(cal, inp.nominal, (W, H))
    assert rec.intrinsics_source == "calibrated" and rec.focal_change_pct == 0.0
    assert camera_figures(rec)["focal_px"].provenance == "assumed"
    with pytest.raises(ValueError, match="sfm.intrinsics must be auto, refine or fixed"):
        refines_intrinsics(SfmSettings(intrinsics="guess"), calibrated=False)


def _dataset(tmp_path, undistorted=False) -> FlightDataset:
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal"})
    K = _k_scaled(1.03)
    ds.write_json("camera.json", {
        "name": "test", "sensor_width_mm": 6.4, "sensor_height_mm": 4.8, "focal_length_mm": 6.4 * 515.0 / 640,
        "image_width_px": 1280, "image_height_px": 960, "video_width_px": 640, "video_height_px": 480,
        "distortion": [-0.1, 0.01, 0, 0, 0], "frame_width_px": W, "frame_height_px": H, "K": K.tolist(),
        "camera_mode": "video", "undistorted": undistorted, "calibrated": False}, by="ingest")
    return ds


def test_the_dataset_gives_the_refined_camera_once_sfm_wrote_it(tmp_path):
    ds = _dataset(tmp_path)
    cam, K, size = ds.camera()
    assert K[0, 0] == pytest.approx(515.0) and cam.distortion[0] == -0.1 and size == (W, H)
    res = selfcal.SelfCalResult("refined", np.array([[501.0, 0, 322.0], [0, 499.0, 238.5], [0, 0, 1]]),
                                (-0.05, 0.004, 0.0, 0.0, 0.0), 0.8, "RADIAL")
    refined = camera_record(res, selfcal.Nominal(_k_scaled(1.03), (-0.1, 0.01, 0, 0, 0)), (W, H))
    assert refined.focal_change_pct == pytest.approx(100 * (500.0 / 515.0 - 1), abs=1e-3)
    refined.save(ds)
    cam, K, size = ds.camera()
    assert np.allclose(K, refined.K) and cam.distortion == (-0.05, 0.004, 0.0, 0.0, 0.0)
    # the Camera agrees with K at the frames' size (its focal length and principal point at 1280 px)
    assert np.allclose(cam.intrinsics("video", W, H), [[500.0, 0, 322.0], [0, 500.0, 238.5], [0, 0, 1]])
    assert cam.focal_length_mm == pytest.approx(6.4 * 500.0 / 640)
    assert "refined by the sfm stage" in cam.sources["focal_length"]
    nominal, K_nom, _ = ds.camera(nominal=True)
    assert K_nom[0, 0] == pytest.approx(515.0) and nominal.distortion[0] == -0.1
    assert CameraRefined.load(ds).intrinsics_source == "refined"


def test_undistorted_frames_have_no_distortion_and_a_stale_refinement_is_refused(tmp_path):
    from uvrsab_gcs.errors import UserError

    ds = _dataset(tmp_path, undistorted=True)
    assert ds.camera()[0].distortion == (0.0,) * 5 and ds.camera(nominal=True)[0].distortion == (0.0,) * 5
    res = selfcal.SelfCalResult("refined", _k_scaled(1.0), (0.0,) * 5, 0.8, "RADIAL")
    camera_record(res, selfcal.Nominal(_k_scaled(1.03), (0.0,) * 5), (320, 240)).save(ds)
    with pytest.raises(UserError, match="run the sfm stage again"):
        ds.camera()


def test_no_stage_reads_camera_json_itself():
    """Every stage takes the camera from FlightDataset.camera(); only sfm reads camera.json (its nominal start)."""
    from pathlib import Path

    plugins = Path(__file__).resolve().parents[1] / "plugins"
    for path in plugins.rglob("*.py"):
        text = path.read_text()
        if path.parts[-2] == "sfm":
            continue
        assert 'read_json("camera.json")' not in text and "camera.json\").read" not in text, path
    for stage in ("distance/edges.py", "roof_area/__init__.py", "stitch/__init__.py", "roof_mask/__init__.py"):
        assert "ds.camera()" in (plugins / stage).read_text(), stage


# ---------------------------------------------------------------------------------------------
# slow: a rendered flight and real photographs


def _scale_focal(ds: FlightDataset, factor: float) -> None:
    d = ds.read_json("camera.json")
    d["K"][0][0] *= factor
    d["K"][1][1] *= factor
    if d.get("focal_length_mm"):
        d["focal_length_mm"] *= factor
    ds.write_json("camera.json", d, by="ingest")


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
def test_rendered_in_between_flight_with_a_camera_file_3_pct_off(tmp_path):
    """45 frames of 640x360 along the demo gap; the camera file's focal length 3 % over the
    renderer's. Held fixed that reads the gap 2.9 % short; refined, the focal length comes back
    within 1 % of the truth (-0.09 % measured, its 1-sigma 0.5 %) and the gap within 2 % (+1.1 %
    measured: no longer the focal length's error but the planes' own), inside 3 reported sigma."""
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.stages import run_stages

    flight = tmp_path / "flight"
    synthetic_flight(None, "in-between", ["A", "B"], flight,
                     FlightSettings(fps=3.0, width_px=640, height_px=360, max_frames=45))
    ingest_video(flight / "video.mp4", flight / "flight.tlog", tmp_path / "ds",
                 capture_from_options(mission=flight / "mission.json"), subtitle=flight / "flight.SRT")
    ds = FlightDataset(tmp_path / "ds")
    _scale_focal(ds, 1.03)
    stages = run_stages(ds, ["distance"], settings={"sfm": {"num_threads": 1}})["stages"]
    sfm = stages["sfm"]
    assert sfm["status"] == "ok", sfm.get("error")
    world = json.loads((flight / "truth.json").read_text())
    f_true, gap_true = world["camera"]["true"]["focal_px"], world["pairs"][0]["gap_m"]
    refined = CameraRefined.load(ds)
    print(f"focal {refined.focal_px:.2f} px (true {f_true:.2f}, sigma {refined.focal_sigma_px}), "
          f"gap {stages['distance']['figures']['gap_m']['value']} (true {gap_true:.4f})")
    assert refined.intrinsics_source == "refined", refined.degenerate_reason
    # forward motion down the gap: the focal length is known to about 0.6 % (1 sigma) from this flight
    assert refined.focal_px == pytest.approx(f_true, rel=0.01)
    assert abs(refined.focal_px - f_true) < 2 * refined.focal_sigma_px
    assert sfm["figures"]["intrinsics_source"]["value"] == "refined"
    assert sfm["figures"]["focal_change_pct"]["value"] == pytest.approx(100 * (refined.focal_px / (1.03 * f_true) - 1),
                                                                       abs=0.01)
    assert {"focal_px", "focal_change_pct", "k1", "k2"} <= set(sfm["figures"])
    assert np.allclose(ds.camera()[1], refined.K)
    gap = stages["distance"]
    assert gap["status"] == "ok", gap.get("error")
    g, u = gap["figures"]["gap_m"]["value"], gap["figures"]["uncertainty_m"]["value"]
    print(f"gap {g} +- {u} m")
    assert abs(g - gap_true) < 0.02 * gap_true and abs(g - gap_true) < 3 * u


@pytest.mark.slow
@pytest.mark.sfm
@pytest.mark.realdata
def test_strecha_fountain_with_the_focal_length_5_pct_off(shared_data, tmp_path):
    """Real photographs (fountain-P11, GPS 0.3 m as the log), camera.json's focal length 5 % over
    the ground-truth K and no distortion given: the refined focal length within 0.5 % of the
    truth, and the model placed on the true centres measures the distances between the walls
    (the same tracks triangulated with the true cameras) within 0.5 %."""
    import pycolmap

    from plugins.sfm.align import apply, umeyama
    from plugins.sfm.reconstruct import scale_for
    from strecha_data import reference_points, strecha_dataset, wall_planes
    from uvrsab_gcs.artefacts.reconstruction import SfmCameras
    from uvrsab_gcs.stages import discover_stages, run_stages
    from wall_geometry import assign_to_planes, model_tracks, plane_distances

    scene = shared_data / "strecha" / "fountain-P11"
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent (the Strecha photographs are not on this machine)")
    ds, cams = strecha_dataset(scene, tmp_path / "fountain", gps_sigma_m=0.3, seed=2)
    _scale_focal(ds, 1.05)
    stages, _ = discover_stages()
    entry = run_stages(ds, ["sfm"], stages=stages,
                       settings={"sfm": {"gps_sigma_m": 0.3, "gps_vertical_sigma_m": 0.3}})["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    true = [cams[n] for n in sorted(cams)]
    f_true = 0.5 * (true[0]["K"][0, 0] + true[0]["K"][1, 1])
    refined = CameraRefined.load(ds)
    assert refined.intrinsics_source == "refined", refined.degenerate_reason
    assert refined.focal_px == pytest.approx(f_true, rel=0.005)
    assert refined.focal_change_pct == pytest.approx(100 * (1 / 1.05 - 1), abs=0.6)
    names = [f"{i:05d}.jpg" for i in range(len(true))]
    rec = pycolmap.Reconstruction(str(ds.path("sfm/model")))
    xyz, tracks = model_tracks(rec, names, scale_for(true[0]["size_px"], SfmSettings().max_image_px))
    ref, ok = reference_points(tracks, true)
    xyz, ref = xyz[ok], ref[ok]
    C_true = np.array([c["C"] for c in true])
    walls, tol = wall_planes(ref, C_true)
    groups = [g for g in assign_to_planes(ref, walls, ref, tol, 10 * tol) if len(g) >= 30]
    ref_d = plane_distances(ref, groups)
    far = [k for k, d in enumerate(ref_d) if d["metres"] >= 0.3]
    assert len(far) >= 2
    cams_enu = {c["frame"]: c for c in SfmCameras.load(ds).records()}
    est = np.array([[cams_enu[f.index][k] for k in ("east_m", "north_m", "up_m")] for f in ds.frames()])
    s_fix, R, t = umeyama(est, C_true)
    shape = plane_distances(apply(s_fix, R, t, xyz), groups)
    errors = [shape[k]["metres"] / ref_d[k]["metres"] - 1 for k in far]
    print("wall distance errors %:", [round(100 * e, 3) for e in errors])
    assert max(abs(e) for e in errors) < 0.005


def test_copy_of_a_reconstruction_is_independent():
    """self_calibrate's fallback relies on pycolmap.Reconstruction(rec) being a deep copy."""
    rng = np.random.default_rng(3)
    rec = _reconstruction(*_arc_scene(rng, n_frames=4, n_points=50), K_TRUE, rng)
    copy = selfcal.copy_reconstruction(rec)
    selfcal.set_camera(rec.cameras[1], "RADIAL", [400.0, 320.5, 240.5, 0.0, 0.0])
    assert copy.cameras[1].model_name == "PINHOLE" and copy.cameras[1].params[0] == pytest.approx(500.0)
