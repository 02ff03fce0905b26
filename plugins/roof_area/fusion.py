"""A building whose roof no frame holds whole (a survey below the height that would): the frames'
roof masks fused on its measured roof plane (method ``fused``; the grid and the vote are in
``fuse``), else, without a site, the stitched mosaic's roof (method ``mosaic``)."""

from __future__ import annotations

import math

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.undistort import undistort_mask

from .area import outline_px, touches_border
from .context import MosaicRoof, RoofContext
from .fuse import edge_offsets_m, fuse_roof_plane, roof_component
from .outline import plan_entries, plan_outline, plane_summary


# at most one independent view per this many frames, however little the frames' edge offsets
# correlate in frame order: a segmenter's edge error that the frames share (the same light, the
# same roof edge detail) does not average away as their pose errors do, and the frames cannot show it
EDGE_CORRELATED_FRAMES = 8


def independent_views(offsets: np.ndarray) -> float:
    """How many independent views the frames' edge offsets (in frame order) are worth: n (1 - r) /
    (1 + r) with r their lag-one autocorrelation (an AR(1) sequence's effective count; r from 0 to
    0.95). Consecutive frames share their pose errors (the gimbal's roll and jitter, the sfm
    placement of a stretch of track), and then they are one view, not two."""
    n = len(offsets)
    if n < 4:
        return float(max(n, 1))
    x = offsets - np.median(offsets)
    den = float(np.dot(x, x))
    r = float(np.dot(x[:-1], x[1:])) / den if den > 0 else 0.0
    r = min(max(r, 0.0), 0.95)
    return max(1.0, n * (1.0 - r) / (1.0 + r))


def _views(ctx: RoofContext, picked: dict) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Every posed frame as (undistorted roof mask, empty where the roof is not in it; R; C)."""
    views = []
    for f in ctx.frames:
        pose = f.pose
        if pose is None or pose.enu_m is None or pose.up_m is None:
            continue
        mask = picked.get(f.file)
        mask = np.zeros(ctx.masks[f.file].shape, bool) if mask is None else mask
        R, C, source = ctx.view_pose(f)
        if ctx.use_sfm_centres and source != "sfm":
            continue  # a frame the sfm stage did not place: its logged position is in another datum
        views.append((undistort_mask(mask, ctx.K, ctx.dist), R, C))
    return views


def _edge_sigma_m(offsets: np.ndarray, cell_m: float) -> float:
    """The frames' own edges against the fused one (metres, 1 sigma), at least a cell of the grid."""
    if len(offsets) >= 3:
        med = float(np.median(offsets))
        edge_sigma = math.hypot(med, 1.4826 * float(np.median(np.abs(offsets - med))))
    elif len(offsets):
        edge_sigma = float(np.sqrt(np.mean(offsets ** 2)))
    else:
        edge_sigma = 0.0
    return max(edge_sigma, cell_m)  # at least a cell of the grid (a frame pixel at the nearest)


def fused_sigma_terms(ctx: RoofContext, plane: dict, d_m: float, area: float, pixels_area: float, halves: list,
                      offsets: np.ndarray, perimeter_m: float, cell_m: float, area_at, files: list) -> dict[str, float]:
    """The fused area's 1-sigma terms (m2), each a source the stage knows:

    * ``pixel``: half a grid cell along the outline;
    * ``plane_focal``: the roof plane's height (its 1 sigma) and the focal length's (its 1 sigma
      as a height: the ground sample distance is D / f), measured by fusing again with the plane
      that far up and down (the vote keeps an edge where the frames that see it near their centre
      put it, so the area moves far less than (D / f)^2 says);
    * ``scale``: the sfm stage's metric scale (twice its relative 1 sigma) when the cameras are
      its registered centres;
    * ``split``: half the difference between the fusions of the even and the odd frames;
    * ``edge``: how far the frames' own edges lie from the fused one along the outline: half
      their median (the frames' mean edge and the vote's, two estimates of one edge) and their
      spread over the square root of the number of independent views (``independent_views``: a
      frame's pose error moves its edge, and the next frame's by much the same amount; at most
      one in ``EDGE_CORRELATED_FRAMES`` frames, for the segmenter's shared edge error);
    * ``regular``: half the change that the regular outline made to the pixels' area."""
    sig_z = float(plane.get("sigma_m") or 0.0)
    sig_f = (ctx.focal_sigma_pct or 0.0) / 100.0
    dz = math.hypot(sig_z, sig_f * d_m)
    a_up, a_down = (area_at(float(plane["z_roof_m"]) + k * dz) for k in (1.0, -1.0)) if dz > 0 else (None, None)
    plane_focal = 0.5 * abs(a_up - a_down) * area / max(pixels_area, 1e-9) if a_up and a_down \
        else 2.0 * dz / d_m * area
    scale = 2.0 * ctx.scale_sigma_rel(files) * area
    if len(offsets) >= 3:
        med = float(np.median(offsets))
        views = min(independent_views(offsets), max(1.0, len(offsets) / EDGE_CORRELATED_FRAMES))
        spread = 1.4826 * float(np.median(np.abs(offsets - med))) / math.sqrt(views)
        edge_m = math.hypot(0.5 * med, spread)
    else:
        edge_m = float(np.sqrt(np.mean(offsets ** 2))) if len(offsets) else cell_m
    return {"pixel": 0.5 * perimeter_m * cell_m, "plane_focal": plane_focal, "scale": scale,
            "split": 0.5 * abs(halves[0] - halves[1]), "edge": edge_m * perimeter_m,
            "regular": 0.5 * abs(area - pixels_area)}


