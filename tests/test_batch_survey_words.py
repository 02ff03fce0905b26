"""survey.csv and the survey file's errors in the survey's own words (issue 26): a row's column
conflict named by its columns, not ingest's flags; the site by its name and file, not a hash;
screening as yes/no with the finding in words, not "False"; every group's flights listed."""

from __future__ import annotations

import csv
import io

import pytest

from uvrsab_gcs.batch import load_survey, write_survey
from uvrsab_gcs.errors import UserError


def test_a_row_with_mission_and_mode_site_buildings_names_the_columns(tmp_path):
    survey = tmp_path / "survey.csv"
    survey.write_text("name,video,log,mission,mode,site,buildings\n"
                      "f1,v.mp4,v.tlog,mission.json,roof,site.geojson,A;B\n")
    with pytest.raises(UserError) as err:
        load_survey(survey, tmp_path / "out")
    msg = str(err.value)
    assert "survey.csv row 1" in msg and "columns mission and mode, site, buildings conflict" in msg
    assert "--" not in msg


@pytest.mark.parametrize("header,row,words", [
    ("name,video,log,mode,site", "f,v.mp4,v.tlog,rooftop,s.geojson", "column mode is 'rooftop'"),
    ("name,video,log,buildings", "f,v.mp4,v.tlog,A", "column buildings needs column site"),
    ("name,video,log,site", "f,v.mp4,v.tlog,s.geojson", "column site needs column mode"),
    ("name,video,mode", "f,v.mp4,roof", "column video needs column log"),
])
def test_other_capture_column_mistakes_are_in_column_words(tmp_path, header, row, words):
    survey = tmp_path / "survey.csv"
    survey.write_text(f"{header}\n{row}\n")
    with pytest.raises(UserError, match=words) as err:
        load_survey(survey, tmp_path / "out")
    assert "--" not in str(err.value)


def _survey_csv(tmp_path, records) -> list[dict]:
    out = tmp_path / "out"
    out.mkdir()
    write_survey(records, out)
    return list(csv.DictReader(io.StringIO((out / "survey.csv").read_text())))


def test_survey_csv_names_the_site_and_says_yes_no_and_the_flights(tmp_path):
    from simlogs.demo_site import demo_site_geojson

    site = demo_site_geojson()
    rec = {"name": "gapflight", "dataset": "gapflight", "status": "done",
           "site_file": str(tmp_path / "campus.geojson"),
           "capture": {"mode": "in-between", "buildings": ["A", "B"], "site": site},
           "stages": {"distance": {"status": "ok", "figures": {"gap_m": {"value": 2.98, "unit": "m"},
                                                                "uncertainty_m": {"value": 0.03, "unit": "m"}}}}}
    (pair,) = _survey_csv(tmp_path, [rec])
    assert pair["site"] == f"{site['name']} (campus.geojson)" and len(pair["site_id"]) == 8
    # IS 1893 asks the demo pair (12 m and 9 m) for 0.42 m: a 2.98 m gap clears it
    assert pair["screen_pounding_is1893"] == "no" and pair["screen_pounding_is1893_required_m"] == "0.42"
    assert pair["screen_pounding_is1893_finding"] == "gap at least the separation asked for"
    assert "False" not in pair.values() and "True" not in pair.values()
    assert pair["gap_flights"] == "gapflight (in-between): 2.98"


def test_a_site_from_a_mission_or_a_dataset_folder_is_named_too(tmp_path):
    from simlogs.demo_site import demo_site_geojson

    site = demo_site_geojson()
    base = {"status": "done", "capture": {"mode": "roof", "buildings": ["A"], "site": site},
            "stages": {"roof_area": {"status": "ok", "figures": {"area_m2": {"value": 250.0, "unit": "m2"}}}}}
    rows = _survey_csv(tmp_path, [{**base, "name": "m", "dataset": "m", "mission_file": str(tmp_path / "roof.json")},
                                  {**base, "name": "d", "dataset": "d"}])
    assert [r["site"] for r in rows] == [f"{site['name']} (in roof.json)"]
    assert rows[0]["roof_flights"] == "m (roof): 250.0; d (roof): 250.0"
    from uvrsab_gcs.batch import site_label

    assert site_label({**base, "name": "d", "dataset": "d"}) == site["name"]  # a folder of datasets: no file


def test_survey_csvs_say_where_each_figure_came_from(tmp_path):
    from simlogs.demo_site import demo_site_geojson

    figs = {"area_m2": {"value": 250.0, "unit": "m2", "provenance": "map", "source": "site file footprint"},
            "occupancy_pct": {"value": 1.3, "unit": "%", "provenance": "simulated", "source": "simulated flight"}}
    rec = {"name": "r", "dataset": "r", "status": "done", "stages": {"roof_area": {"status": "ok", "figures": figs}},
           "capture": {"mode": "roof", "buildings": ["A"], "site": demo_site_geojson()}}
    (row,) = _survey_csv(tmp_path, [rec])
    assert row["roof_provenance"] == "map: site file footprint"
    assert row["occupancy_provenance"] == "simulated: simulated flight"
    figures = list(csv.DictReader(io.StringIO((tmp_path / "out" / "survey_figures.csv").read_text())))
    assert {(f["figure"], f["provenance"], f["source"]) for f in figures} == {
        ("area_m2", "map", "site file footprint"), ("occupancy_pct", "simulated", "simulated flight")}
