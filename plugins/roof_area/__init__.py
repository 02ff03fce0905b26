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

Beside the area, each frame's own area where it holds the roof whole (``area_per_frame``), their
spread (``area_cv_pct``, null with ``area_cv_why`` under 3 frames or for a roof fused from pieces)
and the frames more than max(2 %, 3 robust sigma) off their median (``frames_disagreeing``, named
in a note): see ``repeatability``.

The plan polygon is the back-projected outline of the frame whose area is nearest the median,
simplified, in ENU and WGS84 (``roof_plan.geojson``), with its shape class, rectangularity and
re-entrant projections (see ``shape``).

When no frame holds the whole roof (a survey below the height that would), the frames' roof masks
are fused on the building's measured roof plane with their poses (method ``fused``, see ``fuse``);
the stitched mosaic's roof (method ``mosaic``) only without a site, whose buildings tell the
frames' roofs apart.
"""

from __future__ import annotations

import numpy as np

from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.artefacts.detected_site import detected_note, detected_site, is_detected
from uvrsab_gcs.artefacts.mosaic import Mosaic
from uvrsab_gcs.artefacts.point_cloud import SfmCloud as SfmPoints
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale
from uvrsab_gcs.artefacts.roof_areas import RoofAreas, RoofPlan
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.stages import Stage, StageOutput

from .baselines import baseline_poses
from .building import measure_buildings
from .context import MosaicRoof, RoofContext, SfmCloud
from .outputs import all_figures, mask_overlay, plan_features, plan_picture
from .settings import RoofAreaSettings

__all__ = ["RoofAreaSettings", "RoofAreaStage", "read_context"]

MASK_STAGE = "roof_mask"


class RoofAreaStage(Stage):
    name = "roof_area"
    description = "roof area (C (D/f)^2 and perspective back-projection), plan polygon and shape class"
    # 11: a leaning plane (a facade beyond the roof in an oblique frame) is never the parallax
    # pairs' or the height check's ground;
    # 10: each roof's area from every frame that holds it whole and their spread (area_cv_pct);
    # 9: sfm camera centres with the log attitude; the area fused on the roof plane; 1 sigma of every source
    version = "11"
    reads = ("masks/roof_mask", "frames.json", "poses.json", "camera.json")
    # site_detected.geojson: the buildings stage's outlines stand in for the site of a capture that has none
    optional_reads = (SfmPoints.FILE, SfmCameras.FILE, CameraRefined.FILE, "frames", Mosaic.ROOF_MASK, Mosaic.FILE,
                      SiteDetected.FILE)
    writes = (RoofAreas.FILE, RoofPlan.FILE)
    modes = ("roof",)
    libraries = ("opencv-python-headless", "shapely")
    Settings = RoofAreaSettings

    def run(self, ctx) -> StageOutput:
        s: RoofAreaSettings = ctx.settings
        if s.method not in ("auto", "formula", "perspective"):
            raise UserError(f"roof_area.method must be auto, formula or perspective, not {s.method!r}")
        ds = ctx.dataset
        base, targets = read_context(ds, s)
        results, without, skipped = measure_buildings(base, targets)
        features = plan_features(results, _wgs84_frame(ds, base.site))
        RoofAreas.of(results, without).save(ds, by=self.name)
        RoofPlan(features=features).save(ds, by=self.name)
        notes = ([detected_note(base.site)] if is_detected(base.site) else []) + \
            [n for r in results.values() for n in r.get("notes", [])] + skipped
        return StageOutput(figures=all_figures(results, base.f_px), pictures=self._pictures(ds, base, results),
                           notes=notes)

    def _pictures(self, ds, base: RoofContext, results: dict) -> list[str]:
        out = []
        main = next(iter(results.values()))
        f = next((x for x in base.frames if x.file == main["plan_frame"]), None)
        if f is not None and base.image is not None:
            out.append(ds.write_picture(self.name, "roof_area_mask.jpg", mask_overlay(base.image(f), base.masks[f.file])))
        plans = [(n, r) for n, r in results.items() if r.get("polygon_enu")]
        if plans:
            out.append(ds.write_picture(self.name, "roof_plan.png", plan_picture(plans)))
        return out


# -- the stage's inputs, read once ---------------------------------------------------------------


def read_context(ds, s: RoofAreaSettings) -> tuple[RoofContext, list]:
    """What the buildings' measurement needs from the dataset, and the buildings to measure (the
    capture's, else ``[None]``: the roof in the frames)."""
    frames = [f for f in ds.frames() if ds.has_mask(MASK_STAGE, f)]
    if not frames:
        raise ValueError("no roof masks in the dataset (run the roof_mask stage)")
    cam, K, size = ds.camera()  # the sfm stage's refined camera where it made one
    dist = cam.distortion  # the frames' own (zeros when ingest undistorted them)
    site = ds.site() or detected_site(ds)  # no site: the buildings stage's detected outlines, if it ran
    names = list(ds.capture.get("buildings") or (site.buildings if is_detected(site) else []))
    targets = [site.buildings[n] for n in names if site and n in site.buildings] or [None]
    if all(f.pose is None or f.pose.enu_m is None or f.pose.up_m is None for f in frames):
        raise UserError("no altitude: the frames have no synced position (the log lacks position or "
                        "altitude; re-ingest with a log that has them)", ds.root)
    masks = {f.file: ds.read_mask(MASK_STAGE, f) for f in frames}
    table = ds.telemetry() if ds.has("telemetry.npz") else None
    sfm = _read_sfm(ds) if s.use_sfm else None
    base = RoofContext(K=K, dist=dist, size=size, settings=s, frames=frames, masks=masks, site=site,
                       image=ds.frame_image if ds.has("frames") else None,
                       baseline_poses=baseline_poses(frames, table, s.baseline_smoothing_s),
                       sfm=sfm, sfm_ran=SfmPoints.exists(ds),
                       mosaic=_read_mosaic(ds) if targets == [None] else None, dataset_root=str(ds.root),
                       sfm_centres=_sfm_centres(sfm) if s.sfm_centres else {},
                       scale_sigma_pct=_scale_sigma_pct(ds, sfm),
                       focal_sigma_pct=_focal_sigma_pct(ds, K))
    return base, targets


