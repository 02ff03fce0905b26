"""The telemetry table: one time axis, one numpy column per quantity, NaN where the log lacks it.

Every reader (ULog, DataFlash, tlog, DJI SRT, CSV, photos) returns a ``TelemetryTable``.
Columns (all float64 arrays of the same length as ``t_s``):

=====================  ==========================================================================
``lat``, ``lon``        WGS84 degrees
``alt_amsl_m``          altitude above mean sea level (GPS / fused), metres
``alt_rel_m``           altitude above home (take-off), metres
``alt_baro_m``          barometric altitude as the log gives it (relative to its own reference)
``roll_deg``            vehicle roll, degrees, right wing down positive
``pitch_deg``           vehicle pitch, degrees, nose up positive
``yaw_deg``             heading, degrees clockwise from north, in [0, 360)
``gimbal_pitch_deg``    camera pitch, 0 forward, -90 straight down
``gimbal_yaw_deg``      camera heading, degrees clockwise from north (a gimbal that logs its yaw
                        relative to the vehicle has the vehicle's yaw added)
``gimbal_roll_deg``     camera roll, degrees
``vel_n_m_s`` ...       velocity north, east, down (m/s)
``fix_type``            GPS fix type (0-1 none, 2 2D, 3 3D, 4+ DGPS/RTK), as MAVLink numbers it
``satellites``          satellites used
``hdop``                horizontal dilution of precision
``recording``           1 while the camera records video, 0 when not (Airdata ``isVideo``)
=====================  ==========================================================================

``t_s`` is seconds from the log's start (for an SRT: the video's own presentation time,
``time_base == "video"``). ``utc_s`` holds per-row UTC as Unix seconds where the log has an
absolute clock (NaN otherwise); ``utc_start_s`` is the UTC at ``t_s == 0``.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError

COLUMNS = (
    "lat", "lon", "alt_amsl_m", "alt_rel_m", "alt_baro_m",
    "roll_deg", "pitch_deg", "yaw_deg",
    "gimbal_pitch_deg", "gimbal_yaw_deg", "gimbal_roll_deg",
    "vel_n_m_s", "vel_e_m_s", "vel_d_m_s",
    "fix_type", "satellites", "hdop", "recording",
)
ANGLE_COLUMNS = ("yaw_deg", "gimbal_yaw_deg", "roll_deg", "gimbal_roll_deg")
HOLD_COLUMNS = ("fix_type", "satellites", "recording")  # discrete: hold the previous value


@dataclass
class TelemetryTable:
    """A flight log as plain numpy columns on one time axis (see the module docstring)."""

    t_s: np.ndarray
    columns: dict[str, np.ndarray]
    format: str
    source: str = ""
    utc_s: np.ndarray | None = None
    utc_start_s: float | None = None
    time_base: str = "log"  # "log" or "video" (SRT: t_s is the video's presentation time)
    names: list[str] | None = None  # per-row label (photo file name) where the log has one
    warnings: list[str] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)  # column -> topic/message it came from
    clock_start_local: str | None = None  # wall-clock start as logged without a time zone (DJI)
    # rows that hold one of the log's own position fixes (None: every row with a position is one);
    # a merged log also has positions interpolated onto other messages' times, which are not fixes
    position_fix: np.ndarray | None = None

    def __post_init__(self):
        self.t_s = np.asarray(self.t_s, dtype=float)
        n = len(self.t_s)
        cols = {}
        for name in COLUMNS:
            v = self.columns.get(name)
            cols[name] = np.full(n, np.nan) if v is None else np.asarray(v, dtype=float).reshape(n)
        unknown = set(self.columns) - set(COLUMNS)
        if unknown:
            raise ValueError(f"unknown telemetry columns: {sorted(unknown)}")
        self.columns = cols
        if self.utc_s is not None:
            self.utc_s = np.asarray(self.utc_s, dtype=float).reshape(n)
        if self.position_fix is not None:
            self.position_fix = np.asarray(self.position_fix, dtype=bool).reshape(n)

    def __len__(self) -> int:
        return len(self.t_s)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def has(self, name: str) -> bool:
        """True when the column has at least one finite value."""
        return bool(np.isfinite(self.columns[name]).any())

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    @property
    def has_position(self) -> bool:
        return self.has("lat") and self.has("lon")

    @property
    def has_attitude(self) -> bool:
        return self.has("yaw_deg") or self.has("roll_deg") or self.has("pitch_deg")

    @property
    def has_gimbal(self) -> bool:
        return self.has("gimbal_pitch_deg") or self.has("gimbal_yaw_deg")

    def position_rows(self) -> np.ndarray:
        """Indices of rows with a finite latitude and longitude (fixes and interpolated rows)."""
        return np.flatnonzero(np.isfinite(self["lat"]) & np.isfinite(self["lon"]))

    def fix_rows(self) -> np.ndarray:
        """Indices of rows that are the log's own position fixes (not positions interpolated onto
        other messages' times)."""
        rows = self.position_rows()
        return rows if self.position_fix is None else rows[self.position_fix[rows]]

    def at(self, times_s, max_gap_s: float | None = None) -> dict[str, np.ndarray]:
        """Every column interpolated at ``times_s`` (same clock as ``t_s``).

        Continuous columns are linear (angles through their unwrapped values), discrete ones
        hold the previous sample; times outside a column's own samples, or inside a gap longer
        than ``max_gap_s``, give NaN.
        """
        times = np.atleast_1d(np.asarray(times_s, dtype=float))
        return {name: interp_column(self.t_s, self.columns[name], times, name, max_gap_s) for name in COLUMNS}

    def summary(self) -> dict:
        """The ``uvrsab telemetry --json`` object."""
        rows = self.position_rows()

        def point(i):
            if i is None:
                return None
            return {"lat": _num(self["lat"][i]), "lon": _num(self["lon"][i]), "alt_rel_m": _num(self["alt_rel_m"][i])}

        out = {
            "format": self.format,
            "samples": len(self),
            "duration_s": round(self.duration_s, 3),
            "first": point(rows[0] if len(rows) else None),
            "last": point(rows[-1] if len(rows) else None),
            "has_attitude": self.has_attitude,
            "has_gimbal": self.has_gimbal,
            "position_samples": int(len(self.fix_rows())),
            "position_source": self.sources.get("lat"),
            "utc_start": None if self.utc_start_s is None else
            dt.datetime.fromtimestamp(self.utc_start_s, dt.timezone.utc).isoformat(timespec="milliseconds"),
            "time_base": self.time_base,
            "columns": [c for c in COLUMNS if self.has(c)],
            "warnings": list(self.warnings),
        }
        if self.clock_start_local:
            out["clock_start_local"] = self.clock_start_local
        return out

    # -- npz -----------------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The table as named arrays for ``FlightDataset.write_arrays`` (``telemetry.npz``)."""
        arrays = {"t_s": self.t_s, **self.columns}
        if self.utc_s is not None:
            arrays["utc_s"] = self.utc_s
        if self.names is not None:
            arrays["names"] = np.asarray(self.names, dtype=str)
        if self.position_fix is not None:
            arrays["position_fix"] = self.position_fix
        meta = {"format": self.format, "source": self.source, "utc_start_s": self.utc_start_s,
                "time_base": self.time_base, "warnings": self.warnings, "sources": self.sources,
                "clock_start_local": self.clock_start_local}
        import json

        arrays["meta_json"] = np.asarray(json.dumps(meta))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "TelemetryTable":
        """Inverse of ``to_arrays``."""
        import json

        meta = json.loads(str(arrays["meta_json"]))
        return cls(
            t_s=arrays["t_s"], columns={c: arrays[c] for c in COLUMNS if c in arrays},
            format=meta["format"], source=meta.get("source", ""), utc_s=arrays.get("utc_s"),
            utc_start_s=meta.get("utc_start_s"), time_base=meta.get("time_base", "log"),
            names=[str(x) for x in arrays["names"]] if "names" in arrays else None,
            warnings=list(meta.get("warnings", [])), sources=dict(meta.get("sources", {})),
            clock_start_local=meta.get("clock_start_local"), position_fix=arrays.get("position_fix"),
        )


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def interp_column(t_src, values, times, name: str = "", max_gap_s: float | None = None) -> np.ndarray:
    """One column at ``times``: see ``TelemetryTable.at``."""
    t_src = np.asarray(t_src, float)
    values = np.asarray(values, float)
    ok = np.isfinite(values) & np.isfinite(t_src)
    out = np.full(len(times), np.nan)
    if not ok.any():
        return out
    ts, vs = t_src[ok], values[ok]
    # float noise in a frame's time (29.900000000000002) must not fall off the last sample
    times = np.where(np.abs(times - ts[0]) < 1e-6, ts[0], np.where(np.abs(times - ts[-1]) < 1e-6, ts[-1], times))
    if len(ts) == 1:
        out[np.isclose(times, ts[0], atol=1e-9)] = vs[0]
        return out
    inside = (times >= ts[0]) & (times <= ts[-1])
    if name in HOLD_COLUMNS:
        idx = np.clip(np.searchsorted(ts, times, side="right") - 1, 0, len(ts) - 1)
        out[inside] = vs[idx[inside]]
    elif name in ANGLE_COLUMNS:
        un = np.degrees(np.unwrap(np.radians(vs)))
        res = np.interp(times[inside], ts, un)
        if name in ("yaw_deg",):
            res = np.mod(res, 360.0)
        else:
            res = (res + 180.0) % 360.0 - 180.0
        out[inside] = res
    else:
        out[inside] = np.interp(times[inside], ts, vs)
    if max_gap_s is not None:
        hi = np.clip(np.searchsorted(ts, times, side="left"), 0, len(ts) - 1)
        lo = np.clip(hi - 1, 0, len(ts) - 1)
        exact = np.isclose(ts[hi], times, atol=1e-6, rtol=0) | np.isclose(ts[lo], times, atol=1e-6, rtol=0)
        gap = ts[hi] - ts[lo]
        out[(gap > max_gap_s) & ~exact] = np.nan
    return out


