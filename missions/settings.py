"""Planner settings: one dataclass per mode, with units in the field names.

``coerce_settings(mode, value)`` turns a dict (from the CLI, the TUI or a mission file) into the
mode's dataclass, naming the bad field in a ``UserError``. Every field has ``metadata["help"]``
(the CLI's ``--help`` and the TUI's labels use it) and, for choices, ``metadata["choices"]``.

The roof-layout flight (constant height parallel to the roof, the stitching input) is roof mode
with ``preset="layout"``: those defaults (video, 80 % front overlap, lower height) apply to
every field the caller does not give.
"""

from __future__ import annotations

import types
import typing
from dataclasses import asdict, dataclass, field, fields

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.settings_fields import convert_values, setting, setting_fields


def _f(default, help: str, choices: tuple[str, ...] | None = None, minimum: float | None = None,
       maximum: float | None = None, below: float | None = None):
    return setting(default, help, choices=choices, minimum=minimum, maximum=maximum, below=below)


@dataclass
class CommonSettings:
    """Settings every mode has."""

    capture: str = _f("photo", "photo (single shots) or video (frames sampled at fps)", ("photo", "video"))
    trigger: str = _f("waypoints", "photos at waypoints (one item each) or by distance (DO_SET_CAM_TRIGG_DIST)",
                      ("waypoints", "distance"))
    speed_m_s: float | None = _f(None, "survey speed; default: the vehicle's cruise speed, or what the "
                                 "video frame rate needs", minimum=0.1)
    fps: float = _f(2.0, "frames per second sampled from the video for the overlap (video capture)", minimum=0.01)
    min_clearance_m: float = _f(3.0, "smallest allowed distance from the path to any building", minimum=0.0)
    max_alt_m: float = _f(120.0, "highest allowed altitude above ground", minimum=1.0)
    min_alt_m: float = _f(2.0, "lowest allowed altitude above ground", minimum=0.0)
    transit_margin_m: float = _f(5.0, "height above the tallest building for the climb-out and the way home",
                                 minimum=0.0)
    home_east_m: float | None = _f(None, "home (takeoff) east of the site origin; default: below the first waypoint")
    home_north_m: float | None = _f(None, "home (takeoff) north of the site origin")
    geofence_margin_m: float = _f(30.0, "geofence: the hull of the site's buildings and home, buffered by this", minimum=0.0)
    geofence_radius_m: float | None = _f(None, "also keep every waypoint within this radius of home", minimum=1.0)
    reserve_pct: float = _f(25.0, "battery reserve kept unused", minimum=0.0, maximum=90.0)
    gsd_target_cm_px: float | None = _f(None, "coarsest acceptable ground-sampling distance", minimum=0.01)
    acceptance_radius_m: float = _f(1.0, "waypoint acceptance radius", minimum=0.1)


@dataclass
class RoofSettings(CommonSettings):
    """Roof mode: nadir lawnmower over one or more roofs at a fixed height above the highest roof."""

    preset: str = _f("survey", "survey (photos for roof area) or layout (video at constant height for stitching)",
                     ("survey", "layout"))
    height_above_roof_m: float = _f(15.0, "flight height above the highest surveyed roof", minimum=1.0)
    front_overlap: float = _f(0.8, "overlap between consecutive images along a lane (0..1)", minimum=0.0, below=1.0)
    side_overlap: float = _f(0.7, "overlap between adjacent lanes (0..1)", minimum=0.0, below=1.0)
    grid_heading_deg: float | None = _f(None, "lane heading, degrees clockwise from north; default: "
                                        "along the dominant edge (minimum-area rectangle)")
    margin_m: float | None = _f(None, "how far lanes and photos reach past the roof edges; default: half the "
                                "image footprint, so edges get full overlap", minimum=0.0)
    turnaround_m: float = _f(2.0, "straight run-in and run-out past the margin at each lane end", minimum=0.0)
    gimbal_pitch_deg: float = _f(-90.0, "gimbal pitch (-90 straight down)", minimum=-90.0, maximum=0.0)
    min_clearance_m: float = _f(5.0, "smallest allowed distance from the path to any building", minimum=0.0)


ROOF_LAYOUT_DEFAULTS = {"capture": "video", "height_above_roof_m": 10.0, "front_overlap": 0.8,
                        "side_overlap": 0.6, "fps": 2.0}


@dataclass
class FrontalSettings(CommonSettings):
    """Frontal mode: a vertical plane at ``standoff_m`` before the pair's common frontal facade line."""

    standoff_m: float = _f(8.0, "distance from the frontal facade line to the flight plane", minimum=0.5)
    facing: str = _f("auto", "which side of the pair to fly: auto (the side clear of other buildings) or "
                     "the compass side north, south, east, west", ("auto", "north", "south", "east", "west"))
    passes: str = _f("rows", "horizontal rows or vertical columns", ("rows", "columns"))
    front_overlap: float = _f(0.8, "overlap between consecutive images along a pass (0..1)", minimum=0.0, below=1.0)
    side_overlap: float = _f(0.7, "overlap between adjacent passes (0..1)", minimum=0.0, below=1.0)
    min_alt_m: float = _f(2.0, "lowest pass above ground (also the lowest allowed altitude)", minimum=0.0)
    top_margin_m: float | None = _f(None, "how far passes reach above the higher roof; default: half the "
                                    "image height, so the roof edge gets the full overlap", minimum=0.0)
    side_margin_m: float | None = _f(None, "how far passes reach past both buildings along the line; default: "
                                     "half the image footprint", minimum=0.0)
    gimbal_pitch_deg: float = _f(0.0, "gimbal pitch (0 level, negative down)", minimum=-90.0, maximum=30.0)
    turnaround_m: float = _f(1.0, "straight run-in and run-out at each pass end", minimum=0.0)
    gsd_target_cm_px: float | None = _f(1.0, "coarsest acceptable ground-sampling distance (distance work "
                                        "needs about 1 cm/px)", minimum=0.01)


