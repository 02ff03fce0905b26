"""No map or site value passed off as measured (issue 26, item 1): the mosaic's roof mask comes only
from the roof_mask stage's masks, never the site outline; nse and roof_layout without one record a
failure saying what to run; roof_layout's cross-check reads what roof_area writes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from uvrsab_gcs.artefacts import Mosaic, RoofAreas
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
    assert info["gsd_measured"] is True and results["stitch"]["figures"]["gsd_m"]["provenance"] == "measured"
    assert "site outline is a map and is not used" in info["roof_source"]
    assert not ds.has("stitch/roof_mask.png")
    nse = results["nse"]
    assert nse["status"] == "failed" and nse["figures"] == {}
    assert "no measured roof on the mosaic" in nse["error"] and "traceback" not in nse
    assert f"uvrsab analyze {ds.root} --stage roof_mask --stage stitch --stage nse" in nse["fix"]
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
    info = Mosaic(anchored=True, units="m", gsd_m=0.05, gsd_measured=True, m_per_px=0.05, canvas_px=[300, 200],
                  origin_enu_m=[0.0, 0.0, 0.0], enu_from_canvas=[[0.05, 0.0, -5.0], [0.0, -0.05, 5.0]],
                  frames_total=12, frames_used=12, frames_left_out=[], mosaics=[{}], breaks=[], rmse_px=0.4,
                  gps_residual_m=None, pairs={}, timing={}, notes=[], roof_source=roof_source,
                  roof_measured=bool(roof_measured))
    info.save(ds)
    if roof_area is not None:
        RoofAreas.from_file_data({"schema": RoofAreas.schema_tag(), **roof_area}).save(ds)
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
    assert "--stage roof_mask --stage stitch --stage roof_layout" in err.value.fix and not ds.has("roof_layout.json")
    ds.write_json("stitch/mosaic.json", {**ds.read_json("stitch/mosaic.json"), "roof_source": "roof_mask stage",
                                         "roof_measured": False})
    with pytest.raises(MeasurementUnavailable):
        measured_roof_mask(ds, ds.read_json("stitch/mosaic.json"), "nse")
    results = run_stages(ds, ["nse"], stages={"nse": discover_stages()[0]["nse"]})["stages"]["nse"]
    assert results["status"] == "failed" and "--stage roof_mask --stage stitch --stage nse" in results["fix"]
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
    RoofAreas(buildings=roof_area["buildings"], main="A").save(ds)
    _roof_layout(ds)
    assert ds.read_json("roof_layout.json")["roof_area_stage_m2"] == pytest.approx(33.1)


# -- roof_area: no area from the site's height_m; an area's 1 sigma that agrees with its warnings ----


def test_roof_plane_without_sfm_or_parallax_is_unavailable_not_the_sites_height(tmp_path):
    """No sfm cloud, no frame pair with parallax: the roof plane is not measured, and the site's
    height_m (a map value) does not stand in for it."""
    from types import SimpleNamespace

    from plugins.roof_area import RoofAreaSettings
    from plugins.roof_area.context import RoofContext
    from plugins.roof_area.plane import roof_plane

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
    b = SimpleNamespace(name="A", height_m=9.0, footprint_enu=None)
    ctx = RoofContext(K=K, dist=None, size=(320, 180), settings=RoofAreaSettings(use_sfm=False), frames=[], masks={},
                      building=b, dataset_root=str(ds.root))
    with pytest.raises(MeasurementUnavailable) as err:
        roof_plane(ctx, {})
    assert "A: roof height not measured" in err.value.reason and "height_m" in err.value.reason
    assert f"uvrsab analyze {ds.root} --stage sfm --stage roof_area" in err.value.fix


def _roof_area_dataset(tmp_path):
    """Three nadir frames with a roof mask each, a site of two buildings, camera and poses."""
    from tests.strecha_data import camera_json

    K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
    geo = _site_geojson([(-5, -4), (5, -4), (5, 4), (-5, 4)])
    geo["features"].append({**geo["features"][0], "properties": {**geo["features"][0]["properties"], "name": "B"}})
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof", "site": geo, "buildings": ["A", "B"]})
    poses = [{"east_m": float(e), "north_m": 0.0, "up_m": 40.0, "alt_rel_m": 40.0, "yaw_deg": 0.0,
              "gimbal_yaw_deg": 0.0, "gimbal_pitch_deg": -90.0, "has_position": True} for e in (-1.0, 0.0, 1.0)]
    written = ds.write_frames([(f"f_{k}.png", np.full((180, 320, 3), 120, np.uint8)) for k in range(3)], poses=poses)
    mask = np.zeros((180, 320), bool)
    mask[60:120, 110:210] = True
    with ds.writing_masks("roof_mask") as mw:
        for f in written:
            mw.write(f, mask)
    ds.write_json("camera.json", camera_json(K, (320, 180)))
    return ds


def test_a_building_without_a_measured_roof_height_gets_no_area(tmp_path, monkeypatch):
    """roof_area on two buildings: B's roof height cannot be measured, so B gets no area (its
    reason in the notes and in roof_area.json), A's stands; when the flight's own building cannot
    be measured the stage records the failure and what to run, never the site's height."""
    import dataclasses

    from plugins.roof_area import RoofAreaSettings, RoofAreaStage
    from plugins.roof_area import plane as roof_planes

    ds = _roof_area_dataset(tmp_path)
    stage = RoofAreaStage()
    real = roof_planes.roof_plane

    def plane(ctx, picked):
        if ctx.building.name == "A":  # as if measured by parallax
            return {"source": "parallax", "z_roof_m": 9.0, "sigma_m": 0.05, "pairs": []}
        return real(dataclasses.replace(ctx, frames=[]), {})  # no pair, no sfm

    monkeypatch.setattr(roof_planes, "roof_plane", plane)
    settings = RoofAreaSettings(use_sfm=False, height_check=False)
    out = stage.run(StageContext(ds, settings))
    art = ds.read_json("roof_area.json")
    assert set(art["buildings"]) == {"A"} and art["buildings"]["A"]["area_m2"] > 0
    assert "roof height not measured" in art["buildings_without_area"]["B"]
    assert any(n.startswith("B: no area") and "--stage sfm --stage roof_area" in n for n in out.notes)
    assert "area_m2" in out.figures and not any(k.startswith("B.") for k in out.figures)

    def plane_a_unmeasured(ctx, picked):
        return real(dataclasses.replace(ctx, frames=[]), {})

    monkeypatch.setattr(roof_planes, "roof_plane", plane_a_unmeasured)
    res = run_stages(ds, ["roof_area"], {"roof_area": {"use_sfm": "false", "height_check": "false"}},
                     stages={"roof_area": stage})["stages"]["roof_area"]
    assert res["status"] == "failed" and res["figures"] == {} and "traceback" not in res
    assert "A: roof height not measured" in res["error"] and "--stage sfm --stage roof_area" in res["fix"]


