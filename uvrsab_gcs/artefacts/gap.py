"""The distance stage's result (``distance.json``): the gap between two buildings, or between the
facing wings of one, with its places, planes and uncertainty.

Keys: ``mode``, ``kind`` (pair | wings), ``between`` (the two sides' buildings), the figures
``gap_m`` (the combined mean), ``min_gap_m``, ``max_gap_m``, ``uncertainty_m`` (1 sigma),
``scale_uncertainty_pct``, ``scale_sources``; ``fit_sigma_m``, ``scale_sigma_m``,
``direction_enu`` (across the gap), ``places_along``, ``distances`` (L1..Ln: ``label``,
``metres`` ...), ``planes`` (one per side), ``scale`` (the sfm stage's ``sfm/scale.json``
record), ``parts`` (each SfM model measured), ``birge_ratio``, ``pictured``, ``cloud`` and
``registered_frames``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .base import JsonArtefact


@dataclass
class Gap(JsonArtefact):
    FILE = "distance.json"
    KIND = "uvrsab.gap"
    SCHEMA = 1
    STAGE = "distance"

    mode: str | None
    kind: str
    between: list
    gap_m: float
    min_gap_m: float
    max_gap_m: float
    uncertainty_m: float
    scale_uncertainty_pct: float | None
    scale_sources: str
    fit_sigma_m: float
    scale_sigma_m: float
    direction_enu: list
    places_along: Any
    distances: list
    planes: list
    scale: dict
    parts: list
    birge_ratio: float
    pictured: str
    cloud: dict
    registered_frames: int

    FIGURES = ("gap_m", "min_gap_m", "max_gap_m", "uncertainty_m", "scale_uncertainty_pct", "scale_sources")

    def figures(self) -> dict[str, Any]:
        """The published figures by name."""
        return {k: getattr(self, k) for k in self.FIGURES}
