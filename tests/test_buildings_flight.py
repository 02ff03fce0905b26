"""The buildings stage on a rendered nadir survey (tests/buildings_flights.py): a small village
of 3 buildings, a shed and trees, flown in roof mode at 640x360, ingested without a site, sfm
(densify=always) and then buildings. Scored against the village's truth (the stage never reads it).

The outlines are placed by the sfm cloud, which the GPS places (its bias moves the whole survey by
0.3 to 1 m in bench_buildings' flights); so the raw IoU is asserted loosely and the shape (IoU after
the one shift common to all buildings) to the goal's 0.85."""

from __future__ import annotations

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import Polygon

from buildings_flights import score_detections, survey_flight, truth_buildings
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.stages import discover_stages, run_stages


def _best_common_shift_ious(features, geo) -> list[float]:
    from uvrsab_gcs.site import site_from_geojson

    frame = site_from_geojson(geo).frame
    truth = truth_buildings(geo)
    pairs = []
    for f in features:
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], 0.0)
        p = Polygon(np.column_stack([e, n]))
        t = max(truth.values(), key=lambda t: t["footprint_enu"].intersection(p).area)["footprint_enu"]
        pairs.append((p, t))
    best = []
    for dx in np.arange(-1.5, 1.51, 0.1):
        for dy in np.arange(-1.5, 1.51, 0.1):
            ious = [affinity.translate(p, dx, dy).intersection(t).area / affinity.translate(p, dx, dy).union(t).area
                    for p, t in pairs]
            if not best or np.mean(ious) > np.mean(best):
                best = ious
    return best


@pytest.mark.flight
@pytest.mark.sfm
@pytest.mark.slow
def test_buildings_of_a_rendered_village_survey(tmp_path):
    from uvrsab_gcs.dataset import FlightDataset

    ds_dir, geo = survey_flight(tmp_path / "v", seed=5, n_buildings=3, extent_m=40.0)
    ds = FlightDataset(ds_dir)
    res = run_stages(ds, ["sfm", "buildings"], settings={"sfm": {"densify": "always"}}, stages=discover_stages()[0])
    assert res["stages"]["buildings"]["status"] == "ok", res["stages"]["buildings"]
    det = SiteDetected.load(ds)
    score = score_detections(det.features, geo)
    assert score["f1"] >= 0.95 and not score["false"], score
    assert all(abs(m["dh_m"]) <= 0.5 for m in score["matched"].values()), score["matched"]
    assert all(m["iou"] >= 0.7 for m in score["matched"].values()), score["matched"]
    assert min(_best_common_shift_ious(det.features, geo)) >= 0.85
    assert all(f["properties"]["provenance"] == "simulated" for f in det.features)  # measured, on a simulated flight
