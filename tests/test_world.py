"""The synthetic world: meshes from footprints, roofs, NSE, vegetation, and truth from the geometry."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from simlogs.demo_site import DEMO_GAP_M, DEMO_ORIGIN, demo_site_geojson
from simlogs.world import LABELS, load_world, world_from_geojson, world_truth
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import facing_facades


def _square_site(buildings, points=()):
    """A GeoJSON site from ENU rings around the demo origin: [(name, ring, height, roof, nse)]."""
    f = DEMO_ORIGIN
    feats = []
    for name, ring, height, roof, nse in buildings:
        coords = []
        for e, n in list(ring) + [ring[0]]:
            lat, lon, _ = f.to_wgs84(e, n, 0.0)
            coords.append([float(lon), float(lat)])
        feats.append({"type": "Feature", "properties": {"name": name, "height_m": height, "roof": roof, "nse": nse},
                      "geometry": {"type": "Polygon", "coordinates": [coords]}})
    for kind, e, n, r, h in points:
        lat, lon, _ = f.to_wgs84(e, n, 0.0)
        feats.append({"type": "Feature", "properties": {"kind": kind, "crown_radius_m": r, "height_m": h},
                      "geometry": {"type": "Point", "coordinates": [float(lon), float(lat)]}})
    return {"type": "FeatureCollection", "features": feats}


@pytest.fixture(scope="module")
def demo_world():
    return world_from_geojson(demo_site_geojson(), seed=0)


def test_demo_gap_from_geometry_equals_construction(demo_world):
    truth = world_truth(demo_world)
    pairs = {tuple(p["buildings"]): p for p in truth["pairs"]}
    ab = pairs[("A", "B")]
    # the site is built with parallel facades DEMO_GAP_M apart; truth is measured on the meshes
    assert ab["gap_m"] == pytest.approx(DEMO_GAP_M, abs=1e-3)
    assert ab["min_gap_m"] == pytest.approx(DEMO_GAP_M, abs=1e-3)
    assert ab["max_gap_m"] == pytest.approx(DEMO_GAP_M, abs=1e-3)
    site_pair = facing_facades(demo_world.site.building("A"), demo_world.site.building("B"))
    assert ab["gap_m"] == pytest.approx(site_pair.gap_m, abs=1e-3)
    assert len(ab["profile"]) == len(site_pair.profile)
    # only buildings closer than 10 m are paired: C is 17 m from A
    assert ("A", "C") not in pairs and ("B", "C") not in pairs


def test_skewed_pair_gap_profile_follows_the_geometry():
    # B's west facade is tilted: the gap grows linearly from 2 m to 4 m along 10 m of facade
    site = _square_site([
        ("L", [(-10, 0), (0, 0), (0, 10), (-10, 10)], 8.0, "flat", []),
        ("R", [(2, 0), (12, 0), (12, 10), (4, 10)], 6.0, "flat", []),
    ])
    w = world_from_geojson(site)
    pair = world_truth(w)["pairs"][0]
    # distance from a point on x=0 to the line through (2,0),(4,10): |10*2 - 0 ... | / hypot(10, 2)
    metres = np.array([p["metres"] for p in pair["profile"]])
    ys = np.array([p["at_enu"][1] for p in pair["profile"]])
    y_local = ys - ys.min()  # the profile spans the 10 m overlap, from the south corner
    # exact distance from (0, y) to the segment (2, 0)-(4, 10), the tilted facade
    d = np.array([2.0, 10.0])
    s_par = np.clip((np.column_stack([np.zeros_like(y_local), y_local]) - [2.0, 0.0]) @ d / (d @ d), 0, 1)
    closest = np.array([2.0, 0.0]) + s_par[:, None] * d
    expected = np.hypot(closest[:, 0], closest[:, 1] - y_local)
    assert metres == pytest.approx(expected, abs=2e-3)
    assert expected[0] == pytest.approx(2.0) and expected[-1] == pytest.approx(40.0 / math.hypot(10, 2), abs=1e-3)
    assert pair["min_gap_m"] == pytest.approx(expected.min(), abs=2e-3)
    assert pair["max_gap_m"] == pytest.approx(40.0 / math.hypot(10, 2), abs=2e-3)


def test_roof_area_height_and_occupancy(demo_world):
    truth = world_truth(demo_world)["buildings"]
    # A: 20 x 16 m, B: 16 x 16 m, C: U of 40 x 25 minus a 16 x 15 courtyard
    assert truth["A"]["roof_area_m2"] == pytest.approx(320.0, abs=0.01)
    assert truth["B"]["roof_area_m2"] == pytest.approx(256.0, abs=0.01)
    assert truth["C"]["roof_area_m2"] == pytest.approx(40 * 25 - 16 * 15, abs=0.02)
    assert truth["A"]["height_m"] == pytest.approx(12.0, abs=1e-4)
    # B carries one 4 x 2 m solar panel: 8 / 256
    assert truth["B"]["nse_occupancy_pct"] == pytest.approx(100 * 8.0 / 256.0, abs=1e-3)
    # A: a 2 m water tank (24-gon inscribed in a 1 m radius circle) and a 1.2 x 0.8 m AC unit
    tank = 0.5 * 24 * math.sin(2 * math.pi / 24)
    assert truth["A"]["nse_occupancy_pct"] == pytest.approx(100 * (tank + 0.96) / 320.0, abs=1e-3)
    kinds = sorted(o["kind"] for o in truth["C"]["nse"])
    assert kinds == ["ac_unit", "ac_unit", "solar_panel", "vent", "water_tank", "water_tank"]
    # WGS84 footprints round-trip to the ENU ones
    fp = np.array(truth["A"]["footprint_wgs84"])
    e, n, _ = demo_world.site.frame.to_enu(fp[:, 1], fp[:, 0], demo_world.site.frame.alt0_m)
    assert np.column_stack([e, n]) == pytest.approx(np.array(truth["A"]["footprint_enu"]), abs=1e-3)


@pytest.mark.parametrize("roof", ["gable", "hip"])
def test_pitched_roofs(roof):
    site = _square_site([("G", [(0, 0), (20, 0), (20, 10), (0, 10)], 9.0, roof, [])])
    w = world_from_geojson(site)
    t = world_truth(w)["buildings"]["G"]
    assert t["roof"] == roof
    assert t["height_m"] == pytest.approx(9.0, abs=1e-4)  # ridge
    rise = 5.0 * math.tan(math.radians(25.0))
    assert t["eave_m"] == pytest.approx(9.0 - rise, abs=1e-4)
    assert t["roof_area_m2"] == pytest.approx(200.0, rel=1e-4)  # plan area, not slope area
    roof_tris = w.label == LABELS["roof"]
    assert roof_tris.sum() == (4 if roof == "gable" else 6)
    # every roof vertex lies between the eave and the ridge
    z = w.vertices[w.triangles[roof_tris]][..., 2]
    assert z.min() == pytest.approx(9.0 - rise, abs=1e-4) and z.max() == pytest.approx(9.0, abs=1e-4)


def test_pitched_roof_on_an_l_shape_falls_back_to_flat():
    site = _square_site([("L", [(0, 0), (20, 0), (20, 8), (8, 8), (8, 20), (0, 20)], 7.0, "hip", [])])
    t = world_truth(world_from_geojson(site))["buildings"]["L"]
    # plan area of the roof triangles: the site's footprint area, and the construction's (to the
    # 1e-4 that moving the ENU origin from the demo origin to the site's centre distorts)
    assert t["roof"] == "flat"
    assert t["roof_area_m2"] == pytest.approx(world_from_geojson(site).site.building("L").roof_area_m2, abs=1e-3)
    assert t["roof_area_m2"] == pytest.approx(20 * 8 + 8 * 12, rel=1e-4)


def test_vegetation_and_nse_from_user_site(tmp_path):
    site = _square_site(
        [("H", [(0, 0), (10, 0), (10, 10), (0, 10)], 6.0, "flat",
          [{"kind": "ac_unit", "center_m": [2, 2], "size_m": [1, 2, 1], "yaw_deg": 30}])],
        points=[("tree", 20, 5, 3.0, 9.0), ("shrub", -4, 5, 1.0, 1.5)])
    path = tmp_path / "site.geojson"
    path.write_text(json.dumps(site))
    w = load_world(path)
    assert [v.kind for v in w.vegetation] == ["tree", "shrub"]
    veg = w.vertices[w.triangles[w.label == LABELS["vegetation"]]]
    assert veg[..., 2].max() <= 9.0 * 1.1 and veg[..., 2].max() > 8.0
    o = w.nse[0]
    assert o.footprint_enu.area == pytest.approx(2.0, abs=1e-6)
    assert o.base_m == 6.0 and o.height_m == 1.0


def test_bad_nse_is_a_user_error():
    site = _square_site([("H", [(0, 0), (10, 0), (10, 10), (0, 10)], 6.0, "flat", [{"kind": "ac_unit"}])])
    with pytest.raises(UserError, match="size_m"):
        world_from_geojson(site)
    site = _square_site([("H", [(0, 0), (10, 0), (10, 10), (0, 10)], 6.0, "flat",
                          [{"kind": "spaceship", "size_m": [1, 1, 1]}])])
    with pytest.raises(UserError, match="spaceship"):
        world_from_geojson(site)


def test_same_seed_same_world():
    a, b, c = (world_from_geojson(demo_site_geojson(), seed=s) for s in (3, 3, 4))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.tex_shift, b.tex_shift)
    assert not np.array_equal(a.vertices, c.vertices)  # tree crowns are random


def test_world_from_a_kml_site(tmp_path):
    """A site drawn in Google Earth (extruded polygons, no NSE or trees) builds and has truth."""
    placemarks = []
    for name, ring, h in [("P", [(0, 0), (12, 0), (12, 10), (0, 10)], 9.0),
                          ("Q", [(14.5, 0), (26, 0), (26, 10), (14.5, 10)], 7.0)]:
        pts = []
        for e, n in ring + ring[:1]:
            lat, lon, _ = DEMO_ORIGIN.to_wgs84(e, n, 0.0)
            pts.append(f"{float(lon):.9f},{float(lat):.9f},{h}")
        placemarks.append(f"<Placemark><name>{name}</name><Polygon><extrude>1</extrude>"
                          f"<altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs><LinearRing>"
                          f"<coordinates>{' '.join(pts)}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
                          f"</Placemark>")
    path = tmp_path / "site.kml"
    path.write_text('<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
                    + "".join(placemarks) + "</Document></kml>")
    w = load_world(path)
    truth = world_truth(w)
    assert truth["buildings"]["P"]["height_m"] == pytest.approx(9.0, abs=1e-4)
    assert truth["buildings"]["Q"]["nse"] == [] and truth["buildings"]["Q"]["nse_occupancy_pct"] == 0.0
    assert truth["pairs"][0]["gap_m"] == pytest.approx(2.5, abs=2e-3)
    # no tree Points in a KML site: shrubs in the 2.5 m gap, trees at its ends (none touching a footprint)
    assert {v.kind for v in w.vegetation} == {"shrub", "tree"}
    assert load_world(path, vegetation="none").vegetation == []
