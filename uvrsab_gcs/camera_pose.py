"""A frame's camera pose from its synced log pose, and pinhole projection in the site's ENU frame.

Conventions (the same as the synthetic renderer's): camera axes x right, y down, z forward
(OpenCV); the camera heading is the gimbal's yaw (earth frame, clockwise from north) or the
vehicle's yaw when the log has no gimbal yaw; pitch 0 looks forward, -90 straight down (the
gimbal's pitch, -90 when the log has none); no roll (a stabilised gimbal).
"""

from __future__ import annotations

import math

import numpy as np


def world_from_camera(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation (3x3) taking camera axes (x right, y down, z forward) to ENU."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    forward = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])
    right = np.array([math.cos(y), -math.sin(y), 0.0])
    down = np.cross(forward, right)
    if roll_deg:
        c, s = math.cos(r), math.sin(r)
        right, down = c * right + s * down, -s * right + c * down
    return np.column_stack([right, down, forward])


def camera_angles_deg(pose) -> tuple[float, float]:
    """(heading, pitch) of the camera from a ``FramePose``."""
    yaw = pose.gimbal_yaw_deg if pose.gimbal_yaw_deg is not None else pose.yaw_deg
    pitch = pose.gimbal_pitch_deg if pose.gimbal_pitch_deg is not None else -90.0
    return float(yaw if yaw is not None else 0.0), float(pitch)


def pose_rotation(pose) -> np.ndarray:
    """World-from-camera rotation of a ``FramePose``."""
    yaw, pitch = camera_angles_deg(pose)
    return world_from_camera(yaw, pitch)


def project_enu(K: np.ndarray, R_wc: np.ndarray, centre_m: np.ndarray, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) of ENU points (N, 3) and their depth along the optical axis (N,)."""
    cam = (np.asarray(points_m, float) - np.asarray(centre_m, float)) @ R_wc  # rows: R^T (p - c)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam[:, :2] / z[:, None]) * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])
    return uv, z


def rays_enu(K: np.ndarray, R_wc: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """ENU ray directions (N, 3) through pixel coordinates (N, 2) (undistorted), unit z in the camera."""
    pix = np.asarray(pixels, float)
    x = (pix[:, 0] - K[0, 2]) / K[0, 0]
    y = (pix[:, 1] - K[1, 2]) / K[1, 1]
    return np.column_stack([x, y, np.ones(len(pix))]) @ R_wc.T


def intersect_plane(centre_m: np.ndarray, dirs: np.ndarray, normal: np.ndarray, offset_m: float) -> np.ndarray:
    """Points where rays ``centre + t dirs`` meet the plane ``normal . p = offset`` (NaN when parallel
    or behind the camera)."""
    n = np.asarray(normal, float)
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offset_m - float(np.dot(n, centre_m))) / denom
    t = np.where((np.abs(denom) > 1e-9) & (t > 0), t, np.nan)
    return np.asarray(centre_m, float) + t[:, None] * dirs
