"""Building footprints from OpenStreetMap: an overpass-turbo GeoJSON export or a ``.osm`` XML file.

OSM buildings carry tags, not our ``height_m``: the height comes from ``height`` (metres, with or
without a unit; feet with ``ft`` or ``'``), else ``building:levels`` times a storey height (3.0 m by
default), which is marked ``height_estimated`` (the site keeps the mark, the report shows it);
``roof:shape`` gives ``roof`` (gabled -> gable, hipped/pyramidal/... -> hip, else flat); the name is
``name``, else the house number, else the OSM id (``way/123``), with the id added where two would
share a name, so names are stable across runs. Buildings without any height are listed in one
error. Only features tagged ``building`` (or ``building:part``) are read; other OSM objects in an
export (entrances, trees, roads) are skipped.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from .errors import UserError

DEFAULT_STOREY_HEIGHT_M = 3.0
FEET_M = 0.3048
ROOF_SHAPES = {"flat": "flat", "gabled": "gable", "saltbox": "gable", "gambrel": "gable", "round": "gable",
               "hipped": "hip", "half-hipped": "hip", "pyramidal": "hip", "mansard": "hip"}
GEOJSON_GEOMETRY_TYPES = ("Point", "MultiPoint", "LineString", "MultiLineString", "Polygon", "MultiPolygon",
                          "GeometryCollection")
_HEIGHT = re.compile(r"^\s*([-+]?\d+(?:[.,]\d+)?)\s*(m|meters?|metres?|ft|feet|')?\s*$", re.I)


def is_osm_geojson(obj: dict) -> bool:
    """True for an overpass-turbo / osmtogeojson export (features with OSM ids and tags)."""
    feats = obj.get("features") if isinstance(obj, dict) else None
    if not isinstance(feats, list):
        return False
    for f in feats[:50]:
        props = (f or {}).get("properties") or {}
        fid = str((f or {}).get("id") or props.get("@id") or props.get("id") or "")
        if re.match(r"^(way|relation|node)/\d+$", fid) or isinstance(props.get("tags"), dict):
            return True
    return False


def parse_height_m(text) -> float | None:
    """``"12"``, ``"12 m"``, ``"12.5m"``, ``"40 ft"``, ``"40'"`` -> metres; None when unreadable."""
    if text is None:
        return None
    m = _HEIGHT.match(str(text))
    if not m:
        return None
    value = float(m.group(1).replace(",", "."))
    unit = (m.group(2) or "m").lower()
    return value * FEET_M if unit in ("ft", "feet", "'") else value


def _osm_id(feature: dict, props: dict) -> str:
    fid = feature.get("id") or props.get("@id") or props.get("id")
    if isinstance(fid, int) and props.get("type") in ("way", "relation", "node"):
        fid = f"{props['type']}/{fid}"
    return str(fid) if fid is not None else ""


def building_props(tags: dict, osm_id: str, storey_height_m: float = DEFAULT_STOREY_HEIGHT_M) -> dict | None:
    """Our site properties from a building's OSM tags (``height_m`` None when it has no height)."""
    height = parse_height_m(tags.get("height"))
    estimated = False
    if height is None:
        levels = parse_height_m(tags.get("building:levels"))  # a plain number
        if levels is not None and levels > 0:
            height = levels * storey_height_m
            estimated = True
    name = tags.get("name") or tags.get("addr:housenumber") or osm_id
    shape = str(tags.get("roof:shape") or "flat").lower()
    return {"name": str(name).strip(), "height_m": height, "height_estimated": estimated,
            "roof": ROOF_SHAPES.get(shape, "flat"), "osm_id": osm_id}


def _unique_names(records: list[dict]) -> None:
    names = [r["props"]["name"] for r in records]
    for r in records:
        p = r["props"]
        if names.count(p["name"]) > 1 and p["osm_id"] and p["name"] != p["osm_id"]:
            p["name"] = f"{p['name']} ({p['osm_id']})"


def _check_heights(records: list[dict], path) -> None:
    missing = [r["props"]["name"] for r in records if r["props"]["height_m"] is None]
    if missing:
        shown = ", ".join(missing[:12]) + (f" and {len(missing) - 12} more" if len(missing) > 12 else "")
        raise UserError(f"{len(missing)} OSM building(s) have neither height nor building:levels: {shown} "
                        "(add height=... in OSM or in the file, or remove them)", path)


