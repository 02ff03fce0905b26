"""Snapshots of the Process and Results screens at 80x24 (pytest-textual-snapshot).

Update after an intended change with ``pytest tests/test_tui_process_snapshots.py --snapshot-update``
and look at the SVGs in ``tests/__snapshots__/``."""

from __future__ import annotations

from pathlib import Path

import pytest

from results_fixtures import FAKE_STAGES, make_dataset
from uvrsab_gcs.tui import build_app

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


def test_process_screen(snap_compare, tmp_path):
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {n: FAKE_STAGES[n] for n in ("distance", "roof_area", "roof_layout")}

    async def stages_found(pilot):  # they are found in a thread
        for _ in range(100):
            await pilot.pause(0.05)
            if getattr(pilot.app.screen, "stages_loaded", False):
                break
        pilot.app.screen.query_one("#proc-video").cursor_blink = False  # it has the focus: a steady cursor
        await pilot.pause(0.1)

    assert snap_compare(app, terminal_size=(80, 24), run_before=stages_found)


def test_results_screen(snap_compare, tmp_path):
    make_dataset(tmp_path / "ds", "roof", ("distance", "roof_area", "roof_layout", "broken"))
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = Path("ds")

    async def settle(pilot):
        await pilot.pause(0.3)

    assert snap_compare(app, terminal_size=(80, 24), run_before=settle)


def test_results_screen_pictures(snap_compare, tmp_path):
    make_dataset(tmp_path / "ds", "roof", ("distance", "roof_area", "roof_layout"))
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = Path("ds")
    assert snap_compare(app, terminal_size=(80, 24), press=["n"])
