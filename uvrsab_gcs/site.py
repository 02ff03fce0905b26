"""The site: building footprints with heights, held in a local ENU frame.

A site is read from a GeoJSON FeatureCollection of Polygon footprints (WGS84 lon/lat) with
properties ``name`` and ``height_m`` (roof height above ground), optional ``roof`` (``flat``,
``gable``, ``hip``) and ``ground_alt_m`` (ground altitude AMSL), or from a KML file of polygons
drawn in Google Earth (height from ``ExtendedData`` ``height_m``, or from the altitude of an
extruded, relative-to-ground polygon).

``facing_facades(a, b)`` finds the facades of two buildings that face each other: the missions
and the distance stage both start from it.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from .errors import UserError
from .osm import is_osm_geojson, looks_like_osm_xml, records_from_osm_geojson, records_from_osm_xml
from .geo import LocalFrame

ROOF_KINDS = ("flat", "gable", "hip")
OTHER_GEOMETRIES = ("Point", "MultiPoint", "LineString", "MultiLineString", "GeometryCollection")  # not buildings
RECTANGULAR = 0.98  # footprint area / its minimum rotated rectangle's, above which a footprint is "rectangular"
MAX_BUILDING_HEIGHT_M = 1000.0


@dataclass(frozen=True)
class Building:
    """One building: footprint in ENU metres (counter-clockwise exterior), roof height above ground."""

    name: str
    footprint_enu: Polygon
    height_m: float
    roof: str = "flat"
    ground_alt_m: float = 0.0
    footprint_wgs84: tuple[tuple[float, float], ...] = ()  # (lon, lat) pairs as in the file
    height_estimated: bool = False  # from storeys (OSM building:levels), not a measured height

    @property
    def roof_area_m2(self) -> float:
        """Plan (projected) roof area in square metres."""
        return float(self.footprint_enu.area)

    def edges(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Exterior edges as (start, end) ENU points, counter-clockwise."""
        pts = np.asarray(self.footprint_enu.exterior.coords)[:, :2]
        return [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]


@dataclass(frozen=True)
class Site:
    """A set of buildings in one ENU frame; ``buildings`` keeps the file's order."""

    name: str
    frame: LocalFrame
    buildings: dict[str, Building]
    source: str | None = None
    warnings: tuple[str, ...] = ()  # what loaded but looks wrong (e.g. latitude and longitude swapped)

    def building(self, name: str) -> Building:
        if name not in self.buildings:
            known = ", ".join(self.buildings) or "none"
            raise UserError(f"no building named {name!r} in the site (buildings: {known})", self.source)
        return self.buildings[name]

    def ground_alt_m(self) -> float:
        return self.frame.alt0_m


@dataclass(frozen=True)
class FacadePair:
    """The two facades of adjacent buildings that face each other.

    ``edge_a`` and ``edge_b`` are ENU segments on the footprints; ``normal_a`` is the unit
    horizontal normal of ``edge_a`` pointing from A towards B. ``profile`` samples the gap
    along the overlap: (point on A's facade, gap in metres to B's facade).
    """

    building_a: str
    building_b: str
    edge_a: tuple[np.ndarray, np.ndarray]
    edge_b: tuple[np.ndarray, np.ndarray]
    normal_a: np.ndarray
    overlap_length_m: float
    gap_m: float
    min_gap_m: float
    max_gap_m: float
    profile: list[tuple[np.ndarray, float]] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "buildings": [self.building_a, self.building_b],
            "edge_a_enu": [list(map(float, p)) for p in self.edge_a],
            "edge_b_enu": [list(map(float, p)) for p in self.edge_b],
            "normal_a": list(map(float, self.normal_a)),
            "overlap_length_m": self.overlap_length_m,
            "gap_m": self.gap_m,
            "min_gap_m": self.min_gap_m,
            "max_gap_m": self.max_gap_m,
            "profile": [{"at_enu": list(map(float, p)), "metres": g} for p, g in self.profile],
        }


# ---------------------------------------------------------------------------------------------
# loading


