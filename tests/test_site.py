"""Site loading (GeoJSON, KML), its checks, and the facing-facade helper."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from site_helpers import enu_polygon
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.site import facing_facades, load_site, site_from_geojson, site_to_geojson

FRAME = LocalFrame(48.1372, 11.5756, 0.0)


def rect(name, e0, n0, e1, n1, height=10.0, **props):
    return poly(name, [(e0, n0), (e1, n0), (e1, n1), (e0, n1)], height, **props)


def poly(name, ring_enu, height=10.0, frame=FRAME, **props):
    return enu_polygon(name, ring_enu, height, frame, **props)


def fc(*features):
    return {"type": "FeatureCollection", "features": list(features)}


def test_geojson_site_in_enu_metres(tmp_path):
    path = tmp_path / "s.geojson"
    path.write_text(json.dumps(fc(rect("A", 0, 0, 20, 10, 12.5, roof="gable"),
                                  rect("B", 25, 0, 40, 12, 8))))
    site = load_site(path)
    assert list(site.buildings) == ["A", "B"]
    a = site.building("A")
    assert a.height_m == 12.5 and a.roof == "gable"
    assert a.roof_area_m2 == pytest.approx(200.0, rel=1e-5)
    assert site.building("B").roof_area_m2 == pytest.approx(180.0, rel=1e-5)
    assert site.frame.alt0_m == 0.0
    # footprint exterior is counter-clockwise
    assert a.footprint_enu.exterior.is_ccw


def test_site_round_trips_through_geojson():
    site = site_from_geojson(fc(rect("A", 0, 0, 20, 10), rect("B", 23, 0, 40, 12, 7)))
    again = site_from_geojson(site_to_geojson(site))
    for name in ("A", "B"):
        assert again.building(name).footprint_enu.symmetric_difference(
            site.building(name).footprint_enu).area < 1e-6


def test_kml_site(tmp_path):
    lat0, lon0 = 48.1372, 11.5756
    ring = " ".join(f"{lon0 + dx},{lat0 + dy},15" for dx, dy in
                    [(0, 0), (0.0003, 0), (0.0003, 0.0002), (0, 0.0002), (0, 0)])
    kml = f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
<Placemark><name>Hall</name><Polygon><extrude>1</extrude><altitudeMode>relativeToGround</altitudeMode>
<outerBoundaryIs><LinearRing><coordinates>{ring}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
<Placemark><name>Shed</name><ExtendedData><Data name="height_m"><value>4.5</value></Data></ExtendedData>
<Polygon><outerBoundaryIs><LinearRing><coordinates>
{lon0 + 0.0005},{lat0} {lon0 + 0.0006},{lat0} {lon0 + 0.0006},{lat0 + 0.0001} {lon0 + 0.0005},{lat0 + 0.0001}
</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
</Document></kml>"""
    path = tmp_path / "site.kml"
    path.write_text(kml)
    site = load_site(path)
    assert site.building("Hall").height_m == 15.0
    assert site.building("Shed").height_m == 4.5
    # 0.0003 deg lon x 0.0002 deg lat at 48.14 N
    expected = (0.0003 * math.radians(1) * 6378137 * math.cos(math.radians(lat0))) * (
        0.0002 * math.radians(1) * 6367000)
    assert site.building("Hall").roof_area_m2 == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("content, needle", [
    ("{not json", "not GeoJSON"),
    (json.dumps({"type": "Topology"}), "not GeoJSON"),
    (json.dumps(fc()), "no building polygons"),
    (json.dumps(fc({"type": "Feature", "properties": {"name": "P"},
                    "geometry": {"type": "Point", "coordinates": [11.5, 48.1]}})), "no building polygons"),
    (json.dumps(fc(poly("X", [(0, 0), (10, 10), (10, 0), (0, 10)]))), "not a simple polygon"),
    (json.dumps(fc(rect("A", 0, 0, 10, 10, height=None))), "missing property height_m"),
    (json.dumps(fc(rect("A", 0, 0, 10, 10, height=-3))), "height_m must be positive"),
    (json.dumps(fc(rect("A", 0, 0, 10, 10, height="tall"))), "is not a number"),
    (json.dumps(fc(rect("A", 0, 0, 10, 10), rect("A", 20, 0, 30, 10))), "duplicate building names: A"),
    (json.dumps(fc(rect("A", 0, 0, 10, 10, roof="dome"))), "roof 'dome'"),
])
def test_bad_sites_give_clear_errors(tmp_path, content, needle):
    path = tmp_path / "bad.geojson"
    path.write_text(content)
    with pytest.raises(UserError) as err:
        load_site(path)
    assert needle in str(err.value)
    assert str(path) in str(err.value)


