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

from dataclasses import asdict, dataclass, field
from pathlib import Path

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

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Mission:
    mode: str
    waypoints: list[Waypoint]
    summary: dict = field(default_factory=dict)
    violations: list[dict] = field(default_factory=list)
    buildings: list[str] = field(default_factory=list)
    site: dict | None = None  # GeoJSON FeatureCollection of the site
    camera: dict | None = None  # Camera.as_dict()
    home: dict | None = None  # {"lat", "lon", "alt_amsl_m", "east_m", "north_m", "up_m"}
    geofence: list[list[float]] = field(default_factory=list)  # [[lat, lon], ...] inclusion polygon
    settings: dict = field(default_factory=dict)  # the planner's parameters
    camera_mode: str = "photo"  # photo | video

    def as_dict(self) -> dict:
        return {
            "mode": self.mode,
            "waypoints": [w.as_dict() for w in self.waypoints],
            "summary": self.summary,
            "violations": self.violations,
            "buildings": self.buildings,
            "camera_mode": self.camera_mode,
            "camera": self.camera,
            "home": self.home,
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
            mode=d["mode"], waypoints=wps, summary=d.get("summary", {}), violations=d.get("violations", []),
            buildings=list(d.get("buildings", [])), site=d.get("site"), camera=d.get("camera"),
            home=d.get("home"), geofence=d.get("geofence", []), settings=d.get("settings", {}),
            camera_mode=d.get("camera_mode", "photo"),
        )


def save_mission(mission: Mission, path: str | Path) -> None:
    """Write ``mission.json`` atomically."""
    atomic_write_json(Path(path), mission.as_dict())


def load_mission(path: str | Path) -> Mission:
    """Read ``mission.json``; ``UserError`` for a missing or malformed file."""
    return Mission.from_dict(read_json_file(path, "mission file"), source=str(path))