def load_site(path: str | Path) -> Site:
    """Read a site from GeoJSON (``.geojson``/``.json``) or KML; raises ``UserError`` on bad input.
    (The built-in demo site is a name the commands take: ``simlogs.demo_site.load_site_or_demo``.)"""
    path = Path(path)
    if not path.exists():
        raise UserError("site file not found (or 'demo' for the built-in demo site)", path)
    if path.is_dir():
        raise UserError("is a folder, expected a GeoJSON or KML file", path)
    raw = path.read_bytes()
    head = raw.lstrip()[:200].lower()
    if looks_like_osm_xml(path, head):
        records = records_from_osm_xml(raw, path)
    elif path.suffix.lower() == ".kml" or head.startswith(b"<?xml") or b"<kml" in head:
        records = _read_kml(raw, path)
    else:
        records = _read_geojson(raw, path)
    return site_from_records(records, name=path.stem, source=str(path))


def site_from_geojson(obj: dict, name: str = "site", source: str | None = None) -> Site:
    """Build a site from an in-memory GeoJSON FeatureCollection (same checks as ``load_site``)."""
    return site_from_records(_records_from_geojson(obj, source), name=name, source=source)


def site_to_geojson(site: Site) -> dict:
    """The site as a GeoJSON FeatureCollection (lon/lat), the format ``load_site`` reads."""
    features = []
    for b in site.buildings.values():
        ring = [list(c) for c in b.footprint_wgs84]
        if ring and ring[0] != ring[-1]:
            ring.append(ring[0])
        features.append({
            "type": "Feature",
            "properties": {"name": b.name, "height_m": b.height_m, "roof": b.roof,
                           "ground_alt_m": b.ground_alt_m, **({"height_estimated": True} if b.height_estimated else {})},
            "geometry": {"type": "Polygon", "coordinates": [ring]},
        })
    return {"type": "FeatureCollection", "name": site.name, "features": features}


def _read_geojson(raw: bytes, path: Path) -> list[dict]:
    try:
        obj = json.loads(raw.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"not GeoJSON (invalid JSON: {exc})", path) from None
    return _records_from_geojson(obj, path)


def _records_from_geojson(obj, path) -> list[dict]:
    if not isinstance(obj, dict) or obj.get("type") not in ("FeatureCollection", "Feature"):
        raise UserError("not GeoJSON: expected a FeatureCollection of building footprints", path)
    if is_osm_geojson(obj):
        return records_from_osm_geojson(obj, path)
    features = obj["features"] if obj["type"] == "FeatureCollection" else [obj]
    if not isinstance(features, list):
        raise UserError("not GeoJSON: 'features' is not a list", path)
    records = []
    for i, feat in enumerate(features):
        geom = (feat or {}).get("geometry") or {}
        props = (feat or {}).get("properties") or {}
        label = props.get("name", f"feature {i}")
        who = f"feature {i}" + (f" ({props['name']!r})" if props.get("name") is not None else "")
        kind = geom.get("type")
        if kind == "MultiPolygon" and len(geom.get("coordinates", [])) == 1:
            geom = {"type": "Polygon", "coordinates": geom["coordinates"][0]}
        elif kind == "MultiPolygon":
            raise UserError(f"{who}: a MultiPolygon of {len(geom.get('coordinates', []))} "
                            "parts; give each building its own Polygon feature", path)
        if geom.get("type") != "Polygon":
            if kind in OTHER_GEOMETRIES:
                continue  # points, lines (trees, a drawn home or path) are not buildings
            raise UserError(f"{who}: geometry type {kind!r} is not a building footprint "
                            "(expected Polygon or MultiPolygon)", path)
        coords = geom.get("coordinates")
        if not coords or not isinstance(coords, list) or not coords[0]:
            raise UserError(f"building {label!r}: polygon has no coordinates", path)
        records.append({"index": i, "ring": coords[0], "props": props})
    if not records:
        raise UserError("no building polygons in the file (expected Polygon features)", path)
    return records


