"""Footprints from OpenStreetMap: overpass-turbo GeoJSON and .osm XML exports, as written by them."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.osm import parse_height_m
from uvrsab_gcs.site import load_site, site_from_geojson, site_to_geojson

LAT, LON = 26.5123, 80.2328
D = 1e-5  # about 1.1 m of latitude


def rect(lon0, lat0, w, h):
    return [[lon0, lat0], [lon0 + w * D, lat0], [lon0 + w * D, lat0 + h * D], [lon0, lat0 + h * D], [lon0, lat0]]


def overpass_geojson() -> dict:
    """Shaped like overpass-turbo's GeoJSON export: '@id' and the tags as properties, plus a node."""
    def way(osm_id, ring, **tags):
        return {"type": "Feature", "id": f"way/{osm_id}",
                "properties": {"@id": f"way/{osm_id}", "building": "yes", **tags},
                "geometry": {"type": "Polygon", "coordinates": [ring]}}

    return {"type": "FeatureCollection", "generator": "overpass-turbo",
            "copyright": "The data included in this document is from www.openstreetmap.org.",
            "features": [
                way(101, rect(LON, LAT, 12, 20), name="Hostel A", height="12.5 m", **{"roof:shape": "flat"}),
                way(102, rect(LON + 15 * D, LAT, 12, 20), **{"addr:housenumber": "7", "building:levels": "4",
                                                            "roof:shape": "gabled"}),
                way(103, rect(LON + 30 * D, LAT, 10, 10), height="40 ft", **{"roof:shape": "hipped"}),
                way(104, rect(LON + 45 * D, LAT, 10, 10), **{"addr:housenumber": "7", "height": "9"}),
                {"type": "Feature", "id": "node/5", "properties": {"@id": "node/5", "entrance": "main"},
                 "geometry": {"type": "Point", "coordinates": [LON, LAT]}},
            ]}


def osm_xml() -> str:
    nodes, ways, nid = [], [], 1
    for wid, (lon0, w, h, tags) in enumerate([(LON, 12, 20, {"name": "Hostel A", "height": "12.5"}),
                                             (LON + 15 * D, 12, 20, {"building:levels": "4", "roof:shape": "hipped"})],
                                            start=200):
        refs = []
        for lon, lat in rect(lon0, LAT, w, h)[:-1]:
            nodes.append(f'<node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}"/>')
            refs.append(nid)
            nid += 1
        refs.append(refs[0])
        tag_xml = "".join(f'<tag k="{k}" v="{v}"/>' for k, v in {"building": "yes", **tags}.items())
        ways.append(f'<way id="{wid}">' + "".join(f'<nd ref="{r}"/>' for r in refs) + tag_xml + "</way>")
    ways.append('<way id="300"><nd ref="1"/><nd ref="2"/><tag k="highway" v="footway"/></way>')
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="JOSM">'
            + "".join(nodes) + "".join(ways) + "</osm>\n")


def test_overpass_geojson_heights_roofs_names(tmp_path):
    path = tmp_path / "export.geojson"
    path.write_text(json.dumps(overpass_geojson()))
    site = load_site(path)
    b = site.buildings
    assert sorted(b) == ["7 (way/102)", "7 (way/104)", "Hostel A", "way/103"]
    assert b["Hostel A"].height_m == 12.5 and not b["Hostel A"].height_estimated
    assert b["7 (way/102)"].height_m == 12.0 and b["7 (way/102)"].height_estimated  # 4 storeys x 3.0 m
    assert b["7 (way/102)"].roof == "gable" and b["way/103"].roof == "hip"
    assert b["way/103"].height_m == pytest.approx(40 * 0.3048)
    metres_per_deg = 111_320.0
    expected_m2 = (12 * D * metres_per_deg * math.cos(math.radians(LAT))) * (20 * D * metres_per_deg)
    assert b["Hostel A"].roof_area_m2 == pytest.approx(expected_m2, rel=0.01)
    # stable across runs, and the estimated mark survives the site's own GeoJSON form
    assert sorted(load_site(path).buildings) == sorted(b)
    again = site_from_geojson(site_to_geojson(site))
    assert again.buildings["7 (way/102)"].height_estimated and not again.buildings["Hostel A"].height_estimated


def test_osm_xml_closed_building_ways(tmp_path):
    path = tmp_path / "map.osm"
    path.write_text(osm_xml())
    site = load_site(path)
    assert sorted(site.buildings) == ["Hostel A", "way/201"]
    assert site.buildings["way/201"].height_m == 12.0 and site.buildings["way/201"].height_estimated
    assert site.buildings["way/201"].roof == "hip"


def test_buildings_without_any_height_are_listed_in_one_error(tmp_path):
    obj = overpass_geojson()
    for f in obj["features"][1:3]:
        f["properties"].pop("height", None)
        f["properties"].pop("building:levels", None)
    path = tmp_path / "export.geojson"
    path.write_text(json.dumps(obj))
    with pytest.raises(UserError, match=r"2 OSM building\(s\) have neither height nor building:levels: "
                                        r"7 \(way/102\), way/103"):
        load_site(path)


def test_an_osm_export_plans_without_editing(tmp_path):
    path = tmp_path / "export.geojson"
    path.write_text(json.dumps(overpass_geojson()))
    res = subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "plan", "in-between", "--site", str(path),
                          "-b", "Hostel A", "-b", "7 (way/102)", "--json"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["waypoints"]


@pytest.mark.parametrize("text,metres", [("12", 12.0), ("12 m", 12.0), ("12.5m", 12.5), ("7,5", 7.5),
                                         ("40 ft", 12.192), ("40'", 12.192), ("tall", None), (None, None)])
def test_height_units(text, metres):
    assert parse_height_m(text) == (pytest.approx(metres) if metres is not None else None)
