"""The ground station's working state and the plain functions the screens call.

Screens stay thin: they read and change a ``Session`` through these functions, which call the
same library functions as the CLI (``load_site``, ``facing_facades``, ``load_camera``, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..camera import DEFAULT_CAMERA
from ..errors import UserError
from ..site import Site, facing_facades

SITE_SUFFIXES = (".geojson", ".json", ".kml")


@dataclass
class Session:
    """What the operator has chosen so far; shared by the Site, Plan and Fly screens."""

    site: Site | None = None
    selected: list[str] = field(default_factory=list)
    mode: str = "roof"
    camera_name: str = DEFAULT_CAMERA
    settings_text: dict[str, dict[str, str]] = field(default_factory=dict)  # mode -> field -> typed text
    mission: object | None = None  # missions.model.Mission of the last good plan
    plan_problem: str | None = None  # why there is no plan: the invalid field or the planner's reason
    mission_path: Path | None = None
    url: str | None = None
    sim_url: str | None = None  # where the built-in simulated vehicle listens (``--sim``)
    dataset_dir: Path | None = None  # the flight dataset processed last (Process -> Results)


def open_site(path: str | Path) -> Site:
    """Read a site file (GeoJSON or KML), or ``demo``: the built-in demo site; ``UserError`` with
    the reason when it cannot be used."""
    from simlogs.demo_site import load_site_or_demo

    return load_site_or_demo(Path(path).expanduser())


def demo_site() -> Site:
    """The built-in demo site (pair A/B with a 3 m gap, U-shaped C)."""
    from simlogs.demo_site import demo_site as built_in

    return built_in()


def building_rows(site: Site) -> list[tuple[str, float, str, float]]:
    """(name, height_m, roof, roof_area_m2) for each building, in the file's order."""
    return [(b.name, b.height_m, b.roof, b.roof_area_m2) for b in site.buildings.values()]


def pair_gap_m(site: Site, a: str, b: str) -> float | None:
    """Mean gap between the facing facades of ``a`` and ``b``; ``None`` when they do not face."""
    try:
        return facing_facades(site.building(a), site.building(b)).gap_m
    except UserError:
        return None


def default_selection(site: Site) -> list[str]:
    """The adjacent pair with the smallest facing gap, else the first building."""
    names = list(site.buildings)
    best: tuple[float, list[str]] | None = None
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            gap = pair_gap_m(site, a, b)
            if gap is not None and (best is None or gap < best[0]):
                best = (gap, [a, b])
    if best is not None:
        return best[1]
    return names[:1]


def toggle_selection(selected: list[str], name: str, limit: int = 2) -> list[str]:
    """Select or unselect ``name``; with ``limit`` chosen already the oldest choice drops out."""
    if name in selected:
        return [n for n in selected if n != name]
    out = list(selected) + [name]
    return out[-limit:]


def selection_summary(site: Site, selected: list[str]) -> str:
    """One line describing the choice: which buildings, and the gap when a pair faces."""
    if not selected:
        return "no building selected (space or enter on a row selects it)"
    parts = []
    for n in selected:
        b = site.buildings[n]
        parts.append(f"{n} ({b.height_m:g} m, {b.roof_area_m2:.0f} m²)")
    text = "selected: " + " + ".join(parts)
    if len(selected) == 2:
        gap = pair_gap_m(site, *selected)
        text += f"; facing gap {gap:.2f} m" if gap is not None else "; these two do not face each other"
    return text


def list_site_files(folder: str | Path) -> list[Path]:
    """Site files (by suffix) directly inside ``folder``, sorted by name."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SITE_SUFFIXES)