@dataclass
class InBetweenSettings(CommonSettings):
    """In-between mode: rows along the centreline of the gap, forward-facing camera."""

    capture: str = _f("video", "photo (single shots) or video (frames sampled at fps)", ("photo", "video"))
    min_clearance_m: float = _f(1.0, "smallest allowed distance from the path to either facade", minimum=0.0)
    min_alt_m: float = _f(2.0, "lowest row above ground (also the lowest allowed altitude)", minimum=0.0)
    top_margin_m: float = _f(1.0, "how far the top row stays below the lower roof", minimum=0.0)
    rows: int | None = _f(None, "number of rows; default: from row_spacing_m", minimum=1)
    row_spacing_m: float | None = _f(None, "height between rows; default: the image height at "
                                     "look_distance_m times (1 - side_overlap)", minimum=0.1)
    look_distance_m: float = _f(8.0, "distance ahead along the gap at which overlap and GSD are counted", minimum=0.5)
    front_overlap: float = _f(0.9, "overlap between consecutive frames, at look_distance_m (0..1)",
                              minimum=0.0, below=1.0)
    side_overlap: float = _f(0.5, "overlap between rows, at look_distance_m (0..1)", minimum=0.0, below=1.0)
    max_speed_m_s: float = _f(1.5, "speed cap inside the gap", minimum=0.1)
    yaw_mode: str = _f("auto", "camera heading: forward along the path, toward_a, toward_b, alternate (rows "
                       "alternately toward A and B), or auto (forward where a forward camera sees both facades "
                       "within look_distance_m, else alternate)",
                       ("auto", "forward", "toward_a", "toward_b", "alternate"))
    gimbal_pitch_deg: float = _f(0.0, "gimbal pitch (0 level, negative down)", minimum=-90.0, maximum=30.0)
    approach_m: float = _f(3.0, "run-in and run-out outside the gap at each row end", minimum=0.0)
    gsd_target_cm_px: float | None = _f(1.0, "coarsest acceptable ground-sampling distance at look_distance_m",
                                        minimum=0.01)


SETTINGS_CLASSES = {"roof": RoofSettings, "frontal": FrontalSettings, "in-between": InBetweenSettings}


def settings_class(mode: str) -> type:
    """The settings dataclass of a mode (``roof``, ``frontal``, ``in-between``)."""
    if mode not in SETTINGS_CLASSES:
        raise UserError(f"unknown mission mode {mode!r}; modes: {', '.join(SETTINGS_CLASSES)}")
    return SETTINGS_CLASSES[mode]


def field_kind(f) -> tuple[type, bool]:
    """(base type, optional) of a settings field: float, int or str."""
    tp = f.type
    if isinstance(tp, str):
        tp = eval(tp, {"float": float, "int": int, "str": str, "None": None})  # annotations are strings
    optional = False
    args = typing.get_args(tp)
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        optional = type(None) in args
        tp = next(a for a in args if a is not type(None))
    return tp, optional


def coerce_settings(mode: str, value=None):
    """The mode's settings dataclass from ``None``, an instance, or a dict of field values.

    Values are converted by ``uvrsab_gcs.settings_fields.convert_value`` (the converter the
    stages and the TUI's forms use: ``"0.8"`` for a float; ``"auto"``/``""``/``"none"`` for an
    optional field means ``None``). Unknown fields, bad numbers, out-of-range values and unknown
    choices raise ``UserError`` naming the field.
    """
    cls = settings_class(mode)
    if value is None:
        value = {}
    if isinstance(value, cls):
        value = asdict(value)
    elif isinstance(value, CommonSettings):
        raise UserError(f"{type(value).__name__} given for mode {mode!r}; it needs {cls.__name__}")
    if not isinstance(value, dict):
        raise UserError(f"settings for {mode} must be a dict or {cls.__name__}, not {type(value).__name__}")
    known = {f.name: f for f in setting_fields(cls)}
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise UserError(f"unknown setting {unknown[0]!r} for {mode} mode (settings: {', '.join(known)})")
    given = dict(value)
    if mode == "roof" and str(given.get("preset", "survey")).strip().lower() == "layout":
        given = {**ROOF_LAYOUT_DEFAULTS, **{k: v for k, v in given.items() if v is not None}}
    return cls(**convert_values(known, given, lambda name: f"{name} ({mode})"))


def settings_help(mode: str) -> list[dict]:
    """Each field of the mode's settings: name, type, default, help, choices (for forms and --help)."""
    out = []
    for f in fields(settings_class(mode)):
        tp, optional = field_kind(f)
        out.append({"name": f.name, "type": tp.__name__, "optional": optional, "default": f.default,
                    "help": f.metadata.get("help", ""), "choices": list(f.metadata.get("choices", ()))})
    return out
