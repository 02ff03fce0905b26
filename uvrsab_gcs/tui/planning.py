"""Planning glue for the Plan screen: the planner's settings, one plan call, summary text,
save/load and exports. Every call goes to ``missions`` (the same functions ``uvrsab plan`` uses).
"""

from __future__ import annotations

from pathlib import Path

from missions import dji, export
from missions.model import Mission, Violation, load_mission, save_mission
from missions.plan import plan_mission
from missions.settings import settings_class

from ..camera import CAMERAS, load_camera
from ..errors import UserError
from .forms import FieldSpec, form_fields, format_value

MODE_TITLES = {"roof": "Roof", "frontal": "Frontal", "in-between": "In-between"}
EXPORT_SUFFIXES = {"plan": ".plan", "wpl": ".waypoints", "kml": ".kml", "litchi": ".litchi.csv", "wpml": ".kmz"}


# the fields an operator changes most, shown first (the camera, overlap, standoff,
# clearance, altitudes, speed, frame rate); the rest follow in the planner's order
KEY_FIELDS = ("preset", "capture", "height_above_roof_m", "standoff_m", "facing", "front_overlap",
              "side_overlap", "min_clearance_m", "min_alt_m", "max_alt_m", "speed_m_s", "max_speed_m_s", "fps")


def mode_fields(mode: str) -> list[FieldSpec]:
    """The form fields of ``mode``'s settings dataclass (``missions.plan.settings_class``)."""
    specs = form_fields(settings_class(mode))
    rank = {name: i for i, name in enumerate(KEY_FIELDS)}
    return sorted(specs, key=lambda sp: (rank.get(sp.name, len(rank)), specs.index(sp)))


def buildings_needed(mode: str) -> int:
    """How many buildings a mode plans for: roof one (or more), frontal and in-between a pair."""
    return 1 if mode == "roof" else 2


def plan(site, mode: str, buildings: list[str], camera_name: str, settings: dict):
    """One planning run; ``UserError`` when the input cannot be planned (the reason says why)."""
    if site is None:
        raise UserError("no site open: open one on the Site screen (F2)")
    need = buildings_needed(mode)
    if len(buildings) < need:
        raise UserError(f"{MODE_TITLES[mode]} needs {'a pair of adjacent buildings' if need == 2 else 'a building'}:"
                        " choose on the Site screen (F2)")
    camera = load_camera(camera_name)
    return plan_mission(site, mode, list(buildings), camera, dict(settings))


MISSIONS_FOLDER = "missions"


def default_mission_path(site, mode: str, cwd: Path | None = None) -> Path:
    """Where the Plan screen saves and exports unless told otherwise: a ``missions/`` folder
    beside the site file (for the built-in demo site, in the current folder), named
    ``SITE-MODE.json``; the mission-file field changes it."""
    name = f"{site.name if site else 'mission'}-{mode}.json"
    source = Path(site.source) if site is not None and site.source else None
    base = source.parent if source is not None and source.is_file() else (cwd or Path())
    return base / MISSIONS_FOLDER / name


def camera_choices() -> list[tuple[str, str]]:
    return [(name, name) for name in CAMERAS]


def summary_lines(mission: Mission) -> list[str]:
    """The summary as short lines: photos, length, duration, GSD, battery, clearance."""
    s = mission.summary
    parts = []
    if s is not None:
        parts += [f"photos {s.photo_count}", f"length {s.length_m:.0f} m", f"duration {s.duration_s / 60:.1f} min"]
        if s.gsd_cm_px is not None:
            parts.append(f"GSD {s.gsd_cm_px:.2f} cm/px")
        parts.append(f"battery {s.battery_pct_used:.0f} %")
        if s.min_clearance_m is not None:
            parts.append(f"clearance {s.min_clearance_m:.1f} m")
    wps = len(mission.waypoints)
    head = f"{MODE_TITLES.get(mission.mode, mission.mode)} over {'+'.join(mission.buildings)}: {wps} waypoints"
    return [head] + ([", ".join(parts)] if parts else [])


def violation_text(v: Violation) -> str:
    """One violation as a line: its code and message."""
    return f"{v.code}: {v.message}" if v.code and v.code not in v.message else v.message


def upload_block_reason(mission: Mission | None, problem: str | None = None) -> str | None:
    """Why ``mission`` must not be uploaded, or ``None`` when it may be; ``problem`` is why the
    Plan screen has no mission (an invalid field, the planner's reason), said instead of "none"."""
    if mission is None:
        if problem:
            return f"{problem} (fix it on the Plan screen, F3)"
        return "no mission planned yet (plan one on the Plan screen, F3)"
    if mission.violations:
        return "infeasible: " + "; ".join(violation_text(v) for v in mission.violations)
    if not mission.waypoints:
        return "the mission has no waypoints"
    return None


def save(mission: Mission, path: str | Path) -> Path:
    """Write ``mission.json`` (``missions.model.save_mission``)."""
    path = Path(path).expanduser()
    if path.is_dir():
        raise UserError("is a folder: give a file name such as mission.json", path)
    save_mission(mission, path)
    return path


def load(path: str | Path):
    """Read a mission file (``missions.model.load_mission``)."""
    return load_mission(Path(path).expanduser())


def export_all(mission, site, base: str | Path) -> list[Path]:
    """QGC ``.plan``, WPL ``.waypoints`` and ``.kml`` next to ``base`` (its suffix replaced),
    written by ``missions.export`` (what ``uvrsab plan --qgc/--wpl/--kml`` write), and for a plan
    without violations the DJI files (``.litchi.csv``, in parts past 99 waypoints, and ``.kmz``)."""
    base = Path(base).expanduser()
    if base.is_dir():
        raise UserError("is a folder: give a file name such as mission.json", base)
    paths = [export.write_qgc_plan(mission, base.with_suffix(EXPORT_SUFFIXES["plan"])),
             export.write_wpl(mission, base.with_suffix(EXPORT_SUFFIXES["wpl"])),
             export.write_kml(mission, site, base.with_suffix(EXPORT_SUFFIXES["kml"]))]
    if not mission.violations:  # the DJI files are the last check before a DJI flight: feasible plans only
        paths += dji.write_litchi(mission, base.with_suffix(EXPORT_SUFFIXES["litchi"]))
        paths.append(dji.write_wpml(mission, base.with_suffix(EXPORT_SUFFIXES["wpml"])))
    return paths


def buffer_for(mode: str, settings: dict) -> float | None:
    """The distance the map draws around the chosen footprints: the frontal standoff, else the
    smallest allowed clearance (both fields of every mode's settings that has them)."""
    for key in ("standoff_m", "min_clearance_m"):
        if isinstance(settings.get(key), (int, float)) and settings[key] > 0:
            return float(settings[key])
    return None


def format_setting(value) -> str:
    return format_value(value)
