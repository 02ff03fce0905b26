"""Flying glue for the Fly screen: the commands it confirms, the HUD text, positions on the map,
the recording's path.

The flight itself is ``uvrsab_gcs.link``'s: the screen runs ``follow_mission`` (the same policy
as ``uvrsab fly``) in a worker; this module only turns what it reports (a ``TelemetrySnapshot``
and a ``MissionProgress``) into text and map positions.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from ..link import MissionProgress
from ..link.state import TelemetrySnapshot

COMMANDS = {
    "start": ("start", "Start the mission (arm and take off)?"),
    "pause": ("pause", "Pause the mission (hold position)?"),
    "resume": ("resume", "Resume the mission?"),
    "return": ("return_to_launch", "Return to launch now?"),
    "land": ("land", "Land here now?"),
}

GPS_FIX_NAMES = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}


def _known(value: float) -> bool:
    return not math.isnan(value)


def _fmt(value: float, spec: str, unit: str = "") -> str:
    return f"{value:{spec}}{unit}" if _known(value) else "—"


def _count(value: int | None, total: int) -> str:
    return f"{value if value is not None else '—'} of {total if total else '—'}"


def progress_text(progress: MissionProgress | None) -> str:
    """``waypoint 23/127 · item 44 of 245``: waypoints (the unit planned) first, the vehicle's items beside."""
    if progress is None:
        return "item — of —"
    wp = f"{progress.waypoint if progress.waypoint is not None else '—'}/{progress.waypoints or '—'}"
    return f"waypoint {wp} · item {_count(progress.item, progress.items)}"


def hud_lines(snap: TelemetrySnapshot | None, progress: MissionProgress | None = None) -> list[str]:
    """The HUD as text lines: altitude, speed, battery, GPS, flight mode, waypoint and item i of N."""
    if snap is None:
        return ["alt —  speed —", "battery —  GPS —", "mode —", progress_text(progress)]
    gps = GPS_FIX_NAMES.get(snap.gps_fix_type, str(snap.gps_fix_type))
    if snap.satellites:
        gps += f" {snap.satellites} sats"
    batt = _fmt(snap.battery_pct, ".0f", " %")
    if _known(snap.battery_v):
        batt += f" {snap.battery_v:.1f} V"
    state = "  ARMED" if snap.armed else "  disarmed"
    if snap.in_air:
        state += ", in air"
    if not snap.link_ok:
        state += "  LINK LOST"
    return [f"alt {_fmt(snap.alt_rel_m, '.1f', ' m')}  speed {_fmt(snap.ground_speed_m_s, '.1f', ' m/s')}",
            f"battery {batt}  GPS {gps}", f"mode {snap.flight_mode or '—'}{state}", progress_text(progress)]


def _latlon(lat: float, lon: float) -> tuple[float, float] | None:
    """(lat, lon) when known; ``None`` for NaN or 0, 0 (no fix yet)."""
    if not (_known(lat) and _known(lon)) or (lat == 0 and lon == 0):
        return None
    return float(lat), float(lon)


def _enu(lat: float, lon: float, frame) -> tuple[float, float] | None:
    ll = _latlon(lat, lon)
    if ll is None or frame is None:
        return None
    e, n, _ = frame.to_enu(ll[0], ll[1], frame.alt0_m)
    return float(e), float(n)


def snapshot_enu(snap: TelemetrySnapshot, frame) -> tuple[float, float] | None:
    """The vehicle's position in the frame's ENU metres, ``None`` before a fix."""
    return _enu(snap.lat, snap.lon, frame)


def home_enu(snap: TelemetrySnapshot, frame) -> tuple[float, float] | None:
    """The home the vehicle reports (HOME_POSITION), in the frame's ENU metres."""
    return _enu(snap.home_lat, snap.home_lon, frame)


def far_frame(snap: TelemetrySnapshot, site_frame, far_m: float):
    """A local frame at the vehicle when it is more than ``far_m`` from the site (or there is no
    site), so its track can be drawn in metres; ``None`` when the site's frame will do."""
    from ..geo import LocalFrame, haversine_m

    ll = _latlon(snap.lat, snap.lon)
    if ll is None:
        return None
    if site_frame is not None and float(haversine_m(site_frame.lat0_deg, site_frame.lon0_deg, *ll)) <= far_m:
        return None
    return LocalFrame(ll[0], ll[1], float(snap.alt_amsl_m) if _known(snap.alt_amsl_m) else 0.0)


def default_tlog_path(folder: str | Path, mode: str | None = None, now: float | None = None) -> Path:
    """``folder/flight-YYYYmmdd-HHMMSS[-mode].tlog`` (UTC)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now is None else now))
    return Path(folder).expanduser() / f"flight-{stamp}{'-' + mode if mode else ''}.tlog"
