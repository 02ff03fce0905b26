"""Each frame's roof: the mask component that is this building's, its height check against partner
frames (``height_mask``; the outline's own heights, ``outline_height``), and its area both ways
(the formula ``C (D/f)^2`` and the back-projection onto the roof plane, see ``area``)."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.camera_pose import camera_angles_deg, pose_rotation
from uvrsab_gcs.undistort import redistort_mask, undistort_mask

from .area import (backproject, component_at, formula_area_m2, ground_region_px, outline_px, pair_ground_homography,
                   touches_border, undistort_polygon)
from .context import RoofContext, footprint_px, site_footprints_px
from .height_mask import apply_removal, height_votes, not_roof_pixels, prepare_gray
from .outline_height import backproject_heights, densify_ring, edge_heights, smooth_heights


def pick_roofs(ctx: RoofContext) -> dict[str, np.ndarray]:
    """Frame file -> the building's roof in the frame's mask: the component under its projected
    footprint (the footprint only picks it), else (no site) the one nearest the centre."""
    b, picked = ctx.building, {}
    for f in ctx.frames:
        prior = footprint_px(b, f.pose, ctx.K, ctx.size) if b else None
        comp = component_at(ctx.masks[f.file], prior)
        if b is not None and (prior is None or not (comp & prior).any()):
            continue  # this building is not in the frame
        if comp.any():
            picked[f.file] = comp
    return picked


def is_perspective(pose, s) -> bool:
    """Whether a frame's area comes from the back-projection (see the ``method`` setting)."""
    if s.method != "auto":
        return s.method == "perspective"
    return abs(camera_angles_deg(pose)[1] + 90.0) > s.nadir_tolerance_deg


def outline_heights(mask, gray_i, partners, K, dist, pose_i, z: float) -> dict | None:
    """The outline of ``mask`` (undistorted, densified) and each vertex's height measured against
    the partner frames (see ``outline_height``), smoothed along the outline; None without one."""
    und = undistort_polygon(outline_px(mask), K, dist)
    if und.is_empty or und.geom_type != "Polygon":
        return None
    ring = densify_ring(np.asarray(und.exterior.coords))
    raw = edge_heights(gray_i, partners, K, pose_i, ring, undistort_mask(mask, K, dist), z)
    measured = np.isfinite(raw)
    zs = smooth_heights(raw, z)
    return {"ring_px": ring, "z_m": zs, "holes_px": [np.asarray(r.coords) for r in und.interiors],
            "summary": {"vertices": int(len(ring)), "measured": int(measured.sum()),
                        "median_above_plane_m": round(float(np.median(zs) - z), 3),
                        "max_above_plane_m": round(float(np.max(zs) - z), 3)}}


def height_check(ctx: RoofContext, picked: dict, plane: dict) -> tuple[dict, dict, dict]:
    """The frames' roof masks (those clear of the border) less the pixels near their outline that
    partner frames see below the roof's measured height (see ``height_mask``); per frame what the
    check did; and per frame checked in perspective its outline's own heights."""
    s = ctx.settings
    z = float(plane["z_roof_m"])  # the roof's height above the ground (the log's heights are above it)
    posed = [f for f in ctx.frames if f.pose is not None and f.pose.enu_m is not None and f.pose.up_m is not None]
    by_file = {f.file: f for f in ctx.frames}

    @functools.lru_cache(maxsize=24)  # a frame and its partners; not the whole flight (7 MB a frame at 1280x720)
    def images(file: str):
        img = ctx.image(by_file[file])
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), prepare_gray(img, ctx.K, ctx.dist), img

    out, info, outline_z = dict(picked), {}, {}
    for f in posed:
        mask = picked.get(f.file)
        if mask is None or touches_border(mask, s.border_px) or z <= 0.5:
            continue
        pose_i = ctx.baseline_poses.get(f.file, f.pose)
        if float(pose_i.up_m) - z <= 0.5:
            continue
        got = _check_frame(ctx, f, mask, pose_i, posed, z, images)
        if got is None:
            continue
        entry, partners = got
        if entry.get("partners") and entry["removed_px"] and "refused" not in entry:
            out[f.file] = apply_removal(mask, entry.pop("_remove"))
            entry["removed_px"] = int(mask.sum() - out[f.file].sum())
        entry.pop("_remove", None)
        if partners and s.outline_heights and is_perspective(f.pose, s):
            oz = outline_heights(out[f.file], images(f.file)[1], partners, ctx.K, ctx.dist, pose_i, z)
            if oz is not None:
                outline_z[f.file] = oz
                entry["outline_heights"] = oz["summary"]
        info[f.file] = entry
    return out, info, outline_z


