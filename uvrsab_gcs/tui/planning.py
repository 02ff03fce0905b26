"""Planning glue for the Plan screen: the planner's settings, one plan call, summary text,
save/load and exports. Every call goes to ``missions`` (the same functions ``uvrsab plan`` uses).
"""

from __future__ import annotations

from pathlib import Path

from ..camera import CAMERAS, load_camera
from ..errors import UserError
from .forms import FieldSpec, form_fields

MODE_TITLES = {"roof": "Roof", "frontal": "Frontal", "in-between": "In-between"}
EXPORT_SUFFIXES = {"plan": ".plan", "wpl": ".waypoints", "kml": ".kml"}


def _plan_module():
    try:
        from missions import plan
    except ImportError as exc:  # the planner is another part of the project
        raise UserError(f"the mission planner is not available ({exc})") from None
    return plan


# the fields an operator changes most, shown first (the camera, overlap, standoff,
# clearance, altitudes, speed, frame rate); the rest follow in the planner's order
KEY_FIELDS = ("preset", "capture", "height_above_roof_m", "standoff_m", "facing", "front_overlap",
              "side_overlap", "min_clearance_m", "min_alt_m", "max_alt_m", "speed_m_s", "max_speed_m_s", "fps")


def mode_fields(mode: str) -> list[FieldSpec]:
    """The form fields of ``mode``'s settings dataclass (``missions.plan.settings_class``)."""
    specs = form_fields(_plan_module().settings_class(mode))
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
    return _plan_module().plan_mission(site, mode, list(buildings), camera, dict(settings))


def camera_choices() -> list[tuple[str, str]]:
    return [(name, name) for name in CAMERAS]


def _num(summary: dict, *keys):
    for k in keys:
        if k in summary and summary[k] is not None:
            return summary[k]
    return None


def summary_lines(mission) -> list[str]:
    """The summary as short lines: photos, length, duration, GSD, battery (whatever it has)."""
    s = mission.summary or {}
    parts = []
    photos = _num(s, "photo_count", "photos")
    if photos is not None:
        parts.append(f"photos {photos}")
    length = _num(s, "length_m", "path_length_m")
    if length is not None:
        parts.append(f"length {length:.0f} m")
    dur = _num(s, "duration_s", "flight_time_s")
    if dur is not None:
        parts.append(f"duration {dur / 60:.1f} min")
    gsd = _num(s, "gsd_cm", "gsd_cm_px")
    if gsd is None and _num(s, "gsd_m", "gsd_m_px") is not None:
        gsd = 100 * _num(s, "gsd_m", "gsd_m_px")
    if gsd is not None:
        parts.append(f"GSD {gsd:.2f} cm/px")
    batt = _num(s, "battery_pct_used", "battery_pct")
    if batt is not None:
        parts.append(f"battery {batt:.0f} %")
    clear = _num(s, "min_clearance_m")
    if clear is not None:
        parts.append(f"clearance {clear:.1f} m")
    wps = len(mission.waypoints)
    head = f"{MODE_TITLES.get(mission.mode, mission.mode)} over {'+'.join(mission.buildings)}: {wps} waypoints"
    return [head] + ([", ".join(parts)] if parts else [])


def violation_text(v) -> str:
    """One violation as a line: its message (and code when it has one)."""
    if isinstance(v, dict):
        msg = v.get("message") or v.get("reason") or v.get("text") or str(v)
        code = v.get("code") or v.get("kind") or v.get("rule")
        return f"{code}: {msg}" if code and code not in msg else str(msg)
    return str(v)


def upload_block_reason(mission) -> str | None:
    """Why ``mission`` must not be uploaded, or ``None`` when it may be."""
    if mission is None:
        return "no mission planned yet (plan one on the Plan screen, F3)"
    if mission.violations:
        return "infeasible: " + "; ".join(violation_text(v) for v in mission.violations)
    if not mission.waypoints:
        return "the mission has no waypoints"
    return None


def save(mission, path: str | Path) -> Path:
    """Write ``mission.json`` (``missions.model.save_mission``)."""
    from missions.model import save_mission

    path = Path(path).expanduser()
    if path.is_dir():
        raise UserError("is a folder: give a file name such as mission.json", path)
    save_mission(mission, path)
    return path


def load(path: str | Path):
    """Read a mission file (``missions.model.load_mission``)."""
    from missions.model import load_mission

    return load_mission(Path(path).expanduser())


def export_all(mission, site, base: str | Path) -> list[Path]:
    """QGC ``.plan``, WPL ``.waypoints`` and ``.kml`` next to ``base`` (its suffix replaced),
    written by ``missions.export`` (what ``uvrsab plan --export`` writes)."""
    try:
        from missions import export
    except ImportError as exc:
        raise UserError(f"the exporters are not available ({exc})") from None
    base = Path(base).expanduser()
    if base.is_dir():
        raise UserError("is a folder: give a file name such as mission.json", base)
    return [export.write_qgc_plan(mission, base.with_suffix(EXPORT_SUFFIXES["plan"])),
            export.write_wpl(mission, base.with_suffix(EXPORT_SUFFIXES["wpl"])),
            export.write_kml(mission, site, base.with_suffix(EXPORT_SUFFIXES["kml"]))]


def buffer_for(mode: str, settings: dict) -> float | None:
    """The distance the map draws around the chosen footprints for this plan."""
    for key in ("standoff_m", "min_clearance_m", "clearance_m", "side_clearance_m"):
        if isinstance(settings.get(key), (int, float)) and settings[key] > 0:
            return float(settings[key])
    return None


def format_setting(value) -> str:
    from .forms import format_value

    return format_value(value)
