"""Flight datasets for the report's honesty and browser tests: a demo-like simulated roof flight
(``capture["simulated"]`` set, a roof area its stage calls not confident, an occupancy with its 1
sigma, a gap, a stitch that broke) and a user's site loaded from an OSM export whose heights come
from ``building:levels``. Small stand-in stages in the shape of the real stages' contracts; the
numbers are made up, not measured."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from results_fixtures import FakeDistance, FakeRoofLayout, StandIn, _picture
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import Figure, StageOutput, run_stages

SIMULATED = "uvrsab simulator, noise typical, seed 7"
NOT_CONFIDENT_NOTE = ("A: every frame's roof touches the frame border (roof not fully visible): no confident area; "
                      "the area is the roof fused from the frames on its roof plane")


class Gap(FakeDistance):
    """The distance stand-in with the gap the issue quotes (2.991 m, 1 sigma 0.0148 m) and a map value."""

    def run(self, ctx):
        out = super().run(ctx)
        out.figures["gap_m"] = Figure(2.991, "m", "mean gap between the facing planes A and B")
        out.figures["uncertainty_m"] = Figure(0.0148, "m", "1 sigma: plane fits and scale")
        out.figures["storey_height_m"] = Figure(3.0, "m", "storey height used for the floors",
                                                provenance="assumed", source="default storey height 3.0 m")
        out.figures["footprint_area_m2"] = Figure(320.0, "m2", "footprint area of A in the site file",
                                                  provenance="map", source="site file footprint")
        out.notes.append("the gap combines L1 2.991 +- 0.015 m and L2 2.990 +- 0.016 m")
        return out


class DoubtfulRoofArea(StandIn):
    """A roof area of 309.0 m2 +- 1.7 m2 beside its own warning that there is no confident area."""

    name = "roof_area"
    description = "roof segmentation, Area = C (D/f)^2"
    writes = ("roof_area.json", "roof_plan.geojson")

    def run(self, ctx):
        ds = ctx.dataset
        ds.write_json("roof_area.json", {"main": "A", "area_m2": 309.0}, by=self.name)
        ds.write_json("roof_plan.geojson", {"type": "FeatureCollection", "features": [
            {"type": "Feature", "properties": {"building": "A"}, "geometry": {"type": "Polygon", "coordinates": [
                [[-21, -28], [-1, -28], [-1, -12], [-21, -12], [-21, -28]]]}}]}, by=self.name)
        pic = _picture(ds, self.name, "roof_area_mask.jpg", (120, 60, 60))
        return StageOutput(figures={
            "area_m2": Figure(309.0, "m2", "roof plan area (outline minus holes), median over frames"),
            "area_uncertainty_m2": Figure(1.7, "m2", "1 sigma: spread over frames"),
            "method": Figure("fused", "", "method"), "shape_class": Figure("rectangular", "", "plan shape"),
            "reentrant_ratio": Figure(0.0, "ratio", "ratio"),
            "B.area_m2": Figure(254.0, "m2", "roof area of B"), "B.area_uncertainty_m2": Figure(3.2, "m2", "1 sigma"),
        }, pictures=[pic], notes=[NOT_CONFIDENT_NOTE])


class Occupancy(FakeRoofLayout):
    def run(self, ctx):
        out = super().run(ctx)
        out.figures["occupancy_pct"] = Figure(1.3, "%", "NSE area inside the roof over the roof area")
        out.figures["occupancy_uncertainty_pct"] = Figure(0.21, "%", "1 sigma: half a pixel along the outlines")
        return out


STAGES = {"distance": Gap(), "roof_area": DoubtfulRoofArea(), "roof_layout": Occupancy()}


def osm_export(path: Path) -> Path:
    """An overpass-turbo GeoJSON export of two buildings: A with ``building:levels`` 4 (no height
    tag: its height is estimated), B with ``height`` 9 m."""
    from simlogs.demo_site import demo_site_geojson

    demo = {f["properties"]["name"]: f for f in demo_site_geojson()["features"] if f["properties"].get("name")}
    feats = [{"type": "Feature", "id": "way/101",
              "properties": {"building": "yes", "building:levels": "4", "name": "A"}, "geometry": demo["A"]["geometry"]},
             {"type": "Feature", "id": "way/102", "properties": {"building": "yes", "height": "9", "name": "B"},
              "geometry": demo["B"]["geometry"]}]
    path.write_text(json.dumps({"type": "FeatureCollection", "generator": "overpass-turbo",
                                "copyright": "The data included in this document is from www.openstreetmap.org.",
                                "features": feats}))
    return path


def flight(root: Path, site: dict, simulated: str | None, stages=("distance", "roof_area", "roof_layout"),
           mode: str = "roof") -> FlightDataset:
    root.parent.mkdir(parents=True, exist_ok=True)
    video, log = root.parent / f"{root.name}_DJI_20250314153012_0001_V.MP4", root.parent / f"{root.name}_DJI_0001.SRT"
    video.write_bytes(b"\0" * 2048)
    log.write_text("1\n00:00:00,000 --> 00:00:00,033\n")
    capture = {"mode": mode, "buildings": ["A", "B"], "site": site, "camera": {"name": "sim_720p"},
               "sources": {"video": str(video), "log": str(log), "log_format": "dji-srt"}}
    if simulated:
        capture["simulated"] = simulated
    ds = FlightDataset.create(root, capture=capture)
    rng = np.random.default_rng(0)
    images = [(f"frame_{i:06d}.jpg", rng.integers(0, 255, (36, 64, 3), dtype=np.uint8)) for i in range(6)]
    poses = [{"east_m": -30.0 + 8 * i, "north_m": -35.0 + 4 * i, "up_m": 27.0} for i in range(6)]
    ds.write_frames(images, poses=poses)
    ds.write_json("sync.json", {"offset_s": 12.5, "method": "optical-flow", "confidence": 0.56}, by="ingest")
    run_stages(ds, None, stages={n: STAGES[n] for n in stages})
    return ds


def demo_flight(root: Path) -> FlightDataset:
    """A demo-like simulated roof flight over the demo site."""
    from simlogs.demo_site import demo_site_geojson

    return flight(root, demo_site_geojson(), SIMULATED)


def user_site_flight(root: Path) -> FlightDataset:
    """A real (not simulated) flight over a user's site loaded from an OSM export."""
    from uvrsab_gcs.site import load_site, site_to_geojson

    root.mkdir(parents=True, exist_ok=True)
    site = load_site(osm_export(root.parent / f"{root.name}_osm.geojson"))
    return flight(root, site_to_geojson(site), None)
