"""Issue 17's typed seams on the plan side: mission records serialise to the JSON they replaced,
planners return waypoint objects, a one-dataset report goes through the dataset."""

from __future__ import annotations

import json

import pytest

from missions.model import Home, Mission, MissionSummary, Violation, Waypoint, load_mission, save_mission
from missions.plan import mission_figures, plan_mission
from simlogs.demo_site import demo_site


@pytest.fixture(scope="module")
def plans():
    site = demo_site()
    return {mode: plan_mission(site, mode, ["A", "B"], "mavic_mini") for mode in ("roof", "frontal", "in-between")}


def test_records_are_typed_and_the_json_keeps_its_keys_in_order(plans):
    m = plans["frontal"]
    assert isinstance(m.summary, MissionSummary) and isinstance(m.home, Home)
    assert all(isinstance(w, Waypoint) for w in m.waypoints)
    d = m.summary.as_dict()
    head = ["photo_count", "length_m", "duration_s", "gsd_cm_px", "lane_spacing_m", "trigger_distance_m",
            "min_clearance_m", "min_clearance_surveyed_m", "front_overlap", "side_overlap", "battery_pct_used",
            "waypoint_count", "capture", "vehicle"]
    assert list(d)[:len(head)] == head and list(d)[-3:] == ["mission_item_count", "coverage", "planning_time_s"]
    assert "plane" in m.summary.extra and d["plane"] == m.summary.extra["plane"]
    assert m.summary.waypoint_count == len(m.waypoints) and m.summary.photo_count == d["photo_count"]
    assert list(m.home.as_dict()) == ["lat", "lon", "alt_amsl_m", "east_m", "north_m", "up_m"]


def test_mission_file_round_trip_is_byte_identical(plans, tmp_path):
    for mode, m in plans.items():
        save_mission(m, tmp_path / f"{mode}.json")
        again = load_mission(tmp_path / f"{mode}.json")
        save_mission(again, tmp_path / f"{mode}-again.json")
        assert (tmp_path / f"{mode}.json").read_bytes() == (tmp_path / f"{mode}-again.json").read_bytes()
        assert again.summary == m.summary and again.home == m.home


def test_violations_serialise_as_before(plans):
    site = demo_site()
    m = plan_mission(site, "roof", ["A"], "mavic_mini", {"max_alt_m": 20, "min_clearance_m": 40})
    codes = {v.code for v in m.violations}
    assert {"max_altitude", "clearance"} <= codes
    clear = next(v for v in m.violations if v.code == "clearance")
    assert isinstance(clear, Violation) and list(clear.as_dict()) == ["code", "item", "message", "building",
                                                                      "value", "limit"]
    alt = next(v for v in m.violations if v.code == "max_altitude")
    assert list(alt.as_dict()) == ["code", "item", "message", "value", "limit"] and alt.limit == 20.0
    out = mission_figures(m)
    assert out["violations"] == [v.as_dict() for v in m.violations]
    json.dumps(out)  # plain JSON, no objects left


def test_hand_made_missions_may_still_give_dicts():
    m = Mission(mode="roof", waypoints=[Waypoint.at((0, 0, 10))], home={"east_m": 1.0, "north_m": 2.0},
                summary={"photo_count": 3, "lanes": 2}, violations=[{"code": "x", "item": None, "message": "m"}])
    assert m.home.has_enu and not m.home.has_wgs84 and m.home.as_dict() == {"east_m": 1.0, "north_m": 2.0}
    assert m.summary.photo_count == 3 and m.summary.extra == {"lanes": 2}
    assert m.violations[0].as_dict() == {"code": "x", "item": None, "message": "m"}
    assert m.as_dict()["summary"]["lanes"] == 2


def test_planners_return_waypoints_at_their_enu_positions():
    from missions.roof import plan_roof
    from missions.settings import coerce_settings
    from missions.feasibility import load_vehicle
    from uvrsab_gcs.camera import load_camera

    verts, summary = plan_roof(demo_site(), ["A"], load_camera(None), coerce_settings("roof", {}),
                               load_vehicle(None))
    assert verts and all(isinstance(v, Waypoint) for v in verts)
    assert all(v.enu_m[2] == pytest.approx(12.0 + 15.0) for v in verts)  # roof 12 m + 15 m above it
    assert sum(v.photo for v in verts) == summary["photo_count"]


def test_one_dataset_report_goes_through_the_dataset(tmp_path):
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.report import write_report

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    html, js, _ = write_report(ds)
    assert html == ds.root / "report.html"
    again = FlightDataset(tmp_path / "ds")
    for name in ("report.html", "report.json", "report.csv"):
        assert again.has(name) and again.artefacts()[name]["by"] == "report"