# ---------------------------------------------------------------------------------------------
# helpers the readers share


def merge_streams(streams: list[tuple[str, np.ndarray, dict[str, np.ndarray]]],
                  max_rate_hz: float = 50.0, max_gap_s: float = 5.0,
                  own_samples: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, str]]:
    """Put several asynchronous streams (``(label, t_s, {column: values})``) on one time axis.

    The axis is the union of the streams' sample times (a stream faster than ``max_rate_hz`` is
    thinned first), so each stream's own samples appear unchanged in the table; other times
    are interpolated (see ``interp_column``), never across gaps longer than ``max_gap_s``.
    Earlier streams win when two give the same column. ``own_samples``, when given, is filled with
    a boolean row mask per column: the rows that are the source stream's own samples.
    """
    kept = []
    for label, t, cols in streams:
        t = np.asarray(t, float)
        if len(t) == 0:
            continue
        order = np.argsort(t, kind="stable")
        t = t[order]
        cols = {k: np.asarray(v, float)[order] for k, v in cols.items()}
        uniq = np.concatenate([[True], np.diff(t) > 0])
        t = t[uniq]
        cols = {k: v[uniq] for k, v in cols.items()}
        if len(t) > 2 and max_rate_hz:
            step = max(1, int(round((len(t) - 1) / max(t[-1] - t[0], 1e-9) / max_rate_hz)))
            if step > 1:
                sel = np.arange(0, len(t), step)
                t = t[sel]
                cols = {k: v[sel] for k, v in cols.items()}
        kept.append((label, t, cols))
    if not kept:
        return np.zeros(0), {}, {}
    axis = np.unique(np.concatenate([t for _, t, _ in kept]))
    out: dict[str, np.ndarray] = {}
    sources: dict[str, str] = {}
    for label, t, cols in kept:
        for name, v in cols.items():
            if name in out or not np.isfinite(v).any():
                continue
            out[name] = interp_column(t, v, axis, name, max_gap_s)
            sources[name] = label
            if own_samples is not None:
                own_samples[name] = np.isin(axis, t[np.isfinite(v)])
    return axis, out, sources


