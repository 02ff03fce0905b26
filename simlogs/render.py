"""A CPU ray-cast camera for the synthetic world (Open3D ``RaycastingScene``: no GPU, no OpenGL).

``Renderer(world, camera, width_px, height_px)`` builds the scene and the camera's rays once;
``render(pose)`` rotates the rays to the pose, casts them, and textures every hit with gathers
from the precomputed texture bank (mip level from the pixel footprint), facade layouts, a
Lambertian sun plus sky light, optional shadows, exposure and sensor noise. Per frame it also
returns the depth (metres along the optical axis, ``inf`` for sky) and the semantic labels
(``simlogs.world.LABELS``).

Conventions: the intrinsics are ``camera.intrinsics('video', width_px, height_px)`` in OpenCV's
convention (pixel centres at integer coordinates), or the 3x3 ``intrinsics`` given (a true camera
that differs from its nominal profile: ``--noise field``); with ``distortion=True`` the image is
distorted with the camera's Brown coefficients, or the ``distortion_coeffs`` given (the rays are
the undistorted pixel positions).

Rolling shutter: ``render`` takes a list of poses instead of one, one per band of rows (equal
bands from the top), each band's rays cast from its own pose.
Poses: ``yaw_deg`` is the camera heading clockwise from north (vehicle yaw plus gimbal yaw),
``pitch_deg`` 0 looking forward (horizontal), -90 straight down; ``roll_deg`` about the optical axis.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from uvrsab_gcs.camera import Camera
from uvrsab_gcs.camera_pose import world_from_camera  # also imported from here by simlogs' callers

from .noise import NO_NOISE, NoiseModel, add_sensor_noise
from .textures import MATERIAL_ID, facade_layout, texture_bank
from .world import LABELS, World

_SKY_ZENITH = np.array([0.42, 0.60, 0.86], np.float32)
_SKY_HORIZON = np.array([0.84, 0.88, 0.93], np.float32)


@dataclass(frozen=True)
class CameraPose:
    """Camera position in ENU metres and orientation (degrees, see the module docstring)."""

    east_m: float
    north_m: float
    up_m: float
    yaw_deg: float
    pitch_deg: float
    roll_deg: float = 0.0

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m], float)


@dataclass
class Frame:
    """A rendered frame: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32, ``labels`` (H, W) uint8."""

    rgb: np.ndarray
    depth_m: np.ndarray
    labels: np.ndarray


@dataclass
class ShadowMap:
    """Sun visibility of the scene: an orthographic depth map seen from the sun.

    ``top[j, i]`` is the height along the sun direction ``s`` of the topmost surface on the
    sun ray through cell (i, j) of the plane spanned by ``a``, ``b`` (``-inf`` where only the
    ground is, which shadows nothing). A point is in shadow when something lies above it
    along ``s``; the bias grows with the surface's slope to the sun and the cell size.
    """

    a: np.ndarray
    b: np.ndarray
    s: np.ndarray
    a0_m: float
    b0_m: float
    cell_m: float
    top: np.ndarray

    def shadowed(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """True where points ``p`` (N, 3) with normals ``n`` (facing the camera) are in shadow."""
        h, w = self.top.shape
        i = np.floor((p @ self.a - self.a0_m) / self.cell_m).astype(np.int64)
        j = np.floor((p @ self.b - self.b0_m) / self.cell_m).astype(np.int64)
        inside = (i >= 0) & (j >= 0) & (i < w) & (j < h)
        out = np.zeros(len(p), bool)
        k = np.flatnonzero(inside)
        c = np.clip(n[k] @ self.s, 0.05, 1.0)
        bias = np.minimum(0.03 + 1.5 * self.cell_m * np.sqrt(1.0 - c * c) / c, 1.0)
        out[k] = self.top[j[k], i[k]] > p[k] @ self.s + bias
        return out


def build_shadow_map(scene, world: World, sun_enu: np.ndarray, cell_m: float = 0.04,
                     max_cells: int = 6_000_000) -> ShadowMap:
    """Cast one orthographic ray per cell from the sun over everything but the ground."""
    s = np.asarray(sun_enu, np.float64)
    a = np.cross([0.0, 0.0, 1.0], s)
    a = np.array([1.0, 0.0, 0.0]) if np.linalg.norm(a) < 1e-6 else a / np.linalg.norm(a)
    b = np.cross(s, a)
    casters = world.vertices[np.unique(world.triangles[world.label != LABELS["ground"]])].astype(np.float64)
    if len(casters) == 0:
        return ShadowMap(a, b, s, 0.0, 0.0, 1.0, np.full((1, 1), -np.inf, np.float32))
    ua, vb, depth = casters @ a, casters @ b, casters @ s
    a0, a1, b0, b1 = ua.min() - 1.0, ua.max() + 1.0, vb.min() - 1.0, vb.max() + 1.0
    cell = max(cell_m, math.sqrt((a1 - a0) * (b1 - b0) / max_cells))
    w, h = int(math.ceil((a1 - a0) / cell)), int(math.ceil((b1 - b0) / cell))
    lift = float(depth.max()) + 10.0
    top = np.empty((h, w), np.float32)
    ia = a0 + (np.arange(w) + 0.5) * cell
    rows = max(1, 1_000_000 // w)
    for j0 in range(0, h, rows):
        jb = b0 + (np.arange(j0, min(h, j0 + rows)) + 0.5) * cell
        A, B = np.meshgrid(ia, jb)
        origins = A.reshape(-1, 1) * a + B.reshape(-1, 1) * b + lift * s
        rays = np.concatenate([origins, np.broadcast_to(-s, origins.shape)], axis=1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays)))
        t = hit["t_hit"].numpy()
        prim = hit["primitive_ids"].numpy()
        ok = np.isfinite(t)
        ok[ok] &= world.label[prim[ok]] != LABELS["ground"]
        top[j0:j0 + len(jb)] = np.where(ok, lift - t, -np.inf).reshape(len(jb), w)
    return ShadowMap(a.astype(np.float32), b.astype(np.float32), s.astype(np.float32), float(a0), float(b0),
                     float(cell), top)


def undistort_normalised(xy_d: np.ndarray, dist, iterations: int = 100) -> np.ndarray:
    """Invert Brown distortion (OpenCV k1, k2, p1, p2, k3) on normalised coordinates by
    fixed-point iteration (OpenCV's own scheme, run to convergence)."""
    k1, k2, p1, p2, k3 = (list(map(float, dist)) + [0.0] * 5)[:5]
    xd, yd = xy_d[:, 0].astype(np.float64), xy_d[:, 1].astype(np.float64)
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x_new, y_new = (xd - dx) / radial, (yd - dy) / radial
        if max(np.abs(x_new - x).max(), np.abs(y_new - y).max()) < 1e-13:
            x, y = x_new, y_new
            break
        x, y = x_new, y_new
    return np.column_stack([x, y])


def camera_rays(camera: Camera, width_px: int, height_px: int, distortion: bool = True,
                intrinsics: np.ndarray | None = None, distortion_coeffs=None):
    """Per-pixel ray directions in the camera frame with unit z (so a hit's t is its depth),
    shape (H*W, 3) float32, and the intrinsics K (``intrinsics`` and ``distortion_coeffs``, when
    given, replace the camera's)."""
    K = camera.intrinsics("video", width_px, height_px) if intrinsics is None else np.asarray(intrinsics, float)
    u, v = np.meshgrid(np.arange(width_px, dtype=np.float64), np.arange(height_px, dtype=np.float64))
    pix = np.column_stack([u.ravel(), v.ravel()])
    dist = np.asarray(camera.distortion if distortion_coeffs is None else distortion_coeffs, float)
    if distortion and np.any(dist != 0):
        und = undistort_normalised(np.column_stack([(pix[:, 0] - K[0, 2]) / K[0, 0],
                                                    (pix[:, 1] - K[1, 2]) / K[1, 1]]), dist)
    else:
        und = np.column_stack([(pix[:, 0] - K[0, 2]) / K[0, 0], (pix[:, 1] - K[1, 2]) / K[1, 1]])
    dirs = np.column_stack([und, np.ones(len(und))]).astype(np.float32)
    return dirs, K


class Renderer:
    """Renders a ``World`` through a ``Camera`` at a fixed resolution (scene and rays built once).

    ``backend``: ``"numba"`` shades every pixel in one compiled, multi-threaded loop (the fast
    path), ``"numpy"`` with vectorised numpy over ``threads`` chunks (the reference, and the
    fallback without numba); ``"auto"`` picks numba when it is installed. Both give the same
    image. ``shadows`` looks each lit pixel up in a ``ShadowMap`` built once from the sun.
    """

    def __init__(self, world: World, camera: Camera, width_px: int | None = None, height_px: int | None = None,
                 distortion: bool = True, shadows: bool = False, sun_azimuth_deg: float = 135.0,
                 sun_elevation_deg: float = 55.0, texture_seed: int | None = None, nthreads: int = 0,
                 threads: int | None = None, backend: str = "auto", intrinsics: np.ndarray | None = None,
                 distortion_coeffs=None):
        self.world = world
        self.camera = camera
        threads = threads or min(os.cpu_count() or 1, 4)
        w0, h0 = camera.size_px("video")
        self.width_px = int(width_px or w0)
        self.height_px = int(height_px or (round(h0 * self.width_px / w0)))
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
        self.scene.add_triangles(world.open3d_mesh())
        self.dirs_cam, self.K = camera_rays(camera, self.width_px, self.height_px, distortion, intrinsics,
                                            distortion_coeffs)
        self.distortion = tuple(float(x) for x in (camera.distortion if distortion_coeffs is None
                                                   else distortion_coeffs)) if distortion else (0.0,) * 5
        self.ray_len = np.linalg.norm(self.dirs_cam, axis=1).astype(np.float32)
        self.focal_px = float(self.K[0, 0])
        self.shadows = shadows
        az, el = math.radians(sun_azimuth_deg), math.radians(sun_elevation_deg)
        self.sun_enu = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)], np.float32)
        self.bank = texture_bank(world.seed if texture_seed is None else texture_seed)
        self.shadow_map = build_shadow_map(self.scene, world, self.sun_enu) if shadows else None
        self._rays = np.empty((len(self.dirs_cam), 6), np.float32)
        self._tri_table = np.concatenate([
            world.u_axis, world.v_axis, world.uv_offset, world.tex_shift, world.tint,
            world.label[:, None], world.material[:, None], world.facade[:, None]], axis=1).astype(np.float32)
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"backend must be auto, numba or numpy, not {backend!r}")
        self._kernel = compiled_kernel() if backend in ("auto", "numba") else None
        if backend == "numba" and self._kernel is None:
            raise RuntimeError("the numba backend needs numba installed")
        self.backend = "numba" if self._kernel is not None else "numpy"
        self._chunks = max(1, min(threads, 8))
        # threads for the numpy path only (the compiled kernel runs its own)
        self._pool = ThreadPoolExecutor(self._chunks) if self._chunks > 1 and self.backend == "numpy" else None

    # -- geometry --------------------------------------------------------------------------

    def cast(self, pose: CameraPose | list[CameraPose]):
        """Ray-cast a pose (or one pose per band of rows: a rolling shutter): world ray directions
        (N, 3), t (N,) (= depth), primitive ids, normals. The rays' origins stay in ``self._rays[:, :3]``."""
        rays = self._rays
        if isinstance(pose, (list, tuple)):
            self._fill_band_rays(pose)
            hit = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
            return rays[:, 3:], hit["t_hit"].numpy(), hit["primitive_ids"].numpy(), hit["primitive_normals"].numpy()
        R = world_from_camera(pose.yaw_deg, pose.pitch_deg, pose.roll_deg).astype(np.float32)
        if numba is not None:
            _fill_rays(self.dirs_cam, R, pose.position_m.astype(np.float32), rays)
        else:
            rays[:, :3] = pose.position_m.astype(np.float32)
            np.matmul(self.dirs_cam, R.T, out=rays[:, 3:])
        hit = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        return rays[:, 3:], hit["t_hit"].numpy(), hit["primitive_ids"].numpy(), hit["primitive_normals"].numpy()

    def band_rows(self, bands: int) -> np.ndarray:
        """The first row of each of ``bands`` equal bands of rows, and the end (bands + 1 values)."""
        return np.linspace(0, self.height_px, bands + 1).round().astype(np.int64)

    def _fill_band_rays(self, poses: list[CameraPose]) -> None:
        rows = self.band_rows(len(poses))
        w = self.width_px
        for p, r0, r1 in zip(poses, rows[:-1], rows[1:]):
            R = world_from_camera(p.yaw_deg, p.pitch_deg, p.roll_deg).astype(np.float32)
            sl = slice(int(r0) * w, int(r1) * w)
            self._rays[sl, :3] = p.position_m.astype(np.float32)
            np.matmul(self.dirs_cam[sl], R.T, out=self._rays[sl, 3:])

    def depth_and_labels(self, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
        """Depth (metres along the optical axis, inf for sky) and labels, without shading."""
        _, t, prim, _ = self.cast(pose)
        labels = np.zeros(t.shape, np.uint8)
        hit = np.isfinite(t)
        labels[hit] = self.world.label[prim[hit]]
        shape = (self.height_px, self.width_px)
        return t.copy().reshape(shape), labels.reshape(shape)

    # -- shading ---------------------------------------------------------------------------

    def render(self, pose: CameraPose | list[CameraPose], noise: NoiseModel = NO_NOISE,
               rng: np.random.Generator | None = None, gain: float = 1.0, blur_poses: list | None = None,
               channel_gains=None, vignetting: np.ndarray | None = None) -> Frame:
        """Render one frame. ``gain`` is the exposure factor; ``blur_poses`` (sub-frame poses)
        average into a motion-blurred image (depth and labels are those of ``pose``). A list of
        poses in place of one is a rolling shutter (one pose per band of rows). ``channel_gains``
        (R, G, B) multiply the exposure (white balance); ``vignetting`` (H, W, 1) the light."""
        rgb, depth, labels = self._shade(pose)
        if blur_poses:
            acc = rgb.copy()
            for p in blur_poses:
                acc += self._shade(p)[0]
            rgb = acc / (1 + len(blur_poses))
        rng = rng if rng is not None else np.random.default_rng(0)
        rgb = rgb.reshape(self.height_px, self.width_px, 3)
        if vignetting is not None:
            rgb = rgb * vignetting
        if channel_gains is not None:
            rgb = rgb * np.asarray(channel_gains, np.float32)
        img = add_sensor_noise(rgb, noise.image_sigma_dn, gain, rng)
        shape = (self.height_px, self.width_px)
        return Frame(img, depth.reshape(shape), labels.reshape(shape))

    def _shade(self, pose: CameraPose):
        if self.backend == "numba":
            return self._shade_compiled(pose)
        dirs, t, prim, normals = self.cast(pose)
        t = t.copy()
        n_px = len(t)
        rgb = np.empty((n_px, 3), np.float32)
        labels = np.zeros(n_px, np.uint8)
        origins = self._rays[:, :3]
        bounds = np.linspace(0, n_px, self._chunks + 1).astype(int)
        jobs = [(slice(a, b), dirs, t, prim, normals, origins, rgb, labels) for a, b in zip(bounds[:-1], bounds[1:])]
        if self._pool is None:
            for j in jobs:
                self._shade_chunk(*j)
        else:
            list(self._pool.map(lambda j: self._shade_chunk(*j), jobs))
        return rgb, t, labels

    def _shade_compiled(self, pose: CameraPose):
        w, bank = self.world, self.bank
        dirs, t, prim, normals = self.cast(pose)
        t = t.copy()
        n_px = len(t)
        base = np.empty((n_px, 3), np.float32)
        light = np.empty(n_px, np.float32)
        sun = np.empty(n_px, np.float32)
        labels = np.empty(n_px, np.uint8)
        sm = self.shadow_map
        if sm is not None:
            sm_axes = np.stack([sm.a, sm.b, sm.s]).astype(np.float32)
            sm_params = np.array([sm.a0_m, sm.b0_m, sm.cell_m], np.float64)
            sm_top = sm.top
        else:
            sm_axes, sm_params, sm_top = np.zeros((3, 3), np.float32), np.zeros(3), np.zeros((1, 1), np.float32)
        self._kernel(t, prim, normals, dirs, self.ray_len, self._rays[:, :3], self._tri_table,
                     w.facade_table, w.ground_map, float(w.ground_map_origin_m[0]), float(w.ground_map_origin_m[1]),
                     float(w.ground_map_cell_m), bank._packed, bank._bases, bank._inv_texel, bank.level_size,
                     float(bank.texel_m), np.float32(bank.tile_px * bank.texel_m * 512), bank.variation,
                     np.float32(1.0 / bank.variation_m), np.float32(bank.variation.shape[0] * bank.variation_m * 64),
                     bank.detail, np.float32(1.0 / bank.detail_m), np.float32(bank.detail.shape[0] * bank.detail_m * 4096),
                     self.sun_enu, float(1.0 / self.focal_px), _SKY_HORIZON, _SKY_ZENITH,
                     sm is not None, sm_axes, sm_params, sm_top, base, light, sun, labels)
        light += sun
        base *= light[:, None]
        return base, t, labels

    def _shade_chunk(self, sl, dirs_all, t_all, prim_all, normals_all, origins_all, rgb_out, labels_out):
        w = self.world
        t = t_all[sl]
        dirs = dirs_all[sl]
        ray_len = self.ray_len[sl]
        rgb = rgb_out[sl]
        finite = np.isfinite(t)
        miss = np.flatnonzero(~finite)
        if len(miss):  # sky: a gradient with the ray's elevation
            el = np.sqrt(np.clip(dirs[miss, 2] / ray_len[miss], 0.0, 1.0))
            rgb[miss] = (_SKY_HORIZON[None, :] + el[:, None] * (_SKY_ZENITH - _SKY_HORIZON)[None, :]) * 255.0
        hit = np.flatnonzero(finite)
        if len(hit) == 0:
            return
        all_hit = len(hit) == len(t)
        tri = prim_all[sl] if all_hit else prim_all[sl][hit]
        th = t if all_hit else t[hit]
        d = dirs if all_hit else dirs[hit]
        rl = ray_len if all_hit else ray_len[hit]
        attrs = np.take(self._tri_table, tri, axis=0)
        p = (origins_all[sl] if all_hit else origins_all[sl][hit]) + th[:, None] * d
        label = attrs[:, 13].astype(np.uint8)
        if all_hit:
            labels_out[sl] = label
        else:
            labels_out[sl.start + hit] = label
        mat = attrs[:, 14].astype(np.int16)
        u = p[:, 0] * attrs[:, 0] + p[:, 1] * attrs[:, 1] + p[:, 2] * attrs[:, 2] + attrs[:, 6]
        v = p[:, 0] * attrs[:, 3] + p[:, 1] * attrs[:, 4] + p[:, 2] * attrs[:, 5] + attrs[:, 7]
        n = normals_all[sl] if all_hit else normals_all[sl][hit]
        cos_view = (n[:, 0] * d[:, 0] + n[:, 1] * d[:, 1] + n[:, 2] * d[:, 2]) / rl
        n = n * np.where(cos_view > 0, np.float32(-1.0), np.float32(1.0))[:, None]  # two-sided: face the camera
        footprint = th * rl * np.float32(1.0 / self.focal_px) / np.maximum(np.abs(cos_view), np.float32(0.2))
        shade = np.ones(len(th), np.float32)
        fac = np.flatnonzero(label == LABELS["facade"])
        if len(fac):  # facades: windows, doors, ledges
            rows = w.facade_table[attrs[fac, 15].astype(np.int64)]
            fmat, fshade = facade_layout(u[fac], v[fac], rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3],
                                         rows[:, 4], rows[:, 5])
            over = fmat >= 0
            mat[fac[over]] = fmat[over]
            shade[fac] = fshade
        gnd = np.flatnonzero(label == LABELS["ground"])
        if len(gnd):  # ground: material map near the buildings
            gm = w.ground_map
            ix = np.floor((p[gnd, 0] - w.ground_map_origin_m[0]) / w.ground_map_cell_m).astype(np.int64)
            iy = np.floor((p[gnd, 1] - w.ground_map_origin_m[1]) / w.ground_map_cell_m).astype(np.int64)
            inside = (ix >= 0) & (iy >= 0) & (ix < gm.shape[1]) & (iy < gm.shape[0])
            mat[gnd[inside]] = gm[iy[inside], ix[inside]]
        tu, tv = u + attrs[:, 8], v + attrs[:, 9]
        albedo = self.bank.sample(mat, tu, tv, footprint.astype(np.float32))
        shade *= self.bank.variation_at(tu, tv) * self.bank.detail_at(tu, tv, footprint.astype(np.float32))
        diffuse = np.maximum(n @ self.sun_enu, np.float32(0.0))
        if self.shadow_map is not None:
            lit = np.flatnonzero(diffuse > 0)
            if len(lit):
                diffuse[lit[self.shadow_map.shadowed(p[lit], n[lit])]] = 0.0
        light = shade * (np.float32(0.42) + np.float32(0.12) * n[:, 2] + np.float32(0.62) * diffuse)
        col = albedo * (attrs[:, 10:13] * light[:, None])
        if all_hit:
            rgb[:] = col
        else:
            rgb[hit] = col


