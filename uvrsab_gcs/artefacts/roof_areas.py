"""The roof_area stage's result: the roof areas (``roof_area.json``) and the roof plan
(``roof_plan.geojson``).

``roof_area.json`` holds ``buildings`` (per building: ``area_m2``, ``area_uncertainty_m2``,
``method``, ``d_m``, ``frames_used``, ``polygon_enu``, ``polygon_wgs84``, ``shape``,
``per_frame``, ``roof_plane``, ``plan_frame``, ``notes`` ...), ``main`` (the flight's own
building, whose figures are published unprefixed) with its entry's keys repeated at the top level
(``FLAT_KEYS``), and ``buildings_without_area`` (name: why). Each entry also holds its
repeatability beside its area (plugins/roof_area/repeatability.py; keys added within schema 1, which
readers that do not know them skip): ``area_per_frame`` (``{frame, area_m2}`` of every frame whose
roof is clear of the frame border), ``area_cv_pct`` (their sample standard deviation / mean, %;
null under 3 such frames or when no frame holds the roof whole, with the reason in
``area_cv_why``), ``area_per_frame_median_m2``, ``disagree_threshold_pct`` (max(2 %, 3 robust
sigma)), ``frames_disagreeing`` (``{frame, area_m2, deviation_pct}`` beyond it) and
``area_cv_agreeing_pct`` (the spread without them). Read by ``roof_layout`` (the
cross-check beside the mosaic's area), the report, the TUI and the demo table.

``roof_plan.geojson`` is a GeoJSON FeatureCollection of the plan polygons in WGS84 (properties
``name``, ``area_m2``, ``shape_class``, ``method``); its ``schema`` is a foreign member, which
GeoJSON readers ignore. The feature's geometry is the raw outline (property ``outline``:
``"raw"``); where the stage made a regular outline (plugins/roof_area/regular.py) the property
``regular`` holds it: ``geometry`` (a GeoJSON Polygon), ``area_m2``, ``area_source`` (which
outline the building's area came from), ``shape_class``, ``shape_confidence``,
``reentrant_ratio``, ``reentrant_ratio_sigma``, ``plan_irregular``, ``iou_clean_mask`` and
``raw_iou_clean_mask`` (each outline's IoU with the roof mask at the notch scale), ``notch_m``.
``roof_area.json``'s entries add ``polygon_regular_enu``/``polygon_regular_wgs84``,
``shape_raw`` (the raw outline's shape) and ``outline`` (how the regular one was made).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from .base import JsonArtefact

# the main building's keys, repeated at the top of roof_area.json (outside tools read them there)
FLAT_KEYS = ("area_m2", "area_uncertainty_m2", "method", "d_m", "frames_used", "polygon_enu", "polygon_wgs84",
             "shape", "per_frame", "roof_plane")


@dataclass
class RoofAreas(JsonArtefact):
    FILE = "roof_area.json"
    KIND = "uvrsab.roof_areas"
    SCHEMA = 1
    STAGE = "roof_area"
    FLAT_KEYS: ClassVar[tuple[str, ...]] = FLAT_KEYS

    buildings: dict[str, dict]  # name ("roof" without a site): its entry
    main: str
    buildings_without_area: dict[str, str] = dataclasses.field(default_factory=dict)

    @classmethod
    def of(cls, buildings: dict[str, dict], without: dict[str, str] | None = None) -> "RoofAreas":
        """The areas with the first building as the main one."""
        return cls(buildings=buildings, main=next(iter(buildings)), buildings_without_area=dict(without or {}))

    def to_json(self) -> dict[str, Any]:
        main = self.buildings.get(self.main) or {}
        return {"buildings": self.buildings, "main": self.main, **{k: main.get(k) for k in FLAT_KEYS},
                "buildings_without_area": self.buildings_without_area}

    def areas_m2(self) -> dict[str, float]:
        """Each building's area (those with one)."""
        return {name: float(b["area_m2"]) for name, b in self.buildings.items()
                if isinstance(b, dict) and isinstance(b.get("area_m2"), (int, float))}

    def without_area(self) -> list[str]:
        """The buildings the stage measured no area for (entries without one, then those it names)."""
        return sorted(set(self.buildings) - set(self.areas_m2())) + sorted(self.buildings_without_area)


@dataclass
class RoofPlan(JsonArtefact):
    FILE = "roof_plan.geojson"
    KIND = "uvrsab.roof_plan"
    SCHEMA = 1
    STAGE = "roof_area"

    features: list[dict]
    type: str = "FeatureCollection"

    def to_json(self) -> dict[str, Any]:
        return {"type": self.type, "features": self.features}
