"""The distance stage's pictures: a top view of the cloud with the two sides, the fitted
planes and the labelled distances L1..Ln (like the paper's figures), and a view along the gap."""

from __future__ import annotations

import cv2
import numpy as np

from uvrsab_gcs.overlay_legend import with_legend

from .planes import GapMeasurement, perp

_GREY, _A, _B = (150, 150, 150), (60, 60, 220), (220, 120, 40)  # BGR
_PLANE, _TEXT = (0, 200, 255), (20, 20, 20)


def _legend(names, others: bool = True) -> list:
    a, b = (list(names) + ["A", "B"])[:2] if names else ("A", "B")
    items = [(_A, f"{a}'s facade points"), (_B, f"{b}'s facade points"), (_PLANE, "fitted planes")]
    return items + ([(_GREY, "other points")] if others else []) + [((0, 0, 0), "measured distances L1..Ln")]


class _Canvas:
    def __init__(self, lo: np.ndarray, hi: np.ndarray, width_px: int = 1000, flip_y: bool = True):
        span = np.maximum(hi - lo, 1e-3)
        self.scale = width_px / span[0]
        h = int(np.clip(span[1] * self.scale, 200, 1400))
        self.scale = min(self.scale, h / span[1])
        self.lo, self.flip = lo, flip_y
        self.img = np.full((h + 60, width_px, 3), 255, np.uint8)
        self.h = h

    def px(self, xy) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, float))
        p = (xy - self.lo) * self.scale
        if self.flip:
            p[:, 1] = self.h - p[:, 1]
        return (p + [0, 50]).round().astype(np.int32)

    def dots(self, xy, colour, r=1):
        p = self.px(xy)
        ok = (p[:, 0] >= 0) & (p[:, 0] < self.img.shape[1]) & (p[:, 1] >= 0) & (p[:, 1] < self.img.shape[0])
        p = p[ok]
        if r <= 1:
            self.img[p[:, 1], p[:, 0]] = colour
        else:
            for q in p:
                cv2.circle(self.img, tuple(int(v) for v in q), r, colour, -1)

    def line(self, a, b, colour, w=2):
        pa, pb = self.px(a)[0], self.px(b)[0]
        cv2.line(self.img, tuple(int(v) for v in pa), tuple(int(v) for v in pb), colour, w, cv2.LINE_AA)

    def text(self, xy, s, colour=_TEXT, size=0.5, raw=False):
        p = np.asarray(xy, int) if raw else self.px(xy)[0]
        cv2.putText(self.img, s, (int(p[0]), int(p[1])), cv2.FONT_HERSHEY_SIMPLEX, size, colour, 1, cv2.LINE_AA)


def _thin(pts: np.ndarray, n: int = 60000) -> np.ndarray:
    return pts if len(pts) <= n else pts[np.linspace(0, len(pts) - 1, n).astype(int)]


def top_view(others: np.ndarray, pa: np.ndarray, pb: np.ndarray, m: GapMeasurement, title: str,
             names=None) -> np.ndarray:
    both = np.vstack([pa, pb])[:, :2]
    lo, hi = both.min(axis=0) - 3.0, both.max(axis=0) + 3.0
    c = _Canvas(lo, hi)
    c.dots(_thin(others)[:, :2], _GREY)
    c.dots(_thin(pa)[:, :2], _A)
    c.dots(_thin(pb)[:, :2], _B)
    u = perp(m.n)
    for key, pts in (("a", pa), ("b", pb)):
        plane = m.planes[key]
        sup = pts[plane.inliers][:, :2]
        t = sup @ u
        off = np.median(sup @ m.n)
        c.line(off * m.n + t.min() * u, off * m.n + t.max() * u, _PLANE, 2)
    for d in m.distances:
        a = np.asarray(d["at_enu"][:2])
        b = a + d["metres"] * m.n
        c.line(a, b, (0, 0, 0), 1)
        c.text(b + 0.3 * u, f"{d['label']} {d['metres']:.3f} m", size=0.45)
    c.text((10, 25), title, raw=True, size=0.6)
    c.text((10, c.img.shape[0] - 10), "top view (north up)", raw=True, size=0.45)
    return with_legend(c.img, _legend(names))


def along_gap_view(pa: np.ndarray, pb: np.ndarray, m: GapMeasurement, title: str, names=None) -> np.ndarray:
    """Looking along the gap: across-gap position (s) right, height up."""
    def sz(p):
        return np.column_stack([p[:, :2] @ m.n, p[:, 2]])

    a, b = sz(pa), sz(pb)
    both = np.vstack([a, b])
    lo, hi = both.min(axis=0) - 1.0, both.max(axis=0) + 1.0
    c = _Canvas(lo, hi, 900)
    c.dots(_thin(a), _A)
    c.dots(_thin(b), _B)
    zlo, zhi = both[:, 1].min(), both[:, 1].max()
    for key, pts in (("a", a), ("b", b)):
        off = float(np.median(pts[m.planes[key].inliers, 0]))
        c.line((off, zlo), (off, zhi), _PLANE, 2)
    for i, d in enumerate(m.distances):
        s0 = float(np.asarray(d["at_enu"][:2]) @ m.n)
        z = d["at_enu"][2]
        c.line((s0, z), (s0 + d["metres"], z), (0, 0, 0), 1)
        end = c.px((s0 + d["metres"], z))[0]
        c.text((end[0] + 8, 60 + 16 * i), f"{d['label']} {d['metres']:.3f} m (at {z:.1f} m up)", raw=True, size=0.4)
    c.text((10, 25), title, raw=True, size=0.6)
    c.text((10, c.img.shape[0] - 10), "along the gap: across-gap position right, height up", raw=True, size=0.45)
    return with_legend(c.img, _legend(names, others=False))
