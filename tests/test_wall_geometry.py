"""tests/wall_geometry.py on a synthetic courtyard with a known answer: three walls (two facing
each other 6 m apart, one across the end), points on them seen by known cameras with pixel
noise; triangulated, the planes found again, and their distances measured."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wall_geometry import (assign_to_planes, dominant_planes, pad_tracks, plane_distances, projection,
                           triangulate)
from uvrsab_gcs.artefacts.reconstruction import SfmCameras

K = np.array([[1000.0, 0, 640], [0, 1000.0, 480], [0, 0, 1]])


def _courtyard(rng, n_per_wall=600):
    """Walls x=0 and x=6 (y 0..8, z 0..4) and y=8 (x 0..6), plus 150 scattered points."""
    a = np.column_stack([np.zeros(n_per_wall), rng.uniform(0, 8, n_per_wall), rng.uniform(0, 4, n_per_wall)])
    b = np.column_stack([np.full(n_per_wall, 6.0), rng.uniform(0, 8, n_per_wall), rng.uniform(0, 4, n_per_wall)])
    c = np.column_stack([rng.uniform(0, 6, n_per_wall), np.full(n_per_wall, 8.0), rng.uniform(0, 4, n_per_wall)])
    clutter = rng.uniform([1, 1, 0], [5, 7, 3], size=(150, 3))
    return np.vstack([a, b, c, clutter])


def _cameras(rng, n=8):
    """Cameras south of the courtyard looking north (+y), a little yawed each."""
    out = []
    for k in range(n):
        yaw = math.radians(rng.uniform(-10, 10))
        fwd = np.array([math.sin(yaw), math.cos(yaw), 0.0])
        right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
        R = np.column_stack([right, [0.0, 0.0, -1.0], fwd])  # camera x right, y down, z forward
        C = np.array([0.5 + 5.0 * k / (n - 1), -8.0 + rng.uniform(-1, 1), 1.5 + rng.uniform(-0.5, 0.5)])
        out.append((R, C))
    return out


def _observe(X, cams, rng, noise_px=0.3):
    P = np.array([projection(K, R, C) for R, C in cams])
    tracks = []
    for x in X:
        views = rng.choice(len(cams), size=rng.integers(2, len(cams) + 1), replace=False)
        obs = []
        for v in sorted(views):
            h = P[v] @ np.append(x, 1.0)
            obs.append((int(v), *(h[:2] / h[2] + rng.normal(size=2) * noise_px)))
        tracks.append(obs)
    return P, tracks


def test_triangulation_from_known_cameras_recovers_the_points():
    rng = np.random.default_rng(3)
    X = _courtyard(rng, 200)
    P, tracks = _observe(X, _cameras(rng), rng)
    tracks.append([(0, 10.0, 20.0)])  # one view: no point
    X_hat, err_px, ok = triangulate(P, *pad_tracks(tracks))
    assert ok[:-1].all() and not ok[-1] and np.isnan(X_hat[-1]).all()
    d = np.linalg.norm(X_hat[:-1] - X, axis=1)
    assert np.median(d) < 0.02 and np.percentile(d, 95) < 0.06  # metres: 8-16 m range, 5 m baseline, 0.3 px
    assert 0.1 < np.median(err_px[:-1]) < 0.5
    # noise-free pixels: exact
    P, tracks = _observe(X[:50], _cameras(rng), rng, noise_px=0.0)
    X_hat, err_px, _ = triangulate(P, *pad_tracks(tracks))
    assert np.abs(X_hat - X[:50]).max() < 1e-6 and err_px.max() < 1e-6


def test_walls_found_and_their_distances_known_and_scaled_by_a_similarity():
    rng = np.random.default_rng(5)
    X = _courtyard(rng)
    P, tracks = _observe(X, _cameras(rng), rng)
    X_hat, _, _ = triangulate(P, *pad_tracks(tracks))
    planes = dominant_planes(X_hat, tol_m=0.05, max_planes=5, min_inliers=200)
    assert len(planes) == 3  # the clutter makes no plane
    normals = np.abs(np.array([p.normal for p in planes]))
    axes = sorted(int(np.argmax(n)) for n in normals)
    assert axes == [0, 0, 1] and normals.max(axis=1).min() > 0.999
    dists = plane_distances(X_hat, [p.inliers for p in planes])
    by_kind = sorted((d["kind"], d["metres"]) for d in dists)
    # x=0 to x=6: 6 m; each side wall to the end wall y=8: (|3 - 0| + |8 - 4|) / 2 = 3.5 m between
    # the walls' centres (these samples' centroids: a few cm either way)
    assert [k for k, _ in by_kind] == ["cross", "cross", "parallel"]
    assert np.allclose([m for _, m in by_kind], [3.5, 3.5, 6.0], atol=0.15)
    par = next(d for d in dists if d["kind"] == "parallel")
    assert par["metres"] == pytest.approx(6.0, abs=0.01)
    # the same point ids in a copy moved by a similarity (scale 1.02): every distance x 1.02
    theta = math.radians(30)
    R = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
    moved = 1.02 * X_hat @ R.T + np.array([100.0, -50.0, 3.0])
    for d0, d1 in zip(dists, plane_distances(moved, [p.inliers for p in planes])):
        assert d1["metres"] / d0["metres"] == pytest.approx(1.02, rel=1e-9)
    # another cloud of the same walls (fewer, different points) is assigned patch by patch
    other = _courtyard(np.random.default_rng(9), 100)
    groups = assign_to_planes(other, planes, X_hat, tol_m=0.05, radius_m=0.5)
    assert all(len(g) >= 90 for g in groups) and sum(len(g) for g in groups) >= 295  # a corner point: the nearer wall
    ref = plane_distances(other, groups)
    assert [d["kind"] for d in ref] == [d["kind"] for d in dists]
    for d0, d1 in zip(dists, ref):  # a cross distance is to the other wall's centroid: where its points are
        assert d1["metres"] == pytest.approx(d0["metres"], abs=0.02 if d0["kind"] == "parallel" else 0.4)


@pytest.mark.slow
@pytest.mark.sfm
def test_strecha_fountain_walls_of_the_sfm_stage(shared_data, tmp_path):
    """The sfm stage on fountain-P11 (its defaults, GPS 0.3 m as the log): its model's wall planes
    against the same tracks triangulated with the true cameras. Placed on the true centres,
    every distance between walls is within 1 %: the shape is right. Placed by the noisy log,
    they are off by the scale's error (GPS alone over an 11-photo arc: a few %), which the
    stage's reported uncertainty covers."""
    import pycolmap

    from plugins.sfm import SfmSettings
    from plugins.sfm.align import apply, umeyama
    from plugins.sfm.reconstruct import scale_for
    from strecha_data import reference_points, strecha_dataset, wall_planes
    from uvrsab_gcs.stages import discover_stages, run_stages
    from wall_geometry import assign_to_planes, model_tracks

    scene = shared_data / "strecha" / "fountain-P11"
    if not scene.is_dir():
        pytest.skip(f"{scene} is absent")
    ds, cams = strecha_dataset(scene, tmp_path / "fountain", gps_sigma_m=0.3, seed=2)
    stages, _ = discover_stages()
    entry = run_stages(ds, ["sfm"], stages=stages,
                       settings={"sfm": {"gps_sigma_m": 0.3, "gps_vertical_sigma_m": 0.3}})["stages"]["sfm"]
    assert entry["status"] == "ok", entry.get("error")
    true = [cams[n] for n in sorted(cams)]
    names = [f"{i:05d}.jpg" for i in range(len(true))]  # the stage's image names: frame order
    rec = pycolmap.Reconstruction(str(ds.path("sfm/model")))  # in ENU, placed by the noisy log
    xyz, tracks = model_tracks(rec, names, scale_for(true[0]["size_px"], SfmSettings().max_image_px))
    ref, ok = reference_points(tracks, true)
    assert ok.mean() > 0.95 and len(xyz) > 1000
    xyz, ref = xyz[ok], ref[ok]
    C_true = np.array([c["C"] for c in true])
    walls, tol = wall_planes(ref, C_true)
    groups = [g for g in assign_to_planes(ref, walls, ref, tol, 10 * tol) if len(g) >= 30]
    assert len(groups) >= 3
    ref_d = plane_distances(ref, groups)
    far = [k for k, d in enumerate(ref_d) if d["metres"] >= 0.3]
    assert len(far) >= 2  # which walls (relief layers of the one facade) depends on the run: 0.3 to 2.5 m
    cams_enu = {c["frame"]: c for c in SfmCameras.load(ds).records()}
    frames = ds.frames()
    est = np.array([[cams_enu[f.index][k] for k in ("east_m", "north_m", "up_m")] for f in frames])
    s_fix, R, t = umeyama(est, C_true)  # the stage's model onto the true centres
    shape = plane_distances(apply(s_fix, R, t, xyz), groups)
    for k in far:
        assert shape[k]["metres"] == pytest.approx(ref_d[k]["metres"], rel=0.01), ref_d[k]
    logged = plane_distances(xyz, groups)
    sigma = entry["figures"]["scale_uncertainty_pct"]["value"] / 100
    for k in far:  # placed by the log: the scale's error, which its uncertainty covers
        err = logged[k]["metres"] / ref_d[k]["metres"] - 1
        assert abs(err - (1 / s_fix - 1)) < 0.01 and abs(err) < 3 * sigma


