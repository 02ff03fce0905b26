"""Classical NSE detection without weights: what stands out of the roof, minus its shadows.

Inside the roof segment the roof surface is the majority: its colour is estimated robustly
(median and MAD of CIELAB on a smoothed image), and a pixel whose colour is far from it is a
candidate object. A cast shadow darkens the roof without changing its hue, so a pixel that is
darker than the roof by a shadow's factor (``shadow_ratio_range``: ambient light over full
light) with the roof's chroma is a shadow, not an object; a very dark object (a black water
tank) is darker than any shadow and stays. Two colour cues of solar panels (PV modules are blue to
neutral; roofs are tile-red, brown or grey) do not depend on the roof's spread, which a roof of
faces lit differently makes wide: a pixel bluer than both the roof and neutral grey
(``blue_margin``), and, on a coloured roof (median chroma at least ``neutral_roof_chroma``), a
pixel that keeps less than ``neutral_frac`` of the roof's chroma for its lightness while not
darker than a shadow. Morphology and a minimum area in square metres
(through the mosaic's metres per pixel) remove speckle; holes inside an object are filled.
When a height map above the roof plane is given (from the ``sfm`` stage's points), pixels more
than ``min_height_m`` above the roof are objects whatever their colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class ClassicalNseSettings:
    smooth_m: float = 0.02  # Gaussian sigma of the smoothing before the colour test
    colour_sigmas: float = 4.0  # robust sigmas from the roof's colour that make an object
    min_sigma: float = 3.0  # floor on the roof lightness's spread (CIELAB units)
    min_chroma_sigma: float = 1.5  # floor on the spread of a and b (a uniform roof's MAD can be 0)
    shadow_ratio_range: tuple[float, float] = (0.35, 0.85)  # lightness of a shadow over the lit roof
    shadow_chroma_sigmas: float = 3.0
    min_area_m2: float = 0.15
    open_m: float = 0.2  # parts narrower than this are not objects (slivers along the roof edge)
    close_m: float = 0.12
    edge_margin_m: float = 0.10  # the roof's own border (parapet, segmentation edge) is not an object
    min_height_m: float = 0.3
    blue_margin: float | None = 2.0  # CIELAB b below both the roof's and 0 (neutral) makes a panel; None: off
    neutral_roof_chroma: float | None = 4.0  # a roof this chromatic (CIELAB) has the neutral test; None: off
    neutral_frac: float = 0.35  # chroma per lightness kept, relative to the roof's, below which a pixel is neutral


def _odd(px: float) -> int:
    k = max(1, int(round(px)))
    return k if k % 2 == 1 else k + 1


def roof_colour(lab: np.ndarray, roof: np.ndarray, s: ClassicalNseSettings) -> tuple[np.ndarray, np.ndarray]:
    """Median and robust spread (1.4826 MAD, floored) of the roof's CIELAB colour."""
    pix = lab[roof]
    med = np.median(pix, axis=0)
    mad = 1.4826 * np.median(np.abs(pix - med), axis=0)
    return med, np.maximum(mad, [s.min_sigma, s.min_chroma_sigma, s.min_chroma_sigma])


def detect_classical(image_bgr: np.ndarray, roof: np.ndarray, m_per_px: float | None,
                     s: ClassicalNseSettings | None = None, height_above_roof_m: np.ndarray | None = None,
                     valid: np.ndarray | None = None) -> np.ndarray:
    """Boolean NSE mask (inside ``roof`` only). ``m_per_px`` None: sizes assume 2 cm pixels.
    ``valid``: pixels that hold image data (a mosaic's coverage); default all."""
    s = s or ClassicalNseSettings()
    roof = np.asarray(roof, bool)
    if valid is not None:
        roof = roof & np.asarray(valid, bool)
    if not roof.any():
        return np.zeros(roof.shape, bool)
    mpp = m_per_px or 0.02
    sigma_px = max(0.5, s.smooth_m / mpp)
    img = cv2.GaussianBlur(image_bgr, (0, 0), sigma_px)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    margin = _odd(2 * s.edge_margin_m / mpp)
    inner = cv2.erode(roof.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (margin, margin))) > 0
    if inner.sum() < 50:
        inner = roof
    med, spread = roof_colour(lab, inner, s)
    z = (lab - med) / spread
    dist = np.sqrt((z ** 2).sum(-1))
    chroma = np.sqrt((z[..., 1:] ** 2).sum(-1))
    ratio = lab[..., 0] / max(float(med[0]), 1.0)
    lo, hi = s.shadow_ratio_range
    shadow = (ratio >= lo) & (ratio <= hi) & (chroma < s.shadow_chroma_sigmas)
    objects = ((dist > s.colour_sigmas) & ~shadow | panel_like(lab, med, s)) & inner
    if height_above_roof_m is not None:
        objects |= (np.nan_to_num(height_above_roof_m, nan=0.0) > s.min_height_m) & inner
    m = objects.astype(np.uint8)
    k_open, k_close = _odd(s.open_m / mpp), _odd(s.close_m / mpp)
    if k_open > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open)))
    if k_close > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_close, k_close)))
    m = fill_holes(m)
    min_px = s.min_area_m2 / (mpp * mpp)
    n, lab_img, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    return keep[lab_img] & roof


def panel_like(lab: np.ndarray, med: np.ndarray, s: ClassicalNseSettings) -> np.ndarray:
    """Pixels coloured like solar panels against this roof: bluer than the roof and than neutral
    grey, or (on a coloured roof) nearly neutral for their lightness and not in a shadow's range.
    ``lab``: OpenCV 8-bit CIELAB as float (a, b offset by 128); ``med``: the roof's median."""
    a, b, light = lab[..., 1] - 128.0, lab[..., 2] - 128.0, lab[..., 0]
    out = np.zeros(lab.shape[:2], bool)
    if s.blue_margin is not None:
        out |= b < min(0.0, float(med[2]) - 128.0) - s.blue_margin
    roof_ab = np.array([med[1] - 128.0, med[2] - 128.0])
    chroma = float(np.hypot(*roof_ab))
    if s.neutral_roof_chroma is not None and chroma >= s.neutral_roof_chroma:
        u = roof_ab / chroma
        kept = (a * u[0] + b * u[1]) / np.maximum(light, 20.0)  # chroma along the roof's hue, per lightness
        lit = light >= s.shadow_ratio_range[1] * float(med[0])
        out |= lit & (kept < s.neutral_frac * chroma / max(float(med[0]), 20.0))
    return out


def fill_holes(mask: np.ndarray) -> np.ndarray:
    m = (np.asarray(mask) > 0).astype(np.uint8)
    contours, hierarchy = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is not None:
        holes = [c for c, h in zip(contours, hierarchy[0]) if h[3] >= 0]
        cv2.drawContours(m, holes, -1, 1, -1)
    return m