def test_a_fused_area_has_the_error_bar_of_its_frames_disagreement():
    """No frame holds the roof whole (320x180 frames 15 m above it): each frame's mask is grown or
    shrunk by its own few pixels (a segmenter's frame-to-frame jitter, with a bias). The fused area
    is off by about the bias along the outline; its 1 sigma must cover that, not half a cell."""
    import cv2 as _cv2
    from shapely.geometry import box
    from types import SimpleNamespace

    from plugins.roof_area import RoofAreaSettings
    from plugins.roof_area.context import RoofContext
    from plugins.roof_area.fusion import fused_roof
    from tests.test_roof_area import _nadir_pose, _views_of_roofs

    K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
    size = (320, 180)
    roof = box(-10, -8, 10, 8)  # 320 m2, 72 m around
    centres = [(x, y, 27.0) for y in np.arange(-14.0, 15.0, 4.5) for x in np.arange(-16.0, 17.0, 2.2)]
    views = _views_of_roofs([(roof, 12.0)], centres, K, size)[0]
    rng = np.random.default_rng(7)
    frames, masks, picked = [], {}, {}
    for k, ((mask, _, _), c) in enumerate(zip(views, centres)):
        grow = int(rng.integers(-1, 6))  # -1 .. 5 px: 2 px too large on average, frames 1.4 px apart
        m = mask.astype(np.uint8)
        kernel = np.ones((2 * abs(grow) + 1,) * 2, np.uint8)
        m = _cv2.dilate(m, kernel) if grow > 0 else _cv2.erode(m, kernel) if grow < 0 else m
        f = SimpleNamespace(file=f"frames/f_{k:03d}.png", pose=_nadir_pose(*c))
        frames.append(f)
        masks[f.file] = m > 0
        if m.any():
            picked[f.file] = m > 0
    b = SimpleNamespace(name="A", footprint_enu=roof)
    plane = {"z_roof_m": 12.0, "sigma_m": 0.02}
    ctx = RoofContext(K=K, dist=None, size=size, settings=RoofAreaSettings(simplify_m=0.1), frames=frames,
                      masks=masks, building=b)
    r, why = fused_roof(ctx, picked, plane)
    assert why is None and r["method"] == "fused"
    gsd = 15.0 / 230.0
    error = r["area_m2"] - roof.area
    assert error > 1.0 * gsd * 72  # the bias shows: the fused roof is about a pixel or more too large
    assert abs(error) <= 2.0 * r["area_uncertainty_m2"], (r["area_m2"], r["area_uncertainty_m2"], r.get("edge_sigma_m"))
    assert r["edge_sigma_m"] >= 1.0 * gsd and r["edge_offset_frames"] >= 10


