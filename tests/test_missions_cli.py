"""``uvrsab plan {roof,frontal,in-between}``: the JSON contract, files, exit codes, --help."""

from __future__ import annotations

import json

import pytest

from missions.export import mavlink_items, read_qgc_plan
from missions.model import load_mission
from uvrsab_gcs.cli import main

WAYPOINT_KEYS = {"lat", "lon", "alt_rel_m", "east_m", "north_m", "up_m", "yaw_deg", "gimbal_pitch_deg",
                 "speed_m_s", "photo"}
SUMMARY_KEYS = {"photo_count", "length_m", "duration_s", "gsd_cm_px", "lane_spacing_m", "trigger_distance_m",
                "min_clearance_m", "front_overlap", "side_overlap"}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("mode,extra", [
    ("roof", ["--height-above-roof-m", "20", "--side-overlap", "0.6"]),
    ("frontal", ["--standoff-m", "9", "--passes", "columns"]),
    ("in-between", ["--set", "rows=2"]),
])
def test_json_contract(capsys, demo_site_path, mode, extra):
    code, out, err = run(capsys, "plan", mode, "--site", str(demo_site_path), "--building", "A", "--building", "B",
                         *extra, "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["mode"] == mode
    assert {"mode", "waypoints", "summary", "violations"} <= set(obj)
    assert SUMMARY_KEYS <= set(obj["summary"])
    assert all(WAYPOINT_KEYS <= set(w) for w in obj["waypoints"])
    assert obj["violations"] == []
    if mode == "roof":
        assert all(w["up_m"] == pytest.approx(32.0) for w in obj["waypoints"] if w["photo"])
        assert obj["summary"]["side_overlap"] == pytest.approx(0.6)
        assert obj["summary"]["photo_count"] == sum(w["photo"] for w in obj["waypoints"])
    elif mode == "frontal":
        assert obj["summary"]["standoff_m"] == 9.0 and obj["summary"]["passes"] > 3
    else:
        assert obj["summary"]["rows"] == 2


def test_files_written_and_readable(capsys, demo_site_path, tmp_path):
    out = tmp_path / "m.json"
    qgc, wpl, kml = tmp_path / "m.plan", tmp_path / "m.waypoints", tmp_path / "m.kml"
    code, stdout, err = run(capsys, "plan", "roof", "--site", str(demo_site_path), "-b", "C", "--out", str(out),
                            "--qgc", str(qgc), "--wpl", str(wpl), "--kml", str(kml), "--camera", "phantom4_pro")
    assert code == 0, err
    m = load_mission(out)
    assert m.mode == "roof" and m.buildings == ["C"] and m.camera["name"] == "phantom4_pro"
    assert "feasibility: ok" in stdout and f"{len(m.waypoints)} waypoints" in stdout
    back = read_qgc_plan(qgc, template=m)
    assert all(a.same_as(b) for a, b in zip(mavlink_items(m), mavlink_items(back)))
    assert wpl.read_text().startswith("QGC WPL 110") and kml.read_text().startswith("<?xml")


def test_violations_exit_zero_unless_strict(capsys, demo_site_path, tmp_path):
    args = ["plan", "roof", "--site", str(demo_site_path), "-b", "A", "-b", "B", "--max-alt-m", "20"]
    code, out, err = run(capsys, *args, "--json")
    assert code == 0
    v = json.loads(out)["violations"]
    assert v and {x["code"] for x in v} == {"max_altitude"} and all("over the 20 m limit" in x["message"] for x in v)
    target = tmp_path / "never.json"
    code, out, err = run(capsys, *args, "--strict", "--out", str(target))
    assert code == 2 and "--strict" in err and "max_altitude" not in out
    assert not target.exists() and [p.name for p in tmp_path.iterdir()] == ["demo_site.geojson"]


def test_user_mistakes_one_line_exit_2(capsys, demo_site_path, tmp_path):
    narrow_out = tmp_path / "x.json"
    code, out, err = run(capsys, "plan", "in-between", "--site", str(demo_site_path), "-b", "A", "-b", "B",
                         "--min-clearance-m", "1.5", "--out", str(narrow_out))
    assert code == 2 and "3.00 m" in err and "3.30 m" in err and len(err.strip().splitlines()) == 1
    assert not narrow_out.exists()
    code, out, err = run(capsys, "plan", "roof", "--site", str(demo_site_path), "-b", "Q")
    assert code == 2 and "no building named 'Q'" in err
    code, out, err = run(capsys, "plan", "roof", "--site", str(demo_site_path), "-b", "A", "--set", "bogus=1")
    assert code == 2 and "unknown setting 'bogus'" in err
    code, out, err = run(capsys, "plan", "roof", "--site", str(tmp_path / "missing.geojson"), "-b", "A")
    assert code == 2 and "site file not found" in err
    code, out, err = run(capsys, "plan", "frontal", "--site", str(demo_site_path), "-b", "A", "-b", "B",
                         "--home", "95,80")
    assert code == 2 and "--home" in err


def test_home_option_moves_takeoff(capsys, demo_site_path):
    from uvrsab_gcs.site import load_site

    site = load_site(demo_site_path)
    lat, lon, _ = site.frame.to_wgs84(-40.0, -30.0, 0.0)
    code, out, err = run(capsys, "plan", "frontal", "--site", str(demo_site_path), "-b", "A", "-b", "B",
                         "--home", f"{float(lat)},{float(lon)}", "--json")
    assert code == 0, err
    wps = json.loads(out)["waypoints"]
    # take off at home, cross at the transit height (12 m roof + 5 m), descend onto the plane
    assert (wps[0]["east_m"], wps[0]["north_m"]) == pytest.approx((-40.0, -30.0), abs=0.01)
    assert wps[0]["up_m"] == pytest.approx(17.0) and wps[1]["up_m"] == pytest.approx(17.0)


@pytest.mark.parametrize("mode,options", [
    ("roof", ["--height-above-roof-m", "--front-overlap", "--side-overlap", "--grid-heading-deg", "--preset"]),
    ("frontal", ["--standoff-m", "--passes", "--min-alt-m", "--gimbal-pitch-deg", "--facing"]),
    ("in-between", ["--min-clearance-m", "--yaw-mode", "--fps", "--look-distance-m", "--rows"]),
])
def test_help_lists_mode_options(capsys, mode, options):
    code, out, err = run(capsys, "plan", mode, "--help")
    assert code == 0
    for opt in ["--site", "--building", "--camera", "--out", "--qgc", "--wpl", "--kml", "--json", "--strict",
                "--set"] + options:
        assert opt in out, opt
    from missions.feasibility import VEHICLES

    assert all(name in " ".join(out.split()) for name in VEHICLES)
