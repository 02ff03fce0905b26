"""Exports for DJI aircraft, which do not speak MAVLink: Litchi CSV and DJI WPML (KMZ).

Both are written from the same ``Mission`` the MAVLink exports use, after the same feasibility
check, so a plan flown by a Mavic Mini through Litchi or by a Mini 4 Pro / Mavic 3 Enterprise
through DJI Fly / DJI Pilot 2 follows the path the planner checked.

Litchi CSV (Litchi Mission Hub's column layout): one row per waypoint, heights relative to the
take-off point (``altitudemode`` 0), ``heading(deg)`` 0..360 clockwise from north (the leg's course
where the mission leaves the heading free), ``gimbalmode`` 2 (interpolate) with the planned pitch,
``curvesize(m)`` 0 (straight legs, the aircraft stops at each waypoint: the path is flown exactly,
which the gap pass needs), 15 action type/parameter pairs (-1 none, 0 stay for ms, 1 take photo,
2 start recording, 3 stop recording), ``speed(m/s)`` (0: the mission's cruise speed) and
``photo_distinterval`` on the legs where the plan triggers photos by distance. Litchi takes 99
waypoints per mission: a longer plan is split into numbered parts, each starting at the waypoint
where the last one ended (a recording in progress is stopped at the end of a part and started
again at the start of the next).

DJI WPML (the DJI Cloud API's Waypoint Markup Language): a KMZ (zip) holding
``wpmz/template.kml`` and ``wpmz/waylines.wpml`` in the ``http://www.dji.com/wpmz/1.0.2``
namespace; heights ``relativeToStartPoint``, each waypoint with its speed, heading
(``smoothTransition`` to the planned yaw, ``followWayline`` where it is free), straight turns that
stop at the point, and an action group: gimbal pitch, hover, take photo, start/stop recording;
photos by distance are a ``multipleDistance`` action group over the legs; finish action
``goHome``. The aircraft is a setting (``DJI_AIRCRAFT``: drone and payload enum values).

The limits checked before anything is written are the formats' published ones (DJI Mobile SDK and
WPML documentation, Litchi's help): they were not checked against the apps themselves.
"""

from __future__ import annotations

import csv
import io
import math
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

from uvrsab_gcs.dataset import atomic_write_bytes
from uvrsab_gcs.errors import UserError

from .geometry import heading_deg
from .model import Mission, Waypoint

LITCHI_MAX_WAYPOINTS = 99
LITCHI_ACTIONS = 15
LITCHI_SPEED_MAX_M_S = 15.0
DJI_ALT_RANGE_M = (-200.0, 500.0)  # relative to take-off (DJI Mobile SDK waypoint range)
DJI_GIMBAL_PITCH_RANGE_DEG = (-90.0, 30.0)
DJI_MIN_LEG_M = 0.5  # adjacent waypoints closer than this are refused by the DJI flight controller
DJI_MAX_LEG_M = 2000.0
WPML_NAMESPACE = "http://www.dji.com/wpmz/1.0.2"
WPML_SPEED_RANGE_M_S = (1.0, 15.0)

ACTION_NONE, ACTION_STAY_MS, ACTION_PHOTO, ACTION_START_RECORDING, ACTION_STOP_RECORDING = -1, 0, 1, 2, 3

LITCHI_COLUMNS = (["latitude", "longitude", "altitude(m)", "heading(deg)", "curvesize(m)", "rotationdir",
                   "gimbalmode", "gimbalpitchangle"]
                  + [f"action{kind}{i}" for i in range(1, LITCHI_ACTIONS + 1) for kind in ("type", "param")]
                  + ["altitudemode", "speed(m/s)", "poi_latitude", "poi_longitude", "poi_altitude(m)",
                     "poi_altitudemode", "photo_timeinterval", "photo_distinterval"])


@dataclass(frozen=True)
class DjiAircraft:
    """A WPML aircraft: its drone (and payload) enum values and the app's waypoint limit."""

    label: str
    drone_enum: int
    drone_sub_enum: int
    payload_enum: int | None
    max_waypoints: int


