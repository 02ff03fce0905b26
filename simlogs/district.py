"""A synthetic district and its nadir survey: many buildings, a lawnmower flown 150-200 m up.

``district_site_geojson(seed, ...)`` lays out blocks of buildings (flat, gable and hip roofs,
4 to 22 m high, varied sizes and turns) over a grid of streets, with trees between them; the
world (``simlogs.world``) adds asphalt yards, paving aprons and grass fields around them.

``district_survey(seed, ...)`` flies a lawnmower over it and returns what a real aircraft would
give (``SurveyFlight``): the rendered frames, the camera's nominal intrinsics, and per frame the
*logged* telemetry (GPS with the field profile's white noise, random-walk bias and multipath
steps; barometric height with drift; the gimbal logged nadir with its pitch/yaw noise) beside
the *true* poses (for a benchmark's check only, never for the analysis). The field noise of a
real survey camera is in the true poses: the gimbal is mounted 2 to 5 degrees off nadir (drawn
per flight, not in the log), it jitters (pitch and yaw jitter logged, roll not), the true focal
length is 2 to 5 % off the nominal profile, and the images carry sensor noise and exposure drift.
Not simulated here: lens distortion, rolling shutter and the video codec (frames are photos).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.camera_pose import world_from_camera

from .demo_site import DEMO_ORIGIN
from .gen_sites import _feature
from .noise import FIELD_NOISE, exposure_gains, multipath_events, multipath_offsets_m, random_walk

ROOFS = ("flat", "gable", "hip")


def _building_ring(rng, cx: float, cy: float) -> list[tuple[float, float]]:
    w, length = rng.uniform(8, 30), rng.uniform(8, 40)
    turn = math.radians(rng.uniform(-30, 30))
    c, s = math.cos(turn), math.sin(turn)
    pts = [(-w / 2, -length / 2), (w / 2, -length / 2), (w / 2, length / 2), (-w / 2, length / 2)]
    return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts]


def district_site_geojson(seed: int = 0, extent_m=(1300.0, 700.0), block_m: float = 110.0,
                          fill: float = 0.55) -> dict:
    """Buildings in blocks of a street grid over ``extent_m`` (east, north), centred on the
    origin: in each block cell, with probability ``fill``, one to three buildings; trees beside."""
    rng = np.random.default_rng(seed)
    feats, k = [], 0
    ex, ny = extent_m
    for bx in np.arange(-ex / 2 + block_m / 2, ex / 2, block_m):
        for by in np.arange(-ny / 2 + block_m / 2, ny / 2, block_m):
            if rng.random() > fill:
                continue
            for q in range(int(rng.integers(1, 4))):
                cx, cy = bx + (q - 1) * 32 + rng.uniform(-6, 6), by + rng.uniform(-25, 25)
                roof = ROOFS[int(rng.integers(0, 3))]
                feats.append(_feature(f"B{k:03d}", _building_ring(rng, cx, cy), float(rng.uniform(4, 22)),
                                      DEMO_ORIGIN, roof))
                k += 1
            for _ in range(int(rng.integers(2, 6))):
                e, n = bx + rng.uniform(-50, 50), by + rng.uniform(45, 52) * rng.choice([-1, 1])
                lat, lon, _ = DEMO_ORIGIN.to_wgs84(e, n, 0.0)
                feats.append({"type": "Feature", "properties": {"kind": "tree", "crown_radius_m": float(rng.uniform(2, 5)),
                                                                "height_m": float(rng.uniform(6, 14))},
                              "geometry": {"type": "Point", "coordinates": [lon, lat]}})
    return {"type": "FeatureCollection", "name": f"district seed {seed}", "features": feats}


@dataclass
class SurveyFlight:
    """A rendered survey: ``images`` (BGR), the nominal ``K`` the analysis is given, per frame the
    logged ``gps_enu_m`` (N, 3: east, north, height above take-off from the barometer), the logged
    camera ``yaw_deg``, ``pitch_deg`` (gimbal), ``roll_deg`` (0: not logged), and the truth
    (``true_poses``, ``true_K``, ``mount_tilt_deg``) for the benchmark's check only."""

    images: list[np.ndarray]
    K: np.ndarray
    gps_enu_m: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    true_poses: list = field(default_factory=list)
    true_K: np.ndarray | None = None
    mount_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # off nadir, its direction, horizon tilt
    site: dict | None = None

    def true_ground_under_centre_m(self) -> np.ndarray:
        """(N, 2) east, north where each frame's principal ray meets the ground (z = 0): truth."""
        out = []
        for p in self.true_poses:
            R = world_from_camera(p.yaw_deg, p.pitch_deg, p.roll_deg)
            d = R @ np.array([0.0, 0.0, 1.0])
            t = -p.up_m / d[2]
            out.append([p.east_m + t * d[0], p.north_m + t * d[1]])
        return np.array(out)


def _rot(w: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(w, float).reshape(3, 1))[0]


