"""Coverage: which points of the target roofs or facades each planned image sees.

The camera model is the pinhole of ``uvrsab_gcs.camera.Camera`` (landscape, principal point at
the centre), placed at each shot with the vehicle's yaw and the gimbal's pitch: image x to the
right of the heading, image y down, optical axis forward (pitch 0) or down (pitch -90). Shots
are the photo waypoints, the positions along a ``photo_distance`` leg at its distance, or video
frames every ``speed / fps`` metres between ``start_video`` and ``stop_video``.

``required_views(front, side)`` is the number of images an interior point of a regular grid is
in: ``floor(1 / (1 - front)) * floor(1 / (1 - side))``. ``coverage_report`` samples the target
surfaces and counts the views of every sample; occlusion is not modelled (the targets face the
cameras).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from uvrsab_gcs.camera import Camera
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Site, facing_facades

from .feasibility import waypoint_points
from .model import Mission

EPS_PX = 1e-6


def required_views(front_overlap: float, side_overlap: float) -> int:
    """Images an interior point of a regular grid with these overlaps is seen in (at least)."""
    return int(math.floor(1.0 / (1.0 - front_overlap) + 1e-9)) * int(math.floor(1.0 / (1.0 - side_overlap) + 1e-9))


def camera_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """World-from-camera rotation (columns: image x, image y, optical axis) in ENU."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    sy, cy, sp, cp = math.sin(y), math.cos(y), math.sin(p), math.cos(p)
    fwd = (sy * cp, cy * cp, sp)
    right = (cy, -sy, 0.0)
    down = (fwd[1] * right[2] - fwd[2] * right[1], fwd[2] * right[0] - fwd[0] * right[2],
            fwd[0] * right[1] - fwd[1] * right[0])  # fwd x right
    return np.array([right, down, fwd]).T


def shots(mission: Mission, fps: float | None = None) -> list[tuple[np.ndarray, float, float]]:
    """Where the mission takes images: (ENU position, yaw deg, gimbal pitch deg) per image."""
    wps = mission.waypoints
    pts = waypoint_points(wps)
    fps = fps or float((mission.settings or {}).get("fps") or 2.0)
    out = []
    yaw = next((w.yaw_deg for w in wps if w.yaw_deg is not None), 0.0)
    pitch = next((w.gimbal_pitch_deg for w in wps if w.gimbal_pitch_deg is not None), 0.0)
    step = None  # metres between images on the current leg (distance or video)
    carry = 0.0  # distance since the last image
    speed = None
    for i, w in enumerate(wps):
        if w.yaw_deg is not None:
            yaw = w.yaw_deg
        if w.gimbal_pitch_deg is not None:
            pitch = w.gimbal_pitch_deg
        if w.speed_m_s:
            speed = w.speed_m_s
        if w.photo:
            out.append((pts[i].copy(), yaw, pitch))
        if w.camera_action == "photo_distance" and w.photo_distance_m:
            step, carry = w.photo_distance_m, 0.0
            out.append((pts[i].copy(), yaw, pitch))  # DO_SET_CAM_TRIGG_DIST param3 = 1: one photo now
        elif w.camera_action == "start_video":
            step, carry = (speed or 1.0) / fps, 0.0
            out.append((pts[i].copy(), yaw, pitch))
        elif w.camera_action in ("stop_photo_distance", "stop_video"):
            step = None
        if step is None or i + 1 == len(wps):
            continue
        nxt = wps[i + 1]
        leg_yaw = nxt.yaw_deg if nxt.yaw_deg is not None else yaw
        leg_pitch = nxt.gimbal_pitch_deg if nxt.gimbal_pitch_deg is not None else pitch
        d = pts[i + 1] - pts[i]
        length = float(np.linalg.norm(d))
        s = step - carry
        while s <= length + 1e-9:
            out.append((pts[i] + d * (s / length), leg_yaw, leg_pitch))
            s += step
        carry = length - (s - step)
    return out


