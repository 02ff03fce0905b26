"""DJI video subtitle (``.SRT``) reader: every layout DJI has used, one record per subtitle.

Layouts recognised (keys may come in any order inside a record):

* old Phantom 3/4 style: ``HOME(lon,lat) 2017.8.5 14:11:51`` / ``GPS(lon,lat,sats) Hb:1.9 Hs:1.9``
  or ``BAROMETER:20.1`` (height above home);
* Matrice 300 style: ``2022.06.21 16:06:21`` / ``GPS(lat,lon,0.0M) BAROMETER:4.1M``: latitude
  first, the third value an altitude in metres (all ``0.0M``: none written), ``BAROMETER`` the
  height above take-off;
* Mavic Pro / Mavic Mini / Phantom 4 RTK style: ``GPS (lon, lat, sats), D 221.21m, H 200.70m,
  H.S 2.88m/s, V.S 0.00m/s, F.PRY (pitch°, roll°, yaw°), G.PRY (pitch°, roll°, yaw°)``;
* Mavic 2 style without time codes: ``2017.08.05 14:11:51,393,525`` / ``[latitude : -20.25]
  [longtitude : 149.02]`` (DJI's spelling);
* Air 2 / Air 2S / Mini 2 style: ``[latitude: 41.42] [longitude: 2.23] [altitude: 117.0]``;
* Mini 3 / Mavic 3 / Air 3 style: ``[rel_alt: 1.3 abs_alt: 120.6]``, ``[gb_yaw: -93.4 gb_pitch:
  -89.9 gb_roll: 0.0]``.

Note DJI's coordinate order: ``GPS(longitude, latitude, ...)``, except where the third value
carries an ``M`` (Matrice 300): ``GPS(latitude, longitude, altitude M)``. ``t_s`` is the subtitle's start
time code, i.e. the video's own presentation time (``time_base == "video"``); a file without
time codes uses the subtitle numbers times the records' clock step (the clock itself is whole
seconds and repeats or skips some). DJI's date and time are the
aircraft's local time without a zone, so they are kept as ``clock_start_local``, not as UTC.
Records without both coordinates are skipped and counted in ``warnings``.
"""

from __future__ import annotations

import datetime as dt
import re
from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import TelemetryTable, finish_table

FORMAT = "dji-srt"
NUM = r"([-+]?\d+(?:\.\d+)?)"
_TIMECODE = re.compile(r"(\d+):(\d+):(\d+)[,.](\d+)\s*-->\s*(\d+):(\d+):(\d+)[,.](\d+)")
_DATETIME = re.compile(r"(\d{4})[-./](\d{1,2})[-./](\d{1,2})\s+(\d{1,2}):(\d{2}):(\d{2})(?:[,.](\d{1,3}))?(?:,(\d{1,3}))?")
_GPS = re.compile(r"GPS\s*\(\s*" + NUM + r"\s*,\s*" + NUM + r"\s*(?:,\s*" + NUM + r"\s*([mM]?)\s*)?\)")
_HOME = re.compile(r"HOME\s*\(\s*" + NUM + r"\s*,\s*" + NUM)
_PRY = {"F": re.compile(r"F\.PRY\s*\(\s*" + NUM + r"°?\s*,\s*" + NUM + r"°?\s*,\s*" + NUM + r"°?\s*\)"),
        "G": re.compile(r"G\.PRY\s*\(\s*" + NUM + r"°?\s*,\s*" + NUM + r"°?\s*,\s*" + NUM + r"°?\s*\)")}
_KEYS = {  # (regex, column)
    "lat": re.compile(r"\[\s*latitude\s*:\s*" + NUM, re.I),
    "lon": re.compile(r"\[\s*long?t?itude\s*:\s*" + NUM, re.I),
    "alt_abs": re.compile(r"\[\s*altitude\s*:\s*" + NUM, re.I),
    "rel_alt": re.compile(r"rel_alt\s*:\s*" + NUM, re.I),
    "abs_alt": re.compile(r"abs_alt\s*:\s*" + NUM, re.I),
    "gb_yaw": re.compile(r"gb_yaw\s*:\s*" + NUM, re.I),
    "gb_pitch": re.compile(r"gb_pitch\s*:\s*" + NUM, re.I),
    "gb_roll": re.compile(r"gb_roll\s*:\s*" + NUM, re.I),
    "H": re.compile(r"(?<![\w.])H\s+" + NUM + r"\s*m(?!/)"),
    "VS": re.compile(r"V\.S\s+" + NUM + r"\s*m/s"),
    "baro": re.compile(r"BAROMETER\s*:\s*" + NUM),
    "Hb": re.compile(r"\bHb\s*:\s*" + NUM),
    "drone": re.compile(r"Drone\s*:\s*Yaw\s*:?\s*" + NUM + r"\s*,\s*Pitch\s*:?\s*" + NUM + r"\s*,\s*Roll\s*:?\s*" + NUM, re.I),
}


