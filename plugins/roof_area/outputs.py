"""What the stage publishes from the buildings' results: figures, the plan's GeoJSON features in
WGS84, and the plan picture (plain functions; the stage writes them as ``RoofAreas`` and
``RoofPlan``, uvrsab_gcs.artefacts.roof_areas)."""

from __future__ import annotations

import math

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.stages import Figure

def to_wgs84(poly: Polygon, frame) -> list[list[float]] | None:
    if frame is None:
        return None
    xy = np.asarray(poly.exterior.coords)
    lat, lon, _ = frame.to_wgs84(xy[:, 0], xy[:, 1], 0.0)
    return [[round(float(lo), 9), round(float(la), 9)] for lo, la in zip(np.atleast_1d(lon), np.atleast_1d(lat))]


def plan_features(results: dict[str, dict], frame) -> list[dict]:
    """The plan polygons as GeoJSON features; each result gets its ``polygon_wgs84`` on the way."""
    features = []
    for name, r in results.items():
        if r.get("polygon_enu"):
            r["polygon_wgs84"] = to_wgs84(Polygon(r["polygon_enu"]), frame)
            props = {"name": name, "area_m2": r["area_m2"], "shape_class": r["shape"]["shape_class"],
                     "method": r["method"], "outline": "raw"}
            if r.get("polygon_regular_enu"):
                props["regular"] = regular_property(r, frame)
            features.append({"type": "Feature", "properties": props,
                             "geometry": {"type": "Polygon", "coordinates": [r["polygon_wgs84"]]}})
    return features


def regular_property(r: dict, frame) -> dict:
    """The regular outline as the raw feature's ``regular`` property (a GeoJSON Polygon and its plan
    figures); the result gets its ``polygon_regular_wgs84`` on the way."""
    r["polygon_regular_wgs84"] = to_wgs84(Polygon(r["polygon_regular_enu"]), frame)
    sh, o = r["shape"], r.get("outline") or {}
    return {"geometry": {"type": "Polygon", "coordinates": [r["polygon_regular_wgs84"]]},
            "area_m2": o.get("area_regular_m2"), "area_source": o.get("area_source"),
            "shape_class": sh.get("shape_class"), "shape_confidence": sh.get("shape_confidence"),
            "reentrant_ratio": sh.get("reentrant_ratio"), "reentrant_ratio_sigma": sh.get("reentrant_ratio_sigma"),
            "plan_irregular": sh.get("plan_irregular"), "iou_clean_mask": o.get("iou_clean_mask"),
            "raw_iou_clean_mask": o.get("raw_iou_clean_mask"), "notch_m": o.get("notch_m")}


def outline_source(r: dict) -> str:
    """Which outline the area and the plan shape came from, and why (for the figures)."""
    o = r.get("outline") or {}
    if not o.get("regularised"):
        return "the raw outline (no regular outline: " + str(o.get("why", "not made")) + ")"
    fit = (f"IoU with the roof mask at the {o['notch_m']:g} m notch scale: regular {o['iou_clean_mask']:.3f}, "
           f"raw {o['raw_iou_clean_mask']:.3f}")
    if o.get("area_source") == "regular" and o["iou_clean_mask"] < o["raw_iou_clean_mask"]:
        fit += (f"; {100 * o.get('wide_misfit_share', 0.0):.2f} % of the mask differs from the regular outline "
                f"over more than {o['notch_m']:g} m")
    area = ("area: the frames' median scaled by the regular outline's area over the raw one's"
            if o.get("area_source") == "regular" and r["method"] not in ("fused", "mosaic") else
            f"area from the {o.get('area_source')} outline")
    return f"{area} ({fit}); plan shape from the {o.get('shape_source', 'regular')} outline"


def figures(r: dict, f_px: float) -> dict[str, Figure]:
    """One building's figures."""
    sh = r.get("shape") or {}
    how = {"fused": ("roof plan area fused from the frames on the measured roof plane (no frame holds it whole)",
                     "1 sigma: the frames' own edges against the fused one along the outline, roof plane "
                     "height, the two halves of the frames, half a cell along the outline"),
           "mosaic": ("roof plan area on the stitched mosaic (its measured scale)",
                      "1 sigma: half a pixel along the outline, the mosaic's scale")}
    what, sigma = how.get(r["method"], ("roof plan area (outline minus holes), median over frames",
                                        "1 sigma: spread over frames, roof plane height, half a pixel along "
                                        "the outline"))
    # a mosaic whose scale was not measured: its area is assumed; an assumed scale uncertainty: its sigma
    assumed = r.get("assumed") or []
    scale_assumed = [a for a in assumed if "altitude" in a]
    area_kw = {"provenance": "assumed", "source": "; ".join(scale_assumed)} if scale_assumed else {}
    sigma_kw = {"provenance": "assumed", "source": "; ".join(assumed)} if assumed else {}
    if r.get("outline"):
        area_kw.setdefault("source", outline_source(r))
    return {
        "area_m2": Figure(r["area_m2"], "m2", what, **area_kw),
        "area_uncertainty_m2": Figure(r["area_uncertainty_m2"], "m2", sigma, **sigma_kw),
        "method": Figure(r["method"], "", "formula: C (D/f)^2 (nadir); perspective: back-projection onto the "
                         f"roof plane (roof plane from {r['roof_plane']['source']})"),
        "d_m": Figure(r["d_m"], "m", "camera distance above the roof plane (median over the frames used)"),
        "f_px": Figure(round(f_px, 3), "px", "focal length in pixels"),
        "frames_used": Figure(r["frames_used"], "frames", {"fused": "frames voted on the roof plane (none holds "
                                                          "the roof whole)",
                                                          "mosaic": "frames in the stitched mosaic"}.get(
            r["method"], "frames in the combination (roof clear of the border)")),
        "shape_class": Figure(sh.get("shape_class"), "", "plan class: rectangular, L, T, U/C, other"),
        "rectangularity": Figure(sh.get("rectangularity"), "ratio", "plan area / minimum-area rectangle"),
        "reentrant_ratio": Figure(sh.get("reentrant_ratio"), "ratio", "largest re-entrant corner projection, "
                                  "the smaller of its two directions, as a fraction of the plan dimension"),
        "reentrant_ratio_sigma": Figure(sh.get("reentrant_ratio_sigma"), "ratio", "1 sigma of the re-entrant ratio "
                                        "(sqrt 2 times the edges' sigma over the plan dimension)"),
        "shape_confidence": Figure(sh.get("shape_confidence"), "probability", "chance that the plan class holds "
                                   "(the nearest notch against the class threshold, with the edges' sigma)"),
        "plan_irregular": Figure(sh.get("plan_irregular"), "", "IS 1893 Part 1: both projections > 15 % beyond "
                                 "their uncertainty (re-entrant ratio - 2 sigma > 0.15)"),
        "area_cv_pct": Figure(r.get("area_cv_pct"), "%", "spread of the roof's area over the frames that each hold "
                              "it whole (sample standard deviation / mean; the goal: at most 2 %)",
                              source=spread_source(r)),
    }


