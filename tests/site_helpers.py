"""Small sites for the tests: GeoJSON (WGS84, as users give sites) from footprints in ENU
metres about a local frame."""

from __future__ import annotations


def enu_polygon(name: str, ring_enu, height_m: float, frame, **props) -> dict:
    """A building Feature: the ring (``(east, north)`` metres, not closed) about ``frame``."""
    coords = []
    for e, n in list(ring_enu) + [ring_enu[0]]:
        lat, lon, _ = frame.to_wgs84(e, n, 0.0)
        coords.append([float(lon), float(lat)])
    return {"type": "Feature", "properties": {"name": name, "height_m": height_m, **props},
            "geometry": {"type": "Polygon", "coordinates": [coords]}}


def enu_site_geojson(buildings, frame) -> dict:
    """A FeatureCollection of ``(name, ENU ring, height_m)`` buildings about ``frame``."""
    return {"type": "FeatureCollection", "features": [enu_polygon(n, ring, h, frame) for n, ring, h in buildings]}