DJI_AIRCRAFT = {
    "mini4pro": DjiAircraft("DJI Mini 4 Pro (DJI Fly)", 68, 0, None, 200),
    "mavic3e": DjiAircraft("Mavic 3 Enterprise (DJI Pilot 2)", 77, 0, 66, 65535),
    "mavic3t": DjiAircraft("Mavic 3 Thermal (DJI Pilot 2)", 77, 1, 67, 65535),
    "mavic3m": DjiAircraft("Mavic 3 Multispectral (DJI Pilot 2)", 77, 2, 68, 65535),
    "m30": DjiAircraft("Matrice 30 (DJI Pilot 2)", 67, 0, 52, 65535),
    "m30t": DjiAircraft("Matrice 30T (DJI Pilot 2)", 67, 1, 53, 65535),
    "m300": DjiAircraft("Matrice 300 RTK (DJI Pilot 2)", 60, 0, 42, 65535),
    "m350": DjiAircraft("Matrice 350 RTK (DJI Pilot 2)", 89, 0, 42, 65535),
    "m3d": DjiAircraft("Matrice 3D (DJI Pilot 2 / Dock 2)", 91, 0, 80, 65535),
}


# ---------------------------------------------------------------------------------------------
# what both formats need: per-waypoint heading, pitch, actions and photo interval, checked


@dataclass(frozen=True)
class DjiWaypoint:
    """One waypoint as the DJI formats carry it (heights above take-off, heading 0..360)."""

    lat: float
    lon: float
    alt_rel_m: float
    heading_deg: float
    heading_free: bool  # the mission leaves the heading to the course
    gimbal_pitch_deg: float
    speed_m_s: float | None
    hold_s: float
    photo: bool
    start_recording: bool
    stop_recording: bool
    photo_interval_m: float | None  # photos every this many metres on the leg leaving this waypoint


def dji_mission_waypoints(mission: Mission) -> list[Waypoint]:
    """The mission's waypoints as the DJI files carry them: a waypoint closer than
    ``DJI_MIN_LEG_M`` to the previous one (a planner's small climb to the transit height, say)
    is dropped when it has no actions of its own, or replaces the previous one when that has none;
    otherwise the limit is an error."""
    out: list[Waypoint] = []
    for i, w in enumerate(mission.waypoints, start=1):
        if out and math.dist(_en(out[-1]), _en(w)) < DJI_MIN_LEG_M:
            if not _has_actions(w):
                continue
            if not _has_actions(out[-1]):
                out[-1] = w
                continue
            raise UserError(f"waypoint {i} is {math.dist(_en(out[-1]), _en(w)):.2f} m from the previous one, both "
                            f"with camera actions; DJI aircraft need at least {DJI_MIN_LEG_M:g} m between "
                            "adjacent waypoints")
        out.append(w)
    return out


def _has_actions(w: Waypoint) -> bool:
    return bool(w.photo or w.camera_action or (w.hold_s or 0) > 0)


def dji_waypoints(mission: Mission) -> list[DjiWaypoint]:
    """The mission's waypoints in DJI terms, after the format limits are checked (UserError)."""
    wps = dji_mission_waypoints(mission)
    if len(wps) < 2:
        raise UserError("a DJI waypoint mission needs at least 2 waypoints")
    _check_limits(wps)
    out: list[DjiWaypoint] = []
    pitch = next((w.gimbal_pitch_deg for w in wps if w.gimbal_pitch_deg is not None), 0.0)
    interval = None
    for i, w in enumerate(wps):
        pitch = pitch if w.gimbal_pitch_deg is None else float(w.gimbal_pitch_deg)
        if w.camera_action == "photo_distance":
            interval = float(w.photo_distance_m or 0.0) or None
        elif w.camera_action == "stop_photo_distance":
            interval = None
        out.append(DjiWaypoint(
            lat=w.lat, lon=w.lon, alt_rel_m=float(w.alt_rel_m),
            heading_deg=_heading(wps, i), heading_free=w.yaw_deg is None, gimbal_pitch_deg=pitch,
            speed_m_s=w.speed_m_s, hold_s=float(w.hold_s or 0.0),
            photo=bool(w.photo) or w.camera_action == "photo_distance",
            start_recording=w.camera_action == "start_video", stop_recording=w.camera_action == "stop_video",
            photo_interval_m=interval if i < len(wps) - 1 else None))
    return out


