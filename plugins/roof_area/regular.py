"""A regular building outline from a ragged roof outline (outline regularisation as building
extraction does it), in metres:

1. the dominant direction: the peak of the edges' orientation histogram (modulo 90 degrees,
   weighted by edge length), refined by the length-weighted mean of the edges near it;
2. in the dominant axes, the outline rasterised, closed with a square of ``notch_m`` (notches
   narrower than that, below the roof mask's uncertainty, go; the square keeps right angles)
   and opened with one of half that (spurs go); the fit (IoU) is against the mask closed and
   opened with the full square (the mask at the notch scale);
3. the cleaned raster's contour simplified into edges; an edge within ``snap_deg`` of an axis is
   snapped to it, any other keeps its own direction; each edge's line is placed at the median
   of the raw outline's points along it (the pixels, not the cleaned raster);
4. consecutive parallel edges less than ``notch_m`` apart merge onto the longer one's line, farther apart get a
   perpendicular step; an edge whose extents along both axes are under ``notch_m`` (a clipped
   corner, a leftover step) is dropped and its neighbours meet;
5. the vertices are the consecutive lines' intersections.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon
from shapely.ops import unary_union

SNAP_DEG = 15.0


def dominant_angle_deg(poly: Polygon) -> float:
    """The outline's dominant direction (degrees, modulo 90): the length-weighted orientation peak."""
    tol_m = max(0.1, 0.01 * math.sqrt(poly.area))  # the long straight runs, not the pixels' jaggies
    xy = np.asarray(poly.simplify(tol_m, preserve_topology=True).exterior.coords)
    d = np.diff(xy, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0
    hist, _ = np.histogram(ang, bins=180, range=(0.0, 90.0), weights=length)
    smooth = sum(np.roll(hist, k) for k in range(-4, 5))  # +-2 degrees, circular
    peak = (np.argmax(smooth) + 0.5) * 0.5
    near = np.abs((ang - peak + 45.0) % 90.0 - 45.0) < 5.0
    # the mean of 4 theta: directions 90 degrees apart are the same axis
    z = np.sum(length[near] * np.exp(4j * np.radians(ang[near])))
    return float(np.degrees(np.angle(z)) / 4.0) % 90.0


def _raster(local: Polygon, cell_m: float, pad_px: int) -> tuple[np.ndarray, tuple[float, float]]:
    x0, y0, x1, y1 = local.bounds
    w = int(math.ceil((x1 - x0) / cell_m)) + 2 * pad_px
    h = int(math.ceil((y1 - y0) / cell_m)) + 2 * pad_px
    origin = (x0 - pad_px * cell_m, y0 - pad_px * cell_m)
    return np.zeros((h, w), np.uint8), origin


def rasterise(poly: Polygon, shape_px: tuple[int, int], origin: tuple[float, float], cell_m: float) -> np.ndarray:
    """The polygon (with holes) as a mask on the grid (pixel (r, c) centred at origin + (c, r) cells)."""
    out = np.zeros(shape_px, np.uint8)
    parts = poly.geoms if isinstance(poly, MultiPolygon) else [poly]

    def px(ring):
        xy = (np.asarray(ring.coords)[:, :2] - origin) / cell_m
        return np.round(xy * 8).astype(np.int32)

    # fillPoly takes every pixel the boundary touches: half a pixel in takes that out
    parts = [g for p in parts for g in _parts(p.buffer(-0.5 * cell_m, join_style=2))]
    for p in parts:
        cv2.fillPoly(out, [px(p.exterior)], 1, shift=3)
        for hole in p.interiors:
            cv2.fillPoly(out, [px(hole)], 0, shift=3)
    return out.astype(bool)


def _parts(g) -> list[Polygon]:
    return [p for p in getattr(g, "geoms", [g]) if isinstance(p, Polygon) and not p.is_empty]


def clean_mask(mask: np.ndarray, notch_px: int, open_px: int) -> np.ndarray:
    """Closed with a square of ``notch_px``, opened with one of ``open_px``; the largest part."""
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((notch_px, notch_px), np.uint8))
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((open_px, open_px), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=4)
    if n <= 1:
        return np.zeros(mask.shape, bool)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _contour_m(mask: np.ndarray, origin, cell_m: float) -> np.ndarray:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=cv2.contourArea)
    simple = cv2.approxPolyDP(c, 1.5, True)[:, 0, :].astype(float)
    return simple * cell_m + np.asarray(origin)


