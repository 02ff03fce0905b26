"""The noise model of synthetic flights: telemetry errors of a consumer drone and image noise.

``--noise default`` is a consumer drone (DJI Mini class), so that accuracy figures measured on
synthetic flights are honest; ``--noise none`` turns everything off; ``--noise field`` is what
real drone video has on top of that (the camera's true intrinsics and lens distortion differ
from its nominal profile, a rolling shutter, motion blur, a lossy video codec at a consumer
bitrate, exposure and white-balance drift, a tilted and jittering gimbal, wind gusts, GPS
multipath and an altitude drift); ``--noise FILE`` reads a JSON object whose keys are any of
``NoiseModel``'s fields (missing keys keep the default value, unknown keys are an error). The
fields, with their values in ``default`` and ``field`` (0: off):

============================ ======== ======== =====================================================
key                          default  field    meaning
============================ ======== ======== =====================================================
gps_rate_hz                  5        5        GPS fix rate (GPS_RAW_INT, GLOBAL_POSITION_INT, SRT)
gps_horizontal_sigma_m       0.3      0.3      white noise per horizontal axis, 1 sigma
gps_vertical_sigma_m         0.5      0.5      white noise of GPS altitude, 1 sigma
gps_bias_m_at_300s           1.0      1.0      random-walk bias: RMS horizontal magnitude after 300 s
                                               (the vertical bias walks at the same rate per axis)
baro_rate_hz                 10       10       barometer rate (SCALED_PRESSURE, relative altitude)
baro_sigma_m                 0.1      0.1      barometric altitude white noise, 1 sigma
baro_drift_m_at_300s         0.3      0.3      barometric altitude random walk: RMS after 300 s
attitude_rate_hz             10       10       ATTITUDE and gimbal attitude rate
yaw_sigma_deg                1.0      1.0      heading white noise, 1 sigma
roll_pitch_sigma_deg         0.3      0.3      roll and pitch white noise, 1 sigma
gimbal_sigma_deg             0.3      0.3      gimbal pitch and yaw white noise, 1 sigma
time_offset_s                0.5      0.5      log time of the video start minus its true time: the
                                               analysis is not told (it is in frames_truth/poses.json)
image_sigma_dn               2.0      3.0      sensor noise, 1 sigma, in 8-bit digital numbers
exposure_sigma               0.04     0.08     auto-exposure gain variation between frames, 1 sigma
exposure_corr_s              3.0      3.0      correlation time of the exposure variation
motion_blur_samples          0        4        sub-frame renders averaged for motion blur (0: off)
shutter_s                    0.008    0.008    exposure time spanned by motion blur samples
lens_k1_min                  0        -0.15    radial distortion k1 (OpenCV), drawn uniformly in
lens_k1_max                  0        0.05     [lens_k1_min, lens_k1_max] per flight
lens_k2_max_abs              0        0.03     radial k2, drawn uniformly in [-max, max]
lens_tangential_max_abs      0        0.001    tangential p1 and p2, each drawn in [-max, max]
focal_error_min_pct          0        2        the true focal length differs from the nominal profile's
focal_error_max_pct          0        5        by a drawn magnitude in [min, max] %, sign random
principal_point_max_px       0        4        true principal point off the image centre, per axis in
                                               [-max, max] pixels at 1280 px width (scaled with width)
readout_s                    0        0.030    rolling shutter: time from the first row to the last
                                               (row r at t + (r / (H - 1) - 0.5) * readout_s)
rolling_shutter_bands        32       32       row bands with their own pose (at most one per row)
video_bits_per_pixel         0        0.3      H.264 bitrate per pixel and frame of the aircraft's
                                               recording (0: OpenCV's mp4v at its own rate); 0.3 is
                                               a DJI Mini/Mavic class's 100 Mbit/s 4K30 or 40 Mbit/s
                                               2.7K30; see ``H264_STAND_IN`` for how it is encoded
white_balance_sigma          0        0.03     red and blue gain drift (auto white balance), 1 sigma
white_balance_corr_s         10       10       correlation time of the white-balance drift
vignetting_corner            0        0.25     light lost in the image corners (cos^4-like falloff)
gimbal_roll_min_deg          0        0.5      gimbal horizon tilt, a drawn magnitude in [min, max],
gimbal_roll_max_deg          0        1.0      sign random; not in the logs (they say roll 0)
gimbal_jitter_min_deg        0        0.5      gimbal jitter per axis (roll, pitch, yaw), RMS drawn in
gimbal_jitter_max_deg        0        1.0      [min, max] per flight; pitch and yaw jitter are in the
                                               logged gimbal attitude (with its noise), roll is not
gimbal_jitter_max_hz         2.0      2.0      highest frequency of the jitter (sum of sinusoids)
wind_min_m_s                 0        2        mean wind speed, drawn in [min, max] per flight, from a
wind_max_m_s                 0        6        direction drawn uniformly
wind_gust_sigma_m_s          0        1.5      gusts: RMS per horizontal axis (vertical: a third)
wind_gust_corr_s             3.0      3.0      gusts' time scale (sum of sinusoids up to 1 / this)
wind_drag_per_s              0.3      0.3      how hard the air pushes: drag acceleration per m/s of
                                               airspeed (the vehicle's linear drag over its mass)
wind_rejection_s             1.0      1.0      the controller's time to learn the drag (steady wind)
wind_hold_hz                 0.15     0.15     the position loop's bandwidth that pulls a push back
gps_multipath_per_min        0        1.0      GPS multipath steps per minute (Poisson)
gps_multipath_step_m         0        1.5      a step's horizontal offset, RMS magnitude
gps_multipath_duration_s     0        15       a step's mean duration (exponential)
altitude_drift_max_m_per_min 0        0.3      slow barometric altitude drift: a rate drawn in
                                               [-max, max] m/min per flight (on top of the walk)
============================ ======== ======== =====================================================

Every drawn value of a flight comes from the flight's seed (``draw_field_terms``) and is written
to the flight's ``truth.json`` (``camera``, ``field_draws``), never to what the analysis reads: the
camera file the flight ships (``camera.json``, and the mission's camera) is the nominal one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from uvrsab_gcs.dataset import read_json_file
from uvrsab_gcs.errors import UserError


@dataclass(frozen=True)
class NoiseModel:
    """Every noise term of a synthetic flight (see the module docstring for the meaning)."""

    gps_rate_hz: float = 5.0
    gps_horizontal_sigma_m: float = 0.3
    gps_vertical_sigma_m: float = 0.5
    gps_bias_m_at_300s: float = 1.0
    baro_rate_hz: float = 10.0
    baro_sigma_m: float = 0.1
    baro_drift_m_at_300s: float = 0.3
    attitude_rate_hz: float = 10.0
    yaw_sigma_deg: float = 1.0
    roll_pitch_sigma_deg: float = 0.3
    gimbal_sigma_deg: float = 0.3
    time_offset_s: float = 0.5
    image_sigma_dn: float = 2.0
    exposure_sigma: float = 0.04
    exposure_corr_s: float = 3.0
    motion_blur_samples: int = 0
    shutter_s: float = 0.008
    # the field terms (all off in default and none)
    lens_k1_min: float = 0.0
    lens_k1_max: float = 0.0
    lens_k2_max_abs: float = 0.0
    lens_tangential_max_abs: float = 0.0
    focal_error_min_pct: float = 0.0
    focal_error_max_pct: float = 0.0
    principal_point_max_px: float = 0.0
    readout_s: float = 0.0
    rolling_shutter_bands: int = 32
    video_bits_per_pixel: float = 0.0
    white_balance_sigma: float = 0.0
    white_balance_corr_s: float = 10.0
    vignetting_corner: float = 0.0
    gimbal_roll_min_deg: float = 0.0
    gimbal_roll_max_deg: float = 0.0
    gimbal_jitter_min_deg: float = 0.0
    gimbal_jitter_max_deg: float = 0.0
    gimbal_jitter_max_hz: float = 2.0
    wind_min_m_s: float = 0.0
    wind_max_m_s: float = 0.0
    wind_gust_sigma_m_s: float = 0.0
    wind_gust_corr_s: float = 3.0
    wind_drag_per_s: float = 0.3
    wind_rejection_s: float = 1.0
    wind_hold_hz: float = 0.15
    gps_multipath_per_min: float = 0.0
    gps_multipath_step_m: float = 0.0
    gps_multipath_duration_s: float = 0.0
    altitude_drift_max_m_per_min: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def has_field_terms(self) -> bool:
        """True when any term beyond the default profile's kinds is on (``field``, or a file using them)."""
        return any(getattr(self, k) != getattr(DEFAULT_NOISE, k) for k in FIELD_TERMS)

    @property
    def has_wind(self) -> bool:
        return self.wind_max_m_s > 0 or self.wind_gust_sigma_m_s > 0

    @property
    def has_gimbal_error(self) -> bool:
        return self.gimbal_roll_max_deg > 0 or self.gimbal_jitter_max_deg > 0


