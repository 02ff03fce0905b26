"""A height check of a roof mask between frames: roof pixels stand a roof's height above the
ground, paving or a facade of the roof's colour next to it does not.

The ground's homography between frame i and a partner frame j (from tracked ground points, see
``area.ground_homography``, scaled as ``R + tau n^T``) gives the homography of any horizontal plane
``h`` above the ground with the baseline ``tau`` (camera j's position relative to camera i, over
camera i's height above the ground): ``H_h = H_ground + h / (d - h) tau n^T``. A plane sweep warps
frame j onto frame i at heights below the roof's measured height (the ground, a facade seen
edge-on) and at the roof's height and above (a pitched roof rises to its ridge); per pixel the
best warp of each kind. A mask pixel near the outline that most partner frames match clearly
better below the roof's height than at it is not roof, and leaves the mask; several partners at
different baselines, because a repetitive texture (paving tiles, roof tiles) matches itself one
period on at one baseline, not at all of them. Pixels without texture tell nothing and keep their
label. The footprint plays no part.
"""

from __future__ import annotations

import cv2
import numpy as np

from uvrsab_gcs.camera_pose import pose_rotation
from uvrsab_gcs.undistort import undistort_maps

LOW_HEIGHTS = (0.0, 0.25, 0.5, 0.7)  # shares of the roof's height: ground, facades, walls, kerbs
ROOF_HEIGHTS = (1.0, 1.1, 1.2, 1.3, 1.45, 1.6)  # the eaves and above (a pitched roof rises to its ridge)


def plane_homography_px(Hn_ground: np.ndarray, K: np.ndarray, pose_i, pose_j, height_m: float) -> np.ndarray:
    """Pixel homography i -> j (undistorted pixels) of the horizontal plane ``height_m`` above the
    ground, from the ground's normalised homography and the baseline from the poses."""
    d = float(pose_i.up_m)
    R_i, R_j = pose_rotation(pose_i), pose_rotation(pose_j)
    tau = R_j.T @ (np.asarray(pose_i.enu_m, float) - np.asarray(pose_j.enu_m, float)) / d
    n = R_i.T @ np.array([0.0, 0.0, -1.0])
    Hn = Hn_ground + (height_m / max(d - height_m, 1e-3)) * np.outer(tau, n)
    return K @ Hn @ np.linalg.inv(K)


def warp_error(crop_i: np.ndarray, gray_j: np.ndarray, H_px: np.ndarray, origin_xy: tuple[int, int],
               window_px: int) -> np.ndarray:
    """Local mean absolute difference between a crop of frame i (its top-left pixel at
    ``origin_xy``) and frame j warped onto it by ``H_px`` (i -> j), frame j's exposure matched to
    frame i's; infinite where the warp leaves frame j."""
    h, w = crop_i.shape
    M = H_px @ np.array([[1.0, 0.0, origin_xy[0]], [0.0, 1.0, origin_xy[1]], [0.0, 0.0, 1.0]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = cv2.warpPerspective(gray_j, M, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    valid = cv2.erode((warped >= 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    if valid.sum() < 100:
        return np.full((h, w), np.inf, np.float32)
    gain = float(np.median(crop_i[valid])) / max(float(np.median(warped[valid])), 1e-3)
    err = cv2.boxFilter(np.abs(crop_i - gain * warped), -1, (window_px, window_px))
    return np.where(valid, err, np.inf).astype(np.float32)


def height_votes(crop_i: np.ndarray, gray_j: np.ndarray, origin_xy: tuple[int, int], Hn_ground: np.ndarray,
                 K: np.ndarray, pose_i, pose_j, roof_height_m: float, window_px: int = 5, ratio: float = 0.8,
                 min_diff: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of the crop of frame i, with partner frame j (both grey float32, blurred alike):
    (low, roof), where the best warp below the roof's height matches clearly better (error below
    ``ratio`` times, and ``min_diff`` grey levels under, the best warp at the roof's height) and
    where a roof-height warp does."""
    def best(shares):
        out = None
        for k in shares:
            H = plane_homography_px(Hn_ground, K, pose_i, pose_j, k * roof_height_m)
            e = warp_error(crop_i, gray_j, H, origin_xy, window_px)
            out = e if out is None else np.minimum(out, e)
        return out

    e_low, e_roof = best(LOW_HEIGHTS), best(ROOF_HEIGHTS)
    ok = np.isfinite(e_low) & np.isfinite(e_roof)
    e_low, e_roof = np.where(ok, e_low, 0.0), np.where(ok, e_roof, 0.0)
    low = ok & (e_low < ratio * e_roof) & (e_roof - e_low > min_diff)
    roof = ok & (e_roof < ratio * e_low) & (e_low - e_roof > min_diff)
    return low, roof


def prepare_gray(image_bgr: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """The frame as the check sees it: grey, float32, undistorted (the homographies are of the
    pinhole image), lightly blurred against aliasing."""
    g = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    maps = undistort_maps(K, dist, (g.shape[1], g.shape[0]))
    if maps is not None:
        g = cv2.remap(g, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return cv2.GaussianBlur(g, (0, 0), 0.8)


def not_roof_pixels(mask_und: np.ndarray, votes: list[tuple[np.ndarray, np.ndarray]], origin_xy: tuple[int, int],
                    band_px: float, open_px: int = 2) -> np.ndarray:
    """Pixels (full frame, undistorted) within ``band_px`` inside the mask's outline that more
    partners find below the roof's height than at it, thicker than ``open_px`` (along the true
    outline the windows straddle roof edge and ground: a one-pixel sliver there is no paving)."""
    depth_in = cv2.distanceTransform(mask_und.astype(np.uint8), cv2.DIST_L2, 3)
    band = mask_und & (depth_in <= band_px)
    x0, y0 = origin_xy
    h, w = votes[0][0].shape
    score = np.zeros((h, w), np.int16)
    for low, roof in votes:
        score += low.astype(np.int16) - roof.astype(np.int16)
    out = np.zeros(mask_und.shape, bool)
    out[y0:y0 + h, x0:x0 + w] = score > 0
    out &= band
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2)
    return cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_OPEN, k) > 0


def apply_removal(mask: np.ndarray, remove: np.ndarray) -> np.ndarray:
    """The mask less the parts of ``remove`` that reach its outline (paving and facades lie along a
    roof's edge; a patch inside the roof that the test doubts is no hole in it), specks of the cut
    opened away, its largest component kept."""
    n, lab = cv2.connectedComponents((remove & mask).astype(np.uint8), connectivity=8)
    outside = cv2.dilate((~mask).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    edge_parts = np.unique(lab[outside & (lab > 0)])
    out = mask & ~np.isin(lab, edge_parts[edge_parts > 0])
    out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    n, lab = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
    if n > 2:
        sizes = np.bincount(lab.ravel(), minlength=n)
        sizes[0] = 0
        out = lab == int(np.argmax(sizes))
    return out
