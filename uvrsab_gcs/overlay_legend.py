"""A legend drawn under an overlay picture: what each colour of the overlay means.

``with_legend(image_bgr, items)`` returns the picture with a white strip below it holding one
coloured swatch and label per item (``items``: ``(colour_bgr, label)`` pairs, labels in plain
ASCII: OpenCV's Hershey font has no other glyphs). Every stage picture that tints or outlines
something on a photograph or a mosaic carries one, so the picture reads on its own (in the
report, the TUI, or opened from ``figures/``).
"""

from __future__ import annotations

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX


def with_legend(image_bgr: np.ndarray, items: list[tuple[tuple[int, int, int], str]],
                outline: tuple[str, ...] = ()) -> np.ndarray:
    """``image_bgr`` with a legend strip below it. A label listed in ``outline`` is drawn as a
    hollow swatch (a contour or a box in the picture), the others as filled ones (a tint)."""
    img = np.ascontiguousarray(image_bgr)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    h, w = img.shape[:2]
    scale = float(np.clip(w / 800.0, 0.55, 2.2))
    thick = max(1, int(round(2 * scale)))
    box = max(8, int(round(22 * scale)))
    pad = max(4, int(round(10 * scale)))
    # lay the items out in rows that fit the picture's width
    rows: list[list[tuple[tuple[int, int, int], str, int]]] = [[]]
    x = pad
    for colour, label in items:
        tw = cv2.getTextSize(label, FONT, 0.7 * scale, thick)[0][0]
        need = box + pad // 2 + tw + 2 * pad
        if rows[-1] and x + need > w:
            rows.append([])
            x = pad
        rows[-1].append((colour, label, tw))
        x += need
    row_h = box + pad
    strip = np.full((pad + row_h * len(rows), w, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        x = pad
        y = pad + r * row_h
        for colour, label, tw in row:
            c = tuple(int(v) for v in colour)
            if label in outline:
                cv2.rectangle(strip, (x, y), (x + box, y + box), c, max(2, thick + 1))
            else:
                cv2.rectangle(strip, (x, y), (x + box, y + box), c, -1)
                cv2.rectangle(strip, (x, y), (x + box, y + box), (90, 90, 90), 1)
            cv2.putText(strip, label, (x + box + pad // 2, y + box - max(1, box // 5)), FONT, 0.7 * scale,
                        (30, 30, 30), thick, cv2.LINE_AA)
            x += box + pad // 2 + tw + 2 * pad
    return np.vstack([img, strip])


def tinted(base_bgr, tint_bgr, alpha: float) -> tuple[int, int, int]:
    """The colour a tint of ``alpha`` over ``base_bgr`` gives (the swatch of a tinted region)."""
    return tuple(int(round((1 - alpha) * b + alpha * t)) for b, t in zip(base_bgr, tint_bgr))
