"""Shared fixtures: the real-data folder beside the project, small generated sites."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture(scope="module")
def demo():
    """The demo site as a ``Site`` (once per test module)."""
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.site import site_from_geojson

    return site_from_geojson(demo_site_geojson())


@pytest.fixture
def demo_site_path(tmp_path) -> Path:
    from simlogs.demo_site import write_demo_site

    return write_demo_site(tmp_path / "demo_site.geojson")


def write_geojson(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path
