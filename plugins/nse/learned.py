"""The ``learned`` NSE backend: the shipped U-Net (``uvrsab_gcs.models.LearnedSegmenter``, trained by
``python -m plugins.roof_mask.train_learned`` on the project's labelled renders) read for its
rooftop-object class.

The net learned 0.02 to 0.3 m per pixel: a finer image (a low roof flight's mosaic) is scaled down
to ``WORK_M_PER_PX`` first, and any image to at most ``MAX_SIDE_PX`` on its longest side. A pixel is
an object where the object class is the most probable of the three; regions under the minimum
area are dropped and holes inside an object filled, as the classical backend does.

Not the default: on held-out renders it beats classical (occupancy error 1.72 against 5.22 points,
pixel F1 0.71 against 0.60) but on the real RID roofs it does far worse (13.1 against 2.9 points,
F1 0.39 against 0.74; ``benchmarks/bench_learned.py``).
"""

from __future__ import annotations

import cv2
import numpy as np

from uvrsab_gcs.image_masks import fill_holes
from uvrsab_gcs.models import LEARNED_MODEL, LearnedSegmenter

WORK_M_PER_PX = 0.03
MAX_SIDE_PX = 2048


class LearnedNseDetector:
    def __init__(self, path=None):
        self.model = LearnedSegmenter(path or LEARNED_MODEL)
        self.name = self.model.name

    def predict_mask(self, image_bgr: np.ndarray, m_per_px: float | None = None, min_area_m2: float = 0.0) -> np.ndarray:
        h, w = image_bgr.shape[:2]
        side = max(h, w)
        if m_per_px and m_per_px < WORK_M_PER_PX:
            side = int(round(side * m_per_px / WORK_M_PER_PX))
        p = self.model.probabilities(image_bgr, min(side, MAX_SIDE_PX))
        found = (p[2] >= p[0]) & (p[2] >= p[1])
        m = fill_holes(found.astype(np.uint8))
        min_px = min_area_m2 / (m_per_px * m_per_px) if m_per_px else 0.0
        if min_px > 1:
            n, lab, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
            keep = np.zeros(n, bool)
            keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
            m = keep[lab]
        return np.asarray(m, bool)