def test_swapped_lat_lon_is_caught(tmp_path):
    f = rect("A", 0, 0, 10, 10)
    # a site near Kanpur (lat 26.5, lon 80.2) written as [lat, lon] is fine numerically,
    # but one near Munich at lon 11.6/lat 48.1 swapped is too; use a longitude > 90
    ring = [[26.51, 80.23], [26.5101, 80.23], [26.5101, 100.2301], [26.51, 80.2301], [26.51, 80.23]]
    f["geometry"]["coordinates"] = [[[lat, lon] for lat, lon in ring]]
    path = tmp_path / "swapped.geojson"
    path.write_text(json.dumps(fc(f)))
    with pytest.raises(UserError, match="swapped"):
        load_site(path)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_site(tmp_path / "nope.geojson")
    with pytest.raises(UserError, match="folder"):
        load_site(tmp_path)


def test_unknown_building_names_the_known_ones():
    site = site_from_geojson(fc(rect("A", 0, 0, 10, 10), rect("B", 20, 0, 30, 10)))
    with pytest.raises(UserError, match="buildings: A, B"):
        site.building("Z")


def test_facing_facades_of_a_parallel_pair():
    site = site_from_geojson(fc(rect("A", 0, 0, 20, 10), rect("B", 23.5, 2, 40, 14)))
    pair = facing_facades(site.building("A"), site.building("B"))
    assert pair.gap_m == pytest.approx(3.5, abs=1e-3)
    assert pair.min_gap_m == pytest.approx(3.5, abs=1e-3) and pair.max_gap_m == pytest.approx(3.5, abs=1e-3)
    assert pair.overlap_length_m == pytest.approx(8.0, abs=1e-3)  # north 2..10
    assert pair.normal_a == pytest.approx([1.0, 0.0], abs=1e-4)
    # the facade of A that faces B is its east wall
    east = site.building("A").footprint_enu.bounds[2]
    assert pair.edge_a[0][0] == pytest.approx(east, abs=1e-3) and pair.edge_a[1][0] == pytest.approx(east, abs=1e-3)


def test_facing_facades_rotated_and_non_parallel():
    th = math.radians(33.0)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    a = [(0, 0), (20, 0), (20, 10), (0, 10)]
    # B's west wall runs from (24, 0) to (26, 10): the gap widens from 4 m to 6 m
    b = [(24, 0), (40, 0), (40, 10), (26, 10)]
    ra = [tuple(rot @ p) for p in a]
    rb = [tuple(rot @ p) for p in b]
    site = site_from_geojson(fc(poly("A", ra), poly("B", rb)))
    pair = facing_facades(site.building("A"), site.building("B"))
    # measured square to A's east wall: 4 m at its south end, 6 m at its north end, 5 m mean
    assert pair.min_gap_m == pytest.approx(4.0, abs=0.01)
    assert pair.max_gap_m == pytest.approx(6.0, abs=0.01)
    assert pair.gap_m == pytest.approx(5.0, abs=0.01)
    assert pair.normal_a == pytest.approx(list(rot @ np.array([1.0, 0.0])), abs=1e-4)


def test_facing_facades_refuses_touching_buildings():
    site = site_from_geojson(fc(rect("A", 0, 0, 20, 10), rect("B", 20, 0, 40, 10)))
    with pytest.raises(UserError, match="touch or overlap"):
        facing_facades(site.building("A"), site.building("B"))


def test_demo_site_pair_gap(demo_site_path):
    from simlogs.demo_site import DEMO_GAP_M

    site = load_site(demo_site_path)
    pair = facing_facades(site.building("A"), site.building("B"))
    assert pair.gap_m == pytest.approx(DEMO_GAP_M, abs=1e-3)
    assert site.building("C").roof_area_m2 == pytest.approx(40 * 25 - 16 * 15, rel=1e-4)