# ---------------------------------------------------------------------------------------------
# the compiled shading kernel (numba): the same shading as ``_shade_chunk``, one fused loop


try:
    import numba
except ImportError:  # the numpy path still works
    numba = None

if numba is not None:
    if numba.config.THREADING_LAYER == "default":
        numba.config.THREADING_LAYER = "workqueue"  # always there; TBB may be too old, OpenMP absent

    _GLASS, _DOOR, _LEDGE = MATERIAL_ID["glass"], MATERIAL_ID["door"], MATERIAL_ID["ledge"]
    _FACADE, _GROUND = LABELS["facade"], LABELS["ground"]

    @numba.njit(parallel=True, cache=True)
    def _fill_rays(dirs_cam, R, origin, out):
        for i in numba.prange(dirs_cam.shape[0]):
            x, y, z = dirs_cam[i, 0], dirs_cam[i, 1], dirs_cam[i, 2]
            out[i, 0], out[i, 1], out[i, 2] = origin[0], origin[1], origin[2]
            out[i, 3] = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z
            out[i, 4] = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z
            out[i, 5] = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z

    @numba.njit(cache=True, inline="always")
    def _facade_cell(u, v, length, bay, floor_h, top, door_bay, key):
        bay_i = math.floor(u / bay)
        lu = u - bay_i * bay - 0.5 * bay
        floor_i = math.floor(v / floor_h)
        lv = v - floor_i * floor_h
        mat, shade = -1, 1.0
        half_w = min(0.7, 0.25 * bay)
        sill, win_h = 0.9, 1.4
        room = (floor_i * floor_h + sill + win_h < top - 0.25) and (length >= 1.5)
        ax = abs(lu)
        if ax < half_w and lv > sill and lv < sill + win_h and room:
            h = math.sin(bay_i * 12.9898 + floor_i * 78.233 + key * 437.1) * 43758.5453
            h = h - math.floor(h)
            mat, shade = _GLASS, 0.55 + 0.8 * h
            if h < 0.12:
                mat = _DOOR
            if ax > half_w - 0.07 or lv < sill + 0.07 or lv > sill + win_h - 0.07 or ax < 0.035:
                mat, shade = _LEDGE, 1.0
        if ax < half_w + 0.1 and lv > sill - 0.1 and lv <= sill and room:
            mat, shade = _LEDGE, 0.9
        if floor_i == 0 and bay_i == door_bay and ax < 0.55 and lv < 2.2:
            mat, shade = _DOOR, 1.0
            if ax > 0.48 or lv > 2.13:
                mat = _LEDGE
        if ((lv < 0.15 and floor_i >= 1) or v > top - 0.3) and v <= top:
            mat, shade = _LEDGE, 0.95
        if v < 0.35:
            mat, shade = _LEDGE, 0.6
        return mat, shade

    @numba.njit(parallel=True, cache=True)
    def _shade_kernel(t, prim, normals, dirs, ray_len, origins, tri, fac_tab, gmap, g_x0, g_y0, g_cell,
                     packed, bases, inv_texel, level_size, texel_m, tile_period, var, var_inv, var_period,
                     detail, det_inv, det_period, sun, inv_focal, sky_h, sky_z, use_shadows, sm_axes, sm_params, sm_top,
                     out_base, out_light, out_sun, out_labels):
        n_levels = level_size.shape[0]
        gh, gw = gmap.shape
        vn = var.shape[0]
        dn = detail.shape[0]
        for i in numba.prange(t.shape[0]):
            ti = t[i]
            rl = ray_len[i]
            dx, dy, dz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
            if not math.isfinite(ti):
                el = math.sqrt(min(max(dz / rl, 0.0), 1.0))
                for c in range(3):
                    out_base[i, c] = (sky_h[c] + el * (sky_z[c] - sky_h[c])) * 255.0
                out_light[i] = 1.0
                out_sun[i] = 0.0
                out_labels[i] = 0
                continue
            k = prim[i]
            px, py, pz = origins[i, 0] + ti * dx, origins[i, 1] + ti * dy, origins[i, 2] + ti * dz
            label = int(tri[k, 13])
            mat = int(tri[k, 14])
            u = px * tri[k, 0] + py * tri[k, 1] + pz * tri[k, 2] + tri[k, 6]
            v = px * tri[k, 3] + py * tri[k, 4] + pz * tri[k, 5] + tri[k, 7]
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
            cos_view = (nx * dx + ny * dy + nz * dz) / rl
            if cos_view > 0:
                nx, ny, nz = -nx, -ny, -nz
            footprint = ti * rl * inv_focal / max(abs(cos_view), 0.2)
            shade = 1.0
            if label == _FACADE:
                f = int(tri[k, 15])
                fm, fs = _facade_cell(u, v, fac_tab[f, 0], fac_tab[f, 1], fac_tab[f, 2], fac_tab[f, 3],
                                     fac_tab[f, 4], fac_tab[f, 5])
                if fm >= 0:
                    mat = fm
                shade = fs
            elif label == _GROUND:
                ix = int(math.floor((px - g_x0) / g_cell))
                iy = int(math.floor((py - g_y0) / g_cell))
                if ix >= 0 and iy >= 0 and ix < gw and iy < gh:
                    mat = gmap[iy, ix]
            tu = numba.float32(u + tri[k, 8])
            tv = numba.float32(v + tri[k, 9])
            ratio = numba.float32(footprint) * numba.float32(1.0 / texel_m)
            vu = int(numba.float32(tu + var_period) * var_inv) & (vn - 1)
            vv = int(numba.float32(tv + var_period) * var_inv) & (vn - 1)
            shade *= var[vv, vu]
            # float32 arithmetic, as the numpy path does, so both pick the same texels
            if ratio < 1.0:  # close up: bilinear between the finest texels, and the fine grain
                du = int(numba.float32(tu + det_period) * det_inv) & (dn - 1)
                dv = int(numba.float32(tv + det_period) * det_inv) & (dn - 1)
                shade *= numba.float32(1.0) + (detail[dv, du] - numba.float32(1.0)) * (numba.float32(1.0) - ratio)
                size = level_size[0]
                x = numba.float32(numba.float32(tu + tile_period) * inv_texel[0]) - numba.float32(0.5)
                y = numba.float32(numba.float32(tv + tile_period) * inv_texel[0]) - numba.float32(0.5)
                x0, y0 = math.floor(x), math.floor(y)
                fx, fy = x - x0, y - y0
                i0, j0 = int(x0) & (size - 1), int(y0) & (size - 1)
                i1, j1 = (i0 + 1) & (size - 1), (j0 + 1) & (size - 1)
                b0 = bases[mat, 0]
                t00, t10 = packed[b0 + j0 * size + i0], packed[b0 + j0 * size + i1]
                t01, t11 = packed[b0 + j1 * size + i0], packed[b0 + j1 * size + i1]
                for c in range(3):
                    sh = 8 * c
                    top = ((t00 >> sh) & 255) * (1 - fx) + ((t10 >> sh) & 255) * fx
                    bottom = ((t01 >> sh) & 255) * (1 - fx) + ((t11 >> sh) & 255) * fx
                    out_base[i, c] = (top * (1 - fy) + bottom * fy) * tri[k, 10 + c] * shade
            else:
                level = min(int(math.log2(max(ratio, 1.0))), n_levels - 1)
                size = level_size[level]
                inv = inv_texel[level]
                iu = int(numba.float32(tu + tile_period) * inv) & (size - 1)
                iv = int(numba.float32(tv + tile_period) * inv) & (size - 1)
                texel = packed[bases[mat, level] + iv * size + iu]
                out_base[i, 0] = (texel & 255) * tri[k, 10] * shade
                out_base[i, 1] = ((texel >> 8) & 255) * tri[k, 11] * shade
                out_base[i, 2] = ((texel >> 16) & 255) * tri[k, 12] * shade
            out_light[i] = 0.42 + 0.12 * nz
            cos_sun = nx * sun[0] + ny * sun[1] + nz * sun[2]
            out_sun[i] = 0.0
            if cos_sun > 0:
                out_sun[i] = 0.62 * cos_sun
                if use_shadows:
                    si = int(math.floor((px * sm_axes[0, 0] + py * sm_axes[0, 1] + pz * sm_axes[0, 2]
                                         - sm_params[0]) / sm_params[2]))
                    sj = int(math.floor((px * sm_axes[1, 0] + py * sm_axes[1, 1] + pz * sm_axes[1, 2]
                                         - sm_params[1]) / sm_params[2]))
                    if si >= 0 and sj >= 0 and si < sm_top.shape[1] and sj < sm_top.shape[0]:
                        c = min(max(nx * sm_axes[2, 0] + ny * sm_axes[2, 1] + nz * sm_axes[2, 2], 0.05), 1.0)
                        bias = min(0.03 + 1.5 * sm_params[2] * math.sqrt(1.0 - c * c) / c, 1.0)
                        if sm_top[sj, si] > px * sm_axes[2, 0] + py * sm_axes[2, 1] + pz * sm_axes[2, 2] + bias:
                            out_sun[i] = 0.0
            out_labels[i] = label




def compiled_kernel():
    """The numba shading kernel (compiled, or loaded from numba's on-disk cache, on first call);
    None when numba is not installed (the renderer then uses its numpy path)."""
    return _shade_kernel if numba is not None else None
