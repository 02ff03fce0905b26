"""Per-frame roof area, two ways, and the roof plane they need.

* **Formula** (the paper's): ``A = C (D / f)^2`` with ``C`` the roof's pixel count in the
  undistorted frame, ``f`` the focal length in pixels and ``D`` the camera's distance to the
  roof plane. Exact for a nadir camera over a horizontal roof, wrong for oblique views.
* **Perspective**: the roof outline (pixel edges, undistorted) back-projected with the frame's
  full camera pose onto the horizontal roof plane ``up = z_roof``; the area of that polygon.
  Valid at any camera pitch.

The roof plane height comes from the imagery: from the ``sfm`` stage's cloud when it ran, else
from parallax between frame pairs: points tracked (Lucas-Kanade) from one frame to another are
triangulated with the log's poses; the ratio of the roof-edge points' depth below the camera to
the ground's removes the baseline's scale error, and the log's relative altitude (the camera's
height above the site's ground) gives ``D = A * depth_roof / depth_ground``. The site's
``height_m`` (a map value) is never used for the plane: without a measured one there is no area.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from uvrsab_gcs.camera_pose import intersect_plane, pose_rotation, project_enu, rays_enu
from uvrsab_gcs.undistort import coefficients, undistort_points


def component_at(mask: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
    """The component overlapping ``prior`` most (when given and overlapping), else nearest the centre."""
    n, lab, _, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, bool)
    if prior is not None and prior.any():
        overlap = np.bincount(lab[prior].ravel(), minlength=n)
        overlap[0] = 0
        if overlap.max() > 0:
            return lab == int(np.argmax(overlap))
    h, w = mask.shape
    ys, xs = np.nonzero(lab)
    k = int(np.argmin((xs - (w - 1) / 2) ** 2 + (ys - (h - 1) / 2) ** 2))
    return lab == lab[ys[k], xs[k]]


def touches_border(mask: np.ndarray, border_px: int = 2) -> bool:
    b = max(1, int(border_px))
    return bool(mask[:b].any() or mask[-b:].any() or mask[:, :b].any() or mask[:, -b:].any())


def outline_px(mask: np.ndarray) -> Polygon:
    """The mask's outline along the pixel edges (the contour through pixel centres grown by half
    a pixel), holes kept, as a polygon in pixel coordinates; the largest part."""
    contours, hierarchy = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return Polygon()
    polys = []
    for i, (c, h) in enumerate(zip(contours, hierarchy[0])):
        if h[3] >= 0 or len(c) < 3:
            continue
        holes = [contours[j][:, 0, :].astype(float) for j, hh in enumerate(hierarchy[0]) if hh[3] == i and len(contours[j]) >= 3]
        outer = Polygon(c[:, 0, :].astype(float))
        # holes: their contours run through the hole's boundary pixels (roof pixels): shrink by half
        hole_polys = [Polygon(hp).buffer(-0.5, join_style=2) for hp in holes]
        p = outer.buffer(0.5, join_style=2)
        for hp in hole_polys:
            if not hp.is_empty:
                p = p.difference(hp)
        polys.append(p)
    if not polys:
        return Polygon()
    best = max(polys, key=lambda g: g.area)
    if isinstance(best, MultiPolygon):
        best = max(best.geoms, key=lambda g: g.area)
    return best.simplify(0.2, preserve_topology=True)


def undistort_polygon(poly: Polygon, K: np.ndarray, dist) -> Polygon:
    """The polygon with its vertices moved from the distorted frame to the pinhole image."""
    if coefficients(dist) is None:
        return poly

    def ring(coords):
        return undistort_points(np.asarray(coords, float), K, dist)

    return Polygon(ring(poly.exterior.coords), [ring(r.coords) for r in poly.interiors]).buffer(0)


def formula_area_m2(pixels: float, d_m: float, f_px: float) -> float:
    return float(pixels * (d_m / f_px) ** 2)


def backproject(poly_px: Polygon, K: np.ndarray, R_wc: np.ndarray, centre_m: np.ndarray, z_roof_m: float) -> Polygon | None:
    """The pixel polygon (undistorted) on the horizontal plane ``up = z_roof_m``, in ENU (east, north);
    None when part of it does not meet the plane in front of the camera."""
    def ring(coords):
        pts = np.asarray(coords, float)
        p = intersect_plane(centre_m, rays_enu(K, R_wc, pts), np.array([0.0, 0.0, 1.0]), z_roof_m)
        return None if np.isnan(p).any() else p[:, :2]

    outer = ring(poly_px.exterior.coords)
    if outer is None:
        return None
    holes = [h for h in (ring(r.coords) for r in poly_px.interiors) if h is not None]
    out = Polygon(outer, holes).buffer(0)
    if isinstance(out, MultiPolygon):
        out = max(out.geoms, key=lambda g: g.area)
    return out


def camera_matrix(K: np.ndarray, R_wc: np.ndarray, centre_m: np.ndarray) -> np.ndarray:
    Rcw = R_wc.T
    return K @ np.hstack([Rcw, (-Rcw @ np.asarray(centre_m, float))[:, None]])


def _peak(values: np.ndarray, rel_bin: float = 0.01) -> float:
    """The densest value (histogram peak), refined as the median within 3 bins of it."""
    v = np.asarray(values, float)
    scale = max(float(np.median(np.abs(v))), 1e-6)
    width = rel_bin * scale
    bins = max(1, int(math.ceil((v.max() - v.min()) / width)))
    hist, edges = np.histogram(v, bins=bins)
    hist = np.convolve(np.pad(hist, 1), np.ones(3), mode="valid")
    c = 0.5 * (edges[:-1] + edges[1:])[int(np.argmax(hist))]
    near = v[np.abs(v - c) <= 3 * width]
    return float(np.median(near)) if len(near) else float(c)


def _farthest_peak(values: np.ndarray, rel_bin: float = 0.01, min_share: float = 0.25) -> float:
    """The ground: the deepest cluster with at least ``min_share`` of the largest one (trees, cars
    and other roofs are all above the ground, never below it)."""
    v = np.asarray(values, float)
    width = rel_bin * max(float(np.median(np.abs(v))), 1e-6)
    bins = max(1, int(math.ceil((v.max() - v.min()) / width)))
    hist, edges = np.histogram(v, bins=bins)
    hist = np.convolve(np.pad(hist, 2), np.ones(5), mode="valid")
    centres = 0.5 * (edges[:-1] + edges[1:])
    peaks = [i for i in range(len(hist)) if hist[i] >= min_share * hist.max()
             and hist[i] >= (hist[i - 1] if i else 0) and hist[i] >= (hist[i + 1] if i + 1 < len(hist) else 0)]
    c = centres[max(peaks)] if peaks else centres[int(np.argmax(hist))]
    near = v[np.abs(v - c) <= 3 * width]
    return float(np.median(near)) if len(near) else float(c)


def _exgr_vegetation(image_bgr: np.ndarray) -> np.ndarray:
    img = image_bgr.astype(np.float32)
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    t = b + g + r + 1e-6
    exgr = (2 * g - r - b) / t - (1.4 * r - g) / t
    return (exgr > 0.05) & (g >= b)


def _edge_height(below: np.ndarray, edge_px: np.ndarray, ground: float | None = None) -> float:
    """Depth of the roof at its outline: a line fitted to depth against distance from the outline
    (level on a flat roof, rising up a pitched one towards the ridge), taken at the outline; two
    passes, the second without the points beyond 3 MADs (rooftop objects, stray tracks). Points
    nearer the ``ground`` depth than the roof's (ground tracked along a mask that spills over the
    eaves) are left out first."""
    centre = _peak(below)
    window = 0.1 * centre if ground is None else 0.5 * max(ground - centre, 1e-6)
    keep = np.abs(below - centre) < window
    x, y = edge_px[keep], below[keep]
    if len(x) < 8 or np.ptp(x) < 2:
        return centre
    for _ in range(2):
        A = np.column_stack([np.ones(len(x)), x])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        res = y - A @ coef
        mad = 1.4826 * float(np.median(np.abs(res - np.median(res)))) + 1e-9
        ok = np.abs(res) < 3 * mad
        if ok.sum() < 8:
            break
        x, y = x[ok], y[ok]
    return float(coef[0])


def _track(gray_i, gray_j, region: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners of ``region`` in frame i tracked into frame j (forward-backward checked)."""
    pts = cv2.goodFeaturesToTrack(gray_i, count, 0.01, 5, mask=region.astype(np.uint8))
    if pts is None or len(pts) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(gray_i, gray_j, pts, None, winSize=(21, 21), maxLevel=4)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(gray_j, gray_i, nxt, None, winSize=(21, 21), maxLevel=4)
    h, w = gray_i.shape
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm((back - pts)[:, 0], axis=1) < 0.7)
    ok &= (nxt[:, 0, 0] >= 0) & (nxt[:, 0, 0] < w) & (nxt[:, 0, 1] >= 0) & (nxt[:, 0, 1] < h)
    return pts[ok, 0].astype(np.float64), nxt[ok, 0].astype(np.float64)


