"""The camera of the frames as the sfm stage found it (``sfm/camera_refined.json``): the focal
length, principal point and lens distortion refined in bundle adjustment from the flight itself,
or the nominal camera kept (a calibrated camera file, or a flight whose geometry cannot tell the
focal length), with where the values came from.

Keys (pixels at the frames' size, OpenCV conventions: pixel centres at integers, Brown
coefficients on normalised coordinates): ``focal_px`` (the mean of ``fx_px`` and ``fy_px``),
``fx_px``, ``fy_px``, ``cx_px``, ``cy_px``, ``k1``, ``k2``, ``p1``, ``p2``, ``frame_width_px``,
``frame_height_px``; the nominal values the stage started from (``nominal_focal_px``,
``nominal_cx_px``, ``nominal_cy_px``, ``nominal_distortion``); ``focal_change_pct`` (refined
against nominal); ``focal_sigma_px`` (1 sigma from the bundle adjustment's covariance, or the
nominal focal length's assumed uncertainty when it was kept); ``intrinsics_source``: one of
``refined``, ``calibrated``, ``nominal``; ``degenerate_reason`` (why a refinement was not kept;
null otherwise); ``camera_model`` (the COLMAP model refined: RADIAL or OPENCV) and ``checks``
(the numbers the decision was made on).

Stages read the camera through ``FlightDataset.camera()``, which returns this camera when the
file exists; only the sfm stage reads the nominal ``camera.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .base import JsonArtefact

INTRINSICS_SOURCES = ("refined", "calibrated", "nominal")


@dataclass
class CameraRefined(JsonArtefact):
    FILE: ClassVar[str] = "sfm/camera_refined.json"
    KIND: ClassVar[str] = "uvrsab.camera_refined"
    SCHEMA: ClassVar[int] = 1
    STAGE: ClassVar[str] = "sfm"

    focal_px: float
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k1: float
    k2: float
    p1: float
    p2: float
    frame_width_px: int
    frame_height_px: int
    nominal_focal_px: float
    nominal_cx_px: float
    nominal_cy_px: float
    nominal_distortion: list
    focal_change_pct: float
    focal_sigma_px: float | None
    intrinsics_source: str
    degenerate_reason: str | None = None
    camera_model: str = ""
    checks: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.intrinsics_source not in INTRINSICS_SOURCES:
            raise ValueError(f"intrinsics_source must be one of {', '.join(INTRINSICS_SOURCES)}, "
                             f"not {self.intrinsics_source!r}")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> tuple[float, float, float, float, float]:
        """(k1, k2, p1, p2, k3) in OpenCV order, k3 = 0."""
        return (float(self.k1), float(self.k2), float(self.p1), float(self.p2), 0.0)

    @property
    def focal_sigma_pct(self) -> float | None:
        return None if self.focal_sigma_px is None else 100.0 * self.focal_sigma_px / self.focal_px

    def to_json(self) -> dict[str, Any]:
        d = super().to_json()
        d["nominal_distortion"] = [float(x) for x in self.nominal_distortion]
        return d

    def camera_of(self, nominal, frame_size_px: tuple[int, int]):
        """The nominal ``Camera`` with these intrinsics: its focal length and principal point at its
        own image size, as ``Camera`` keeps them (``Camera.intrinsics`` at the frames' size gives
        back ``K``'s focal length and principal point), the distortion of the frames, and sources
        saying where they came from."""
        from dataclasses import replace

        w, h = frame_size_px
        scale = nominal.image_width_px / w  # frame pixels -> the camera's image pixels
        f_img = self.focal_px * scale
        pp = (nominal.image_width_px / 2.0 + (self.cx_px - w / 2.0) * scale,
              nominal.image_height_px / 2.0 + (self.cy_px - h / 2.0) * scale)
        how = {"refined": "refined by the sfm stage (bundle adjustment of this flight)",
               "calibrated": "camera.json's calibration, held fixed by the sfm stage",
               "nominal": "camera.json's nominal value, kept by the sfm stage"}[self.intrinsics_source]
        src = dict(nominal.sources)
        for k in ("focal_length", "principal_point", "distortion"):
            src[k] = how if self.intrinsics_source == "refined" or k not in src else f"{how}: {src[k]}"
        f_mm = f_img * nominal.sensor_width_mm / nominal.image_width_px if nominal.sensor_width_mm else None
        return replace(nominal, focal_length_px=f_img, focal_length_mm=f_mm, principal_point_px=pp,
                       distortion=self.distortion, sources=src)
