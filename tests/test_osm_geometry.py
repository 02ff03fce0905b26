"""A building in an OSM export with a misspelt or non-area geometry is named (issue 26: "no OSM
buildings in the file" said nothing of the feature or its type)."""

from __future__ import annotations

import json

import pytest

from test_site_osm import overpass_geojson
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import load_site


def _export(tmp_path, obj) -> str:
    path = tmp_path / "export.geojson"
    path.write_text(json.dumps(obj))
    return str(path)


def test_a_misspelt_geometry_type_names_the_feature_and_the_type(tmp_path):
    obj = overpass_geojson()
    obj["features"][2]["geometry"]["type"] = "Polgon"
    path = _export(tmp_path, obj)
    with pytest.raises(UserError) as err:
        load_site(path)
    msg = str(err.value)
    assert path in msg and "feature 2 (way/103)" in msg and "'Polgon'" in msg and "Polygon" in msg


def test_the_cli_says_it_in_one_line(tmp_path, capsys):
    obj = overpass_geojson()
    obj["features"] = obj["features"][:1]
    obj["features"][0]["geometry"]["type"] = "polygon"
    path = _export(tmp_path, obj)
    assert main(["plan", "roof", "--site", path, "--building", "Hostel A"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "feature 0 (way/101)" in err[0] and "'polygon'" in err[0]


def test_buildings_drawn_as_points_only_are_named(tmp_path):
    obj = overpass_geojson()
    node = {"type": "Feature", "id": "node/9", "properties": {"@id": "node/9", "building": "yes"},
            "geometry": {"type": "Point", "coordinates": [80.0, 26.0]}}
    obj["features"] = [node]
    with pytest.raises(UserError, match=r"feature 0 \(node/9\) is a Point"):
        load_site(_export(tmp_path, obj))
    # beside real footprints a building node is no error: the site has the footprints
    obj = overpass_geojson()
    obj["features"].append(node)
    assert "Hostel A" in load_site(_export(tmp_path, obj)).buildings
