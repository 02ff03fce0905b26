"""Snapshot tests of the main screens at 80x24 (pytest-textual-snapshot; no clocks, fixed size).

Update after an intended change with ``pytest tests/test_tui_snapshots.py --snapshot-update``
and look at the SVGs in ``tests/__snapshots__/``.
"""

from __future__ import annotations

import pytest

from uvrsab_gcs.tui import build_app

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


def test_site_screen(snap_compare):
    assert snap_compare(build_app(demo=True, start_screen="site"), terminal_size=(80, 24))


def test_plan_screen_roof(snap_compare):
    async def settle(pilot):
        screen = pilot.app.screen
        for _ in range(200):  # until the plan of the latest edit is on the screen
            await pilot.pause(0.05)
            if screen.shown_generation == screen.generation and pilot.app.session.mission is not None:
                break
        await pilot.pause(0.1)

    assert snap_compare(build_app(demo=True), terminal_size=(80, 24), run_before=settle)


def test_fly_screen_before_connecting(snap_compare):
    async def focus_map(pilot):
        await pilot.pause(0.2)
        pilot.app.screen.set_focus(None)
        await pilot.pause(0.1)

    assert snap_compare(build_app(demo=True, start_screen="fly"), terminal_size=(80, 24), run_before=focus_map)


def test_help_screen(snap_compare):
    assert snap_compare(build_app(demo=True, start_screen="site"), press=["f1"], terminal_size=(80, 24))
