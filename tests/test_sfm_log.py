"""The sfm stage's scale from a full flight log (GPS, barometer, GNSS velocity) against GPS alone,
on simulated flights through known cameras (tests/flight_log_sim.py); the camera centres
themselves, in another similarity, are the "model", so no pycolmap is needed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flight_log_sim import LogNoise, flight_path, gps_only, log_frames, simulated_log
from plugins.sfm import SfmSettings, align, log_measurements, place_in_enu
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale

S_TRUE = 0.37  # metres per model unit


def _arc(n=11, radius_m=8.0, step_m=1.7):
    """A short photo track like Strecha's fountain-P11: n centres on an arc, step_m apart, level."""
    a = np.arange(n) * step_m / radius_m
    return np.column_stack([radius_m * np.sin(a), radius_m * (1 - np.cos(a)), 3.0 + 0.05 * np.sin(3 * a)])


def _model(enu):
    R = align._rotvec_to_R(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]) * math.radians(70))
    t = np.array([3.0, -1.0, 10.0])
    centres = ((enu - t) @ R) / S_TRUE
    R_cams = np.array([R.T @ align.world_from_camera(90.0, 0.0) for _ in enu])
    return centres, R_cams


def _fits(enu, centres, R_cams, sigma_m, seeds, noise=LogNoise()):
    settings = SfmSettings(gps_sigma_m=sigma_m, gps_vertical_sigma_m=sigma_m)  # barometer, velocity: defaults
    out = []
    for seed in seeds:
        table, photo_t = simulated_log(enu, LogNoise(**{**noise.__dict__, "gps_sigma_m": sigma_m}), seed)
        pair = []
        for tab, given in ((gps_only(table), None), (table, table)):
            frames, vertical = log_frames(tab, photo_t)
            pair.append(place_in_enu(centres, R_cams, log_measurements(frames, settings, vertical, given), settings))
        out.append(pair)
    return out


def test_simulated_log_flies_through_the_centres():
    enu = _arc()
    noise = LogNoise(gps_sigma_m=0.0, baro_sigma_m=0.0, velocity_sigma_m_s=0.0, baro_offset_m=-0.8)
    ts, pos, vel, photo_t = flight_path(enu, noise)
    assert np.abs(vel).max() <= noise.speed_m_s * (1 + 1e-6)
    table, photo_t = simulated_log(enu, noise, 0)
    frames, vertical = log_frames(table, photo_t)
    assert vertical.startswith("alt_rel_m")
    logged = np.array([f.pose.enu_m for f in frames])
    # positions from the log as ingest reads it: the centres, moved by the local frame's origin (the first fix)
    # and by the barometer's offset in height
    assert np.allclose(logged - logged[0], enu - enu[0], atol=2e-3)
    track, seg = align.integrated_track(table.t_s, np.column_stack([table["vel_e_m_s"], table["vel_n_m_s"],
                                                                    -table["vel_d_m_s"]]), photo_t)
    assert (seg == 0).all() and np.allclose(track - track[0], enu - enu[0], atol=5e-3)


def test_track_whiteners_are_the_random_walks_inverse_covariance():
    m = align.Measurements(enu_m=np.zeros((3, 3)), sigma_enu_m=np.ones((3, 3)), track_t_s=np.array([10.0, 11.0, 13.0]),
                           track_walk_m2_s=0.01, track_white_m=0.02)
    (W,) = m.track_whiteners([np.arange(3)])
    tau = np.array([0.0, 1.0, 3.0])
    cov = 0.01 * np.minimum.outer(tau, tau) + 0.02 ** 2 * np.eye(3)
    assert np.allclose(W.T @ W, np.linalg.inv(cov))


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_the_full_log_scales_a_short_track_far_better_than_gps_alone_and_says_how_well():
    enu = _arc()
    centres, R_cams = _model(enu)
    fits = _fits(enu, centres, R_cams, 0.3, range(24))
    err_gps = np.array([g.scale / S_TRUE - 1 for g, _ in fits])
    err = np.array([f.scale / S_TRUE - 1 for _, f in fits])
    sig = np.array([f.scale_sigma_rel for _, f in fits])
    assert all(g.sources == ["gps", "gps_altitude"] for g, _ in fits)
    assert all(f.sources == ["gps", "barometer", "gnss_velocity"] for _, f in fits)
    # GPS alone is at its Cramer-Rao bound (0.3 m over an arc of 17 m: about 1.6 % rms)
    bound = 0.3 / np.sqrt(np.sum((enu - enu.mean(axis=0)) ** 2))
    assert 0.7 * bound < np.sqrt(np.mean(err_gps ** 2)) < 1.3 * bound
    # the velocity integrated between the photos carries the scale: about three times better
    assert np.mean(np.abs(err)) < 0.5 * np.mean(np.abs(err_gps))
    assert np.mean(np.abs(err)) < 0.008
    # and the stage's own 1 sigma says so: the errors over it have unit spread (the velocity's
    # error is a random walk; weighted as independent per frame it claimed half its error)
    z = err / sig
    assert 0.7 < np.sqrt(np.mean(z ** 2)) < 1.4
    assert all(f.track_frame_sigma_m == pytest.approx(SfmSettings().centre_sigma_m) for _, f in fits)


