"""The planner gives the camera its photo interval and flags a plan that asks for photos faster
than the camera takes them (issue 26: --front-overlap 0.999 planned 105 photos a second with no
violation); ``uvrsab plan`` lists every file it wrote."""

from __future__ import annotations

import json

import pytest

from missions.feasibility import photo_intervals_s
from missions.plan import plan_mission
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.cli import main
from simlogs.demo_site import demo_site

CAM = CAMERAS["mavic_mini"]


@pytest.fixture(scope="module")
def demo():
    return demo_site()


def test_an_overlap_too_high_for_the_camera_is_a_violation(demo):
    m = plan_mission(demo, "roof", ["A"], CAM, {"front_overlap": 0.99})
    bad = [v for v in m.violations if v.code == "photo_interval"]
    assert len(bad) == 1
    v = bad[0]
    shortest = min(dt for _, dt in photo_intervals_s(m))
    assert v.limit == CAM.min_photo_interval_s and v.value == pytest.approx(shortest, abs=1e-3)
    assert shortest < CAM.min_photo_interval_s and "photos a second" in v.message


def test_a_users_speed_too_fast_for_the_camera_is_a_violation(demo):
    m = plan_mission(demo, "roof", ["A"], CAM, {"speed_m_s": 5.0, "trigger": "distance"})
    v = [v for v in m.violations if v.code == "photo_interval"]
    assert v and v[0].value == pytest.approx(m.summary.trigger_distance_m / 5.0, rel=1e-3)


@pytest.mark.parametrize("mode,names,settings", [
    ("roof", ["A"], {}),
    ("roof", ["A"], {"trigger": "distance"}),
    ("frontal", ["A", "B"], {}),
    ("frontal", ["A", "B"], {"passes": "columns", "standoff_m": 9.0}),
    ("in-between", ["A", "B"], {"capture": "photo"}),
])
def test_default_photo_plans_leave_the_camera_its_interval(demo, mode, names, settings):
    m = plan_mission(demo, mode, names, CAM, settings)
    gaps = [dt for _, dt in photo_intervals_s(m)]
    assert gaps and min(gaps) >= CAM.min_photo_interval_s - 1e-6
    assert not [v for v in m.violations if v.code == "photo_interval"]


def test_plan_lists_every_file_it_wrote(tmp_path, capsys):
    paths = {opt: tmp_path / name for opt, name in (("--out", "mission.json"), ("--qgc", "m.plan"),
                                                    ("--wpl", "m.waypoints"), ("--kml", "m.kml"),
                                                    ("--litchi", "litchi.csv"), ("--wpml", "m.kmz"))}
    args = ["plan", "roof", "--site", "demo", "--building", "A"] + [str(x) for kv in paths.items() for x in kv]
    assert main(args) == 0
    out = capsys.readouterr().out
    wrote = [line for line in out.splitlines() if line.startswith("wrote ")]
    assert len(wrote) == len(paths)
    for p in paths.values():
        assert p.is_file() and any(line.endswith(f": {p}") for line in wrote), p
    # with --json stdout stays one JSON object and the list goes to stderr
    assert main(args + ["--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert sum(line.startswith("wrote ") for line in err.splitlines()) == len(paths)