def fused_roof(ctx: RoofContext, picked: dict, plane: dict) -> tuple[dict | None, str | None]:
    """Area and plan of a roof that no frame holds whole: the frames' roof masks voted on the
    building's measured roof plane (see ``fuse``); (None, why) when they cannot give it."""
    b, K, s = ctx.building, ctx.K, ctx.settings
    if b is None:
        return None, "without a site the frames' roofs cannot be told apart"
    z = float(plane["z_roof_m"])
    views = _views(ctx, picked)
    d = [float(C[2]) - z for _, _, C in views if float(C[2]) - z > 0.5]
    if not d:
        return None, "no frame is above the roof plane"
    fp = b.footprint_enu
    x0, y0, x1, y1 = fp.bounds
    pad = max(5.0, 0.3 * max(x1 - x0, y1 - y0))
    bounds = (x0 - pad, y0 - pad, x1 + pad, y1 + pad)
    cell = max(min(d) / float(K[0, 0]), max(bounds[2] - bounds[0], bounds[3] - bounds[1]) / 1500.0)

    def fuse(vs, z_m=z):
        frac, seen, G = fuse_roof_plane(vs, K, z_m, bounds, cell, s.border_px)
        prior = np.zeros(frac.shape, np.uint8)
        inv = np.linalg.inv(G)
        ring = np.asarray(fp.exterior.coords)[:, :2]
        px = (inv[:2, :2] @ ring.T + inv[:2, 2:]).T
        cv2.fillPoly(prior, [np.round(px * 4).astype(np.int32)], 1, shift=2)
        comp, why = roof_component(frac, seen, prior > 0)
        return comp, why, G

    def fuse_at(vs, z_m):
        comp_z, why_z, _ = fuse(vs, z_m)
        return None if why_z is not None else float(comp_z.sum()) * cell * cell

    comp, why, G = fuse(views)
    if why is not None:
        return None, why
    area = float(comp.sum()) * cell * cell
    halves = [fuse(views[0::2])[0].sum() * cell * cell, fuse(views[1::2])[0].sum() * cell * cell]
    outline = outline_px(comp)
    xy = np.asarray(outline.exterior.coords)
    enu = (G[:2, :2] @ xy.T + G[:2, 2:]).T
    plan = plan_outline(Polygon(enu), s, 0.5 * cell)
    pixels_area, area = area, area * plan["area_scale"]  # the regular outline's where it fits the pixels better
    d_med = float(np.median(d))
    offsets = edge_offsets_m(views, K, z, comp, G, s.border_px)
    terms = fused_sigma_terms(ctx, plane, d_med, area, pixels_area, halves, offsets, outline.length * cell, cell,
                              lambda z_m: fuse_at(views, z_m), [f for f in picked])
    unc = math.sqrt(sum(v * v for v in terms.values()))
    edge_sigma = _edge_sigma_m(offsets, cell)
    return {"area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3), "method": "fused",
            "frames_used": len(views), "plan_frame": None, "cell_m": round(cell, 4),
            "split_half_m2": [round(float(a), 3) for a in halves],
            "edge_sigma_m": round(edge_sigma, 4), "edge_offset_frames": int(len(offsets)),
            "uncertainty_terms_m2": {k: round(v, 3) for k, v in terms.items()},
            "centres": "sfm" if ctx.use_sfm_centres else "log",
            "area_pixels_m2": round(pixels_area, 3), **plan_entries(plan)}, None


def _mosaic_component(roof: np.ndarray, A: np.ndarray, b) -> np.ndarray | None:
    """The mosaic's roof region that is the building's (its footprint votes), or the largest."""
    n, labels = cv2.connectedComponents(roof.astype(np.uint8), connectivity=8)
    if n < 2:
        return None
    if b is not None:
        inv = np.linalg.inv(np.vstack([A, [0.0, 0.0, 1.0]]))[:2]
        ring = np.asarray(b.footprint_enu.exterior.coords)
        px = (inv[:, :2] @ ring.T + inv[:, 2:]).T
        prior = np.zeros(roof.shape, np.uint8)
        cv2.fillPoly(prior, [np.round(px).astype(np.int32)], 1)
        votes = np.bincount(labels[prior > 0].ravel(), minlength=n)[1:]
        if not votes.any():
            return None
        k = 1 + int(np.argmax(votes))
    else:
        k = 1 + int(np.argmax(np.bincount(labels.ravel(), minlength=n)[1:]))
    return labels == k