def _heading(wps: list[Waypoint], i: int) -> float:
    """The planned yaw, else the course of the leg leaving (last waypoint: arriving at) waypoint i."""
    if wps[i].yaw_deg is not None:
        return round(float(wps[i].yaw_deg), 3) % 360.0
    a, b = (wps[i], wps[i + 1]) if i + 1 < len(wps) else (wps[i - 1], wps[i])
    d = (b.east_m - a.east_m, b.north_m - a.north_m)
    return round(heading_deg(d), 3) % 360.0 if math.hypot(*d) > 1e-6 else 0.0


def _check_limits(wps: list[Waypoint]) -> None:
    lo, hi = DJI_ALT_RANGE_M
    for i, w in enumerate(wps, start=1):
        if not lo <= w.alt_rel_m <= hi:
            raise UserError(f"waypoint {i} is {w.alt_rel_m:.1f} m above take-off; DJI waypoints must be "
                            f"within {lo:g}..{hi:g} m")
        if w.speed_m_s is not None and not 0 < w.speed_m_s <= LITCHI_SPEED_MAX_M_S:
            raise UserError(f"waypoint {i} asks for {w.speed_m_s:.2f} m/s; DJI waypoint speeds are "
                            f"0..{LITCHI_SPEED_MAX_M_S:g} m/s")
        if w.gimbal_pitch_deg is not None and not (
                DJI_GIMBAL_PITCH_RANGE_DEG[0] <= w.gimbal_pitch_deg <= DJI_GIMBAL_PITCH_RANGE_DEG[1]):
            raise UserError(f"waypoint {i} gimbal pitch {w.gimbal_pitch_deg:g} deg is outside DJI's "
                            f"{DJI_GIMBAL_PITCH_RANGE_DEG[0]:g}..{DJI_GIMBAL_PITCH_RANGE_DEG[1]:g} deg")
    for i, (a, b) in enumerate(zip(wps, wps[1:]), start=1):
        leg = math.dist((a.east_m, a.north_m, a.up_m), (b.east_m, b.north_m, b.up_m))
        if leg < DJI_MIN_LEG_M:
            raise UserError(f"waypoints {i} and {i + 1} are {leg:.2f} m apart; DJI aircraft need at least "
                            f"{DJI_MIN_LEG_M:g} m between adjacent waypoints")
        if leg > DJI_MAX_LEG_M:
            raise UserError(f"waypoints {i} and {i + 1} are {leg:.0f} m apart; DJI aircraft allow at most "
                            f"{DJI_MAX_LEG_M:g} m between adjacent waypoints")


def check_feasible(mission: Mission, force: bool = False) -> None:
    """Refuse a plan with feasibility violations (the DJI file is the last check before flight)."""
    if mission.violations and not force:
        first = mission.violations[0]
        raise UserError(f"the plan has {len(mission.violations)} feasibility violation(s) "
                        f"({first['code']}: {first['message']}); fix the plan, or give --force to export anyway")


# ---------------------------------------------------------------------------------------------
# Litchi


def litchi_parts(mission: Mission, max_waypoints: int = LITCHI_MAX_WAYPOINTS) -> list[list[DjiWaypoint]]:
    """The waypoints in Litchi missions of at most ``max_waypoints``, each part starting where the
    previous one ended (that waypoint's actions are done once, at the end of the earlier part)."""
    wps = dji_waypoints(mission)
    if max_waypoints < 2:
        raise ValueError("a Litchi part needs at least 2 waypoints")
    parts, start = [], 0
    while True:
        end = min(start + max_waypoints, len(wps))
        parts.append(wps[start:end])
        if end == len(wps):
            return parts
        start = end - 1


