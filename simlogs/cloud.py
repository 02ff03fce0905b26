"""A point cloud of the synthetic world as a structure-from-motion run would see it, for
testing what comes after SfM without running it.

``world_cloud(world, mode, buildings)`` samples the world's surfaces (``density_per_m2``),
keeps the points that at least ``min_views`` camera poses of the planned, flown mission see
(inside the image, in front, not hidden behind another surface, not at a grazing angle), adds
isotropic noise and a few outliers, and lets a share of the vegetation points leak through
(the vegetation mask is never perfect). Colours are plain per-label colours, vegetation green.
Returns points, RGB colours in [0, 1], the per-point label and the camera poses used
(``frames_truth/poses.json`` conventions).
"""

from __future__ import annotations

import numpy as np

from .render import world_from_camera
from .world import LABELS, World

_COLOURS = {"ground": (0.55, 0.52, 0.48), "facade": (0.62, 0.5, 0.42), "roof": (0.5, 0.5, 0.52),
            "nse": (0.72, 0.72, 0.74), "vegetation": (0.25, 0.55, 0.18)}


def _sample_triangles(world: World, mask: np.ndarray, density: float, rng) -> tuple[np.ndarray, np.ndarray]:
    tri = world.vertices[world.triangles[mask]].astype(float)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    counts = rng.poisson(area * density)
    idx = np.repeat(np.arange(len(tri)), counts)
    r1, r2 = rng.random(len(idx)), rng.random(len(idx))
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = tri[idx]
    pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    return pts, np.nonzero(mask)[0][idx]


def mission_camera_poses(world: World, mode: str, buildings: list[str], views: int = 40,
                         camera: str = "sim_720p", mission=None) -> tuple[list[dict], np.ndarray, tuple[int, int]]:
    """Camera poses (east/north/up, R_world_from_camera) along the planned and flown mission,
    ``views`` of them evenly in time over the recording; with K and the image size."""
    from missions.plan import plan_mission
    from uvrsab_gcs.camera import load_camera

    from .kinematics import fly_waypoints
    from .synthetic import camera_poses, frame_times_s

    cam = load_camera(camera).with_video(1280, 720, 10.0)
    mission = mission or plan_mission(world.site, mode, list(buildings), cam)
    traj = fly_waypoints(mission)
    times = frame_times_s(traj, 10.0)
    times = times[np.linspace(0, len(times) - 1, min(views, len(times))).astype(int)]
    poses = []
    for k, p in enumerate(camera_poses(traj, times)):
        R = world_from_camera(p.yaw_deg, p.pitch_deg, p.roll_deg)
        poses.append({"frame": f"frames/frame_{k:06d}.jpg", "east_m": p.east_m, "north_m": p.north_m,
                      "up_m": p.up_m, "R_world_from_camera": R.tolist()})
    return poses, cam.intrinsics("video", 1280, 720), (1280, 720)


def world_cloud(world: World, mode: str, buildings: list[str], density_per_m2: float = 60.0,
                noise_m: float = 0.02, outlier_share: float = 0.003, vegetation_leak: float = 0.3,
                min_views: int = 2, max_range_m: float = 60.0, region_margin_m: float = 15.0,
                seed: int = 0, views: int = 40, mission=None):
    """See the module docstring: (points, colours, labels, camera poses)."""
    import open3d as o3d
    import shapely

    rng = np.random.default_rng([seed, 23])
    poses, K, (w, h) = mission_camera_poses(world, mode, buildings, views, mission=mission)
    region = shapely.unary_union([world.site.building(b).footprint_enu for b in buildings]).buffer(region_margin_m)
    minx, miny, maxx, maxy = region.bounds
    not_ground = world.label != LABELS["ground"]
    pts, tri = _sample_triangles(world, not_ground, density_per_m2, rng)
    inside = shapely.contains_xy(region, pts[:, 0], pts[:, 1])
    pts, tri = pts[inside], tri[inside]
    n_ground = rng.poisson((maxx - minx) * (maxy - miny) * density_per_m2 * 0.5)
    ground = np.column_stack([rng.uniform(minx, maxx, n_ground), rng.uniform(miny, maxy, n_ground),
                              np.zeros(n_ground)])
    ground_tri = np.full(n_ground, int(np.nonzero(world.label == LABELS["ground"])[0][0]))
    pts, tri = np.vstack([pts, ground]), np.concatenate([tri, ground_tri])
    label = world.label[tri]
    v = world.vertices[world.triangles[tri]].astype(float)
    normal = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(world.open3d_mesh())
    seen = np.zeros(len(pts), int)
    for p in poses:
        c = np.array([p["east_m"], p["north_m"], p["up_m"]])
        R = np.asarray(p["R_world_from_camera"])
        d = pts - c
        dist = np.linalg.norm(d, axis=1)
        cam = d @ R  # camera coordinates
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[0, 0] * cam[:, 0] / z + K[0, 2]
            vv = K[1, 1] * cam[:, 1] / z + K[1, 2]
        ok = (z > 0.5) & (u >= 0) & (u < w) & (vv >= 0) & (vv < h) & (dist < max_range_m)
        ok &= np.abs(np.einsum("ij,ij->i", d, normal)) > 0.15 * dist  # not grazing
        idx = np.nonzero(ok)[0]
        if not len(idx):
            continue
        dirs = d[idx] / dist[idx, None]
        rays = np.hstack([np.repeat(c[None], len(idx), axis=0), dirs]).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        seen[idx[hit >= dist[idx] - 0.05]] += 1
    keep = seen >= min_views
    veg = label == LABELS["vegetation"]
    keep &= ~veg | (rng.random(len(pts)) < vegetation_leak)
    pts, label = pts[keep], label[keep]
    pts = pts + rng.normal(size=pts.shape) * noise_m
    table = np.full((256, 3), 0.5)
    for name, rgb in _COLOURS.items():
        table[LABELS[name]] = rgb
    colours = table[label]
    colours = np.clip(colours + rng.normal(size=colours.shape) * 0.03, 0, 1)
    n_out = int(outlier_share * len(pts))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    out = rng.uniform(lo, hi, size=(n_out, 3))
    pts = np.vstack([pts, out])
    colours = np.vstack([colours, rng.uniform(0.2, 0.8, size=(n_out, 3))])
    label = np.concatenate([label, np.full(n_out, 255, np.uint8)])
    return pts, colours, label, poses
