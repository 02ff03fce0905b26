"""ArduPilot DataFlash reader (pymavlink's DFReader): ``.bin`` and the text ``.log`` form.

Messages: ``POS`` (fused lat/lon/alt and altitude above home, preferred for position),
``GPS`` (raw position when there is no POS, fix status, satellites, HDOP, speed and course),
``BARO`` (barometric altitude), ``ATT`` (roll/pitch/yaw in degrees) and ``MNT`` (gimbal).
``t_s`` is ``TimeUS`` (seconds since boot) minus the first record's; ``utc_s`` comes from the
GPS week and milliseconds (``GWk``, ``GMS``) less the GPS-UTC leap seconds.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import TelemetryTable, finish_table, merge_streams

FORMAT = "dataflash"
WANTED = ("POS", "GPS", "BARO", "ATT", "MNT")


GPS_EPOCH_UNIX_S = 315964800.0
# (first Unix second of the period, GPS - UTC leap seconds in it)
_LEAPS = ((1483228800, 18), (1435708800, 17), (1341100800, 16), (1230768000, 15), (1136073600, 14), (0, 13))


def gps_week_ms_to_unix_s(week, ms) -> float:
    """GPS week number and milliseconds of week to Unix UTC seconds."""
    if not (np.isfinite(week) and np.isfinite(ms)) or week <= 0:
        return np.nan
    gps = GPS_EPOCH_UNIX_S + week * 604800.0 + ms / 1000.0
    leap = next(lp for start, lp in _LEAPS if gps - lp >= start)
    return gps - leap


def _fields(msg, *names):
    for n in names:
        v = getattr(msg, n, None)
        if v is not None:
            try:
                return float(v)
            except (TypeError, ValueError):
                return np.nan
    return np.nan


def read_dataflash(path: str | Path, text: bool = False) -> TelemetryTable:
    """Read an ArduPilot DataFlash log (binary, or text with ``text=True``)."""
    from pymavlink import DFReader

    path = Path(path)
    rows: dict[str, list] = {k: [] for k in WANTED}
    error = None
    with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints about bad bytes
        try:
            reader = (DFReader.DFReader_text if text else DFReader.DFReader_binary)(str(path), zero_time_base=False)
            while True:
                m = reader.recv_match(type=list(WANTED))
                if m is None:
                    break
                rows[m.get_type()].append(m)
        except Exception as exc:  # DFReader raises many kinds on corrupt data
            error = exc
    warning = None
    if error is not None:
        if not any(rows.values()):
            raise UserError(f"not a readable ArduPilot DataFlash log ({type(error).__name__}: {error})", path)
        warning = f"the log is damaged after {sum(map(len, rows.values()))} records ({type(error).__name__})"
    warnings = [warning] if warning else []
    if not rows["POS"] and not rows["GPS"]:
        raise UserError("the DataFlash log has no position (no POS or GPS messages)", path)
    all_us = [_fields(m, "TimeUS") for k in WANTED for m in rows[k]]
    all_us = np.asarray([u for u in all_us if np.isfinite(u)])
    if not len(all_us):
        raise UserError("the DataFlash log's records have no TimeUS clock", path)
    t0 = float(all_us.min())

    def times(msgs):
        return (np.asarray([_fields(m, "TimeUS") for m in msgs]) - t0) / 1e6

    def cols(msgs, spec):
        return {out: np.asarray([_fields(m, *names) for m in msgs]) for out, names in spec.items()}

    streams = []
    utc_pairs = []
    if rows["POS"]:
        streams.append(("POS", times(rows["POS"]), cols(rows["POS"], {
            "lat": ("Lat",), "lon": ("Lng",), "alt_amsl_m": ("Alt",), "alt_rel_m": ("RelHomeAlt",)})))
    if rows["GPS"]:
        g = rows["GPS"]
        c = cols(g, {"lat": ("Lat",), "lon": ("Lng",), "alt_amsl_m": ("Alt",), "fix_type": ("Status",),
                     "satellites": ("NSats",), "hdop": ("HDop",), "vel_d_m_s": ("VZ",)})
        spd, crs = np.asarray([_fields(m, "Spd") for m in g]), np.radians([_fields(m, "GCrs") for m in g])
        c["vel_n_m_s"], c["vel_e_m_s"] = spd * np.cos(crs), spd * np.sin(crs)
        nofix = c["fix_type"] < 2
        for k in ("lat", "lon", "alt_amsl_m"):
            c[k] = np.where(nofix, np.nan, c[k])
        streams.append(("GPS", times(g), c))
        utc_pairs = [(t, gps_week_ms_to_unix_s(_fields(m, "GWk"), _fields(m, "GMS")))
                     for t, m, fx in zip(times(g), g, c["fix_type"]) if fx >= 3]
    if rows["ATT"]:
        streams.append(("ATT", times(rows["ATT"]), cols(rows["ATT"], {
            "roll_deg": ("Roll",), "pitch_deg": ("Pitch",), "yaw_deg": ("Yaw",)})))
    if rows["BARO"]:
        streams.append(("BARO", times(rows["BARO"]), cols(rows["BARO"], {"alt_baro_m": ("Alt",)})))
    if rows["MNT"]:
        streams.append(("MNT", times(rows["MNT"]), cols(rows["MNT"], {
            "gimbal_roll_deg": ("Roll",), "gimbal_pitch_deg": ("Pitch",), "gimbal_yaw_deg": ("YawE", "Yaw")})))
    own: dict = {}
    t, merged, sources = merge_streams(streams, own_samples=own)
    utc_start = utc = None
    pairs = np.asarray([p for p in utc_pairs if np.isfinite(p[1]) and p[1] > 1e9], float).reshape(-1, 2)
    if len(pairs):
        utc_start = float(np.median(pairs[:, 1] - pairs[:, 0]))
        utc = t + utc_start
    return finish_table(t, merged, FORMAT, path, warnings,
                        position_fix=own.get("lat"), utc_s=utc, utc_start_s=utc_start, sources=sources)
