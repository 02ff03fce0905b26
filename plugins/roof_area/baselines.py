"""The positions that parallax baselines are measured with: the log's GNSS velocity integrated
between frames, else each position from a straight-line fit in time over its neighbours (the
GPS's white noise, a few decimetres per fix, is most of a short baseline's error)."""

from __future__ import annotations

import dataclasses

import numpy as np


def baseline_poses(frames, table, window_s: float) -> dict:
    """Frame file -> the pose to measure baselines with: the velocity track where the log has
    one (see ``velocity_track_poses``), else the line fit (``line_fit_poses``); empty when neither
    applies (each frame keeps its own pose)."""
    return velocity_track_poses(frames, table) or line_fit_poses(frames, window_s)


def velocity_track_poses(frames, table, max_gap_s: float = 1.0) -> dict:
    """Frame file -> pose whose position is the log's GNSS velocity integrated to the frame's log
    time, anchored on the frames' mean logged position: a Doppler velocity integrated over a few
    seconds gives the baselines between frames to centimetres, where differenced GPS fixes are
    decimetres off. Empty when the log has no velocity or a gap over ``max_gap_s`` in it."""
    cols = ("vel_e_m_s", "vel_n_m_s", "vel_d_m_s")
    if table is None or len(table) < 2 or not all(table.has(c) for c in cols):
        return {}
    posed = [f for f in frames if f.pose is not None and f.pose.enu_m is not None and f.t_s is not None]
    if len(posed) < 2:
        return {}
    t_log = np.asarray(table.t_s, float)
    vel = np.column_stack([table["vel_e_m_s"], table["vel_n_m_s"], -np.asarray(table["vel_d_m_s"], float)])
    ok = np.isfinite(vel).all(axis=1) & np.isfinite(t_log)
    t_log, vel = t_log[ok], vel[ok]
    t = np.array([float(f.t_s) for f in posed])
    inside = (t_log >= t.min() - max_gap_s) & (t_log <= t.max() + max_gap_s)
    if inside.sum() < 2 or np.diff(t_log[inside]).max() > max_gap_s or t.min() < t_log[0] or t.max() > t_log[-1]:
        return {}
    steps = 0.5 * (vel[1:] + vel[:-1]) * np.diff(t_log)[:, None]
    track = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    at = np.column_stack([np.interp(t, t_log, track[:, k]) for k in range(3)])
    logged = np.array([f.pose.enu_m for f in posed])
    at += logged.mean(axis=0) - at.mean(axis=0)
    return {f.file: dataclasses.replace(f.pose, east_m=float(e), north_m=float(n), up_m=float(u))
            for f, (e, n, u) in zip(posed, at)}


def line_fit_poses(frames, window_s: float, min_frames: int = 5) -> dict:
    """Frame file -> pose with its position replaced by a straight-line fit in time (position =
    a + b t, least squares) over the frames within ``window_s`` either side, taken at the frame's
    own time (the flight path is smooth over seconds). Frames without a time or with too few
    neighbours keep their pose."""
    posed = [f for f in frames if f.pose is not None and f.pose.enu_m is not None and f.t_s is not None]
    if window_s <= 0 or len(posed) < min_frames:
        return {}
    t = np.array([float(f.t_s) for f in posed])
    P = np.array([f.pose.enu_m for f in posed])
    out = {}
    for k, f in enumerate(posed):
        near = np.abs(t - t[k]) <= window_s
        if near.sum() < min_frames:
            continue
        dt = t[near] - t[k]
        A = np.column_stack([np.ones(near.sum()), dt])  # a line: offset and slope
        coef, *_ = np.linalg.lstsq(A, P[near], rcond=None)
        e, n, u = coef[0]
        out[f.file] = dataclasses.replace(f.pose, east_m=float(e), north_m=float(n), up_m=float(u))
    return out
