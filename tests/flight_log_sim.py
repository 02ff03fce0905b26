"""A drone's full flight log through known camera centres, simulated as a real log would read.

The vehicle flies through the camera centres in their order, in straight legs with a
minimum-jerk speed profile (at rest at each end, peak ``speed_m_s``), and hovers ``hover_s`` at
each centre, where the photo is taken (mid-hover). The log is sampled at ``rate_hz`` (its
rows start at a sub-sample phase, so the photo times fall between rows) and holds, as a
``TelemetryTable`` like ingest reads from a real log:

* GPS ``lat``/``lon``/``alt_amsl_m``: the true position plus, per axis, a Gauss-Markov error of
  ``gps_sigma_m`` with correlation time ``gps_corr_s`` (1 s: white from photo to photo, smooth
  within a second, so interpolating the log at a photo time does not average it down), plus an
  optional slowly varying bias (Gauss-Markov, ``gps_bias_sigma_m``, ``gps_bias_corr_s``);
* barometric ``alt_rel_m``: the true height above take-off plus a Gauss-Markov error of
  ``baro_sigma_m`` (1 s) and a constant offset ``baro_offset_m`` (the take-off point's height is
  not known exactly);
* GNSS velocity ``vel_n/e/d_m_s``: the true velocity plus white noise of ``velocity_sigma_m_s``
  per axis and sample.

The frames' poses come from the log as ingest makes them (``uvrsab_gcs.ingest.poses_at``), so
whatever reads them (the sfm stage's ``log_measurements``) sees what it would see on a user's
flight. Plain numpy; no pycolmap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uvrsab_gcs.dataset import Frame, _frame_pose
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.ingest import Capture, local_frame_for, poses_at
from uvrsab_gcs.telemetry import TelemetryTable

# Strecha's world frame has z down (the cameras' image-down axis is within 14 degrees of +z):
# east = x, north = -y, up = -z, a proper rotation
STRECHA_TO_ENU = np.diag([1.0, -1.0, -1.0])
ORIGIN = LocalFrame(46.5191, 6.5668, 400.0)  # the truth's ENU origin on the WGS84 ellipsoid


@dataclass
class LogNoise:
    gps_sigma_m: float = 0.3  # per axis (east, north and the GPS altitude alike), 1 sigma
    gps_corr_s: float = 1.0
    gps_bias_sigma_m: float = 0.0  # a slowly varying GPS bias per horizontal axis, 1 sigma
    gps_bias_corr_s: float = 120.0
    baro_sigma_m: float = 0.15  # the sfm stage's default SfmSettings.baro_sigma_m
    baro_corr_s: float = 1.0
    baro_offset_m: float = -0.8  # barometric height minus true height above take-off
    velocity_sigma_m_s: float = 0.05  # the sfm stage's default SfmSettings.velocity_sigma_m_s
    rate_hz: float = 10.0
    speed_m_s: float = 1.0  # peak speed on a leg
    hover_s: float = 1.0  # at each centre; the photo is taken mid-hover
    lead_s: float = 5.0  # logged hovering before the first and after the last photo

    def describe(self) -> str:
        bias = (f" + slow bias {self.gps_bias_sigma_m:g} m (Gauss-Markov {self.gps_bias_corr_s:g} s)"
                if self.gps_bias_sigma_m > 0 else "")
        return (f"log at {self.rate_hz:g} Hz; legs between centres, minimum-jerk, peak {self.speed_m_s:g} m/s, "
                f"hover {self.hover_s:g} s at each photo; GPS {self.gps_sigma_m:g} m per axis (Gauss-Markov "
                f"{self.gps_corr_s:g} s){bias}; barometer {self.baro_sigma_m:g} m (Gauss-Markov "
                f"{self.baro_corr_s:g} s) + offset {self.baro_offset_m:+g} m; GNSS velocity "
                f"{self.velocity_sigma_m_s:g} m/s per axis, white per sample")


def flight_path(centres_enu: np.ndarray, noise: LogNoise) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(log times (M,), true positions (M, 3), true velocities (M, 3), photo times (N,)) of a
    flight through ``centres_enu`` in order."""
    C = np.asarray(centres_enu, float)
    legs = np.linalg.norm(np.diff(C, axis=0), axis=1)
    dur = 1.875 * legs / noise.speed_m_s  # minimum jerk: peak speed 1.875 x the mean
    # events: hover at C0 (lead + hover), leg 0, hover at C1, ..., hover at C_{N-1} (hover + lead)
    starts, t = [], noise.lead_s + noise.hover_s
    photo = [noise.lead_s + noise.hover_s / 2]
    for k, d in enumerate(dur):
        starts.append(t)
        t += d + noise.hover_s
        photo.append(t - noise.hover_s / 2)
    end = t + noise.lead_s
    phase = 0.37 / noise.rate_hz
    ts = np.arange(phase, end, 1.0 / noise.rate_hz)
    pos = np.repeat(C[:1], len(ts), axis=0)
    vel = np.zeros((len(ts), 3))
    for k, (t0, d) in enumerate(zip(starts, dur)):
        after = ts >= t0 + d
        pos[after] = C[k + 1]
        on = (ts >= t0) & ~after
        u = (ts[on] - t0) / d
        f = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
        df = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / d
        step = C[k + 1] - C[k]
        pos[on] = C[k] + f[:, None] * step
        vel[on] = df[:, None] * step
    return ts, pos, vel, np.array(photo)


