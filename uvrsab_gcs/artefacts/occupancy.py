"""The roof layout and NSE occupancy (``roof_layout.json``): occupancy = NSE inside the roof / roof.

Written by the ``roof_layout`` stage, read by the report and the demo's table. Each object is a
connected NSE region with its pixel box, centre, area and (when the mosaic is anchored) its
centre in site ENU metres and its size; ``roof_area_stage_m2`` sets the roof_area stage's
areas beside the mosaic's.

``roofs`` (added in stage version 4, optional: a file written before it reads, as None) holds each
roof's own occupancy, name -> ``occupancy_pct``, ``occupancy_uncertainty_pct``, ``roof_area_m2``
(and its 1 sigma), ``nse_area_m2`` (and its 1 sigma), ``roof_px``, ``nse_px``,
``nse_at_outline_px``, ``footprint`` ("site", "detected" or null: a connected roof named roofN),
``components``, ``bbox_px``, ``centre_px``, ``centre_enu`` (null unless anchored) and ``objects``
(the ids of its objects in ``objects``). The top-level keys stay the whole roof mask's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .base import JsonArtefact


@dataclass
class LayoutObject:
    id: int
    bbox_px: list[int]  # x, y, width, height on the mosaic
    centre_px: list[float]
    area_px: int
    area_m2: float | None
    centre_enu: list[float] | None
    size_m: list[float] | None = None  # only when the mosaic is anchored (absent from the file otherwise)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if d["size_m"] is None:
            del d["size_m"]
        return d


@dataclass
class Occupancy(JsonArtefact):
    FILE = "roof_layout.json"
    KIND = "uvrsab.occupancy"
    SCHEMA = 1
    STAGE = "roof_layout"

    occupancy_pct: float | None
    occupancy_uncertainty_pct: float | None
    nse_edge_sigma_px: float
    roof_edge_sigma_px: float
    roof_area_m2: float | None
    nse_area_m2: float | None
    roof_px: int
    nse_px: int
    nse_outside_roof_px: int
    m_per_px: float | None
    anchored: bool
    roof_source: str | None
    frames_used: int | None
    mosaic_rmse_px: float | None
    objects: list[LayoutObject]
    roof_area_stage_m2: float | None
    roof_area_stage_buildings_m2: dict[str, float] | None
    roofs: dict[str, dict] | None = None  # per roof (stage version 4); None in an older file

    def to_json(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["objects"] = [o.to_json() for o in self.objects]
        return d

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "Occupancy":
        out = super().from_json(data)
        out.objects = [o if isinstance(o, LayoutObject) else LayoutObject(**o) for o in out.objects or []]
        return out
