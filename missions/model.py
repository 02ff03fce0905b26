"""The mission: ordered waypoints with camera and gimbal actions, plus its summary.

``mission.json`` (written by ``uvrsab plan --out``) is the JSON form of ``Mission``; its
``mode``, ``waypoints``, ``summary`` and ``violations`` keys are exactly what
``uvrsab plan --json`` prints, and it also carries what ingest and the analysis stages need
later: the site (embedded GeoJSON), the buildings, the camera, the home position and the
planner settings.

Conventions: ``east_m``/``north_m``/``up_m`` are in the site's ENU frame (``up_m`` above the
frame origin, which is the site's ground); ``alt_rel_m`` is above the home position;
``yaw_deg`` is the vehicle heading, clockwise from north (``None``: keep the current heading);
``gimbal_pitch_deg`` is 0 looking forward and -90 looking straight down.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from uvrsab_gcs.dataset import atomic_write_json, read_json_file
from uvrsab_gcs.errors import UserError

MODES = ("roof", "frontal", "in-between")
CAMERA_ACTIONS = (None, "start_video", "stop_video", "photo_distance", "stop_photo_distance")


@dataclass
class Waypoint:
    lat: float
    lon: float
    alt_rel_m: float
    east_m: float
    north_m: float
    up_m: float
    yaw_deg: float | None = None
    gimbal_pitch_deg: float | None = None
    speed_m_s: float | None = None
    photo: bool = False
    camera_action: str | None = None  # one of CAMERA_ACTIONS
    photo_distance_m: float | None = None  # with camera_action "photo_distance"
    acceptance_radius_m: float = 1.0
    hold_s: float = 0.0
    segment: str | None = None  # what the leg to this vertex is: "lane", "turn", "row", "gap", "approach", "transit", "exit"

    @classmethod
    def at(cls, enu, **kw) -> "Waypoint":
        """A waypoint at ENU ``(east, north, up)``; ``lat``/``lon``/``alt_rel_m`` are filled
        by ``missions.geometry.refresh_wgs84`` once home is known (the planners' output)."""
        e, n, u = (float(x) for x in enu)
        return cls(lat=0.0, lon=0.0, alt_rel_m=0.0, east_m=e, north_m=n, up_m=u, **kw)

    @property
    def enu_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.up_m])

    def as_dict(self) -> dict:
        return asdict(self)


class _Record:
    """Read access by the JSON's key names too (``summary["photo_count"]``), for readers of the
    dicts these records replace; the attributes are the typed interface."""

    def as_dict(self) -> dict:  # pragma: no cover - each record defines it
        raise NotImplementedError

    def __getitem__(self, key: str):
        d = self.as_dict()
        if key not in d:
            raise KeyError(key)
        return d[key]

    def get(self, key: str, default=None):
        return self.as_dict().get(key, default)

    def __contains__(self, key: str) -> bool:
        return key in self.as_dict()

    def keys(self):
        return self.as_dict().keys()


@dataclass
class Violation(_Record):
    """One way a mission is unsafe or unflyable (``missions.feasibility``): ``item`` is the
    waypoint index it starts at (``None`` for the whole mission), ``message`` names the item
    and the numbers; ``value``/``limit`` are the numbers compared; ``extra`` holds the code's
    own keys (``building`` for a clearance)."""

    code: str
    item: int | None
    message: str
    value: float | int | None = None
    limit: float | int | None = None
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"code": self.code, "item": self.item, "message": self.message}
        for k, v in self.extra.items():  # the order today's JSON has: extra keys before value/limit
            d[k] = v
        if self.value is not None:
            d["value"] = self.value
        if self.limit is not None:
            d["limit"] = self.limit
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Violation":
        known = {"code", "item", "message", "value", "limit"}
        return cls(code=str(d.get("code", "")), item=d.get("item"), message=str(d.get("message", "")),
                   value=d.get("value"), limit=d.get("limit"),
                   extra={k: v for k, v in d.items() if k not in known})


@dataclass
class Home(_Record):
    """The take-off position: WGS84, AMSL altitude and ENU in the site frame (the planner fills
    all six; a hand-made mission may give some)."""

    lat: float | None = None
    lon: float | None = None
    alt_amsl_m: float | None = None
    east_m: float | None = None
    north_m: float | None = None
    up_m: float | None = None

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    @property
    def has_enu(self) -> bool:
        return self.east_m is not None and self.north_m is not None

    @property
    def has_wgs84(self) -> bool:
        return self.lat is not None and self.lon is not None

    @classmethod
    def from_dict(cls, d: dict | None) -> "Home | None":
        if not d:
            return None
        names = {f.name for f in fields(cls)}
        return cls(**{k: (None if v is None else float(v)) for k, v in d.items() if k in names})


