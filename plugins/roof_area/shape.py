"""Plan shape of a measured roof outline: simplified polygon, class, rectangularity, re-entrant
corner projections (IS 1893 Part 1 (2016), Table 5: a plan is irregular where both projections
beyond a re-entrant corner exceed 15 % of the plan dimension in that direction).

The polygon is put in its own axes (those of its minimum-area rectangle, ``L_x`` the longer
side). The rectangle minus the polygon, opened to drop slivers from a wavy edge, leaves the
notches. For each notch the projections are its extents along x and y as fractions of
``L_x`` and ``L_y``; ``reentrant_ratio`` is the largest, over the notches, of the smaller of
its two fractions (so ``reentrant_ratio > 0.15`` is exactly the screening rule). The class
follows the significant notches (both fractions above ``notch_frac``): none ``rectangular``;
one at a corner ``L``; one inside a side ``U/C``; two at the ends of one side ``T``; else
``other``.

With ``edge_sigma_m`` (1 sigma of where the outline's edges lie), each notch fraction has a
sigma of ``sqrt(2) edge_sigma_m / L`` (two edges bound it): the plan is called irregular only
when ``reentrant_ratio - 2 sigma > 0.15`` (the projection exceeds the code's 15 % beyond its
uncertainty), and ``shape_confidence`` is the chance that no notch lies on the other side of the
class's threshold (``notch_frac``; normal errors, the nearest notch decides).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon

IS1893_REENTRANT_LIMIT = 0.15


def simplify_polygon(poly: Polygon, tolerance_m: float | None = None) -> Polygon:
    """Douglas-Peucker simplification (default tolerance: 1.5 % of the plan size, at least 0.15 m),
    keeping the largest part."""
    if tolerance_m is None:
        tolerance_m = max(0.15, 0.015 * math.sqrt(max(poly.area, 1e-9)))
    out = poly.buffer(0).simplify(tolerance_m, preserve_topology=True)
    if isinstance(out, MultiPolygon):
        out = max(out.geoms, key=lambda g: g.area)
    return out


def plan_ring(poly: Polygon) -> list[list[float]]:
    """The plan polygon's outer ring as ``roof_area.json`` holds it (ENU metres, to the millimetre)."""
    return [[round(x, 3), round(y, 3)] for x, y in poly.exterior.coords]


def principal_angle_deg(poly: Polygon) -> float:
    """Direction (degrees from east, counter-clockwise) of the long side of the minimum rectangle."""
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)[:4]
    edges = [rect[(i + 1) % 4] - rect[i] for i in range(2)]
    long = max(edges, key=lambda e: float(np.hypot(*e)))
    return math.degrees(math.atan2(long[1], long[0]))


def plan_shape(poly: Polygon, notch_frac: float = 0.12, edge_sigma_m: float = 0.0) -> dict:
    """Shape figures of a plan polygon in metres (see the module docstring)."""
    angle = principal_angle_deg(poly)
    c = poly.centroid
    local = affinity.rotate(poly, -angle, origin=c)
    x0, y0, x1, y1 = local.bounds
    lx, ly = x1 - x0, y1 - y0
    box = Polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    rectangularity = float(poly.area / max(box.area, 1e-9))
    tol = 0.02 * min(lx, ly)
    rest = box.difference(local).buffer(-tol).buffer(tol)
    parts = [g for g in getattr(rest, "geoms", [rest]) if not g.is_empty and g.area > 0]
    notches = []
    for g in parts:
        gx0, gy0, gx1, gy1 = g.bounds
        fx, fy = (gx1 - gx0) / lx, (gy1 - gy0) / ly
        sides = [abs(gx0 - x0) < 2 * tol, abs(gx1 - x1) < 2 * tol, abs(gy0 - y0) < 2 * tol, abs(gy1 - y1) < 2 * tol]
        notches.append({"x_frac": round(fx, 4), "y_frac": round(fy, 4), "area_m2": round(g.area, 3),
                        "sides_touched": int(sum(sides)), "_sides": sides, "_bounds": (gx0, gy0, gx1, gy1)})
    significant = [n for n in notches if min(n["x_frac"], n["y_frac"]) > notch_frac]
    shape_class = _classify(significant, rectangularity)
    ratio = max((min(n["x_frac"], n["y_frac"]) for n in notches), default=0.0)
    sigma = _ratio_sigma(notches, lx, ly, edge_sigma_m)
    confidence = _class_confidence(notches, lx, ly, edge_sigma_m, notch_frac)
    for n in notches:
        n.pop("_sides"), n.pop("_bounds")
    return {
        "shape_class": shape_class, "rectangularity": round(rectangularity, 4),
        "reentrant_ratio": round(float(ratio), 4), "reentrant_ratio_sigma": round(sigma, 4),
        "plan_irregular": bool(ratio - 2.0 * sigma > IS1893_REENTRANT_LIMIT),
        "shape_confidence": round(confidence, 3), "edge_sigma_m": round(float(edge_sigma_m), 4),
        "length_m": round(lx, 3), "width_m": round(ly, 3), "axis_deg": round(angle % 180.0, 2),
        "notches": notches, "rule": "IS 1893 Part 1 (2016) Table 5 (i): both projections beyond a re-entrant "
                                    f"corner > {100 * IS1893_REENTRANT_LIMIT:g} % of the plan dimension",
    }


def _frac_sigmas(n: dict, lx: float, ly: float, edge_sigma_m: float) -> tuple[float, float]:
    return math.sqrt(2.0) * edge_sigma_m / lx, math.sqrt(2.0) * edge_sigma_m / ly


def _ratio_sigma(notches: list[dict], lx: float, ly: float, edge_sigma_m: float) -> float:
    """1 sigma of ``reentrant_ratio``: that of the fraction that makes it."""
    if not notches:
        return math.sqrt(2.0) * edge_sigma_m / ly  # a notch would have to reach past the edges' noise
    top = max(notches, key=lambda n: min(n["x_frac"], n["y_frac"]))
    sx, sy = _frac_sigmas(top, lx, ly, edge_sigma_m)
    return sx if top["x_frac"] <= top["y_frac"] else sy


def _class_confidence(notches: list[dict], lx: float, ly: float, edge_sigma_m: float, notch_frac: float) -> float:
    """The chance that the nearest notch stays on its side of the class threshold."""
    if edge_sigma_m <= 0:
        return 1.0
    p = 1.0
    for n in notches:
        sx, sy = _frac_sigmas(n, lx, ly, edge_sigma_m)
        f, sig = (n["x_frac"], sx) if n["x_frac"] <= n["y_frac"] else (n["y_frac"], sy)
        p = min(p, float(ndtr(abs(f - notch_frac) / sig)))
    return p


def _classify(notches: list[dict], rectangularity: float) -> str:
    if not notches:
        return "rectangular" if rectangularity > 0.85 else "other"
    if len(notches) == 1:
        return "L" if notches[0]["_sides"].count(True) >= 2 else "U/C"
    if len(notches) == 2:
        a, b = (n["_sides"] for n in notches)
        # two corner notches sharing one side of the rectangle: a T
        if a.count(True) >= 2 and b.count(True) >= 2 and any(x and y for x, y in zip(a, b)):
            return "T"
    return "other"