def wind_of(model: NoiseModel, draws: "FieldDraws"):
    """The flight's ``simlogs.kinematics.Wind`` (None in calm air)."""
    from .kinematics import Wind

    if not model.has_wind:
        return None
    return Wind(mean_m_s=(*draws.wind_mean_m_s, 0.0), gusts=draws.wind_gusts, drag_per_s=model.wind_drag_per_s,
                rejection_s=model.wind_rejection_s, hold_hz=model.wind_hold_hz)


_OLD_FIELDS = ("gps_rate_hz", "gps_horizontal_sigma_m", "gps_vertical_sigma_m", "gps_bias_m_at_300s", "baro_rate_hz",
               "baro_sigma_m", "baro_drift_m_at_300s", "attitude_rate_hz", "yaw_sigma_deg", "roll_pitch_sigma_deg",
               "gimbal_sigma_deg", "time_offset_s", "image_sigma_dn", "exposure_sigma", "exposure_corr_s",
               "motion_blur_samples", "shutter_s")
FIELD_TERMS = tuple(f.name for f in fields(NoiseModel) if f.name not in _OLD_FIELDS)
_RATES = ("gps_rate_hz", "baro_rate_hz", "attitude_rate_hz")
_SIGMAS = tuple(k for k in _OLD_FIELDS if k not in _RATES + ("time_offset_s", "motion_blur_samples",
                                                             "shutter_s", "exposure_corr_s"))