def _read_kml(raw: bytes, path: Path) -> list[dict]:
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise UserError(f"not KML (XML error: {exc})", path) from None
    records = []
    for i, pm in enumerate(el for el in root.iter() if _local(el.tag) == "Placemark"):
        name = next((el.text for el in pm if _local(el.tag) == "name"), None)
        props: dict = {"name": (name or f"placemark {i}").strip()}
        for data in (el for el in pm.iter() if _local(el.tag) == "Data"):
            value = next((el.text for el in data if _local(el.tag) == "value"), None)
            props[data.get("name", "")] = value
        for sd in (el for el in pm.iter() if _local(el.tag) == "SimpleData"):
            props[sd.get("name", "")] = sd.text
        poly = next((el for el in pm.iter() if _local(el.tag) == "Polygon"), None)
        if poly is None:
            continue
        outer = next((el for el in poly.iter() if _local(el.tag) == "outerBoundaryIs"), poly)
        text = next((el.text for el in outer.iter() if _local(el.tag) == "coordinates"), None)
        if not text or not text.strip():
            raise UserError(f"building {props['name']!r}: polygon has no coordinates", path)
        try:
            ring = [[float(v) for v in tok.split(",")] for tok in text.split()]
        except ValueError:
            raise UserError(f"building {props['name']!r}: unreadable KML coordinates", path) from None
        mode = next((el.text for el in poly.iter() if _local(el.tag) == "altitudeMode"), "")
        extrude = next((el.text for el in poly.iter() if _local(el.tag) == "extrude"), "0")
        if "height_m" not in props and (extrude or "").strip() == "1" and "relative" in (mode or "").lower():
            alts = [p[2] for p in ring if len(p) > 2]
            if alts and max(alts) > 0:
                props["height_m"] = max(alts)
        records.append({"index": i, "ring": [p[:2] for p in ring], "props": props})
    if not records:
        raise UserError("no building polygons in the KML file", path)
    return records


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def site_from_records(records: list[dict], name: str, source: str | None) -> Site:
    checked = [_check_record(r, source) for r in records]
    names = [c["name"] for c in checked]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise UserError(f"duplicate building names: {', '.join(dupes)}", source)
    all_pts = np.concatenate([np.asarray(c["ring"]) for c in checked])
    lon0, lat0 = float(all_pts[:, 0].mean()), float(all_pts[:, 1].mean())
    alt0 = min(c["ground_alt_m"] for c in checked)
    frame = LocalFrame(lat0, lon0, alt0)
    buildings = {}
    for c in checked:
        ring = np.asarray(c["ring"])
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0], alt0)
        poly = Polygon(np.column_stack([e, n]))
        if not poly.is_valid:
            raise UserError(f"building {c['name']!r}: footprint is not a simple polygon "
                            f"({explain_validity(poly)})", source)
        if poly.area < 1.0:
            raise UserError(f"building {c['name']!r}: footprint area {poly.area:.2f} m2 is too small "
                            "(are the coordinates in degrees, lon/lat order?)", source)
        buildings[c["name"]] = Building(
            name=c["name"], footprint_enu=orient(poly, 1.0), height_m=c["height_m"], roof=c["roof"],
            ground_alt_m=c["ground_alt_m"], footprint_wgs84=tuple(tuple(map(float, p[:2])) for p in ring),
            height_estimated=c["height_estimated"],
        )
    return Site(name=name, frame=frame, buildings=buildings, source=source,
                warnings=tuple(_swapped_axes_warning(checked, buildings)))


def _rectangular_share(polys) -> float:
    return float(np.mean([p.area / max(p.minimum_rotated_rectangle.area, 1e-12) >= RECTANGULAR for p in polys]))


def _swapped_axes_warning(checked: list[dict], buildings: dict[str, "Building"]) -> list[str]:
    """A warning when the footprints look right only with latitude and longitude swapped: in
    the given order fewer than half are rectangles (in the local metric frame), swapped all are."""
    rings = [np.asarray(c["ring"], float)[:, ::-1] for c in checked]  # (lat, lon) read as (lon, lat)
    pts = np.concatenate(rings)
    if np.abs(pts[:, 1]).max() > 90:
        return []
    given = _rectangular_share([b.footprint_enu for b in buildings.values()])
    frame = LocalFrame(float(pts[:, 1].mean()), float(pts[:, 0].mean()), 0.0)
    swapped = []
    for r in rings:
        e, n, _ = frame.to_enu(r[:, 1], r[:, 0], 0.0)
        poly = Polygon(np.column_stack([e, n]))
        if not poly.is_valid or poly.area < 1.0:
            return []
        swapped.append(poly)
    if given < 0.5 and _rectangular_share(swapped) == 1.0:
        lat = float(pts[:, 0].mean())
        return [f"the footprints are rectangles only with latitude and longitude swapped (as given, the site "
                f"is at latitude {lat:.4f}); GeoJSON order is [longitude, latitude]"]
    return []


