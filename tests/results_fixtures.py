"""Flight datasets with results in the shape of the analysis stages' contracts (distance,
roof_area, roof_layout), made by small stand-in stages through the dataset API; for the report,
the TUI's Results screen and the demo table tests. The numbers are made up, not measured."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import Figure, Stage, StageOutput, run_stages


def _picture(ds, stage, name, colour):
    img = np.zeros((60, 90, 3), np.uint8)
    img[:, :] = colour
    img[20:40, 30:60] = (255, 255, 255)
    return ds.write_picture(stage, name, img)


class StandIn(Stage):
    """A stand-in analysis stage: like the real ones, it reads the frames."""

    reads = ("frames",)


class FakeDistance(StandIn):
    name = "distance"
    description = "facing planes in the SfM cloud, scaled by the flight log"
    writes = ("distance.json",)

    @dataclass
    class Settings:
        slice_m: float = 0.5

    def run(self, ctx):
        ds = ctx.dataset
        ctx.progress(0.5, "planes")
        ds.write_json("distance.json", {
            "mode": ds.mode, "between": ["A", "B"],
            "distances": [{"label": f"L{i + 1}", "metres": 3.0 + 0.01 * i, "at_enu": [-1.0, -26.0 + 3 * i, 6.0]}
                          for i in range(4)],
            "planes": [{"building": "A", "normal_enu": [1.0, 0.0, 0.0], "point_enu": [-1.0, -20.0, 6.0],
                        "inliers": 900, "rms_m": 0.02},
                       {"building": "B", "normal_enu": [-1.0, 0.0, 0.0], "point_enu": [2.0, -20.0, 6.0],
                        "inliers": 850, "rms_m": 0.03}],
            "scale": {"source": "gps", "uncertainty_pct": 0.8}}, by=self.name)
        pics = [_picture(ds, self.name, "distance_top.png", (40, 90, 160)),
                _picture(ds, self.name, "distance_along_gap.png", (40, 160, 90))]
        return StageOutput(figures={
            "gap_m": Figure(3.015, "m", "mean gap between the facing planes A and B"),
            "min_gap_m": Figure(3.0, "m", "smallest distance"), "max_gap_m": Figure(3.03, "m", "largest"),
            "uncertainty_m": Figure(0.04, "m", "1-sigma uncertainty of the gap"),
            "registered_frames": Figure(40, "", "frames in the reconstruction")}, pictures=pics)


class FakeRoofArea(StandIn):
    name = "roof_area"
    description = "roof segmentation, Area = C (D/f)^2"
    writes = ("roof_area.json", "roof_plan.geojson")

    def run(self, ctx):
        ds = ctx.dataset
        ds.write_json("roof_area.json", {"main": "A", "area_m2": 318.0}, by=self.name)
        ds.write_json("roof_plan.geojson", {"type": "FeatureCollection", "features": [
            {"type": "Feature", "properties": {"building": "A"}, "geometry": {"type": "Polygon", "coordinates": [
                [[-21, -28], [-1, -28], [-1, -12], [-21, -12], [-21, -28]]]}}]}, by=self.name)
        pic = _picture(ds, self.name, "roof_mask_overlay.png", (120, 60, 60))
        return StageOutput(figures={
            "area_m2": Figure(318.0, "m²", "roof area of A"),
            "area_uncertainty_m2": Figure(9.0, "m²", "1-sigma"), "method": Figure("segmentation", "", "method"),
            "shape_class": Figure("rectangular", "", "plan shape"), "reentrant_ratio": Figure(0.0, "", "ratio"),
            "plan_irregular": Figure(False, "", "re-entrant corners beyond 15 %"),
            "B.area_m2": Figure(254.0, "m²", "roof area of B"), "B.shape_class": Figure("L", "", "plan shape"),
            "B.reentrant_ratio": Figure(0.2, "", "ratio")}, pictures=[pic])


class FakeRoofLayout(StandIn):
    name = "roof_layout"
    description = "stitched roof mosaic with NSE detections"
    writes = ("roof_layout.json",)

    def run(self, ctx):
        ds = ctx.dataset
        ds.write_json("roof_layout.json", {"objects": [
            {"kind": "water_tank", "bbox_px": [10, 10, 30, 30], "centre_enu": [-15.0, -17.0], "area_m2": 3.1}]},
            by=self.name)
        pic = _picture(ds, self.name, "mosaic.png", (60, 120, 120))
        return StageOutput(figures={"occupancy_pct": Figure(1.3, "%", "NSE area / roof area"),
                                    "nse_area_m2": Figure(4.1, "m²", "NSE area")}, pictures=[pic])


class Broken(StandIn):
    name = "broken"
    description = "a stage that fails"
    writes = ("broken.json",)

    def run(self, ctx):
        raise ValueError("no facade found in the cloud; fly closer and try again")


FAKE_STAGES = {"distance": FakeDistance(), "roof_area": FakeRoofArea(), "roof_layout": FakeRoofLayout(),
               "broken": Broken()}


def make_dataset(root: Path, mode: str = "roof", stages: tuple[str, ...] = ("distance", "roof_area", "roof_layout"),
                 run: bool = True) -> FlightDataset:
    from simlogs.demo_site import demo_site_geojson

    ds = FlightDataset.create(root, capture={"mode": mode, "buildings": ["A", "B"], "site": demo_site_geojson(),
                                             "camera": {"name": "sim_720p"}})
    rng = np.random.default_rng(0)
    images = [(f"frame_{i:06d}.jpg", rng.integers(0, 255, (36, 64, 3), dtype=np.uint8)) for i in range(6)]
    poses = [{"east_m": -30.0 + 8 * i, "north_m": -35.0 + 4 * i, "up_m": 27.0} for i in range(6)]
    ds.write_frames(images, poses=poses)
    ds.write_json("sync.json", {"offset_s": 12.5, "method": "optical-flow", "confidence": 0.56}, by="ingest")
    if run:
        run_stages(ds, None, stages={n: FAKE_STAGES[n] for n in stages})
    return ds