def _sfm_centres(sfm: SfmCloud | None) -> dict:
    """Frame file -> the sfm stage's camera centre (ENU) of its inlier registered cameras."""
    if sfm is None:
        return {}
    return {c["file"]: np.array([c["east_m"], c["north_m"], c["up_m"]], float) for c in sfm.cameras
            if c.get("file") and c.get("inlier", True) is not False}


def _scale_sigma_pct(ds, sfm: SfmCloud | None) -> dict:
    """Frame file -> the 1 sigma (%) of the metric scale of the sfm model that placed it: the
    model's own, without the focal length's part where sfm/scale.json splits it out (the centres'
    spacing does not hang on the focal length; the stage counts that apart), else the worst model's."""
    if sfm is None or not SfmScale.exists(ds):
        return {}
    sc = SfmScale.load(ds)
    per_model = {}
    for rec in sc.models or []:
        v = rec.get("scale_uncertainty_without_focal_pct", rec.get("scale_uncertainty_pct"))
        if v is not None and np.isfinite(v):
            per_model[rec.get("model")] = float(v)
    worst = sc.scale_uncertainty_pct
    out = {}
    for c in sfm.cameras:
        v = per_model.get(c.get("model", 0), worst)
        if c.get("file") and v is not None and np.isfinite(v):
            out[c["file"]] = float(v)
    return out


def _focal_sigma_pct(ds, K) -> float | None:
    """The focal length's 1 sigma (%) from the sfm stage's camera_refined.json (a calibrated camera:
    0), None without one."""
    if not CameraRefined.exists(ds):
        return None
    cam = CameraRefined.load(ds)
    if cam.intrinsics_source == "calibrated":
        return 0.0
    return cam.focal_sigma_pct


def _read_sfm(ds) -> SfmCloud | None:
    """The sfm stage's cloud and cameras, when it wrote both (an old or unreadable one is an
    ``ArtefactError`` saying to run sfm again)."""
    if not (SfmPoints.exists(ds) and SfmCameras.exists(ds)):
        return None
    cloud = SfmPoints.load(ds)
    return SfmCloud(cloud.points, cloud.model, SfmCameras.load(ds).records())


def _read_mosaic(ds) -> MosaicRoof | None:
    """The stitch stage's mosaic and its roof mask, when it wrote both (an old mosaic file is an
    ``ArtefactError`` saying to run stitch again)."""
    if not (ds.has(Mosaic.ROOF_MASK) and Mosaic.exists(ds)):
        return None
    import cv2

    return MosaicRoof(Mosaic.load(ds).to_json(), ds.read_image(Mosaic.ROOF_MASK, cv2.IMREAD_GRAYSCALE) > 127)


def _wgs84_frame(ds, site):
    from uvrsab_gcs.geo import LocalFrame

    if site is not None:
        return site.frame
    fr = ds.read_json("poses.json").get("frame")
    return LocalFrame.from_dict(fr) if fr else None
