"""The roof areas (``roof_area.json``) and the roof plan (``roof_plan.geojson``) as typed
artefacts: the file keeps its keys (the main building's repeated at the top), roof_layout reads
the areas through the type, a file from before the schema tags is a clear error where a stage
reads it, and the report over such a dataset says what to run again instead of failing."""

import json

import pytest

from uvrsab_gcs.artefacts import ArtefactError, RoofAreas, RoofPlan
from uvrsab_gcs.dataset import FlightDataset

A = {"area_m2": 318.25, "area_uncertainty_m2": 4.5, "method": "formula", "d_m": 31.2, "frames_used": 7,
     "polygon_enu": [[0, 0], [20, 0], [20, 16], [0, 16], [0, 0]], "polygon_wgs84": None,
     "shape": {"shape_class": "rectangular"}, "per_frame": [{"file": "f.png", "area_m2": 318.0}],
     "roof_plane": {"source": "sfm"}, "plan_frame": "f.png", "notes": []}
B = {**A, "area_m2": 254.0, "shape": {"shape_class": "L"}}
OLD_KEYS = ["buildings", "main", "area_m2", "area_uncertainty_m2", "method", "d_m", "frames_used", "polygon_enu",
            "polygon_wgs84", "shape", "per_frame", "roof_plane", "buildings_without_area"]


def _ds(tmp_path, name="ds"):
    return FlightDataset.create(tmp_path / name, capture={"mode": "roof", "buildings": ["A", "B", "C"]})


def test_the_roof_areas_keep_their_keys_and_round_trip(tmp_path):
    ds = _ds(tmp_path)
    RoofAreas.of({"A": A, "B": B}, {"C": "no roof in any frame"}).save(ds)
    on_disk = json.loads((tmp_path / "ds" / "roof_area.json").read_text())
    assert list(on_disk) == ["schema"] + OLD_KEYS
    assert on_disk["schema"] == "uvrsab.roof_areas/1" and on_disk["main"] == "A"
    assert on_disk["area_m2"] == 318.25 and on_disk["shape"] == {"shape_class": "rectangular"}
    assert ds.artefacts()["roof_area.json"]["by"] == "roof_area"
    back = RoofAreas.load(ds)
    assert back.buildings["B"]["area_m2"] == 254.0
    assert back.areas_m2() == {"A": 318.25, "B": 254.0}
    assert back.without_area() == ["C"]


def test_an_untagged_or_foreign_roof_area_file_is_a_clear_error(tmp_path):
    ds = _ds(tmp_path)
    ds.write_json("roof_area.json", {"main": "A", "buildings": {"A": A}})  # before the schema tags
    with pytest.raises(ArtefactError) as err:
        RoofAreas.load(ds)
    assert "written before its schema was versioned" in str(err.value) and "run the roof_area stage again" in str(err.value)
    ds.write_json("roof_area.json", {"schema": "uvrsab.gap/1", "main": "A"})
    with pytest.raises(ArtefactError, match="'uvrsab.gap/1' file where 'uvrsab.roof_areas/1'"):
        RoofAreas.load(ds)
    ds.write_json("roof_area.json", {"schema": "uvrsab.roof_areas/1", "main": "A"})
    with pytest.raises(ArtefactError, match="lacks buildings"):
        RoofAreas.load(ds)


def test_the_roof_plan_is_geojson_with_its_tag_as_a_foreign_member(tmp_path):
    ds = _ds(tmp_path)
    feature = {"type": "Feature", "properties": {"name": "A", "area_m2": 318.25},
               "geometry": {"type": "Polygon", "coordinates": [[[7.0, 46.0], [7.1, 46.0], [7.1, 46.1], [7.0, 46.0]]]}}
    RoofPlan(features=[feature]).save(ds, by="roof_area")
    on_disk = json.loads((tmp_path / "ds" / "roof_plan.geojson").read_text())
    assert on_disk == {"schema": "uvrsab.roof_plan/1", "type": "FeatureCollection", "features": [feature]}
    assert RoofPlan.load(ds).features == [feature]


def test_roof_layout_sets_the_roof_area_stages_areas_beside_the_mosaics():
    from plugins.roof_layout import roof_area_stage_areas

    total, per, missing = roof_area_stage_areas(RoofAreas.of({"A": A, "B": {**B, "area_m2": None}}, {"C": "why"}))
    assert total == pytest.approx(318.25) and per == {"A": 318.25} and missing == ["B", "C"]
    assert roof_area_stage_areas(RoofAreas.of({"roof": {"area_m2": None}})) == (None, None, ["roof"])


def test_read_keys_forgives_a_file_from_before_the_tags_and_names_the_stage(tmp_path):
    ds = _ds(tmp_path)
    ds.write_json("roof_area.json", {"main": "A", "area_m2": 309.0})
    keys, note = RoofAreas.read_keys(ds)
    assert keys == {"main": "A", "area_m2": 309.0}
    assert "before artefacts carried a schema tag" in note and "run the roof_area stage again" in note
    ds.write_json("roof_area.json", {"schema": "uvrsab.roof_areas/9", "main": "A"})
    keys, note = RoofAreas.read_keys(ds)
    assert keys is None and "schema version 9" in note and note.startswith("left out of the report: ")
    RoofAreas.of({"A": A}).save(ds)
    keys, note = RoofAreas.read_keys(ds)
    assert note is None and keys["schema"] == "uvrsab.roof_areas/1" and keys["area_m2"] == 318.25


def test_the_report_over_a_dataset_from_before_the_tags_says_what_to_run(tmp_path):
    from uvrsab_gcs.report import build_report
    from uvrsab_gcs.report.page import render_html

    ds = _ds(tmp_path)
    ds.write_json("roof_area.json", {"main": "B", "area_m2": 309.0}, by="roof_area")
    ds.write_json("distance.json", {"schema": "uvrsab.gap/7", "between": ["A", "B"]}, by="distance")
    rep = build_report(ds)
    entry = rep["datasets"][0]
    assert entry["artefacts"]["roof_area.json"]["main"] == "B"  # shown as it is
    assert entry["artefacts"]["distance.json"] is None  # a newer schema: left out
    said = " | ".join(rep["warnings"][entry["name"]])
    assert "roof_area.json was written before artefacts carried a schema tag" in said
    assert "run the roof_area stage again" in said and "distance.json: schema version 7 of uvrsab.gap" in said
    html = render_html(rep, [ds])
    assert "run the roof_area stage again" in html