def _bench_sfm():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_sfm.py"
    spec = importlib.util.spec_from_file_location("bench_sfm", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _arc():
    """11 cameras on a 7 m radius arc, like fountain-P11's (about 4 m rms about their centre)."""
    ang = np.linspace(-0.6, 0.6, 11)
    return np.column_stack([7 * np.sin(ang), 7 * (1 - np.cos(ang)), np.zeros(11)])


def test_scale_bound_is_what_a_sim3_to_noisy_centres_attains():
    """bench_sfm.scale_bound (sigma / sqrt(sum |C - C_mean|^2)) against the scatter of
    Umeyama's scale over noise draws."""
    from plugins.sfm.align import umeyama

    C, sigma = _arc(), 0.3
    expect = _bench_sfm().scale_bound(C, sigma)
    assert expect == pytest.approx(sigma / math.sqrt(np.sum((C - C.mean(axis=0)) ** 2)))
    rng = np.random.default_rng(0)
    s_ume = [umeyama(0.25 * C, C + rng.normal(size=C.shape) * sigma)[0] * 0.25 for _ in range(2000)]
    assert np.std(s_ume) == pytest.approx(expect, rel=0.08) and np.mean(s_ume) == pytest.approx(1.0, abs=3 * expect / 40)


@pytest.mark.slow
def test_the_sfm_stage_alignment_attains_the_scale_bound():
    """The sfm stage's robust, weighted placement (GPS alone, white noise) scatters its scale
    no more than the bound allows: there is no better weighting of these positions to find."""
    from plugins.sfm import SfmSettings, log_measurements, place_in_enu
    from uvrsab_gcs.dataset import Frame, _frame_pose

    C, sigma = _arc(), 0.3
    expect = _bench_sfm().scale_bound(C, sigma)
    rng = np.random.default_rng(1)
    model = 0.25 * C  # the model's own units: a quarter of metres
    R_cams = np.tile(np.eye(3), (11, 1, 1))
    settings = SfmSettings(gps_sigma_m=sigma, gps_vertical_sigma_m=sigma)
    s_ours = []
    for k in range(150):
        noisy = C + rng.normal(size=C.shape) * sigma
        frames = [Frame(i, f"frames/{i:04d}.jpg", None, float(i),
                        _frame_pose({"east_m": e, "north_m": n, "up_m": u, "has_position": True}))
                  for i, (e, n, u) in enumerate(noisy)]
        s_ours.append(place_in_enu(model, R_cams, log_measurements(frames, settings, None, None), settings).scale * 0.25)
    assert np.std(s_ours) == pytest.approx(expect, rel=0.2)  # at the bound
