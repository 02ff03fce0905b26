"""NSE as objects (issue 28 item 3): each object's kind, outline, area and height above the roof in
nse.json (schema 2) and in the report; an nse.json of schema 1 is a clear error."""

from __future__ import annotations

import numpy as np
import pytest

from plugins.nse.objects import nse_object_list
from tests.test_nse import M_PER_PX, nse_stage, painted_roof
from uvrsab_gcs.artefacts import ArtefactError, Mosaic, NseObjects
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import run_stages

ENU = [[M_PER_PX, 0.0, 100.0], [0.0, -M_PER_PX, 50.0]]


def _painted_objects(height_map=None):
    img, roof, truth, _ = painted_roof()
    mask = nse_stage().detect(img, roof, m_per_px=M_PER_PX)
    return img, roof, truth, nse_object_list(mask, img, roof, M_PER_PX, ENU, height_map)


def _nearest(items, x, y):
    return min(items, key=lambda o: np.hypot(*(np.mean(o["outline_px"], axis=0) - [x, y])))


def test_each_painted_object_has_its_kind_area_and_outline():
    img, roof, truth, items = _painted_objects()
    assert [o["id"] for o in items] == [1, 2, 3]
    tank, panel, ac = _nearest(items, 220, 220), _nearest(items, 520, 380), _nearest(items, 285, 445)
    assert (tank["kind"], panel["kind"], ac["kind"]) == ("cylinder", "solar_panel", "box")
    # areas against the painted shapes (the detector's smoothing moves an edge by a pixel or two)
    assert tank["area_m2"] == pytest.approx(np.pi * 55 ** 2 * M_PER_PX ** 2, rel=0.06)
    assert panel["area_m2"] == pytest.approx(201 * 101 * M_PER_PX ** 2, rel=0.06)
    assert ac["area_m2"] == pytest.approx(71 * 51 * M_PER_PX ** 2, rel=0.1)
    # the panel's outline is its rectangle (4 corners, one cut by a pixel's step), in pixels and in ENU
    assert 4 <= len(panel["outline_px"]) <= 5
    xs, ys = np.array(panel["outline_px"]).T
    assert abs(xs.min() - 420) <= 2 and abs(xs.max() - 620) <= 2 and abs(ys.min() - 330) <= 2
    e, n = np.array(panel["outline_enu"]).T
    assert e.min() == pytest.approx(100 + 420 * M_PER_PX, abs=0.05) and n.max() == pytest.approx(50 - 330 * M_PER_PX,
                                                                                               abs=0.05)
    for o in items:
        assert o["height_above_roof_m"] is None and "no SfM height map" in o["height_source"]


def test_the_height_above_the_roof_comes_from_the_height_map_where_it_has_readings():
    img, roof, _, _ = painted_roof()
    hm = np.full(roof.shape, np.nan, np.float32)
    hm[roof] = 0.0
    yy, xx = np.mgrid[:roof.shape[0], :roof.shape[1]]
    hm[(xx - 220) ** 2 + (yy - 220) ** 2 <= 50 ** 2] = 1.8  # the tank stands 1.8 m; the others read 0
    _, _, _, items = _painted_objects(hm)
    tank, ac = _nearest(items, 220, 220), _nearest(items, 285, 445)
    assert tank["height_above_roof_m"] == pytest.approx(1.8) and "SfM" in tank["height_source"]
    assert ac["height_above_roof_m"] is None and "above the roof's noise" in ac["height_source"]


def _dataset_with_mosaic(tmp_path):
    import cv2

    img, roof, truth, _ = painted_roof()
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    ds.write_image("stitch/mosaic.png", img, by="stitch")
    ds.write_image("stitch/roof_mask.png", roof.astype(np.uint8) * 255, by="stitch")
    h, w = roof.shape
    Mosaic(anchored=True, units="m", gsd_m=M_PER_PX, gsd_measured=True, m_per_px=M_PER_PX, canvas_px=[w, h],
           origin_enu_m=[0.0, 0.0, 0.0], enu_from_canvas=ENU, frames_total=9, frames_used=9,
           frames_left_out=[], mosaics=[{}], breaks=[], rmse_px=0.4, gps_residual_m=None, pairs={}, timing={},
           notes=[], roof_source="roof_mask stage", roof_measured=True, roof_mask="stitch/roof_mask.png").save(ds)
    assert cv2.imread(str(ds.root / "stitch/mosaic.png")) is not None
    return ds


def test_the_nse_stage_writes_the_objects_and_the_report_lists_them(tmp_path):
    from plugins.nse import NseStage
    from uvrsab_gcs.report import write_report

    ds = _dataset_with_mosaic(tmp_path)
    res = run_stages(ds, ["nse"], stages={"nse": NseStage()})["stages"]["nse"]
    assert res["status"] == "ok", res.get("error")
    on_disk = ds.read_json(NseObjects.FILE)
    assert on_disk["schema"] == "uvrsab.nse_objects/2" and on_disk["objects"] == 3 == len(on_disk["items"])
    assert sorted(o["kind"] for o in on_disk["items"]) == ["box", "cylinder", "solar_panel"]
    assert sum(o["area_px"] for o in on_disk["items"]) == on_disk["nse_px"]
    assert all(o["outline_enu"] and len(o["outline_enu"]) == len(o["outline_px"]) for o in on_disk["items"])
    assert NseObjects.load(ds).items == on_disk["items"]
    html = write_report(ds)[0].read_text()
    mosaic = html.split("<section id='mosaic'>", 1)[1].split("</section>", 1)[0]
    assert "height above roof (m)" in mosaic and "solar_panel" in mosaic and "cylinder" in mosaic
    assert "no SfM height map" in mosaic


def test_an_nse_file_of_schema_1_is_a_clear_error_and_the_report_says_so(tmp_path):
    from uvrsab_gcs.report import build_report

    ds = _dataset_with_mosaic(tmp_path)
    ds.write_json(NseObjects.FILE, {"schema": "uvrsab.nse_objects/1", "backend": "classical", "height_test": False,
                                    "objects": 1, "nse_px": 10, "nse_boundary_px": 4, "edge_sigma_px": 0.5,
                                    "roof_px": 100, "roof_boundary_px": 40, "nse_area_m2": 0.004})
    with pytest.raises(ArtefactError, match="schema version 1 of uvrsab.nse_objects, this uvrsab reads 2: run the nse"):
        NseObjects.load(ds)
    entry = build_report(ds)["datasets"][0]
    assert entry["artefacts"][NseObjects.FILE] is None
    assert any("schema version 1" in n for n in entry["artefact_notes"])
