"""No map or site value passed off as measured (issue 26, item 1): the mosaic's roof mask comes only
from the roof_mask stage's masks, never the site outline; nse and roof_layout without one record a
failure saying what to run; roof_layout's cross-check reads what roof_area writes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.stages import MeasurementUnavailable, NoSettings, StageContext, discover_stages, run_stages

ORIGIN = LocalFrame(26.5123, 80.2329, 126.0)


def _site_geojson(ring_enu, height_m=9.0):
    coords = []
    for e, n in list(ring_enu) + [ring_enu[0]]:
        lat, lon, _ = ORIGIN.to_wgs84(e, n, 0.0)
        coords.append([float(lon), float(lat)])
    return {"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {"name": "A", "height_m": height_m, "roof": "flat", "ground_alt_m": 126.0},
        "geometry": {"type": "Polygon", "coordinates": [coords]}}]}


def _flight_with_a_site(tmp_path):
    """Frames of a textured plane (tests/test_stitch.py's lawnmower), a site whose footprint lies on
    the flown area and no roof masks: the case where stitch used to draw the footprint as the roof."""
    from uvrsab_gcs.site import site_from_geojson
    from tests.test_stitch import flight, lawnmower

    frames, _, fixes, yaws = flight(seed=5, poses=lawnmower(lanes_north_m=(-8.0, -15.0)))
    geo = _site_geojson([(14, -16), (30, -16), (30, -7), (14, -7)])
    fp = site_from_geojson(geo).buildings["A"].footprint_enu
    # the site's frame is centred on its footprint: the poses move with it
    de, dn = 22.0 - fp.centroid.x, -11.5 - fp.centroid.y
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof", "site": geo, "buildings": ["A"]})
    poses = [{"east_m": e - de, "north_m": n - dn, "up_m": 30.0, "yaw_deg": y, "gimbal_yaw_deg": y,
              "has_position": True} for (e, n), y in zip(fixes, yaws)]
    ds.write_frames([(f"f_{k:03d}.png", img) for k, img in enumerate(frames)], poses=poses)
    return ds


def test_no_roof_masks_no_roof_on_the_mosaic_and_no_occupancy(tmp_path):
    ds = _flight_with_a_site(tmp_path)
    results = run_stages(ds, ["roof_layout"])["stages"]
    assert results["stitch"]["status"] == "ok", results["stitch"].get("error")
    info = ds.read_json("stitch/mosaic.json")
    assert info["anchored"]  # the mosaic itself is fine without masks
    assert info["roof_measured"] is False and info["roof_mask"] is None
    assert "site outline is a map and is not used" in info["roof_source"]
    assert not ds.has("stitch/roof_mask.png")
    nse = results["nse"]
    assert nse["status"] == "failed" and nse["figures"] == {}
    assert "no measured roof on the mosaic" in nse["error"] and "traceback" not in nse
    assert f"uvrsab analyze {ds.root} --stage roof_mask,stitch,nse" in nse["fix"]
    assert results["roof_layout"]["status"] in ("failed", "blocked") and results["roof_layout"]["figures"] == {}
    assert not ds.has("roof_layout.json") and not ds.has("nse.json")


def _mosaic_dataset(tmp_path, roof_source, roof_measured=None, roof_area=None):
    """A dataset holding what stitch and nse write: a mosaic, its roof mask (120 x 80 px at
    5 cm/px: 24 m2), an NSE mask (1 m2 of it) and mosaic.json."""
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    mosaic = np.full((200, 300, 3), 150, np.uint8)
    roof = np.zeros((200, 300), np.uint8)
    roof[40:120, 60:180] = 255
    nse = np.zeros((200, 300), np.uint8)
    nse[60:80, 80:100] = 255
    ds.write_image("stitch/mosaic.png", mosaic)
    ds.write_image("stitch/roof_mask.png", roof)
    ds.write_image("stitch/nse_mask.png", nse)
    info = {"anchored": True, "m_per_px": 0.05, "enu_from_canvas": [[0.05, 0.0, -5.0], [0.0, -0.05, 5.0]],
            "frames_used": 12, "frames_total": 12, "rmse_px": 0.4, "mosaics": [{}], "roof_source": roof_source}
    if roof_measured is not None:
        info["roof_measured"] = roof_measured
    ds.write_json("stitch/mosaic.json", info)
    if roof_area is not None:
        ds.write_json("roof_area.json", roof_area)
    return ds


def _roof_layout(ds):
    stage = discover_stages()[0]["roof_layout"]
    return stage.run(StageContext(ds, NoSettings()))


def test_a_roof_mask_drawn_from_the_site_outline_is_refused(tmp_path):
    """A roof_mask.png that an older stitch drew from the site outline (or left from another run)
    is not a measured roof: nse and roof_layout refuse it with what to run."""
    from plugins.stitch import measured_roof_mask

    ds = _mosaic_dataset(tmp_path, "site outline (a rough map: run the roof_mask stage for a measured roof)")
    with pytest.raises(MeasurementUnavailable) as err:
        _roof_layout(ds)
    assert "--stage roof_mask,stitch,roof_layout" in err.value.fix and not ds.has("roof_layout.json")
    ds.write_json("stitch/mosaic.json", {**ds.read_json("stitch/mosaic.json"), "roof_source": "roof_mask stage",
                                         "roof_measured": False})
    with pytest.raises(MeasurementUnavailable):
        measured_roof_mask(ds, ds.read_json("stitch/mosaic.json"), "nse")
    results = run_stages(ds, ["nse"], stages={"nse": discover_stages()[0]["nse"]})["stages"]["nse"]
    assert results["status"] == "failed" and "roof_mask,stitch,nse" in results["fix"]
    # a measured roof mask that fused to nothing is no roof either
    ds.write_json("stitch/mosaic.json", {**ds.read_json("stitch/mosaic.json"), "roof_measured": True})
    ds.write_image("stitch/roof_mask.png", np.zeros((200, 300), np.uint8))
    with pytest.raises(MeasurementUnavailable, match="is empty"):
        measured_roof_mask(ds, ds.read_json("stitch/mosaic.json"), "nse")


def test_roof_layout_cross_check_reads_the_roof_area_stages_areas(tmp_path):
    """roof_area writes ``area_m2`` per building (and the main one's flat): the cross-check carries
    their sum, the buildings' own, and a note naming a building without an area."""
    roof_area = {"buildings": {"A": {"area_m2": 23.1, "area_uncertainty_m2": 0.6}}, "main": "A", "area_m2": 23.1,
                 "buildings_without_area": {"B": "no roof height measured"}}
    ds = _mosaic_dataset(tmp_path, "roof_mask stage (per-frame masks warped and fused, 12 of 12 frames)",
                         roof_measured=True, roof_area=roof_area)
    out = _roof_layout(ds)
    layout = ds.read_json("roof_layout.json")
    assert layout["roof_area_m2"] == pytest.approx(120 * 80 * 0.05 ** 2)
    assert layout["roof_area_stage_m2"] == pytest.approx(23.1)
    assert layout["roof_area_stage_buildings_m2"] == {"A": pytest.approx(23.1)}
    note = next(n for n in out.notes if "roof_area stage" in n)
    assert "23.1 m2" in note and "24.0 m2" in note and "B" in note
    assert out.figures["occupancy_pct"].value == pytest.approx(100 * 400 / 9600, abs=1e-3)
    # two buildings with areas: their sum (the mosaic's roof holds both)
    roof_area["buildings"]["B"] = {"area_m2": 10.0}
    del roof_area["buildings_without_area"]
    ds.write_json("roof_area.json", roof_area)
    _roof_layout(ds)
    assert ds.read_json("roof_layout.json")["roof_area_stage_m2"] == pytest.approx(33.1)