def ground_homography(p_i: np.ndarray, p_j: np.ndarray, K: np.ndarray, threshold_px: float = 1.0,
                      down_cam: np.ndarray | None = None) -> np.ndarray | None:
    """The ground plane's homography from frame i to frame j in normalised camera coordinates,
    scaled as ``R + t n^T / d`` (its middle singular value 1, ground points in front of camera j);
    None when the points do not fit one. ``down_cam``: the log's gravity in camera i's axes; a
    plane whose normal leans further than ``MAX_GROUND_TILT_DEG`` from it is no ground (see
    ``_deepest_plane``)."""
    H = _deepest_plane(p_i, p_j, threshold_px, K=K, down_cam=down_cam)
    if H is None:
        return None
    Hn = np.linalg.inv(K) @ H @ K
    Hn = Hn / np.linalg.svd(Hn, compute_uv=False)[1]
    x = np.column_stack([p_i, np.ones(len(p_i))]) @ np.linalg.inv(K).T
    if np.median((x @ Hn.T)[:, 2]) < 0:
        Hn = -Hn
    return Hn


# the most a ground plane's normal (from its homography) may lean from the log's gravity: the
# log's attitude is good to a few degrees, a facade's normal is 90 degrees off
MAX_GROUND_TILT_DEG = 30.0


