"""The TUI's plan side as a new user meets it (issue 18): upload says which field is invalid, focus
is plainly visible, errors keep their reason at 80x24, keystrokes after clearing a field are kept,
``-0.`` is no overlap, exports land in a ``missions/`` folder with their path shown, Help says how
to close it."""

from __future__ import annotations

import json
import textwrap

import pytest

from test_tui_plan import _config_dir, settle  # noqa: F401  (the fixture and the wait, shared)
from uvrsab_gcs.tui import build_app
from uvrsab_gcs.tui.widgets import summarise_error
from tui_helpers import focus_field, load_site_file, text

SIZE = (80, 24)
pytestmark = pytest.mark.slow  # each drives the real planner (2-4 s)


async def test_upload_names_the_invalid_field():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        inp = focus_field(app.screen, "side_overlap")
        inp.value = "-0."
        await settle(pilot)
        assert inp.has_class("-invalid") and app.session.mission is None
        status = text(app.screen, "#plan-status")
        assert "side overlap must be a fraction" in status and "overlap overlap" not in status
        await pilot.press("f4")
        await pilot.pause()
        app.screen.set_focus(None)
        await pilot.press("u")
        await pilot.pause()
        message = text(app.screen, "#fly-message")
        assert "side overlap" in message and "no mission planned yet" not in message, message
        assert "F3" in message


async def test_keystrokes_after_clearing_with_backspace_are_kept():
    """Clear a field with backspace (each one re-validates and re-plans), then type at once."""
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        inp = focus_field(app.screen, "height_above_roof_m")
        inp.cursor_position = len(inp.value)
        for _ in range(len(inp.value)):
            await pilot.press("backspace")
        await pilot.pause(0.3)  # the empty field's validation has run
        for ch in "17.5":
            await pilot.press(ch)
        await settle(pilot)
        assert inp.value == "17.5"
        assert app.session.settings_text["roof"]["height_above_roof_m"] == "17.5"
        assert app.session.mission is not None and app.session.mission.settings["height_above_roof_m"] == 17.5


async def test_focused_field_is_plainly_visible():
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        a, b = app.screen.field_input("front_overlap"), app.screen.field_input("side_overlap")
        a.focus()
        await pilot.pause()
        focused, other = a.styles.background, b.styles.background
        assert focused != other
        # not one grey step: the colours differ by a good part of the range in some channel
        assert max(abs(x - y) for x, y in zip(focused.rgb, other.rgb)) > 60
        assert a.styles.text_style.bold and not b.styles.text_style.bold


async def test_save_and_export_go_to_a_missions_folder_beside_the_site(tmp_path):
    from simlogs.demo_site import write_demo_site

    site_dir = tmp_path / "survey"
    site_dir.mkdir()
    site = write_demo_site(site_dir / "campus.geojson")
    app = build_app(site_path=site, start_screen="plan")
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        out = app.screen.query_one("#plan-out").value
        assert out == str(site_dir / "missions" / "campus-roof.json")
        app.screen.set_focus(None)
        await pilot.press("ctrl+s")
        await pilot.pause()
        saved = site_dir / "missions" / "campus-roof.json"
        assert json.loads(saved.read_text())["mode"] == "roof"
        assert str(saved) in text(app.screen, "#plan-status")
        await pilot.press("ctrl+e")
        await pilot.pause()
        for suffix in (".plan", ".waypoints", ".kml"):
            assert (site_dir / "missions" / f"campus-roof{suffix}").is_file()
        assert str(site_dir / "missions") in text(app.screen, "#plan-status")
    assert not list(tmp_path.glob("*.json"))  # nothing in the current folder


async def test_demo_site_missions_go_to_a_missions_folder(tmp_path):
    app = build_app(demo=True)
    async with app.run_test(size=SIZE) as pilot:
        await settle(pilot)
        assert app.screen.query_one("#plan-out").value == "missions/demo-roof.json"


async def test_bad_site_error_keeps_its_reason_at_80x24(tmp_path):
    deep = tmp_path / "a-rather-long-folder-name" / "and-another-one-below-it" / "and-a-third"
    deep.mkdir(parents=True)
    bad = deep / "site.geojson"
    bad.write_text('{"type": "FeatureCollection", "features": [ {"type": "Feature",, } ]}')
    app = build_app(demo=True, start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        status, shown = await load_site_file(pilot, bad)
        assert "invalid JSON" in shown and "line 1 column" in shown and "a-rather-long-folder" not in shown
        # the whole message fits: wrapped at the widget's width it needs no more lines than it has
        assert 0 < len(textwrap.wrap(shown, status.size.width)) <= status.size.height


def test_summarise_error_cuts_the_folder_not_the_reason():
    assert summarise_error("/x/y/z/site.geojson: not GeoJSON (invalid JSON: x)") == "site.geojson: not GeoJSON (invalid JSON: x)"
    assert summarise_error("no site open: press o") == "no site open: press o"
    assert summarise_error("setting front_overlap (roof): must be below 1") == "setting front_overlap (roof): must be below 1"


async def test_help_says_how_to_close_it():
    app = build_app(demo=True, start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f1")
        await pilot.pause(0.3)
        from uvrsab_gcs.tui.screens.help import HELP_TEXT

        first = HELP_TEXT.split("\n\n")[1]
        assert "Close" in first and "escape" in first
        assert type(app.screen).__name__ == "HelpScreen"
        await pilot.press("escape")
        await pilot.pause()
        assert type(app.screen).__name__ != "HelpScreen"
