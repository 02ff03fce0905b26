"""DJI exports (Litchi CSV, WPML KMZ) read back with a plain CSV reader and zipfile + XML parser."""

from __future__ import annotations

import csv
import io
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace

import pytest

from missions.dji import (DJI_AIRCRAFT, LITCHI_COLUMNS, LITCHI_MAX_WAYPOINTS, WPML_NAMESPACE, dji_mission_waypoints,
                          litchi_csv_texts, wpml_kmz_bytes, write_litchi)
from missions.model import Mission, Waypoint
from missions.plan import plan_mission
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import load_site

NS = {"kml": "http://www.opengis.net/kml/2.2", "wpml": WPML_NAMESPACE}
PHOTO, START_REC, STOP_REC = 1, 2, 3


@pytest.fixture(scope="module")
def demo_missions(tmp_path_factory):
    from simlogs.demo_site import write_demo_site

    site = load_site(write_demo_site(tmp_path_factory.mktemp("site") / "demo.geojson"))
    return {mode: plan_mission(site, mode, ["A", "B"]) for mode in ("roof", "frontal", "in-between")}


def litchi_rows(texts: list[str]) -> list[list[dict]]:
    parts = []
    for text in texts:
        reader = csv.DictReader(io.StringIO(text))
        assert tuple(reader.fieldnames) == tuple(LITCHI_COLUMNS)
        parts.append(list(reader))
    return parts


def actions(row: dict) -> list[int]:
    return [int(row[f"actiontype{i}"]) for i in range(1, 16) if int(row[f"actiontype{i}"]) != -1]


def expected_heading(wps: list[Waypoint], i: int) -> float:
    if wps[i].yaw_deg is not None:
        return wps[i].yaw_deg % 360
    a, b = (wps[i], wps[i + 1]) if i + 1 < len(wps) else (wps[i - 1], wps[i])
    return math.degrees(math.atan2(b.east_m - a.east_m, b.north_m - a.north_m)) % 360


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


@pytest.mark.parametrize("mode", ["roof", "frontal", "in-between"])
def test_litchi_rows_carry_every_waypoint_as_planned(demo_missions, mode):
    mission = demo_missions[mode]
    wps = dji_mission_waypoints(mission)
    parts = litchi_rows(litchi_csv_texts(mission))
    assert all(len(p) <= LITCHI_MAX_WAYPOINTS for p in parts)
    # each part starts at the waypoint where the previous one ended
    for prev, nxt in zip(parts, parts[1:]):
        assert (prev[-1]["latitude"], prev[-1]["longitude"], prev[-1]["altitude(m)"]) == \
            (nxt[0]["latitude"], nxt[0]["longitude"], nxt[0]["altitude(m)"])
    rows = parts[0] + [r for p in parts[1:] for r in p[1:]]
    assert len(rows) == len(wps)
    pitch = None
    for i, (row, w) in enumerate(zip(rows, wps)):
        assert abs(float(row["latitude"]) - w.lat) < 1e-7 and abs(float(row["longitude"]) - w.lon) < 1e-7
        assert float(row["altitude(m)"]) == pytest.approx(w.alt_rel_m, abs=1e-3)
        assert row["altitudemode"] == "0" and row["curvesize(m)"] == "0"  # above take-off; straight legs
        assert angle_diff(float(row["heading(deg)"]), expected_heading(wps, i)) < 0.01
        pitch = w.gimbal_pitch_deg if w.gimbal_pitch_deg is not None else pitch
        assert row["gimbalmode"] == "2" and float(row["gimbalpitchangle"]) == pytest.approx(pitch or 0.0, abs=1e-3)
        if w.speed_m_s is not None:
            assert float(row["speed(m/s)"]) == pytest.approx(w.speed_m_s, abs=1e-3)
    photo_rows = [r for r in rows if PHOTO in actions(r)]
    assert len(photo_rows) == sum(w.photo for w in wps)  # the joining waypoint does not photograph twice
    all_actions = [a for p in parts for r in p for a in actions(r)]
    if mission.camera_mode == "video" or any(w.camera_action == "start_video" for w in wps):
        assert all_actions.count(START_REC) == all_actions.count(STOP_REC) >= 1
        first = next(i for i, w in enumerate(wps) if w.camera_action == "start_video")
        assert START_REC in actions(rows[first])


def test_litchi_split_restarts_a_recording_and_says_so_on_the_command_line(tmp_path):
    wps = [Waypoint(lat=26.5 + i * 1e-5, lon=80.2, alt_rel_m=10.0, east_m=0.0, north_m=i * 1.11, up_m=10.0,
                    camera_action="start_video" if i == 0 else ("stop_video" if i == 149 else None))
           for i in range(150)]
    mission = Mission(mode="in-between", waypoints=wps, camera_mode="video")
    paths = write_litchi(mission, tmp_path / "long.csv")
    assert [p.name for p in paths] == ["long-part1.csv", "long-part2.csv"]
    part1, part2 = litchi_rows([p.read_text() for p in paths])
    assert len(part1) == 99 and len(part2) == 52
    assert actions(part1[0]) == [START_REC] and actions(part1[-1]) == [STOP_REC]  # stopped at the split
    assert actions(part2[0]) == [START_REC] and actions(part2[-1]) == [STOP_REC]  # and recording again


