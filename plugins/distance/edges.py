"""A surface's edge found in the pixels: where a facade corner (seen from the front) or a roof
edge (seen from above) ends in the frames, not where the sparse cloud's last points happen to be.

SfM keypoints sit a few pixels inside an occluding boundary (a feature is a blob, not the
boundary itself), so the cloud's edge lies inside the surface by a few centimetres: at the
demo's 640x360 that alone made a 3 m gap 3 to 4 % too wide. Here the edge line the cloud gives
(on the surface's own plane, at offset ``e`` along ``n``) is projected into every registered
frame that sees it, and the image intensity is sampled along the surface across the edge
(on the plane, in metres): the strongest step within ``search_m`` is the edge in that view.
The median over views and places along the edge, with its spread, replaces the cloud's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class ImageEdge:
    shift_m: float  # the pixels' edge minus the cloud's, along the side's normal (+: further out), mid-edge
    sigma_m: float  # 1 sigma of that
    views: int  # (frame, place) observations used
    point_xy: np.ndarray  # a point of the edge found in the pixels (ENU metres, mid-edge)
    direction_xy: np.ndarray | None  # a level edge's direction (unit) in the pixels; None for an upright one


def surface_frame(support: np.ndarray, n2: np.ndarray):
    """(centre, plane normal, across, along) of the surface the edge ends: ``across`` lies in the
    plane and points out over the edge (along ``n2`` as far as the plane allows), ``along`` runs
    along the edge."""
    centre = support.mean(axis=0)
    normal = np.linalg.svd(support - centre, full_matrices=False)[2][2]
    n3 = np.array([n2[0], n2[1], 0.0])
    across = n3 - (n3 @ normal) * normal
    across /= max(float(np.linalg.norm(across)), 1e-12)
    along = np.cross(normal, across)
    return centre, normal, across, along


class FrameSource:
    """The dataset's camera and frames for the edge search, read once: each edge is searched on
    both sides and up to three times, over the same frames (grey images kept, 8-bit, up to
    ``cache_frames`` of them: about 120 MB at 1280x720, 30 MB at 640x360)."""

    def __init__(self, ds, cache_frames: int = 128):
        from functools import lru_cache

        cam, self.K, self.size_px = ds.camera()  # the sfm stage's refined camera where it made one
        self.distortion = np.asarray(cam.distortion, float)  # the frames' own (zeros when undistorted)
        self.frames = {f.index: f for f in ds.frames()}
        self.grey = lru_cache(maxsize=cache_frames)(
            lambda index: cv2.cvtColor(ds.frame_image(self.frames[index]), cv2.COLOR_BGR2GRAY))


def image_edge(source: FrameSource, cameras: list[dict], support: np.ndarray, n2: np.ndarray, offset_m: float,
               search_m: float = 0.25, step_m: float = 0.01, places: int = 7, min_views: int = 8,
               min_contrast: float = 8.0) -> ImageEdge | None:
    """The edge of the surface ``support`` (points, ENU) at ``offset_m = p . n2`` refined in the
    frames of ``cameras`` (sfm/cameras_enu.json entries). None when too few views see it."""
    centre, normal, across, along = surface_frame(support, n2)
    gain = float(across[:2] @ n2)  # offset along n2 per metre along ``across``
    if gain < 0.5:
        return None  # the surface does not run out over the edge (seen edge-on)
    x0 = centre + (offset_m - float(centre[:2] @ n2)) / gain * across
    t = (support - centre) @ along
    lo, hi = np.quantile(t, [0.1, 0.9])
    if hi - lo < 0.5:
        return None
    K, dist, (w_px, h_px) = source.K, source.distortion, source.size_px
    ticks = np.arange(-search_m, search_m + 1e-9, step_m)
    lams = np.linspace(lo, hi, places)
    lines = [x0 + lam * along + ticks[:, None] * across for lam in lams]
    shifts = []
    for c in cameras:
        if c["frame"] not in source.frames:
            continue
        C = np.array([c["east_m"], c["north_m"], c["up_m"]])
        R_wc = np.asarray(c["R_world_from_camera"], float)
        if abs(float(normal @ (C - x0))) < 0.2 * float(np.linalg.norm(C - x0)):
            continue  # the surface seen at a grazing angle
        image = None
        for lam, line in zip(lams, lines):
            cam_pts = (line - C) @ R_wc  # camera coordinates
            if (cam_pts[:, 2] < 0.5).any():
                continue
            px, _ = cv2.projectPoints(cam_pts, np.zeros(3), np.zeros(3), K, dist)
            px = px.reshape(-1, 2)
            if not ((px[:, 0] > 2) & (px[:, 0] < w_px - 3) & (px[:, 1] > 2) & (px[:, 1] < h_px - 3)).all():
                continue
            if float(np.linalg.norm(px[-1] - px[0])) < 4.0:
                continue  # the search window is under a few pixels wide here
            if image is None:
                image = source.grey(c["frame"]).astype(np.float32)
            profile = cv2.remap(image, px[:, 0].astype(np.float32).reshape(1, -1),
                                px[:, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR).ravel()
            found = _strongest_step(profile, ticks, min_contrast)
            if found is not None:
                shifts.append((lam, found))
    if len(shifts) < min_views:
        return None
    lam_mid = 0.5 * (lo + hi)
    offset, slope, spread, used = _robust_line(np.asarray(shifts) - [lam_mid, 0.0], step_m)
    point = x0 + lam_mid * along + offset * across
    direction = along[:2] + slope * across[:2]
    level = abs(float(along[2])) < 0.5  # a roof edge; a facade corner stands upright
    return ImageEdge(offset * gain, 1.253 * spread / math.sqrt(used) * gain, used, point[:2],
                     direction / float(np.linalg.norm(direction)) if level else None)


def _robust_line(obs: np.ndarray, floor_m: float) -> tuple[float, float, float, int]:
    """``shift = offset + slope * lam`` through (lam, shift) observations, gross outliers (a window
    edge, another building's edge) rejected at 3 MADs; (offset, slope, residual spread, used). The
    slope is left at 0 when the places do not spread along the edge."""
    lam, y = obs[:, 0], obs[:, 1]
    keep = np.ones(len(y), bool)
    offset, slope = float(np.median(y)), 0.0
    for _ in range(3):
        res = y - (offset + slope * lam)
        mad = 1.4826 * float(np.median(np.abs(res[keep])))
        keep = np.abs(res) <= max(3.0 * mad, floor_m)
        if np.ptp(lam[keep]) > 0.5 and keep.sum() >= 6:
            slope, offset = np.polyfit(lam[keep], y[keep], 1)
        else:
            offset, slope = float(np.median(y[keep])), 0.0
    res = y[keep] - (offset + slope * lam[keep])
    spread = max(1.4826 * float(np.median(np.abs(res - np.median(res)))), floor_m / 2)
    return float(offset), float(slope), spread, int(keep.sum())


def _strongest_step(profile: np.ndarray, ticks: np.ndarray, min_contrast: float) -> float | None:
    """Where the intensity along the profile changes most (sub-sample, by a parabola through the
    peak of the smoothed gradient); None when the step is weaker than ``min_contrast`` grey levels."""
    smooth = np.convolve(profile, np.array([1, 2, 3, 2, 1], float) / 9.0, mode="same")
    grad = np.abs(np.gradient(smooth))
    grad[:3] = grad[-3:] = 0.0  # the smoothing's ends
    k = int(np.argmax(grad))
    lo, hi = max(0, k - 3), min(len(profile) - 1, k + 3)
    if abs(float(smooth[hi] - smooth[lo])) < min_contrast:
        return None
    if 0 < k < len(grad) - 1:
        a, b, c = grad[k - 1], grad[k], grad[k + 1]
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den < 0 else 0.0
    else:
        frac = 0.0
    return float(ticks[k] + frac * (ticks[1] - ticks[0]))
