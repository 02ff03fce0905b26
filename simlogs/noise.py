"""The noise model of synthetic flights: telemetry errors of a consumer drone and image noise.

``--noise default`` is a consumer drone (DJI Mini class), so that accuracy figures measured on
synthetic flights are honest; ``--noise none`` turns everything off; ``--noise FILE`` reads a
JSON object whose keys are any of ``NoiseModel``'s fields (missing keys keep the default value,
unknown keys are an error). The fields, with their defaults:

========================== ======== =====================================================
key                        default  meaning
========================== ======== =====================================================
gps_rate_hz                5        GPS fix rate (GPS_RAW_INT, GLOBAL_POSITION_INT, SRT)
gps_horizontal_sigma_m     0.3      white noise per horizontal axis, 1 sigma
gps_vertical_sigma_m       0.5      white noise of GPS altitude, 1 sigma
gps_bias_m_at_300s         1.0      random-walk bias: RMS horizontal magnitude after 300 s
                                    (the vertical bias walks at the same rate per axis)
baro_rate_hz               10       barometer rate (SCALED_PRESSURE, relative altitude)
baro_sigma_m               0.1      barometric altitude white noise, 1 sigma
baro_drift_m_at_300s       0.3      barometric altitude random walk: RMS after 300 s
attitude_rate_hz           10       ATTITUDE and gimbal attitude rate
yaw_sigma_deg              1.0      heading white noise, 1 sigma
roll_pitch_sigma_deg       0.3      roll and pitch white noise, 1 sigma
gimbal_sigma_deg           0.3      gimbal pitch and yaw white noise, 1 sigma
time_offset_s              0.5      log time of the video start minus its true time: the
                                    analysis is not told (it is in frames_truth/poses.json)
image_sigma_dn             2.0      sensor noise, 1 sigma, in 8-bit digital numbers
exposure_sigma             0.04     auto-exposure gain variation between frames, 1 sigma
exposure_corr_s            3.0      correlation time of the exposure variation
motion_blur_samples        0        sub-frame renders averaged for motion blur (0: off)
shutter_s                  0.008    exposure time spanned by motion blur samples
========================== ======== =====================================================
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

    def as_dict(self) -> dict:
        return asdict(self)


_RATES = ("gps_rate_hz", "baro_rate_hz", "attitude_rate_hz")
_SIGMAS = tuple(f.name for f in fields(NoiseModel) if f.name not in _RATES + ("time_offset_s", "motion_blur_samples",
                                                                             "shutter_s", "exposure_corr_s"))

DEFAULT_NOISE = NoiseModel()
NO_NOISE = replace(DEFAULT_NOISE, **{k: 0.0 for k in _SIGMAS}, time_offset_s=0.0, motion_blur_samples=0)


def load_noise(spec: str | Path | None) -> NoiseModel:
    """``default``, ``none`` or a JSON file of ``NoiseModel`` fields (over the default)."""
    if spec is None or str(spec) == "default":
        return DEFAULT_NOISE
    if str(spec) == "none":
        return NO_NOISE
    path = Path(spec)
    if not path.is_file():
        raise UserError("noise file not found (use --noise default, none or a JSON file)", path)
    return noise_from_dict(read_json_file(path, "noise file"), source=str(path))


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
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise UserError(f"noise term {k} must be a non-negative number, got {v!r}", source)
        values[k] = int(v) if k == "motion_blur_samples" else float(v)
    for k in _RATES:
        if k in values and values[k] <= 0:
            raise UserError(f"noise term {k} must be positive", source)
    return replace(DEFAULT_NOISE, **values)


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
