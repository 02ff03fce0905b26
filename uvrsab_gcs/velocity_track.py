"""The log's GNSS velocity integrated over time: a relative track between frames, good to
centimetres over a few seconds where differenced GPS fixes are decimetres off. Used by the sfm
stage (a scale source) and by roof_area (the baselines between frames)."""

from __future__ import annotations

import numpy as np

VELOCITY_COLUMNS = ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")


def log_velocity_enu(table) -> np.ndarray | None:
    """(N, 3) east, north, up velocity (m/s) at the telemetry table's ``t_s``; None when the log
    lacks one of the three axes."""
    if table is None or not all(table.has(c) for c in VELOCITY_COLUMNS):
        return None
    return np.column_stack([table["vel_e_m_s"], table["vel_n_m_s"], -np.asarray(table["vel_d_m_s"], float)])


def integrated_track(t_tel_s: np.ndarray, vel_enu_m_s: np.ndarray, t_frames_s: np.ndarray,
                     max_gap_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The velocity integrated (trapezoid on the log's own samples) at each frame time, and a
    stretch id per frame: a new stretch starts where the velocity has a gap over ``max_gap_s``
    (the offset between stretches is unknown); NaN and -1 outside the velocity's samples."""
    ok = np.isfinite(t_tel_s) & np.isfinite(vel_enu_m_s).all(axis=1)
    t, v = np.asarray(t_tel_s, float)[ok], np.asarray(vel_enu_m_s, float)[ok]
    order = np.argsort(t)
    t, v = t[order], v[order]
    keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
    t, v = t[keep], v[keep]
    tf = np.asarray(t_frames_s, float)
    if len(t) < 2:
        return np.full((len(tf), 3), np.nan), np.full(len(tf), -1)
    cum = np.vstack([np.zeros(3), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    seg_of_sample = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    k = np.clip(np.searchsorted(t, np.nan_to_num(tf)) - 1, 0, len(t) - 2)
    dt = tf - t[k]
    frac = dt / (t[k + 1] - t[k])
    v_q = v[k] + (v[k + 1] - v[k]) * frac[:, None]
    track = cum[k] + 0.5 * (v[k] + v_q) * dt[:, None]
    seg = seg_of_sample[k].copy()
    out = ~np.isfinite(tf) | (tf < t[0]) | (tf > t[-1]) | (t[k + 1] - t[k] > max_gap_s)
    track[out] = np.nan
    seg[out] = -1
    return track, seg
