"""The distance stage's edge in the pixels (plugins/distance/edges.py) on frames rendered here of a
textured facade that ends at a known line, seen by known cameras."""

from __future__ import annotations

import numpy as np
import pytest

from plugins.distance.edges import FrameSource, image_edge
from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.dataset import FlightDataset

W, H, F = 320, 240, 300.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
R_NORTH = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # camera x east, y down, z north
EDGE_X_M, FACADE_Y_M = 0.0, 10.0


def _render(C: np.ndarray, rng) -> np.ndarray:
    """A facade (the plane y = 10 m, 0 < z < 8 m) that ends at x = 0; grey texture, dark behind.
    4x4 supersampled, so the edge falls between pixels as a camera's would."""
    ss = 4
    # pixel (i, j) is centred on (u, v) = (j, i), as in OpenCV: sub-samples from -0.5 to +0.5 around it
    u, v = np.meshgrid((np.arange(W * ss) + 0.5) / ss - 0.5, (np.arange(H * ss) + 0.5) / ss - 0.5)
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], axis=-1) @ R_NORTH.T
    t = (FACADE_Y_M - C[1]) / rays[..., 1]
    hit = C + t[..., None] * rays
    on = (hit[..., 0] < EDGE_X_M) & (hit[..., 2] > 0) & (hit[..., 2] < 8)
    texture = 170 + 30 * np.sin(hit[..., 0] * 7.0) * np.cos(hit[..., 2] * 5.0)
    img = np.where(on, texture, 60.0).reshape(H, ss, W, ss).mean(axis=(1, 3))
    img = np.clip(img + rng.normal(size=img.shape) * 2.0, 0, 255).astype(np.uint8)
    return np.dstack([img] * 3)


@pytest.fixture(scope="module")
def facade(tmp_path_factory):
    rng = np.random.default_rng(0)
    ds = FlightDataset.create(tmp_path_factory.mktemp("edge") / "ds", capture={"mode": "frontal"})
    centres = [np.array([x, 0.0, 4.0]) for x in np.arange(-6.0, 3.01, 0.5)]
    ds.write_frames([(f"f{i:03d}.jpg", _render(C, rng)) for i, C in enumerate(centres)])
    cam = load_camera("sim_720p")
    ds.write_json("camera.json", {**cam.as_dict(), "distortion": [0.0] * 5, "K": K.tolist(), "frame_width_px": W,
                                  "frame_height_px": H}, by="ingest")
    cameras = [{"frame": i, "east_m": C[0], "north_m": C[1], "up_m": C[2], "R_world_from_camera": R_NORTH.tolist(),
                "inlier": True, "model": 0} for i, C in enumerate(centres)]
    # the cloud's facade: points that stop 6 cm short of the corner, as SfM keypoints do
    support = np.column_stack([rng.uniform(-3.0, -0.06, 800), FACADE_Y_M + rng.normal(size=800) * 0.01,
                               rng.uniform(1.0, 7.0, 800)])
    return ds, cameras, support


def test_the_edge_in_the_pixels_corrects_the_clouds_inset(facade):
    ds, cameras, support = facade
    found = image_edge(FrameSource(ds), cameras, support, np.array([1.0, 0.0]), -0.06)
    assert found is not None and found.views >= 20
    assert found.shift_m == pytest.approx(0.06, abs=0.01)  # the corner at x = 0, not the cloud's -0.06
    assert 0.0 < found.sigma_m < 0.01


def test_the_edge_is_found_from_the_other_side_too(facade):
    """Side B's view of the same boundary: its normal points the other way, so the search runs
    over the dark side first; the edge is still the corner."""
    ds, cameras, support = facade
    found = image_edge(FrameSource(ds), cameras, support, np.array([1.0, 0.0]), 0.05)  # the cloud's edge 5 cm out
    assert found is not None and found.shift_m == pytest.approx(-0.05, abs=0.01)


def test_too_few_views_give_no_edge(facade):
    ds, cameras, support = facade
    assert image_edge(FrameSource(ds), cameras[:3], support, np.array([1.0, 0.0]), -0.06) is None