def _check_record(rec: dict, source) -> dict:
    props = rec["props"]
    label = props.get("name") or f"feature {rec['index']}"
    name = str(label).strip()
    ring = rec["ring"]
    try:
        pts = [(float(p[0]), float(p[1])) for p in ring]
    except (TypeError, ValueError, IndexError):
        raise UserError(f"building {name!r}: coordinates must be [lon, lat] number pairs", source) from None
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        raise UserError(f"building {name!r}: a footprint needs at least 3 distinct corners", source)
    for lon, lat in pts:
        if not (math.isfinite(lon) and math.isfinite(lat)):
            raise UserError(f"building {name!r}: coordinate is not a finite number", source)
        if abs(lat) > 90 or abs(lon) > 180:
            raise UserError(f"building {name!r}: coordinate ({lon}, {lat}) out of range; GeoJSON order "
                            "is [longitude, latitude] (are they swapped?)", source)
    if "height_m" not in props or props["height_m"] in (None, ""):
        raise UserError(f"building {name!r}: missing property height_m (roof height above ground, m)", source)
    try:
        height = float(props["height_m"])
    except (TypeError, ValueError):
        raise UserError(f"building {name!r}: height_m {props['height_m']!r} is not a number", source) from None
    if not math.isfinite(height) or height <= 0:
        raise UserError(f"building {name!r}: height_m must be positive, got {height}", source)
    if height > MAX_BUILDING_HEIGHT_M:
        raise UserError(f"building {name!r}: height_m {height} is implausible (over {MAX_BUILDING_HEIGHT_M} m)", source)
    roof = str(props.get("roof") or "flat").lower()
    if roof not in ROOF_KINDS:
        raise UserError(f"building {name!r}: roof {roof!r} is not one of {', '.join(ROOF_KINDS)}", source)
    try:
        ground = float(props.get("ground_alt_m") or 0.0)
    except (TypeError, ValueError):
        raise UserError(f"building {name!r}: ground_alt_m is not a number", source) from None
    estimated = str(props.get("height_estimated", "")).lower() in ("true", "1", "yes")
    return {"name": name, "ring": pts, "height_m": height, "roof": roof, "ground_alt_m": ground,
            "height_estimated": estimated}


# ---------------------------------------------------------------------------------------------
# facing facades

FACING_MAX_ANGLE_DEG = 35.0


