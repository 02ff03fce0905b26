"""Exports: the MAVLink mission items the link uploads, QGC ``.plan``, QGC WPL 110 and KML.

MAVLink mapping (MISSION_ITEM_INT, what MAVSDK's ``mission_raw`` uploads and what the simulated
vehicle interprets). Positions use ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (x, y = lat, lon in
degE7 integers, z = metres above home); commands use ``MAV_FRAME_MISSION`` with x = y = 0.

====  ==================================  =============================================================
seq   command                             fields
====  ==================================  =============================================================
0     ``MAV_CMD_NAV_TAKEOFF``             x, y = home; z = the first waypoint's altitude; param4 NaN
then, for each waypoint in order:
\\     ``MAV_CMD_NAV_WAYPOINT``            param1 hold s, param2 acceptance radius m, param3 0,
                                          param4 yaw deg clockwise from north (NaN: the autopilot's
                                          own heading, i.e. keep/towards the next waypoint), x, y, z
\\     ``MAV_CMD_DO_CHANGE_SPEED``         when the speed changes: param1 1 (ground speed), param2 m/s,
                                          param3 -1 (throttle unchanged). The speed applies from this
                                          waypoint on (to the leg leaving it).
\\     ``MAV_CMD_DO_MOUNT_CONTROL``        when the gimbal pitch changes: param1 pitch deg (0 forward,
                                          -90 down), param2 roll 0, param3 yaw 0, z 2 (MAVLink targeting);
                                          or, with ``gimbal="manager"``, ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW``
                                          param1 pitch, param2 yaw 0 (relative to the vehicle), param3/4
                                          NaN rates, x flags 0, z gimbal id 0
\\     ``MAV_CMD_IMAGE_START_CAPTURE``     ``photo``: one photo at the waypoint: param2 interval 0, param3
                                          1 image, param4 sequence number (1, 2, ...)
\\     ``MAV_CMD_VIDEO_START_CAPTURE``     ``start_video``: param1 stream 0 (all), param2 0
\\     ``MAV_CMD_VIDEO_STOP_CAPTURE``      ``stop_video``: param1 stream 0
\\     ``MAV_CMD_DO_SET_CAM_TRIGG_DIST``   ``photo_distance``: param1 distance m, param3 1 (one photo now);
                                          ``stop_photo_distance``: param1 0
last  ``MAV_CMD_NAV_RETURN_TO_LAUNCH``
====  ==================================  =============================================================

The commands after a NAV_WAYPOINT run when it is reached, in the order listed. The geofence is
uploaded separately (``mission_type`` 1): one ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` per
vertex, param1 the vertex count, frame ``MAV_FRAME_GLOBAL_INT``.

QGC ``.plan`` files hold the same items as ``SimpleItem`` s (frame ``MAV_FRAME_GLOBAL_RELATIVE_ALT``
with lat/lon in degrees in params 5 and 6, as QGroundControl writes them), so QGC and MAVSDK's
``import_qgroundcontrol_mission`` both read them; ``geoFence`` and ``plannedHomePosition`` are
filled. QGC WPL 110 (``.waypoints``) lists home as line 0, then the items.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from uvrsab_gcs.dataset import atomic_write_bytes, read_json_file
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame

from .model import Home, Mission, Waypoint

NAN = float("nan")
FRAME_POS = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_CMD = mav.MAV_FRAME_MISSION
FRAME_FENCE = mav.MAV_FRAME_GLOBAL_INT
NAV_COMMANDS = (mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                mav.MAV_CMD_NAV_LAND)
POSITION_COMMANDS = (mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LAND)


@dataclass
class MavlinkItem:
    """One MISSION_ITEM_INT (field names and meaning as MAVSDK's ``mission_raw.MissionItem``)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # lat * 1e7 for positions
    y: int  # lon * 1e7
    z: float  # metres above home for positions
    mission_type: int = 0  # 0 mission, 1 fence

    def as_dict(self) -> dict:
        return asdict(self)

    def same_as(self, other: "MavlinkItem", tol: float = 1e-4) -> bool:
        """Equal, with NaN equal to NaN and floats within ``tol``."""
        for k in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            if int(getattr(self, k)) != int(getattr(other, k)):
                return False
        for k in ("param1", "param2", "param3", "param4", "z"):
            a, b = float(getattr(self, k)), float(getattr(other, k))
            if math.isnan(a) != math.isnan(b) or (not math.isnan(a) and abs(a - b) > tol):
                return False
        return True


def _e7(deg: float) -> int:
    return int(round(float(deg) * 1e7))


def _cmd(command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0) -> MavlinkItem:
    return MavlinkItem(0, FRAME_CMD, command, 0, 1, float(p1), float(p2), float(p3), float(p4), int(x), int(y), float(z))


def _home_latlon(mission: Mission) -> tuple[float, float]:
    if mission.home is not None and mission.home.has_wgs84:
        return float(mission.home.lat), float(mission.home.lon)
    w = mission.waypoints[0]
    return w.lat, w.lon


def mavlink_items(mission: Mission, gimbal: str = "mount") -> list[MavlinkItem]:
    """The mission as MAVLink mission items, in upload order (see the module docstring)."""
    if gimbal not in ("mount", "manager"):
        raise ValueError("gimbal must be 'mount' or 'manager'")
    if not mission.waypoints:
        raise UserError("the mission has no waypoints to export")
    items: list[MavlinkItem] = []
    hlat, hlon = _home_latlon(mission)
    w0 = mission.waypoints[0]
    items.append(MavlinkItem(0, FRAME_POS, mav.MAV_CMD_NAV_TAKEOFF, 1, 1, 0.0, 0.0, 0.0, NAN,
                             _e7(hlat), _e7(hlon), float(w0.alt_rel_m)))
    speed = None
    pitch = None
    photo_seq = 0
    for w in mission.waypoints:
        yaw = NAN if w.yaw_deg is None else float(w.yaw_deg)
        items.append(MavlinkItem(0, FRAME_POS, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, float(w.hold_s),
                                 float(w.acceptance_radius_m), 0.0, yaw, _e7(w.lat), _e7(w.lon), float(w.alt_rel_m)))
        if w.speed_m_s is not None and (speed is None or abs(w.speed_m_s - speed) > 1e-6):
            items.append(_cmd(mav.MAV_CMD_DO_CHANGE_SPEED, mav.SPEED_TYPE_GROUNDSPEED, w.speed_m_s, -1.0, 0.0))
            speed = w.speed_m_s
        if w.gimbal_pitch_deg is not None and (pitch is None or abs(w.gimbal_pitch_deg - pitch) > 1e-6):
            if gimbal == "mount":
                items.append(_cmd(mav.MAV_CMD_DO_MOUNT_CONTROL, w.gimbal_pitch_deg, 0.0, 0.0, 0.0,
                                  z=mav.MAV_MOUNT_MODE_MAVLINK_TARGETING))
            else:
                items.append(_cmd(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, w.gimbal_pitch_deg, 0.0, NAN, NAN))
            pitch = w.gimbal_pitch_deg
        if w.photo:
            photo_seq += 1
            items.append(_cmd(mav.MAV_CMD_IMAGE_START_CAPTURE, 0.0, 0.0, 1.0, photo_seq))
        if w.camera_action == "start_video":
            items.append(_cmd(mav.MAV_CMD_VIDEO_START_CAPTURE, 0.0, 0.0))
        elif w.camera_action == "stop_video":
            items.append(_cmd(mav.MAV_CMD_VIDEO_STOP_CAPTURE, 0.0))
        elif w.camera_action == "photo_distance":
            items.append(_cmd(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, w.photo_distance_m or 0.0, 0.0, 1.0))
        elif w.camera_action == "stop_photo_distance":
            items.append(_cmd(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 0.0, 0.0, 0.0))
    items.append(_cmd(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    for i, it in enumerate(items):
        it.seq = i
    return items


def geofence_items(mission: Mission) -> list[MavlinkItem]:
    """The inclusion geofence polygon as fence items (``mission_type`` 1)."""
    pts = mission.geofence
    n = len(pts)
    if n and n < 3:
        raise UserError(f"the geofence needs at least 3 vertices, has {n}")
    return [MavlinkItem(i, FRAME_FENCE, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, float(n), 0.0, 0.0,
                        0.0, _e7(lat), _e7(lon), 0.0, mav.MAV_MISSION_TYPE_FENCE)
            for i, (lat, lon) in enumerate(pts)]


def _frame_for(template: Mission | None, items) -> tuple[LocalFrame, np.ndarray]:
    """The ENU frame to place imported positions in, and home's ENU position in it."""
    if template is not None and template.site:
        from uvrsab_gcs.site import site_from_geojson

        frame = site_from_geojson(template.site).frame
        h = template.home
        if h is None or not h.has_enu:
            return frame, np.zeros(3)
        return frame, np.array([h.east_m, h.north_m, h.up_m or 0.0], float)
    if template is not None and template.home and template.home.has_wgs84:
        h = template.home
        frame = LocalFrame(float(h.lat), float(h.lon), float(h.alt_amsl_m or 0.0))
        return frame, np.zeros(3)
    take = next((it for it in items if int(_get(it, "command")) == mav.MAV_CMD_NAV_TAKEOFF), None)
    first = take or next((it for it in items if int(_get(it, "command")) in POSITION_COMMANDS), None)
    if first is None:
        raise UserError("the mission items hold no position")
    return LocalFrame(_get(first, "x") / 1e7, _get(first, "y") / 1e7, 0.0), np.zeros(3)


def _get(it, key):
    return it[key] if isinstance(it, dict) else getattr(it, key)


def mission_from_mavlink_items(items, template: Mission | None = None) -> list[Waypoint]:
    """Waypoints back from mission items (``MavlinkItem``, MAVSDK ``MissionItem`` or dicts).

    Speed and gimbal pitch carry forward from the last change; ``photo`` and the camera actions
    belong to the waypoint they follow. ENU positions are in ``template``'s site frame when it has
    one, else in a frame at home (the takeoff item). ``segment`` is not carried by MAVLink.
    """
    items = [it for it in items if int(_get(it, "mission_type") if _has(it, "mission_type") else 0) == 0]
    frame, home = _frame_for(template, items)
    wps: list[Waypoint] = []
    speed = pitch = None
    for it in items:
        cmd = int(_get(it, "command"))
        p = [float(_get(it, f"param{i}")) for i in range(1, 5)]
        if cmd == mav.MAV_CMD_NAV_WAYPOINT:
            lat, lon, alt = _get(it, "x") / 1e7, _get(it, "y") / 1e7, float(_get(it, "z"))
            up = alt + home[2]
            e, n, _ = frame.to_enu(lat, lon, frame.alt0_m + up)
            wps.append(Waypoint(lat=lat, lon=lon, alt_rel_m=alt, east_m=float(e), north_m=float(n), up_m=up,
                                yaw_deg=None if math.isnan(p[3]) else p[3], gimbal_pitch_deg=pitch,
                                speed_m_s=speed, acceptance_radius_m=p[1], hold_s=p[0]))
            continue
        if not wps:
            continue
        w = wps[-1]
        if cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            speed = w.speed_m_s = p[1]
        elif cmd in (mav.MAV_CMD_DO_MOUNT_CONTROL, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW):
            pitch = w.gimbal_pitch_deg = p[0]
        elif cmd == mav.MAV_CMD_IMAGE_START_CAPTURE:
            w.photo = True
        elif cmd == mav.MAV_CMD_VIDEO_START_CAPTURE:
            w.camera_action = "start_video"
        elif cmd == mav.MAV_CMD_VIDEO_STOP_CAPTURE:
            w.camera_action = "stop_video"
        elif cmd == mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST:
            if p[0] > 0:
                w.camera_action, w.photo_distance_m = "photo_distance", p[0]
            else:
                w.camera_action = "stop_photo_distance"
    return wps


def _has(it, key) -> bool:
    return key in it if isinstance(it, dict) else hasattr(it, key)


# ---------------------------------------------------------------------------------------------
# QGroundControl .plan


def _qgc_item(it: MavlinkItem, jump_id: int) -> dict:
    def num(v):
        v = float(v)
        return None if math.isnan(v) else v

    if it.command in POSITION_COMMANDS:
        lat, lon, alt = it.x / 1e7, it.y / 1e7, float(it.z)
        return {"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": 1, "autoContinue": bool(it.autocontinue),
                "command": it.command, "doJumpId": jump_id, "frame": mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                "params": [num(it.param1), num(it.param2), num(it.param3), num(it.param4), lat, lon, alt],
                "type": "SimpleItem"}
    return {"autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": jump_id, "frame": it.frame,
            "params": [num(it.param1), num(it.param2), num(it.param3), num(it.param4), float(it.x), float(it.y),
                       num(it.z)],
            "type": "SimpleItem"}


def qgc_plan_dict(mission: Mission, firmware: str = "px4") -> dict:
    """The QGC ``.plan`` JSON object (fileType Plan, version 1, SimpleItems only)."""
    fw = {"px4": mav.MAV_AUTOPILOT_PX4, "ardupilot": mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
          "generic": mav.MAV_AUTOPILOT_GENERIC}
    if firmware not in fw:
        raise UserError(f"firmware must be one of {', '.join(fw)}, got {firmware!r}")
    items = mavlink_items(mission)
    hlat, hlon = _home_latlon(mission)
    h_alt = float(mission.home.alt_amsl_m or 0.0) if mission.home else 0.0
    cruise = (mission.summary.extra.get("speed_m_s") if mission.summary else None) or 5.0
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "uvrsab",
        "mission": {
            "version": 2,
            "firmwareType": fw[firmware],
            "vehicleType": mav.MAV_TYPE_QUADROTOR,
            "cruiseSpeed": float(cruise),
            "hoverSpeed": float(cruise),
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [hlat, hlon, h_alt],
            "items": [_qgc_item(it, i + 1) for i, it in enumerate(items)],
        },
        "geoFence": {"version": 2, "circles": [],
                     "polygons": ([{"inclusion": True, "polygon": [[float(a), float(b)] for a, b in mission.geofence],
                                    "version": 1}] if len(mission.geofence) >= 3 else [])},
        "rallyPoints": {"version": 2, "points": []},
        "uvrsab": {"mode": mission.mode, "buildings": mission.buildings},
    }


def write_qgc_plan(mission: Mission, path: str | Path, firmware: str = "px4") -> Path:
    """Write a QGroundControl ``.plan`` file atomically."""
    path = Path(path)
    text = json.dumps(qgc_plan_dict(mission, firmware), indent=2, allow_nan=False)
    atomic_write_bytes(path, (text + "\n").encode())
    return path


def plan_items(plan: dict, source: str | None = None) -> list[MavlinkItem]:
    """Mission items of a QGC plan dict (SimpleItems; complex items are refused)."""
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise UserError("not a QGroundControl plan (fileType is not 'Plan')", source)
    raw = (plan.get("mission") or {}).get("items")
    if not isinstance(raw, list):
        raise UserError("QGC plan has no mission items", source)
    out = []
    for i, q in enumerate(raw):
        if q.get("type") != "SimpleItem":
            raise UserError(f"QGC plan item {i} is a {q.get('type')!r}; only SimpleItems are supported "
                            "(convert survey/structure scans to waypoints in QGC first)", source)
        try:
            prm = [NAN if v is None else float(v) for v in q["params"]]
            cmd, frame = int(q["command"]), int(q["frame"])
        except (KeyError, TypeError, ValueError):
            raise UserError(f"QGC plan item {i} is malformed (needs command, frame, 7 params)", source) from None
        if len(prm) != 7:
            raise UserError(f"QGC plan item {i} has {len(prm)} params, not 7", source)
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            x, y, frame = _e7(prm[4]), _e7(prm[5]), FRAME_POS
        else:
            x, y = int(round(0.0 if math.isnan(prm[4]) else prm[4])), int(round(0.0 if math.isnan(prm[5]) else prm[5]))
        out.append(MavlinkItem(i, frame, cmd, 1 if i == 0 else 0, 1 if q.get("autoContinue", True) else 0,
                               prm[0], prm[1], prm[2], prm[3], x, y, prm[6]))
    return out


def read_qgc_plan(path: str | Path, template: Mission | None = None) -> Mission:
    """A mission from a QGC ``.plan`` (SimpleItems); ``template`` gives the site frame and metadata."""
    path = Path(path)
    plan = read_json_file(path, "QGC plan file")
    items = plan_items(plan, str(path))
    meta = plan.get("uvrsab") or {}
    mission_d = plan.get("mission") or {}
    home_pos = mission_d.get("plannedHomePosition") or [items[0].x / 1e7, items[0].y / 1e7, 0.0]
    if template is None:
        home = Home(lat=float(home_pos[0]), lon=float(home_pos[1]), alt_amsl_m=float(home_pos[2] or 0.0),
                    east_m=0.0, north_m=0.0, up_m=0.0)
        base = Mission(mode=meta.get("mode", "roof"), waypoints=[], buildings=list(meta.get("buildings", [])),
                       home=home)
    else:
        base = replace(template, waypoints=[], violations=[])
    base.waypoints = mission_from_mavlink_items(items, base)
    fences = (plan.get("geoFence") or {}).get("polygons") or []
    incl = next((p for p in fences if p.get("inclusion", True)), None)
    base.geofence = [[float(a), float(b)] for a, b in incl["polygon"]] if incl else []
    return base


# ---------------------------------------------------------------------------------------------
# QGC WPL 110


def wpl_text(mission: Mission) -> str:
    """QGC WPL 110 text: line 0 home (absolute altitude), then the mission items."""
    hlat, hlon = _home_latlon(mission)
    h_alt = float(mission.home.alt_amsl_m or 0.0) if mission.home else 0.0
    rows = [f"0\t1\t{mav.MAV_FRAME_GLOBAL}\t{mav.MAV_CMD_NAV_WAYPOINT}\t0\t0\t0\t0\t{hlat:.8f}\t{hlon:.8f}\t{h_alt:.3f}\t1"]
    for it in mavlink_items(mission):
        if it.command in POSITION_COMMANDS:
            frame, x, y = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, f"{it.x / 1e7:.8f}", f"{it.y / 1e7:.8f}"
        else:
            frame, x, y = it.frame, f"{it.x}", f"{it.y}"
        p = "\t".join(_wpl_num(v) for v in (it.param1, it.param2, it.param3, it.param4))
        rows.append(f"{it.seq + 1}\t0\t{frame}\t{it.command}\t{p}\t{x}\t{y}\t{_wpl_num(it.z)}\t{it.autocontinue}")
    return "QGC WPL 110\n" + "\n".join(rows) + "\n"


def _wpl_num(v: float) -> str:
    v = float(v)
    return "nan" if math.isnan(v) else f"{v:.6f}"


def write_wpl(mission: Mission, path: str | Path) -> Path:
    """Write a QGC WPL 110 ``.waypoints`` file atomically."""
    path = Path(path)
    atomic_write_bytes(path, wpl_text(mission).encode())
    return path


def read_wpl(path: str | Path) -> tuple[list[float], list[MavlinkItem]]:
    """(home [lat, lon, alt_amsl], mission items) of a QGC WPL 110 file."""
    path = Path(path)
    if not path.is_file():
        raise UserError("waypoint file not found", path)
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise UserError("not a QGC WPL 110 file (first line)", path)
    home, items = None, []
    for ln_no, ln in enumerate(lines[1:], start=2):
        f = ln.split("\t")
        if len(f) != 12:
            raise UserError(f"line {ln_no}: expected 12 tab-separated fields, got {len(f)}", path)
        try:
            idx, frame, cmd = int(f[0]), int(f[2]), int(f[3])
            prm = [float(v) for v in f[4:8]]
            x, y, z, auto = float(f[8]), float(f[9]), float(f[10]), int(f[11])
        except ValueError:
            raise UserError(f"line {ln_no}: a field is not a number", path) from None
        if idx == 0:
            home = [x, y, z]
            continue
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            xi, yi, frame = _e7(x), _e7(y), FRAME_POS
        else:
            xi, yi = int(x), int(y)
        items.append(MavlinkItem(idx - 1, frame, cmd, 1 if idx == 1 else 0, auto, *prm, xi, yi, z))
    return home or [], items


# ---------------------------------------------------------------------------------------------
# KML


def kml_text(mission: Mission, site) -> str:
    """KML for a Google Earth preview: the path (relative to ground), the building footprints
    (extruded to their height), the clearance buffers and the photo positions."""
    ns = "http://www.opengis.net/kml/2.2"
    ET.register_namespace("", ns)
    q = lambda t: f"{{{ns}}}{t}"  # noqa: E731
    root = ET.Element(q("kml"))
    doc = ET.SubElement(root, q("Document"))
    ET.SubElement(doc, q("name")).text = f"uvrsab {mission.mode} mission ({', '.join(mission.buildings)})"
    for sid, color, width, fill in (("path", "ff00ffff", "2", None), ("building", "ff0000ff", "1", "7f0000ff"),
                                    ("buffer", "ff00a5ff", "1", "3300a5ff"), ("photo", "ffffffff", "1", None)):
        st = ET.SubElement(doc, q("Style"), id=sid)
        ls = ET.SubElement(st, q("LineStyle"))
        ET.SubElement(ls, q("color")).text = color
        ET.SubElement(ls, q("width")).text = width
        if fill:
            ps = ET.SubElement(st, q("PolyStyle"))
            ET.SubElement(ps, q("color")).text = fill

    def placemark(folder, name, style):
        pm = ET.SubElement(folder, q("Placemark"))
        ET.SubElement(pm, q("name")).text = name
        ET.SubElement(pm, q("styleUrl")).text = f"#{style}"
        return pm

    def polygon(pm, ring_lonlat, alt=None):
        poly = ET.SubElement(pm, q("Polygon"))
        if alt is not None:
            ET.SubElement(poly, q("extrude")).text = "1"
            ET.SubElement(poly, q("altitudeMode")).text = "relativeToGround"
        outer = ET.SubElement(ET.SubElement(poly, q("outerBoundaryIs")), q("LinearRing"))
        ET.SubElement(outer, q("coordinates")).text = " ".join(
            f"{lo:.8f},{la:.8f},{alt or 0.0:.2f}" for lo, la in ring_lonlat)

    f_path = ET.SubElement(doc, q("Folder"))
    ET.SubElement(f_path, q("name")).text = "flight path"
    pm = placemark(f_path, "path", "path")
    ls = ET.SubElement(pm, q("LineString"))
    ET.SubElement(ls, q("altitudeMode")).text = "relativeToGround"
    ET.SubElement(ls, q("coordinates")).text = " ".join(
        f"{w.lon:.8f},{w.lat:.8f},{w.up_m:.2f}" for w in mission.waypoints)
    n_photo = 0
    for i, w in enumerate(mission.waypoints):
        if w.photo:
            n_photo += 1
            pp = placemark(f_path, f"photo {n_photo} (waypoint {i})", "photo")
            pt = ET.SubElement(pp, q("Point"))
            ET.SubElement(pt, q("altitudeMode")).text = "relativeToGround"
            ET.SubElement(pt, q("coordinates")).text = f"{w.lon:.8f},{w.lat:.8f},{w.up_m:.2f}"
    f_b = ET.SubElement(doc, q("Folder"))
    ET.SubElement(f_b, q("name")).text = "buildings"
    clearance = float((mission.settings or {}).get("min_clearance_m") or 0.0)
    for b in site.buildings.values():
        pm = placemark(f_b, b.name, "building")
        xy = np.asarray(b.footprint_enu.exterior.coords)
        lat, lon, _ = site.frame.to_wgs84(xy[:, 0], xy[:, 1], 0.0)
        polygon(pm, list(zip(lon, lat)), alt=b.height_m)
        if clearance > 0:
            buf = np.asarray(b.footprint_enu.buffer(clearance, quad_segs=4).exterior.coords)
            lat, lon, _ = site.frame.to_wgs84(buf[:, 0], buf[:, 1], 0.0)
            polygon(placemark(f_b, f"{b.name} clearance {clearance:.1f} m", "buffer"), list(zip(lon, lat)))
    if len(mission.geofence) >= 3:
        ring = [(lo, la) for la, lo in mission.geofence] + [(mission.geofence[0][1], mission.geofence[0][0])]
        polygon(placemark(doc, "geofence", "buffer"), ring)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_kml(mission: Mission, site, path: str | Path) -> Path:
    """Write the KML preview atomically."""
    path = Path(path)
    atomic_write_bytes(path, kml_text(mission, site).encode())
    return path