def plane_tilt_deg(H: np.ndarray, K: np.ndarray, p_i: np.ndarray, down_cam: np.ndarray) -> float:
    """How far (degrees) the normal of the plane that induces the pixel homography ``H`` (frame i
    to j) leans from ``down_cam`` (camera i's axes), over the decompositions that put the plane's
    points ``p_i`` in front of camera i; 90 when none does."""
    _, _, _, normals = cv2.decomposeHomographyMat(H, K)
    x = np.column_stack([p_i, np.ones(len(p_i))]) @ np.linalg.inv(K).T
    down = np.asarray(down_cam, float) / np.linalg.norm(down_cam)
    tilts = [math.degrees(math.acos(min(1.0, abs(float(n[:, 0] @ down)) / np.linalg.norm(n))))
             for n in normals if np.median(x @ n[:, 0]) > 0]
    return min(tilts) if tilts else 90.0


def _deepest_plane(p_i: np.ndarray, p_j: np.ndarray, threshold_px: float, min_share: float = 0.2,
                   planes: int = 3, K: np.ndarray | None = None,
                   down_cam: np.ndarray | None = None) -> np.ndarray | None:
    """The pixel homography of the deepest plane among the points (up to ``planes`` planes, each
    with at least ``min_share`` of them): without a site, other roofs are in the ground region,
    and the ground is the plane that the others stand above (their motion relative to it is
    along the epipolar direction, the ground's relative to theirs against it). With ``down_cam``
    (the log's gravity in camera i's axes) a plane leaning more than ``MAX_GROUND_TILT_DEG`` from
    level is left out: an oblique frame's ground region holds the textured facades of the
    buildings beyond the roof, a plane that lies deeper than the ground near the camera and had
    been taken for the ground (the roof read 8 m high on a -60 degree pass)."""
    found = []
    left = np.ones(len(p_i), bool)
    counted = len(p_i)  # the points a plane's share is of: a leaning plane's are no longer
    for _ in range(planes + 1):
        if len(found) == planes or left.sum() < max(12, min_share * counted):
            break
        H, inl = cv2.findHomography(p_i[left], p_j[left], cv2.RANSAC, threshold_px, maxIters=4000, confidence=0.999)
        if H is None or inl is None or inl.sum() < max(12, min_share * counted):
            break
        idx = np.flatnonzero(left)[inl[:, 0] > 0]
        left[idx] = False
        if down_cam is None or plane_tilt_deg(H, K, p_i[idx], down_cam) <= MAX_GROUND_TILT_DEG:
            found.append((H, idx))
        else:
            counted -= len(idx)
    if not found:
        return None
    if len(found) == 1:
        return found[0][0]
    # a point of a deeper plane moves less than the nearer plane's homography predicts along
    # the flow: the deepest plane's points lag every other plane's prediction
    def lag(H, idx):
        pred = cv2.perspectiveTransform(p_i[idx][:, None, :], H)[:, 0]
        flow = pred - p_i[idx]
        return float(np.median(((p_j[idx] - pred) * flow).sum(1) / np.maximum((flow * flow).sum(1), 1e-9)))
    depth_rank = [sum(lag(Ha, idx_b) for k, (Ha, _) in enumerate(found) if k != kb)
                  for kb, (_, idx_b) in enumerate(found)]
    return found[int(np.argmin(depth_rank))][0]


