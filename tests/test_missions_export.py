"""Exports: MAVLink items, QGC .plan (also through MAVSDK's own importer), WPL 110, KML."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import xml.etree.ElementTree as ET

import pytest
from pymavlink.dialects.v20 import common as mav

from missions.export import (geofence_items, mavlink_items, mission_from_mavlink_items, read_qgc_plan, read_wpl,
                             write_kml, write_qgc_plan, write_wpl)
from missions.plan import plan_mission
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.errors import UserError

CAM = CAMERAS["mavic_mini"]


@pytest.fixture(scope="module")
def plans(demo):
    return {
        "roof": plan_mission(demo, "roof", ["A", "B"], CAM),
        "roof_dist": plan_mission(demo, "roof", ["C"], CAM, {"trigger": "distance"}),
        "frontal_video": plan_mission(demo, "frontal", ["A", "B"], CAM, {"capture": "video", "gimbal_pitch_deg": -5}),
        "in_between": plan_mission(demo, "in-between", ["A", "B"], CAM),
    }


def by_command(items, cmd):
    return [it for it in items if it.command == cmd]


def test_mavlink_item_structure(plans):
    m = plans["roof"]
    items = mavlink_items(m)
    assert [it.seq for it in items] == list(range(len(items)))
    assert items[0].command == mav.MAV_CMD_NAV_TAKEOFF and items[0].current == 1
    assert items[0].z == pytest.approx(m.waypoints[0].alt_rel_m)
    assert items[-1].command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
    navs = by_command(items, mav.MAV_CMD_NAV_WAYPOINT)
    assert len(navs) == len(m.waypoints)
    for it, w in zip(navs, m.waypoints):
        assert it.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        assert (it.x, it.y) == (round(w.lat * 1e7), round(w.lon * 1e7))
        assert it.z == pytest.approx(w.alt_rel_m) and it.param4 == pytest.approx(w.yaw_deg)
        assert it.param2 == w.acceptance_radius_m
    photos = by_command(items, mav.MAV_CMD_IMAGE_START_CAPTURE)
    assert len(photos) == m.summary["photo_count"] == sum(w.photo for w in m.waypoints)
    assert [p.param4 for p in photos] == list(range(1, len(photos) + 1)) and all(p.param3 == 1 for p in photos)
    assert all(it.frame == mav.MAV_FRAME_MISSION for it in items if it.command not in
               (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF))
    # the nadir gimbal is set once, the speed once (both constant)
    gimbal = by_command(items, mav.MAV_CMD_DO_MOUNT_CONTROL)
    assert len(gimbal) == 1 and gimbal[0].param1 == -90.0 and gimbal[0].z == mav.MAV_MOUNT_MODE_MAVLINK_TARGETING
    speed = by_command(items, mav.MAV_CMD_DO_CHANGE_SPEED)
    # the cruise speed, slowed to give the camera its photo interval between photos a trigger distance apart
    expected = min(5.0, m.summary["trigger_distance_m"] / CAM.min_photo_interval_s)
    assert len(speed) == 1 and speed[0].param2 == pytest.approx(expected) and expected < 5.0
    mgr = by_command(mavlink_items(m, gimbal="manager"), mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW)
    assert len(mgr) == 1 and mgr[0].param1 == -90.0
    assert m.summary["mission_item_count"] == len(items)


def test_camera_actions_map_to_commands(plans):
    vid = mavlink_items(plans["frontal_video"])
    assert len(by_command(vid, mav.MAV_CMD_VIDEO_START_CAPTURE)) == 1
    assert len(by_command(vid, mav.MAV_CMD_VIDEO_STOP_CAPTURE)) == 1
    start = next(i for i, it in enumerate(vid) if it.command == mav.MAV_CMD_VIDEO_START_CAPTURE)
    stop = next(i for i, it in enumerate(vid) if it.command == mav.MAV_CMD_VIDEO_STOP_CAPTURE)
    assert start < stop and not by_command(vid, mav.MAV_CMD_IMAGE_START_CAPTURE)
    dist = mavlink_items(plans["roof_dist"])
    trig = by_command(dist, mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST)
    lanes = plans["roof_dist"].summary["lanes"]
    assert len(trig) == 2 * lanes
    assert [t.param1 > 0 for t in trig] == [True, False] * lanes
    assert trig[0].param1 == pytest.approx(plans["roof_dist"].summary["trigger_distance_m"])


@pytest.mark.parametrize("name", ["roof", "roof_dist", "frontal_video", "in_between"])
def test_mavlink_round_trip_gives_the_same_waypoints(plans, name):
    m = plans[name]
    back = mission_from_mavlink_items(mavlink_items(m), template=m)
    assert len(back) == len(m.waypoints)
    for a, b in zip(m.waypoints, back):
        assert abs(a.lat - b.lat) < 1e-7 and abs(a.lon - b.lon) < 1e-7
        assert abs(a.east_m - b.east_m) < 0.02 and abs(a.north_m - b.north_m) < 0.02 and abs(a.up_m - b.up_m) < 1e-6
        assert (a.photo, a.camera_action, a.speed_m_s, a.gimbal_pitch_deg) == (
            b.photo, b.camera_action, b.speed_m_s, b.gimbal_pitch_deg)
        assert (a.yaw_deg is None and b.yaw_deg is None) or abs(a.yaw_deg - b.yaw_deg) < 1e-9
        assert a.photo_distance_m == b.photo_distance_m or (a.camera_action != "photo_distance")


@pytest.mark.parametrize("name", ["roof", "frontal_video", "in_between"])
def test_qgc_plan_round_trip(plans, name, tmp_path):
    m = plans[name]
    path = write_qgc_plan(m, tmp_path / "m.plan")
    plan = json.loads(path.read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert {it["type"] for it in plan["mission"]["items"]} == {"SimpleItem"}
    assert all(len(it["params"]) == 7 for it in plan["mission"]["items"])
    assert plan["mission"]["plannedHomePosition"][:2] == pytest.approx([m.home["lat"], m.home["lon"]], abs=1e-12)
    assert plan["geoFence"]["polygons"][0]["inclusion"] is True
    assert len(plan["geoFence"]["polygons"][0]["polygon"]) == len(m.geofence)
    back = read_qgc_plan(path, template=m)
    a, b = mavlink_items(m), mavlink_items(back)
    assert len(a) == len(b) and all(x.same_as(y) for x, y in zip(a, b))
    assert back.geofence == m.geofence  # JSON floats keep every digit
    # without the template the positions come back relative to home
    bare = read_qgc_plan(path)
    assert all(x.same_as(y) for x, y in zip(a, mavlink_items(bare)))
    w0 = bare.waypoints[0]
    assert math.hypot(w0.east_m - (m.waypoints[0].east_m - m.home["east_m"]),
                      w0.north_m - (m.waypoints[0].north_m - m.home["north_m"])) < 0.02


def test_qgc_plan_refuses_complex_items(tmp_path):
    plan = {"fileType": "Plan", "version": 1, "mission": {"items": [{"type": "ComplexItem", "complexItemType": "survey"}]}}
    p = tmp_path / "survey.plan"
    p.write_text(json.dumps(plan))
    with pytest.raises(UserError, match="ComplexItem"):
        read_qgc_plan(p)
    p.write_text("{nope")
    with pytest.raises(UserError, match="not valid JSON"):
        read_qgc_plan(p)


def test_wpl_round_trip(plans, tmp_path):
    m = plans["roof_dist"]
    path = write_wpl(m, tmp_path / "m.waypoints")
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert len(lines) == 2 + len(mavlink_items(m))
    home, items = read_wpl(path)
    assert home[:2] == pytest.approx([m.home["lat"], m.home["lon"]], abs=1e-8)
    assert all(x.same_as(y) for x, y in zip(mavlink_items(m), items))
    assert len(items) == len(mavlink_items(m))


def test_geofence_items(plans):
    m = plans["roof"]
    fence = geofence_items(m)
    assert len(fence) == len(m.geofence) >= 3
    assert all(f.command == mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION and f.mission_type == 1 for f in fence)
    assert all(f.param1 == len(fence) for f in fence)
    assert (fence[0].x, fence[0].y) == (round(m.geofence[0][0] * 1e7), round(m.geofence[0][1] * 1e7))


def test_kml_preview(plans, demo, tmp_path):
    m = plans["roof"]
    path = write_kml(m, demo, tmp_path / "m.kml")
    root = ET.parse(path).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    names = [pm.find("k:name", ns).text for pm in marks]
    photos = [n for n in names if n.startswith("photo ")]
    assert len(photos) == m.summary["photo_count"]
    assert {"A", "B", "C", "path", "geofence"} <= set(names)
    assert sum("clearance" in n for n in names) == 3
    coords = root.find(".//k:LineString/k:coordinates", ns).text.split()
    assert len(coords) == len(m.waypoints)
    lon, lat, alt = map(float, coords[0].split(","))
    assert (lat, lon, alt) == pytest.approx((m.waypoints[0].lat, m.waypoints[0].lon, m.waypoints[0].up_m), abs=1e-6)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mavsdk_imports_the_qgc_plan(plans, tmp_path):
    """MAVSDK's own QGC importer (native libmavsdk) reads our .plan into the same items."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    m = plans["in_between"]
    path = write_qgc_plan(m, tmp_path / "ib.plan")
    port = _free_udp_port()

    async def imported():
        ap = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        gs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await gs.add_any_connection(f"udpin://127.0.0.1:{port}")
            await ap.add_any_connection(f"udpout://127.0.0.1:{port}")
            await ap.server_component()
            system = await gs.first_autopilot(timeout_s=10.0)
            assert system is not None, "no loopback autopilot for the importer"
            return await MissionRawAsync(system).import_qgroundcontrol_mission(str(path))
        finally:
            gs.destroy()
            ap.destroy()

    data = asyncio.run(imported())
    ours = mavlink_items(m)
    assert len(data.mission_items) == len(ours)
    for theirs, mine in zip(data.mission_items, ours):
        assert (theirs.command, theirs.x, theirs.y) == (mine.command, mine.x, mine.y)
        for k in ("param1", "param2", "param3", "param4", "z"):
            a, b = float(getattr(theirs, k)), float(getattr(mine, k))
            assert (math.isnan(a) and math.isnan(b)) or abs(a - b) < 1e-4, (k, a, b)
    assert len(data.geofence_items) == len(m.geofence)
    assert data.geofence_items[0].command == mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION


def test_in_between_distance_trigger_matches_photo_waypoints(demo):
    by_dist = plan_mission(demo, "in-between", ["A", "B"], CAM, {"capture": "photo", "trigger": "distance"})
    by_wp = plan_mission(demo, "in-between", ["A", "B"], CAM, {"capture": "photo"})
    trig = by_command(mavlink_items(by_dist), mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST)
    rows = by_dist.summary["rows"]
    assert len(trig) == 2 * rows and trig[0].param1 == pytest.approx(by_dist.summary["trigger_distance_m"])
    # the same stations, except that the waypoint version ends each row exactly at the gap's end
    n_wp = len(by_command(mavlink_items(by_wp), mav.MAV_CMD_IMAGE_START_CAPTURE))
    assert n_wp - rows <= by_dist.summary["photo_count"] <= n_wp
