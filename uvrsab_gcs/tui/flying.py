"""Flying glue for the Fly screen: connect, upload, commands, telemetry text, recording path.

Every call goes to ``uvrsab_gcs.link`` (the same ``Link`` that ``uvrsab fly`` uses). Telemetry
snapshots are read by field name, so the HUD shows whatever the link reports.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..errors import UserError

COMMANDS = {
    "start": ("start", "Start the mission (arm and take off)?"),
    "pause": ("pause", "Pause the mission (hold position)?"),
    "resume": ("resume", "Resume the mission?"),
    "return": ("return_to_launch", "Return to launch now?"),
    "land": ("land", "Land here now?"),
}


def link_module():
    try:
        from .. import link
    except ImportError as exc:
        raise UserError(f"the MAVSDK link is not available ({exc})") from None
    return link


GPS_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}


def field(obj, *names, default=None):
    """The first of ``names`` that ``obj`` (object or dict) has, not ``None`` and not NaN."""
    for name in names:
        value = obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        return value
    return default


def _fmt(value, spec: str, unit: str = "") -> str:
    if value is None:
        return "—"
    try:
        return f"{value:{spec}}{unit}"
    except (TypeError, ValueError):
        return str(value)


def item_of(snap, total_items: int | None = None) -> tuple[int | None, int | None]:
    """(current item counted from 1, number of items); ``None`` where not known.

    ``TelemetrySnapshot.mission_item`` is 0-based and -1 before a mission is known.
    """
    current = field(snap, "mission_item")
    total = field(snap, "mission_count") or total_items
    if current is None or int(current) < 0:
        return None, total
    current = int(current) + 1
    return (min(current, total) if total else current), total


def hud_lines(snap, total_items: int | None = None) -> list[str]:
    """The HUD as text lines: altitude, speed, battery, GPS, flight mode, mission item i of N."""
    if snap is None:
        return ["alt —  speed —", "battery —  GPS —", "mode —", "item — of —"]
    alt = field(snap, "alt_rel_m")
    speed = field(snap, "ground_speed_m_s")
    batt = field(snap, "battery_pct")
    volts = field(snap, "battery_v")
    fix = field(snap, "gps_fix_type")
    sats = field(snap, "satellites")
    mode = field(snap, "flight_mode")
    armed = field(snap, "armed")
    in_air = field(snap, "in_air")
    current, total = item_of(snap, total_items)
    gps = GPS_FIX_NAMES.get(int(fix), str(fix)) if fix is not None else "—"
    if sats:
        gps += f" {sats} sats"
    batt_txt = _fmt(batt, ".0f", " %")
    if volts is not None:
        batt_txt += f" {volts:.1f} V"
    state = "" if armed is None else ("  ARMED" if armed else "  disarmed")
    if in_air:
        state += ", in air"
    link = field(snap, "link_ok")
    if link is False:
        state += "  LINK LOST"
    item = f"item {current if current is not None else '—'} of {total if total else '—'}"
    return [f"alt {_fmt(alt, '.1f', ' m')}  speed {_fmt(speed, '.1f', ' m/s')}",
            f"battery {batt_txt}  GPS {gps}", f"mode {mode or '—'}{state}", item]


def snapshot_enu(snap, frame) -> tuple[float, float] | None:
    """The vehicle's position in the site's ENU frame (metres), from ENU fields or lat/lon."""
    e, n = field(snap, "east_m"), field(snap, "north_m")
    if e is not None and n is not None:
        return float(e), float(n)
    lat, lon = field(snap, "lat"), field(snap, "lon")
    if lat is None or lon is None or frame is None or (lat == 0 and lon == 0):  # 0, 0: no fix yet
        return None
    ee, nn, _ = frame.to_enu(lat, lon, frame.alt0_m)
    return float(ee), float(nn)


def default_tlog_path(folder: str | Path, mode: str | None = None, now: float | None = None) -> Path:
    """``folder/flight-YYYYmmdd-HHMMSS[-mode].tlog`` (UTC)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now is None else now))
    return Path(folder).expanduser() / f"flight-{stamp}{'-' + mode if mode else ''}.tlog"


def health_now(link):
    """The link's health from what it has heard so far (no waiting)."""
    return link_module().health_from_state(link.state, time.time(), link.link_timeout_s)


def mission_finished(link) -> bool:
    """The vehicle flew through its last item and is on the ground again."""
    count = getattr(link, "uploaded_count", 0)
    return bool(count) and link_module().mission_complete(link.state, count)


def reset_progress(link) -> None:
    """Forget items reached on an earlier flight, so a new start is followed from zero."""
    link.state.items_reached.clear()
    link.state.was_in_air = False


def far_frame(snap, site_frame, far_m: float):
    """A local frame at the vehicle when it is more than ``far_m`` from the site (or there is no
    site), so its track can be drawn in metres; ``None`` when the site's frame will do."""
    from ..geo import LocalFrame, haversine_m

    lat, lon = field(snap, "lat"), field(snap, "lon")
    if lat is None or lon is None or (lat == 0 and lon == 0):
        return None
    if site_frame is not None and float(haversine_m(site_frame.lat0_deg, site_frame.lon0_deg, lat, lon)) <= far_m:
        return None
    return LocalFrame(float(lat), float(lon), float(field(snap, "alt_amsl_m", default=0.0)))


def home_enu(snap, frame) -> tuple[float, float] | None:
    """The home the vehicle reports (HOME_POSITION), in the frame's ENU metres."""
    lat, lon = field(snap, "home_lat"), field(snap, "home_lon")
    if lat is None or lon is None or frame is None or (lat == 0 and lon == 0):
        return None
    e, n, _ = frame.to_enu(lat, lon, frame.alt0_m)
    return float(e), float(n)
