"""Roof layout and NSE occupancy: occupancy = area(NSE inside the roof) / area(roof), in percent.

Both areas are counted on the mosaic (``stitch``) and turned into square metres through its
metres per pixel (the GSD measured at the roof); the paper's released code divided object pixels
by roof pixels without intersecting them, here an object pixel outside the roof does not count.
Each connected NSE region is one object with its pixel box, its centre in site ENU metres (when
the mosaic is anchored on the telemetry) and its area. Writes ``roof_layout.json`` and
``figures/roof_layout_overlay.jpg``; the roof mask on the mosaic is ``stitch/roof_mask.png``
(the stitch stage fuses the roof_mask stage's masks, since it holds the frame warps). Without a
measured roof mask the stage records a failure saying what to run: the site outline (a rough map)
never stands in for the roof. When ``roof_area`` has run, its areas (``RoofAreas``, ``roof_area.json``:
``buildings[name].area_m2``) are set beside the mosaic's (``roof_area_stage_m2``, their sum).

Per roof (issue 25; ``roofs.py``): the roof mask split by building (the capture's site, else the
buildings stage's detected outlines, each footprint grown by its map error picking the mask's
components it overlaps most; without footprints or anchoring each component is ``roof1``,
``roof2``, ...), each roof's occupancy by the same formula (``occupancy``), its area and its
objects' ids, under ``roofs`` in ``roof_layout.json``; the figures ``NAME.occupancy_pct`` and
``NAME.occupancy_uncertainty_pct`` beside the overall ones (left out when one roof is the whole
roof mask: they would repeat them). The overall figures are as before.
"""

from __future__ import annotations

import cv2
import numpy as np

from uvrsab_gcs.artefacts.mosaic import Mosaic
from uvrsab_gcs.artefacts.nse_objects import NseObjects
from uvrsab_gcs.artefacts.occupancy import LayoutObject, Occupancy
from uvrsab_gcs.artefacts.detected_site import detected_site, is_detected
from uvrsab_gcs.artefacts.roof_areas import RoofAreas
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.image_masks import boundary_px, edge_sigma_px
from uvrsab_gcs.stages import Figure, NoSettings, Stage, StageOutput

from .roofs import roof_crop, split_roofs


def layout_objects(nse_in_roof: np.ndarray, m_per_px: float | None, enu_from_canvas, components=None) -> list[dict]:
    """The objects (``components``: ``object_components(nse_in_roof)`` where the caller has it)."""
    n, labels, stats, centroids = components or object_components(nse_in_roof)
    A = None if enu_from_canvas is None else np.asarray(enu_from_canvas, float)
    out = []
    for k in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[k])
        cx, cy = (float(v) for v in centroids[k])
        obj = {"id": k, "bbox_px": [x, y, w, h], "centre_px": [round(cx, 2), round(cy, 2)], "area_px": area,
               "area_m2": None if m_per_px is None else round(area * m_per_px * m_per_px, 4),
               "centre_enu": None}
        if A is not None:
            obj["centre_enu"] = [round(float(A[0, 0] * cx + A[0, 1] * cy + A[0, 2]), 3),
                                 round(float(A[1, 0] * cx + A[1, 1] * cy + A[1, 2]), 3)]
            obj["size_m"] = [round(w * m_per_px, 3), round(h * m_per_px, 3)]
        out.append(obj)
    return sorted(out, key=lambda o: -o["area_px"])


def object_components(nse_in_roof: np.ndarray):
    """The objects' labels: ``cv2.connectedComponentsWithStats`` of the NSE inside the roof (8-neighbour)."""
    return cv2.connectedComponentsWithStats(np.asarray(nse_in_roof, np.uint8), connectivity=8)


