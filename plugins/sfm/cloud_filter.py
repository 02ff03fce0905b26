"""Which of a model's triangulated points are measurements: the filter of ``sfm/points.ply``.

A point of a pycolmap model is written to the cloud only when

- its mean reprojection error is at most ``max_error_px`` (a point that does not fit its own
  observations is a wrong match);
- it is seen in at least ``min_track`` images;
- the widest angle between the rays of its track (from the observing cameras' centres to the
  point) is at least ``min_angle_deg``. A point's depth comes from parallax alone: with rays
  that diverge by an angle theta, one pixel of noise at a focal length of f pixels moves it by
  about (1 / f) / theta of its depth along the ray (at f = 1000 px and 1.5 degrees, 4 %), and
  below a degree a point can land anywhere on its ray (a CI run's quick demo wrote one at
  z = -1.46e8 m). 1.5 degrees is also COLMAP's mapper's own ``filter_min_tri_angle``;
- its nearest observing camera is at most ``max_depth_ratio`` times the model's median point
  depth away (the median over the points that pass the tests above): a point twenty times
  further than the surveyed scene is outside it, and its depth error (which grows with the
  square of the depth at a given baseline) is four hundred times the scene's.

Each point dropped counts under the first test it fails (``DROP_REASONS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DROP_REASONS = ("reprojection_error", "short_track", "small_triangulation_angle", "far_from_cameras")


@dataclass(frozen=True)
class PointFilter:
    max_error_px: float = 2.0
    min_track: int = 3
    min_angle_deg: float = 1.5
    max_depth_ratio: float = 20.0


def track_geometry(xyz: np.ndarray, centres: np.ndarray) -> tuple[float, float]:
    """(widest angle in degrees between the rays from ``centres`` (K, 3) to the point ``xyz``,
    distance to the nearest of them in the model's units); (0, inf) without two centres."""
    if len(centres) < 2:
        return 0.0, math.inf
    rays = np.asarray(xyz, float) - centres
    dist = np.linalg.norm(rays, axis=1)
    u = rays / np.maximum(dist, 1e-300)[:, None]
    cos_min = float(np.clip((u @ u.T).min(), -1.0, 1.0))
    return math.degrees(math.acos(cos_min)), float(dist.min())


def filtered_points(rec, filt: PointFilter = PointFilter(), images: set[str] | None = None,
                    min_share: float = 0.8) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The model's points that are measurements (N, 3, in the model's frame), their colours (N, 3
    uint8 RGB) and how many were dropped for each of ``DROP_REASONS``. With ``images`` (names),
    only the points seen mostly (``min_share``) and at least ``min_track`` times in those images
    (the points of one consistently placed part of the model; the others are another part's, not
    counted as dropped)."""
    names = {image_id: image.name for image_id, image in rec.images.items()}
    centres = {image_id: np.asarray(image.projection_center(), float)
               for image_id, image in rec.images.items() if image.has_pose}
    dropped = dict.fromkeys(DROP_REASONS, 0)
    xyz, rgb, depth = [], [], []
    for p in rec.points3D.values():
        ids = [el.image_id for el in p.track.elements]
        if images is not None:
            seen = sum(names[i] in images for i in ids)
            if seen < min(filt.min_track, len(ids)) or seen < min_share * len(ids):
                continue
        reason, d = _first_failure(p, ids, centres, filt)
        if reason:
            dropped[reason] += 1
            continue
        xyz.append(p.xyz)
        rgb.append(p.color)
        depth.append(d)
    if not xyz:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8), dropped
    depth_arr = np.asarray(depth)
    near = depth_arr <= filt.max_depth_ratio * float(np.median(depth_arr))
    dropped["far_from_cameras"] = int((~near).sum())
    return np.asarray(xyz, float)[near], np.asarray(rgb, np.uint8)[near], dropped


def _first_failure(p, ids: list[int], centres: dict, filt: PointFilter) -> tuple[str | None, float]:
    """The first of the error, track and angle tests the point fails (None: none), and its
    distance to the nearest observing camera."""
    if p.error > filt.max_error_px:
        return "reprojection_error", math.nan
    if len(ids) < filt.min_track:
        return "short_track", math.nan
    C = np.array([centres[i] for i in dict.fromkeys(ids) if i in centres]).reshape(-1, 3)
    angle_deg, depth = track_geometry(np.asarray(p.xyz, float), C)
    if angle_deg < filt.min_angle_deg:
        return "small_triangulation_angle", depth
    return None, depth


def dropped_note(dropped: dict[str, int], kept: int, filt: PointFilter) -> str:
    """One line: how many points the filter dropped, and why."""
    labels = {"reprojection_error": f"mean reprojection error over {filt.max_error_px:g} px",
              "short_track": f"seen in fewer than {filt.min_track} images",
              "small_triangulation_angle": f"rays within {filt.min_angle_deg:g} deg of each other",
              "far_from_cameras": f"further than {filt.max_depth_ratio:g} x the median depth from the cameras"}
    parts = [f"{n} {labels[r]}" for r, n in dropped.items() if n]
    total = sum(dropped.values())
    return (f"sparse points: {kept} kept, {total} dropped as not measurements"
            + (f" ({'; '.join(parts)})" if parts else ""))
