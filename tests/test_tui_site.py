"""The Site screen, help screen and command palette, driven with Textual's Pilot."""

from __future__ import annotations

import json

import pytest

from simlogs.demo_site import write_demo_site
from tui_helpers import load_site_file
from uvrsab_gcs.tui import build_app
from uvrsab_gcs.tui.mapview import MapCanvas

SIZE = (80, 24)


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))


@pytest.fixture
def demo_file(tmp_path):
    return write_demo_site(tmp_path / "demo.geojson")


async def _type(pilot, text: str) -> None:
    for ch in text:
        await pilot.press(ch)


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
async def test_open_site_by_path_lists_buildings_and_selects_the_pair(demo_file):
    app = build_app(start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        status = app.screen.query_one("#site-status")
        assert "no site open" in str(status.render())
        app.screen.query_one("#site-path").focus()
        await _type(pilot, str(demo_file))
        await pilot.press("enter")
        await pilot.pause()
        table = app.screen.query_one("#buildings")
        assert table.row_count == 3
        assert [table.get_row_at(i)[1:3] for i in range(3)] == [["A", "12"], ["B", "9"], ["C", "10"]]
        assert app.session.selected == ["A", "B"]
        assert "facing gap 3.00 m" in str(status.render())
        layers = app.screen.query_one("#site-map", MapCanvas).layers
        assert [n for n, _ in layers.footprints] == ["A", "B", "C"]
        assert layers.selected == ("A", "B")


async def test_choosing_buildings_with_the_keyboard(demo_file):
    app = build_app(site_path=demo_file, start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        table = app.screen.query_one("#buildings")
        table.focus()
        await pilot.press("down", "down", "enter")  # C joins; A (the oldest) drops out
        await pilot.pause()
        assert app.session.selected == ["B", "C"]
        await pilot.press("space")  # C again: unselected
        await pilot.pause()
        assert app.session.selected == ["B"]
        assert table.get_row_at(1)[0] == "●" and table.get_row_at(2)[0] == " "


async def test_bad_site_file_shows_the_reason_and_keeps_the_old_site(tmp_path, demo_file):
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "X"},
         "geometry": {"type": "Polygon", "coordinates": [[[80.0, 26.0], [80.001, 26.0], [80.001, 26.001]]]}}]}))
    app = build_app(site_path=demo_file, start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        status, text = await load_site_file(pilot, bad)
        assert "missing property height_m" in text and "bad.geojson" in text
        assert status.has_class("error")
        assert list(app.session.site.buildings) == ["A", "B", "C"]
        app.screen.load(tmp_path / "nope.kml")
        await pilot.pause()
        assert "site file not found" in str(status.render())


async def test_file_picker_opens_a_typed_path(demo_file):
    app = build_app(start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.screen.query_one("#buildings").focus()
        await pilot.press("o")
        await pilot.pause()
        picker_input = app.screen.query_one("#picker-path")
        picker_input.value = str(demo_file)
        picker_input.focus()
        await pilot.press("enter")
        await pilot.pause()
        assert app.session.site is not None and list(app.session.site.buildings) == ["A", "B", "C"]
        assert app.screen.query_one("#buildings").row_count == 3


async def test_help_screen_and_command_palette(demo_file):
    app = build_app(site_path=demo_file, start_screen="site")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("f1")
        await pilot.pause()
        assert type(app.screen).__name__ == "HelpScreen"
        await pilot.press("escape")
        await pilot.pause()
        assert type(app.screen).__name__ == "SiteScreen"
        await pilot.press("ctrl+p")
        await pilot.pause()
        await _type(pilot, "Fly screen")
        await pilot.pause(0.3)
        await pilot.press("enter")
        await pilot.pause(0.3)
        assert type(app.screen).__name__ == "FlyScreen"
        await pilot.press("f2")
        await pilot.pause()
        assert type(app.screen).__name__ == "SiteScreen"


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
async def test_the_mouse_works_too(demo_file):
    app = build_app(site_path=demo_file)  # opens on the Plan screen
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        await pilot.click("#mode-in-between")
        await pilot.pause(0.3)
        assert app.session.mode == "in-between"
        await pilot.press("f2")
        await pilot.pause()
        await pilot.click("#buildings", offset=(8, 3))  # the row of C (header, A, B, C): highlight
        await pilot.pause()
        assert app.session.selected == ["A", "B"]
        await pilot.click("#buildings", offset=(8, 3))  # a click on the highlighted row selects it
        await pilot.pause()
        assert app.session.selected == ["B", "C"]


def test_cli_bad_site_is_one_line_and_status_2(tmp_path, capsys):
    from uvrsab_gcs.cli import main

    assert main(["tui", "--site", str(tmp_path / "missing.geojson")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "site file not found" in err[0] and "missing.geojson" in err[0]


@pytest.mark.parametrize("screen", ["site", "plan", "fly", "process", "results"])
async def test_screen_keys_and_footer_fit_80_columns(screen):
    """F1 to F6 on the top line of every screen, the current one marked; the screen's own keys
    in the footer, all inside 80 columns; a click on a screen key switches to it."""
    from textual.widgets import Footer

    from uvrsab_gcs.tui.widgets import ScreenBar

    app = build_app(start_screen=screen)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        bar = app.screen.query_one(ScreenBar)
        line = bar.line()
        assert line.plain.startswith(" F1 Help  F2 Site  F3 Plan  F4 Fly  F5 Process  F6 Results")
        assert len(line.plain) <= SIZE[0]
        marked = [line.plain[s.start:s.end].strip() for s in line.spans if getattr(s.style, "reverse", False)]
        assert screen.capitalize() in marked
        items = [c for c in app.screen.query_one(Footer).children if getattr(c, "description", "")]
        assert items and all(c.region.right <= SIZE[0] for c in items), \
            [(c.description, c.region.right) for c in items]
        assert not {"Site", "Plan", "Fly", "Process", "Results"} & {c.description for c in items}
        target = "results" if screen != "results" else "site"
        x = line.plain.index({"results": "F6", "site": "F2"}[target]) + 1
        await pilot.click(ScreenBar, offset=(x, 0))
        await pilot.pause()
        assert app.current_mode == target
