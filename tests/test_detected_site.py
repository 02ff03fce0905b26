"""Issue 25: a capture without a site takes the buildings stage's detected outlines
(site_detected.geojson) as its footprints, in the dataset's own ENU frame (poses.json's), and the
stage order puts buildings before the roof stages. Small files only, no flight."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest


class _Files:
    """The few dataset calls the artefact types make, on a folder."""

    def __init__(self, root: Path, capture: dict):
        self.root, self.capture = root, capture

    def has(self, name):
        return (self.root / name).exists()

    def read_json(self, name):
        return json.loads((self.root / name).read_text())

    def write_json(self, name, obj, by=None):
        (self.root / name).write_text(json.dumps(obj))
        return self.root / name


def _footprint_feature(frame, name, e0, n0, e1, n1):
    e = np.array([e0, e1, e1, e0, e0], float)
    n = np.array([n0, n0, n1, n1, n0], float)
    lat, lon, _ = frame.to_wgs84(e, n, frame.alt0_m)
    return {"type": "Feature", "properties": {"name": name, "height_m": 9.0, "roof": "flat", "ground_alt_m": 120.0},
            "geometry": {"type": "Polygon", "coordinates": [[[float(a), float(b)] for a, b in zip(lon, lat)]]}}


def test_detected_outlines_are_placed_in_the_poses_frame_not_their_own(tmp_path):
    from uvrsab_gcs.artefacts.detected_site import detected_note, detected_site, is_detected
    from uvrsab_gcs.artefacts.site_detected import SiteDetected
    from uvrsab_gcs.geo import LocalFrame
    from uvrsab_gcs.site import site_from_geojson

    frame = LocalFrame(26.5121, 80.2325, 120.0)  # the take-off ground: the poses' frame without a site
    ds = _Files(tmp_path, capture={})
    ds.write_json("poses.json", {"frame": frame.as_dict(), "poses": []})
    feats = [_footprint_feature(frame, "b1", 120.0, 60.0, 140.0, 75.0),
             _footprint_feature(frame, "b2", 150.0, 90.0, 162.0, 100.0)]
    assert detected_site(ds) is None  # the buildings stage has not run
    SiteDetected(features=feats, frame=frame.as_dict()).save(ds)

    site = detected_site(ds)
    assert is_detected(site) and list(site.buildings) == ["b1", "b2"]
    assert site.frame == frame
    b1 = site.buildings["b1"].footprint_enu
    assert b1.bounds == pytest.approx((120.0, 60.0, 140.0, 75.0), abs=0.01)
    assert b1.area == pytest.approx(300.0, rel=1e-4)
    # the same file read as a plain site is in a frame of its own (its footprints' mean): ~130 m off
    own = site_from_geojson({"type": "FeatureCollection", "features": feats}).buildings["b1"].footprint_enu
    assert np.hypot(own.centroid.x - b1.centroid.x, own.centroid.y - b1.centroid.y) > 50.0
    assert "detected" in detected_note(site) and "b1, b2" in detected_note(site)

    # a capture with its own site keeps it: the detected outlines are not used
    assert detected_site(_Files(tmp_path, capture={"site": {"type": "FeatureCollection", "features": feats}})) is None


def test_buildings_runs_before_the_roof_stages():
    from uvrsab_gcs.stages import discover_stages, plan_stages

    stages, _ = discover_stages()
    order = [s.name for s in plan_stages(stages, ["roof_layout", "roof_area", "roof_mask", "buildings"], None)]
    assert order.index("buildings") < order.index("roof_mask") < order.index("roof_area") < order.index("roof_layout")
    whole = [s.name for s in plan_stages(stages, None, "roof")]
    assert whole.index("buildings") < whole.index("roof_mask")
