"""What measuring one building's roof needs, read from the dataset once by the stage's ``run()``:
the camera, the settings, the building's hint (its footprint), the frames with their roof masks,
and the optional inputs (the frames' images, the sfm cloud, the stitched mosaic's roof). The
algorithms take this and plain data; none of them reads the dataset."""

from __future__ import annotations

import dataclasses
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

    @property
    def label(self) -> str:
        return self.building.name if self.building is not None else "the roof"

    @property
    def f_px(self) -> float:
        return float(self.K[0, 0])

    def for_building(self, building) -> "RoofContext":
        return dataclasses.replace(self, building=building)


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
