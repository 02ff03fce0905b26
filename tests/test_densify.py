"""Two-view stereo densification (plugins/sfm/densify.py) on a textured wall rendered exactly from
known cameras: baselines along the image rows and columns, either way round."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from plugins.sfm.densify import DenseOptions, View, dense_cloud, fuse

W, H, F = 640, 360, 465.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
R_EAST = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: right south, down, forward east
WALL_E_M = 8.0
TEX_M_PX = 0.01  # the texture's pixel on the wall


def texture() -> np.ndarray:
    rng = np.random.default_rng(3)
    t = rng.integers(0, 255, (1600, 2400)).astype(np.float32)
    t = cv2.GaussianBlur(t, (0, 0), 4.0)  # features of a few pixels at 8 m (1.7 cm a pixel)
    return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def render(tex: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The wall east = WALL_E_M (texture over north -12..12 m, up -8..8 m) seen from ``centre``."""
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], -1) @ R_EAST.T
    t = (WALL_E_M - centre[0]) / rays[..., 0]
    north, up = centre[1] + t * rays[..., 1], centre[2] + t * rays[..., 2]
    mx = ((north + 12.0) / TEX_M_PX).astype(np.float32)
    my = ((8.0 - up) / TEX_M_PX).astype(np.float32)
    grey = cv2.remap(tex, mx, my, cv2.INTER_LINEAR)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


@pytest.mark.slow
@pytest.mark.parametrize("step", [(0.0, 0.35, 0.0), (0.0, -0.35, 0.0), (0.0, 0.0, 0.35), (0.0, 0.0, -0.35)],
                         ids=["rows", "rows-reversed", "columns", "columns-reversed"])
def test_a_wall_seen_from_a_moving_camera_is_densified_onto_the_wall(step):
    tex = texture()
    centres = [np.array(step) * k for k in range(6)]
    views = [View(k, 0, c, R_EAST, K, (lambda c=c: (render(tex, c), None))) for k, c in enumerate(centres)]
    sparse = np.column_stack([np.full(200, WALL_E_M), np.random.default_rng(1).uniform(-3, 3, (200, 2))])
    o = DenseOptions(baseline_ratio=0.08, voxel_m=0.05, min_pairs=2)
    xyz, rgb, ids, pairs = dense_cloud(views, sparse, (W, H), o)
    assert pairs >= 3
    assert len(xyz) > 5000, len(xyz)
    off = np.abs(xyz[:, 0] - WALL_E_M)
    # 1/16 px of disparity is 1.2 cm here; semi-global matching alone put the wall 5 to 6 cm near
    assert np.percentile(off, 95) < 0.025, np.percentile(off, [50, 95])
    assert np.median(off) < 0.008
    assert set(ids.tolist()) == {0} and rgb.dtype == np.uint8


def test_a_voxel_only_one_pair_puts_a_point_in_is_dropped():
    one = (np.array([[0.01, 0.01, 0.01], [5.0, 5.0, 5.0]]), np.full((2, 3), 100.0))
    two = (np.array([[0.02, 0.02, 0.02]]), np.full((1, 3), 200.0))
    xyz, rgb = fuse([one, two], DenseOptions(voxel_m=0.05, min_pairs=2))
    assert xyz.shape == (1, 3) and np.allclose(xyz[0], 0.015) and rgb[0, 0] == 150


@pytest.mark.slow
def test_the_stage_densifies_its_placed_frames_and_leaves_vegetation_pixels_out(tmp_path):
    """``densify_cloud`` on a dataset: the placed frames' images from the dataset, the cameras as
    cameras_enu.json has them, and the vegetation masks: the wall's masked half gives no points."""
    from plugins.sfm import SfmSettings, densify_cloud, SfmInputs
    from uvrsab_gcs.artefacts.point_cloud import SfmCloud
    from uvrsab_gcs.camera import load_camera
    from uvrsab_gcs.dataset import FlightDataset

    tex = texture()
    centres = [np.array([0.0, 0.35 * k, 0.0]) for k in range(6)]
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "in-between"})
    frames = ds.write_frames([(f"f{k}.png", render(tex, c)) for k, c in enumerate(centres)])
    ds.write_json("camera.json", {**load_camera("sim_720p").as_dict(), "distortion": [0.0] * 5, "K": K.tolist(),
                                  "frame_width_px": W, "frame_height_px": H}, by="ingest")
    masked = np.zeros((H, W), np.uint8)
    masked[:, : W // 2] = 255  # the left half of every frame: the wall north of the camera's axis
    with ds.writing_masks("vegetation") as m:
        for f in frames:
            m.write(f, masked)
    cameras = [{"frame": f.index, "file": f.file, "east_m": 0.0, "north_m": float(c[1]), "up_m": 0.0,
                "R_world_from_camera": R_EAST.tolist(), "inlier": True, "model": 3} for f, c in zip(frames, centres)]
    sparse = np.column_stack([np.full(200, WALL_E_M), np.random.default_rng(1).uniform(-3, 3, (200, 2))])
    s = SfmSettings()
    def loader(f):
        return lambda: (ds.frame_image(f), ds.read_mask("vegetation", f))

    inputs = SfmInputs(K, (W, H), [0.0] * 5, False, loader, None, None)
    cloud, note = densify_cloud(inputs, frames, cameras,
                                SfmCloud(sparse, np.zeros((len(sparse), 3), np.uint8), np.full(len(sparse), 3)), s)
    xyz, ids = cloud.points[len(sparse):], cloud.model[len(sparse):]
    pairs = int(note.split(" stereo pairs")[0].rsplit(" ", 1)[1])
    assert pairs >= 3 and len(xyz) > 3000 and set(ids.tolist()) == {3}
    assert np.median(np.abs(xyz[:, 0] - WALL_E_M)) < 0.01
    # each frame sees the wall north to north + 5.5 m (half its width at 8 m); its left, masked half
    # is north of its own axis: the points lie south of the last frame's axis
    assert xyz[:, 1].max() < centres[-1][1] + 0.1, xyz[:, 1].max()
    assert xyz[:, 1].min() < centres[0][1] - 3.0
