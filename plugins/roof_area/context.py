"""What measuring one building's roof needs, read from the dataset once by the stage's ``run()``:
the camera, the settings, the building's hint (its footprint), the frames with their roof masks,
and the optional inputs (the frames' images, the sfm cloud, the stitched mosaic's roof). The
algorithms take this and plain data; none of them reads the dataset."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import cv2
import numpy as np

from uvrsab_gcs.camera_pose import pose_rotation, project_enu

from .settings import RoofAreaSettings


@dataclass
class SfmCloud:
    """The sfm stage's cloud (ENU metres), each point's SfM model (None when the cloud does not
    say) and its cameras (``sfm/cameras_enu.json``'s entries)."""
    points: np.ndarray
    models: np.ndarray | None
    cameras: list[dict]


@dataclass
class MosaicRoof:
    """The stitch stage's fused roof mask on the mosaic and ``stitch/mosaic.json``."""
    info: dict
    mask: np.ndarray  # bool, the mosaic's canvas


@dataclass
class RoofContext:
    K: np.ndarray
    dist: Any  # the frames' distortion; None when they are undistorted
    size: tuple[int, int]  # frame width, height (px)
    settings: RoofAreaSettings
    frames: list  # the frames with a roof mask (dataset ``Frame``s)
    masks: dict[str, np.ndarray]  # frame file -> roof_mask's mask (bool)
    building: Any = None  # the site's building: a hint (footprint, height_m); None without a site
    site: Any = None  # the site: its buildings' footprints are not ground
    image: Callable[[Any], np.ndarray] | None = None  # a frame's BGR image; None when the frames are not kept
    baseline_poses: dict = field(default_factory=dict)  # frame file -> pose for baselines (see ``baselines``)
    sfm: SfmCloud | None = None  # read only when roof_area.use_sfm and the sfm stage wrote it
    sfm_ran: bool = False  # whether sfm/points.ply exists (named when the roof plane is not measured)
    mosaic: MosaicRoof | None = None
    dataset_root: str = ""  # named in the commands a failure suggests
    # the frames' camera centres from the sfm stage (frame file -> ENU, its inlier registered
    # cameras) and the 1-sigma of their metric scale (%); used once the roof plane is the sfm
    # cloud's (the same datum): see ``view_pose``
    sfm_centres: dict = field(default_factory=dict)
    scale_sigma_pct: dict = field(default_factory=dict)  # frame file -> its sfm model's scale 1 sigma (%)
    focal_sigma_pct: float | None = None  # the refined camera's focal length, 1 sigma (%; None: not known)
    use_sfm_centres: bool = False  # set by ``with_plane`` when the roof plane came from the sfm cloud

    @property
    def label(self) -> str:
        return self.building.name if self.building is not None else "the roof"

    @property
    def f_px(self) -> float:
        return float(self.K[0, 0])

    def for_building(self, building) -> "RoofContext":
        return dataclasses.replace(self, building=building)

    def with_plane(self, plane: dict) -> "RoofContext":
        """The context for the measurement on ``plane``: the sfm centres in use when the plane is the
        sfm cloud's (cameras and plane in one datum)."""
        return dataclasses.replace(self, use_sfm_centres=plane.get("source") == "sfm" and bool(self.sfm_centres))

    def scale_sigma_rel(self, files) -> float:
        """The sfm centres' metric scale, 1 sigma (relative), over the frames ``files`` (RMS over
        their models); 0 with the log's positions (GPS has no scale error, its noise shows in the
        frames' spread)."""
        if not self.use_sfm_centres:
            return 0.0
        v = [self.scale_sigma_pct[f] for f in files if f in self.scale_sigma_pct]
        return math.sqrt(float(np.mean(np.square(v)))) / 100.0 if v else 0.0

    def view_pose(self, f) -> tuple[np.ndarray, np.ndarray, str]:
        """A frame's camera for the ground projection: (R world-from-camera, centre ENU, where the
        centre came from). The attitude is the log's gimbal (its noise is a few tenths of a degree);
        the centre is the sfm stage's registered camera where it placed this frame and the roof plane
        is the sfm cloud's, else the log's position. Why not the sfm rotations: on a nadir flight the
        tilt of the cameras trades against the focal length and the lens distortion (a domed
        reconstruction), and a tilt error moves every edge seen below the camera; the centres are
        pinned by the many views and the log's track together. Why not the log's position: GPS noise
        and multipath steps misplace each frame's copy of the roof by tens of centimetres."""
        R = pose_rotation(f.pose)
        if self.use_sfm_centres and f.file in self.sfm_centres:
            return R, self.sfm_centres[f.file], "sfm"
        return R, np.asarray(f.pose.enu_m, float), "log"


def footprint_px(b, pose, K, size_px) -> np.ndarray | None:
    """The footprint at the site's roof height projected into the frame (pinhole). Map values (the
    footprint, ``height_m``): they only pick which mask component is this building's and which
    pixels are not ground; no reported figure comes from them, so rough is fine."""
    if pose is None or pose.enu_m is None:
        return None
    ring = np.asarray(b.footprint_enu.exterior.coords)[:, :2]
    uv, z = project_enu(K, pose_rotation(pose), pose.enu_m, np.column_stack([ring, np.full(len(ring), b.height_m)]))
    if np.any(z <= 0.5):
        return None
    w, h = size_px
    m = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m, [np.round(uv * 4).astype(np.int32)], 1, shift=2)
    return m.astype(bool) if m.any() else None


def site_footprints_px(site, pose, K, size_px) -> np.ndarray:
    """Every building's footprint in the frame (not ground, whichever building is measured)."""
    w, h = size_px
    out = np.zeros((h, w), bool)
    if site is not None:
        for other in site.buildings.values():
            p = footprint_px(other, pose, K, (w, h))
            if p is not None:
                out |= p
    return out
