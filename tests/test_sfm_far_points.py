"""The sfm stage's sparse cloud holds only points that are measurements (plugins/sfm/cloud_filter.py):
a point triangulated from rays that hardly diverge (a CI run's quick demo wrote one at
z = -1.46e8 m into sfm/points.ply) or far beyond the scene is dropped, and counted.

Fast: a synthetic pycolmap model (no rendering) of a wall 10 m ahead of a camera sliding along
it, built with test_sfm_selfcal's observed() and _look_at, with a point planted 100 km out on the
middle camera's axis (it reprojects within a pixel in every frame, so the reprojection error and
track length tests keep it; its rays diverge by 0.003 degrees)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from plugins.sfm import PlacedModel, SfmSettings, dropped_figures, placed_cloud, point_filter
from plugins.sfm.cloud_filter import PointFilter, dropped_note, filtered_points, track_geometry
from tests.test_sfm_selfcal import H, K_TRUE, W, _look_at, observed
from uvrsab_gcs.settings_fields import setting_fields

FAR_M = 1.0e5


def _wall_with_a_far_point(seed: int = 0, n_frames: int = 10, n_points: int = 300):
    """(model, index of the planted far point in X, X): a wall at y = 10 m, cameras 0.6 m apart
    along x looking at it square on, and one point FAR_M ahead of the middle camera."""
    import pycolmap

    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-6, 6, n_points), np.full(n_points, 10.0), rng.uniform(-3, 3, n_points)])
    poses = []
    for k in range(n_frames):
        C = np.array([-2.7 + 0.6 * k, 0.0, 0.0])
        poses.append((_look_at(C, C + np.array([0.0, 1.0, 0.0])), C))
    X = np.vstack([X, [[0.0, FAR_M, 0.0]]])
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=W, height=H, camera_id=1,
                                                    params=[500.0, 500.0, 320.5, 240.5]))
    rec = observed(rec, X, poses, lambda Xc: Xc[:, :2] / Xc[:, 2:] * K_TRUE[0, 0] + K_TRUE[:2, 2] + 0.5, rng, 0.3)
    return rec, len(X) - 1, X


def _far_point(rec):
    return next(p for p in rec.points3D.values() if p.xyz[1] > 1000.0)


def test_a_far_point_with_a_tiny_triangulation_angle_is_dropped_and_the_wall_stays():
    rec, _, X = _wall_with_a_far_point()
    far = _far_point(rec)
    # the old filter (error and track length) kept it: it reprojects well and every frame sees it
    assert far.error < 2.0 and far.track.length() >= 3
    centres = np.array([im.projection_center() for im in rec.images.values()])
    angle_deg, depth_m = track_geometry(np.asarray(far.xyz), centres)
    assert angle_deg < 0.01 and depth_m == pytest.approx(FAR_M, rel=1e-3)
    n_wall = len(rec.points3D) - 1
    xyz, rgb, dropped = filtered_points(rec, PointFilter())
    assert dropped["small_triangulation_angle"] == 1 and sum(dropped.values()) == 1
    assert len(xyz) == len(rgb) == n_wall  # every wall point (parallax 3 to 30 degrees) is kept
    assert np.abs(xyz[:, 1] - 10.0).max() < 0.1
    # with the angle test off, the depth test drops it: 1e4 times the wall's median depth of 10 m
    xyz, _, dropped = filtered_points(rec, PointFilter(min_angle_deg=0.0))
    assert dropped["far_from_cameras"] == 1 and len(xyz) == n_wall
    # with both off, it is written: the tests are what drop it
    xyz, _, dropped = filtered_points(rec, PointFilter(min_angle_deg=0.0, max_depth_ratio=1e6))
    assert sum(dropped.values()) == 0 and len(xyz) == n_wall + 1


def test_the_angle_is_the_widest_between_the_rays_of_the_track():
    centres = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    angle_deg, depth = track_geometry(np.array([0.0, 10.0, 0.0]), centres)
    assert angle_deg == pytest.approx(2 * math.degrees(math.atan(0.1)), rel=1e-9) and depth == pytest.approx(10.0)
    assert track_geometry(np.zeros(3), centres[:1]) == (0.0, math.inf)


def test_the_stage_cloud_drops_the_far_point_and_says_how_many_and_why():
    rec, _, _ = _wall_with_a_far_point(seed=1)
    names = [im.name for im in rec.images.values()]
    n = len(names)
    fused = SimpleNamespace(scale=2.0, R=np.eye(3), t=np.array([100.0, 200.0, 0.0]), inliers=np.ones(n, bool))
    frames = [SimpleNamespace(index=k, file=name, t_s=float(k)) for k, name in enumerate(names)]
    placed = PlacedModel(0, rec, frames, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), fused, names)
    cloud, cameras, dropped = placed_cloud([placed], SfmSettings())
    assert len(cameras) == n and dropped["small_triangulation_angle"] == 1
    assert len(cloud) == len(rec.points3D) - 1
    assert np.abs(cloud.points[:, 1] - 220.0).max() < 0.2  # the wall at 10 m, scaled by 2 and moved 200 m north
    figures = dropped_figures(dropped)
    assert figures["points_dropped"].value == 1 and figures["points_dropped_small_triangulation_angle"].value == 1
    note = dropped_note(dropped, len(cloud), PointFilter())
    assert f"{len(cloud)} kept, 1 dropped" in note and "1.5 deg" in note


def test_the_thresholds_are_settings_with_help_and_units():
    fields = {f.name: f for f in setting_fields(SfmSettings)}
    angle, ratio = fields["point_min_angle_deg"], fields["point_max_depth_ratio"]
    assert angle.default == 1.5 and angle.unit == "°" and "parallax" in angle.help
    assert ratio.default == 20.0 and ratio.unit == "ratio" and "median point depth" in ratio.help
    f = point_filter(SfmSettings(point_min_angle_deg=2.0, point_max_depth_ratio=5.0))
    assert (f.min_angle_deg, f.max_depth_ratio) == (2.0, 5.0)