_INTEGERS = ("motion_blur_samples", "rolling_shutter_bands")
_SIGNED = ("lens_k1_min", "lens_k1_max")  # may be negative (barrel distortion)
_POSITIVE = _RATES + ("rolling_shutter_bands", "exposure_corr_s", "white_balance_corr_s", "gimbal_jitter_max_hz",
                      "wind_gust_corr_s", "wind_rejection_s", "wind_hold_hz")
_RANGES = (("lens_k1_min", "lens_k1_max"), ("focal_error_min_pct", "focal_error_max_pct"),
           ("gimbal_roll_min_deg", "gimbal_roll_max_deg"), ("gimbal_jitter_min_deg", "gimbal_jitter_max_deg"),
           ("wind_min_m_s", "wind_max_m_s"))

DEFAULT_NOISE = NoiseModel()
NO_NOISE = replace(DEFAULT_NOISE, **{k: 0.0 for k in _SIGMAS}, time_offset_s=0.0, motion_blur_samples=0)
FIELD_NOISE = replace(
    DEFAULT_NOISE, image_sigma_dn=3.0, exposure_sigma=0.08, motion_blur_samples=4,
    lens_k1_min=-0.15, lens_k1_max=0.05, lens_k2_max_abs=0.03, lens_tangential_max_abs=0.001,
    focal_error_min_pct=2.0, focal_error_max_pct=5.0, principal_point_max_px=4.0, readout_s=0.030,
    video_bits_per_pixel=0.3, white_balance_sigma=0.03, vignetting_corner=0.25,
    gimbal_roll_min_deg=0.5, gimbal_roll_max_deg=1.0, gimbal_jitter_min_deg=0.5, gimbal_jitter_max_deg=1.0,
    wind_min_m_s=2.0, wind_max_m_s=6.0, wind_gust_sigma_m_s=1.5,
    gps_multipath_per_min=1.0, gps_multipath_step_m=1.5, gps_multipath_duration_s=15.0,
    altitude_drift_max_m_per_min=0.3)