GIMBAL_YAW_EARTH_FLAGS = 16 | 64  # MAVLink GIMBAL_DEVICE_FLAGS_YAW_LOCK | _YAW_IN_EARTH_FRAME


def gimbal_yaw_to_earth(columns: dict[str, np.ndarray], relative: np.ndarray | None) -> None:
    """Add the vehicle's yaw to gimbal yaw values logged relative to the vehicle (in place).

    ``relative`` marks those rows (True: relative to the vehicle); None means all rows are.
    """
    if "gimbal_yaw_deg" not in columns or "yaw_deg" not in columns:
        return
    rel = np.ones(len(columns["gimbal_yaw_deg"]), bool) if relative is None else np.asarray(relative, bool)
    g = columns["gimbal_yaw_deg"].copy()
    g[rel] = np.mod(g[rel] + columns["yaw_deg"][rel], 360.0)
    columns["gimbal_yaw_deg"] = g


GIMBAL_YAW_RELATIVE = "_gimbal_yaw_relative"  # a gimbal stream's per-row flag column: 1 where its yaw is relative


def gimbal_flags_to_earth(columns: dict[str, np.ndarray], sources: dict[str, str], gimbal_stream: str) -> None:
    """After ``merge_streams``: drop the ``GIMBAL_YAW_RELATIVE`` flag column and, when the gimbal
    yaw comes from ``gimbal_stream`` (the stream that carries the flags), turn its flagged rows
    to the earth frame (in place)."""
    rel = columns.pop(GIMBAL_YAW_RELATIVE, None)
    sources.pop(GIMBAL_YAW_RELATIVE, None)
    if rel is not None and sources.get("gimbal_yaw_deg") == gimbal_stream:
        gimbal_yaw_to_earth(columns, np.nan_to_num(rel) > 0.5)