# what DJI writes in every subtitle record, GPS or not (camera settings, frame counter, heights)
_DJI_MARKERS = re.compile(r"FrameCnt|DiffTime|\[\s*iso\s*:|\[\s*shutter\s*:|\[\s*fnum\s*:|\bISO\s*:\s*\d|"
                          r"\bShutter\s*:|\bFnum\s*:|rel_alt\s*:|BAROMETER\s*:|HOME\s*\(|\bF\.PRY|\bG\.PRY")


def looks_like_srt(text: str) -> bool:
    """True when ``text`` (the start of a file) holds DJI subtitle telemetry."""
    return bool(_GPS.search(text) or _KEYS["lat"].search(text)) and bool(
        _TIMECODE.search(text) or _DATETIME.search(text))


def looks_like_dji_subtitle(text: str) -> bool:
    """True when ``text`` is a DJI subtitle file even without a position in it (subtitle time
    codes and DJI's camera or flight fields): a video recorded without GPS writes such files."""
    return bool(_TIMECODE.search(text)) and bool(_DJI_MARKERS.search(text))


def _datetime(m) -> dt.datetime | None:
    y, mo, d, h, mi, s, ms, us = m.groups()
    try:
        return dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(s),
                           int(ms or 0) * 1000 + int(us or 0))
    except ValueError:
        return None


def parse_srt_text(text: str, path: str | Path = "") -> TelemetryTable:
    """Parse DJI SRT text (see the module docstring)."""
    blocks = [b for b in re.split(r"\n\s*\n", text.replace("\r\n", "\n").replace("\r", "\n")) if b.strip()]
    recs = []
    incomplete = 0
    for b in blocks:
        rec: dict = {}
        first_line = b.strip().split("\n", 1)[0].strip().lstrip("\ufeff")
        if first_line.isdigit():
            rec["index"] = int(first_line)
        tc = _TIMECODE.search(b)
        if tc:
            h, m, s, f = (int(x) for x in tc.groups()[:4])
            rec["t_video"] = h * 3600 + m * 60 + s + f / 10 ** len(tc.group(4))
        dm = _DATETIME.search(b)
        if dm:
            rec["clock"] = _datetime(dm)
        g = _GPS.search(b)
        if g:
            first, second = float(g.group(1)), float(g.group(2))
            metres = bool(g.group(4))  # Matrice 300 style: GPS(lat,lon,altM)
            lat_first = metres and not (abs(first) > 90 >= abs(second))
            rec["lat"], rec["lon"] = (first, second) if lat_first else (second, first)
            if g.group(3) is not None:
                third = float(g.group(3))
                if metres:
                    rec["gps_alt"] = third
                elif third == int(third) and 0 <= third <= 60:
                    rec["satellites"] = third
        for key, rx in _KEYS.items():
            mm = rx.search(b)
            if mm:
                rec[key] = tuple(float(x) for x in mm.groups()) if key == "drone" else float(mm.group(1))
        for which, rx in _PRY.items():
            mm = rx.search(b)
            if mm:
                rec[which + "PRY"] = tuple(float(x) for x in mm.groups())
        if "lat" not in rec or "lon" not in rec:
            incomplete += 1
            continue
        recs.append(rec)
    warnings: list[str] = []
    if incomplete:
        warnings.append(f"{incomplete} of {len(blocks)} subtitle records have no complete position and were skipped")
    if not recs:
        raise UserError(f"the DJI subtitle file records no GPS: none of its {len(blocks)} subtitle records has a "
                        "position (GPS(...) or latitude/longitude), so it cannot place the frames; give a flight "
                        "log with positions as --log (and this file as --srt for its clock)", path)
    n = len(recs)
    clocks = [r.get("clock") for r in recs]
    clock0 = next((c for c in clocks if c is not None), None)
    if all("t_video" in r for r in recs):
        t = np.asarray([r["t_video"] for r in recs])
    elif clock0 is not None and all(c is not None for c in clocks):
        t = np.asarray([(c - clock0).total_seconds() for c in clocks])
        idx = np.asarray([r.get("index", -1) for r in recs])
        step = float(np.median(np.diff(t))) if n > 1 else 0.0
        if n > 1 and (idx >= 0).all() and (np.diff(idx) > 0).all() and step > 0:
            # the clock is whole seconds and jitters (repeats, skips); the subtitle numbers do not
            t = (idx - idx[0]) * step
            warnings.append(f"no subtitle time codes: one record every {step:g} s (the records' clock), "
                            "by subtitle number")
        else:
            warnings.append("no subtitle time codes: times come from the records' own clock, from the first record")
    else:
        t = np.asarray([r.get("t_video", np.nan) for r in recs])
        if not np.isfinite(t).any():
            t = np.arange(n, dtype=float)
            warnings.append("no time codes or clock: one second per record assumed")

    def col(key, idx=None, scale=1.0):
        return np.asarray([(r[key] if idx is None else r[key][idx]) * scale if key in r else np.nan for r in recs])

    cols = {"lat": col("lat"), "lon": col("lon"), "satellites": col("satellites")}
    cols["alt_rel_m"] = col("rel_alt")
    for alt_key in ("H", "baro", "Hb"):
        cols["alt_rel_m"] = np.where(np.isfinite(cols["alt_rel_m"]), cols["alt_rel_m"], col(alt_key))
    cols["alt_baro_m"] = np.where(np.isfinite(col("baro")), col("baro"), col("Hb"))
    cols["alt_amsl_m"] = np.where(np.isfinite(col("abs_alt")), col("abs_alt"), col("alt_abs"))
    gps_alt = col("gps_alt")
    if np.isfinite(gps_alt).any() and np.nanmax(np.abs(gps_alt)) > 0:  # all 0.0M: the aircraft wrote none
        cols["alt_amsl_m"] = np.where(np.isfinite(cols["alt_amsl_m"]), cols["alt_amsl_m"], gps_alt)
    cols["vel_d_m_s"] = col("VS", scale=-1.0)
    cols["pitch_deg"], cols["roll_deg"], cols["yaw_deg"] = col("FPRY", 0), col("FPRY", 1), col("FPRY", 2)
    if any("drone" in r for r in recs):
        cols["yaw_deg"], cols["pitch_deg"], cols["roll_deg"] = col("drone", 0), col("drone", 1), col("drone", 2)
    cols["gimbal_pitch_deg"], cols["gimbal_roll_deg"], cols["gimbal_yaw_deg"] = col("GPRY", 0), col("GPRY", 1), col("GPRY", 2)
    if any("gb_pitch" in r for r in recs):
        cols["gimbal_pitch_deg"], cols["gimbal_roll_deg"], cols["gimbal_yaw_deg"] = col("gb_pitch"), col("gb_roll"), col("gb_yaw")
    if np.isfinite(cols["alt_amsl_m"]).any() and not np.isfinite(cols["alt_rel_m"]).any():
        warnings.append("the records give only DJI's 'altitude' (no height above home)")
    table = finish_table(t, cols, FORMAT, path, warnings, time_base="video",
                         sources={"format": "DJI SRT"},
                         clock_start_local=clock0.isoformat() if clock0 else None)
    return table


