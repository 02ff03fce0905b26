"""The roof's area and plan from the frames that each hold the whole roof: the median of their
areas with its 1 sigma, and the plan outline voted on the roof plane by those frames (one frame's
ragged edge does not make a notch), simplified and classified (see ``shape``)."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from uvrsab_gcs.undistort import undistort_mask

from .area import outline_px
from .context import RoofContext
from .fuse import fuse_roof_plane, roof_component
from .regular import regular_outline
from .shape import plan_ring, plan_shape, simplify_polygon

DEFAULT_NOTCH_M = 2.0
# the plan shape comes from the regular outline unless it fits the mask (at the notch scale) worse
# than the raw one by more than this IoU: a curved plan is no set of straight edges (a disc loses
# 0.05, a half disc 0.026; ragged rectangles, L, U, T and other plans at most 0.007 in the tests)
REGULAR_SHAPE_MAX_IOU_LOSS = 0.02
# ... and its area where it fits as well, or where it loses no more than this IoU and no more than
# this share of the mask differs from it over more than the notch square (a disc's 12-gon, 4.6 %
# too large, loses 0.047 with slivers all narrower than the notch)
REGULAR_AREA_MAX_IOU_LOSS = 0.01
REGULAR_MAX_WIDE_MISFIT = 0.002


def voted_outline(ctx: RoofContext, used: list[dict], picked: dict, z_roof_m: float) -> Polygon | None:
    """The roof outline (ENU) voted on the roof plane by the frames used (each holds the whole roof);
    None when the vote gives no single roof."""
    K, dist = ctx.K, ctx.dist
    by_file = {f.file: f for f in ctx.frames}
    polys = [e["_polygon"] for e in used if e.get("_polygon") is not None and not e["_polygon"].is_empty]
    if not polys:
        return None
    x0, y0, x1, y1 = np.array([p.bounds for p in polys]).T
    pad = 0.1 * max(np.median(x1 - x0), np.median(y1 - y0))
    bounds = (float(x0.min() - pad), float(y0.min() - pad), float(x1.max() + pad), float(y1.max() + pad))
    gsd = min(e["gsd_m"] for e in used)
    cell = max(0.5 * gsd, max(bounds[2] - bounds[0], bounds[3] - bounds[1]) / 1500.0)
    views = [(undistort_mask(picked[e["frame"]], K, dist), *ctx.view_pose(by_file[e["frame"]])[:2]) for e in used]
    frac, seen, G = fuse_roof_plane(views, K, z_roof_m, bounds, cell, ctx.settings.border_px)
    centre = np.linalg.inv(G) @ np.array([*np.median([[p.centroid.x, p.centroid.y] for p in polys], axis=0), 1.0])
    prior = np.zeros(frac.shape, bool)
    r, c = int(round(centre[1])), int(round(centre[0]))
    if not (0 <= r < frac.shape[0] and 0 <= c < frac.shape[1]):
        return None
    prior[r, c] = True
    comp, why = roof_component(frac, seen, prior)
    if why is not None or not comp[r, c]:
        return None
    xy = np.asarray(outline_px(comp).exterior.coords)
    return Polygon((G[:2, :2] @ xy.T + G[:2, 2:]).T)


def edge_sigma_m(raw: Polygon, regular: Polygon, floor_m: float) -> float:
    """Where the edges lie, 1 sigma: 1.4826 times the median distance of the raw outline from the
    regular one (at least ``floor_m``)."""
    pts = shapely.points(np.asarray(raw.exterior.segmentize(max(floor_m, 0.02)).coords))
    d = shapely.distance(pts, regular.exterior)
    return max(floor_m, 1.4826 * float(np.median(d)))


def plan_outline(raw: Polygon, settings, floor_m: float = 0.05) -> dict:
    """The plan from a roof outline (metres): the raw one simplified, the regular one (see
    ``regular``), which of the two fits the pixels better (the larger IoU with the roof mask
    at the notch scale, i.e. closed and opened by ``regular_notch_m``: what is narrower is below
    its uncertainty; or the regular one where it loses little IoU and all its misfit is narrower
    than that), and the plan shape from the regular one with its edges' sigma (from the raw
    one where the regular one fits worse by more than ``REGULAR_SHAPE_MAX_IOU_LOSS``)."""
    poly_s = simplify_polygon(raw, getattr(settings, "simplify_m", None))
    notch_m = getattr(settings, "regular_notch_m", DEFAULT_NOTCH_M)
    out = {"raw": poly_s, "regular": None, "area_source": "raw", "area_scale": 1.0, "shape": plan_shape(poly_s),
           "outline": {"regularised": False, "why": "regular_notch_m is 0"}}
    if not notch_m:
        return out
    reg, info = regular_outline(raw, float(notch_m))
    out["outline"] = info
    if not info["regularised"]:
        return out
    sigma = edge_sigma_m(raw, reg, floor_m)
    loss = info["raw_iou_clean_mask"] - info["iou_clean_mask"]
    shape_reg, shape_raw = plan_shape(reg, edge_sigma_m=sigma), plan_shape(poly_s, edge_sigma_m=sigma)
    shape_source = "raw" if loss > REGULAR_SHAPE_MAX_IOU_LOSS else "regular"
    # the regular outline's area where it fits the mask at the notch scale at least as well, or
    # where all it disagrees with the pixels on is narrower than the notch size
    regular_area = loss <= 0 or (loss <= REGULAR_AREA_MAX_IOU_LOSS and info["wide_misfit_share"] < REGULAR_MAX_WIDE_MISFIT)
    out.update(regular=reg, area_source="regular" if regular_area else "raw",
               area_scale=(reg.area - info["holes_m2"]) / raw.area if regular_area else 1.0,
               shape=shape_reg if shape_source == "regular" else shape_raw, shape_raw=shape_raw)
    info.update(area_raw_m2=round(raw.area, 3), area_regular_m2=round(reg.area - info["holes_m2"], 3),
                area_source=out["area_source"], shape_source=shape_source,
                edge_sigma_m=round(sigma, 4))
    return out


def plan_entries(plan: dict) -> dict:
    """A building result's keys from ``plan_outline``'s plan."""
    reg = plan["regular"]
    return {"polygon_enu": plan_ring(plan["raw"]), "polygon_regular_enu": None if reg is None else plan_ring(reg),
            "shape": plan["shape"], "shape_raw": plan.get("shape_raw"), "outline": plan["outline"]}


def plane_summary(plane: dict) -> dict:
    """The roof plane as ``roof_area.json`` holds it (its notes go to the stage's notes)."""
    return {k: v for k, v in plane.items() if k != "notes"}


def combine_frames(ctx: RoofContext, used: list[dict], per_frame: list[dict], picked: dict, plane: dict,
                   notes: list[str]) -> dict:
    """One building's result from the frames ``used`` (each holds the whole roof, with an area):
    their median area; its 1 sigma adds the spread over frames (1.4826 MAD, not divided by
    sqrt(n): the frames see the same roof with the same segmenter, so their errors are correlated),
    the roof plane's height uncertainty and half a pixel along the outline."""
    areas = np.array([e["area_m2"] for e in used])
    area = float(np.median(areas))
    n = len(areas)
    spread = 1.4826 * float(np.median(np.abs(areas - area))) if n > 1 else 0.0
    d_med = float(np.median([e["d_m"] for e in used]))
    plane_rel = 2.0 * plane["sigma_m"] / d_med
    edge = float(np.median([0.5 * e["perimeter_px"] * e["gsd_m"] ** 2 for e in used]))
    # the ground sample distance D / f: the focal length's 1 sigma; the sfm centres' metric scale
    focal_rel = 2.0 * (ctx.focal_sigma_pct or 0.0) / 100.0
    scale_rel = 2.0 * ctx.scale_sigma_rel([e["frame"] for e in used])
    terms = {"spread": spread, "plane": plane_rel * area, "pixel": edge, "focal": focal_rel * area,
             "scale": scale_rel * area}
    unc = math.sqrt(sum(v * v for v in terms.values()))
    best = min(used, key=lambda e: (abs(e["area_m2"] - area), e["frame"]))
    poly = best.get("_polygon")
    if len(used) >= 3:
        # the plan from all the frames used, voted on the roof plane: one frame's ragged edge
        # (paving taken for roof along part of a side) does not make a notch in the plan
        voted = voted_outline(ctx, used, picked, plane["z_roof_m"])
        poly = voted if voted is not None else poly
    entries = {"polygon_enu": None, "shape": {}}
    if poly is not None and not poly.is_empty:
        plan = plan_outline(poly, ctx.settings, 0.5 * min(e["gsd_m"] for e in used))
        entries = plan_entries(plan)
        if plan["area_source"] == "regular":  # the frames' median, as the regular outline fills or trims it
            frames_area, area = area, area * plan["area_scale"]
            unc = math.hypot(unc, 0.5 * (area - frames_area))
            entries["area_frames_m2"] = round(frames_area, 3)
    methods = sorted({e["method"] for e in used})
    for e in per_frame:
        e.pop("_polygon", None)
    return {
        "area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3),
        "uncertainty_terms_m2": {k: round(v, 3) for k, v in terms.items()},
        "centres": "sfm" if ctx.use_sfm_centres else "log",
        "method": methods[0] if len(methods) == 1 else "+".join(methods),
        "d_m": round(d_med, 3), "roof_plane": plane_summary(plane),
        "frames_used": n, "frames_seen": len(per_frame),
        "frames_touching_border": sum(1 for e in per_frame if e["touches_border"]),
        "plan_frame": best["frame"], **entries, "per_frame": per_frame, "notes": notes,
    }