def test_a_bent_model_is_found_by_the_track_and_its_scale_uncertainty_still_covers_it():
    """Centres 8 cm off at random (a model bent by its own drift): the track's residuals say the
    model's per-frame error is larger than the setting (2 cm), the stage estimates it, and the
    scale's 1 sigma still covers the errors against the bent model's own best scale."""
    enu = _arc(n=19, step_m=3.0, radius_m=12.0)
    centres, R_cams = _model(enu)
    rng = np.random.default_rng(5)
    bent = centres + rng.normal(size=centres.shape) * 0.08 / S_TRUE
    fits = _fits(enu, bent, R_cams, 0.3, range(8))
    frame_sigma = np.array([f.track_frame_sigma_m for _, f in fits])
    assert 0.06 < np.median(frame_sigma) < 0.10
    s_shape = align.umeyama(bent, enu)[0]  # the bent model's own best scale on the true centres
    err = np.array([f.scale / s_shape - 1 for _, f in fits])
    assert np.sqrt(np.mean((err / np.array([f.scale_sigma_rel for _, f in fits])) ** 2)) < 1.3
    assert np.mean(np.abs(err)) < 0.004


@pytest.mark.slow
@pytest.mark.sfm
def test_strecha_fountain_with_a_full_log_through_the_dataset(shared_data, tmp_path):
    """The stage itself on fountain-P11's photos, the simulated log stored as ingest stores a
    real one (telemetry.npz, the photos' poses from it with their log times): it uses the
    barometer and the integrated velocity, and its scale is as good as its 1 sigma says."""
    import cv2

    from flight_log_sim import STRECHA_TO_ENU
    from strecha_data import camera_json, gt_cameras
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import Capture, local_frame_for, poses_at
    from uvrsab_gcs.stages import discover_stages, run_stages

    scene = shared_data / "strecha" / "fountain-P11"
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent")
    cams = gt_cameras(scene)
    names = sorted(cams)
    enu = np.array([cams[n]["C"] for n in names]) @ STRECHA_TO_ENU.T
    table, photo_t = simulated_log(enu, LogNoise(gps_sigma_m=0.3), 2001)
    poses, _ = poses_at(table, photo_t, local_frame_for(Capture(), table))
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal", "site": None, "buildings": []})
    ds.write_frames([(n, cv2.imread(str(scene / "images" / n))) for n in names], poses=poses, times_s=list(photo_t))
    ds.write_json("camera.json", camera_json(cams[names[0]]["K"], cams[names[0]]["size_px"]), by="ingest")
    ds.write_arrays("telemetry.npz", by="ingest", **table.to_arrays())
    stages, _ = discover_stages()
    entry = run_stages(ds, ["sfm"], stages=stages, settings={"sfm": {
        "gps_sigma_m": 0.3, "gps_vertical_sigma_m": 0.3, "max_image_px": 1024, "densify": "never"}})["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    scale = SfmScale.load(ds).to_json()
    assert scale["scale_sources"] == ["gps", "barometer", "gnss_velocity"]
    est = SfmCameras.load(ds).records()
    assert len(est) == 11
    placed = np.array([[c["east_m"], c["north_m"], c["up_m"]] for c in est])
    s = align.umeyama(placed, enu[[c["frame"] for c in est]])[0]
    sigma = scale["scale_uncertainty_pct"] / 100
    # GPS alone here: 1.4 % mean (its bound); the full log: about 0.5 %, which its 1 sigma covers
    assert 0.003 < sigma < 0.012 and abs(1 / s - 1) < 3 * sigma
