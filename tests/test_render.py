"""The ray-cast camera: depth against analytic planes, pixel counts against the area formula,
distortion, labels, determinism and features."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from simlogs.demo_site import DEMO_ORIGIN, demo_site_geojson
from simlogs.noise import DEFAULT_NOISE, NO_NOISE
from simlogs.render import CameraPose, Renderer, camera_rays, world_from_camera
from simlogs.world import LABELS, world_from_geojson
from site_helpers import enu_site_geojson
from uvrsab_gcs.camera import CAMERAS

CAM = CAMERAS["sim_720p"]


@pytest.fixture(scope="module")
def box_world():
    """One plain 16 x 10 m building, 8 m high, no NSE or trees."""
    return world_from_geojson(enu_site_geojson([("K", [(0, 0), (16, 0), (16, 10), (0, 10)], 8.0)], DEMO_ORIGIN))


@pytest.fixture(scope="module")
def demo_world():
    return world_from_geojson(demo_site_geojson())


def _centre(world, name):
    c = world.site.building(name).footprint_enu.centroid
    return float(c.x), float(c.y)


def test_rotation_convention():
    # yaw 0, pitch 0: looking north, right is east, down is down
    R = world_from_camera(0.0, 0.0)
    assert R[:, 2] == pytest.approx([0, 1, 0]) and R[:, 0] == pytest.approx([1, 0, 0])
    assert R[:, 1] == pytest.approx([0, 0, -1])
    # yaw 90 (east), pitch -90 (nadir): optical axis down, image right is south
    R = world_from_camera(90.0, -90.0)
    assert R[:, 2] == pytest.approx([0, 0, -1], abs=1e-12) and R[:, 0] == pytest.approx([0, -1, 0], abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_depth_equals_distance_to_known_planes(box_world):
    r = Renderer(box_world, CAM, 320, 180)
    cx, cy = _centre(box_world, "K")
    # nadir over the roof: every roof pixel's depth is the height above the roof
    depth, labels = r.depth_and_labels(CameraPose(cx, cy, 8.0 + 17.5, 0.0, -90.0))
    roof = labels == LABELS["roof"]
    assert roof.sum() > 1000
    assert np.abs(depth[roof] - 17.5).max() < 1e-3
    # square on to the south facade (y = south edge) from 9 m away
    south = box_world.site.building("K").footprint_enu.bounds[1]
    depth, labels = r.depth_and_labels(CameraPose(cx, south - 9.0, 4.0, 0.0, 0.0))
    wall = labels == LABELS["facade"]
    assert wall.sum() > 5000
    assert np.abs(depth[wall] - 9.0).max() < 1e-3
    # oblique view of the ground: depth along the axis from the ray's intersection with z = 0
    pose = CameraPose(cx - 60.0, cy - 60.0, 20.0, 45.0, -25.0)
    depth, labels = r.depth_and_labels(pose)
    gnd = labels == LABELS["ground"]
    dirs = r.dirs_cam @ world_from_camera(pose.yaw_deg, pose.pitch_deg).T
    expected = (-pose.up_m / dirs[:, 2]).reshape(depth.shape)
    assert gnd.sum() > 10000
    assert np.abs(depth[gnd] - expected[gnd]).max() < 1e-3
    # looking up: sky, infinite depth
    depth, labels = r.depth_and_labels(CameraPose(cx - 60.0, cy, 5.0, 0.0, 60.0))
    assert (labels == LABELS["sky"]).all() and np.isinf(depth).all()


def test_nadir_roof_pixel_count_matches_area_formula(box_world):
    width, height = 640, 360
    r = Renderer(box_world, CAM, width, height)
    cx, cy = _centre(box_world, "K")
    d_m = 25.0
    _, labels = r.depth_and_labels(CameraPose(cx, cy, 8.0 + d_m, 0.0, -90.0))
    f_px = CAM.focal_px("video", width)
    area = box_world.site.building("K").roof_area_m2
    expected_px = area / (d_m / f_px) ** 2
    count = int((labels == LABELS["roof"]).sum())
    assert count == pytest.approx(expected_px, rel=0.01)


def test_brown_distortion_rays_reproject_to_their_pixels():
    cam = replace(CAM, distortion=(-0.12, 0.03, 0.001, -0.0005, 0.0))
    dirs, K = camera_rays(cam, 160, 90, distortion=True)
    pix, _ = cv2.projectPoints(dirs.astype(np.float64).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                               np.asarray(cam.distortion))
    u, v = np.meshgrid(np.arange(160), np.arange(90))
    assert np.abs(pix.reshape(-1, 2) - np.column_stack([u.ravel(), v.ravel()])).max() < 0.01
    # without distortion the rays are the plain pinhole ones; with it, the corners are pulled in
    plain, _ = camera_rays(cam, 160, 90, distortion=False)
    assert plain[0, 0] == pytest.approx((0 - K[0, 2]) / K[0, 0])
    assert abs(dirs[0, 0]) > abs(plain[0, 0])  # barrel distortion: a corner pixel sees further out


def test_labels_in_a_demo_view(demo_world):
    r = Renderer(demo_world, CAM, 320, 180)
    ax, ay = _centre(demo_world, "A")
    _, labels = r.depth_and_labels(CameraPose(ax - 45, ay - 45, 30, 45, -30))
    counts = np.bincount(labels.ravel(), minlength=6)
    for name in ("ground", "facade", "roof", "nse", "vegetation"):
        assert counts[LABELS[name]] > 20, name


def test_same_seed_same_frame_and_noise_changes_it(demo_world):
    r = Renderer(demo_world, CAM, 160, 90)
    ax, ay = _centre(demo_world, "A")
    pose = CameraPose(ax, ay - 30, 10, 0, -5)
    a = r.render(pose, DEFAULT_NOISE, np.random.default_rng(5)).rgb
    b = r.render(pose, DEFAULT_NOISE, np.random.default_rng(5)).rgb
    c = r.render(pose, DEFAULT_NOISE, np.random.default_rng(6)).rgb
    clean = r.render(pose, NO_NOISE).rgb
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # 2 DN sensor noise: the noisy frame differs from the clean one by about that much
    diff = a.astype(float) - clean.astype(float)
    assert 1.0 < diff.std() < 3.0


def test_sift_finds_features_on_a_rendered_facade(demo_world):
    r = Renderer(demo_world, CAM, 640, 360)
    ax, ay = _centre(demo_world, "A")
    south = demo_world.site.building("A").footprint_enu.bounds[1]
    frame = r.render(CameraPose(ax, south - 12.0, 6.0, 0.0, 0.0), DEFAULT_NOISE, np.random.default_rng(0))
    assert (frame.labels == LABELS["facade"]).mean() > 0.8
    gray = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
    n_sift = len(cv2.SIFT_create().detect(gray, None))
    n_orb = len(cv2.ORB_create(nfeatures=5000).detect(gray, None))
    assert n_sift >= 300, n_sift
    assert n_orb >= 500, n_orb


def test_shadows_darken_the_ground_behind_a_building(box_world):
    r_sun = Renderer(box_world, CAM, 320, 180, shadows=True, sun_azimuth_deg=180.0, sun_elevation_deg=35.0)
    r_no = Renderer(box_world, CAM, 320, 180, shadows=False, sun_azimuth_deg=180.0, sun_elevation_deg=35.0)
    cx, cy = _centre(box_world, "K")
    north = box_world.site.building("K").footprint_enu.bounds[3]
    # sun from the south: the ground just north of the building is in shadow (8 m / tan 35 = 11.4 m)
    pose = CameraPose(cx, north + 5.0, 30.0, 0.0, -90.0)
    lit, shaded = r_no.render(pose), r_sun.render(pose)
    # the image centre looks at the ground 5 m north of the wall: inside the shadow
    centre = (slice(80, 100), slice(150, 170))
    assert (lit.labels[centre] == LABELS["ground"]).all()
    ratio = shaded.rgb[centre].astype(float).mean() / lit.rgb[centre].astype(float).mean()
    assert ratio < 0.8  # the sun's share is gone, the sky's stays
    # the shadow's far edge lies where the geometry puts it: 8 m / tan(35 deg) = 11.43 m north of
    # the wall (each ground pixel's position from its ray, independent of the shading)
    dirs = r_no.dirs_cam @ world_from_camera(pose.yaw_deg, pose.pitch_deg).T
    north_m = (pose.north_m - pose.up_m * dirs[:, 1] / dirs[:, 2]).reshape(lit.labels.shape)
    east_m = (pose.east_m - pose.up_m * dirs[:, 0] / dirs[:, 2]).reshape(lit.labels.shape)
    pix_ratio = shaded.rgb.astype(float).mean(axis=2) / np.maximum(lit.rgb.astype(float).mean(axis=2), 1.0)
    strip = (lit.labels == LABELS["ground"]) & (np.abs(east_m - cx) < 2.0) & (north_m > north)
    dark = strip & (pix_ratio < 0.9)
    assert dark.sum() > 50 and (strip & ~dark).sum() > 50
    shadow_m = float(north_m[dark].max() - north)
    assert shadow_m == pytest.approx(8.0 / math.tan(math.radians(35.0)), abs=0.3)
    beyond = strip & (north_m > north + shadow_m + 0.5)
    assert beyond.sum() > 50 and (pix_ratio[beyond] > 0.95).all()  # lit beyond the edge
    # the roof is lit in both
    roof = lit.labels == LABELS["roof"]
    assert roof.any() and np.array_equal(lit.rgb[roof], shaded.rgb[roof])


def test_compiled_kernel_matches_the_numpy_reference(demo_world):
    pytest.importorskip("numba")
    fast = Renderer(demo_world, CAM, 320, 180, shadows=True, backend="numba")
    ref = Renderer(demo_world, CAM, 320, 180, shadows=True, backend="numpy")
    ax, ay = _centre(demo_world, "A")
    for pose in (CameraPose(ax - 40, ay - 40, 25, 45, -30), CameraPose(ax, ay - 25, 6, 0, 0),
                 CameraPose(ax, ay, 30, 0, -90)):
        a, b = fast.render(pose), ref.render(pose)
        assert np.array_equal(a.labels, b.labels)
        assert np.array_equal(np.isinf(a.depth_m), np.isinf(b.depth_m))
        diff = np.abs(a.rgb.astype(int) - b.rgb.astype(int)).max(axis=2)
        assert (diff <= 2).mean() > 0.999  # the same texels, shading to rounding


def test_shadow_map_agrees_with_exact_shadow_rays(demo_world):
    import open3d as o3d

    r = Renderer(demo_world, CAM, 320, 180, shadows=True)
    ax, ay = _centre(demo_world, "A")
    for pose in (CameraPose(ax - 40, ay - 40, 25, 45, -30), CameraPose(ax + 20, ay + 30, 30, 200, -45)):
        dirs, t, prim, normals = r.cast(pose)
        hit = np.isfinite(t)
        p = pose.position_m[None, :] + t[hit, None] * dirs[hit]
        n = normals[hit]
        n = np.where(((n * dirs[hit]).sum(1) > 0)[:, None], -n, n)
        lit = (n @ r.sun_enu) > 0.05
        p, n = p[lit].astype(np.float32), n[lit].astype(np.float32)
        rays = np.concatenate([p + 0.02 * n, np.broadcast_to(r.sun_enu, p.shape)], axis=1).astype(np.float32)
        exact = r.scene.test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)
        mapped = r.shadow_map.shadowed(p, n)
        assert exact.mean() > 0.02  # the views do hold shadows
        assert (exact == mapped).mean() > 0.995
