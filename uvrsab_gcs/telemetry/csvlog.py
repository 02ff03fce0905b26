"""CSV flight records: DJI flights exported as Airdata CSV, other DJI/Litchi exports, and plain CSV.

**Plain CSV** (documented here; the Brighton ``telemetry.csv`` is one): a header row, one row
per sample; column names are matched case-insensitively:

====================================  ===========================================================
time                                   ``t_s`` / ``time_s`` (seconds), ``time(millisecond)``,
                                       ``datetime(utc)`` / ``utc`` (ISO 8601); without a time
                                       column, rows are one second apart (with a warning)
``lat`` / ``latitude``                 degrees
``lon`` / ``longitude``                degrees
``alt_amsl_m`` / ``absolute_altitude_m``  metres AMSL
``alt_rel_m`` / ``relative_altitude_m``   metres above take-off
``roll_deg``, ``pitch_deg``, ``yaw_deg`` / ``flight_yaw_deg``  degrees
``gimbal_pitch_deg``, ``gimbal_yaw_deg``, ``gimbal_roll_deg``  degrees
``image`` / ``file`` / ``name``         per-row label (the photo a row belongs to)
====================================  ===========================================================

Any other ``TelemetryTable`` column name is read as it is. **Airdata** columns carry their unit
in the name (``height_above_takeoff(feet)``, ``speed(mph)``, ``altitude_above_seaLevel(meters)``,
`` compass_heading(degrees)``, ``gimbal_pitch(degrees)``, ``isVideo``) and are converted to
metres.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import re
from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import COLUMNS, TelemetryTable, finish_table

FORMAT = "csv"
FEET_M = 0.3048
MPH_M_S = 0.44704

# normalised header (lower case, no spaces, unit stripped) -> column
_ALIASES = {
    "lat": "lat", "latitude": "lat", "osd.latitude": "lat", "gps.latitude": "lat",
    "lon": "lon", "lng": "lon", "longitude": "lon", "longtitude": "lon", "osd.longitude": "lon",
    "gps.longitude": "lon",
    "alt_amsl_m": "alt_amsl_m", "absolute_altitude_m": "alt_amsl_m", "altitude_above_sealevel": "alt_amsl_m",
    "abs_alt": "alt_amsl_m", "altitude_amsl": "alt_amsl_m",
    "alt_rel_m": "alt_rel_m", "relative_altitude_m": "alt_rel_m", "height_above_takeoff": "alt_rel_m",
    "osd.height": "alt_rel_m", "altitude": "alt_rel_m", "rel_alt": "alt_rel_m",
    "alt_baro_m": "alt_baro_m",
    "roll_deg": "roll_deg", "roll": "roll_deg", "osd.roll": "roll_deg",
    "pitch_deg": "pitch_deg", "pitch": "pitch_deg", "osd.pitch": "pitch_deg",
    "yaw_deg": "yaw_deg", "flight_yaw_deg": "yaw_deg", "compass_heading": "yaw_deg", "osd.yaw": "yaw_deg",
    "yaw": "yaw_deg", "heading": "yaw_deg",
    "gimbal_pitch_deg": "gimbal_pitch_deg", "gimbal_pitch": "gimbal_pitch_deg", "gimbal.pitch": "gimbal_pitch_deg",
    "gimbalpitch": "gimbal_pitch_deg",
    "gimbal_yaw_deg": "gimbal_yaw_deg", "gimbal_heading": "gimbal_yaw_deg", "gimbal.yaw": "gimbal_yaw_deg",
    "gimbal_yaw": "gimbal_yaw_deg",
    "gimbal_roll_deg": "gimbal_roll_deg", "gimbal_roll": "gimbal_roll_deg", "gimbal.roll": "gimbal_roll_deg",
    "satellites": "satellites", "osd.gpsnum": "satellites", "satellites_used": "satellites",
    "hdop": "hdop", "fix_type": "fix_type", "isvideo": "recording", "recording": "recording",
    "vel_n_m_s": "vel_n_m_s", "vel_e_m_s": "vel_e_m_s", "vel_d_m_s": "vel_d_m_s",
    "xspeed": "vel_n_m_s", "yspeed": "vel_e_m_s", "zspeed": "vel_d_m_s",
}
_TIME_S = ("t_s", "time_s", "time(s)", "seconds", "offsettime", "osd.flytime")
_TIME_MS = ("time(millisecond)", "time_ms", "time(ms)")
_UTC = ("datetime(utc)", "utc", "datetime", "time_utc", "custom.updatetime")
_NAMES = ("image", "file", "filename", "name", "photo")


def _normalise(header: str) -> tuple[str, str]:
    """('height_above_takeoff', 'feet') from ' height_above_takeoff(feet)'."""
    h = header.strip().lower().replace(" ", "")
    m = re.match(r"^(.*?)\s*[\[(]([^)\]]*)[)\]]$", h)
    if m and h not in _TIME_MS + _TIME_S + _UTC:
        return m.group(1), m.group(2)
    return h, ""


def _scale(unit: str) -> float:
    unit = unit.lower()
    if unit in ("feet", "ft"):
        return FEET_M
    if unit == "mph":
        return MPH_M_S
    if unit in ("km/h", "kmh", "kph"):
        return 1 / 3.6
    return 1.0


def _float(v: str) -> float:
    v = (v or "").strip()
    if not v:
        return np.nan
    if v.lower() in ("true", "yes"):
        return 1.0
    if v.lower() in ("false", "no"):
        return 0.0
    try:
        return float(v)
    except ValueError:
        return np.nan


def _utc(v: str) -> float:
    v = (v or "").strip()
    if not v:
        return np.nan
    try:
        d = dt.datetime.fromisoformat(v.replace("Z", "+00:00").replace("/", "-"))
    except ValueError:
        return np.nan
    if d.tzinfo is None:
        d = d.replace(tzinfo=dt.timezone.utc)
    return d.timestamp()


def looks_like_csv(text: str) -> bool:
    """True when the first line is a CSV header naming a latitude column."""
    first = text.lstrip("\ufeff").splitlines()[0] if text.strip() else ""
    if "," not in first and ";" not in first:
        return False
    names = {_normalise(h)[0] for h in re.split(r"[,;]", first)}
    return bool(names & {"lat", "latitude", "osd.latitude", "gps.latitude"})


def parse_csv_text(text: str, path: str | Path = "") -> TelemetryTable:
    """Parse CSV text (see the module docstring)."""
    text = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").replace("\x00", "")
    try:
        dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    reader = csv.reader(io.StringIO(text), dialect)
    try:
        header = next(reader)
        rows = [r for r in reader if any(c.strip() for c in r)]
    except StopIteration:
        raise UserError("the CSV file is empty", path) from None
    except csv.Error as exc:
        raise UserError(f"damaged CSV ({exc})", path) from None
    if not rows:
        raise UserError("the CSV file has a header but no rows", path)
    warnings: list[str] = []
    short = sum(1 for r in rows if len(r) < len(header))
    if short:
        warnings.append(f"{short} rows have fewer fields than the header")
    cols: dict[str, np.ndarray] = {}
    t = utc = None
    names = None
    airdata = any("(feet)" in h or "(mph)" in h for h in header) or any(h.strip() == "isVideo" for h in header)
    for j, h in enumerate(header):
        raw = [r[j] if j < len(r) else "" for r in rows]
        key, unit = _normalise(h)
        full = h.strip().lower().replace(" ", "")
        if full in _TIME_MS and t is None:
            t = np.asarray([_float(v) for v in raw]) / 1000.0
        elif (full in _TIME_S or key in _TIME_S) and t is None:
            t = np.asarray([_float(v) for v in raw])
        elif full in _UTC or key in _UTC:
            utc = np.asarray([_utc(v) for v in raw])
        elif key in _NAMES and names is None:
            names = [v.strip() for v in raw]
        else:
            name = _ALIASES.get(key) or (key if key in COLUMNS else None)
            if name is None or name in cols:
                continue
            vals = np.asarray([_float(v) for v in raw]) * _scale(unit)
            if name == "vel_d_m_s" and airdata:
                vals = -vals  # Airdata's zSpeed is positive up
            cols[name] = vals
    if "lat" not in cols or "lon" not in cols:
        raise UserError("the CSV has no latitude/longitude columns (see 'uvrsab telemetry --help' for the "
                        "plain CSV columns)", path)
    utc_start = None
    if t is None and utc is not None and np.isfinite(utc).any():
        utc_start = float(np.nanmin(utc))
        t = utc - utc_start
    elif t is None:
        t = np.arange(len(rows), dtype=float)
        warnings.append("no time column: rows are taken one second apart")
    elif utc is not None and np.isfinite(utc).any():
        ok = np.isfinite(utc) & np.isfinite(t)
        utc_start = float(np.median(utc[ok] - t[ok])) if ok.any() else None
    t0 = float(np.nanmin(t)) if np.isfinite(t).any() else 0.0
    if utc_start is not None:
        utc_start += t0
    return finish_table(t - t0, cols, "airdata-csv" if airdata else FORMAT, path, warnings, names=names,
                        utc_s=None if utc_start is None else (t - t0) + utc_start, utc_start_s=utc_start,
                        sources={c: "csv" for c in cols})


def read_csv(path: str | Path) -> TelemetryTable:
    """Read a CSV flight record (Airdata, plain)."""
    path = Path(path)
    raw = path.read_bytes()
    if not raw.strip():
        raise UserError("the CSV file is empty", path)
    return parse_csv_text(raw.decode("utf-8-sig", errors="replace"), path)