def spread_source(r: dict) -> str:
    """What the area's spread over frames rests on: how many frames, which disagree; or why there
    is none."""
    if r.get("area_cv_pct") is None:
        return str(r.get("area_cv_why") or "no spread over frames")
    bad = r.get("frames_disagreeing") or []
    named = ", ".join(f"{b['frame']} ({b['deviation_pct']:+.1f} %)" for b in bad[:8]) + (" ..." if len(bad) > 8 else "")
    return (f"{len(r.get('area_per_frame') or [])} frames hold the roof whole, their median "
            f"{r['area_per_frame_median_m2']:.1f} m2; " + (f"{len(bad)} disagree{'s' if len(bad) == 1 else ''} by "
                                                          f"more than {r['disagree_threshold_pct']:.2f} %: {named}"
                                                          if bad else "none disagrees by more than "
                                                          f"{r['disagree_threshold_pct']:.2f} %"))


def all_figures(results: dict[str, dict], f_px: float) -> dict[str, Figure]:
    """The first building's figures as they are, the others' under ``NAME.``."""
    items = list(results.items())
    out = figures(items[0][1], f_px)
    for name, r in items[1:]:
        for k, fig in figures(r, f_px).items():
            out[f"{name}.{k}"] = fig
    return out


def mask_overlay(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The frame with its measured roof mask tinted and its outline and holes drawn."""
    from uvrsab_gcs.overlay_legend import tinted, with_legend

    overlay = img.copy()
    overlay[mask] = (0.55 * overlay[mask] + 0.45 * np.array([0, 0, 255])).astype(np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(overlay, contours, -1, (0, 255, 255), max(1, img.shape[1] // 500))
    return with_legend(overlay, [(tinted((128, 128, 128), (0, 0, 255), 0.45), "roof mask measured"),
                                 ((0, 255, 255), "outline and holes")], outline=("outline and holes",))


def plan_picture(plans: list[tuple[str, dict]], size_px: int = 700) -> np.ndarray:
    """The plan polygons (north up; the raw outline filled, the regular one drawn over it) with
    their edge lengths (the regular outline's where there is one) and areas."""
    polys = [(n, Polygon(r["polygon_enu"]), r) for n, r in plans]
    xs = [x for _, p, _ in polys for x in p.exterior.xy[0]]
    ys = [y for _, p, _ in polys for y in p.exterior.xy[1]]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 1e-6)
    k = (size_px - 120) / span
    img = np.full((size_px, size_px, 3), 255, np.uint8)

    def px(x, y):
        return int(60 + (x - min(xs)) * k), int(size_px - 60 - (y - min(ys)) * k)

    any_regular = False
    for name, p, r in polys:
        pts = np.array([px(x, y) for x, y in p.exterior.coords], np.int32)
        cv2.fillPoly(img, [pts], (225, 202, 158))
        cv2.polylines(img, [pts], True, (156, 81, 8), 2)
        if r.get("polygon_regular_enu"):  # the building polygon: its edges are the ones measured
            any_regular = True
            p = Polygon(r["polygon_regular_enu"])
            cv2.polylines(img, [np.array([px(x, y) for x, y in p.exterior.coords], np.int32)], True, (40, 40, 200), 2)
        coords = list(p.exterior.coords)
        for (x0, y0), (x1, y1) in zip(coords[:-1], coords[1:]):
            length = math.hypot(x1 - x0, y1 - y0)
            if length * k < 30:
                continue
            cx, cy = px((x0 + x1) / 2, (y0 + y1) / 2)
            cv2.putText(img, f"{length:.1f} m", (cx - 25, cy), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        c = p.centroid
        cx, cy = px(c.x, c.y)
        sh = r.get("shape") or {}
        cv2.putText(img, f"{name}: {r['area_m2']:.1f} m2", (cx - 60, cy), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{sh.get('shape_class', '')}", (cx - 20, cy + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    if any_regular:
        cv2.putText(img, "blue: raw outline; red: regular outline (edge lengths, plan shape)", (10, size_px - 15),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.arrowedLine(img, (size_px - 30, 60), (size_px - 30, 20), (0, 0, 0), 2, tipLength=0.3)
    cv2.putText(img, "N", (size_px - 36, 78), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img
