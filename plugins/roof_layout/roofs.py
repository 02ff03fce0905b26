"""The mosaic's roof split into roofs, one per building (issue 25: the occupancy per roof).

The roof mask on the mosaic (``stitch/roof_mask.png``) holds every roof the flight saw. Its
connected components (8-neighbour) are given to buildings: with footprints (the capture's site,
else the buildings stage's detected outlines, both in poses.json's ENU frame) and a mosaic anchored
on the telemetry, each footprint, grown by ``FOOTPRINT_MARGIN_M`` (a map is rough), is drawn on the
canvas through the inverse of the mosaic's ``enu_from_canvas`` and each component goes to the
footprint that overlaps most of it (a component no grown footprint touches is in no roof, and a
note says so). Without footprints or anchoring each component of at least ``MIN_ROOF_SHARE`` of
the roof mask is a roof of its own (``roof1``, ``roof2``, ... largest first). A roof is measured on
a crop around its components (padded, so the crop's edge is never the roof's outline unless the
mosaic's edge is): the same numbers as on the whole mosaic.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FOOTPRINT_MARGIN_M = 1.5  # a footprint's map error: grown this much before it picks its roof's components
MIN_ROOF_SHARE = 0.01  # without footprints: a component under this share of the roof mask is no roof of its own


@dataclass
class RoofPart:
    """One roof: the components of the roof mask that are its roof (label ids of ``labels``)."""
    name: str
    components: list[int]
    footprint: str | None  # "site", "detected" (the buildings stage's outlines), None: a component alone


def roof_components(roof: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The roof mask's component labels (0: not roof), each label's pixel count and box (x, y, w, h)."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats(np.asarray(roof, np.uint8), connectivity=8)
    return labels, stats[:, cv2.CC_STAT_AREA].astype(np.int64), stats[:, :4].astype(np.int64)


def footprint_rings_px(site, enu_from_canvas, margin_m: float = FOOTPRINT_MARGIN_M) -> dict[str, list[np.ndarray]]:
    """Each building's footprint grown by ``margin_m`` as canvas-pixel rings (exteriors)."""
    canvas_from_enu = cv2.invertAffineTransform(np.asarray(enu_from_canvas, np.float64))
    out = {}
    for name, b in site.buildings.items():
        grown = b.footprint_enu.buffer(margin_m)
        polys = getattr(grown, "geoms", [grown])
        out[name] = [np.asarray(p.exterior.coords)[:, :2] @ canvas_from_enu[:, :2].T + canvas_from_enu[:, 2]
                     for p in polys if not p.is_empty]
    return out


def overlap_counts(labels: np.ndarray, n: int, rings_px: list[np.ndarray]) -> np.ndarray:
    """How many pixels of each label (0 .. n-1) lie inside the rings, drawn on their bounding box only."""
    h, w = labels.shape
    counts = np.zeros(n, np.int64)
    for ring in rings_px:
        x0, y0 = np.clip(np.floor(ring.min(0)).astype(int), 0, [w, h])
        x1, y1 = np.clip(np.ceil(ring.max(0)).astype(int) + 1, 0, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue  # off the canvas
        sub = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(sub, [np.round(ring - [x0, y0]).astype(np.int32)], 1)
        counts += np.bincount(labels[y0:y1, x0:x1][sub > 0], minlength=n)
    return counts


def roofs_by_footprint(labels: np.ndarray, areas: np.ndarray, rings: dict[str, list[np.ndarray]],
                       footprint: str) -> tuple[list[RoofPart], list[str]]:
    """Each component to the grown footprint that overlaps most of it; the roofs in the site's order, and notes."""
    names = list(rings)
    overlap = np.array([overlap_counts(labels, len(areas), rings[n]) for n in names]).reshape(len(names), len(areas))
    parts = {n: [] for n in names}
    orphans = []
    for k in range(1, len(areas)):
        if overlap[:, k].max(initial=0) > 0:
            parts[names[int(np.argmax(overlap[:, k]))]].append(k)
        else:
            orphans.append(k)
    notes = []
    if orphans:
        notes.append(f"{int(areas[orphans].sum())} roof px in {len(orphans)} components that no footprint (grown by "
                     f"{FOOTPRINT_MARGIN_M} m) touches: in the overall occupancy, in no building's")
    bare = [n for i, n in enumerate(names) if not parts[n] and overlap[i].sum() > 0]
    if bare:
        notes.append(f"no roof on the mosaic for {', '.join(bare)} (the grown footprint reaches the mosaic's canvas, "
                     f"but no roof mask component overlaps it most)")
    return [RoofPart(n, parts[n], footprint) for n in names if parts[n]], notes


def roofs_by_component(areas: np.ndarray) -> tuple[list[RoofPart], list[str]]:
    """Each component of at least ``MIN_ROOF_SHARE`` of the roof mask a roof (roof1 the largest), and notes."""
    order = sorted(range(1, len(areas)), key=lambda k: (-areas[k], k))
    big = [k for k in order if areas[k] >= MIN_ROOF_SHARE * areas[1:].sum()]
    small = [k for k in order if k not in big]
    notes = []
    if small:
        notes.append(f"{len(small)} roof mask components under {100 * MIN_ROOF_SHARE:g} % of the roof "
                     f"({int(areas[small].sum())} px) are no roof of their own: in the overall occupancy only")
    return [RoofPart(f"roof{i + 1}", [k], None) for i, k in enumerate(big)], notes


def split_roofs(roof: np.ndarray, site, enu_from_canvas, footprint: str | None) -> tuple[np.ndarray, np.ndarray,
                                                                                            list[RoofPart], list[str]]:
    """The roof mask's labels, its components' boxes and its roofs: by footprint where ``site`` and
    ``enu_from_canvas`` are given (``footprint``: what the footprints are), else by component; and the notes."""
    labels, areas, boxes = roof_components(roof)
    if site is not None and site.buildings and enu_from_canvas is not None:
        parts, notes = roofs_by_footprint(labels, areas, footprint_rings_px(site, enu_from_canvas), footprint)
    else:
        parts, notes = roofs_by_component(areas)
    return labels, boxes, parts, notes


def roof_crop(boxes: np.ndarray, part: RoofPart, shape: tuple[int, int], pad_px: int) -> tuple[slice, slice]:
    """The rows and columns around ``part``'s components (``boxes``: x, y, w, h per label), padded by
    ``pad_px`` within the mosaic of ``shape``."""
    b = boxes[part.components]
    x0, y0 = b[:, 0].min() - pad_px, b[:, 1].min() - pad_px
    x1, y1 = (b[:, 0] + b[:, 2]).max() + pad_px, (b[:, 1] + b[:, 3]).max() + pad_px
    return slice(max(0, y0), min(shape[0], y1)), slice(max(0, x0), min(shape[1], x1))
