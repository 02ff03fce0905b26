"""What the ground station knows about the vehicle, built from MAVLink messages (pure, no I/O).

``VehicleState.update(name, fields, t_s)`` takes a message by name with its fields as a dict
(MAVLink field names: what MAVSDK's MavlinkDirect delivers as JSON and what pymavlink's
``msg.to_dict()`` gives), so the live link, replay checks and tests all decode the same way.
``TlogWriter`` writes messages to a ``.tlog``: each MAVLink packet preceded by a big-endian
64-bit microsecond Unix timestamp, the format QGroundControl and Mission Planner record and
pymavlink reads.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pymavlink import mavutil

from ..rotations import quat_to_euler_deg
from .mavlink_adapter import flight_mode_name, mav  # noqa: F401  (flight_mode_name: this module's name for it)

MAV_AUTOPILOT_GENERIC = mav.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4 = mav.MAV_AUTOPILOT_PX4
MAV_TYPE_GCS = mav.MAV_TYPE_GCS
MAV_MODE_FLAG_SAFETY_ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
MAV_SYS_STATUS_PREARM_CHECK = mav.MAV_SYS_STATUS_PREARM_CHECK
MAV_LANDED_STATE_ON_GROUND = mav.MAV_LANDED_STATE_ON_GROUND
CAMERA_EVENT_MESSAGES = ("CAMERA_IMAGE_CAPTURED", "CAMERA_CAPTURE_STATUS", "VIDEO_STREAM_STATUS")


@dataclass
class TelemetrySnapshot:
    """One sample of the vehicle's state (NaN where not known yet).

    ``time_s`` is the ground station's Unix time when the snapshot was taken; ``mission_item``
    is the current item (0-based) of ``mission_count``; ``status_text`` is the latest text.
    """

    time_s: float = math.nan
    lat: float = math.nan
    lon: float = math.nan
    alt_rel_m: float = math.nan
    alt_amsl_m: float = math.nan
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    yaw_deg: float = math.nan
    gimbal_roll_deg: float = math.nan
    gimbal_pitch_deg: float = math.nan
    gimbal_yaw_deg: float = math.nan
    vel_north_m_s: float = math.nan
    vel_east_m_s: float = math.nan
    vel_down_m_s: float = math.nan
    ground_speed_m_s: float = math.nan
    battery_pct: float = math.nan
    battery_v: float = math.nan
    flight_mode: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    mission_item: int = -1
    mission_count: int = 0
    status_text: str = ""
    link_ok: bool = False
    last_message_age_s: float = math.inf
    gps_fix_type: int = 0
    satellites: int = 0
    home_lat: float = math.nan
    home_lon: float = math.nan
    home_alt_amsl_m: float = math.nan
    position_time_s: float = math.nan  # when the latest position message arrived

    def as_dict(self) -> dict:
        return asdict(self)


def _num(v, scale: float = 1.0) -> float:
    if v is None:
        return math.nan
    return float(v) * scale


@dataclass
class VehicleState:
    """Accumulates MAVLink messages into a ``TelemetrySnapshot`` plus mission bookkeeping."""

    snapshot: TelemetrySnapshot = field(default_factory=TelemetrySnapshot)
    autopilot: int = -1
    vehicle_type: int = -1
    system_id: int = 0
    last_message_s: float = math.nan
    items_reached: set = field(default_factory=set)
    status_texts: list = field(default_factory=list)
    camera_events: list = field(default_factory=list)  # dicts: t_s, kind, index, lat, lon, alt_rel_m
    sensors_present: int = 0
    sensors_health: int = 0
    home_ok: bool = False
    was_in_air: bool = False
    landed_state: int = 0

    def update(self, name: str, f: dict, t_s: float) -> None:
        """Take one message (its name and fields) received at Unix time ``t_s``."""
        s = self.snapshot
        self.last_message_s = t_s
        handler = getattr(self, "_on_" + name, None)
        if handler is not None:
            handler(f, t_s)
        s.time_s = t_s

    def _on_HEARTBEAT(self, f, t_s):
        if int(f.get("type", 0)) == MAV_TYPE_GCS:
            return
        self.autopilot = int(f.get("autopilot", 0))
        self.vehicle_type = int(f.get("type", 0))
        base = int(f.get("base_mode", 0))
        self.snapshot.armed = bool(base & MAV_MODE_FLAG_SAFETY_ARMED)
        self.snapshot.flight_mode = flight_mode_name(self.autopilot, base, int(f.get("custom_mode", 0)),
                                                     self.vehicle_type)

    def _on_GLOBAL_POSITION_INT(self, f, t_s):
        s = self.snapshot
        s.lat = _num(f.get("lat"), 1e-7)
        s.lon = _num(f.get("lon"), 1e-7)
        s.alt_amsl_m = _num(f.get("alt"), 1e-3)
        s.alt_rel_m = _num(f.get("relative_alt"), 1e-3)
        s.vel_north_m_s = _num(f.get("vx"), 0.01)
        s.vel_east_m_s = _num(f.get("vy"), 0.01)
        s.vel_down_m_s = _num(f.get("vz"), 0.01)
        s.ground_speed_m_s = math.hypot(s.vel_north_m_s, s.vel_east_m_s)
        s.position_time_s = t_s
        if not self._has_extended_state:  # no landed state reported: judge by height above home
            s.in_air = s.alt_rel_m > 1.0
            self.was_in_air = self.was_in_air or s.in_air

    _has_extended_state = False

    def _on_ATTITUDE(self, f, t_s):
        s = self.snapshot
        s.roll_deg = math.degrees(_num(f.get("roll")))
        s.pitch_deg = math.degrees(_num(f.get("pitch")))
        s.yaw_deg = math.degrees(_num(f.get("yaw")))

    def _on_GIMBAL_DEVICE_ATTITUDE_STATUS(self, f, t_s):
        q = f.get("q")
        if q and not any(v is None for v in q):
            r, p, y = quat_to_euler_deg(*(float(v) for v in q))
            s = self.snapshot
            s.gimbal_roll_deg, s.gimbal_pitch_deg, s.gimbal_yaw_deg = r, p, y

    def _on_MOUNT_STATUS(self, f, t_s):  # ArduPilot: centi-degrees
        s = self.snapshot
        s.gimbal_pitch_deg = _num(f.get("pointing_a"), 0.01)
        s.gimbal_roll_deg = _num(f.get("pointing_b"), 0.01)
        s.gimbal_yaw_deg = _num(f.get("pointing_c"), 0.01)

    def _on_SYS_STATUS(self, f, t_s):
        s = self.snapshot
        rem = f.get("battery_remaining")
        if rem is not None and int(rem) >= 0:
            s.battery_pct = float(rem)
        v = f.get("voltage_battery")
        if v is not None and int(v) not in (0, 65535):
            s.battery_v = float(v) / 1000.0
        self.sensors_present = int(f.get("onboard_control_sensors_present", 0) or 0)
        self.sensors_health = int(f.get("onboard_control_sensors_health", 0) or 0)

    def _on_BATTERY_STATUS(self, f, t_s):
        rem = f.get("battery_remaining")
        if rem is not None and int(rem) >= 0:
            self.snapshot.battery_pct = float(rem)

    def _on_GPS_RAW_INT(self, f, t_s):
        self.snapshot.gps_fix_type = int(f.get("fix_type", 0) or 0)
        self.snapshot.satellites = int(f.get("satellites_visible", 0) or 0)

    def _on_HOME_POSITION(self, f, t_s):
        s = self.snapshot
        s.home_lat = _num(f.get("latitude"), 1e-7)
        s.home_lon = _num(f.get("longitude"), 1e-7)
        s.home_alt_amsl_m = _num(f.get("altitude"), 1e-3)
        self.home_ok = True

    def _on_EXTENDED_SYS_STATE(self, f, t_s):
        self._has_extended_state = True
        self.landed_state = int(f.get("landed_state", 0) or 0)
        in_air = self.landed_state not in (0, MAV_LANDED_STATE_ON_GROUND)
        self.snapshot.in_air = in_air
        self.was_in_air = self.was_in_air or in_air

    def _on_VFR_HUD(self, f, t_s):
        s = self.snapshot
        if math.isnan(s.ground_speed_m_s):
            s.ground_speed_m_s = _num(f.get("groundspeed"))

    def _on_MISSION_CURRENT(self, f, t_s):
        self.snapshot.mission_item = int(f.get("seq", -1))
        total = f.get("total")
        if total not in (None, 0, 65535):
            self.snapshot.mission_count = int(total)

    def _on_MISSION_ITEM_REACHED(self, f, t_s):
        self.items_reached.add(int(f.get("seq", -1)))

    def _on_STATUSTEXT(self, f, t_s):
        text = f.get("text", "")
        if isinstance(text, bytes):
            text = text.decode("utf-8", "replace")
        text = str(text).rstrip("\x00")
        self.snapshot.status_text = text
        self.status_texts.append((t_s, int(f.get("severity", 6) or 6), text))
        del self.status_texts[:-200]

    def _on_CAMERA_IMAGE_CAPTURED(self, f, t_s):
        self.camera_events.append({
            "t_s": t_s, "kind": "photo", "index": int(f.get("image_index", -1)),
            "lat": _num(f.get("lat"), 1e-7), "lon": _num(f.get("lon"), 1e-7),
            "alt_amsl_m": _num(f.get("alt"), 1e-3), "alt_rel_m": _num(f.get("relative_alt"), 1e-3),
            "time_boot_ms": int(f.get("time_boot_ms", 0) or 0),
        })

    def _on_CAMERA_CAPTURE_STATUS(self, f, t_s):
        video = int(f.get("video_status", 0) or 0)
        if video and not self._video_on:
            self._video_on = True
            self.camera_events.append({"t_s": t_s, "kind": "video_start", "lat": self.snapshot.lat,
                                       "lon": self.snapshot.lon, "alt_rel_m": self.snapshot.alt_rel_m,
                                       "time_boot_ms": int(f.get("time_boot_ms", 0) or 0)})
        elif not video and self._video_on:
            self._video_on = False
            self.camera_events.append({"t_s": t_s, "kind": "video_stop", "lat": self.snapshot.lat,
                                       "lon": self.snapshot.lon, "alt_rel_m": self.snapshot.alt_rel_m,
                                       "time_boot_ms": int(f.get("time_boot_ms", 0) or 0)})

    _video_on = False

    def take(self, now_s: float, link_timeout_s: float) -> TelemetrySnapshot:
        """A copy of the snapshot as of ``now_s``; ``link_ok`` is False after ``link_timeout_s`` of silence."""
        s = TelemetrySnapshot(**asdict(self.snapshot))
        s.time_s = now_s
        s.last_message_age_s = now_s - self.last_message_s if not math.isnan(self.last_message_s) else math.inf
        s.link_ok = s.last_message_age_s <= link_timeout_s
        return s


def _message_args(cls, fields: dict) -> list:
    """Constructor arguments of pymavlink message class ``cls`` from MAVSDK-style fields: a
    missing field is 0 (or empty), a null float (NaN in MAVSDK's JSON) is NaN, text is bytes."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name in cls.fieldnames:
        t, n = types[name], lengths.get(name, 0)
        is_float = t in ("float", "double")
        v = fields.get(name)
        if t == "char":
            v = (v or "").encode("utf-8") if not isinstance(v, bytes) else v
        elif n:
            v = list(v) if isinstance(v, (list, tuple)) else []
            v = [(math.nan if is_float else 0) if x is None else x for x in v[:n]]
            v += [0] * (n - len(v))
        elif v is None:
            v = math.nan if (is_float and name in fields) else 0
        args.append(v)
    return args


class TlogWriter:
    """Writes MAVLink messages to a ``.tlog`` (8-byte big-endian microsecond timestamp + packet).

    Messages given as fields (MavlinkDirect JSON) are packed again with pymavlink's MAVLink 2
    ArduPilot dialect (a superset of common); the source system and component are kept, the
    sequence number is the writer's own. The file is written to ``PATH.part`` and renamed on
    ``close()``, so a recording is either complete or absent."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.name + ".part")
        self._f = open(self._tmp, "wb")
        self._mav = mav.MAVLink(None)
        self._mav.robust_parsing = True
        self.count = 0
        self.skipped = 0

    def write_packet(self, t_s: float, packet: bytes) -> None:
        self._f.write(struct.pack(">Q", int(t_s * 1e6)) + packet)
        self.count += 1

    def write_fields(self, t_s: float, message_id: int, fields: dict, system_id: int, component_id: int) -> bool:
        """Pack and write one message; False (and counted in ``skipped``) if pymavlink cannot pack it."""
        cls = mav.mavlink_map.get(int(message_id))
        if cls is None:
            self.skipped += 1
            return False
        try:
            msg = cls(*_message_args(cls, fields))
            self._mav.srcSystem = int(system_id)
            self._mav.srcComponent = int(component_id)
            buf = msg.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
        except Exception:  # a field pymavlink cannot represent: keep recording the rest
            self.skipped += 1
            return False
        self.write_packet(t_s, buf)
        return True

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> Path | None:
        """Finish the file; the final path, or None if nothing was recorded."""
        if self._f.closed:
            return self.path if self.path.exists() else None
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        if self.count == 0:
            self._tmp.unlink(missing_ok=True)
            return None
        os.replace(self._tmp, self.path)
        return self.path


def read_tlog_positions(path: str | Path) -> list[dict]:
    """GLOBAL_POSITION_INT of a ``.tlog`` as dicts (t_s, lat, lon, alt_amsl_m, alt_rel_m)."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while True:
            msg = conn.recv_match(type="GLOBAL_POSITION_INT")
            if msg is None:
                break
            out.append({"t_s": float(msg._timestamp), "lat": msg.lat * 1e-7, "lon": msg.lon * 1e-7,
                        "alt_amsl_m": msg.alt * 1e-3, "alt_rel_m": msg.relative_alt * 1e-3,
                        "system_id": msg.get_srcSystem()})
    finally:
        conn.close()
    return out