def outline_objects(inside: np.ndarray, roof: np.ndarray, band_px: int) -> np.ndarray:
    """The NSE pixels of the objects (connected regions of ``inside``) that come within ``band_px``
    of the roof's outline: an object cut by the outline may be one (an AC unit at the parapet), or
    the outline's own misfit (the stitched roof a little off the roof in the mosaic: a strip of
    facade, parapet shadow or ground that the detector takes for an object)."""
    if band_px <= 0 or not inside.any():
        return np.zeros(inside.shape, bool)
    k = 2 * int(band_px) + 1
    near_outside = cv2.dilate((~roof).astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    n, labels = cv2.connectedComponents(inside.astype(np.uint8), connectivity=8)
    hit = np.unique(labels[inside & near_outside])
    return np.isin(labels, hit[hit > 0]) & inside


def occupancy(roof: np.ndarray, nse: np.ndarray, m_per_px: float | None, nse_edge_sigma_px: float = 0.5,
              roof_edge_sigma_px: float = 0.5, outline_band_px: int = 0) -> dict:
    """Occupancy and the two areas, each with its 1-sigma uncertainty.

    The uncertainty is the masks' outline error: a region's area is uncertain by its edge's 1
    sigma (``*_edge_sigma_px``, see ``edge_sigma_px``; half a pixel at the least) times its
    boundary pixels (``nse_edge_px``, ``roof_edge_px``: the pixels with a 4-neighbour outside);
    taken as independent, occupancy o = N / R has sigma_o = sqrt((sigma_N / R)^2 + (o sigma_R / R)^2).
    It does not cover an object the detector missed or took wrongly (no truth to measure that on a
    user's roof); a small occupancy made of many small objects has a large share of boundary
    pixels, so its 1 sigma is large, as it should be. On the quick demo's A+B roof (classical
    detector, mosaic 3.7 cm/px, misfit 1.4 px): 2.75 % +- 0.6 % against a truth of 2.10 %.

    With ``outline_band_px`` the objects within that many pixels of the roof's outline (see
    ``outline_objects``: an object, or the outline's misfit?) count half, and half of their area
    joins the NSE area's 1 sigma (the truth anywhere from none to all of it lies within it)."""
    roof = np.asarray(roof, bool)
    inside = np.asarray(nse, bool) & roof
    at_outline = outline_objects(inside, roof, outline_band_px)
    roof_px, outline_px = int(roof.sum()), int(at_outline.sum())
    nse_px = int(inside.sum()) - outline_px // 2  # the objects at the outline count half
    nse_edge, roof_edge = boundary_px(inside), boundary_px(roof)
    sn, sr = nse_edge_sigma_px * nse_edge, roof_edge_sigma_px * roof_edge  # the areas' 1 sigma, px
    sn = float(np.hypot(sn, 0.5 * outline_px))
    a = None if m_per_px is None else m_per_px * m_per_px
    occ = sigma = None
    if roof_px:
        occ = 100.0 * nse_px / roof_px
        sigma = 100.0 * float(np.hypot(sn / roof_px, (nse_px / roof_px) * sr / roof_px))
    return {"roof_px": roof_px, "nse_px": nse_px, "nse_at_outline_px": outline_px,
            "nse_outside_roof_px": int((np.asarray(nse, bool) & ~roof).sum()),
            "nse_edge_px": nse_edge, "roof_edge_px": roof_edge,
            "nse_edge_sigma_px": round(float(nse_edge_sigma_px), 3),
            "roof_edge_sigma_px": round(float(roof_edge_sigma_px), 3),
            "occupancy_pct": occ, "occupancy_uncertainty_pct": sigma,
            "roof_area_m2": None if a is None else roof_px * a, "nse_area_m2": None if a is None else nse_px * a,
            "roof_area_uncertainty_m2": None if a is None else sr * a,
            "nse_area_uncertainty_m2": None if a is None else sn * a}


class RoofLayoutStage(Stage):
    name = "roof_layout"
    description = "roof layout: NSE objects with areas and positions, occupancy = NSE inside the roof / roof"
    version = "4"  # 3: objects at the roof's outline count half, the other half in the 1 sigma; 4: per roof
    reads = (Mosaic.IMAGE, Mosaic.FILE, NseObjects.MASK)
    # no measured roof mask: a recorded failure; nse.json: the objects' edge error
    optional_reads = (Mosaic.ROOF_MASK, RoofAreas.FILE, NseObjects.FILE, SiteDetected.FILE)
    writes = (Occupancy.FILE, "figures/roof_layout_overlay.jpg")
    modes = ("roof",)
    libraries = ("opencv-python-headless",)
    Settings = NoSettings

    def run(self, ctx) -> StageOutput:
        ds = ctx.dataset
        mosaic = Mosaic.load(ds)
        roof = mosaic.measured_roof(ds, self.name)
        nse = NseObjects.read_mask(ds)
        if roof.shape != nse.shape:
            raise ValueError(f"the NSE mask ({nse.shape[1]}x{nse.shape[0]}) and the roof mask "
                             f"({roof.shape[1]}x{roof.shape[0]}) differ in size: re-run nse after stitch")
        nse_sigma = NseObjects.load(ds).edge_sigma_px if NseObjects.exists(ds) else None
        roof_area = RoofAreas.load(ds) if RoofAreas.exists(ds) else None
        record, notes = layout_record(mosaic, roof, nse, nse_sigma, roof_area, site=ds.site() or detected_site(ds))
        record.save(ds, by=self.name)
        picture = ds.write_picture(self.name, "roof_layout_overlay.jpg",
                                   overlay_picture(Mosaic.read_image(ds), roof, nse, record.objects))
        return StageOutput(figures=layout_figures(record, mosaic), pictures=[picture], notes=notes)


def outline_band(roof_edge_sigma_px: float) -> int:
    """How near the roof's outline an object is at it: twice the outline's 1 sigma, 2 px at least."""
    return max(2, int(np.ceil(2.0 * roof_edge_sigma_px)))


def layout_record(mosaic: Mosaic, roof: np.ndarray, nse: np.ndarray, nse_edge_sigma_px: float | None,
                  roof_area: RoofAreas | None, site=None) -> tuple[Occupancy, list[str]]:
    """The occupancy and the objects of the NSE mask inside the roof on ``mosaic``, per roof too,
    and the notes; ``nse_edge_sigma_px``: the nse stage's edge error (None: the mosaic's own),
    ``roof_area``: the roof_area stage's areas (None: not run), ``site``: the footprints that
    name the roofs (``uvrsab_gcs.site.Site`` in poses.json's ENU frame; None: by component)."""
    mpp, rmse = mosaic.m_per_px, mosaic.rmse_px
    roof_sigma = edge_sigma_px(rmse)
    nse_sigma = nse_edge_sigma_px if isinstance(nse_edge_sigma_px, (int, float)) else edge_sigma_px(rmse)
    occ = occupancy(roof, nse, mpp, nse_sigma, roof_sigma, outline_band_px=outline_band(roof_sigma))
    components = object_components(nse & roof)
    objects = [LayoutObject(**o) for o in layout_objects(nse & roof, mpp, mosaic.enu_from_canvas, components)]
    roofs, notes = per_roof(mosaic, roof, nse, (nse_sigma, roof_sigma), site, components[1])
    if occ["nse_at_outline_px"]:
        notes.append(f"{occ['nse_at_outline_px']} NSE px lie in objects at the roof's outline (within "
                     f"{outline_band(roof_sigma)} px): counted half, the other half in the 1 sigma")
    if not mosaic.anchored:
        notes.append("the mosaic is not anchored on the telemetry: areas in pixels only, no ENU positions")
    if len(mosaic.mosaics) > 1:
        notes.append(f"the chain broke into {len(mosaic.mosaics)} mosaics: occupancy of the largest "
                     f"({mosaic.frames_used} of {mosaic.frames_total} frames)")
    other, per_building = None, None
    if roof_area is not None:
        other, per_building, missing = roof_area_stage_areas(roof_area)
        if other is not None and occ["roof_area_m2"]:
            notes.append(f"roof area on the mosaic {occ['roof_area_m2']:.1f} m2, roof_area stage {other:.1f} m2"
                         + (f" (no area there for {', '.join(missing)})" if missing else ""))
    record = Occupancy(
        occupancy_pct=occ["occupancy_pct"], occupancy_uncertainty_pct=occ["occupancy_uncertainty_pct"],
        nse_edge_sigma_px=occ["nse_edge_sigma_px"], roof_edge_sigma_px=occ["roof_edge_sigma_px"],
        roof_area_m2=occ["roof_area_m2"], nse_area_m2=occ["nse_area_m2"], roof_px=occ["roof_px"],
        nse_px=occ["nse_px"], nse_outside_roof_px=occ["nse_outside_roof_px"], m_per_px=mpp,
        anchored=bool(mosaic.anchored), roof_source=mosaic.roof_source, frames_used=mosaic.frames_used,
        mosaic_rmse_px=mosaic.rmse_px, objects=objects, roof_area_stage_m2=other,
        roof_area_stage_buildings_m2=per_building, roofs=roofs)
    return record, notes


def per_roof(mosaic: Mosaic, roof: np.ndarray, nse: np.ndarray, sigmas_px: tuple[float, float], site,
             object_labels: np.ndarray) -> tuple[dict[str, dict], list[str]]:
    """Each roof's occupancy (``occupancy``, the overall's edge errors ``sigmas_px``: NSE, roof) on a
    crop around it, its area and its objects (their ids in ``object_labels``); and the notes."""
    anchored = bool(mosaic.anchored) and mosaic.enu_from_canvas is not None
    notes = []
    if site is not None and site.buildings and not anchored:
        notes.append("the mosaic is not anchored on the telemetry: its footprints cannot be placed on it, the roofs "
                     "are the roof mask's components (roof1, roof2, ...)")
    footprint = "detected" if is_detected(site) else "site"
    labels, boxes, parts, split_notes = split_roofs(roof, site, mosaic.enu_from_canvas if anchored else None,
                                                    footprint)
    band = outline_band(sigmas_px[1])
    out = {}
    for part in parts:
        rows, cols = roof_crop(boxes, part, roof.shape, band + 2)
        mine = np.isin(labels[rows, cols], part.components)
        occ = occupancy(mine, nse[rows, cols], mosaic.m_per_px, *sigmas_px, outline_band_px=band)
        ids = np.unique(object_labels[rows, cols][mine])
        out[part.name] = roof_entry(occ, part, [int(i) for i in ids if i > 0], mine, (cols.start, rows.start),
                                    mosaic.enu_from_canvas if anchored else None)
    return out, notes + split_notes


def roof_entry(occ: dict, part, object_ids: list[int], mine: np.ndarray, offset_px: tuple[int, int],
               enu_from_canvas) -> dict:
    """One roof's record in ``roofs``: its occupancy and areas (``occupancy``'s), where it is, its objects."""
    ys, xs = np.nonzero(mine)
    x0, y0 = offset_px
    cx, cy = float(xs.mean()) + x0, float(ys.mean()) + y0
    centre = None
    if enu_from_canvas is not None:
        A = np.asarray(enu_from_canvas, float)
        centre = [round(float(A[0, 0] * cx + A[0, 1] * cy + A[0, 2]), 3),
                  round(float(A[1, 0] * cx + A[1, 1] * cy + A[1, 2]), 3)]
    keys = ("occupancy_pct", "occupancy_uncertainty_pct", "roof_area_m2", "roof_area_uncertainty_m2", "nse_area_m2",
            "nse_area_uncertainty_m2", "roof_px", "nse_px", "nse_at_outline_px")
    return {**{k: occ[k] for k in keys}, "footprint": part.footprint, "components": len(part.components),
            "bbox_px": [int(xs.min()) + x0, int(ys.min()) + y0, int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1],
            "centre_px": [round(cx, 2), round(cy, 2)], "centre_enu": centre, "objects": object_ids}


def layout_figures(record: Occupancy, mosaic: Mosaic) -> dict[str, Figure]:
    return {**overall_figures(record, mosaic), **roof_figures(record)}


def roof_figures(record: Occupancy) -> dict[str, Figure]:
    """``NAME.occupancy_pct`` and ``NAME.occupancy_uncertainty_pct`` per roof; none when one roof
    is the whole roof mask (the overall figures are its)."""
    roofs = record.roofs or {}
    if len(roofs) == 1 and next(iter(roofs.values()))["roof_px"] == record.roof_px:
        return {}
    r = lambda v, d: None if v is None else round(v, d)  # noqa: E731
    out = {}
    for name, e in roofs.items():
        whose = {"site": f"building {name}'s roof (its footprint's roof mask components)",
                 "detected": f"detected building {name}'s roof (its outline's roof mask components)"}.get(
            e.get("footprint"), f"{name} (a connected roof on the mosaic)")
        out[f"{name}.occupancy_pct"] = Figure(r(e["occupancy_pct"], 3), "%", f"NSE area inside {whose} over its area")
        out[f"{name}.occupancy_uncertainty_pct"] = Figure(r(e["occupancy_uncertainty_pct"], 3), "%",
                                                          f"1 sigma of {name}'s occupancy (as the overall one's)")
    return out


def overall_figures(record: Occupancy, mosaic: Mosaic) -> dict[str, Figure]:
    r = lambda v, d: None if v is None else round(v, d)  # noqa: E731
    return {
        "occupancy_pct": Figure(r(record.occupancy_pct, 3), "%", "NSE area inside the roof over the roof area"),
        "occupancy_uncertainty_pct": Figure(r(record.occupancy_uncertainty_pct, 3), "%",
                                            "1 sigma: the NSE and roof outlines' edge error (half a pixel, "
                                            "the mosaic's misfit, the detector's closing) along their length, and "
                                            "half the objects at the roof's outline (counted half)"),
        "roof_area_m2": Figure(r(record.roof_area_m2, 2), "m2", "roof area on the mosaic (the roof_mask stage's "
                               "masks fused, through the mosaic's GSD)", **mosaic.area_provenance()),
        "nse_area_m2": Figure(r(record.nse_area_m2, 3), "m2", "NSE area inside the roof", **mosaic.area_provenance()),
        "objects": Figure(len(record.objects), "objects", "connected NSE regions on the roof"),
        "frames_used": Figure(mosaic.frames_used, "frames", "frames in the mosaic"),
        "mosaic_rmse_px": Figure(mosaic.rmse_px, "px", "RMS disagreement of matched points in the mosaic"),
        "anchored": Figure("yes" if mosaic.anchored else "no", "", "mosaic placed on the GPS track and yaw"),
    }


def roof_area_stage_areas(ra: RoofAreas) -> tuple[float | None, dict | None, list[str]]:
    """The roof_area stage's areas: their sum over the buildings with an area (m2), the area per
    building, and the buildings without one. (None, None, [...]) when it holds no area."""
    per = ra.areas_m2()
    return (sum(per.values()) if per else None), (per or None), ra.without_area()


def overlay_picture(mosaic: np.ndarray, roof: np.ndarray, nse: np.ndarray, objects: list) -> np.ndarray:
    from uvrsab_gcs.overlay_legend import tinted, with_legend

    out = mosaic.copy()
    tint = roof & ~nse
    out[tint] = (0.75 * out[tint] + 0.25 * np.array([0, 200, 0])).astype(np.uint8)
    inside = nse & roof
    out[inside] = (0.4 * out[inside] + 0.6 * np.array([0, 0, 255])).astype(np.uint8)
    t = max(2, out.shape[1] // 700)
    for o in objects:
        x, y, w, h = o.bbox_px if isinstance(o, LayoutObject) else o["bbox_px"]
        cv2.rectangle(out, (x, y), (x + w, y + h), (0, 255, 255), t)
    side = max(out.shape[:2])
    if side > 2000:
        out = cv2.resize(out, None, fx=2000 / side, fy=2000 / side, interpolation=cv2.INTER_AREA)
    return with_legend(out, [(tinted((128, 128, 128), (0, 200, 0), 0.25), "roof (measured roof mask)"),
                             (tinted((128, 128, 128), (0, 0, 255), 0.6), "rooftop objects (NSE) on the roof"),
                             ((0, 255, 255), "object boxes")], outline=("object boxes",))