def gauss_markov(rng, n: int, dims: int, sigma: float, corr_s: float, dt_s: float) -> np.ndarray:
    """A stationary first-order Gauss-Markov error (n, dims) of standard deviation ``sigma``."""
    if sigma <= 0:
        return np.zeros((n, dims))
    a = np.exp(-dt_s / corr_s)
    w = rng.normal(size=(n, dims)) * sigma * np.sqrt(1 - a * a)
    out = np.empty((n, dims))
    out[0] = rng.normal(size=dims) * sigma
    for i in range(1, n):
        out[i] = a * out[i - 1] + w[i]
    return out


def simulated_log(centres_enu: np.ndarray, noise: LogNoise, seed: int,
                  origin: LocalFrame = ORIGIN) -> tuple[TelemetryTable, np.ndarray]:
    """(the flight's log as a TelemetryTable, the photo times on its clock)."""
    rng = np.random.default_rng(seed)
    ts, pos, vel, photo_t = flight_path(centres_enu, noise)
    n, dt = len(ts), 1.0 / noise.rate_hz
    gps = pos + gauss_markov(rng, n, 3, noise.gps_sigma_m, noise.gps_corr_s, dt)
    gps[:, :2] += gauss_markov(rng, n, 2, noise.gps_bias_sigma_m, noise.gps_bias_corr_s, dt)
    lat, lon, alt = origin.to_wgs84(gps[:, 0], gps[:, 1], gps[:, 2])
    takeoff_up = float(pos[0, 2])  # heights above take-off: the first photo's hover point
    baro = pos[:, 2] - takeoff_up + noise.baro_offset_m + gauss_markov(rng, n, 1, noise.baro_sigma_m,
                                                                        noise.baro_corr_s, dt)[:, 0]
    v = vel + rng.normal(size=vel.shape) * noise.velocity_sigma_m_s
    table = TelemetryTable(ts, {"lat": lat, "lon": lon, "alt_amsl_m": alt, "alt_rel_m": baro,
                                "vel_e_m_s": v[:, 0], "vel_n_m_s": v[:, 1], "vel_d_m_s": -v[:, 2],
                                "fix_type": np.full(n, 3.0)}, format="simulated", source="flight_log_sim")
    return table, photo_t


def gps_only(table: TelemetryTable) -> TelemetryTable:
    """The same log with only the GPS fixes (no barometer, no velocity)."""
    keep = ("lat", "lon", "alt_amsl_m", "fix_type")
    return TelemetryTable(table.t_s, {c: table[c] for c in keep}, format=table.format, source=table.source)


def log_frames(table: TelemetryTable, photo_t: np.ndarray, indices=None) -> tuple[list[Frame], str]:
    """The photos' frames with their poses as ingest makes them from ``table`` (the local frame at
    the first fix's take-off ground, as ingest's ``local_frame_for`` without a site): (frames,
    vertical reference). ``indices``: only these photos (the registered ones), in that order."""
    frame = local_frame_for(Capture(), table)
    idx = list(range(len(photo_t))) if indices is None else [int(k) for k in indices]
    poses, vertical = poses_at(table, photo_t[idx], frame)
    return [Frame(k, f"frames/{k:04d}.jpg", None, float(photo_t[k]), _frame_pose(p)) for k, p in zip(idx, poses)], vertical