def records_from_osm_geojson(obj: dict, path, storey_height_m: float = DEFAULT_STOREY_HEIGHT_M) -> list[dict]:
    """Site records (``{"index", "ring", "props"}``) from an overpass-turbo GeoJSON export."""
    records = []
    not_areas = []  # building features drawn as a point or a line: no footprint to plan on
    for i, feat in enumerate(obj.get("features") or []):
        props = dict((feat or {}).get("properties") or {})
        tags = {**props, **props.get("tags", {})} if isinstance(props.get("tags"), dict) else props
        if "building" not in tags and "building:part" not in tags:
            continue
        geom = (feat or {}).get("geometry") or {}
        osm_id = _osm_id(feat, props)
        kind = geom.get("type") if isinstance(geom, dict) else None
        where = f"feature {i}" + (f" ({osm_id})" if osm_id else "")
        if kind not in GEOJSON_GEOMETRY_TYPES:
            raise UserError(f"{where}: geometry type {kind!r} is not a GeoJSON geometry type (a building "
                            "needs \"Polygon\" or \"MultiPolygon\"; check the spelling)", path)
        if kind not in ("Polygon", "MultiPolygon"):
            not_areas.append(f"{where} is a {kind}")
            continue
        polygons = [geom.get("coordinates")] if kind == "Polygon" else (geom.get("coordinates") or [])
        for k, poly in enumerate(polygons):
            if not poly or not poly[0]:
                continue
            p = building_props(tags, osm_id if len(polygons) == 1 else f"{osm_id}#{k + 1}", storey_height_m)
            if len(polygons) > 1 and p["name"] == (tags.get("name") or tags.get("addr:housenumber")):
                p["name"] = f"{p['name']} #{k + 1}"
            records.append({"index": i, "ring": poly[0], "props": p})
    if not records:
        if not_areas:
            shown = "; ".join(not_areas[:5]) + (f" and {len(not_areas) - 5} more" if len(not_areas) > 5 else "")
            raise UserError(f"no OSM building with a footprint (Polygon or MultiPolygon): {shown}", path)
        raise UserError("no OSM buildings (features tagged building) in the file", path)
    _unique_names(records)
    _check_heights(records, path)
    return records


def records_from_osm_xml(raw: bytes, path, storey_height_m: float = DEFAULT_STOREY_HEIGHT_M) -> list[dict]:
    """Site records from an OSM XML (``.osm``) file: closed building ways, and the closed outer
    ways of building multipolygon relations."""
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise UserError(f"not an OSM XML file (XML error: {exc})", path) from None
    nodes = {}
    for n in root.iter("node"):
        try:
            nodes[n.get("id")] = [float(n.get("lon")), float(n.get("lat"))]
        except (TypeError, ValueError):
            continue
    ways = {w.get("id"): w for w in root.iter("way")}

    def tags_of(el) -> dict:
        return {t.get("k"): t.get("v") for t in el.iter("tag")}

    def ring_of(way) -> list | None:
        refs = [nd.get("ref") for nd in way.iter("nd")]
        if len(refs) < 4 or refs[0] != refs[-1] or any(r not in nodes for r in refs):
            return None
        return [nodes[r] for r in refs]

    records = []
    for i, way in enumerate(ways.values()):
        tags = tags_of(way)
        if "building" in tags or "building:part" in tags:
            ring = ring_of(way)
            if ring:
                records.append({"index": i, "ring": ring, "props": building_props(tags, f"way/{way.get('id')}",
                                                                                  storey_height_m)})
    for j, rel in enumerate(root.iter("relation")):
        tags = tags_of(rel)
        if tags.get("type") != "multipolygon" or "building" not in tags:
            continue
        outers = [ways.get(m.get("ref")) for m in rel.iter("member")
                  if m.get("type") == "way" and m.get("role") == "outer"]
        rings = [r for r in (ring_of(w) for w in outers if w is not None) if r]
        for k, ring in enumerate(rings):
            osm_id = f"relation/{rel.get('id')}" + (f"#{k + 1}" if len(rings) > 1 else "")
            records.append({"index": len(ways) + j, "ring": ring, "props": building_props(tags, osm_id, storey_height_m)})
    if not records:
        raise UserError("no OSM buildings (closed ways or multipolygons tagged building) in the file", path)
    _unique_names(records)
    _check_heights(records, path)
    return records


def looks_like_osm_xml(path: Path, head: bytes) -> bool:
    return path.suffix.lower() == ".osm" or b"<osm" in head