def sanitize(columns: dict[str, np.ndarray], warnings: list[str]) -> dict[str, np.ndarray]:
    """Replace physically impossible values (from corrupt records) by NaN, with a warning."""
    limits = {"lat": (-90, 90), "lon": (-180, 180), "alt_amsl_m": (-1000, 20000), "alt_rel_m": (-5000, 20000),
              "alt_baro_m": (-5000, 20000), "roll_deg": (-360, 360), "pitch_deg": (-360, 360),
              "yaw_deg": (-720, 720), "gimbal_pitch_deg": (-360, 360), "gimbal_yaw_deg": (-720, 720),
              "gimbal_roll_deg": (-360, 360), "vel_n_m_s": (-500, 500), "vel_e_m_s": (-500, 500),
              "vel_d_m_s": (-500, 500), "fix_type": (0, 10), "satellites": (0, 255), "hdop": (0, 1000),
              "recording": (0, 1)}
    out = {}
    for name, v in columns.items():
        v = np.asarray(v, float).copy()
        lo, hi = limits.get(name, (-np.inf, np.inf))
        bad = np.isfinite(v) & ((v < lo) | (v > hi))
        if bad.any():
            warnings.append(f"{int(bad.sum())} {name} values out of range were dropped")
            v[bad] = np.nan
        out[name] = v
    if "lat" in out and "lon" in out:
        zero = (out["lat"] == 0) & (out["lon"] == 0)
        if zero.any():
            warnings.append(f"{int(zero.sum())} rows at (0, 0) (no GPS fix) have no position")
            out["lat"][zero] = np.nan
            out["lon"][zero] = np.nan
    if "yaw_deg" in out:
        out["yaw_deg"] = np.mod(out["yaw_deg"], 360.0)
    return out


def finish_table(t_s, columns, fmt: str, path: str | Path, warnings: list[str], **kw) -> TelemetryTable:
    """Common last step: sanitise, order by time, drop duplicate times, refuse an empty table."""
    t_s = np.asarray(t_s, float)
    columns = sanitize(columns, warnings)
    good_t = np.isfinite(t_s)
    if not good_t.all():
        warnings.append(f"{int((~good_t).sum())} rows without a valid time were dropped")
    order = np.argsort(np.where(good_t, t_s, np.inf), kind="stable")[: int(good_t.sum())]
    t_s = t_s[order]
    columns = {k: v[order] for k, v in columns.items()}
    names = kw.pop("names", None)
    utc = kw.pop("utc_s", None)
    if kw.get("position_fix") is not None:
        kw["position_fix"] = np.asarray(kw["position_fix"], bool)[order]
    if names is not None:
        names = [names[i] for i in order]
    if utc is not None:
        utc = np.asarray(utc, float)[order]
    if len(t_s) == 0:
        raise UserError(f"no usable {fmt} records in the file", path)
    return TelemetryTable(t_s=t_s, columns=columns, format=fmt, source=str(path), names=names, utc_s=utc,
                          warnings=warnings, **kw)


NEAR_VERTICAL_DEG = 75.0


def quat_to_attitude_deg(q0, q1, q2, q3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hamilton quaternion (w, x, y, z), body to NED, to the logged attitude: roll, pitch, yaw in
    degrees (ZYX, ``rotations.quat_to_euler_deg``) with the yaw in 0..360 and continuous at the nadir.

    Near pitch +-90 deg (a gimbal looking straight down) ZYX yaw and roll are ambiguous and
    flip by 180 deg as the pitch crosses -90; there (beyond ``NEAR_VERTICAL_DEG``) the yaw is
    the heading of the image's top edge (the body -z axis for a downward camera) and roll is 0,
    which is continuous through the nadir.
    """
    from ..rotations import quat_to_euler_deg as zyx_deg

    q0, q1, q2, q3 = np.broadcast_arrays(*(np.asarray(a, float) for a in (q0, q1, q2, q3)))
    roll, pitch, yaw = (np.radians(np.asarray(v, float)) for v in zyx_deg(q0, q1, q2, q3))
    near = np.abs(pitch) > np.radians(NEAR_VERTICAL_DEG)
    if np.any(near):
        r02 = 2 * (q1 * q3 + q0 * q2)
        r12 = 2 * (q2 * q3 - q0 * q1)
        sign = np.where(pitch < 0, -1.0, 1.0)
        yaw = np.where(near, np.arctan2(sign * r12, sign * r02), yaw)
        roll = np.where(near, 0.0, roll)
    return np.degrees(roll), np.degrees(pitch), np.mod(np.degrees(yaw), 360.0)


def baro_alt_from_pressure_m(press_pa: np.ndarray) -> np.ndarray:
    """Barometric altitude (ISA) relative to the first valid pressure in the log."""
    p = np.asarray(press_pa, float)
    ok = np.isfinite(p) & (p > 0)
    if not ok.any():
        return np.full(len(p), np.nan)
    p0 = p[ok][0]
    out = np.full(len(p), np.nan)
    out[ok] = 44330.0 * (1.0 - (p[ok] / p0) ** 0.190284)
    return out
