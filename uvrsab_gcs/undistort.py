"""The one copy of lens undistortion: remap tables from the pinhole image to the frame and back,
masks moved both ways, and pixel positions undistorted (OpenCV Brown coefficients k1, k2, p1, p2,
k3; the pinhole image keeps the frame's K and size). A camera without distortion (None, or all
zeros) is left alone: the tables are None and masks and points come back as given.
"""

from __future__ import annotations

import cv2
import numpy as np


def coefficients(dist) -> np.ndarray | None:
    """The five coefficients (short lists padded with zeros), or None when there is no distortion."""
    if dist is None:
        return None
    d = np.asarray((list(dist) + [0.0] * 5)[:5], float)
    return d if np.any(d != 0) else None


def undistort_maps(K: np.ndarray, dist, size_px: tuple[int, int], map_type: int = cv2.CV_32FC1):
    """Tables for ``cv2.remap(frame, *maps)``: for each pinhole-image pixel, the frame pixel it
    comes from; None without distortion."""
    d = coefficients(dist)
    if d is None:
        return None
    K = np.asarray(K, float)
    return cv2.initUndistortRectifyMap(K, d, None, K, (int(size_px[0]), int(size_px[1])), map_type)


def redistort_maps(K: np.ndarray, dist, size_px: tuple[int, int]):
    """The inverse tables (float32 x, y): for each frame pixel, where it lies in the pinhole image;
    None without distortion."""
    d = coefficients(dist)
    if d is None:
        return None
    w, h = int(size_px[0]), int(size_px[1])
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    und = cv2.undistortPoints(np.stack([u.ravel(), v.ravel()], 1)[:, None, :], np.asarray(K, float), d,
                              P=np.asarray(K, float))[:, 0, :]
    return und[:, 0].reshape(h, w).astype(np.float32), und[:, 1].reshape(h, w).astype(np.float32)


def undistort_points(points_px: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """Frame pixel positions (N, 2) moved to the pinhole image (returned as given without distortion)."""
    d = coefficients(dist)
    if d is None:
        return points_px
    pts = np.asarray(points_px, float).reshape(-1, 1, 2)
    if not len(pts):
        return np.zeros((0, 2))
    return cv2.undistortPoints(pts, np.asarray(K, float), d, P=np.asarray(K, float))[:, 0, :]


def undistort_mask(mask: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """A boolean mask moved from the distorted frame to the pinhole image (the mask itself without distortion)."""
    maps = undistort_maps(K, dist, (mask.shape[1], mask.shape[0]))
    if maps is None:
        return mask
    return cv2.remap(mask.astype(np.uint8) * 255, maps[0], maps[1], cv2.INTER_LINEAR) >= 128


def redistort_mask(mask_und: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """A mask of the pinhole image moved back to the distorted frame (the mask itself without distortion)."""
    maps = redistort_maps(K, dist, (mask_und.shape[1], mask_und.shape[0]))
    if maps is None:
        return mask_und
    return cv2.remap(mask_und.astype(np.uint8) * 255, maps[0], maps[1], cv2.INTER_LINEAR) >= 128