def count_views(points: np.ndarray, shot_list, camera: Camera, mode: str = "photo",
                max_distance_m: float | None = None) -> np.ndarray:
    """How many shots see each ENU point (N, 3) inside their image frame (and, when given,
    within ``max_distance_m`` of the camera)."""
    points = np.asarray(points, float)
    K = camera.intrinsics(mode)
    w, h = camera.size_px(mode)
    counts = np.zeros(len(points), int)
    if not len(shot_list) or not len(points):
        return counts
    centres = np.array([c for c, _, _ in shot_list], float)
    rots = np.array([camera_rotation(yaw, pitch) for _, yaw, pitch in shot_list])
    tol_u, tol_v = EPS_PX * w + 1e-6, EPS_PX * h + 1e-6
    batch = max(1, 600_000 // len(points))
    for i in range(0, len(centres), batch):
        c, R = centres[i:i + batch], rots[i:i + batch]  # (S, 3), (S, 3, 3)
        # camera coordinates of every point in every shot, pc[n, s, j] = (p_n - c_s) . R_s[:, j],
        # written out elementwise: a BLAS call on these thin matrices costs more in threads than it saves
        dx = [points[:, None, k] - c[None, :, k] for k in range(3)]  # each (N, S)
        pc = np.stack([dx[0] * R[None, :, 0, j] + dx[1] * R[None, :, 1, j] + dx[2] * R[None, :, 2, j]
                       for j in range(3)], axis=-1)
        z = pc[..., 2]
        front = z > 1e-6
        zs = np.where(front, z, 1.0)
        u = K[0, 0] * pc[..., 0] / zs + K[0, 2]
        v = K[1, 1] * pc[..., 1] / zs + K[1, 2]
        inside = front & (u >= -tol_u) & (u <= w + tol_u) & (v >= -tol_v) & (v <= h + tol_v)
        if max_distance_m is not None:
            inside &= (pc ** 2).sum(axis=2) <= max_distance_m ** 2
        counts += inside.sum(axis=1)
    return counts


MAX_SAMPLES = 4000  # per surface, by default: the grid coarsens on big surfaces so the report stays fast
SUMMARY_SAMPLES = 1500  # what plan_mission's summary uses (a live preview re-plans on every edit)


def polygon_samples(poly: Polygon, height_m: float, spacing_m: float = 0.5,
                    max_samples: int = MAX_SAMPLES) -> np.ndarray:
    """Points of a flat roof: a grid inside the footprint plus its outline (the hardest points)."""
    spacing_m = max(spacing_m, math.sqrt(poly.area / max_samples))
    x0, y0, x1, y1 = poly.bounds
    xs = np.arange(x0, x1 + 1e-9, spacing_m)
    ys = np.arange(y0, y1 + 1e-9, spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    keep = shapely.contains_xy(poly, grid[:, 0], grid[:, 1]) if len(grid) else np.zeros(0, bool)
    ring = poly.exterior
    n = max(4, min(max_samples // 2, int(math.ceil(ring.length / (spacing_m / 2)))))
    along = shapely.line_interpolate_point(ring, np.linspace(0, 1, n, endpoint=False), normalized=True)
    outline = shapely.get_coordinates(along)
    xy = np.vstack([grid[keep], outline])
    return np.column_stack([xy, np.full(len(xy), height_m)])


def facade_samples(p0: np.ndarray, p1: np.ndarray, z_lo: float, z_hi: float, spacing_m: float = 0.5,
                   max_samples: int = MAX_SAMPLES) -> np.ndarray:
    """Points of a vertical facade over the segment p0-p1 between heights z_lo and z_hi (edges included)."""
    length = float(np.linalg.norm(p1 - p0))
    spacing_m = max(spacing_m, math.sqrt(length * max(z_hi - z_lo, 1e-3) / max_samples))
    ts = np.linspace(0.0, 1.0, max(2, int(math.ceil(length / spacing_m)) + 1))
    zs = np.linspace(z_lo, z_hi, max(2, int(math.ceil((z_hi - z_lo) / spacing_m)) + 1))
    tt, zz = np.meshgrid(ts, zs, indexing="ij")
    xy = p0[None, :] + tt.ravel()[:, None] * (p1 - p0)[None, :]
    return np.column_stack([xy, zz.ravel()])


def target_surfaces(mission: Mission, site: Site, ground: bool = False,
                    max_samples: int = MAX_SAMPLES) -> list[tuple[str, np.ndarray]]:
    """(label, sample points) of what the mission is meant to image.

    Frontal facades are sampled from half an image height above ``min_alt_m`` (the band that can
    get the full overlap) or, with ``ground=True``, from the ground up.
    """
    s = mission.settings or {}
    names = mission.buildings
    planned = mission.summary.extra if mission.summary else {}  # the mode planner's own figures
    out = []
    if mission.mode == "roof":
        for n in names:
            b = site.building(n)
            out.append((f"{n} roof", polygon_samples(b.footprint_enu, b.height_m, max_samples=max_samples)))
    elif mission.mode == "frontal":
        if "plane" not in planned:
            raise UserError("coverage of a frontal mission needs the planner's summary (plan it with uvrsab plan)")
        # below the lowest pass the facade is seen by fewer passes (no pass may fly lower than
        # min_alt_m): the full-overlap band starts half an image height above it
        normal = np.asarray(planned["plane"]["normal_en"])
        z_lo = 0.0 if ground else float(s.get("min_alt_m") or 0.0) + planned["footprint_m"][1] / 2
        for n in names:
            b = site.building(n)
            for k, (p, q) in enumerate(b.edges()):
                e = q - p
                ln = float(np.hypot(*e))
                if ln < 1e-6:
                    continue
                out_n = np.array([e[1], -e[0]]) / ln
                if out_n @ normal > 0.7:
                    out.append((f"{n} frontal facade {k}", facade_samples(p, q, z_lo, b.height_m, max_samples=max_samples)))
    else:
        a, b = (site.building(n) for n in names)
        # forward camera: the facing facades from the ground to the lower roof (the part both
        # buildings have); camera turned to the facades: the band between the lowest and highest
        # rows less half a frame (the band that can get the full overlap)
        pair = facing_facades(a, b)
        yaw_mode = s.get("yaw_mode", "forward")
        if yaw_mode == "forward" or ground:
            z_lo, z_hi = 0.0, min(a.height_m, b.height_m)
        else:
            alts = planned.get("row_alts_m") or [0.0]
            half = planned.get("frame_m", [0.0, 0.0])[1] / 2
            z_lo, z_hi = min(alts) + half, max(alts) - half
            if z_hi < z_lo:
                z_lo = z_hi = 0.5 * (min(alts) + max(alts))
        if yaw_mode in ("forward", "alternate", "toward_a"):
            out.append((f"{a.name} facing facade", facade_samples(*pair.edge_a, z_lo, z_hi, max_samples=max_samples)))
        if yaw_mode in ("forward", "alternate", "toward_b"):
            out.append((f"{b.name} facing facade", facade_samples(*pair.edge_b, z_lo, z_hi, max_samples=max_samples)))
    return out


def coverage_report(mission: Mission, site: Site, camera: Camera | None = None,
                    max_samples: int = MAX_SAMPLES) -> dict:
    """Views per sample point of the target surfaces: min, median, and the share at or above the
    overlap-implied number (for in-between, whose forward camera has no grid: at least 2 frames
    within ``2 * look_distance_m``, enough to triangulate at the planned resolution)."""
    cam = camera or Camera.from_dict(mission.camera)
    mode = mission.camera_mode
    shot_list = shots(mission)
    s = mission.settings or {}
    if mission.mode == "in-between" and s.get("yaw_mode", "forward") == "forward":
        need = 2
        look = float(s.get("look_distance_m") or 8.0)
    else:
        need = required_views(float(s.get("front_overlap", 0.0)), float(s.get("side_overlap", 0.0)))
        look = None
    if mission.mode == "in-between" and look is None:
        need = required_views(float(s.get("front_overlap", 0.0)), float(s.get("side_overlap", 0.0)))
    per = {}
    all_counts = []
    for label, pts in target_surfaces(mission, site, max_samples=max_samples):
        counts = count_views(pts, shot_list, cam, mode, None if look is None else 2 * look)
        all_counts.append(counts)
        per[label] = {"samples": int(len(pts)), "min_views": int(counts.min()),
                      "fraction_at_required": float(np.mean(counts >= need))}
    counts = np.concatenate(all_counts) if all_counts else np.zeros(0, int)
    extra = {}
    if mission.mode == "in-between" and look is None:
        whole = np.concatenate([count_views(p, shot_list, cam, mode) for _, p in target_surfaces(mission, site, True, max_samples)])
        extra = {"fraction_seen_from_ground": float(np.mean(whole >= 1)), "min_views_from_ground": int(whole.min())}
    if mission.mode == "frontal":
        whole = np.concatenate([count_views(p, shot_list, cam, mode) for _, p in target_surfaces(mission, site, True, max_samples)])
        extra = {"full_overlap_from_m": float(s.get("min_alt_m") or 0.0) + mission.summary.extra["footprint_m"][1] / 2,
                 "fraction_seen_from_ground": float(np.mean(whole >= 1)),
                 "min_views_from_ground": int(whole.min())}
    return {**extra,
        "images": len(shot_list),
        "required_views": need,
        "min_views": int(counts.min()) if len(counts) else 0,
        "median_views": float(np.median(counts)) if len(counts) else 0.0,
        "fraction_at_required": float(np.mean(counts >= need)) if len(counts) else 0.0,
        "surfaces": per,
    }


def image_overlap(shot_a, shot_b, camera: Camera, mode: str = "photo", surface_up_m: float = 0.0,
                  grid: int = 30) -> float:
    """Share of image A that image B also sees, on a level surface at ``surface_up_m`` (ENU up).

    Shots are (ENU position, yaw deg, gimbal pitch deg) as ``shots`` returns them; A's pixel
    grid is cast onto the surface and counted in B's frame. Rays of A that miss the surface
    (pointing above the horizon) count as not shared.
    """
    K = camera.intrinsics(mode)
    w, h = camera.size_px(mode)
    us, vs = np.meshgrid(np.linspace(0.0, w, grid), np.linspace(0.0, h, grid))
    rays = np.linalg.inv(K) @ np.vstack([us.ravel(), vs.ravel(), np.ones(us.size)])
    d = (camera_rotation(shot_a[1], shot_a[2]) @ rays).T
    c = np.asarray(shot_a[0], float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (surface_up_m - c[2]) / d[:, 2]
    hit = np.isfinite(t) & (t > 0)
    pts = c + np.where(hit, t, 0.0)[:, None] * d
    seen = count_views(pts, [shot_b], camera, mode) > 0
    return float(np.mean(seen & hit))
