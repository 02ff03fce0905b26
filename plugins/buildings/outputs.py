"""The detected buildings as a site: named (by the site file's footprints where one is given),
written as GeoJSON features in WGS84, and the stage's figures."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon

from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.stages import Figure

from .regions import Region


def site_footprints_enu(site, frame: LocalFrame) -> dict[str, Polygon]:
    """The site's footprints in ``frame`` (the cloud's: the dataset's poses.json frame, which
    ingest takes from the site; another frame goes through WGS84)."""
    if site.frame == frame:
        return {n: b.footprint_enu for n, b in site.buildings.items()}
    out = {}
    for n, b in site.buildings.items():
        ring = np.asarray(b.footprint_enu.exterior.coords)
        lat, lon, _ = site.frame.to_wgs84(ring[:, 0], ring[:, 1], 0.0)
        e, nn, _ = frame.to_enu(lat, lon, 0.0)
        out[n] = Polygon(np.column_stack([e, nn]))
    return out


def name_buildings(buildings: list[Region], site, frame: LocalFrame) -> tuple[dict[str, Region], dict[str, str],
                                                                            list[Region]]:
    """(name -> region, site buildings not found -> why, detections under no site footprint).
    Without a site the buildings are named ``D01``, ``D02`` ... west to east, north to south; with
    one, each site footprint picks the detection it overlaps most (at least a third of the smaller
    of the two) and names it; the footprint's geometry plays no other part."""
    if site is None:
        order = sorted(buildings, key=lambda r: (-round(r.outline_enu.centroid.y / 5.0), r.outline_enu.centroid.x))
        return {f"D{k + 1:02d}": r for k, r in enumerate(order)}, {}, []
    named: dict[str, Region] = {}
    not_found: dict[str, str] = {}
    free = list(buildings)
    for name, fp in site_footprints_enu(site, frame).items():
        scores = [(r.outline_enu.intersection(fp).area / max(min(r.outline_enu.area, fp.area), 1e-9), k)
                  for k, r in enumerate(free)]
        best = max(scores, default=(0.0, -1))
        if best[0] < 1.0 / 3.0:
            not_found[name] = ("no building detected under its footprint (nothing at least the minimum height "
                               "and area with roof planes there)")
            continue
        named[name] = free.pop(best[1])
    return named, not_found, free


def features(named: dict[str, Region], frame: LocalFrame, provenance: str, site_given: bool) -> list[dict]:
    """One GeoJSON Polygon feature per building (see ``uvrsab_gcs.artefacts.site_detected``)."""
    out = []
    for name, r in named.items():
        ring = np.asarray(r.outline_enu.exterior.coords)
        lat, lon, _ = frame.to_wgs84(ring[:, 0], ring[:, 1], 0.0)
        coords = [[round(float(a), 9), round(float(b), 9)] for a, b in zip(lon, lat)]
        props = {"name": name, "height_m": round(float(r.height_m), 3),
                 "height_sigma_m": round(float(r.height_sigma_m), 3), "roof": r.roof,
                 "ground_alt_m": round(frame.alt0_m + r.ground_up_m, 3), "area_m2": round(float(r.outline_enu.area), 2),
                 "provenance": provenance, "site_name": name if site_given else None, "roof_planes": r.planes,
                 "vegetation_share": round(r.vegetation_share, 3), "planar_share": round(r.planar_share, 3),
                 "points": r.points, "outline": r.outline_kind, "why": r.why}
        out.append({"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [coords]}})
    return out


def region_summary(r: Region, grid) -> dict:
    """A rejected or unpicked region in a line: kind, why, area, centre (ENU), height."""
    rows, cols = np.nonzero(r.cells)
    c = grid.cell_centres_m(np.array([rows.mean()]), np.array([cols.mean()]))[0]
    return {"kind": r.kind, "why": r.why, "area_m2": round(r.area_m2, 1),
            "centre_enu_m": [round(float(c[0]), 2), round(float(c[1]), 2)],
            "height_m": None if r.height_m is None else round(float(r.height_m), 2)}


def stage_figures(named: dict[str, Region], regions: list[Region], grid, points: int) -> dict[str, Figure]:
    kinds = [r.kind for r in regions]
    figs = {
        "buildings_detected": Figure(len(named), "buildings", "buildings found by their height above the ground"),
        "regions_above_ground": Figure(len(regions), "regions", "connected regions at least the minimum height"),
        "trees_rejected": Figure(kinds.count("tree"), "regions", "regions told trees by their green points"),
        "rough_rejected": Figure(kinds.count("rough"), "regions", "regions without roof planes (or too few points)"),
        "ground_sigma_m": Figure(round(grid.ground_sigma_m, 3), "m", "spread of the ground cells about the ground "
                                 "model (1.4826 MAD)"),
        "cloud_points": Figure(points, "points", "sfm cloud points used"),
    }
    for name, r in named.items():
        figs[f"{name}.height_m"] = Figure(round(float(r.height_m), 2), "m", f"{name}: roof top above the ground",
                                          source=f"sfm cloud, roof planes; 1 sigma {r.height_sigma_m:.2f} m")
        figs[f"{name}.area_m2"] = Figure(round(float(r.outline_enu.area), 1), "m2", f"{name}: detected outline's "
                                         "plan area", source="height-above-ground grid")
    return figs
