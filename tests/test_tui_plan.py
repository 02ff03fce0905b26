"""The Plan screen: live summary and preview, validation as you type, violations blocking
upload, mode tabs, save / load / export; driven with Pilot against the real planner."""

from __future__ import annotations

import json
import zipfile

import pytest

from missions.plan import plan_mission
from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.tui import build_app
from uvrsab_gcs.tui.mapview import MapCanvas
from tui_helpers import focus_field

SIZE = (80, 24)
pytestmark = pytest.mark.slow  # each drives the real planner several times (2-4 s)


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


async def settle(pilot, timeout_s: float = 10.0):
    """Wait until the plan for the latest edit is on the screen."""
    screen = pilot.app.screen
    for _ in range(int(timeout_s / 0.05)):
        await pilot.pause(0.05)
        if screen.shown_generation == screen.generation and not screen._timer:
            await pilot.pause()
            if screen.shown_generation == screen.generation:
                return
    raise AssertionError("the plan did not settle")


async def set_field(pilot, name: str, text: str):
    inp = focus_field(pilot.app.screen, name)
    inp.value = ""
    await pilot.pause()
    for ch in text:
        await pilot.press(ch)
    await settle(pilot)


def summary_text(app) -> str:
    return str(app.screen.query_one("#plan-summary").render())


async def test_roof_plan_summary_matches_the_library(tmp_path):
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        assert type(app.screen).__name__ == "PlanScreen"
        mission = app.session.mission
        ref = plan_mission(app.session.site, "roof", ["A", "B"], load_camera("mavic_mini"), {})
        assert mission.summary["photo_count"] == ref.summary["photo_count"] > 0
        assert len(mission.waypoints) == len(ref.waypoints)
        text = summary_text(app)
        assert f"photos {ref.summary['photo_count']}" in text
        assert f"length {ref.summary['length_m']:.0f} m" in text
        assert f"GSD {ref.summary['gsd_cm_px']:.2f} cm/px" in text
        layers = app.screen.query_one("#plan-map", MapCanvas).layers
        assert len(layers.path) == len(ref.waypoints)
        assert len(layers.photos) == sum(w.photo for w in ref.waypoints)
        assert len(layers.buffers) == 2  # standoff buffers around A and B


async def test_editing_a_parameter_redraws_summary_and_preview():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        before = app.session.mission
        path_before = app.screen.query_one("#plan-map", MapCanvas).layers.path
        await set_field(pilot, "height_above_roof_m", "25")
        after = app.session.mission
        assert after is not before
        assert after.settings["height_above_roof_m"] == 25.0
        # GSD grows in proportion to the distance to the roof (15 m -> 25 m)
        assert after.summary["gsd_cm_px"] / before.summary["gsd_cm_px"] == pytest.approx(25 / 15, rel=1e-6)
        assert after.summary["photo_count"] < before.summary["photo_count"]
        assert f"photos {after.summary['photo_count']}" in summary_text(app)
        assert app.screen.query_one("#plan-map", MapCanvas).layers.path != path_before


async def test_bad_input_is_flagged_as_you_type_and_blocks_upload():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        await set_field(pilot, "front_overlap", "1.2")
        inp = app.screen.field_input("front_overlap")
        assert inp.has_class("-invalid")
        status = str(app.screen.query_one("#plan-status").render())
        assert "front overlap" in status and "[0, 1)" in status
        assert app.session.mission is None
        await set_field(pilot, "front_overlap", "0.75")
        assert not inp.has_class("-invalid")
        assert app.session.mission is not None and app.session.mission.settings["front_overlap"] == 0.75


async def test_infeasible_plan_lists_the_violation_and_blocks_upload():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        await set_field(pilot, "max_alt_m", "20")  # the roof plan flies at 12 + 15 = 27 m
        mission = app.session.mission
        assert mission is not None and any(v["code"] == "max_altitude" for v in mission.violations)
        viol = str(app.screen.query_one("#plan-violations").render())
        assert viol.startswith("upload blocked") and "max_altitude" in viol
        await pilot.press("f4")
        await pilot.pause()
        app.screen.set_focus(None)
        await pilot.press("u")
        await pilot.pause()
        message = app.screen.query_one("#fly-message")
        assert "upload blocked" in str(message.render()) and "max_altitude" in str(message.render())
        assert message.has_class("error")


