"""Buildings found by their height: from a nadir survey's sfm cloud (ENU metres) a height grid, a
ground model (progressive morphological filter, see ``grid``), the height above the ground, and
the buildings in it: connected regions at least ``min_height_m`` high and ``min_area_m2`` in plan
whose points lie on roof-like planes and are not green (trees: green and rough; see ``regions``).

Written as ``site_detected.geojson`` (``uvrsab_gcs.artefacts.site_detected``): a site file with the
measured outlines and heights (1 sigma) that ``uvrsab site`` shows and ``uvrsab plan --site`` plans
on. With a site file in the dataset its footprints pick and name the buildings; the outline and the
height written are still the detected ones (a site's footprints are a rough map).

Without a cloud (sfm not run, or it placed no points) the stage fails and says to run sfm; it writes
nothing then.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.artefacts.reconstruction import SfmScale
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.stages import MeasurementUnavailable, Stage, StageOutput

from .grid import ground_model, height_grid
from .measure import measure_region
from .outputs import features, name_buildings, region_summary, stage_figures
from .regions import green_cells, standing_regions

MIN_CLOUD_POINTS = 200
THIN_POINTS_PER_M2 = 1.0


@dataclass
class BuildingsSettings:
    cell_m: float = setting(0.5, "height grid cell", "m", minimum=0.02, maximum=5.0)
    min_height_m: float = setting(2.5, "least height above the ground of a building", "m", minimum=0.5, maximum=50.0)
    min_area_m2: float = setting(20.0, "least plan area of a building", "m²", minimum=1.0, maximum=1e6)
    eaves_height_m: float = setting(1.0, "a building grows from its cells at least min_height_m high into cells "
                                    "at least this high (a low pitched roof's eaves)", "m", minimum=0.1, maximum=50.0)
    eaves_m: float = setting(3.0, "how far a building grows into its eaves (0: not)", "m", minimum=0.0, maximum=20.0)
    max_building_m: float = setting(40.0, "widest building: the ground filter's largest window", "m",
                                    minimum=2.0, maximum=500.0)
    terrain_slope: float = setting(0.15, "steepest terrain the ground filter keeps (rise over run)", "ratio",
                                   minimum=0.0, maximum=2.0)
    ground_tolerance_m: float = setting(0.4, "ground filter: rise above the opening still taken as ground", "m",
                                        minimum=0.01, maximum=10.0)
    ground_smooth_m: float = setting(3.0, "ground model smoothing (Gaussian sigma)", "m", minimum=0.1, maximum=100.0)
    close_m: float = setting(1.0, "gaps without points inside a roof closed up to this", "m", minimum=0.0,
                             maximum=10.0)
    plane_tolerance_m: float = setting(0.2, "roof plane fit: distance of an inlier", "m", minimum=0.01, maximum=5.0)
    max_roof_tilt_deg: float = setting(55.0, "steepest roof plane", "°", minimum=0.0, maximum=89.0)
    min_planar_share: float = setting(0.7, "share of a building's points on its roof planes", "fraction",
                                      minimum=0.0, maximum=1.0)
    max_vegetation_share: float = setting(0.35, "share of green points (ExGR) from which a region is a tree",
                                          "fraction", minimum=0.0, maximum=1.0)
    min_points: int = setting(30, "fewest cloud points on a region to judge it", "points", minimum=3, maximum=100000)
    simplify_m: float = setting(0.2, "outline simplification", "m", minimum=0.0, maximum=10.0)
    rectangle_min_iou: float = setting(0.8, "a rectangle replaces the raw outline where they overlap by this IoU "
                                       "or more (1: never)", "fraction", minimum=0.0, maximum=1.0)


class BuildingsStage(Stage):
    name = "buildings"
    description = "buildings found by their height above the ground (site_detected.geojson)"
    version = "1"
    reads = ("frames.json", "poses.json")
    optional_reads = (SfmCloud.FILE, SfmScale.FILE)
    writes = (SiteDetected.FILE,)
    modes = ("roof",)
    libraries = ("opencv-python-headless", "scipy", "shapely")
    Settings = BuildingsSettings

    def run(self, ctx) -> StageOutput:
        s: BuildingsSettings = ctx.settings
        ds = ctx.dataset
        points, rgb = _cloud(ds)
        grid = ground_model(height_grid(points, s.cell_m), s.max_building_m, s.terrain_slope, s.ground_tolerance_m,
                            s.ground_smooth_m)
        ctx.progress(0.4, "ground model")
        labels, n = standing_regions(grid, s.min_height_m, s.close_m, green_cells(grid, points, rgb, s.min_height_m),
                                     s.eaves_height_m, s.eaves_m)
        scale_pct = _scale_sigma_pct(ds)
        regions = [measure_region(grid, labels, k, points, rgb, s, scale_pct) for k in range(1, n + 1)]
        ctx.progress(0.9, "regions measured")
        site = ds.site()
        frame = _poses_frame(ds)  # the cloud's frame
        named, not_found, unpicked = name_buildings([r for r in regions if r.kind == "building"], site, frame)
        provenance = "simulated" if ds.capture.get("simulated") else "measured"
        SiteDetected(features=features(named, frame, provenance, site is not None), frame=frame.as_dict(),
                     rejected=[region_summary(r, grid) for r in regions if r.kind != "building"],
                     not_found=not_found, unpicked=[region_summary(r, grid) for r in unpicked],
                     ground={"sigma_m": round(grid.ground_sigma_m, 3), "cell_m": s.cell_m,
                             "ground_cells": int(grid.ground_cells.sum())}).save(ds, by=self.name)
        notes = [f"{k}: not found ({why})" for k, why in not_found.items()] + _thin_cloud_note(grid, ds)
        return StageOutput(figures=stage_figures(named, regions, grid, len(points)), notes=notes)


def _cloud(ds) -> tuple[np.ndarray, np.ndarray]:
    """The sfm cloud's points (ENU) and colours (0-255), far strays left out; the reason and what
    to run when there is none."""
    fix = f"run sfm first: uvrsab analyze {ds.root} --stage sfm --stage buildings"
    if not SfmCloud.exists(ds):
        raise MeasurementUnavailable("no heights: the survey has no sfm cloud (sfm/points.ply), and the buildings "
                                     "are found by their height above the ground", fix)
    cloud = SfmCloud.load(ds)
    p = np.asarray(cloud.points, float)
    ok = np.all(np.isfinite(p), axis=1)
    if ok.sum() >= MIN_CLOUD_POINTS:
        lo, hi = np.percentile(p[ok], 0.5, axis=0), np.percentile(p[ok], 99.5, axis=0)
        pad = np.array([10.0, 10.0, 20.0])
        ok &= np.all((p >= lo - pad) & (p <= hi + pad), axis=1)
    if ok.sum() < MIN_CLOUD_POINTS:
        raise MeasurementUnavailable(f"no heights: the sfm cloud holds {int(ok.sum())} usable points, fewer than "
                                     f"{MIN_CLOUD_POINTS} (the reconstruction placed too few frames)",
                                     fix + " (with more overlap, or sfm.densify=always)")
    return p[ok], np.asarray(cloud.rgb)[ok]


def _thin_cloud_note(grid, ds) -> list[str]:
    """A note when the cloud holds under ``THIN_POINTS_PER_M2`` over its extent: the outlines
    follow the points, and a sparse cloud leaves roof edges and textureless roofs out."""
    density = float(grid.count.sum()) / (grid.count.size * grid.cell_m ** 2)  # over the cloud's extent
    if density >= THIN_POINTS_PER_M2:
        return []
    return [f"the sfm cloud is thin ({density:.1f} points/m2 over its extent): outlines and small buildings "
            f"suffer; run sfm densified: uvrsab analyze {ds.root} --stage sfm --stage buildings "
            "--set sfm.densify=always"]


def _scale_sigma_pct(ds) -> float:
    if not SfmScale.exists(ds):
        return 0.0
    v = SfmScale.load(ds).scale_uncertainty_pct
    return float(v) if v is not None else 0.0


def _poses_frame(ds) -> LocalFrame:
    fr = ds.read_json("poses.json").get("frame")
    if not fr:
        raise MeasurementUnavailable("poses.json has no local frame: the outlines cannot be placed in WGS84",
                                     f"ingest the survey again with its flight log: uvrsab ingest ... {ds.root}")
    return LocalFrame.from_dict(fr)