@dataclass
class MissionSummary(_Record):
    """What the planner reports about a mission (``uvrsab plan --json``'s ``summary``).

    The fields every mode fills come first; ``extra`` holds the mode's own figures (``lanes``,
    ``plane``, ``rows``, ``gap_length_m``, ``frame_count``...), then ``mission_item_count``,
    ``coverage`` and ``planning_time_s``: the JSON key order of ``as_dict``."""

    photo_count: int = 0
    length_m: float = 0.0
    duration_s: float = 0.0
    gsd_cm_px: float | None = None
    lane_spacing_m: float | None = None
    trigger_distance_m: float | None = None
    min_clearance_m: float | None = None
    min_clearance_surveyed_m: float | None = None
    front_overlap: float | None = None
    side_overlap: float | None = None
    battery_pct_used: float = 0.0
    waypoint_count: int = 0
    capture: str = "photo"
    vehicle: str | None = None
    extra: dict = field(default_factory=dict)
    mission_item_count: int | None = None
    coverage: dict | None = None
    planning_time_s: float | None = None

    _TAIL = ("mission_item_count", "coverage", "planning_time_s")

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra" and f.name not in self._TAIL}
        d.update(self.extra)
        for k in self._TAIL:
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d

    @classmethod
    def field_names(cls) -> set[str]:
        return {f.name for f in fields(cls)} - {"extra"}

    @classmethod
    def from_dict(cls, d: dict | None) -> "MissionSummary | None":
        if not d:
            return None
        names = cls.field_names()
        return cls(**{k: v for k, v in d.items() if k in names},
                   extra={k: v for k, v in d.items() if k not in names})


@dataclass
class Mission:
    mode: str
    waypoints: list[Waypoint]
    summary: MissionSummary | None = None  # None: not planned here (serialised as {})
    violations: list[Violation] = field(default_factory=list)
    buildings: list[str] = field(default_factory=list)
    site: dict | None = None  # GeoJSON FeatureCollection of the site
    camera: dict | None = None  # Camera.as_dict()
    home: Home | None = None
    geofence: list[list[float]] = field(default_factory=list)  # [[lat, lon], ...] inclusion polygon
    settings: dict = field(default_factory=dict)  # the planner's parameters
    camera_mode: str = "photo"  # photo | video

    def __post_init__(self):  # records given as their JSON dicts (hand-made missions, older callers)
        if isinstance(self.summary, dict):
            self.summary = MissionSummary.from_dict(self.summary)
        self.violations = [Violation.from_dict(v) if isinstance(v, dict) else v for v in self.violations]
        if isinstance(self.home, dict):
            self.home = Home.from_dict(self.home)

    def as_dict(self) -> dict:
        return {
            "mode": self.mode,
            "waypoints": [w.as_dict() for w in self.waypoints],
            "summary": self.summary.as_dict() if self.summary else {},
            "violations": [v.as_dict() for v in self.violations],
            "buildings": self.buildings,
            "camera_mode": self.camera_mode,
            "camera": self.camera,
            "home": self.home.as_dict() if self.home else None,
            "geofence": self.geofence,
            "settings": self.settings,
            "site": self.site,
        }

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "Mission":
        if not isinstance(d, dict) or "waypoints" not in d or "mode" not in d:
            raise UserError("not a uvrsab mission file (needs 'mode' and 'waypoints')", source)
        if d["mode"] not in MODES:
            raise UserError(f"mission mode {d['mode']!r} is not one of {', '.join(MODES)}", source)
        known = set(Waypoint.__dataclass_fields__)
        try:
            wps = [Waypoint(**{k: v for k, v in w.items() if k in known}) for w in d["waypoints"]]
        except TypeError as exc:
            raise UserError(f"mission waypoint is incomplete ({exc})", source) from None
        return cls(
            mode=d["mode"], waypoints=wps, summary=d.get("summary") or None, violations=list(d.get("violations") or []),
            buildings=list(d.get("buildings", [])), site=d.get("site"), camera=d.get("camera"),
            home=_home_from_dict(d.get("home"), source), geofence=d.get("geofence", []), settings=d.get("settings", {}),
            camera_mode=d.get("camera_mode", "photo"),
        )


def _home_from_dict(d, source) -> Home | None:
    try:
        return Home.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"mission home is incomplete or not numeric ({exc})", source) from None


def save_mission(mission: Mission, path: str | Path) -> None:
    """Write ``mission.json`` atomically."""
    atomic_write_json(Path(path), mission.as_dict())


def load_mission(path: str | Path) -> Mission:
    """Read ``mission.json``; ``UserError`` for a missing or malformed file."""
    return Mission.from_dict(read_json_file(path, "mission file"), source=str(path))