async def test_mode_tabs_plan_frontal_and_in_between():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        await pilot.press("ctrl+t")
        await settle(pilot)
        assert app.session.mode == "frontal"
        assert app.screen.field_input("standoff_m").value == "8"
        assert app.session.mission.mode == "frontal" and summary_text(app).startswith("Frontal over A+B")
        await pilot.press("ctrl+t")
        await settle(pilot)
        assert app.session.mission.mode == "in-between"
        ref = plan_mission(app.session.site, "in-between", ["A", "B"], load_camera("mavic_mini"), {})
        assert len(app.session.mission.waypoints) == len(ref.waypoints)
        await pilot.press("ctrl+t")
        await settle(pilot)
        assert app.session.mode == "roof"


async def test_save_load_and_export(tmp_path):
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        await set_field(pilot, "side_overlap", "0.6")
        out = app.screen.query_one("#plan-out")
        out.value = str(tmp_path / "roof-ab.json")
        app.screen.set_focus(None)
        await pilot.press("ctrl+s")
        await pilot.pause()
        saved = json.loads((tmp_path / "roof-ab.json").read_text())
        assert saved["mode"] == "roof" and saved["settings"]["side_overlap"] == 0.6
        assert len(saved["waypoints"]) == len(app.session.mission.waypoints)
        await pilot.press("ctrl+e")
        await pilot.pause()
        for suffix in (".plan", ".waypoints", ".kml"):
            assert (tmp_path / f"roof-ab{suffix}").stat().st_size > 0
        qgc = json.loads((tmp_path / "roof-ab.plan").read_text())
        assert qgc["fileType"] == "Plan"
        wpl = (tmp_path / "roof-ab.waypoints").read_text().splitlines()
        assert wpl[0].startswith("QGC WPL 110")
        # the DJI files too: Litchi in parts of at most 99 waypoints, and the WPML KMZ
        parts = sorted(tmp_path.glob("roof-ab*.litchi*.csv"))
        rows = [line for p in parts for line in p.read_text().splitlines()[1:]]
        assert parts and len(rows) == len(app.session.mission.waypoints) + len(parts) - 1
        assert zipfile.ZipFile(tmp_path / "roof-ab.kmz").namelist() == ["wpmz/template.kml", "wpmz/waylines.wpml"]

    app2 = build_app(start_screen="plan")
    async with app2.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app2.screen.load_mission_file(tmp_path / "roof-ab.json")
        await settle(pilot)
        assert app2.session.selected == ["A", "B"] and app2.session.mode == "roof"
        assert app2.screen.field_input("side_overlap").value == "0.6"
        assert len(app2.session.mission.waypoints) == len(saved["waypoints"])


@pytest.mark.parametrize("size,tries", [((100, 30), (0, 8, 24)), ((80, 24), (24,))])
async def test_two_quick_ctrl_t_leave_the_in_between_tab_its_own_values(size, tries):
    """ctrl+t twice within a second (issue 26): the second key comes while the Frontal form is
    being mounted and its fields' Changed messages still bubble. The In-between tab showed the
    Frontal values (photo capture, overlap 0.8/0.7, clearance 3) or the app crashed in Select.
    The keys are posted a few event-loop turns apart, as a fast hand does, to hit that window."""
    import asyncio

    from textual import events

    from uvrsab_gcs.tui import planning

    specs = planning.mode_fields("in-between")
    frontal = {s.name: s.default_text() for s in planning.mode_fields("frontal")}
    differing = [s.name for s in specs if s.name in frontal and frontal[s.name] != s.default_text()]
    assert {"capture", "front_overlap", "side_overlap", "min_clearance_m"} <= set(differing)
    app = build_app(demo=True)
    async with app.run_test(size=size) as pilot:
        await settle(pilot)
        screen = app.screen
        for turns in tries:  # 0 and 8 crashed the app in Select, 16 to 40 showed the Frontal values
            assert app.session.mode == "roof"
            app.post_message(events.Key("ctrl+t", None))
            for _ in range(turns):
                await asyncio.sleep(0)
            app.post_message(events.Key("ctrl+t", None))
            await pilot.pause(0.1)
            await settle(pilot)
            assert app.session.mode == "in-between", turns
            shown = {s.name: str(screen.field_input(s.name).value) for s in specs}
            assert shown == {s.name: s.default_text() for s in specs}, turns
            typed = app.session.settings_text.get("in-between", {})
            assert all(typed[n] != frontal[n] for n in differing if n in typed), turns
            mission = app.session.mission
            assert mission is not None and mission.mode == "in-between" and not mission.violations, turns
            assert "ready to upload" in str(screen.query_one("#plan-violations").render())
            if turns != tries[-1]:
                await pilot.press("ctrl+t")  # back to Roof for the next try
                await settle(pilot)
