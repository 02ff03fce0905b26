"""The buildings stage's result: the site found in a survey by its heights (``site_detected.geojson``).

A GeoJSON FeatureCollection that ``uvrsab_gcs.site.load_site`` reads like any site file (it can be
planned on): one Polygon feature per detected building, its outline in WGS84 (lon, lat) measured
from the survey's height-above-ground grid, with properties ``name``, ``height_m`` (roof top above
the ground beside it), ``height_sigma_m`` (1 sigma), ``roof`` (flat, gable or hip, from the roof
planes found), ``ground_alt_m`` (the ground model's altitude there), ``area_m2``, ``provenance``
(``measured``; ``simulated`` when measured on a simulated flight), ``roof_planes`` (tilt and point
count of each), ``vegetation_share``, ``planar_share``, and ``site_name`` (with a site file given:
the site building whose footprint picked it, else null). The site's own footprints are never
written here: the outline is always the detected one.

Foreign members (GeoJSON readers ignore them): ``schema``; ``frame`` (the local ENU frame the
outlines were measured in); ``rejected`` (the regions that stand above the ground but are no
building: kind ``tree``, ``rough``, ``small``, with why, area and centre in ENU); ``not_found``
(with a site file: the site's buildings no detection matched, name -> why); ``unpicked`` (with a
site file: detected buildings under no site footprint); ``ground`` (the ground model's figures).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .base import JsonArtefact


@dataclass
class SiteDetected(JsonArtefact):
    FILE = "site_detected.geojson"
    KIND = "uvrsab.site_detected"
    SCHEMA = 1
    STAGE = "buildings"

    features: list[dict]
    frame: dict
    rejected: list[dict] = field(default_factory=list)
    not_found: dict[str, str] = field(default_factory=dict)
    unpicked: list[dict] = field(default_factory=list)
    ground: dict = field(default_factory=dict)
    type: str = "FeatureCollection"
    name: str = "site_detected"

    def to_json(self) -> dict[str, Any]:
        return {"type": self.type, "name": self.name, "features": self.features, "frame": self.frame,
                "rejected": self.rejected, "not_found": self.not_found, "unpicked": self.unpicked,
                "ground": self.ground}

    def building_names(self) -> list[str]:
        return [str(f.get("properties", {}).get("name")) for f in self.features]