def plane_parallax_below(p_i: np.ndarray, p_j: np.ndarray, is_ground: np.ndarray, K: np.ndarray, pose_i,
                         pose_j) -> np.ndarray | None:
    """Depth below camera i (metres, along the log's gravity) of each tracked point, by plane plus
    parallax: the ground's homography between the frames (from the ground points) takes out the
    relative rotation, whatever the log's attitude noise; what is left of a point's motion is its
    parallax, along the baseline and in proportion to its height over the ground divided by its
    depth (``beta = h / Z``). The baseline (camera j's position relative to camera i over the
    camera's height above the ground) comes from the log; its error scales the heights, not the
    camera's height ``pose_i.up_m``, so a 3 % baseline error moves a 5 m roof by 15 cm. None when
    the ground gives no homography."""
    R_i, R_j = pose_rotation(pose_i), pose_rotation(pose_j)
    n = R_i.T @ np.array([0.0, 0.0, -1.0])  # the ground's normal (down) in camera i's axes
    Hn = ground_homography(p_i[is_ground], p_j[is_ground], K, down_cam=n)
    if Hn is None:
        return None
    d = float(pose_i.up_m)
    tau = R_j.T @ (np.asarray(pose_i.enu_m, float) - np.asarray(pose_j.enu_m, float)) / d
    Kinv = np.linalg.inv(K)
    x = np.column_stack([p_i, np.ones(len(p_i))]) @ Kinv.T
    m = (np.column_stack([p_j, np.ones(len(p_j))]) @ Kinv.T)[:, :2]
    a = x @ Hn.T
    # m (a_z + beta tau_z) = a_xy + beta tau_xy, least squares in beta
    u = m * tau[2] - tau[None, :2]
    v = a[:, :2] - m * a[:, 2:3]
    beta = (u * v).sum(1) / np.maximum((u * u).sum(1), 1e-12)
    nx = x @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        below = d * nx / (nx + beta)
    # nothing lies above the camera or twice as deep as the ground: a track gone astray
    return np.where(np.isfinite(below) & (nx > 0) & (below > 0) & (below < 2.0 * d), below, np.nan)