def litchi_rows(part: list[DjiWaypoint], first_part: bool, last_part: bool, recording_at_start: bool,
                cruise_m_s: float | None = None) -> list[list]:
    rows = []
    recording = recording_at_start
    for k, w in enumerate(part):
        actions: list[tuple[int, float]] = []
        joined = k == 0 and not first_part  # the repeated waypoint: its own actions ran already
        if joined and recording:
            actions.append((ACTION_START_RECORDING, 0))
        if not joined:
            if w.hold_s > 0:
                actions.append((ACTION_STAY_MS, round(w.hold_s * 1000)))
            if w.start_recording:
                actions.append((ACTION_START_RECORDING, 0))
                recording = True
            if w.photo:
                actions.append((ACTION_PHOTO, 0))
            if w.stop_recording:
                actions.append((ACTION_STOP_RECORDING, 0))
                recording = False
        if k == len(part) - 1 and not last_part and recording:
            actions.append((ACTION_STOP_RECORDING, 0))
        if len(actions) > LITCHI_ACTIONS:
            raise UserError(f"a waypoint needs {len(actions)} actions; Litchi takes {LITCHI_ACTIONS}")
        actions += [(ACTION_NONE, 0)] * (LITCHI_ACTIONS - len(actions))
        speed = w.speed_m_s if w.speed_m_s is not None else (cruise_m_s or 0.0)
        rows.append([f"{w.lat:.9f}", f"{w.lon:.9f}", _num(w.alt_rel_m), _num(w.heading_deg), 0, 0, 2,
                     _num(w.gimbal_pitch_deg)]
                    + [v for a in actions for v in a]
                    + [0, _num(speed), 0, 0, 0, 0, -1,
                       _num(w.photo_interval_m) if w.photo_interval_m and k < len(part) - 1 else -1])
    return rows


def _num(v: float) -> str:
    return f"{float(v):.3f}".rstrip("0").rstrip(".") if v != int(v) else str(int(v))


def litchi_csv_texts(mission: Mission, max_waypoints: int = LITCHI_MAX_WAYPOINTS) -> list[str]:
    """One Litchi CSV text per part (see the module docstring)."""
    parts = litchi_parts(mission, max_waypoints)
    texts, recording = [], False
    for n, part in enumerate(parts):
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(LITCHI_COLUMNS)
        writer.writerows(litchi_rows(part, n == 0, n == len(parts) - 1, recording))
        texts.append(buf.getvalue())
        for k, w in enumerate(part):
            if k == 0 and n > 0:
                continue
            recording = (recording or w.start_recording) and not w.stop_recording
    return texts


def litchi_part_paths(path: Path, count: int) -> list[Path]:
    path = Path(path)
    if count == 1:
        return [path]
    return [path.with_name(f"{path.stem}-part{i}{path.suffix or '.csv'}") for i in range(1, count + 1)]


def write_litchi(mission: Mission, path: str | Path, force: bool = False,
                 max_waypoints: int = LITCHI_MAX_WAYPOINTS) -> list[Path]:
    """Write the Litchi CSV (or its numbered parts); returns the paths written."""
    check_feasible(mission, force)
    texts = litchi_csv_texts(mission, max_waypoints)
    paths = litchi_part_paths(Path(path), len(texts))
    for p, text in zip(paths, texts):
        atomic_write_bytes(p, text.encode())
    return paths


# ---------------------------------------------------------------------------------------------
# DJI WPML


def _tag(name: str, value) -> str:
    return f"<wpml:{name}>{escape(str(value))}</wpml:{name}>"


