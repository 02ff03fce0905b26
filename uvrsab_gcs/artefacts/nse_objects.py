"""The rooftop objects (NSE) found on the mosaic: ``nse.json`` and its mask ``stitch/nse_mask.png``.

Written by the ``nse`` stage, read by ``roof_layout``. The mask (255 = NSE) has the mosaic's size;
the JSON says which backend found them, whether the SfM height test was used, the counts of
pixels and boundary pixels, and each outline's 1-sigma edge error (``edge_sigma_px``).

Schema 2 (issue 28) adds ``items``: the objects themselves, largest first, each a dict with ``id``
(1..objects), ``kind`` (``solar_panel``, ``cylinder`` or ``box``, by the rule in
``plugins.nse.objects``), ``area_px``, ``area_m2`` (None without a scale), ``height_above_roof_m``
(None where the flight gave no parallax on it) and ``height_source`` (where the height came from, or
why there is none), ``outline_px`` ([[x, y], ...] mosaic pixels) and ``outline_enu`` ([[e, n], ...]
site metres; None when the mosaic is not anchored). A schema-1 file (no ``items``) is refused with
the base's error: run the nse stage again.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .base import JsonArtefact


@dataclass
class NseObjects(JsonArtefact):
    FILE = "nse.json"
    KIND = "uvrsab.nse_objects"
    SCHEMA = 2  # 2: items (each object's kind, outline, area, height above the roof)
    STAGE = "nse"
    MASK: ClassVar[str] = "stitch/nse_mask.png"

    backend: str  # "classical" or "onnx:NAME"
    height_test: bool
    objects: int
    nse_px: int
    nse_boundary_px: int
    edge_sigma_px: float  # 1 sigma of an object's outline, mosaic pixels
    roof_px: int
    roof_boundary_px: int
    nse_area_m2: float | None
    items: list[dict] = field(default_factory=list)

    def save(self, ds, by: str | None = None, mask: np.ndarray | None = None):
        """The mask (bool, the mosaic's size) when given, then the JSON."""
        if mask is not None:
            ds.write_image(self.MASK, (np.asarray(mask) > 0).astype(np.uint8) * 255, by=by or self.STAGE)
        return super().save(ds, by=by)

    @classmethod
    def read_mask(cls, ds) -> np.ndarray:
        import cv2

        return ds.read_image(cls.MASK, cv2.IMREAD_GRAYSCALE) > 127