PROFILES = {"default": DEFAULT_NOISE, "none": NO_NOISE, "field": FIELD_NOISE}


def load_noise(spec: str | Path | None) -> NoiseModel:
    """``default``, ``none``, ``field`` or a JSON file of ``NoiseModel`` fields (over the default)."""
    if spec is None:
        return DEFAULT_NOISE
    if str(spec) in PROFILES:
        return PROFILES[str(spec)]
    path = Path(spec)
    if not path.is_file():
        raise UserError("noise file not found (use --noise default, none, field or a JSON file)", path)
    return noise_from_dict(read_json_file(path, "noise file"), source=str(path))


def noise_name(model: NoiseModel) -> str | None:
    """``default``, ``none`` or ``field`` when ``model`` is that profile, else None."""
    return next((name for name, m in PROFILES.items() if m == model), None)


def noise_from_dict(obj: dict, source: str | None = None) -> NoiseModel:
    """A ``NoiseModel`` from a dict of field overrides; raises ``UserError`` on bad values."""
    if not isinstance(obj, dict):
        raise UserError("noise file must hold a JSON object of noise terms", source)
    known = {f.name: f.type for f in fields(NoiseModel)}
    unknown = sorted(set(obj) - set(known))
    if unknown:
        raise UserError(f"unknown noise terms: {', '.join(unknown)} (known: {', '.join(known)})", source)
    values = {}
    for k, v in obj.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UserError(f"noise term {k} must be a number, got {v!r}", source)
        if v < 0 and k not in _SIGNED:
            raise UserError(f"noise term {k} must be a non-negative number, got {v!r}", source)
        if k in _INTEGERS and v != int(v):
            raise UserError(f"noise term {k} must be a whole number, got {v!r}", source)
        values[k] = int(v) if k in _INTEGERS else float(v)
    for k in _POSITIVE:
        if k in values and values[k] <= 0:
            raise UserError(f"noise term {k} must be positive", source)
    model = replace(DEFAULT_NOISE, **values)
    for lo, hi in _RANGES:
        if getattr(model, lo) > getattr(model, hi):
            raise UserError(f"noise term {lo} ({getattr(model, lo):g}) is above {hi} ({getattr(model, hi):g})",
                            source)
    for k in ("vignetting_corner",):
        if getattr(model, k) >= 1.0:
            raise UserError(f"noise term {k} must be below 1, got {getattr(model, k):g}", source)
    if model.focal_error_max_pct >= 50.0:
        raise UserError(f"noise term focal_error_max_pct must be below 50, got {model.focal_error_max_pct:g}", source)
    return model


def random_walk(rng: np.random.Generator, t_s: np.ndarray, rms_at_300s: float, dims: int = 1) -> np.ndarray:
    """A Brownian random walk sampled at ``t_s`` whose RMS (over all ``dims`` axes together)
    reaches ``rms_at_300s`` after 300 s; starts at 0. Shape (len(t_s), dims)."""
    t = np.asarray(t_s, float)
    if rms_at_300s <= 0 or len(t) == 0:
        return np.zeros((len(t), dims))
    per_axis = rms_at_300s / math.sqrt(dims * 300.0)  # metres per sqrt(second) per axis
    dt = np.diff(t, prepend=t[0])
    steps = rng.normal(size=(len(t), dims)) * (per_axis * np.sqrt(dt))[:, None]
    return np.cumsum(steps, axis=0)


def exposure_gains(rng: np.random.Generator, t_s: np.ndarray, model: NoiseModel) -> np.ndarray:
    """Per-frame auto-exposure gain around 1 (an AR(1) process with the model's sigma and correlation time)."""
    t = np.asarray(t_s, float)
    if model.exposure_sigma <= 0 or len(t) == 0:
        return np.ones(len(t))
    out = np.empty(len(t))
    x = rng.normal() * model.exposure_sigma
    for i in range(len(t)):
        if i:
            a = math.exp(-max(t[i] - t[i - 1], 0.0) / max(model.exposure_corr_s, 1e-6))
            x = a * x + math.sqrt(1 - a * a) * model.exposure_sigma * rng.normal()
        out[i] = x
    return np.exp(out)