def test_areas_through_an_unmeasured_mosaic_scale_are_marked_assumed(tmp_path):
    """When stitch could not measure the GSD (it started from the altitude's and the GPS track did
    not measure it either), the areas counted on the mosaic are published as assumed, with the
    reason; the occupancy (a ratio of pixels) stays measured. roof_area's mosaic method, whose
    scale uncertainty stitch does not give, marks its 1 sigma assumed."""
    from types import SimpleNamespace

    from shapely.geometry import Polygon

    from plugins.roof_area import _read_mosaic
    from plugins.roof_area.fusion import mosaic_roof
    from plugins.roof_area.outputs import figures as roof_figures
    from plugins.stitch import gsd_figure

    ds = _mosaic_dataset(tmp_path, "roof_mask stage (per-frame masks warped and fused, 12 of 12 frames)",
                         roof_measured=True)
    info = ds.read_json("stitch/mosaic.json")
    assert _roof_layout(ds).figures["roof_area_m2"].provenance == "measured"
    info.update(gsd_m=0.05, gsd_measured=False)
    ds.write_json("stitch/mosaic.json", info)
    figs = _roof_layout(ds).figures
    assert figs["roof_area_m2"].provenance == figs["nse_area_m2"].provenance == "assumed"
    assert "altitude" in figs["roof_area_m2"].source and figs["occupancy_pct"].provenance == "measured"
    g = gsd_figure(info)
    assert g.provenance == "assumed" and g.value == 0.05 and "take-off" in g.source
    assert gsd_figure({**info, "gsd_measured": True}).provenance == "measured"
    # roof_area on the mosaic (no site): the scale's 1 % is an assumption, and the area too here
    b = SimpleNamespace(footprint_enu=Polygon([(-2, 1), (2, 1), (2, 3), (-2, 3)]))
    r = mosaic_roof(_read_mosaic(ds), b, SimpleNamespace(border_px=2, simplify_m=0.1), "A")
    figs = roof_figures({**r, "d_m": None, "roof_plane": {"source": "sfm"}}, 230.0)
    assert figs["area_m2"].provenance == "assumed" and figs["area_uncertainty_m2"].provenance == "assumed"
    assert "1 %" in figs["area_uncertainty_m2"].source