def _check_frame(ctx: RoofContext, f, mask, pose_i, posed: list, z: float, images) -> tuple[dict, list] | None:
    """One frame's height check against up to one partner per baseline share: its entry (with the
    pixels to remove under ``_remove``) and the partners ``(gray, ground homography, pose)``; None
    when the undistorted mask is empty."""
    s = ctx.settings
    d = float(pose_i.up_m)
    g8_i, gf_i, img_i = images(f.file)
    size_px = math.sqrt(float(mask.sum()))
    not_ground = ctx.masks[f.file] | site_footprints_px(ctx.site, f.pose, ctx.K, ctx.size)
    region = ground_region_px(img_i, not_ground, max(3.0, 0.2 * size_px))
    mask_und = undistort_mask(mask, ctx.K, ctx.dist)
    band = max(6.0, s.height_check_band_frac * size_px)
    ys, xs = np.nonzero(mask_und)
    if len(ys) == 0:
        return None
    pad = int(band) + 8
    h, w = mask.shape
    x0, y0 = max(0, xs.min() - pad), max(0, ys.min() - pad)
    crop = gf_i[y0:min(h, ys.max() + pad + 1), x0:min(w, xs.max() + pad + 1)]
    votes, chosen, partners = [], [], []
    for share in s.height_check_baselines:
        options = [(abs(float(np.linalg.norm(ctx.baseline_poses.get(g.file, g.pose).enu_m - pose_i.enu_m)) - share * d),
                    g.file, g) for g in posed if g is not f and g.file not in chosen]
        if not options:
            break
        _, _, g = min(options, key=lambda o: (o[0], o[1]))
        pose_j = ctx.baseline_poses.get(g.file, g.pose)
        if float(np.linalg.norm(pose_j.enu_m - pose_i.enu_m)) < 0.04 * d:
            continue  # too little parallax to tell a roof from the ground
        chosen.append(g.file)
        g8_j, gf_j, _ = images(g.file)
        Hn = pair_ground_homography(g8_i, g8_j, region, ctx.K, ctx.dist,
                                    down_cam=pose_rotation(pose_i).T @ np.array([0.0, 0.0, -1.0]))
        if Hn is not None:
            votes.append(height_votes(crop, gf_j, (x0, y0), Hn, ctx.K, pose_i, pose_j, z))
            partners.append((gf_j, Hn, pose_j))
    if not votes:
        return {"partners": 0, "removed_px": 0}, []
    remove = redistort_mask(not_roof_pixels(mask_und, votes, (x0, y0), band), ctx.K, ctx.dist) & mask
    removed = int(remove.sum())
    entry = {"partners": len(votes), "removed_px": removed, "_remove": remove}
    if removed and removed > s.height_check_max_removed * mask.sum():
        entry["refused"] = "it would remove too much of the mask"
    return entry, partners


def _frame_area(ctx: RoofContext, f, poly_px: Polygon, entry: dict, plane: dict, outline_z: dict) -> None:
    """Fill ``entry`` with the frame's roof area (its outline ``poly_px``) both ways on the roof
    plane, or why it has none."""
    s, K, pose = ctx.settings, ctx.K, f.pose
    und = undistort_polygon(poly_px, K, ctx.dist)
    yaw, pitch = camera_angles_deg(pose)
    R, C, centre_source = ctx.view_pose(f)
    d_m = float(C[2] - plane["z_roof_m"])
    entry.update({"d_m": round(d_m, 3), "pitch_deg": round(pitch, 2), "pixels_undistorted": round(und.area, 1),
                  "centre": centre_source})
    if d_m <= 0.5:
        entry["excluded"] = "camera below the roof plane"
        return
    a_formula = formula_area_m2(und.area, d_m, ctx.f_px)
    ground = backproject(und, K, R, C, plane["z_roof_m"])
    if f.file in outline_z:  # each outline vertex on its own measured height (a gable's ends)
        oz = outline_z[f.file]
        own = backproject_heights(oz["ring_px"], oz["z_m"], K, R, C)
        if own is not None and ground is not None and oz["holes_px"]:
            # the holes (rooftop objects left out of the mask) stay as on the plane
            outer = backproject(Polygon(und.exterior).buffer(0), K, R, C, plane["z_roof_m"])
            own = own.difference(outer.difference(ground)) if outer is not None else None
        ground = own if own is not None else ground
    a_persp = float(ground.area) if ground is not None else None
    nadir = abs(pitch + 90.0) <= s.nadir_tolerance_deg
    method = s.method if s.method != "auto" else ("formula" if nadir else "perspective")
    area = a_formula if method == "formula" else a_persp
    entry.update({"area_formula_m2": round(a_formula, 3),
                  "area_perspective_m2": None if a_persp is None else round(a_persp, 3),
                  "method": method, "area_m2": None if area is None else round(area, 3),
                  "gsd_m": round(d_m / ctx.f_px, 5), "perimeter_px": round(und.length, 1)})
    if entry["touches_border"]:
        entry["excluded"] = "roof touches the frame border"
    elif area is None:
        entry["excluded"] = "outline does not meet the roof plane"
    entry["_polygon"] = ground


def frame_entries(ctx: RoofContext, picked: dict, plane: dict, checked: dict, outline_z: dict) -> list[dict]:
    """One entry per frame with the roof (``per_frame`` of ``roof_area.json``), its back-projected
    outline under ``_polygon`` (ENU, for the plan; dropped before the file is written)."""
    s = ctx.settings
    per_frame = []
    for f in ctx.frames:
        if f.file not in picked:
            continue
        mask = picked[f.file]
        entry = {"frame": f.file, "touches_border": touches_border(mask, s.border_px),
                 "pixels": int(mask.sum()), "area_m2": None, "d_m": None, "contour_px": None}
        if f.file in checked:
            entry["height_check"] = checked[f.file]
        poly_px = outline_px(mask)
        coords = np.asarray(poly_px.exterior.coords) if not poly_px.is_empty else None
        entry["contour_px"] = None if coords is None else \
            [[round(x, 1), round(y, 1)] for x, y in coords[::max(1, len(coords) // 200)]]
        pose = f.pose
        if pose is None or pose.enu_m is None or pose.up_m is None:
            entry["excluded"] = "no synced position"
        else:
            _frame_area(ctx, f, poly_px, entry, plane, outline_z)
        per_frame.append(entry)
    return per_frame
