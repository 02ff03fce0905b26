"""Strecha's multi-view photo sets (``../shared/data/strecha``) as flight datasets: the photos as
frames, a camera.json with the ground-truth K, and the ground-truth camera centres plus
simulated GPS noise as the log. Used by tests/test_sfm.py and benchmarks/bench_sfm.py; the data
is read in place, nothing derived from it is kept in the project."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from uvrsab_gcs.dataset import FlightDataset


def read_gt_camera(path: Path) -> dict:
    """``NAME.camera``: K (3x3), R (camera axes to world), C (centre, metres), size."""
    rows = [list(map(float, line.split())) for line in Path(path).read_text().split("\n") if line.strip()]
    K = np.array(rows[0:3])
    R = np.array(rows[4:7])
    C = np.array(rows[7])
    w, h = (int(v) for v in rows[8][:2])
    return {"K": K, "R": R, "C": C, "size_px": (w, h)}


def gt_cameras(scene_dir: Path) -> dict[str, dict]:
    scene_dir = Path(scene_dir)
    return {p.name[: -len(".camera")]: read_gt_camera(p) for p in sorted((scene_dir / "gt_cameras").glob("*.camera"))}


def camera_json(K: np.ndarray, size_px: tuple[int, int]) -> dict:
    """A camera.json for photos of ``size_px`` with exactly ``K`` (a nominal 36 mm sensor)."""
    w, h = size_px
    sensor_w = 36.0
    return {"name": "strecha", "sensor_width_mm": sensor_w, "sensor_height_mm": sensor_w * h / w,
            "focal_length_mm": float(K[0, 0]) / w * sensor_w, "image_width_px": w, "image_height_px": h,
            "video_width_px": w, "video_height_px": h, "video_fps": 30.0, "distortion": [0.0] * 5,
            "description": "Strecha ground-truth intrinsics", "frame_width_px": w, "frame_height_px": h,
            "K": np.asarray(K).tolist(), "camera_mode": "photo", "undistorted": True, "equalized": False}


def noisy_poses(cams: dict[str, dict], gps_sigma_m: float, seed: int) -> list[dict]:
    """Per photo (sorted by name) a pose whose position is the true centre plus white noise on
    each axis; no attitude, no barometer."""
    rng = np.random.default_rng(seed)
    out = []
    for name in sorted(cams):
        e, n, u = cams[name]["C"] + rng.normal(size=3) * gps_sigma_m
        out.append({"east_m": float(e), "north_m": float(n), "up_m": float(u), "has_position": True})
    return out


def strecha_dataset(scene_dir: Path, root: Path, gps_sigma_m: float = 0.3, seed: int = 0,
                    mode: str = "frontal") -> tuple[FlightDataset, dict[str, dict]]:
    """A flight dataset at ``root`` from one Strecha scene; returns it and the true cameras."""
    cams = gt_cameras(scene_dir)
    names = sorted(cams)
    first = cams[names[0]]
    ds = FlightDataset.create(root, capture={"mode": mode, "site": None, "buildings": []})
    images = []
    for name in names:
        img = cv2.imread(str(Path(scene_dir) / "images" / name), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(Path(scene_dir) / "images" / name)
        images.append((name, img))
    ds.write_frames(images, poses=noisy_poses(cams, gps_sigma_m, seed))
    ds.write_json("camera.json", camera_json(first["K"], first["size_px"]), by="ingest")
    return ds, cams


def reference_points(tracks, cams: list[dict], max_error_px: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Tracks (per point a list of (photo index, x_px, y_px) in the full-size photos) triangulated
    with the ground-truth cameras ``cams`` (in photo order): (points (N, 3) in the true frame,
    usable (N,): in front of every camera that sees it and reprojected within ``max_error_px``)."""
    from wall_geometry import pad_tracks, projection, triangulate

    P = np.array([projection(c["K"], c["R"], c["C"]) for c in cams])
    X, err, ok = triangulate(P, *pad_tracks(tracks))
    return X, ok & (err < max_error_px)


def wall_planes(ref: np.ndarray, C_true: np.ndarray, max_planes: int = 5, max_tilt_deg: float = 25.0,
                min_apart_m: float = 0.3):
    """(walls, tolerance_m): the dominant near-vertical planes of a cloud in the true frame
    (``wall_geometry.dominant_planes``), largest first, at most ``max_planes``. The tolerance is
    1 % of the median distance from a point to its nearest camera (7 cm on both scenes, at
    7 m). The vertical is the true frame's z axis (Strecha's cameras are level: their
    image-down axis is within 2 to 14 degrees of +z); a plane whose normal is more than
    ``max_tilt_deg`` from horizontal (the ground, a sloping roof) is not a wall. A plane within
    10 degrees of a larger wall and less than ``min_apart_m`` from it (``plane_distances``) is a
    layer of that wall's relief (a window recess, a pilaster), not another wall."""
    import math

    from wall_geometry import dominant_planes, plane_distances

    depth = np.linalg.norm(ref[:, None, :] - np.asarray(C_true)[None], axis=2).min(axis=1)
    tol = 0.01 * float(np.median(depth))
    planes = dominant_planes(ref, tol, max_planes=3 * max_planes, min_inliers=100, min_share=0.01)
    walls = []
    for p in planes:
        if abs(p.normal[2]) >= math.sin(math.radians(max_tilt_deg)):
            continue
        layer = any(d["angle_deg"] <= 10 and d["metres"] < min_apart_m
                    for d in (plane_distances(ref, [w.inliers, p.inliers])[0] for w in walls))
        if not layer:
            walls.append(p)
    return walls[:max_planes], tol
