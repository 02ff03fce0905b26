"""Flying glue for the Fly screen: connect, upload, commands, telemetry text, recording path.

Every call goes to ``uvrsab_gcs.link`` (the same ``Link`` that ``uvrsab fly`` uses). Telemetry
snapshots are read by field name, so the HUD shows whatever the link reports.
"""

from __future__ import annotations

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


def field(obj, *names, default=None):
    """The first of ``names`` that ``obj`` (object or dict) has and is not ``None``."""
    for name in names:
        value = obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)
        if value is not None:
            return value
    return default


def _fmt(value, spec: str, unit: str = "") -> str:
    if value is None:
        return "—"
    try:
        return f"{value:{spec}}{unit}"
    except (TypeError, ValueError):
        return str(value)


def hud_lines(snap, total_items: int | None = None) -> list[str]:
    """The HUD as text lines: altitude, speed, battery, GPS, flight mode, mission item i of N."""
    if snap is None:
        return ["alt —  speed —", "battery —  GPS —", "mode —", "item — of —"]
    alt = field(snap, "alt_rel_m", "relative_altitude_m", "altitude_m")
    speed = field(snap, "ground_speed_m_s", "speed_m_s", "groundspeed_m_s")
    batt = field(snap, "battery_pct", "battery_percent", "battery_remaining_pct")
    volts = field(snap, "battery_v", "voltage_v")
    fix = field(snap, "gps_fix", "fix_type", "gps")
    sats = field(snap, "satellites", "num_satellites", "gps_satellites")
    mode = field(snap, "flight_mode", "mode")
    armed = field(snap, "armed")
    current = field(snap, "mission_current", "mission_item", "current_item")
    total = field(snap, "mission_total", "mission_count", "total_items", default=total_items)
    gps = str(fix) if fix is not None else "—"
    if sats is not None:
        gps += f" ({sats} sats)"
    batt_txt = _fmt(batt, ".0f", " %")
    if volts is not None:
        batt_txt += f" {volts:.1f} V"
    arm = "" if armed is None else ("  ARMED" if armed else "  disarmed")
    item = f"item {current if current is not None else '—'} of {total if total is not None else '—'}"
    return [f"alt {_fmt(alt, '.1f', ' m')}  speed {_fmt(speed, '.1f', ' m/s')}",
            f"battery {batt_txt}  GPS {gps}", f"mode {mode or '—'}{arm}", item]


def snapshot_enu(snap, frame) -> tuple[float, float] | None:
    """The vehicle's position in the site's ENU frame (metres), from ENU fields or lat/lon."""
    e, n = field(snap, "east_m"), field(snap, "north_m")
    if e is not None and n is not None:
        return float(e), float(n)
    lat, lon = field(snap, "lat", "lat_deg", "latitude_deg"), field(snap, "lon", "lon_deg", "longitude_deg")
    if lat is None or lon is None or frame is None:
        return None
    ee, nn, _ = frame.to_enu(lat, lon, frame.alt0_m)
    return float(ee), float(nn)


def default_tlog_path(folder: str | Path, mode: str | None = None, now: float | None = None) -> Path:
    """``folder/flight-YYYYmmdd-HHMMSS[-mode].tlog`` (UTC)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now is None else now))
    return Path(folder).expanduser() / f"flight-{stamp}{'-' + mode if mode else ''}.tlog"