_NORMAL_BANK: np.ndarray | None = None
_BANK_SIZE = 1 << 22  # 4 M standard normal draws (16 MB), made once per process


def _normal_bank() -> np.ndarray:
    global _NORMAL_BANK
    if _NORMAL_BANK is None:
        _NORMAL_BANK = np.random.default_rng(20220815).standard_normal(_BANK_SIZE, dtype=np.float32)
    return _NORMAL_BANK


def add_sensor_noise(rgb_float: np.ndarray, sigma_dn: float, gain: float, rng: np.random.Generator) -> np.ndarray:
    """An 8-bit image from linear-ish float RGB in [0, 255]: exposure gain, Gaussian sensor noise, clipping.

    The noise is luminance noise (one draw per pixel, shared by the channels); each frame reads
    its draws from a fixed bank of normal numbers at an offset drawn from ``rng``, which costs
    nothing per frame and is white within the frame (frames that fall on overlapping stretches
    of the bank get the same values at other pixels, which no image analysis can exploit)."""
    img = rgb_float * np.float32(gain)
    if sigma_dn > 0:
        n = img.shape[0] * img.shape[1]
        bank = _normal_bank()
        if n <= len(bank) // 2:
            off = int(rng.integers(0, len(bank) - n))
            noise = bank[off:off + n].reshape(img.shape[:-1] + (1,))
        else:
            noise = rng.standard_normal(img.shape[:-1] + (1,), dtype=np.float32)
        img += noise * np.float32(sigma_dn)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------------------
# the field profile's per-flight draws


@dataclass(frozen=True)
class SumOfSines:
    """A smooth random signal, defined at any time: ``sum(amp * cos(2 pi freq t + phase))``."""

    freq_hz: np.ndarray
    phase_rad: np.ndarray
    amp: np.ndarray

    def __call__(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, float)
        return np.cos(2 * np.pi * t[..., None] * self.freq_hz + self.phase_rad) @ self.amp

    @classmethod
    def draw(cls, rng: np.random.Generator, rms: float, max_hz: float, n: int = 24,
             corr_s: float | None = None) -> "SumOfSines":
        """RMS ``rms``; frequencies uniform up to ``max_hz``, or (``corr_s``) from the spectrum of an
        exponentially correlated process with that correlation time (capped at ``max_hz``)."""
        if corr_s is not None:
            f = np.abs(np.tan(np.pi * (rng.random(n) - 0.5))) / (2 * np.pi * corr_s)  # |Cauchy|
            f = np.minimum(f, max_hz)
        else:
            f = rng.uniform(0.05 * max_hz, max_hz, n)
        return cls(f, rng.uniform(0, 2 * np.pi, n), np.full(n, rms * math.sqrt(2.0 / n)))

    def as_dict(self) -> dict:
        return {"freq_hz": np.round(self.freq_hz, 6).tolist(), "phase_rad": np.round(self.phase_rad, 6).tolist(),
                "amp": np.round(self.amp, 6).tolist()}


