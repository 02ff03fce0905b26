"""A CPU ray-cast camera for the synthetic world (Open3D ``RaycastingScene``: no GPU, no OpenGL).

``Renderer(world, camera, width_px, height_px)`` builds the scene and the camera's rays once;
``render(pose)`` rotates the rays to the pose, casts them, and textures every hit with gathers
from the precomputed texture bank (mip level from the pixel footprint), facade layouts, a
Lambertian sun plus sky light, optional shadows, exposure and sensor noise. Per frame it also
returns the depth (metres along the optical axis, ``inf`` for sky) and the semantic labels
(``simlogs.world.LABELS``).

Conventions: the intrinsics are ``camera.intrinsics('video', width_px, height_px)`` in OpenCV's
convention (pixel centres at integer coordinates); with ``distortion=True`` the image is
distorted with the camera's Brown coefficients (the rays are the undistorted pixel positions).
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


def world_from_camera(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation (3x3) taking camera axes (x right, y down, z forward, OpenCV) to ENU."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    forward = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])
    right = np.array([math.cos(y), -math.sin(y), 0.0])
    down = np.cross(forward, right)
    if roll_deg:
        c, s = math.cos(r), math.sin(r)
        right, down = c * right + s * down, -s * right + c * down
    return np.column_stack([right, down, forward])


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


def camera_rays(camera: Camera, width_px: int, height_px: int, distortion: bool = True):
    """Per-pixel ray directions in the camera frame with unit z (so a hit's t is its depth),
    shape (H*W, 3) float32, and the intrinsics K."""
    K = camera.intrinsics("video", width_px, height_px)
    u, v = np.meshgrid(np.arange(width_px, dtype=np.float64), np.arange(height_px, dtype=np.float64))
    pix = np.column_stack([u.ravel(), v.ravel()])
    dist = np.asarray(camera.distortion, float)
    if distortion and np.any(dist != 0):
        und = undistort_normalised(np.column_stack([(pix[:, 0] - K[0, 2]) / K[0, 0],
                                                    (pix[:, 1] - K[1, 2]) / K[1, 1]]), dist)
    else:
        und = np.column_stack([(pix[:, 0] - K[0, 2]) / K[0, 0], (pix[:, 1] - K[1, 2]) / K[1, 1]])
    dirs = np.column_stack([und, np.ones(len(und))]).astype(np.float32)
    return dirs, K


class Renderer:
    """Renders a ``World`` through a ``Camera`` at a fixed resolution (scene and rays built once)."""

    def __init__(self, world: World, camera: Camera, width_px: int | None = None, height_px: int | None = None,
                 distortion: bool = True, shadows: bool = False, sun_azimuth_deg: float = 135.0,
                 sun_elevation_deg: float = 55.0, texture_seed: int | None = None, nthreads: int = 0,
                 threads: int | None = None):
        self.world = world
        self.camera = camera
        threads = threads or min(os.cpu_count() or 1, 4)
        w0, h0 = camera.size_px("video")
        self.width_px = int(width_px or w0)
        self.height_px = int(height_px or (round(h0 * self.width_px / w0)))
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
        self.scene.add_triangles(world.open3d_mesh())
        self.dirs_cam, self.K = camera_rays(camera, self.width_px, self.height_px, distortion)
        self.ray_len = np.linalg.norm(self.dirs_cam, axis=1).astype(np.float32)
        self.focal_px = float(self.K[0, 0])
        self.shadows = shadows
        az, el = math.radians(sun_azimuth_deg), math.radians(sun_elevation_deg)
        self.sun_enu = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)], np.float32)
        self.bank = texture_bank(world.seed if texture_seed is None else texture_seed)
        self._rays = np.empty((len(self.dirs_cam), 6), np.float32)
        self._tri_table = np.concatenate([
            world.u_axis, world.v_axis, world.uv_offset, world.tex_shift, world.tint,
            world.label[:, None], world.material[:, None], world.facade[:, None]], axis=1).astype(np.float32)
        self._chunks = max(1, min(threads, 8))
        self._pool = ThreadPoolExecutor(self._chunks) if self._chunks > 1 else None

    # -- geometry --------------------------------------------------------------------------

    def cast(self, pose: CameraPose):
        """Ray-cast a pose: world ray directions (N, 3), t (N,) (= depth), primitive ids, normals."""
        R = world_from_camera(pose.yaw_deg, pose.pitch_deg, pose.roll_deg).astype(np.float32)
        rays = self._rays
        rays[:, :3] = pose.position_m.astype(np.float32)
        np.matmul(self.dirs_cam, R.T, out=rays[:, 3:])
        hit = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        return rays[:, 3:], hit["t_hit"].numpy(), hit["primitive_ids"].numpy(), hit["primitive_normals"].numpy()

    def depth_and_labels(self, pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
        """Depth (metres along the optical axis, inf for sky) and labels, without shading."""
        _, t, prim, _ = self.cast(pose)
        labels = np.zeros(t.shape, np.uint8)
        hit = np.isfinite(t)
        labels[hit] = self.world.label[prim[hit]]
        shape = (self.height_px, self.width_px)
        return t.copy().reshape(shape), labels.reshape(shape)

    # -- shading ---------------------------------------------------------------------------

    def render(self, pose: CameraPose, noise: NoiseModel = NO_NOISE, rng: np.random.Generator | None = None,
               gain: float = 1.0, blur_poses: list[CameraPose] | None = None) -> Frame:
        """Render one frame. ``gain`` is the exposure factor; ``blur_poses`` (sub-frame poses)
        average into a motion-blurred image (depth and labels are those of ``pose``)."""
        rgb, depth, labels = self._shade(pose)
        if blur_poses:
            acc = rgb.copy()
            for p in blur_poses:
                acc += self._shade(p)[0]
            rgb = acc / (1 + len(blur_poses))
        rng = rng if rng is not None else np.random.default_rng(0)
        img = add_sensor_noise(rgb.reshape(self.height_px, self.width_px, 3), noise.image_sigma_dn, gain, rng)
        shape = (self.height_px, self.width_px)
        return Frame(img, depth.reshape(shape), labels.reshape(shape))

    def _shade(self, pose: CameraPose):
        dirs, t, prim, normals = self.cast(pose)
        t = t.copy()
        n_px = len(t)
        rgb = np.empty((n_px, 3), np.float32)
        labels = np.zeros(n_px, np.uint8)
        origin = pose.position_m.astype(np.float32)
        bounds = np.linspace(0, n_px, self._chunks + 1).astype(int)
        jobs = [(slice(a, b), dirs, t, prim, normals, origin, rgb, labels) for a, b in zip(bounds[:-1], bounds[1:])]
        if self._pool is None:
            for j in jobs:
                self._shade_chunk(*j)
        else:
            list(self._pool.map(lambda j: self._shade_chunk(*j), jobs))
        return rgb, t, labels

    def _shade_chunk(self, sl, dirs_all, t_all, prim_all, normals_all, origin, rgb_out, labels_out):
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
        p = origin[None, :] + th[:, None] * d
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
        albedo = self.bank.sample(mat, tu, tv, footprint)
        shade *= self.bank.variation_at(tu, tv)
        diffuse = np.maximum(n @ self.sun_enu, np.float32(0.0))
        if self.shadows:
            lit = np.flatnonzero(diffuse > 0)
            if len(lit):
                origins = p[lit] + n[lit] * np.float32(0.02)
                srays = np.empty((len(lit), 6), np.float32)
                srays[:, :3] = origins
                srays[:, 3:] = self.sun_enu
                occluded = self.scene.test_occlusions(o3d.core.Tensor.from_numpy(srays)).numpy()
                diffuse[lit[occluded]] = 0.0
        light = shade * (np.float32(0.42) + np.float32(0.12) * n[:, 2] + np.float32(0.62) * diffuse)
        col = albedo * (attrs[:, 10:13] * light[:, None])
        if all_hit:
            rgb[:] = col
        else:
            rgb[hit] = col
