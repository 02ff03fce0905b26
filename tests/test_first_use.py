"""The mistakes a new user makes (issue 18, plan/site/settings/ingest side): each one made, and the
answer asserted: a log from another city, sites that would load wrong, stage-setting mistakes,
a photo folder without GPS, the built-in demo site by name, the subtitle beside the video."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from simlogs.demo_site import demo_site
from test_ingest_helpers import make_pan_video, write_tlog
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.site import load_site, site_from_geojson


def uvrsab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "uvrsab_gcs.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


def errors(res) -> list[str]:
    return [ln for ln in res.stderr.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def demo_mission(tmp_path_factory):
    """A roof mission planned on the demo site (India), saved as mission.json."""
    from missions.model import save_mission
    from missions.plan import plan_mission

    d = tmp_path_factory.mktemp("first_use")
    mission = plan_mission(demo_site(), "roof", ["A"], "mavic_mini", {"height_above_roof_m": 20})
    save_mission(mission, d / "mission.json")
    video = make_pan_video(d / "clip.mp4", 0.0, duration_s=3.0, fps=10.0)
    return {"mission": d / "mission.json", "video": video, "dir": d}


# --- ingest: the flight must match the world ---------------------------------------------------------


@pytest.mark.slow
def test_ingest_refuses_a_log_from_another_city(demo_mission, shared_data, tmp_path):
    """The PX4 sample log (Zurich) against a mission planned near Kanpur: exit 2, one line with the
    distance; --force ingests it anyway."""
    ulg = shared_data / "telemetry" / "px4" / "sample_px4_events.ulg"
    out = tmp_path / "ds"
    res = uvrsab("ingest", "--video", demo_mission["video"], "--log", ulg, "--mission", demo_mission["mission"],
                 "--offset-s", "0", "--out", out)
    assert res.returncode == 2, res.stderr
    err = errors(res)
    assert len(err) == 1 and "km from the mission's site" in err[0] and "--force" in err[0], err
    km = float(err[0].split("positions are ")[1].split(" km")[0].replace(",", ""))
    assert 5000 < km < 7000  # Zurich to Kanpur: about 6,000 km
    assert not out.exists() and not list(tmp_path.glob(".ds.tmp-*"))
    forced = uvrsab("ingest", "--video", demo_mission["video"], "--log", ulg, "--mission", demo_mission["mission"],
                    "--offset-s", "0", "--out", out, "--force")
    # forced, the check no longer stops it: whatever happens next is not the distance refusal
    assert "km from the mission's site" not in forced.stderr
    wide = uvrsab("ingest", "--video", demo_mission["video"], "--log", ulg, "--mission", demo_mission["mission"],
                  "--offset-s", "0", "--out", out, "--max-log-distance-m", "10000000")
    assert "km from the mission's site" not in wide.stderr  # the limit is a setting


@pytest.mark.slow
def test_ingest_accepts_a_log_flown_over_the_site(demo_mission, tmp_path):
    """The helpers' .tlog is flown at the demo site's origin: no refusal, a dataset."""
    tlog = write_tlog(tmp_path / "flight.tlog", duration_s=10.0)
    res = uvrsab("ingest", "--video", demo_mission["video"], "--log", tlog, "--mission", demo_mission["mission"],
                 "--offset-s", "0", "--fps", "1", "--out", tmp_path / "ds")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "ds" / "poses.json").is_file()


def test_log_distance_from_site(demo_mission):
    from uvrsab_gcs.ingest import Capture, check_log_near_site, log_distance_from_site_m
    from uvrsab_gcs.telemetry import TelemetryTable

    site = demo_site()
    # fixes 2 km north of the site's origin, then 300 m north of it
    lat_far, lon0, _ = site.frame.to_wgs84(0.0, 2000.0, 0.0)
    lat_near, _, _ = site.frame.to_wgs84(0.0, 300.0, 0.0)
    radius_m = max(math.hypot(*c) for b in site.buildings.values() for c in b.footprint_enu.exterior.coords)
    far = TelemetryTable(t_s=np.array([0.0, 1.0]), columns={"lat": np.array([lat_far] * 2),
                                                              "lon": np.array([lon0] * 2)}, format="csv")
    assert log_distance_from_site_m(far, site) == pytest.approx(2000.0 - radius_m, abs=1.0)
    with pytest.raises(UserError, match=r"1,\d\d\d m from site 'demo'"):
        check_log_near_site(far, Capture(mode="roof", site=site))
    check_log_near_site(far, Capture(mode="roof", site=site), force=True)
    near = TelemetryTable(t_s=np.array([0.0, 1.0]), columns={"lat": np.array([lat_far, lat_near]),
                                                               "lon": np.array([lon0] * 2)}, format="csv")
    check_log_near_site(near, Capture(mode="roof", site=site))  # one fix near the site is enough


def test_subtitle_found_beside_the_video(tmp_path):
    from uvrsab_gcs.ingest import subtitle_beside

    video = tmp_path / "video.mp4"
    video.write_bytes(b"")
    log = tmp_path / "flight.tlog"
    assert subtitle_beside(video, log) is None
    (tmp_path / "flight.SRT").write_text("1\n")
    assert subtitle_beside(video, log) == tmp_path / "flight.SRT"  # what `uvrsab sim flight` writes
    assert subtitle_beside(video, tmp_path / "flight.SRT") is None  # the log itself is not its own clock
    (tmp_path / "video.SRT").write_text("1\n")
    assert subtitle_beside(video, log) == tmp_path / "video.SRT"  # the video's own name first


# --- sites that would load wrong --------------------------------------------------------------------


FRAME = LocalFrame(26.5123, 80.2329, 0.0)


def _rect(cx_m: float, w_m: float, h_m: float, turn_deg: float) -> list[list[float]]:
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    ring = []
    for x, y in [(-w_m / 2, -h_m / 2), (w_m / 2, -h_m / 2), (w_m / 2, h_m / 2), (-w_m / 2, h_m / 2)]:
        lat, lon, _ = FRAME.to_wgs84(cx_m + c * x - s * y, s * x + c * y, 0.0)
        ring.append([float(lon), float(lat)])
    return ring + [ring[0]]


def _site(geometry_type: str = "Polygon", swap: bool = False) -> dict:
    feats = []
    for name, cx in (("A", -15.0), ("B", 15.0)):
        ring = [[p[1], p[0]] for p in _rect(cx, 20, 16, 30)] if swap else _rect(cx, 20, 16, 30)
        feats.append({"type": "Feature", "properties": {"name": name, "height_m": 10.0},
                      "geometry": {"type": geometry_type if name == "B" else "Polygon", "coordinates": [ring]}})
    return {"type": "FeatureCollection", "features": feats}


def test_misspelt_geometry_type_is_an_error_naming_the_feature(tmp_path):
    path = tmp_path / "site.geojson"
    path.write_text(json.dumps(_site("Polygn")))
    with pytest.raises(UserError) as exc:
        load_site(path)
    msg = str(exc.value)
    assert "feature 1" in msg and "'B'" in msg and "'Polygn'" in msg and str(path) in msg
    res = uvrsab("plan", "roof", "--site", path, "-b", "A")
    assert res.returncode == 2 and len(errors(res)) == 1 and "'Polygn'" in res.stderr


def test_multipart_multipolygon_is_an_error():
    gj = _site()
    ring = gj["features"][1]["geometry"]["coordinates"]
    gj["features"][1]["geometry"] = {"type": "MultiPolygon", "coordinates": [ring, ring]}
    with pytest.raises(UserError, match="feature 1 \\('B'\\): a MultiPolygon of 2 parts"):
        site_from_geojson(gj)


def test_points_and_trees_are_still_not_buildings():
    from simlogs.demo_site import demo_site_geojson

    gj = demo_site_geojson()
    assert any(f["geometry"]["type"] == "Point" for f in gj["features"])
    site = site_from_geojson(gj)
    assert list(site.buildings) == ["A", "B", "C"] and site.warnings == ()


def test_swapped_latitude_and_longitude_warns(tmp_path):
    given = site_from_geojson(_site())
    assert given.warnings == ()
    assert [round(b.roof_area_m2) for b in given.buildings.values()] == [320, 320]
    swapped = site_from_geojson(_site(swap=True))
    assert len(swapped.warnings) == 1 and "swapped" in swapped.warnings[0]
    assert all(b.roof_area_m2 < 100 for b in swapped.buildings.values())  # what the user would have planned on
    path = tmp_path / "swapped.geojson"
    path.write_text(json.dumps(_site(swap=True)))
    res = uvrsab("plan", "roof", "--site", path, "-b", "A")
    assert "warning" in res.stderr and "swapped" in res.stderr


def test_axis_aligned_rectangles_do_not_warn():
    """Swapping maps an axis-aligned rectangle to a rectangle: nothing to tell, no warning."""
    from simlogs.demo_site import demo_site_geojson

    gj = demo_site_geojson()
    for f in gj["features"]:
        if f["geometry"]["type"] == "Polygon":
            f["geometry"]["coordinates"] = [[[p[1], p[0]] for p in f["geometry"]["coordinates"][0]]]
    assert site_from_geojson(gj).warnings == ()


# --- exit codes and messages ------------------------------------------------------------------------


@pytest.mark.slow
def test_plan_site_demo_is_the_built_in_site(tmp_path):
    res = uvrsab("plan", "roof", "--site", "demo", "-b", "A", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["mode"] == "roof"
    (tmp_path / "demo").write_text("{}")  # a file of that name is the user's: it is read
    res = uvrsab("plan", "roof", "--site", "demo", "-b", "A", cwd=tmp_path)
    assert res.returncode == 2 and "not GeoJSON" in res.stderr


@pytest.fixture
def empty_dataset(tmp_path):
    from uvrsab_gcs.dataset import FlightDataset

    FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    return tmp_path / "ds"


@pytest.mark.parametrize("setting, words", [
    ("vegetation.nosuch=1", "has no setting nosuch"),
    ("vegetation.exgr_threshold=abc", "'abc' is not a number"),
    ("vegetation.model_path=missing.onnx", "file not found: missing.onnx"),
    ("nosuchstage.x=1", "unknown stage nosuchstage"),
])
def test_stage_setting_mistakes_exit_2_once(empty_dataset, setting, words, capsys, monkeypatch):
    from uvrsab_gcs.cli import main

    monkeypatch.chdir(empty_dataset.parent)
    code = main(["analyze", str(empty_dataset), "--set", setting])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(err) == 1 and words in err[0], err
    assert not (empty_dataset / "results.json").exists()  # nothing ran


def test_telemetry_on_photos_without_gps_exits_2(tmp_path):
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"img_{k}.jpg"), np.full((16, 16, 3), 128, np.uint8))
    res = uvrsab("telemetry", tmp_path)
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    err = errors(res)
    assert len(err) == 1 and "GPS" in err[0] and str(tmp_path) in err[0]


# --- one settings converter -------------------------------------------------------------------------


def test_same_mistake_same_words_in_planner_stages_and_forms():
    from missions.settings import RoofSettings, coerce_settings
    from uvrsab_gcs.stages import make_settings
    from uvrsab_gcs.tui.forms import form_fields, parse_value

    spec = {f.name: f for f in form_fields(RoofSettings)}
    for text in ("abc", "-0.", "1.2", "-0.1"):
        with pytest.raises(ValueError) as form_err:
            parse_value(spec["front_overlap"], text)
        with pytest.raises(UserError) as plan_err:
            coerce_settings("roof", {"front_overlap": text})
        with pytest.raises(UserError) as stage_err:
            make_settings(RoofSettings, {"front_overlap": text}, "roof")
        why = str(form_err.value)
        assert str(plan_err.value) == f"setting front_overlap (roof): {why}"
        assert str(stage_err.value) == f"setting roof.front_overlap: {why}"
        assert "overlap" not in why  # the label says it once: "front overlap must be a fraction ..."
    assert "[0, 1)" in str(form_err.value)
    assert parse_value(spec["front_overlap"], "0") == 0.0
    assert parse_value(spec["capture"], "VIDEO") == "video"
    assert coerce_settings("roof", {"capture": "VIDEO"}).capture == "video"