def ground_region_px(image_i: np.ndarray, not_ground_i: np.ndarray, band_px: float) -> np.ndarray:
    """Where frame i's ground is: away (``band_px``) from every roof and off vegetation (trees
    stand above the ground)."""
    grow = cv2.dilate(not_ground_i.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(band_px) | 1,) * 2))
    veg = cv2.dilate(_exgr_vegetation(image_i).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    return (grow == 0) & ~veg


def pair_ground_homography(gray_i: np.ndarray, gray_j: np.ndarray, region_i: np.ndarray, K: np.ndarray,
                           dist, down_cam: np.ndarray | None = None) -> np.ndarray | None:
    """The ground's normalised homography from frame i to frame j (see ``ground_homography``; a
    leaning plane is none with ``down_cam``, the log's gravity in camera i's axes) from corners of
    ``region_i`` tracked into frame j, undistorted; None when they give none."""
    g_i, g_j = _track(gray_i, gray_j, region_i, 1500)
    if len(g_i) < 12:
        return None
    g_i, g_j = undistort_points(g_i, K, dist), undistort_points(g_j, K, dist)
    return ground_homography(g_i, g_j, K, down_cam=down_cam)


def pair_roof_distance(image_i: np.ndarray, gray_j: np.ndarray, roof_i: np.ndarray, not_ground_i: np.ndarray,
                       pose_i, pose_j, K: np.ndarray, dist, band_frac: float = 0.2,
                       min_points: int = 12, relative_pose: str = "image") -> dict | None:
    """Vertical distance from frame i's camera to the roof edge by parallax with frame j (see the
    module docstring), or None when the pair cannot tell (too few roof or ground points).

    Roof points: corners in a band inside the roof outline (the eaves of a pitched roof, the
    parapet of a flat one). Ground points: corners away from every roof and off vegetation
    (trees stand above the ground); the ground is the deepest cluster."""
    C_i, C_j = pose_i.enu_m, pose_j.enu_m
    if C_i is None or C_j is None or pose_i.up_m is None or pose_i.up_m <= 0:
        return None
    gray_i = cv2.cvtColor(image_i, cv2.COLOR_BGR2GRAY)
    h, w = roof_i.shape
    size = math.sqrt(max(roof_i.sum(), 1))
    band = max(3.0, band_frac * size)
    depth_in = cv2.distanceTransform(roof_i.astype(np.uint8), cv2.DIST_L2, 3)
    roof_region = roof_i & (depth_in <= band) & (depth_in >= 2)
    ground_region = ground_region_px(image_i, not_ground_i, band)
    r_i, r_j = _track(gray_i, gray_j, roof_region, 1500)
    g_i, g_j = _track(gray_i, gray_j, ground_region, 1500)
    if len(r_i) < min_points or len(g_i) < min_points:
        return None
    p_i, p_j = np.vstack([r_i, g_i]), np.vstack([r_j, g_j])
    p_i, p_j = undistort_points(p_i, K, dist), undistort_points(p_j, K, dist)
    is_roof = np.arange(len(p_i)) < len(r_i)
    edge_px = np.concatenate([depth_in[np.clip(np.round(r_i[:, 1]).astype(int), 0, h - 1),
                                       np.clip(np.round(r_i[:, 0]).astype(int), 0, w - 1)], np.zeros(len(g_i))])
    down_cam = pose_rotation(pose_i).T @ np.array([0.0, 0.0, -1.0])  # the log's gravity, in camera i's axes
    if relative_pose == "plane":
        below = plane_parallax_below(p_i, p_j, ~is_roof, K, pose_i, pose_j)
        if below is None:
            return None
        keep = np.ones(len(below), bool)
    elif relative_pose == "image":
        # relative rotation and baseline direction from the images (essential matrix): the log's
        # attitude noise (a few pixels) would otherwise bias the depths; the scale cancels in the ratio
        E, inl = cv2.findEssentialMat(p_i, p_j, K, cv2.RANSAC, 0.999, 0.75)
        if E is None or E.shape != (3, 3):
            return None
        _, R, t, inl2 = cv2.recoverPose(E, p_i, p_j, K, mask=inl.copy())
        Pi = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
        Pj = K @ np.hstack([R, t])
        X = cv2.triangulatePoints(Pi, Pj, p_i.T, p_j.T)
        X = (X[:3] / X[3]).T
        below = X @ down_cam
        keep = inl2[:, 0] > 0
    else:
        Pi = camera_matrix(K, pose_rotation(pose_i), C_i)
        Pj = camera_matrix(K, pose_rotation(pose_j), C_j)
        X = cv2.triangulatePoints(Pi, Pj, p_i.T, p_j.T)
        X = (X[:3] / X[3]).T
        below = C_i[2] - X[:, 2]  # depth below the camera (positive)
        keep = np.ones(len(below), bool)
    good = np.isfinite(below) & (below > 0) & keep
    rb, gb = below[is_roof & good], below[~is_roof & good]
    if len(rb) < min_points or len(gb) < min_points:
        return None
    if relative_pose == "plane" and len(gb) < 5 * min_points:
        return None  # the ground's homography from a few dozen points, in a frame that roofs fill, is no ground
    ground = _farthest_peak(gb)
    roof = _edge_height(rb, edge_px[is_roof & good], ground)
    if not (np.isfinite(roof) and ground > 0):
        return None
    ratio = roof / ground
    if not 0.05 < ratio < 1.0:
        return None
    d_m = float(pose_i.up_m) * ratio
    return {"d_m": d_m, "z_roof_m": float(C_i[2] - d_m), "ratio": float(ratio), "roof_points": int(len(rb)),
            "ground_points": int(len(gb)), "baseline_m": float(np.linalg.norm(C_j - C_i))}


def sfm_roof_height(points_enu: np.ndarray, cams: list[dict], masks: dict, K: np.ndarray, size_px: tuple[int, int],
                    band_frac: float = 0.12, point_models: np.ndarray | None = None) -> dict | None:
    """Roof-edge height from the reconstruction: cloud points that project into the roof masks'
    edge band of the registered frames; their densest height. With ``point_models`` (the SfM model
    of each point), a camera sees only its own model's points (models are placed apart by the
    log's noise: another model's roof stands a little higher or lower)."""
    w, h = size_px
    heights = []
    for cam in cams:
        if cam.get("inlier") is False:
            continue  # a camera the reconstruction's alignment rejected sits in the wrong place
        mask = masks.get(cam.get("file")) if cam.get("file") else None  # masks by frame file
        if mask is None or not mask.any():
            continue
        R = np.asarray(cam["R_world_from_camera"], float)
        C = np.array([cam["east_m"], cam["north_m"], cam["up_m"]], float)
        uv, z = project_enu(K, R, C, points_enu)
        ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        if point_models is not None:
            ok &= point_models == cam.get("model", 0)
        u, v = uv[ok, 0].astype(int), uv[ok, 1].astype(int)
        depth_in = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 3)
        band = max(3.0, band_frac * math.sqrt(mask.sum()))
        sel = mask[v, u] & (depth_in[v, u] <= band)
        heights.extend(points_enu[ok][sel, 2].tolist())
    if len(heights) < 30:
        return None
    hs = np.asarray(heights)
    z = _peak(hs)
    near = hs[np.abs(hs - z) < 0.5]
    sigma = 1.4826 * float(np.median(np.abs(near - z))) / math.sqrt(max(len(near), 1)) if len(near) else 0.5
    return {"z_roof_m": z, "points": int(len(hs)), "sigma_m": max(sigma, 0.02)}
