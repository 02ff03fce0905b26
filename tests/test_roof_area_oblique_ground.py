"""The ground plane of an oblique frame pair is level: a textured facade beyond the roof is no ground.

Regression (bench_roof_area 'flat A oblique -60 40 m', seeds 0-2: -37 to -39 %): in a -60 degree
view the ground region (off every roof mask) holds the facade of the building beyond the roof; the
facade is a plane, found first by RANSAC, and deeper than the ground near the camera, so the deepest
plane rule took it for the ground and the roof read 8 m high. Small synthetic points, no rendering.
"""

from __future__ import annotations

import numpy as np


def _oblique_pose(e, n, up, pitch=-60.0):
    from uvrsab_gcs.dataset import FramePose

    return FramePose(east_m=e, north_m=n, up_m=up, alt_rel_m=up, yaw_deg=0.0, gimbal_pitch_deg=pitch,
                     gimbal_yaw_deg=0.0, has_position=True)


def _scene(rng):
    """Ground points around a 12 m roof (north of the cameras), a textured south-facing facade of
    a building beyond it (more points than the ground, as windows give), the roof's points."""
    ground = np.column_stack([rng.uniform(-25, 25, 800), rng.uniform(-30, 20, 800), np.zeros(800)])
    ground = ground[~((np.abs(ground[:, 0]) < 11) & (np.abs(ground[:, 1]) < 9))]  # under the roof: hidden
    facade = np.column_stack([rng.uniform(-20, 20, 500), np.full(500, 24.0), rng.uniform(0.5, 15.0, 500)])
    roof = np.column_stack([rng.uniform(-10, 10, 300), rng.uniform(-8, 8, 300), np.full(300, 12.0)])
    return ground, facade, roof


def test_plane_parallax_in_an_oblique_pair_measures_against_the_ground_not_a_facade_beyond():
    from plugins.roof_area.area import MAX_GROUND_TILT_DEG, plane_parallax_below, plane_tilt_deg
    from uvrsab_gcs.camera_pose import pose_rotation, project_enu

    import cv2

    rng = np.random.default_rng(11)
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    # a northward pass 40.7 m above the roof, the roof's centre near the optical axis
    log_i, log_j = _oblique_pose(0.0, -23.5, 52.7), _oblique_pose(0.0, -16.5, 52.7)
    ground, facade, roof = _scene(rng)
    pts = np.vstack([ground, facade, roof])
    p_i, z_i = project_enu(K, pose_rotation(log_i), log_i.enu_m, pts)
    p_j, z_j = project_enu(K, pose_rotation(log_j), log_j.enu_m, pts)
    seen = (z_i > 0) & (z_j > 0) & np.all((p_i >= 0) & (p_i < [1280, 720]), axis=1) \
        & np.all((p_j >= 0) & (p_j < [1280, 720]), axis=1)
    kind = np.repeat([0, 1, 2], [len(ground), len(facade), len(roof)])[seen]
    p_i = p_i[seen] + rng.normal(0, 0.1, (int(seen.sum()), 2))
    p_j = p_j[seen] + rng.normal(0, 0.1, (int(seen.sum()), 2))
    assert (kind == 1).sum() > (kind == 0).sum() > 100  # the facade is the larger plane in view

    # the facade's homography leans 90 degrees from the log's gravity, the ground's not at all
    down = pose_rotation(log_i).T @ np.array([0.0, 0.0, -1.0])
    for k, want in ((0, 0.0), (1, 90.0)):
        H, _ = cv2.findHomography(p_i[kind == k], p_j[kind == k], 0)
        assert abs(plane_tilt_deg(H, K, p_i[kind == k], down) - want) < 5.0
    assert MAX_GROUND_TILT_DEG < 85.0

    below = plane_parallax_below(p_i, p_j, kind != 2, K, log_i, log_j)
    assert below is not None
    assert abs(np.nanmedian(below[kind == 0]) - 52.7) < 0.1  # the ground, level, at the log's height
    assert abs(np.nanmedian(below[kind == 2]) - 40.7) < 0.2  # the roof 12 m up (it read ~8 m higher)
