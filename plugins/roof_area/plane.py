"""The roof plane's height (ENU up, metres), measured: the sfm cloud's points on the roof masks'
edge band, else parallax between frame pairs against the ground beside the roof. The site's
``height_m`` is a map value (a guess, or from ``building:levels``) and never stands in for it."""

from __future__ import annotations

import math

import cv2
import numpy as np

from uvrsab_gcs.stages import MeasurementUnavailable

from .area import _peak, pair_roof_distance, sfm_roof_height, touches_border
from .context import RoofContext, site_footprints_px


def roof_plane(ctx: RoofContext, picked: dict) -> dict:
    """``{"source": "sfm" | "parallax", "z_roof_m", "sigma_m", ...}`` from the frames' roof masks
    ``picked`` (frame file -> mask); ``MeasurementUnavailable`` when neither measures it."""
    if ctx.sfm is not None:
        pts = ctx.sfm.points
        got = sfm_roof_height(pts, ctx.sfm.cameras, picked, ctx.K, ctx.size, point_models=ctx.sfm.models) \
            if len(pts) else None
        if got is not None:
            datum = sfm_datum_sigma_m(ctx)
            ground = sfm_ground_sigma_m(ctx, got["z_roof_m"])
            sigma = math.sqrt(got["sigma_m"] ** 2 + datum ** 2 + ground ** 2)
            return {"source": "sfm", "z_roof_m": got["z_roof_m"], "sigma_m": round(sigma, 4), "points": got["points"],
                    "sigma_points_m": got["sigma_m"], "sigma_datum_m": round(datum, 4),
                    "sigma_ground_m": round(ground, 4)}
    pairs = parallax_pairs(ctx, picked)
    if len(pairs) >= 1:
        z = np.array([p["z_roof_m"] for p in pairs])
        zm = float(np.median(z))
        sigma = 1.4826 * float(np.median(np.abs(z - zm))) / math.sqrt(len(z)) if len(z) > 1 else 0.3
        return {"source": "parallax", "z_roof_m": zm, "sigma_m": max(sigma, 0.02), "pairs": pairs}
    raise _not_measured(ctx)


def sfm_datum_sigma_m(ctx: RoofContext) -> float:
    """How well the sfm cloud's heights hold (1 sigma, metres): the spread (1.4826 MAD) of the sfm
    stage's camera heights against the log's barometric ones over the registered frames. A domed or
    tilted reconstruction (the lens and the focal length trading against the cameras' tilt on a
    nadir flight) shows there; the points' own scatter about the roof (thousands of them) does not."""
    dz = [float(ctx.sfm_centres[f.file][2]) - float(f.pose.enu_m[2]) for f in ctx.frames
          if f.file in ctx.sfm_centres and f.pose is not None and f.pose.enu_m is not None]
    if len(dz) < 5:
        return 0.0
    dz = np.asarray(dz)
    return 1.4826 * float(np.median(np.abs(dz - np.median(dz))))


def sfm_ground_sigma_m(ctx: RoofContext, z_roof_m: float) -> float:
    """The sfm cloud's depth against the log's (1 sigma, metres, at the roof): the log's heights are
    above the take-off point, on the ground beside the buildings, so the cloud's ground (its densest
    height away from every footprint) should lie at 0; how far it does not, scaled by the roof's
    depth over the ground's, is how far the cloud's depth may be off at the roof (a stretched or
    domed reconstruction). 0 without a site or ground points."""
    pts = ctx.sfm.points if ctx.sfm is not None else np.zeros((0, 3))
    if ctx.site is None or len(pts) < 50:
        return 0.0
    from shapely import contains_xy
    from shapely.ops import unary_union

    near = unary_union([b.footprint_enu.buffer(2.0) for b in ctx.site.buildings.values()])
    ground = pts[~contains_xy(near, pts[:, 0], pts[:, 1])][:, 2]
    if len(ground) < 30:
        return 0.0
    z_ground = _peak(ground[ground < z_roof_m])
    ups = [float(c[2]) for c in ctx.sfm_centres.values()]
    if not ups:
        return 0.0
    cam = float(np.median(ups))
    if cam - z_ground <= 0.5:
        return 0.0
    return abs(z_ground) * max(cam - z_roof_m, 0.0) / (cam - z_ground)


