"""Roof area and plan shape from the roof masks (``masks/roof_mask``) and the synced poses.

Per frame the roof is the mask component under the building's footprint (projected with the
pose: the footprint only picks which component; the area comes from the pixels), else the one
nearest the centre. Frames whose roof touches the frame border are flagged and left out. For the
others the area is computed two ways (see ``area``): the paper's ``C (D/f)^2`` and the
perspective-correct back-projection onto the roof plane; ``method="auto"`` takes the formula for
nadir frames (camera within ``nadir_tolerance_deg`` of straight down) and the back-projection
otherwise. Before that, each of those frames' masks gets a height check against three partner
frames once the roof plane is measured (``height_mask``): pixels along the outline that the
partners see below the roof's height (paving or a facade the segmenter took for roof) leave it;
``per_frame[].height_check`` says how many pixels went. For the back-projected frames the same
partners give each outline vertex its own height (``outline_height``; setting ``outline_heights``):
a gable's ends rise to the ridge, and onto the eaves' plane alone they would bulge the plan out
(``per_frame[].height_check.outline_heights`` says how far). The frames combine by their median;
the uncertainty (1 sigma) adds the spread over frames (1.4826 MAD, not divided by sqrt(n): the frames share the roof and the segmenter, so
their errors are correlated), the roof plane's height uncertainty and half a pixel along the
outline.

The plan polygon is the back-projected outline of the frame whose area is nearest the median,
simplified, in ENU and WGS84 (``roof_plan.geojson``), with its shape class, rectangularity and
re-entrant projections (see ``shape``).

When no frame holds the whole roof (a survey below the height that would), the frames' roof masks
are fused on the building's measured roof plane with their poses (method ``fused``, see ``fuse``);
the stitched mosaic's roof (method ``mosaic``) only without a site, whose buildings tell the
frames' roofs apart.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.camera_pose import camera_angles_deg, pose_rotation, project_enu
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.point_cloud import ply_points, read_ply_vertices
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import Figure, MeasurementUnavailable, Stage, StageOutput

from .area import (backproject, component_at, formula_area_m2, ground_region_px, outline_px, pair_ground_homography,
                   pair_roof_distance,
                   sfm_roof_height, touches_border, undistort_polygon)
from .fuse import edge_offsets_m, fuse_roof_plane, roof_component, undistort_mask
from .height_mask import apply_removal, height_votes, not_roof_pixels, prepare_gray, redistort_mask
from .outline_height import backproject_heights, densify_ring, edge_heights, smooth_heights
from .shape import plan_shape, simplify_polygon

MASK_STAGE = "roof_mask"


@dataclass
class RoofAreaSettings:
    method: str = setting("auto", "auto (the formula near nadir, else perspective), formula (C (D/f)^2) or "
                          "perspective (back-projection onto the roof plane)",
                          choices=("auto", "formula", "perspective"))
    nadir_tolerance_deg: float = setting(3.0, "auto: the formula within this of straight down", "°",
                                         minimum=0.0, maximum=45.0)
    border_px: int = setting(2, "a mask within this many pixels of the frame edge touches the border", "px",
                             minimum=1, maximum=100)
    min_pair_baseline_m: float = setting(2.0, "parallax pairs: at least this far apart (and 8 % of the altitude)",
                                         "m", minimum=0.0, maximum=500.0)
    max_pairs: int = setting(24, "most parallax pairs measured", minimum=1, maximum=10000)
    pair_partners: int = setting(2, "parallax partners per frame (the median over all pairs is the roof height)",
                                 minimum=1, maximum=100)
    # parallax pairs: plane (the ground's homography takes out the rotation; the baseline from the
    # log), image (relative pose from the essential matrix) or log (the log's poses)
    relative_pose: str = setting("plane", "parallax pairs' relative pose: plane (the ground's homography, the "
                                 "baseline from the log), image (essential matrix) or log (the log's poses)",
                                 choices=("plane", "image", "log"))
    baseline_smoothing_s: float = setting(4.0, "parallax baselines from the positions smoothed over this (0: raw)",
                                          "s", minimum=0.0, maximum=600.0)
    simplify_m: float | None = setting(None, "plan polygon simplification tolerance (none: 1.5 % of its size)", "m",
                                       minimum=0.0, maximum=50.0)
    use_sfm: bool = setting(True, "the roof plane from sfm/points.ply when the sfm stage ran")
    # the masks' height check (see height_mask): pixels near the outline that partner frames see
    # below the roof's measured height (paving, a facade) leave the mask
    height_check: bool = setting(True, "mask pixels near the outline that partner frames see below the roof's "
                                 "height (paving, a facade) leave the mask")
    height_check_baselines: tuple[float, ...] = setting((0.1, 0.15, 0.2), "height check: partner baselines, "
                                                        "shares of the height", "fraction", minimum=0.01,
                                                        maximum=2.0)
    height_check_band_frac: float = setting(0.1, "height check: how far inside the outline it looks, share of the "
                                            "roof's size", "fraction", minimum=0.0, maximum=1.0)
    height_check_max_removed: float = setting(0.35, "a height check that would remove more than this share of a "
                                              "mask is not trusted", "fraction", minimum=0.0, maximum=1.0)
    # perspective: each outline vertex back-projected onto its own height, measured against the
    # height check's partner frames (a gable's ends rise to the ridge above the eaves' plane)
    outline_heights: bool = setting(True, "perspective: each outline vertex back-projected onto its own measured "
                                    "height (a gable's ends rise to the ridge)")


class RoofAreaStage(Stage):
    name = "roof_area"
    description = "roof area (C (D/f)^2 and perspective back-projection), plan polygon and shape class"
    version = "7"
    reads = ("masks/roof_mask", "frames.json", "poses.json", "camera.json")
    optional_reads = ("sfm/points.ply", "sfm/cameras_enu.json", "frames", "stitch/roof_mask.png", "stitch/mosaic.json")
    writes = ("roof_area.json", "roof_plan.geojson")
    modes = ("roof",)
    libraries = ("opencv-python-headless", "shapely")
    Settings = RoofAreaSettings

    def run(self, ctx) -> StageOutput:
        s: RoofAreaSettings = ctx.settings
        if s.method not in ("auto", "formula", "perspective"):
            raise UserError(f"roof_area.method must be auto, formula or perspective, not {s.method!r}")
        ds = ctx.dataset
        frames = [f for f in ds.frames() if ds.has_mask(MASK_STAGE, f)]
        if not frames:
            raise ValueError("no roof masks in the dataset (run the roof_mask stage)")
        cam, K, size = ds.camera()
        dist = None if ds.read_json("camera.json").get("undistorted") else cam.distortion
        f_px = float(K[0, 0])
        site = ds.site()
        names = list(ds.capture.get("buildings") or [])
        targets = [site.buildings[n] for n in names if site and n in site.buildings] or [None]
        if all(f.pose is None or f.pose.enu_m is None or f.pose.up_m is None for f in frames):
            raise UserError("no altitude: the frames have no synced position (the log lacks position or "
                            "altitude; re-ingest with a log that has them)", ds.root)
        masks = {f.file: ds.read_mask(MASK_STAGE, f) for f in frames}
        results, pictures, skipped, without = {}, [], [], {}
        for i, b in enumerate(targets):
            try:
                results[b.name if b else "roof"] = self._building(ds, b, site, frames, masks, K, dist, size, s, ctx)
            except (ValueError, UserError, MeasurementUnavailable) as exc:
                if i == 0:
                    raise  # the flight's first building is the one its figures describe
                why = exc.reason if isinstance(exc, MeasurementUnavailable) else str(exc)
                without[b.name] = why + (f" ({exc.fix})" if isinstance(exc, MeasurementUnavailable) and exc.fix else "")
                skipped.append(f"{b.name}: no area ({without[b.name]})")
        main_name = next(iter(results))
        main = results[main_name]
        frame_ref = self._wgs84_frame(ds, site)
        features = []
        for name, r in results.items():
            if r.get("polygon_enu"):
                poly = Polygon(r["polygon_enu"])
                r["polygon_wgs84"] = _to_wgs84(poly, frame_ref)
                features.append({"type": "Feature", "properties": {
                    "name": name, "area_m2": r["area_m2"], "shape_class": r["shape"]["shape_class"],
                    "method": r["method"]}, "geometry": {"type": "Polygon", "coordinates": [r["polygon_wgs84"]]}})
        ds.write_json("roof_area.json", {"buildings": results, "main": main_name, **_flat(main),
                                         "buildings_without_area": without}, by=self.name)
        ds.write_json("roof_plan.geojson", {"type": "FeatureCollection", "features": features}, by=self.name)
        pictures += self._pictures(ds, frames, masks, results)
        figures = self._figures(main, f_px)
        for name, r in list(results.items())[1:]:
            for k, fig in self._figures(r, f_px).items():
                figures[f"{name}.{k}"] = fig
        notes = [n for r in results.values() for n in r.get("notes", [])] + skipped
        return StageOutput(figures=figures, pictures=pictures, notes=notes)

    # -- one building ----------------------------------------------------------------------------

    def _building(self, ds, b, site, frames, masks, K, dist, size, s, ctx) -> dict:
        label = b.name if b else "the roof"
        notes = []
        picked = {}
        for f in frames:
            prior = _footprint_px(b, f.pose, K, size) if b else None
            comp = component_at(masks[f.file], prior)
            if b is not None and (prior is None or not (comp & prior).any()):
                continue  # this building is not in the frame
            if comp.any():
                picked[f.file] = comp
        if not picked:
            raise ValueError(f"no roof found for {label} in any frame (roof_mask found none there)")
        try:
            plane = self._roof_plane(ds, b, site, frames, picked, masks, K, dist, size, s)
        except MeasurementUnavailable as exc:
            if all(touches_border(m, s.border_px) for m in picked.values()):
                raise MeasurementUnavailable(exc.reason + "; and every frame's roof touches the frame border (no "
                                             "frame holds the whole roof)", exc.fix) from None
            raise
        notes += plane.get("notes", [])
        checked, outline_z = {}, {}
        if s.height_check and plane["source"] in ("parallax", "sfm") and ds.has("frames"):
            picked, checked, outline_z = self._height_check(ds, site, frames, picked, masks, plane, K, dist, size, s)
        per_frame = []
        for f in frames:
            if f.file not in picked:
                continue
            mask = picked[f.file]
            entry = {"frame": f.file, "touches_border": touches_border(mask, s.border_px),
                     "pixels": int(mask.sum()), "area_m2": None, "d_m": None, "contour_px": None}
            if f.file in checked:
                entry["height_check"] = checked[f.file]
            poly_px = outline_px(mask)
            entry["contour_px"] = [[round(x, 1), round(y, 1)] for x, y in np.asarray(poly_px.exterior.coords)[::max(1, len(poly_px.exterior.coords) // 200)]] if not poly_px.is_empty else None
            pose = f.pose
            if pose is None or pose.enu_m is None or pose.up_m is None:
                entry["excluded"] = "no synced position"
                per_frame.append(entry)
                continue
            und = undistort_polygon(poly_px, K, dist)
            yaw, pitch = camera_angles_deg(pose)
            R = pose_rotation(pose)
            d_m = float(pose.enu_m[2] - plane["z_roof_m"])
            entry.update({"d_m": round(d_m, 3), "pitch_deg": round(pitch, 2), "pixels_undistorted": round(und.area, 1)})
            if d_m <= 0.5:
                entry["excluded"] = "camera below the roof plane"
                per_frame.append(entry)
                continue
            a_formula = formula_area_m2(und.area, d_m, float(K[0, 0]))
            ground = backproject(und, K, R, pose.enu_m, plane["z_roof_m"])
            if f.file in outline_z:  # each outline vertex on its own measured height (a gable's ends)
                oz = outline_z[f.file]
                own = backproject_heights(oz["ring_px"], oz["z_m"], K, R, pose.enu_m)
                if own is not None and ground is not None and oz["holes_px"]:
                    # the holes (rooftop objects left out of the mask) stay as on the plane
                    outer = backproject(Polygon(und.exterior).buffer(0), K, R, pose.enu_m, plane["z_roof_m"])
                    own = own.difference(outer.difference(ground)) if outer is not None else None
                ground = own if own is not None else ground
            a_persp = float(ground.area) if ground is not None else None
            nadir = abs(pitch + 90.0) <= s.nadir_tolerance_deg
            method = s.method if s.method != "auto" else ("formula" if nadir else "perspective")
            area = a_formula if method == "formula" else a_persp
            entry.update({"area_formula_m2": round(a_formula, 3),
                          "area_perspective_m2": None if a_persp is None else round(a_persp, 3),
                          "method": method, "area_m2": None if area is None else round(area, 3),
                          "gsd_m": round(d_m / float(K[0, 0]), 5), "perimeter_px": round(und.length, 1)})
            if entry["touches_border"]:
                entry["excluded"] = "roof touches the frame border"
            elif area is None:
                entry["excluded"] = "outline does not meet the roof plane"
            entry["_polygon"] = ground
            per_frame.append(entry)
        used = [e for e in per_frame if e.get("area_m2") is not None and "excluded" not in e]
        if not used:
            why = "every frame's roof touches the frame border (no frame holds the whole roof)" \
                if any(e["touches_border"] for e in per_frame) else "no frame gives an area"
            for e in per_frame:
                e.pop("_polygon", None)
            # a survey at low height: no frame holds the whole roof; fuse the frames on the roof plane
            mosaic, fuse_why = self._fused(b, frames, masks, picked, plane, K, dist, size, s, label)
            if mosaic is None and b is None:
                mosaic = _mosaic_roof(ds, b, s, label)  # no site: the stitched mosaic's largest roof
            if mosaic is None:
                raise ValueError(f"{label}: {why}: no confident area; {fuse_why or 'the frames do not fuse'}; "
                                 "fly higher or centre the roof")
            d_seen = [e["d_m"] for e in per_frame if e.get("d_m") is not None]
            mosaic.update({"d_m": round(float(np.median(d_seen)), 3) if d_seen else None,
                           "roof_plane": {k: v for k, v in plane.items() if k != "notes"},
                           "frames_seen": len(per_frame),
                           "frames_touching_border": sum(1 for e in per_frame if e["touches_border"]),
                           "per_frame": per_frame,
                           "notes": notes + [f"{label}: {why}; the area is the roof "
                                             + (f"fused from the frames on its roof plane, its 1 sigma with how far "
                                                f"the frames' own edges lie from the fused one "
                                                f"({mosaic['edge_sigma_m']:.2f} m 1 sigma along "
                                                f"the outline)" if mosaic["method"] == "fused"
                                                else "on the stitched mosaic")]})
            return mosaic
        areas = np.array([e["area_m2"] for e in used])
        area = float(np.median(areas))
        n = len(areas)
        # the frames see the same roof with the same segmenter: their errors are correlated, so the
        # spread is not divided by sqrt(n)
        spread = 1.4826 * float(np.median(np.abs(areas - area))) if n > 1 else 0.0
        d_med = float(np.median([e["d_m"] for e in used]))
        plane_rel = 2.0 * plane["sigma_m"] / d_med
        edge = float(np.median([0.5 * e["perimeter_px"] * e["gsd_m"] ** 2 for e in used]))
        unc = math.sqrt(spread ** 2 + (plane_rel * area) ** 2 + edge ** 2)
        best = min(used, key=lambda e: (abs(e["area_m2"] - area), e["frame"]))
        poly = best.get("_polygon")
        if len(used) >= 3:
            # the plan from all the frames used, voted on the roof plane: one frame's ragged edge
            # (paving taken for roof along part of a side) does not make a notch in the plan
            voted = _voted_outline(used, picked, frames, K, dist, plane["z_roof_m"], s.border_px)
            poly = voted if voted is not None else poly
        shape, poly_s = {}, None
        if poly is not None and not poly.is_empty:
            poly_s = simplify_polygon(poly, s.simplify_m)
            shape = plan_shape(poly_s)
        methods = sorted({e["method"] for e in used})
        for e in per_frame:
            e.pop("_polygon", None)
        return {
            "area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3),
            "method": methods[0] if len(methods) == 1 else "+".join(methods),
            "d_m": round(d_med, 3), "roof_plane": {k: v for k, v in plane.items() if k != "notes"},
            "frames_used": n, "frames_seen": len(per_frame),
            "frames_touching_border": sum(1 for e in per_frame if e["touches_border"]),
            "plan_frame": best["frame"], "polygon_enu": None if poly_s is None else
            [[round(x, 3), round(y, 3)] for x, y in poly_s.exterior.coords],
            "shape": shape, "per_frame": per_frame, "notes": notes,
        }

    def _fused(self, b, frames, masks, picked, plane, K, dist, size, s, label) -> tuple[dict | None, str | None]:
        """Area and plan of a roof that no frame holds whole: the frames' roof masks voted on the
        building's measured roof plane (see ``fuse``); (None, why) when they cannot give it."""
        if b is None:
            return None, "without a site the frames' roofs cannot be told apart"
        z = float(plane["z_roof_m"])
        views = []
        for f in frames:
            pose = f.pose
            if pose is None or pose.enu_m is None or pose.up_m is None:
                continue
            mask = picked.get(f.file)
            mask = np.zeros(masks[f.file].shape, bool) if mask is None else mask
            views.append((undistort_mask(mask, K, dist), pose_rotation(pose), np.asarray(pose.enu_m, float)))
        d = [float(C[2]) - z for _, _, C in views if float(C[2]) - z > 0.5]
        if not d:
            return None, "no frame is above the roof plane"
        fp = b.footprint_enu
        x0, y0, x1, y1 = fp.bounds
        pad = max(5.0, 0.3 * max(x1 - x0, y1 - y0))
        bounds = (x0 - pad, y0 - pad, x1 + pad, y1 + pad)
        cell = max(min(d) / float(K[0, 0]), max(bounds[2] - bounds[0], bounds[3] - bounds[1]) / 1500.0)

        def fuse(vs):
            frac, seen, G = fuse_roof_plane(vs, K, z, bounds, cell, s.border_px)
            prior = np.zeros(frac.shape, np.uint8)
            inv = np.linalg.inv(G)
            ring = np.asarray(fp.exterior.coords)[:, :2]
            px = (inv[:2, :2] @ ring.T + inv[:2, 2:]).T
            cv2.fillPoly(prior, [np.round(px * 4).astype(np.int32)], 1, shift=2)
            comp, why = roof_component(frac, seen, prior > 0)
            return comp, why, G

        comp, why, G = fuse(views)
        if why is not None:
            return None, why
        area = float(comp.sum()) * cell * cell
        halves = [fuse(views[0::2])[0].sum() * cell * cell, fuse(views[1::2])[0].sum() * cell * cell]
        outline = outline_px(comp)
        xy = np.asarray(outline.exterior.coords)
        enu = (G[:2, :2] @ xy.T + G[:2, 2:]).T
        poly_s = simplify_polygon(Polygon(enu), s.simplify_m)
        d_med = float(np.median(d))
        # no frame holds the whole roof, so no frame's area checks the fused one; what does is where
        # each frame puts the part of the edge it sees well against the fused edge: their spread
        # (not divided by sqrt(n): the frames share the segmenter and the log) along the outline
        offsets = edge_offsets_m(views, K, z, comp, G, s.border_px)
        if len(offsets) >= 3:
            med = float(np.median(offsets))
            edge_sigma = math.hypot(med, 1.4826 * float(np.median(np.abs(offsets - med))))
        elif len(offsets):
            edge_sigma = float(np.sqrt(np.mean(offsets ** 2)))
        else:
            edge_sigma = 0.0
        edge_sigma = max(edge_sigma, cell)  # at least a cell of the grid (a frame pixel at the nearest)
        perimeter_m = outline.length * cell
        unc = math.sqrt((0.5 * outline.length * cell * cell) ** 2 + (2.0 * plane["sigma_m"] / d_med * area) ** 2
                        + (0.5 * (halves[0] - halves[1])) ** 2 + (edge_sigma * perimeter_m) ** 2)
        return {"area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3), "method": "fused",
                "frames_used": len(views), "plan_frame": None, "cell_m": round(cell, 4),
                "split_half_m2": [round(float(a), 3) for a in halves],
                "edge_sigma_m": round(edge_sigma, 4), "edge_offset_frames": int(len(offsets)),
                "polygon_enu": [[round(x, 3), round(y, 3)] for x, y in poly_s.exterior.coords],
                "shape": plan_shape(poly_s)}, None

    def _roof_plane(self, ds, b, site, frames, picked, masks, K, dist, size, s) -> dict:
        """Height of the roof plane (ENU up, metres), measured: the sfm cloud, else parallax between
        frames. ``MeasurementUnavailable`` when neither gives it: the site's ``height_m`` is a map
        value (a guess, or from ``building:levels``) and never stands in for the measured plane."""
        if s.use_sfm and ds.has("sfm/points.ply") and ds.has("sfm/cameras_enu.json"):
            pts, models = _read_ply_points(ds.read_bytes("sfm/points.ply"))
            cams = ds.read_json("sfm/cameras_enu.json")
            cams = cams.get("cameras", cams) if isinstance(cams, dict) else cams
            got = sfm_roof_height(pts, list(cams), picked, K, size, point_models=models) if len(pts) else None
            if got is not None:
                return {"source": "sfm", "z_roof_m": got["z_roof_m"], "sigma_m": got["sigma_m"], "points": got["points"]}
        pairs = self._parallax(ds, b, site, frames, picked, masks, K, dist, s)
        if len(pairs) >= 1:
            z = np.array([p["z_roof_m"] for p in pairs])
            zm = float(np.median(z))
            sigma = 1.4826 * float(np.median(np.abs(z - zm))) / math.sqrt(len(z)) if len(z) > 1 else 0.3
            return {"source": "parallax", "z_roof_m": zm, "sigma_m": max(sigma, 0.02), "pairs": pairs}
        label = b.name if b is not None else "the roof"
        sfm_why = ("sfm is off (roof_area.use_sfm=false)" if not s.use_sfm else
                   "the sfm cloud has no points on it" if ds.has("sfm/points.ply") else "sfm has not run")
        ups = [float(f.pose.up_m) for f in frames if f.pose is not None and f.pose.up_m is not None]
        need = max(s.min_pair_baseline_m, 0.08 * float(np.median(ups))) if ups else s.min_pair_baseline_m
        raise MeasurementUnavailable(
            f"{label}: roof height not measured: {sfm_why}, and no pair of frames shows parallax between the "
            "roof and the ground (the site's height_m is a map value and is not used for the area)",
            f"run sfm first: uvrsab analyze {ds.root} --stage sfm --stage roof_area; or fly the roof with frames "
            f"{need:.1f} m or more apart (a quarter of the height is best) that each see the roof clear of the "
            "frame border and some ground beside it")

    def _height_check(self, ds, site, frames, picked, masks, plane, K, dist, size, s) -> tuple[dict, dict]:
        """The frames' roof masks (those clear of the border) less the pixels near their outline that
        partner frames see below the roof's measured height (see ``height_mask``); and per frame what
        the check did."""
        z = float(plane["z_roof_m"])  # the roof's height above the ground (the log's heights are above it)
        table = ds.telemetry() if ds.has("telemetry.npz") else None
        smooth = velocity_track_poses(frames, table) or smoothed_poses(frames, s.baseline_smoothing_s)
        posed = [f for f in frames if f.pose is not None and f.pose.enu_m is not None and f.pose.up_m is not None]
        by_file = {f.file: f for f in frames}

        @functools.lru_cache(maxsize=24)  # a frame and its partners; not the whole flight (7 MB a frame at 1280x720)
        def _images(file: str):
            img = ds.frame_image(by_file[file])
            return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), prepare_gray(img, K, dist), img

        def grays(f):
            return _images(f.file)

        out, info, outline_z = dict(picked), {}, {}
        for f in posed:
            mask = picked.get(f.file)
            if mask is None or touches_border(mask, s.border_px) or z <= 0.5:
                continue
            pose_i = smooth.get(f.file, f.pose)
            d = float(pose_i.up_m)
            if d - z <= 0.5:
                continue
            g8_i, gf_i, img_i = grays(f)
            size_px = math.sqrt(float(mask.sum()))
            not_ground = masks[f.file] | self._other_footprints(site, f.pose, K, size)
            region = ground_region_px(img_i, not_ground, max(3.0, 0.2 * size_px))
            mask_und = undistort_mask(mask, K, dist)
            band = max(6.0, s.height_check_band_frac * size_px)
            ys, xs = np.nonzero(mask_und)
            if len(ys) == 0:
                continue
            pad = int(band) + 8
            h, w = mask.shape
            x0, y0 = max(0, xs.min() - pad), max(0, ys.min() - pad)
            crop = gf_i[y0:min(h, ys.max() + pad + 1), x0:min(w, xs.max() + pad + 1)]
            votes, chosen, partners = [], [], []
            for share in s.height_check_baselines:
                options = [(abs(float(np.linalg.norm(smooth.get(g.file, g.pose).enu_m - pose_i.enu_m)) - share * d), g.file, g)
                           for g in posed if g is not f and g.file not in chosen]
                if not options:
                    break
                _, _, g = min(options, key=lambda o: (o[0], o[1]))
                pose_j = smooth.get(g.file, g.pose)
                if float(np.linalg.norm(pose_j.enu_m - pose_i.enu_m)) < 0.04 * d:
                    continue  # too little parallax to tell a roof from the ground
                chosen.append(g.file)
                g8_j, gf_j, _ = grays(g)
                Hn = pair_ground_homography(g8_i, g8_j, region, K, dist)
                if Hn is not None:
                    votes.append(height_votes(crop, gf_j, (x0, y0), Hn, K, pose_i, pose_j, z))
                    partners.append((gf_j, Hn, pose_j))
            if not votes:
                info[f.file] = {"partners": 0, "removed_px": 0}
                continue
            remove = redistort_mask(not_roof_pixels(mask_und, votes, (x0, y0), band), K, dist) & mask
            removed = int(remove.sum())
            entry = {"partners": len(votes), "removed_px": removed}
            if removed and removed <= s.height_check_max_removed * mask.sum():
                out[f.file] = apply_removal(mask, remove)
                entry["removed_px"] = int(mask.sum() - out[f.file].sum())
            elif removed:
                entry["refused"] = "it would remove too much of the mask"
            if s.outline_heights and self._perspective(f.pose, s):
                got = self._outline_heights(out[f.file], gf_i, partners, K, dist, pose_i, z)
                if got is not None:
                    outline_z[f.file] = got
                    entry["outline_heights"] = got["summary"]
            info[f.file] = entry
        return out, info, outline_z

    @staticmethod
    def _perspective(pose, s) -> bool:
        """Whether a frame's area comes from the back-projection (see ``method``)."""
        if s.method != "auto":
            return s.method == "perspective"
        return abs(camera_angles_deg(pose)[1] + 90.0) > s.nadir_tolerance_deg

    @staticmethod
    def _outline_heights(mask, gray_i, partners, K, dist, pose_i, z: float) -> dict | None:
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

    @staticmethod
    def _other_footprints(site, pose, K, size) -> np.ndarray:
        w, h = size
        out = np.zeros((h, w), bool)
        if site is not None:
            for other in site.buildings.values():
                p = _footprint_px(other, pose, K, (w, h))
                if p is not None:
                    out |= p
        return out

    def _parallax(self, ds, b, site, frames, picked, masks, K, dist, s) -> list[dict]:
        posed = [f for f in frames if f.file in picked and f.pose is not None and f.pose.enu_m is not None
                 and f.pose.up_m is not None]
        # frames that hold the whole roof; in a survey below that height, the frames that see part of
        # it (the roof band along its outline is still roof edge; the frame border is not used)
        usable = [f for f in posed if not touches_border(picked[f.file], s.border_px)] or posed
        if len(usable) < 2 or not ds.has("frames"):
            return []
        w, h = masks[usable[0].file].shape[::-1]
        images: dict[str, np.ndarray] = {}

        def image(f):
            if f.file not in images:
                images[f.file] = ds.frame_image(f)
            return images[f.file]

        def gray(f):
            return cv2.cvtColor(image(f), cv2.COLOR_BGR2GRAY)

        table = ds.telemetry() if ds.has("telemetry.npz") else None
        smooth = velocity_track_poses(frames, table) or smoothed_poses(frames, s.baseline_smoothing_s)
        candidates = []
        for i, fi in enumerate(usable):
            need = max(s.min_pair_baseline_m, 0.08 * float(fi.pose.up_m))
            mine = []
            for fj in frames:
                if fj.pose is None or fj.pose.enu_m is None or fj is fi:
                    continue
                base = float(np.linalg.norm(fj.pose.enu_m - fi.pose.enu_m))
                if need <= base <= 0.6 * float(fi.pose.up_m):
                    mine.append((abs(base - 0.25 * float(fi.pose.up_m)), fi, fj))
            # the partners whose baseline is nearest a quarter of the height (parallax enough, overlap kept)
            mine.sort(key=lambda c: (c[0], c[2].file))
            candidates += mine[:s.pair_partners]
        step = max(1, len(candidates) // s.max_pairs)
        out = []
        for _, fi, fj in sorted(candidates[::step], key=lambda c: c[1].file)[: s.max_pairs]:
            not_ground = masks[fi.file].copy()
            if site is not None:
                for other in site.buildings.values():
                    p = _footprint_px(other, fi.pose, K, (w, h))
                    if p is not None:
                        not_ground |= p
            got = pair_roof_distance(image(fi), gray(fj), picked[fi.file], not_ground, smooth.get(fi.file, fi.pose),
                                     smooth.get(fj.file, fj.pose), K, dist, relative_pose=s.relative_pose)
            if got is not None:
                out.append({"frame": fi.file, "with": fj.file, **{k: round(v, 4) if isinstance(v, float) else v
                                                                   for k, v in got.items()}})
        return out

    # -- outputs ---------------------------------------------------------------------------------

    @staticmethod
    def _figures(r: dict, f_px: float) -> dict[str, Figure]:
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
            "plan_irregular": Figure(sh.get("plan_irregular"), "", "IS 1893 Part 1: both projections > 15 %"),
        }

    @staticmethod
    def _wgs84_frame(ds, site):
        from uvrsab_gcs.geo import LocalFrame

        if site is not None:
            return site.frame
        fr = ds.read_json("poses.json").get("frame")
        return LocalFrame.from_dict(fr) if fr else None

    def _pictures(self, ds, frames, masks, results) -> list[str]:
        out = []
        main = next(iter(results.values()))
        f = next((x for x in frames if x.file == main["plan_frame"]), None)
        if f is not None and ds.has("frames"):
            img = ds.frame_image(f)
            mask = masks[f.file]
            overlay = img.copy()
            overlay[mask] = (0.55 * overlay[mask] + 0.45 * np.array([0, 0, 255])).astype(np.uint8)
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(overlay, contours, -1, (0, 255, 255), max(1, img.shape[1] // 500))
            from uvrsab_gcs.overlay_legend import tinted, with_legend

            overlay = with_legend(overlay, [(tinted((128, 128, 128), (0, 0, 255), 0.45), "roof mask measured"),
                                            ((0, 255, 255), "outline and holes")], outline=("outline and holes",))
            out.append(ds.write_picture(self.name, "roof_area_mask.jpg", overlay))
        plans = [(n, r) for n, r in results.items() if r.get("polygon_enu")]
        if plans:
            out.append(ds.write_picture(self.name, "roof_plan.png", _plan_picture(plans)))
        return out


def velocity_track_poses(frames, table, max_gap_s: float = 1.0) -> dict:
    """Frame file -> pose whose position is the log's GNSS velocity integrated to the frame's log
    time, anchored on the frames' mean logged position: a Doppler velocity integrated over a few
    seconds gives the baselines between frames to centimetres, where differenced GPS fixes are
    decimetres off. Empty when the log has no velocity or a gap over ``max_gap_s`` in it."""
    import dataclasses

    cols = ("vel_e_m_s", "vel_n_m_s", "vel_d_m_s")
    if table is None or len(table) < 2 or not all(table.has(c) for c in cols):
        return {}
    posed = [f for f in frames if f.pose is not None and f.pose.enu_m is not None and f.t_s is not None]
    if len(posed) < 2:
        return {}
    t_log = np.asarray(table.t_s, float)
    vel = np.column_stack([table["vel_e_m_s"], table["vel_n_m_s"], -np.asarray(table["vel_d_m_s"], float)])
    ok = np.isfinite(vel).all(axis=1) & np.isfinite(t_log)
    t_log, vel = t_log[ok], vel[ok]
    t = np.array([float(f.t_s) for f in posed])
    inside = (t_log >= t.min() - max_gap_s) & (t_log <= t.max() + max_gap_s)
    if inside.sum() < 2 or np.diff(t_log[inside]).max() > max_gap_s or t.min() < t_log[0] or t.max() > t_log[-1]:
        return {}
    steps = 0.5 * (vel[1:] + vel[:-1]) * np.diff(t_log)[:, None]
    track = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    at = np.column_stack([np.interp(t, t_log, track[:, k]) for k in range(3)])
    logged = np.array([f.pose.enu_m for f in posed])
    at += logged.mean(axis=0) - at.mean(axis=0)
    return {f.file: dataclasses.replace(f.pose, east_m=float(e), north_m=float(n), up_m=float(u))
            for f, (e, n, u) in zip(posed, at)}


def smoothed_poses(frames, window_s: float, min_frames: int = 5) -> dict:
    """Frame file -> pose with its position replaced by a quadratic fit in time over the frames
    within ``window_s`` either side (the GPS's white noise, a few decimetres per fix, is most of a
    short baseline's error; the flight path is smooth over seconds). Frames without a time or
    with too few neighbours keep their pose."""
    import dataclasses

    posed = [f for f in frames if f.pose is not None and f.pose.enu_m is not None and f.t_s is not None]
    if window_s <= 0 or len(posed) < min_frames:
        return {}
    t = np.array([float(f.t_s) for f in posed])
    P = np.array([f.pose.enu_m for f in posed])
    out = {}
    for k, f in enumerate(posed):
        near = np.abs(t - t[k]) <= window_s
        if near.sum() < min_frames:
            continue
        dt = t[near] - t[k]
        A = np.column_stack([np.ones(near.sum()), dt])
        coef, *_ = np.linalg.lstsq(A, P[near], rcond=None)
        e, n, u = coef[0]
        out[f.file] = dataclasses.replace(f.pose, east_m=float(e), north_m=float(n), up_m=float(u))
    return out


def _voted_outline(used: list[dict], picked: dict, frames, K, dist, z_roof_m: float, border_px: int) -> Polygon | None:
    """The roof outline (ENU) voted on the roof plane by the frames used (each holds the whole roof);
    None when the vote gives no single roof."""
    by_file = {f.file: f for f in frames}
    polys = [e["_polygon"] for e in used if e.get("_polygon") is not None and not e["_polygon"].is_empty]
    if not polys:
        return None
    x0, y0, x1, y1 = np.array([p.bounds for p in polys]).T
    pad = 0.1 * max(np.median(x1 - x0), np.median(y1 - y0))
    bounds = (float(x0.min() - pad), float(y0.min() - pad), float(x1.max() + pad), float(y1.max() + pad))
    gsd = min(e["gsd_m"] for e in used)
    cell = max(0.5 * gsd, max(bounds[2] - bounds[0], bounds[3] - bounds[1]) / 1500.0)
    views = [(undistort_mask(picked[e["frame"]], K, dist), pose_rotation(by_file[e["frame"]].pose),
              np.asarray(by_file[e["frame"]].pose.enu_m, float)) for e in used]
    frac, seen, G = fuse_roof_plane(views, K, z_roof_m, bounds, cell, border_px)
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


def _mosaic_roof(ds, b, s, label: str) -> dict | None:
    """The roof's area and plan from the stitch stage's fused roof mask on the mosaic (metres per
    pixel measured there against the GPS track); None when there is no mosaic or it has no scale.
    The footprint only picks which roof region is this building's."""
    if not (ds.has("stitch/roof_mask.png") and ds.has("stitch/mosaic.json")):
        return None
    info = ds.read_json("stitch/mosaic.json")
    mpp, A = info.get("m_per_px"), info.get("enu_from_canvas")
    if not mpp or A is None or not str(info.get("roof_source", "")).startswith("roof_mask stage"):
        return None  # only a roof measured in the frames counts, never the site outline drawn on the mosaic
    A = np.asarray(A, float)[:2]
    roof = ds.read_image("stitch/roof_mask.png", cv2.IMREAD_GRAYSCALE) > 127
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
    comp = labels == k
    if touches_border(comp, s.border_px):
        raise ValueError(f"{label}: the roof reaches the edge of the stitched mosaic (not all of it was flown over)")
    area = float(comp.sum()) * mpp * mpp
    outline = outline_px(comp)
    xy = np.asarray(outline.exterior.coords)
    enu = (A[:, :2] @ xy.T + A[:, 2:]).T
    poly_s = simplify_polygon(Polygon(enu), s.simplify_m)
    edge_m2 = 0.5 * outline.length * mpp * mpp  # half a pixel along the outline
    scale_rel = float(info.get("m_per_px_rel_uncertainty") or 0.01)  # assumed 1 % where stitch gives none
    assumed = [why for why, yes in (("the mosaic's scale is the altitude's GSD, not measured",
                                     not info.get("gsd_measured", True)),
                                    ("the mosaic's scale uncertainty is assumed 1 % (stitch does not give one)",
                                     not info.get("m_per_px_rel_uncertainty"))) if yes]
    unc = math.hypot(edge_m2, 2.0 * scale_rel * area)
    return {"area_m2": round(area, 3), "area_uncertainty_m2": round(unc, 3), "method": "mosaic",
            "frames_used": info.get("frames_used"),
            "plan_frame": None, "polygon_enu": [[round(x, 3), round(y, 3)] for x, y in poly_s.exterior.coords],
            "shape": plan_shape(poly_s), "m_per_px": mpp, "assumed": assumed}


def _flat(r: dict) -> dict:
    keys = ("area_m2", "area_uncertainty_m2", "method", "d_m", "frames_used", "polygon_enu", "polygon_wgs84",
            "shape", "per_frame", "roof_plane")
    return {k: r.get(k) for k in keys}


def _footprint_px(b, pose, K, size_px) -> np.ndarray | None:
    """The footprint at the site's roof height projected into the frame (pinhole). Map values (the
    footprint, ``height_m``): they only pick which mask component is this building's and which
    pixels are not ground; no reported figure comes from them, so rough is fine."""
    if pose is None or pose.enu_m is None:
        return None
    ring = np.asarray(b.footprint_enu.exterior.coords)[:, :2]
    uv, z = project_enu(K, pose_rotation(pose), pose.enu_m, np.column_stack([ring, np.full(len(ring), b.height_m)]))
    if np.any(z <= 0.5):
        return None
    w, h = size_px
    m = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m, [np.round(uv * 4).astype(np.int32)], 1, shift=2)
    return m.astype(bool) if m.any() else None


def _to_wgs84(poly: Polygon, frame) -> list[list[float]] | None:
    if frame is None:
        return None
    xy = np.asarray(poly.exterior.coords)
    lat, lon, _ = frame.to_wgs84(xy[:, 0], xy[:, 1], 0.0)
    return [[round(float(lo), 9), round(float(la), 9)] for lo, la in zip(np.atleast_1d(lon), np.atleast_1d(lat))]


def _read_ply_points(data: bytes) -> tuple[np.ndarray, np.ndarray | None]:
    """The cloud's points and each point's SfM model (None when the cloud does not say)."""
    try:
        v = read_ply_vertices(data)
    except ValueError:  # an unreadable cloud: the roof plane comes from parallax instead
        return np.zeros((0, 3)), None
    return ply_points(v), (v["model"].astype(int) if "model" in v else None)


def _plan_picture(plans: list[tuple[str, dict]], size_px: int = 700) -> np.ndarray:
    """The plan polygons (north up) with their edge lengths and areas."""
    polys = [(n, Polygon(r["polygon_enu"]), r) for n, r in plans]
    xs = [x for _, p, _ in polys for x in p.exterior.xy[0]]
    ys = [y for _, p, _ in polys for y in p.exterior.xy[1]]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 1e-6)
    k = (size_px - 120) / span
    img = np.full((size_px, size_px, 3), 255, np.uint8)

    def px(x, y):
        return int(60 + (x - min(xs)) * k), int(size_px - 60 - (y - min(ys)) * k)

    for name, p, r in polys:
        pts = np.array([px(x, y) for x, y in p.exterior.coords], np.int32)
        cv2.fillPoly(img, [pts], (225, 202, 158))
        cv2.polylines(img, [pts], True, (156, 81, 8), 2)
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
    cv2.arrowedLine(img, (size_px - 30, 60), (size_px - 30, 20), (0, 0, 0), 2, tipLength=0.3)
    cv2.putText(img, "N", (size_px - 36, 78), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img
