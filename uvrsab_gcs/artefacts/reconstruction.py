"""The sfm stage's reconstruction as the stages after it read it: the registered cameras in the
site's ENU frame (``sfm/cameras_enu.json``) and the metric scale and placement record
(``sfm/scale.json``).

``sfm/cameras_enu.json`` is ``{"schema": ..., "cameras": [...]}``, one entry per registered frame
with the keys of ``EnuCamera``; ``sfm/scale.json`` holds the keys of ``SfmScale``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .base import JsonArtefact


@dataclass(kw_only=True)
class EnuCamera:
    """One registered frame placed in ENU: ``R_world_from_camera`` takes camera axes (x right,
    y down, z forward) to ENU; ``inlier``: its placement agrees with the log; ``model``: the
    separately placed SfM model it belongs to."""
    frame: int  # the frame's index, as frames_truth/poses.json numbers video frames
    file: str = ""
    t_s: float | None = None
    east_m: float
    north_m: float
    up_m: float
    R_world_from_camera: list
    inlier: bool = True
    model: int = 0

    @property
    def centre_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m], float)


@dataclass
class SfmCameras(JsonArtefact):
    FILE = "sfm/cameras_enu.json"
    KIND = "uvrsab.sfm_cameras"
    SCHEMA = 1
    STAGE = "sfm"

    cameras: list[EnuCamera]

    @classmethod
    def from_records(cls, records: list[dict]) -> "SfmCameras":
        return cls([EnuCamera(**r) for r in records])

    def records(self) -> list[dict]:
        """The cameras as plain dicts with the file's keys (what the algorithms take)."""
        return [dataclasses.asdict(c) for c in self.cameras]

    def to_json(self) -> dict[str, Any]:
        return {"cameras": self.records()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "SfmCameras":
        names = {f.name for f in dataclasses.fields(EnuCamera)}
        return cls([EnuCamera(**{k: v for k, v in c.items() if k in names}) for c in data["cameras"]])

    def __len__(self) -> int:
        return len(self.cameras)


_SCALE_REQUIRED = ("scale", "scale_uncertainty_pct", "scale_sources", "residual_m")


@dataclass
class SfmScale(JsonArtefact):
    """The metric scale and placement: ``scale`` (of the largest model, ``sfm/model``), its 1-sigma
    ``scale_uncertainty_pct`` (the worst placed model), ``scale_sources``, ``residual_m`` (RMS of
    the inlier camera centres against the log), the inlier, rejected and unregistered frames, one
    record per placed model (``models``) and the stage's ``timings_s``. Keys left ``None`` are not
    written (a record made by another tool may hold only the four required ones)."""
    FILE = "sfm/scale.json"
    KIND = "uvrsab.sfm_scale"
    SCHEMA = 1
    STAGE = "sfm"

    scale: float
    scale_uncertainty_pct: float | None
    scale_sources: list
    residual_m: float
    inlier_frames: Any = None
    rejected_frames: Any = None
    unregistered_frames: Any = None
    method: str | None = None
    models: list | None = None
    models_reconstructed: int | None = None
    timings_s: dict | None = None

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None or k in _SCALE_REQUIRED}

    def model_uncertainty_pct(self, model: int | None) -> float | None:
        """The 1-sigma scale uncertainty of one placed model (None: the worst of them)."""
        if model is not None:
            for rec in self.models or []:
                if rec.get("model") == model:
                    return rec.get("scale_uncertainty_pct")
        return self.scale_uncertainty_pct