def _turn_param() -> str:
    # straight legs that stop at the point: the path is flown as planned (never a cut corner in a gap)
    return ("<wpml:waypointTurnParam>" + _tag("waypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
            + _tag("waypointTurnDampingDist", 0) + "</wpml:waypointTurnParam>")


def _heading_param(w: DjiWaypoint) -> str:
    if w.heading_free:
        body = _tag("waypointHeadingMode", "followWayline") + _tag("waypointHeadingAngleEnable", 0)
    else:
        body = (_tag("waypointHeadingMode", "smoothTransition")
                + _tag("waypointHeadingAngle", _num(_signed180(w.heading_deg)))
                + _tag("waypointHeadingAngleEnable", 1))
    return ("<wpml:waypointHeadingParam>" + body + _tag("waypointHeadingPathMode", "followBadArc")
            + "</wpml:waypointHeadingParam>")


def _signed180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def _action(action_id: int, func: str, params: dict) -> str:
    body = "".join(_tag(k, v) for k, v in params.items())
    return ("<wpml:action>" + _tag("actionId", action_id) + _tag("actionActuatorFunc", func)
            + "<wpml:actionActuatorFuncParam>" + body + "</wpml:actionActuatorFuncParam></wpml:action>")


def _group(group_id: int, start: int, end: int, trigger: str, actions: list[str], trigger_param=None) -> str:
    trig = _tag("actionTriggerType", trigger) + ("" if trigger_param is None else _tag("actionTriggerParam", trigger_param))
    return ("<wpml:actionGroup>" + _tag("actionGroupId", group_id) + _tag("actionGroupStartIndex", start)
            + _tag("actionGroupEndIndex", end) + _tag("actionGroupMode", "sequence")
            + "<wpml:actionTrigger>" + trig + "</wpml:actionTrigger>" + "".join(actions) + "</wpml:actionGroup>")


def _point_actions(w: DjiWaypoint) -> list[tuple[str, dict]]:
    acts = [("gimbalRotate", {"gimbalHeadingYawBase": "aircraft", "gimbalRotateMode": "absoluteAngle",
                              "gimbalPitchRotateEnable": 1, "gimbalPitchRotateAngle": _num(w.gimbal_pitch_deg),
                              "gimbalRollRotateEnable": 0, "gimbalRollRotateAngle": 0,
                              "gimbalYawRotateEnable": 0, "gimbalYawRotateAngle": 0,
                              "gimbalRotateTimeEnable": 0, "gimbalRotateTime": 0, "payloadPositionIndex": 0})]
    if w.hold_s > 0:
        acts.append(("hover", {"hoverTime": _num(w.hold_s)}))
    if w.start_recording:
        acts.append(("startRecord", {"payloadPositionIndex": 0}))
    if w.photo and w.photo_interval_m is None:
        acts.append(("takePhoto", {"payloadPositionIndex": 0, "useGlobalPayloadLensIndex": 0}))
    if w.stop_recording:
        acts.append(("stopRecord", {"payloadPositionIndex": 0}))
    return acts


def _placemarks(wps: list[DjiWaypoint], template: bool) -> str:
    out, group_id, action_id = [], 0, 0
    for i, w in enumerate(wps):
        groups = []
        acts = []
        for func, params in _point_actions(w):
            acts.append(_action(action_id, func, params))
            action_id += 1
        groups.append(_group(group_id, i, i, "reachPoint", acts))
        group_id += 1
        if w.photo_interval_m and (i == 0 or wps[i - 1].photo_interval_m != w.photo_interval_m):
            end = i
            while end + 1 < len(wps) and wps[end + 1].photo_interval_m == w.photo_interval_m:
                end += 1
            photo = _action(action_id, "takePhoto", {"payloadPositionIndex": 0, "useGlobalPayloadLensIndex": 0})
            action_id += 1
            groups.append(_group(group_id, i, end + 1, "multipleDistance", [photo], _num(w.photo_interval_m)))
            group_id += 1
        speed = _wpml_speed(w.speed_m_s)
        height = _tag("height", _num(w.alt_rel_m)) + _tag("ellipsoidHeight", _num(w.alt_rel_m)) if template \
            else _tag("executeHeight", _num(w.alt_rel_m))
        out.append(
            "<Placemark><Point><coordinates>" + f"{w.lon:.9f},{w.lat:.9f}" + "</coordinates></Point>"
            + _tag("index", i) + height + _tag("waypointSpeed", _num(speed))
            + (_tag("useGlobalHeight", 0) + _tag("useGlobalSpeed", 0) + _tag("useGlobalHeadingParam", 0)
               + _tag("useGlobalTurnParam", 0) + _tag("gimbalPitchAngle", _num(w.gimbal_pitch_deg)) if template else "")
            + _heading_param(w) + _turn_param() + _tag("useStraightLine", 1) + "".join(groups) + "</Placemark>")
    return "".join(out)


def _wpml_speed(speed_m_s: float | None, default: float = 5.0) -> float:
    v = default if speed_m_s is None else speed_m_s
    lo, hi = WPML_SPEED_RANGE_M_S
    return min(max(v, lo), hi)


def _mission_config(aircraft: DjiAircraft, wps: list[DjiWaypoint], speed: float) -> str:
    payload = ("" if aircraft.payload_enum is None else
               "<wpml:payloadInfo>" + _tag("payloadEnumValue", aircraft.payload_enum)
               + _tag("payloadPositionIndex", 0) + "</wpml:payloadInfo>")
    return ("<wpml:missionConfig>" + _tag("flyToWaylineMode", "safely") + _tag("finishAction", "goHome")
            + _tag("exitOnRCLost", "executeLostAction") + _tag("executeRCLostAction", "goBack")
            + _tag("takeOffSecurityHeight", _num(max(1.5, min(1500.0, wps[0].alt_rel_m))))
            + _tag("globalTransitionalSpeed", _num(speed))
            + _tag("globalRTHHeight", _num(max(20.0, max(w.alt_rel_m for w in wps) + 5.0)))
            + "<wpml:droneInfo>" + _tag("droneEnumValue", aircraft.drone_enum)
            + _tag("droneSubEnumValue", aircraft.drone_sub_enum) + "</wpml:droneInfo>" + payload
            + "</wpml:missionConfig>")


def wpml_documents(mission: Mission, aircraft: str = "mini4pro") -> tuple[str, str]:
    """``(template.kml, waylines.wpml)`` texts for the mission (see the module docstring)."""
    if aircraft not in DJI_AIRCRAFT:
        raise UserError(f"unknown DJI aircraft {aircraft!r} (known: {', '.join(DJI_AIRCRAFT)})")
    ac = DJI_AIRCRAFT[aircraft]
    wps = dji_waypoints(mission)
    if len(wps) > ac.max_waypoints:
        raise UserError(f"the plan has {len(wps)} waypoints; {ac.label} takes at most {ac.max_waypoints} "
                        "per mission (raise the plan's spacing or split the area)")
    speed = _wpml_speed(next((w.speed_m_s for w in wps if w.speed_m_s is not None), None))
    kept = dji_mission_waypoints(mission)
    length_m = sum(math.dist(_en(a), _en(b)) for a, b in zip(kept, kept[1:]))
    head = f'<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2" xmlns:wpml="{WPML_NAMESPACE}">'
    now_ms = int(time.time() * 1000)
    config = _mission_config(ac, wps, speed)
    template = (head + "<Document>" + _tag("author", "uvrsab") + _tag("createTime", now_ms)
                + _tag("updateTime", now_ms) + config + "<Folder>" + _tag("templateType", "waypoint")
                + _tag("templateId", 0)
                + "<wpml:waylineCoordinateSysParam>" + _tag("coordinateMode", "WGS84")
                + _tag("heightMode", "relativeToStartPoint") + "</wpml:waylineCoordinateSysParam>"
                + _tag("autoFlightSpeed", _num(speed)) + _tag("globalHeight", _num(wps[0].alt_rel_m))
                + _tag("caliFlightEnable", 0) + _tag("gimbalPitchMode", "usePointSetting")
                + "<wpml:globalWaypointHeadingParam>" + _tag("waypointHeadingMode", "followWayline")
                + "</wpml:globalWaypointHeadingParam>"
                + _tag("globalWaypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
                + _tag("globalUseStraightLine", 1)
                + _placemarks(wps, template=True) + "</Folder></Document></kml>\n")
    duration_s = length_m / speed + sum(w.hold_s for w in wps)
    waylines = (head + "<Document>" + config + "<Folder>" + _tag("templateId", 0)
                + _tag("executeHeightMode", "relativeToStartPoint") + _tag("waylineId", 0)
                + _tag("distance", _num(round(length_m, 1))) + _tag("duration", _num(round(duration_s, 1)))
                + _tag("autoFlightSpeed", _num(speed))
                + _placemarks(wps, template=False) + "</Folder></Document></kml>\n")
    return template, waylines


def _en(w: Waypoint) -> tuple[float, float, float]:
    return (w.east_m, w.north_m, w.up_m)


def wpml_kmz_bytes(mission: Mission, aircraft: str = "mini4pro") -> bytes:
    template, waylines = wpml_documents(mission, aircraft)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("wpmz/template.kml", template)
        z.writestr("wpmz/waylines.wpml", waylines)
    return buf.getvalue()


def write_wpml(mission: Mission, path: str | Path, aircraft: str = "mini4pro", force: bool = False) -> Path:
    """Write the DJI WPML KMZ; returns its path."""
    check_feasible(mission, force)
    atomic_write_bytes(Path(path), wpml_kmz_bytes(mission, aircraft))
    return Path(path)
