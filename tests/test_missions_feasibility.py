"""The feasibility check catches every seeded unsafe plan, naming the item and the numbers."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon

from missions.feasibility import (VEHICLES, check_mission, estimate_duration_s, load_vehicle,
                                  segment_clearance_m)
from missions.geometry import refresh_wgs84
from missions.model import Mission, Waypoint
from missions.plan import plan_mission
from simlogs.demo_site import demo_site_geojson
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import site_from_geojson

CAM = CAMERAS["mavic_mini"]


@pytest.fixture(scope="module")
def roof_plan(demo):
    m = plan_mission(demo, "roof", ["A", "B"], CAM)
    assert m.violations == []
    return m


def seeded(mission, site, index, **enu):
    m = copy.deepcopy(mission)
    w = m.waypoints[index]
    for k, v in enu.items():
        setattr(w, k, v)
    refresh_wgs84(site, 0.0, m.waypoints)
    return m


def codes(violations):
    return [(v["code"], v["item"]) for v in violations]


def test_clean_plans_have_no_violations(demo):
    for mode, names in (("roof", ["C"]), ("frontal", ["A", "B"]), ("in-between", ["A", "B"])):
        m = plan_mission(demo, mode, names, CAM)
        assert m.violations == [], (mode, m.violations)
        assert check_mission(m, demo, "mavic_mini") == []


def test_waypoint_inside_a_roof_is_caught(demo, roof_plan):
    a = demo.buildings["A"].footprint_enu
    i = next(k for k, w in enumerate(roof_plan.waypoints) if w.photo and a.contains(Point(w.east_m, w.north_m)))
    m = seeded(roof_plan, demo, i, up_m=11.0)  # below A's 12 m roof
    v = [x for x in check_mission(m, demo, "mavic_mini") if x["code"] == "clearance" and x["building"] == "A"]
    assert {x["item"] for x in v} == {i, i + 1}  # the legs into and out of the bad waypoint
    assert all(x["value"] == 0.0 and x["limit"] == 5.0 for x in v)
    assert f"waypoint {i - 1} to {i}" in v[0]["message"] and "'A'" in v[0]["message"]


def test_clearance_to_building_not_surveyed(demo, roof_plan):
    # a tall tower that the roof plan's lanes pass beside: only C and T are not surveyed
    tower = {"type": "Feature", "properties": {"name": "T", "height_m": 40.0},
             "geometry": {"type": "Polygon", "coordinates": [[]]}}
    gj = demo_site_geojson()
    # footprint 3 m south of the pair's southernmost lane
    lane_south = min(w.north_m for w in roof_plan.waypoints if w.photo)
    ring_enu = [(-10, lane_south - 8), (10, lane_south - 8), (10, lane_south - 3), (-10, lane_south - 3)]
    frame = demo.frame
    coords = []
    for e, n in ring_enu + ring_enu[:1]:
        lat, lon, _ = frame.to_wgs84(e, n, 0)
        coords.append([float(lon), float(lat)])
    tower["geometry"]["coordinates"] = [coords]
    gj["features"].append(tower)
    site = site_from_geojson(gj)
    m = plan_mission(site, "roof", ["A", "B"], CAM)
    bad = [v for v in m.violations if v["code"] == "clearance"]
    assert bad and {v["building"] for v in bad} == {"T"}
    assert min(v["value"] for v in bad) == pytest.approx(3.0, abs=0.05)


def test_altitude_limits(demo, roof_plan):
    m = seeded(roof_plan, demo, 5, up_m=130.0)
    v = [x for x in check_mission(m, demo) if x["code"] == "max_altitude"]
    assert [(x["item"], x["value"], x["limit"]) for x in v] == [(5, 130.0, 120.0)]
    assert "130.0 m" in v[0]["message"] and "120 m" in v[0]["message"]
    low = check_mission(roof_plan, demo, limits={"max_alt_m": 20.0})
    over = {x["item"] for x in low if x["code"] == "max_altitude"}
    assert over == {k for k, w in enumerate(roof_plan.waypoints) if w.up_m > 20.0}
    m2 = seeded(roof_plan, demo, 0, up_m=1.0)
    assert ("min_altitude", 0) in codes(check_mission(m2, demo))


def test_geofence_polygon_and_radius(demo, roof_plan):
    m = seeded(roof_plan, demo, 7, east_m=roof_plan.waypoints[7].east_m + 200.0)
    v = [x for x in check_mission(m, demo) if x["code"] == "geofence"]
    assert [x["item"] for x in v] == [7]
    # the geofence is the site's hull + 30 m: the seeded point is far outside it
    assert v[0]["value"] > 100
    r = check_mission(roof_plan, demo, limits={"geofence_radius_m": 20.0})
    far = {x["item"] for x in r if x["code"] == "geofence"}
    h = roof_plan.home
    expect = {k for k, w in enumerate(roof_plan.waypoints)
              if math.hypot(w.east_m - h["east_m"], w.north_m - h["north_m"]) > 20.0}
    assert far == expect and far


def test_battery_items_gsd_speed(demo, roof_plan):
    short = replace(VEHICLES["mavic_mini"], name="short", flight_time_s=120.0)
    v = [x for x in check_mission(roof_plan, demo, short) if x["code"] == "battery"]
    used = 100 * estimate_duration_s(roof_plan, short) / 120.0
    assert len(v) == 1 and v[0]["value"] == pytest.approx(used, abs=0.05) and v[0]["limit"] == 75.0
    few = replace(VEHICLES["mavic_mini"], name="few", max_mission_items=50)
    v = [x for x in check_mission(roof_plan, demo, few) if x["code"] == "item_count"]
    assert len(v) == 1 and v[0]["value"] == roof_plan.summary["mission_item_count"] and v[0]["limit"] == 50
    v = [x for x in check_mission(roof_plan, demo, limits={"max_gsd_cm_px": 0.3}) if x["code"] == "gsd"]
    assert len(v) == 1 and v[0]["value"] == pytest.approx(roof_plan.summary["gsd_cm_px"], abs=1e-3)
    m = seeded(roof_plan, demo, 3, speed_m_s=20.0)
    assert ("speed", 3) in codes(check_mission(m, demo, "mavic_mini"))
    # the Mavic Mini reaches 1 cm/px up to about 29 m: a frontal plane at 40 m misses the target
    far = plan_mission(demo, "frontal", ["A", "B"], CAM, {"standoff_m": 40.0})
    g = [x for x in far.violations if x["code"] == "gsd"]
    assert len(g) == 1 and g[0]["value"] > 1.0 and g[0]["limit"] == 1.0


def test_segment_clearance_exact_cases():
    sq = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    # level pass over the roof: the vertical distance
    assert segment_clearance_m(np.array([-5, 5, 15.0]), np.array([15, 5, 15.0]), sq, 10.0) == pytest.approx(5.0)
    # level pass beside the wall below the roof: the horizontal distance
    assert segment_clearance_m(np.array([-3, -5, 5.0]), np.array([-3, 15, 5.0]), sq, 10.0) == pytest.approx(3.0)
    # beside and above the roof edge: the diagonal distance to the edge
    assert segment_clearance_m(np.array([-3, -5, 14.0]), np.array([-3, 15, 14.0]), sq, 10.0) == pytest.approx(5.0)
    # vertical climb next to the wall, then a descending diagonal over the corner
    assert segment_clearance_m(np.array([-2, 5, 0.0]), np.array([-2, 5, 20.0]), sq, 10.0) == pytest.approx(2.0)
    d = segment_clearance_m(np.array([-10, -10, 30.0]), np.array([20, 20, 0.0]), sq, 10.0)
    assert d == pytest.approx(0.0, abs=1e-9)  # it flies into the building


def test_duration_formula():
    wps = [Waypoint(0, 0, 10.0, 0.0, 0.0, 10.0, speed_m_s=5.0), Waypoint(0, 0, 10.0, 100.0, 0.0, 10.0)]
    m = Mission(mode="roof", waypoints=wps, home={"east_m": 0.0, "north_m": 0.0, "up_m": 0.0})
    v = VEHICLES["mavic_mini"]
    expected = 10 / v.max_climb_m_s + 100 / 5.0 + 100 / v.cruise_speed_m_s + 10 / v.max_descent_m_s
    assert estimate_duration_s(m, v) == pytest.approx(expected)
    with pytest.raises(UserError, match="unknown vehicle"):
        load_vehicle("concorde")


def test_oblique_clearance_matches_dense_sampling():
    sq = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    rng = np.random.default_rng(3)
    for _ in range(30):
        p0 = rng.uniform([-20, -20, 0], [30, 30, 25])
        p1 = rng.uniform([-20, -20, 0], [30, 30, 25])
        t = np.linspace(0, 1, 20001)[:, None]
        pts = p0 + t * (p1 - p0)
        d = shapely.distance(shapely.points(pts[:, :2]), sq)
        dense = float(np.min(np.hypot(d, np.maximum(0, pts[:, 2] - 10.0))))
        assert segment_clearance_m(p0, p1, sq, 10.0) == pytest.approx(dense, abs=2e-3)


def test_saved_mission_rechecked_before_upload(demo, tmp_path):
    from missions.feasibility import check_saved_mission
    from missions.model import load_mission, save_mission

    m = plan_mission(demo, "roof", ["A", "B"], CAM, {"max_alt_m": 25.0})
    assert m.violations and {v["code"] for v in m.violations} == {"max_altitude"}
    save_mission(m, tmp_path / "m.json")
    back = load_mission(tmp_path / "m.json")
    assert check_saved_mission(back) == m.violations
    # the embedded site keeps every building: a clearance problem with C is found again
    inside_c = demo.buildings["C"].footprint_enu.representative_point()
    moved = seeded(m, demo, 10, east_m=inside_c.x, north_m=inside_c.y, up_m=8.0)  # in C, below its roof
    save_mission(moved, tmp_path / "bad.json")
    found = check_saved_mission(load_mission(tmp_path / "bad.json"))
    assert any(v["code"] == "clearance" and v["building"] == "C" and v["item"] == 10 for v in found)
    with pytest.raises(UserError, match="carries no site"):
        check_saved_mission(Mission(mode="roof", waypoints=m.waypoints))


def test_site_built_in_enu_is_embedded_for_the_recheck(demo):
    from missions.feasibility import check_saved_mission
    from uvrsab_gcs.site import Site

    bare = Site(demo.name, demo.frame, {k: replace(b, footprint_wgs84=()) for k, b in demo.buildings.items()})
    m = plan_mission(bare, "roof", ["A"], CAM, {"max_alt_m": 26.0})
    back = site_from_geojson(m.site)
    assert back.buildings["A"].footprint_enu.area == pytest.approx(demo.buildings["A"].footprint_enu.area, rel=1e-6)
    assert check_saved_mission(m) == m.violations and {v["code"] for v in m.violations} == {"max_altitude"}