def mosaic_roof(mosaic: MosaicRoof | None, b, s, label: str) -> dict | None:
    """The roof's area and plan from the stitch stage's fused roof mask on the mosaic (metres per
    pixel measured there against the GPS track); None when there is no mosaic or it has no scale.
    The footprint only picks which roof region is this building's."""
    if mosaic is None:
        return None
    info = mosaic.info
    mpp, A = info.get("m_per_px"), info.get("enu_from_canvas")
    if not mpp or A is None or not str(info.get("roof_source", "")).startswith("roof_mask stage"):
        return None  # only a roof measured in the frames counts, never the site outline drawn on the mosaic
    A = np.asarray(A, float)[:2]
    comp = _mosaic_component(mosaic.mask, A, b)
    if comp is None:
        return None
    if touches_border(comp, s.border_px):
        raise ValueError(f"{label}: the roof reaches the edge of the stitched mosaic (not all of it was flown over)")
    pixels_area = float(comp.sum()) * mpp * mpp
    outline = outline_px(comp)
    xy = np.asarray(outline.exterior.coords)
    enu = (A[:, :2] @ xy.T + A[:, 2:]).T
    plan = plan_outline(Polygon(enu), s, 0.5 * mpp)
    area = pixels_area * plan["area_scale"]  # the regular outline's where it fits the pixels better
    edge_m2 = 0.5 * outline.length * mpp * mpp  # half a pixel along the outline
    scale_rel = float(info.get("m_per_px_rel_uncertainty") or 0.01)  # assumed 1 % where stitch gives none
    assumed = [why for why, yes in (("the mosaic's scale is the altitude's GSD, not measured",
                                     not info.get("gsd_measured", True)),
                                    ("the mosaic's scale uncertainty is assumed 1 % (stitch does not give one)",
                                     not info.get("m_per_px_rel_uncertainty"))) if yes]
    unc = math.sqrt(edge_m2 ** 2 + (2.0 * scale_rel * area) ** 2 + (0.5 * (area - pixels_area)) ** 2)
    return {"area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3), "method": "mosaic",
            "frames_used": info.get("frames_used"),
            "plan_frame": None, "area_pixels_m2": round(pixels_area, 3), **plan_entries(plan),
            "m_per_px": mpp, "assumed": assumed}


def roof_in_pieces(ctx: RoofContext, per_frame: list[dict], picked: dict, plane: dict, notes: list[str],
                   why: str | None = None) -> dict | None:
    """One building's result fused on its roof plane, else (no site) the mosaic's roof;
    ``ValueError`` saying why when neither does. Called when no frame gives an area, or (``why``
    says so) with the sfm centres even where some do: then None when the fusion fails (the
    frames' median stands)."""
    label = ctx.label
    chosen = why is not None
    why = why or ("every frame's roof touches the frame border (no frame holds the whole roof)"
                  if any(e["touches_border"] for e in per_frame) else "no frame gives an area")
    result, fuse_why = fused_roof(ctx, picked, plane)
    if result is None and chosen:
        notes.append(f"{label}: the fusion on the roof plane failed ({fuse_why}); the frames' median area stands")
        return None
    for e in per_frame:
        e.pop("_polygon", None)
    if result is None and ctx.building is None:
        result = mosaic_roof(ctx.mosaic, None, ctx.settings, label)  # no site: the stitched mosaic's largest roof
    if result is None:
        raise ValueError(f"{label}: {why}: no confident area; {fuse_why or 'the frames do not fuse'}; "
                         "fly higher or centre the roof")
    d_seen = [e["d_m"] for e in per_frame if e.get("d_m") is not None]
    how = (f"fused from the frames on its roof plane ({'the sfm camera centres' if ctx.use_sfm_centres else 'the log'}"
           f"'s positions), its 1 sigma with how far the frames' own edges lie from "
           f"the fused one ({result['edge_sigma_m']:.2f} m 1 sigma along the outline)"
           if result["method"] == "fused" else "on the stitched mosaic")
    result.update({"d_m": round(float(np.median(d_seen)), 3) if d_seen else None,
                   "roof_plane": plane_summary(plane),
                   "frames_seen": len(per_frame),
                   "frames_touching_border": sum(1 for e in per_frame if e["touches_border"]),
                   "per_frame": per_frame,
                   "notes": notes + [f"{label}: {why}; the area is the roof {how}"]})
    return result