def _edge(p0: np.ndarray, p1: np.ndarray, snap_deg: float) -> dict:
    t = p1 - p0
    ang = math.degrees(math.atan2(t[1], t[0])) % 180.0
    if min(ang, 180.0 - ang) < snap_deg:
        kind, n = "h", np.array([0.0, 1.0])
    elif abs(ang - 90.0) < snap_deg:
        kind, n = "v", np.array([1.0, 0.0])
    else:
        kind, n = "o", np.array([-t[1], t[0]]) / float(np.hypot(*t))
    mid = 0.5 * (p0 + p1)
    return {"kind": kind, "n": n, "d": float(n @ mid), "p0": p0, "p1": p1, "len": float(np.hypot(*t))}


def boundary_samples(poly: Polygon, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step_m`` along the outline and the unit direction of the boundary there."""
    xy = np.asarray(poly.exterior.segmentize(step_m).coords)[:-1]
    k = max(1, int(round(0.3 / step_m)))  # over about 0.6 m: the pixels' staircase is no direction
    d = np.roll(xy, -k, axis=0) - np.roll(xy, k, axis=0)
    t = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
    return xy, t


def _place(e: dict, samples: tuple[np.ndarray, np.ndarray], band_m: float, snap_deg: float) -> dict:
    """The edge's line at the median of the raw outline's points along it (those within the band,
    running the edge's way: a notch's walls do not pull it)."""
    pts, tangent = samples
    n, t = e["n"], np.array([-e["n"][1], e["n"][0]])
    s0, s1 = sorted((float(t @ e["p0"]), float(t @ e["p1"])))
    along = pts @ t
    parallel = np.abs(tangent @ t) > math.cos(math.radians(snap_deg))
    near = parallel & (np.abs(pts @ n - e["d"]) < band_m) & (along > s0 + band_m) & (along < s1 - band_m)
    if near.sum() >= 3:
        e["d"] = float(np.median(pts[near] @ n))
        e["tilt_deg"] = _tilt_deg(pts[near], n)
    return e


def _tilt_deg(pts: np.ndarray, n: np.ndarray) -> float:
    """How far (degrees, counter-clockwise) the points' own line turns from the edge's: from the
    medians of its two halves (a notch or a bump along it does not tilt it)."""
    t = np.array([-n[1], n[0]])
    u, v = pts @ t, pts @ n
    first = u < np.median(u)
    if first.sum() < 3 or (~first).sum() < 3:
        return 0.0
    du = float(np.median(u[~first]) - np.median(u[first]))
    dv = float(np.median(v[~first]) - np.median(v[first]))
    return -math.degrees(math.atan2(dv, du)) if du > 0 else 0.0  # v = k u runs at -atan(k) from t


def _parallel(a: dict, b: dict, snap_deg: float) -> bool:
    if a["kind"] != b["kind"]:
        return False
    if a["kind"] != "o":
        return True
    return abs(float(a["n"] @ b["n"])) > math.cos(math.radians(snap_deg))


def _merge_parallel(edges: list[dict], notch_m: float, snap_deg: float) -> list[dict]:
    """Consecutive parallel edges: one line when under ``notch_m`` apart, else a step between them."""
    out: list[dict] = []
    for e in edges:
        if out and _parallel(out[-1], e, snap_deg):
            if _join(out[-1], e, notch_m):
                continue
            out.append(_step(out[-1], e))
        out.append(e)
    while len(out) > 3 and _parallel(out[-1], out[0], snap_deg):
        last = out.pop()
        if not _join(last, out[0], notch_m, into_first=True):
            out += [last, _step(last, out[0])]
            break
    return out


def _join(a: dict, b: dict, notch_m: float, into_first: bool = False) -> bool:
    """Edge ``b`` after ``a``, parallel: one line (the longer one's) when under ``notch_m`` apart."""
    d_b = float(a["n"] @ (b["n"] * b["d"]))
    if abs(a["d"] - d_b) >= notch_m:
        return False
    w = a["len"] + b["len"]
    d = a["d"] if a["len"] >= b["len"] else d_b  # the longer one's line: a bite or a bump does not pull it
    if into_first:  # a is the ring's last edge, b its first: b keeps its place
        b.update(n=a["n"], kind=a["kind"], d=d, p0=a["p0"], len=w)
    else:
        a.update(d=d, p1=b["p1"], len=w)
    return True


def _step(a: dict, b: dict) -> dict:
    """A perpendicular edge through the junction of two parallel edges."""
    n = np.array([-a["n"][1], a["n"][0]])
    kind = {"h": "v", "v": "h"}.get(a["kind"], "o")
    j = b["p0"]
    return {"kind": kind, "n": n, "d": float(n @ j), "p0": j, "p1": j, "len": 0.0}


def _vertices(edges: list[dict]) -> np.ndarray:
    pts = []
    for a, b in zip(edges, edges[1:] + edges[:1]):
        A = np.array([a["n"], b["n"]])
        if abs(np.linalg.det(A)) < 1e-6:
            pts.append(b["p0"])
        else:
            pts.append(np.linalg.solve(A, [a["d"], b["d"]]))
    return np.array(pts)


def _drop_small(edges: list[dict], notch_m: float, snap_deg: float, rounds: int = 50) -> list[dict]:
    """Drop the smallest edge whose extents along both axes are under ``notch_m``, until none is."""
    for _ in range(rounds):
        if len(edges) <= 4:
            break
        v = _vertices(edges)
        ends = np.roll(v, 1, axis=0), v  # edge i runs from vertex i-1 to vertex i
        ext = np.abs(ends[1] - ends[0])
        short = np.array([e["len"] < notch_m for e in edges])
        small = np.where(((ext[:, 0] < notch_m) & (ext[:, 1] < notch_m)) | short)[0]
        if not len(small):
            break
        i = int(small[np.argmin(np.hypot(ext[small, 0], ext[small, 1]))])
        edges = _merge_parallel(edges[:i] + edges[i + 1:], notch_m, snap_deg)
    return edges


def regular_outline(poly: Polygon, notch_m: float, snap_deg: float = SNAP_DEG) -> tuple[Polygon, dict]:
    """The regular outline of a roof outline (metres; its outer ring: the raw outline's holes wider than
    ``notch_m`` are ``holes_m2`` in the info, left out of its fit) and how it was made (see the module docstring);
    the outline itself when it cannot be regularised."""
    if poly.is_empty or poly.area <= 4 * notch_m ** 2:
        return poly, {"regularised": False, "why": "smaller than the notch size"}
    c = poly.centroid
    angle = dominant_angle_deg(poly)
    edges, grids = _edges(affinity.rotate(poly, -angle, origin=c), notch_m, snap_deg)
    for _ in range(2):  # passes in the axes that the previous one's edges measured along the pixels
        axis = [e for e in edges or [] if e["kind"] != "o" and "tilt_deg" in e]
        if not axis:
            break
        angle += weighted_median([e["tilt_deg"] for e in axis], [e["len"] for e in axis])
        edges, grids = _edges(affinity.rotate(poly, -angle, origin=c), notch_m, snap_deg)
    if edges is None:
        return poly, {"regularised": False, "why": "nothing left at the notch size"}
    local = affinity.rotate(poly, -angle, origin=c)
    raw, clean, origin, cell = grids
    reg = Polygon(_vertices(edges)).buffer(0) if len(edges) >= 3 else Polygon()
    if isinstance(reg, MultiPolygon):
        reg = max(reg.geoms, key=lambda g: g.area)
    if reg.is_empty:
        return poly, {"regularised": False, "why": "the edges do not close"}
    # the raw outline's holes wider than the notch size (a rooftop object the mask left out) stay
    # holes in the area and the fit; narrower ones are below the mask's uncertainty, like a notch
    holes = [h for h in (Polygon(r) for r in local.interiors) if not h.buffer(-0.5 * notch_m).is_empty]
    holed = reg.difference(unary_union(holes)) if holes else reg
    fit = {"iou_raw_mask": iou_on(holed, raw, origin, cell), "iou_clean_mask": iou_on(holed, clean, origin, cell),
           "raw_iou_clean_mask": iou_on(local, clean, origin, cell),
           "wide_misfit_share": wide_misfit_share(holed, raw, origin, cell, notch_px_of(notch_m, cell))}
    info = {"regularised": True, "axis_deg": round(angle, 2), "notch_m": notch_m, "cell_m": round(cell, 4),
            "edges": len(edges), "oblique_edges": sum(e["kind"] == "o" for e in edges),
            "holes_m2": round(reg.area - holed.area, 3),
            **{k: round(v, 4) for k, v in fit.items()}}
    return affinity.rotate(reg, angle, origin=c), info


def weighted_median(values: list[float], weights: list[float]) -> float:
    """The median of the values weighted (a short edge's stray tilt does not turn the plan)."""
    order = np.argsort(values)
    v, w = np.asarray(values, float)[order], np.asarray(weights, float)[order]
    return float(v[np.searchsorted(np.cumsum(w), 0.5 * w.sum())])


def _edges(local: Polygon, notch_m: float, snap_deg: float):
    """The regular edges of an outline in its dominant axes, and the grids they came from."""
    cell = max(notch_m / 20.0, math.sqrt(local.area) / 600.0)
    notch_px = notch_px_of(notch_m, cell)
    grid, origin = _raster(local, cell, notch_px + 2)
    raw = rasterise(local, grid.shape, origin, cell)
    # the edges from the mask closed by the notch square and opened by half of it (spurs go; a
    # full-size opening would also take the top off a part not much wider than the notch size,
    # and a wider bump is a step the edges drop); the fit against the mask at the notch scale,
    # closed and opened by the full square (what is narrower is below the mask's uncertainty)
    clean = clean_mask(raw, notch_px, notch_px)
    shaped = clean_mask(raw, notch_px, max(3, notch_px // 2) | 1)
    if shaped.sum() < 4 * notch_px ** 2:
        return None, None
    pts = _contour_m(shaped, origin, cell)
    samples = boundary_samples(local, cell)
    band = max(0.3, 3 * cell)  # about the cleaned raster's edge: a bite's bottom is no edge
    edges = [_place(_edge(p0, p1, snap_deg), samples, band, snap_deg) for p0, p1 in zip(pts, np.roll(pts, -1, axis=0))]
    edges = _drop_small(_merge_parallel(edges, notch_m, snap_deg), notch_m, snap_deg)
    return _replace(edges, samples, band, snap_deg), (raw, clean, origin, cell)


def _replace(edges: list[dict], samples, band_m: float, snap_deg: float) -> list[dict]:
    """Each final edge placed again along its whole span (its line and tilt from all its points)."""
    v = _vertices(edges)
    for i, e in enumerate(edges):
        e.pop("tilt_deg", None)
        e.update(p0=v[i - 1], p1=v[i], len=float(np.hypot(*(v[i] - v[i - 1]))))
        _place(e, samples, band_m, snap_deg)
    return edges


def notch_px_of(notch_m: float, cell_m: float) -> int:
    return max(3, int(round(notch_m / cell_m))) | 1  # odd: an even square shifts the mask


def wide_misfit_share(poly: Polygon, mask: np.ndarray, origin, cell_m: float, notch_px: int) -> float:
    """The share of the mask where the polygon and the mask disagree over more than the notch
    square (what is left of their difference opened by it): 0 when every misfit is a notch."""
    diff = (rasterise(poly, mask.shape, origin, cell_m) ^ mask).astype(np.uint8)
    wide = cv2.morphologyEx(diff, cv2.MORPH_OPEN, np.ones((notch_px, notch_px), np.uint8))
    return float(wide.sum() / max(mask.sum(), 1))


def iou_on(poly: Polygon, mask: np.ndarray, origin, cell_m: float) -> float:
    """IoU of the polygon rasterised on the grid with the mask."""
    p = rasterise(poly, mask.shape, origin, cell_m)
    union = np.logical_or(p, mask).sum()
    return float(np.logical_and(p, mask).sum() / union) if union else 0.0