@pytest.mark.parametrize("mode", ["roof", "frontal", "in-between"])
def test_wpml_kmz_waypoints_heights_headings_gimbal_and_actions(demo_missions, mode):
    mission = demo_missions[mode]
    wps = dji_mission_waypoints(mission)
    with zipfile.ZipFile(io.BytesIO(wpml_kmz_bytes(mission, "mavic3e"))) as z:
        assert sorted(z.namelist()) == ["wpmz/template.kml", "wpmz/waylines.wpml"]
        template = ET.fromstring(z.read("wpmz/template.kml"))
        waylines = ET.fromstring(z.read("wpmz/waylines.wpml"))
    for doc in (template, waylines):
        assert doc.find("kml:Document/wpml:missionConfig/wpml:finishAction", NS).text == "goHome"
        drone = doc.find("kml:Document/wpml:missionConfig/wpml:droneInfo", NS)
        assert int(drone.find("wpml:droneEnumValue", NS).text) == DJI_AIRCRAFT["mavic3e"].drone_enum
    assert template.find("kml:Document/kml:Folder/wpml:templateType", NS).text == "waypoint"
    folder = waylines.find("kml:Document/kml:Folder", NS)
    assert folder.find("wpml:executeHeightMode", NS).text == "relativeToStartPoint"
    marks = folder.findall("kml:Placemark", NS)
    assert len(marks) == len(wps)
    photos = starts = stops = 0
    pitch = None
    for i, (pm, w) in enumerate(zip(marks, wps)):
        lon, lat = (float(v) for v in pm.find("kml:Point/kml:coordinates", NS).text.split(","))
        assert abs(lat - w.lat) < 1e-7 and abs(lon - w.lon) < 1e-7
        assert int(pm.find("wpml:index", NS).text) == i
        assert float(pm.find("wpml:executeHeight", NS).text) == pytest.approx(w.alt_rel_m, abs=1e-3)
        heading = pm.find("wpml:waypointHeadingParam", NS)
        if w.yaw_deg is None:
            assert heading.find("wpml:waypointHeadingMode", NS).text == "followWayline"
        else:
            assert angle_diff(float(heading.find("wpml:waypointHeadingAngle", NS).text), w.yaw_deg) < 0.01
        assert pm.find("wpml:waypointTurnParam/wpml:waypointTurnMode", NS).text == \
            "toPointAndStopWithDiscontinuityCurvature"
        funcs = [a.find("wpml:actionActuatorFunc", NS).text for a in pm.iterfind("wpml:actionGroup/wpml:action", NS)]
        pitch = w.gimbal_pitch_deg if w.gimbal_pitch_deg is not None else pitch
        gimbal = pm.find("wpml:actionGroup/wpml:action/wpml:actionActuatorFuncParam/wpml:gimbalPitchRotateAngle", NS)
        assert float(gimbal.text) == pytest.approx(pitch or 0.0, abs=1e-3)
        photos += funcs.count("takePhoto")
        starts += funcs.count("startRecord")
        stops += funcs.count("stopRecord")
    assert photos == sum(w.photo for w in wps)
    assert starts == stops == sum(w.camera_action == "start_video" for w in wps)


def test_format_limits_are_checked_before_anything_is_written(demo_missions, tmp_path):
    base = demo_missions["in-between"]
    high = replace(base, waypoints=[replace(w, alt_rel_m=w.alt_rel_m + 600) for w in base.waypoints])
    with pytest.raises(UserError, match=r"within -200\.\.500 m"):
        litchi_csv_texts(high)
    fast = replace(base, waypoints=[replace(w, speed_m_s=20.0) for w in base.waypoints])
    with pytest.raises(UserError, match="0..15 m/s"):
        wpml_kmz_bytes(fast)
    many = replace(base, waypoints=[replace(base.waypoints[0], north_m=base.waypoints[0].north_m + i,
                                            lat=base.waypoints[0].lat + i * 9e-6) for i in range(250)])
    with pytest.raises(UserError, match="at most 200"):
        wpml_kmz_bytes(many, "mini4pro")
    assert wpml_kmz_bytes(many, "m300")  # an enterprise aircraft takes it
    bad = replace(base, violations=[{"code": "clearance", "message": "1.0 m from building A"}])
    with pytest.raises(UserError, match="feasibility violation"):
        write_litchi(bad, tmp_path / "bad.csv")
    assert not (tmp_path / "bad.csv").exists()
    assert write_litchi(bad, tmp_path / "forced.csv", force=True)[0].is_file()


def test_plan_cli_writes_both_exports_or_nothing(demo_site_path, tmp_path):
    def plan(*args):
        return subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", "plan", "in-between", "--site",
                               str(demo_site_path), "-b", "A", "-b", "B", *args], capture_output=True, text=True)

    r = plan("--litchi", str(tmp_path / "gap.csv"), "--wpml", str(tmp_path / "gap.kmz"), "--dji-aircraft", "m30")
    assert r.returncode == 0, r.stderr
    assert litchi_rows([(tmp_path / "gap.csv").read_text()])[0]
    assert zipfile.ZipFile(tmp_path / "gap.kmz").namelist() == ["wpmz/template.kml", "wpmz/waylines.wpml"]
    r = plan("--litchi", str(tmp_path / "x.csv"), "--wpml", str(tmp_path / "x.kmz"), "--out",
             str(tmp_path / "x.json"), "--dji-aircraft", "nosuch")
    assert r.returncode == 2 and "unknown DJI aircraft 'nosuch'" in r.stderr
    assert not any((tmp_path / n).exists() for n in ("x.csv", "x.kmz", "x.json"))