def read_srt(path: str | Path) -> TelemetryTable:
    """Read a DJI ``.SRT`` file; clear ``UserError`` when empty or without telemetry."""
    path = Path(path)
    raw = path.read_bytes()
    if not raw.strip():
        raise UserError("the subtitle file is empty", path)
    text = raw.decode("utf-8-sig", errors="replace")
    return parse_srt_text(text, path)


_FOCAL_LEN = re.compile(r"focal_len\s*:\s*(\d+(?:\.\d+)?)", re.I)


def srt_focal_length_35mm(path: str | Path) -> tuple[float, str] | None:
    """The lens focal length that a DJI subtitle file records (``[focal_len : 240]`` on the Air 2
    and Mini 2 generation, ``[focal_len: 24.00]`` on the Mini 3 / Mavic 3 generation): a 35 mm
    equivalent in millimetres, written in tenths of a millimetre where it has no decimal point and
    is 100 or more. ``(median mm, how it was read)``, or None when the file has none."""
    try:
        text = Path(path).read_bytes().decode("utf-8-sig", errors="replace")
    except OSError:
        return None
    raw = _FOCAL_LEN.findall(text)
    if not raw:
        return None
    mm = np.asarray([float(v) / 10.0 if ("." not in v and float(v) >= 100) else float(v) for v in raw])
    mm = mm[mm > 0]
    if not len(mm):
        return None
    med = float(np.median(mm))
    lo, hi = float(mm.min()), float(mm.max())
    detail = f"written as {raw[0]} in {len(raw)} records"
    if hi > lo * 1.01:
        detail += f"; it varies {lo:g}-{hi:g} mm (zoom): the median is used"
    return med, detail