def facing_facades(a: Building, b: Building, samples: int = 21) -> FacadePair:
    """The pair of footprint edges of ``a`` and ``b`` that face each other across the gap.

    The gap at a point of A's facade is measured along A's outward normal to B's facade.

    Candidates are edge pairs whose outward normals are within ``FACING_MAX_ANGLE_DEG`` of
    opposite, that lie in front of each other and overlap along the facade. Among them the pair
    with the smallest mean gap wins. Raises ``UserError`` when the buildings do not face each
    other (or overlap).
    """
    if a.footprint_enu.intersects(b.footprint_enu):
        raise UserError(f"buildings {a.name!r} and {b.name!r} touch or overlap: there is no gap to measure")
    best = None
    for ea, eb, na, overlap, pts, gaps in _opposed_edges(((ea, eb) for ea in a.edges() for eb in b.edges()),
                                                         samples):
        # a facade hidden behind another part of either building is not facing
        mid = pts[samples // 2] + 0.5 * gaps[samples // 2] * na
        if a.footprint_enu.contains(Point(mid)) or b.footprint_enu.contains(Point(mid)):
            continue
        score = float(gaps.mean())
        if best is None or score < best[0]:
            best = (score, ea, eb, na, overlap, gaps, pts)
    if best is None:
        raise UserError(f"buildings {a.name!r} and {b.name!r} have no facades facing each other")
    score, ea, eb, na, overlap, gaps, pts = best
    return FacadePair(
        building_a=a.name, building_b=b.name, edge_a=(ea[0].copy(), ea[1].copy()),
        edge_b=(eb[0].copy(), eb[1].copy()), normal_a=na, overlap_length_m=float(overlap),
        gap_m=score, min_gap_m=float(gaps.min()), max_gap_m=float(gaps.max()),
        profile=[(p, float(g)) for p, g in zip(pts, gaps)],
    )


def facing_wings(b: Building, samples: int = 21, max_gap_m: float = 60.0) -> list[FacadePair]:
    """The wall pairs of one concave building (a U, an H) that face each other across its own
    open courtyard: edges of the exterior ring with opposite outward normals, in front of each
    other, with open space (not the building) between them. Each pair once, A the first edge in
    ring order; an L or a convex footprint has none."""
    edges = b.edges()
    poly = b.footprint_enu
    out = []
    pairs = ((ea, eb) for i, ea in enumerate(edges) for eb in edges[i + 1:])
    for ea, eb, na, overlap, pts, gaps in _opposed_edges(pairs, samples):
        if gaps.max() > max_gap_m:
            continue
        k = samples // 2
        between = [pts[k] + f * gaps[k] * na for f in (0.25, 0.5, 0.75)]
        if any(poly.contains(Point(q)) for q in between):
            continue  # the building itself lies between them: outer walls, not a courtyard
        out.append(FacadePair(
            building_a=b.name, building_b=b.name, edge_a=(ea[0].copy(), ea[1].copy()),
            edge_b=(eb[0].copy(), eb[1].copy()), normal_a=na, overlap_length_m=float(overlap),
            gap_m=float(gaps.mean()), min_gap_m=float(gaps.min()), max_gap_m=float(gaps.max()),
            profile=[(p, float(g)) for p, g in zip(pts, gaps)]))
    return out


def _opposed_edges(pairs, samples: int):
    """The edge pairs ``(ea, eb)`` that face each other: outward normals (counter-clockwise
    rings) within ``FACING_MAX_ANGLE_DEG`` of opposite, overlapping by 0.5 m or more along
    ``ea``, with B's edge in front of A's all along. For each, ``(ea, eb, na, overlap_m, pts,
    gaps)``: A's outward normal, the overlap's length, ``samples`` points along it on A's edge and
    the gap from each along ``na`` to B's edge."""
    cos_max = math.cos(math.radians(FACING_MAX_ANGLE_DEG))
    for ea, eb in pairs:
        da, db = ea[1] - ea[0], eb[1] - eb[0]
        la, lb = float(np.hypot(*da)), float(np.hypot(*db))
        if la < 1e-6 or lb < 1e-6:
            continue
        ua, ub = da / la, db / lb
        na = np.array([ua[1], -ua[0]])  # outward for a counter-clockwise ring
        if float(na @ np.array([ub[1], -ub[0]])) > -cos_max:
            continue
        tb = [(p - ea[0]) @ ua for p in eb]
        lo, hi = max(0.0, min(tb)), min(la, max(tb))
        if hi - lo < 0.5:
            continue
        ts = np.linspace(lo, hi, samples)
        pts = ea[0] + ts[:, None] * ua
        gaps = _ray_to_segment(pts, na, eb)
        if not np.all(np.isfinite(gaps)) or np.any(gaps <= 0):
            continue
        yield ea, eb, na, hi - lo, pts, gaps


def _ray_to_segment(points: np.ndarray, direction: np.ndarray, seg) -> np.ndarray:
    """Distance from each point along ``direction`` to the segment (inf where the ray misses).

    This is the gap as a laser range finder held square to facade A would measure it.
    """
    a, b = seg
    d = b - a
    out = np.full(len(points), np.inf)
    denom = direction[0] * (-d[1]) - direction[1] * (-d[0])
    if abs(denom) < 1e-12:
        return out
    for i, p in enumerate(points):
        r = a - p
        s = (r[0] * (-d[1]) - r[1] * (-d[0])) / denom  # distance along the ray
        u = (direction[0] * r[1] - direction[1] * r[0]) / denom  # position on the segment
        if -1e-9 <= u <= 1 + 1e-9:
            out[i] = s
    return out
