"""MAVLink telemetry log reader (``.tlog``, pymavlink's ``mavlogfile``).

Messages: ``GLOBAL_POSITION_INT`` (lat/lon/alt AMSL, altitude above home, velocity),
``GPS_RAW_INT`` (fix type, satellites, HDOP, raw position when there is no fused one),
``ATTITUDE``, ``SCALED_PRESSURE`` (barometric altitude relative to the first reading, ISA) and
gimbal attitude from ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (its yaw turned to the earth frame
unless its flags say it already is), ``MOUNT_ORIENTATION`` (``yaw_absolute``) or
``MOUNT_STATUS``. Only the vehicle that sent the most positions is read. Times are the
ground station's receive stamps that a tlog stores with every message (Unix UTC): ``t_s`` is
seconds since the first one.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import (GIMBAL_YAW_EARTH_FLAGS, GIMBAL_YAW_RELATIVE, TelemetryTable, baro_alt_from_pressure_m, finish_table,
                    gimbal_flags_to_earth, merge_streams, quat_to_attitude_deg)

FORMAT = "tlog"
WANTED = ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE", "SCALED_PRESSURE", "GIMBAL_DEVICE_ATTITUDE_STATUS",
          "MOUNT_ORIENTATION", "MOUNT_STATUS")


def read_tlog(path: str | Path) -> TelemetryTable:
    """Read a MAVLink ``.tlog``; raises ``UserError`` when it holds no position."""
    from pymavlink import mavutil

    path = Path(path)
    rows: dict[str, list] = {k: [] for k in WANTED}
    warnings: list[str] = []
    error = None
    with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints about bad bytes
        try:
            conn = mavutil.mavlogfile(str(path), robust_parsing=True, notimestamps=False)
            while True:
                m = conn.recv_match(type=list(WANTED))
                if m is None:
                    break
                if m.get_type() == "BAD_DATA":
                    continue
                rows[m.get_type()].append((m.get_srcSystem(), float(getattr(m, "_timestamp", np.nan)), m))
        except Exception as exc:  # pymavlink raises many kinds on corrupt data
            error = exc
    if error is not None:
        if not any(rows.values()):
            raise UserError(f"not a readable MAVLink telemetry log ({type(error).__name__}: {error})", path)
        warnings.append(f"the log is damaged after {sum(map(len, rows.values()))} messages ({type(error).__name__})")
    pos_src = [s for s, _, _ in rows["GLOBAL_POSITION_INT"]] or [s for s, _, _ in rows["GPS_RAW_INT"]]
    if not pos_src:
        raise UserError("the tlog has no position (no GLOBAL_POSITION_INT or GPS_RAW_INT messages)", path)
    sysid = max(set(pos_src), key=pos_src.count)
    if len(set(pos_src)) > 1:
        warnings.append(f"several vehicles in the log; reading system {sysid}")
    raw = {k: [(t, m) for s, t, m in v if s == sysid and np.isfinite(t) and t > 0] for k, v in rows.items()}
    stamps = np.concatenate([[t for t, _ in v] for v in raw.values() if v] or [[0.0]])
    # a flipped byte in a stamp can throw one record decades away: keep the ones near the median
    med = float(np.median(stamps))
    sel = {k: [(t, m) for t, m in v if abs(t - med) < 2 * 86400] for k, v in raw.items()}
    dropped = sum(map(len, raw.values())) - sum(map(len, sel.values()))
    if dropped:
        warnings.append(f"{dropped} messages with an impossible time stamp were dropped")
    kept = [t for v in sel.values() for t, _ in v]
    if not kept:
        raise UserError("the tlog has no usable time stamps", path)
    t0 = float(min(kept))

    def col(msgs, field, scale=1.0):
        return np.asarray([float(getattr(m, field, np.nan)) for _, m in msgs]) * scale

    def times(msgs):
        return np.asarray([t for t, _ in msgs]) - t0

    streams = []
    g = sel["GLOBAL_POSITION_INT"]
    if g:
        streams.append(("GLOBAL_POSITION_INT", times(g), {
            "lat": col(g, "lat", 1e-7), "lon": col(g, "lon", 1e-7), "alt_amsl_m": col(g, "alt", 1e-3),
            "alt_rel_m": col(g, "relative_alt", 1e-3), "vel_n_m_s": col(g, "vx", 0.01),
            "vel_e_m_s": col(g, "vy", 0.01), "vel_d_m_s": col(g, "vz", 0.01)}))
    r = sel["GPS_RAW_INT"]
    if r:
        fix = col(r, "fix_type")
        eph = col(r, "eph")
        c = {"fix_type": fix, "satellites": np.where(col(r, "satellites_visible") == 255, np.nan, col(r, "satellites_visible")),
             "hdop": np.where(eph >= 65535, np.nan, eph / 100.0)}
        if not g:
            nofix = fix < 2
            c.update({"lat": np.where(nofix, np.nan, col(r, "lat", 1e-7)),
                      "lon": np.where(nofix, np.nan, col(r, "lon", 1e-7)),
                      "alt_amsl_m": np.where(nofix, np.nan, col(r, "alt", 1e-3))})
        streams.append(("GPS_RAW_INT", times(r), c))
    a = sel["ATTITUDE"]
    if a:
        streams.append(("ATTITUDE", times(a), {"roll_deg": np.degrees(col(a, "roll")),
                                               "pitch_deg": np.degrees(col(a, "pitch")),
                                               "yaw_deg": np.mod(np.degrees(col(a, "yaw")), 360.0)}))
    p = sel["SCALED_PRESSURE"]
    if p:
        streams.append(("SCALED_PRESSURE", times(p), {"alt_baro_m": baro_alt_from_pressure_m(col(p, "press_abs", 100.0))}))
    gd = sel["GIMBAL_DEVICE_ATTITUDE_STATUS"]
    if gd:
        q = np.asarray([list(m.q) for _, m in gd], float)
        rr, pp, yy = quat_to_attitude_deg(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
        flags = col(gd, "flags")
        relative = (flags.astype(np.int64) & GIMBAL_YAW_EARTH_FLAGS) == 0
        streams.append(("GIMBAL_DEVICE_ATTITUDE_STATUS", times(gd),
                        {"gimbal_roll_deg": rr, "gimbal_pitch_deg": pp, "gimbal_yaw_deg": yy,
                         GIMBAL_YAW_RELATIVE: relative.astype(float)}))
    mo = sel["MOUNT_ORIENTATION"]
    if mo:
        streams.append(("MOUNT_ORIENTATION", times(mo), {"gimbal_roll_deg": col(mo, "roll"),
                                                         "gimbal_pitch_deg": col(mo, "pitch"),
                                                         "gimbal_yaw_deg": col(mo, "yaw_absolute")}))
    ms = sel["MOUNT_STATUS"]
    if ms:
        streams.append(("MOUNT_STATUS", times(ms), {"gimbal_pitch_deg": col(ms, "pointing_a", 0.01),
                                                    "gimbal_roll_deg": col(ms, "pointing_b", 0.01),
                                                    "gimbal_yaw_deg": col(ms, "pointing_c", 0.01)}))
    own: dict = {}
    t, merged, sources = merge_streams(streams, own_samples=own)
    gimbal_flags_to_earth(merged, sources, "GIMBAL_DEVICE_ATTITUDE_STATUS")
    return finish_table(t, merged, FORMAT, path, warnings,
                        position_fix=own.get("lat"), utc_s=t + t0, utc_start_s=t0, sources=sources)