@dataclass(frozen=True)
class FieldDraws:
    """What ``draw_field_terms`` drew for one flight (all zero for ``default`` and ``none``)."""

    k1: float
    k2: float
    p1: float
    p2: float
    focal_scale: float  # true focal length over the nominal one
    principal_offset_px: tuple[float, float]  # true principal point minus the image centre, at the render size
    readout_s: float
    gimbal_roll_deg: float  # the horizon tilt
    gimbal_jitter_rms_deg: float
    jitter: tuple[SumOfSines, SumOfSines, SumOfSines] | None  # roll, pitch, yaw
    wind_mean_m_s: tuple[float, float]  # east, north
    wind_gusts: tuple[SumOfSines, SumOfSines, SumOfSines] | None  # east, north, up
    altitude_drift_m_per_min: float

    @property
    def distortion(self) -> tuple[float, float, float, float, float]:
        return (self.k1, self.k2, self.p1, self.p2, 0.0)

    def gimbal_error_deg(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(roll, pitch, yaw) errors of the gimbal at ``t_s``: the tilt plus the jitter."""
        t = np.asarray(t_s, float)
        if self.jitter is None:
            zero = np.zeros(t.shape)
            return zero + self.gimbal_roll_deg, zero, zero
        return (self.gimbal_roll_deg + self.jitter[0](t), self.jitter[1](t), self.jitter[2](t))

    def as_dict(self) -> dict:
        return {"k1": self.k1, "k2": self.k2, "p1": self.p1, "p2": self.p2, "focal_scale": self.focal_scale,
                "focal_change_pct": round((self.focal_scale - 1.0) * 100.0, 6),
                "principal_offset_px": list(self.principal_offset_px), "readout_s": self.readout_s,
                "gimbal_roll_deg": self.gimbal_roll_deg, "gimbal_jitter_rms_deg": self.gimbal_jitter_rms_deg,
                "gimbal_jitter": None if self.jitter is None else dict(zip(("roll", "pitch", "yaw"),
                                                                         (j.as_dict() for j in self.jitter))),
                "wind_mean_m_s": list(self.wind_mean_m_s),
                "wind_speed_m_s": round(math.hypot(*self.wind_mean_m_s), 6),
                "wind_gusts": None if self.wind_gusts is None else dict(zip(("east", "north", "up"),
                                                                           (g.as_dict() for g in self.wind_gusts))),
                "altitude_drift_m_per_min": self.altitude_drift_m_per_min}


def draw_field_terms(model: NoiseModel, seed: int, width_px: int) -> FieldDraws:
    """The flight's draws of the field terms, from its own generator (``[seed, 101]``: the default
    profile's streams are untouched). A term that is off draws nothing and is 0."""
    rng = np.random.default_rng([int(seed), 101])

    def uniform(lo, hi):
        return float(rng.uniform(lo, hi)) if hi > lo else float(lo)

    def signed_magnitude(lo, hi):
        m = uniform(lo, hi)
        return m * (1.0 if rng.random() < 0.5 else -1.0) if m else 0.0

    k1 = uniform(model.lens_k1_min, model.lens_k1_max)
    k2 = uniform(-model.lens_k2_max_abs, model.lens_k2_max_abs)
    p1 = uniform(-model.lens_tangential_max_abs, model.lens_tangential_max_abs)
    p2 = uniform(-model.lens_tangential_max_abs, model.lens_tangential_max_abs)
    focal_scale = 1.0 + signed_magnitude(model.focal_error_min_pct, model.focal_error_max_pct) / 100.0
    pp = model.principal_point_max_px * width_px / 1280.0
    principal = (uniform(-pp, pp), uniform(-pp, pp))
    roll = signed_magnitude(model.gimbal_roll_min_deg, model.gimbal_roll_max_deg)
    jitter_rms = uniform(model.gimbal_jitter_min_deg, model.gimbal_jitter_max_deg)
    jitter = tuple(SumOfSines.draw(rng, jitter_rms, model.gimbal_jitter_max_hz) for _ in range(3)) \
        if jitter_rms > 0 else None
    wind_speed = uniform(model.wind_min_m_s, model.wind_max_m_s)
    wind_dir = uniform(0.0, 2 * math.pi) if wind_speed > 0 else 0.0
    gusts = None
    if model.wind_gust_sigma_m_s > 0:
        s = model.wind_gust_sigma_m_s
        gusts = tuple(SumOfSines.draw(rng, rms, 2.0, corr_s=model.wind_gust_corr_s) for rms in (s, s, s / 3.0))
    drift = uniform(-model.altitude_drift_max_m_per_min, model.altitude_drift_max_m_per_min)
    return FieldDraws(k1=k1, k2=k2, p1=p1, p2=p2, focal_scale=focal_scale, principal_offset_px=principal,
                      readout_s=float(model.readout_s), gimbal_roll_deg=roll, gimbal_jitter_rms_deg=jitter_rms,
                      jitter=jitter, wind_mean_m_s=(wind_speed * math.sin(wind_dir), wind_speed * math.cos(wind_dir)),
                      wind_gusts=gusts, altitude_drift_m_per_min=drift)


def check_distortion_does_not_fold(dist, r_max: float, source: str | None = None) -> None:
    """``UserError`` when Brown radial distortion folds the image back before the radius ``r_max``
    (normalised), i.e. when r (1 + k1 r^2 + k2 r^4 + k3 r^6) stops increasing."""
    k1, k2, _, _, k3 = (list(map(float, dist)) + [0.0] * 5)[:5]
    r = np.linspace(0.0, r_max, 512)
    slope = 1 + 3 * k1 * r ** 2 + 5 * k2 * r ** 4 + 7 * k3 * r ** 6
    if slope.min() <= 0.05:
        r_fold = float(r[np.argmax(slope <= 0.05)])
        raise UserError(f"lens distortion k1 {k1:g}, k2 {k2:g}, k3 {k3:g} folds the image at normalised radius "
                        f"{r_fold:.2f} (the image reaches {r_max:.2f}): lower lens_k1/lens_k2", source)


def multipath_events(model: NoiseModel, seed: int, t0_s: float, t1_s: float) -> list[dict]:
    """GPS multipath steps over [t0, t1]: Poisson starts, exponential durations, Gaussian
    horizontal offsets (``[seed, 104]``). Each ``{"start_s", "duration_s", "east_m", "north_m"}``."""
    if model.gps_multipath_per_min <= 0 or model.gps_multipath_step_m <= 0 or t1_s <= t0_s:
        return []
    rng = np.random.default_rng([int(seed), 104])
    rate_per_s = model.gps_multipath_per_min / 60.0
    out, t = [], t0_s
    while True:
        t += float(rng.exponential(1.0 / rate_per_s))
        if t > t1_s:
            return out
        de, dn = rng.normal(size=2) * model.gps_multipath_step_m / math.sqrt(2.0)
        out.append({"start_s": round(t, 6), "duration_s": round(float(rng.exponential(
            max(model.gps_multipath_duration_s, 1e-3))), 6), "east_m": round(float(de), 6), "north_m": round(float(dn), 6)})


def multipath_offsets_m(events: list[dict], t_s: np.ndarray) -> np.ndarray:
    """(N, 2) east and north offsets of the GPS at ``t_s`` from ``multipath_events``."""
    t = np.asarray(t_s, float)
    out = np.zeros((len(t), 2))
    for e in events:
        on = (t >= e["start_s"]) & (t < e["start_s"] + e["duration_s"])
        out[on] += (e["east_m"], e["north_m"])
    return out


def white_balance_gains(rng: np.random.Generator, t_s: np.ndarray, model: NoiseModel) -> np.ndarray:
    """Per-frame (R, G, B) white-balance gains: red and blue drift (AR(1)), green 1. Shape (N, 3)."""
    t = np.asarray(t_s, float)
    out = np.ones((len(t), 3))
    if model.white_balance_sigma <= 0 or len(t) == 0:
        return out
    corr = replace(model, exposure_sigma=model.white_balance_sigma, exposure_corr_s=model.white_balance_corr_s)
    out[:, 0] = exposure_gains(rng, t, corr)
    out[:, 2] = exposure_gains(rng, t, corr)
    return out


def vignetting_map(width_px: int, height_px: int, corner_loss: float, K: np.ndarray) -> np.ndarray | None:
    """Per-pixel light falloff (H, W, 1) float32, cos^4 of the off-axis angle scaled so that the
    image corners lose ``corner_loss``; None when off."""
    if corner_loss <= 0:
        return None
    u, v = np.meshgrid(np.arange(width_px), np.arange(height_px))
    r2 = ((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2
    cos4 = 1.0 / (1.0 + r2) ** 2
    corner = float(cos4.min())
    fall = 1.0 - (1.0 - cos4) * (corner_loss / max(1.0 - corner, 1e-9))
    return fall.astype(np.float32)[..., None]