def angles_of(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) degrees of a world-from-camera rotation (``world_from_camera``'s inverse)."""
    fwd = R[:, 2]
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, fwd[2]))))
    right_nominal = np.array([1.0, 0.0, 0.0])
    if math.hypot(fwd[0], fwd[1]) > 1e-9:
        yaw = math.degrees(math.atan2(fwd[0], fwd[1]))
    else:  # straight down: the heading is where the image's up points
        up = -R[:, 1]
        yaw = math.degrees(math.atan2(up[0], up[1]))
    y = math.radians(yaw)
    right_nominal = np.array([math.cos(y), -math.sin(y), 0.0])
    down_nominal = np.cross(fwd, right_nominal)
    down_nominal /= max(np.linalg.norm(down_nominal), 1e-12)
    roll = math.degrees(math.atan2(R[:, 0] @ down_nominal, R[:, 0] @ right_nominal))
    return yaw % 360.0, pitch, roll


def lawnmower_poses(lanes: int, per_lane: int, altitude_m: float, lane_spacing_m: float, step_m: float):
    """(east, north, up, heading_deg) per photo: lanes along north, flown north then south."""
    out = []
    for q in range(lanes):
        e = (q - (lanes - 1) / 2) * lane_spacing_m
        ns = (np.arange(per_lane) - (per_lane - 1) / 2) * step_m
        heading = 0.0
        if q % 2:
            ns, heading = ns[::-1], 180.0
        out += [(e, float(n), altitude_m, heading) for n in ns]
    return out


def district_survey(seed: int = 0, lanes: int = 20, per_lane: int = 20, altitude_m: float = 170.0,
                    width_px: int = 640, side_overlap: float = 0.7, forward_overlap: float = 0.8,
                    speed_m_s: float = 10.0, noise=FIELD_NOISE, render: bool = True) -> SurveyFlight:
    """The survey of ``district_site_geojson(seed)`` (see the module docstring)."""
    from .render import CameraPose, Renderer
    from .world import world_from_geojson

    rng = np.random.default_rng(seed + 1000)
    cam = load_camera(None)
    K = cam.intrinsics("photo", width_px)
    w, h = int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))
    focal_err = rng.uniform(noise.focal_error_min_pct, noise.focal_error_max_pct) * rng.choice([-1, 1]) / 100.0
    K_true = K.copy()
    K_true[0, 0] *= 1 + focal_err
    K_true[1, 1] *= 1 + focal_err
    gsd = altitude_m / K_true[0, 0]
    plan = lawnmower_poses(lanes, per_lane, altitude_m, (1 - side_overlap) * w * gsd, (1 - forward_overlap) * h * gsd)
    n = len(plan)
    step = (1 - forward_overlap) * h * gsd
    t_s = np.cumsum([0.0] + [step / speed_m_s if plan[k][3] == plan[k - 1][3] else 25.0 for k in range(1, n)])
    tilt_mag = rng.uniform(2.0, 5.0)
    tilt_dir = rng.uniform(0, 2 * math.pi)
    horizon = rng.uniform(noise.gimbal_roll_min_deg, noise.gimbal_roll_max_deg) * rng.choice([-1, 1])
    # the camera's rotation off the log, about its own axes (x right, y down, z optical): tilted
    # tilt_mag off nadir in a drawn direction, turned by the horizon tilt about the optical axis
    mount = np.radians([tilt_mag * math.cos(tilt_dir), tilt_mag * math.sin(tilt_dir), horizon])
    jit = np.radians(rng.normal(size=(n, 3)) * rng.uniform(noise.gimbal_jitter_min_deg, noise.gimbal_jitter_max_deg))
    wind = rng.normal(size=(n, 2)) * 0.8  # the position hold's error under gusts, metres
    true, logged = [], []
    for k, (e, nn, u, hd) in enumerate(plan):
        R0 = world_from_camera(hd, -90.0, 0.0)
        true.append(CameraPose(e + wind[k, 0], nn + wind[k, 1], u + rng.normal() * 0.3,
                               *angles_of(R0 @ _rot(mount) @ _rot(jit[k]))))
        # the log sees the gimbal's pitch and yaw jitter (with its noise), not its roll nor the mount
        seen = jit[k] * [1.0, 0.0, 1.0] + np.radians(rng.normal(size=3) * noise.gimbal_sigma_deg) * [1, 0, 1]
        logged.append(angles_of(R0 @ _rot(seen)))
    pos = np.array([[p.east_m, p.north_m, p.up_m] for p in true])
    gps = pos.copy()
    gps[:, :2] += random_walk(rng, t_s, noise.gps_bias_m_at_300s, dims=2)
    gps[:, :2] += rng.normal(size=(n, 2)) * noise.gps_horizontal_sigma_m
    events = multipath_events(noise, seed, float(t_s[0]), float(t_s[-1]))
    if events:
        gps[:, :2] += multipath_offsets_m(events, t_s)
    gps[:, 2] += random_walk(rng, t_s, noise.baro_drift_m_at_300s)[:, 0] + rng.normal(size=n) * noise.baro_sigma_m
    logged_yaw, logged_pitch, logged_roll = (np.array(v) for v in zip(*logged))
    site = district_site_geojson(seed)
    images = []
    if render:
        world = world_from_geojson(site, seed=seed)
        r = Renderer(world, cam, w, h, distortion=False, intrinsics=K_true)
        gains = exposure_gains(rng, t_s, noise)
        for k, p in enumerate(true):
            fr = r.render(p, noise, np.random.default_rng(seed * 100000 + k), gain=float(gains[k]))
            images.append(np.ascontiguousarray(fr.rgb[..., ::-1]))
    return SurveyFlight(images, K, gps, logged_yaw, logged_pitch, logged_roll, true, K_true,
                        (tilt_mag, math.degrees(tilt_dir), horizon), site)
