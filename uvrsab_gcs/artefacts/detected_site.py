"""The buildings stage's detected buildings as the site of a capture that has none (issue 25): the roof
stages (roof_mask, roof_area) read them here, through the dataset, not from the buildings plugin.

``site_detected.geojson`` holds WGS84 outlines; ``uvrsab_gcs.site.site_from_geojson`` would put
them in a frame of its own (origin at the footprints' mean), not the frame of the dataset's poses
(``poses.json``'s ``frame``: the first fix's take-off ground without a site). The roof stages
project footprints with the poses, so here every outline goes WGS84 -> the poses' ENU frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from .site_detected import SiteDetected
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.site import Site, site_from_geojson

DETECTED_SITE_NAME = "site_detected"  # the Site's name: the roof stages say their footprints are detected ones


def detected_site(ds) -> Site | None:
    """The detected buildings as a ``Site`` in the dataset's ENU frame where the capture has no site
    and the buildings stage found some; None otherwise (a capture's own site always comes first)."""
    if ds.capture.get("site") or not SiteDetected.exists(ds) or not ds.has("poses.json"):
        return None
    fr = ds.read_json("poses.json").get("frame")
    det = SiteDetected.load(ds)
    if not fr or not det.features:
        return None
    source = str(ds.root / SiteDetected.FILE)
    site = site_from_geojson({"type": "FeatureCollection", "features": det.features}, name=DETECTED_SITE_NAME,
                             source=source)
    return in_frame(site, LocalFrame.from_dict(fr))


def in_frame(site: Site, frame: LocalFrame) -> Site:
    """``site`` with every footprint (from its WGS84 ring) in ``frame``'s ENU metres."""
    buildings = {}
    for name, b in site.buildings.items():
        ring = np.asarray(b.footprint_wgs84, float)
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], frame.alt0_m)
        buildings[name] = replace(b, footprint_enu=orient(Polygon(np.column_stack([e, n])), 1.0))
    return replace(site, frame=frame, buildings=buildings)


def is_detected(site: Site | None) -> bool:
    return site is not None and site.name == DETECTED_SITE_NAME


def detected_note(site: Site) -> str:
    return (f"no site in the capture: the footprints are the {len(site.buildings)} buildings the buildings stage "
            f"detected ({SiteDetected.FILE}: {', '.join(site.buildings)}), not a map")