def _not_measured(ctx: RoofContext) -> MeasurementUnavailable:
    s = ctx.settings
    sfm_why = ("sfm is off (roof_area.use_sfm=false)" if not s.use_sfm else
               "the sfm cloud has no points on it" if ctx.sfm_ran else "sfm has not run")
    ups = [float(f.pose.up_m) for f in ctx.frames if f.pose is not None and f.pose.up_m is not None]
    need = max(s.min_pair_baseline_m, 0.08 * float(np.median(ups))) if ups else s.min_pair_baseline_m
    return MeasurementUnavailable(
        f"{ctx.label}: roof height not measured: {sfm_why}, and no pair of frames shows parallax between the "
        "roof and the ground (the site's height_m is a map value and is not used for the area)",
        f"run sfm first: uvrsab analyze {ctx.dataset_root} --stage sfm --stage roof_area; or fly the roof with frames "
        f"{need:.1f} m or more apart (a quarter of the height is best) that each see the roof clear of the "
        "frame border and some ground beside it")


def _pair_candidates(ctx: RoofContext, usable: list) -> list[tuple]:
    """Per usable frame its partners whose baseline is nearest a quarter of the height (parallax
    enough, overlap kept): ``(how far from a quarter, frame i, frame j)``."""
    s = ctx.settings
    candidates = []
    for fi in usable:
        need = max(s.min_pair_baseline_m, 0.08 * float(fi.pose.up_m))
        mine = []
        for fj in ctx.frames:
            if fj.pose is None or fj.pose.enu_m is None or fj is fi:
                continue
            base = float(np.linalg.norm(fj.pose.enu_m - fi.pose.enu_m))
            if need <= base <= 0.6 * float(fi.pose.up_m):
                mine.append((abs(base - 0.25 * float(fi.pose.up_m)), fi, fj))
        mine.sort(key=lambda c: (c[0], c[2].file))
        candidates += mine[:s.pair_partners]
    return candidates


def parallax_pairs(ctx: RoofContext, picked: dict) -> list[dict]:
    """The roof's height from each frame pair's parallax (see ``area.pair_roof_distance``)."""
    s = ctx.settings
    posed = [f for f in ctx.frames if f.file in picked and f.pose is not None and f.pose.enu_m is not None
             and f.pose.up_m is not None]
    # frames that hold the whole roof; in a survey below that height, the frames that see part of
    # it (the roof band along its outline is still roof edge; the frame border is not used)
    usable = [f for f in posed if not touches_border(picked[f.file], s.border_px)] or posed
    if len(usable) < 2 or ctx.image is None:
        return []
    w, h = ctx.masks[usable[0].file].shape[::-1]
    images: dict[str, np.ndarray] = {}

    def image(f):
        if f.file not in images:
            images[f.file] = ctx.image(f)
        return images[f.file]

    smooth = ctx.baseline_poses
    candidates = _pair_candidates(ctx, usable)
    step = max(1, len(candidates) // s.max_pairs)
    out = []
    for _, fi, fj in sorted(candidates[::step], key=lambda c: c[1].file)[: s.max_pairs]:
        not_ground = ctx.masks[fi.file] | site_footprints_px(ctx.site, fi.pose, ctx.K, (w, h))
        got = pair_roof_distance(image(fi), cv2.cvtColor(image(fj), cv2.COLOR_BGR2GRAY), picked[fi.file], not_ground,
                                 smooth.get(fi.file, fi.pose), smooth.get(fj.file, fj.pose), ctx.K, ctx.dist,
                                 relative_pose=s.relative_pose)
        if got is not None:
            out.append({"frame": fi.file, "with": fj.file, **{k: round(v, 4) if isinstance(v, float) else v
                                                               for k, v in got.items()}})
    return out
