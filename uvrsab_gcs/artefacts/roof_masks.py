"""The roof masks per frame: ``masks/roof_mask/`` (one PNG per frame, 255 = roof, in the frame's own
pixel grid) and their record ``roof_mask.json`` (the settings, and per frame the backend, TTA,
whether the mask touches the border, its share of the frame, the buildings whose prior was used).

Written by the ``roof_mask`` stage, read by ``stitch`` (fused on the mosaic) and ``roof_area``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .base import JsonArtefact


@dataclass
class RoofMaskFrame:
    frame: str  # the frame's file
    backend: str
    tta: bool
    touches_border: bool | None  # None: no roof in the frame
    roof_fraction: float
    buildings: list[str]  # the buildings whose footprint seeded the search ([]: the image centre)
    seed: str  # "site" or "centre"


@dataclass
class RoofMasks(JsonArtefact):
    FILE = "roof_mask.json"
    KIND = "uvrsab.roof_masks"
    SCHEMA = 1
    STAGE = "roof_mask"
    MASKS: ClassVar[str] = "masks/roof_mask"  # the masks' folder (``ds.writing_masks(STAGE)``)

    settings: dict
    frames: list[RoofMaskFrame]

    def to_json(self) -> dict[str, Any]:
        return {"settings": self.settings, "frames": [dataclasses.asdict(f) for f in self.frames]}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "RoofMasks":
        return cls(dict(data["settings"]), [RoofMaskFrame(**f) for f in data["frames"]])

    @classmethod
    def writing_masks(cls, ds):
        """The masks' writer (a context manager: the folder appears whole or not at all)."""
        return ds.writing_masks(cls.STAGE)

    @classmethod
    def has_mask(cls, ds, frame) -> bool:
        return ds.has_mask(cls.STAGE, frame)

    @classmethod
    def read_mask(cls, ds, frame) -> np.ndarray:
        return ds.read_mask(cls.STAGE, frame)
