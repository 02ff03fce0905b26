"""PX4 ULog reader (pyulog): position, GPS quality, attitude, barometer, gimbal.

Topics: ``vehicle_global_position`` (fused lat/lon/alt, preferred), ``vehicle_gps_position`` or
``sensor_gps`` (raw GPS: position when there is no fused one, fix type, satellites, HDOP,
velocity, UTC), ``vehicle_local_position`` (velocity, height above the EKF origin),
``home_position`` (altitude above home), ``vehicle_attitude`` (quaternion),
``vehicle_air_data`` (barometric altitude) and the gimbal topics
``gimbal_device_attitude_status`` / ``mount_orientation``. ``t_s`` is seconds since the log's
first timestamp; ``utc_start_s`` comes from the GPS ``time_utc_usec``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UserError
from .table import (GIMBAL_YAW_EARTH_FLAGS, GIMBAL_YAW_RELATIVE, TelemetryTable, finish_table, gimbal_flags_to_earth,
                    merge_streams, quat_to_attitude_deg)

FORMAT = "ulog"
TOPICS = ("vehicle_global_position", "vehicle_gps_position", "sensor_gps", "home_position", "vehicle_local_position",
          "vehicle_attitude", "vehicle_air_data", "gimbal_device_attitude_status", "mount_orientation")


def _topic(ulog, name):
    ds = [d for d in ulog.data_list if d.name == name]
    return min(ds, key=lambda d: d.multi_id) if ds else None


def _col(d, *names):
    for n in names:
        if n in d.data:
            return np.asarray(d.data[n], float)
    return None


def read_ulog(path: str | Path) -> TelemetryTable:
    """Read a PX4 ``.ulg`` file; raises ``UserError`` when it is unreadable or has no position."""
    from pyulog import ULog

    path = Path(path)
    try:
        ulog = ULog(str(path), list(TOPICS), True)  # only our topics; corrupt strings are tolerated
    except Exception as exc:  # pyulog raises many kinds on corrupt files
        raise UserError(f"not a readable PX4 ULog ({type(exc).__name__}: {exc})", path) from None
    warnings: list[str] = []
    if getattr(ulog, "file_corruption", False):
        warnings.append("the log is corrupt in places; pyulog skipped the damaged data")
    t0 = float(ulog.start_timestamp)
    streams = []

    def ts(d):
        return (np.asarray(d.data["timestamp"], float) - t0) / 1e6

    gpos = _topic(ulog, "vehicle_global_position")
    gps = _topic(ulog, "vehicle_gps_position") or _topic(ulog, "sensor_gps")
    home = _topic(ulog, "home_position")
    if gpos is not None:
        cols = {"lat": _col(gpos, "lat"), "lon": _col(gpos, "lon"), "alt_amsl_m": _col(gpos, "alt")}
        if home is not None and "alt" in home.data and len(home.data["alt"]):
            cols["alt_rel_m"] = cols["alt_amsl_m"] - float(np.asarray(home.data["alt"], float)[-1])
        streams.append(("vehicle_global_position", ts(gpos), cols))
    if gps is not None:
        lat = _col(gps, "latitude_deg")
        if lat is None:  # older PX4: integer 1e-7 degrees and millimetres
            lat, lon = _col(gps, "lat") / 1e7, _col(gps, "lon") / 1e7
            alt = _col(gps, "alt") / 1e3
        else:
            lon, alt = _col(gps, "longitude_deg"), _col(gps, "altitude_msl_m")
        fix = _col(gps, "fix_type")
        nofix = fix < 2 if fix is not None else np.zeros(len(lat), bool)
        lat, lon, alt = (np.where(nofix, np.nan, a) for a in (lat, lon, alt))
        cols = {"lat": lat, "lon": lon, "alt_amsl_m": alt, "fix_type": fix,
                "satellites": _col(gps, "satellites_used"), "hdop": _col(gps, "hdop"),
                "vel_n_m_s": _col(gps, "vel_n_m_s"), "vel_e_m_s": _col(gps, "vel_e_m_s"),
                "vel_d_m_s": _col(gps, "vel_d_m_s")}
        streams.append((gps.name, ts(gps), {k: v for k, v in cols.items() if v is not None}))
    if not streams or not any(np.isfinite(s[2].get("lat", [np.nan])).any() for s in streams):
        raise UserError("the ULog has no position (no vehicle_global_position, vehicle_gps_position or "
                        "sensor_gps with a GPS fix): it cannot place frames", path)
    lpos = _topic(ulog, "vehicle_local_position")
    if lpos is not None:
        cols = {"vel_n_m_s": _col(lpos, "vx"), "vel_e_m_s": _col(lpos, "vy"), "vel_d_m_s": _col(lpos, "vz")}
        z = _col(lpos, "z")
        if z is not None:
            cols["alt_rel_m"] = -z  # height above the EKF origin (the take-off point)
        streams.append(("vehicle_local_position", ts(lpos), {k: v for k, v in cols.items() if v is not None}))
    att = _topic(ulog, "vehicle_attitude")
    if att is not None and "q[0]" in att.data:
        r, p, y = quat_to_attitude_deg(*(att.data[f"q[{i}]"] for i in range(4)))
        streams.append(("vehicle_attitude", ts(att), {"roll_deg": r, "pitch_deg": p, "yaw_deg": y}))
    air = _topic(ulog, "vehicle_air_data")
    if air is not None and "baro_alt_meter" in air.data:
        streams.append(("vehicle_air_data", ts(air), {"alt_baro_m": _col(air, "baro_alt_meter")}))
    gim = _topic(ulog, "gimbal_device_attitude_status")
    if gim is not None and "q[0]" in gim.data:
        r, p, y = quat_to_attitude_deg(*(gim.data[f"q[{i}]"] for i in range(4)))
        cols = {"gimbal_roll_deg": r, "gimbal_pitch_deg": p, "gimbal_yaw_deg": y}
        if "device_flags" in gim.data:
            rel = (np.asarray(gim.data["device_flags"]).astype(np.int64) & GIMBAL_YAW_EARTH_FLAGS) == 0
            cols[GIMBAL_YAW_RELATIVE] = rel.astype(float)
        streams.append(("gimbal_device_attitude_status", ts(gim), cols))
    mnt = _topic(ulog, "mount_orientation")
    if mnt is not None and "attitude_euler_angle[1]" in mnt.data:
        streams.append(("mount_orientation", ts(mnt), {
            "gimbal_roll_deg": np.degrees(_col(mnt, "attitude_euler_angle[0]")),
            "gimbal_pitch_deg": np.degrees(_col(mnt, "attitude_euler_angle[1]")),
            "gimbal_yaw_deg": np.degrees(_col(mnt, "attitude_euler_angle[2]"))}))
    own: dict = {}
    t, cols, sources = merge_streams(streams, own_samples=own)
    gimbal_flags_to_earth(cols, sources, "gimbal_device_attitude_status")
    if "alt_rel_m" not in cols and "alt_amsl_m" in cols:
        a = cols["alt_amsl_m"]
        first = a[np.isfinite(a)][0]
        cols["alt_rel_m"] = a - first
        sources["alt_rel_m"] = "alt_amsl_m minus its first value"
        warnings.append("no home or local position: altitude above home is taken from the first GPS altitude")
    utc_start = None
    utc = None
    if gps is not None and "time_utc_usec" in gps.data:
        tu = np.asarray(gps.data["time_utc_usec"], float)
        good = tu > 1e15  # zero until the receiver knows the time
        if good.any():
            off = np.median(tu[good] / 1e6 - ts(gps)[good])
            utc_start = float(off)
            utc = t + off
    return finish_table(t, cols, FORMAT, path, warnings,
                        position_fix=own.get("lat"), utc_s=utc, utc_start_s=utc_start, sources=sources)
