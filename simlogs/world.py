"""The synthetic world: a triangle mesh of a site, with materials, labels and ground truth.

``build_world(site, features)`` extrudes each building footprint to its ``height_m`` with a
flat, gable or hip roof (``height_m`` is the top of the roof; a pitched roof's eaves are lower),
puts rooftop objects (NSE: boxes and cylinders) on the roofs from each building's ``nse``
property, trees and shrubs from the site's Point features (``"kind": "tree"`` or ``"shrub"``,
``crown_radius_m``, ``height_m``), and a large ground plane with asphalt, paving and grass.

Every triangle carries a semantic label (``LABELS``), a material (``simlogs.textures``) and a
planar texture frame (``u = p . u_axis + u_offset``, ``v = p . v_axis + v_offset``, metres),
so the renderer can texture any hit with a few gathers. Facades know their bay width, floor
height and top so that windows, doors and ledges are laid out per facade.

``world_truth(world)`` computes ``truth.json`` from the geometry itself (roof triangles, NSE
outlines, distances between facade meshes, between the facing wings of a U-shaped building),
never from a render. A site file without tree or shrub Points gets shrubs and trees in and at
the ends of each pair's gap (``gap_vegetation``), unless ``vegetation="none"``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.ops import unary_union

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Site, facing_facades, facing_wings, load_site, site_from_geojson

from .textures import MATERIAL_ID

LABELS = {"sky": 0, "ground": 1, "facade": 2, "roof": 3, "nse": 4, "vegetation": 5}
LABEL_NAMES = {v: k for k, v in LABELS.items()}
FLOOR_HEIGHT_M = 3.0
BAY_WIDTH_M = 3.2
ROOF_PITCH_DEG = 25.0
GROUND_MARGIN_M = 150.0
PAIR_MAX_GAP_M = 10.0  # building pairs closer than this get a gap entry in truth.json
NSE_KINDS = ("ac_unit", "water_tank", "solar_panel", "vent", "box", "cylinder")
_CYLINDER_KINDS = ("water_tank", "vent", "cylinder")
_FACADE_MATERIALS = ("brick", "plaster_warm", "plaster_grey")


@dataclass
class Facade:
    """A wall's layout parameters (for windows and doors): index into ``World.facades``."""

    building: str
    start_enu: tuple[float, float]
    end_enu: tuple[float, float]
    length_m: float
    bay_width_m: float
    floor_height_m: float
    wall_top_m: float
    door_bay: int  # -1: no door on this facade
    key: float  # a per-facade random number for the window pattern


@dataclass
class NSEObject:
    """A rooftop object: ``footprint_enu`` is its plan outline, ``base_m`` its base height."""

    building: str
    kind: str
    footprint_enu: Polygon
    height_m: float
    base_m: float


@dataclass
class Vegetation:
    kind: str  # tree | shrub
    east_m: float
    north_m: float
    crown_radius_m: float
    height_m: float


@dataclass
class World:
    """The site as one triangle mesh with per-triangle attributes (all arrays indexed by triangle)."""

    site: Site
    seed: int
    vertices: np.ndarray  # (V, 3) float32 ENU metres
    triangles: np.ndarray  # (T, 3) int32
    label: np.ndarray  # (T,) uint8, LABELS
    material: np.ndarray  # (T,) int16, textures.MATERIALS
    building: np.ndarray  # (T,) int16, index into site.buildings order, -1 none
    facade: np.ndarray  # (T,) int32, index into facades, -1 none
    u_axis: np.ndarray  # (T, 3) float32
    v_axis: np.ndarray  # (T, 3) float32
    uv_offset: np.ndarray  # (T, 2) float32: u = p.u_axis + uv_offset[0]
    tex_shift: np.ndarray  # (T, 2) float32: where in the material tile this surface starts
    tint: np.ndarray  # (T, 3) float32 colour multiplier per surface
    facades: list[Facade]
    nse: list[NSEObject]
    vegetation: list[Vegetation]
    roof_built: dict[str, str]  # building -> roof actually built (flat when gable/hip is impossible)
    eave_m: dict[str, float]
    ground_map: np.ndarray  # (H, W) int16 material per ground cell
    ground_map_origin_m: tuple[float, float]  # ENU of cell (0, 0)'s corner (west, south)
    ground_map_cell_m: float
    facade_table: np.ndarray = field(default=None)  # (F, 6) float32: length, bay, floor, top, door, key

    @property
    def building_names(self) -> list[str]:
        return list(self.site.buildings)

    def triangle_count(self) -> int:
        return int(len(self.triangles))

    def open3d_mesh(self):
        """The world as an ``open3d.t.geometry.TriangleMesh`` (one geometry: primitive ids are
        indices into this world's triangle arrays)."""
        import open3d as o3d

        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return mesh


class _MeshBuilder:
    """Accumulates triangles with their attributes."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.verts: list[np.ndarray] = []
        self.tris: list[np.ndarray] = []
        self.attrs: list[tuple] = []
        self.n_verts = 0

    def add(self, verts, tris, label: str, material: str, building: int = -1, facade: int = -1,
            frame=None, tint=(1.0, 1.0, 1.0)) -> None:
        """Add a surface: ``frame`` is (u_axis, v_axis, u_offset, v_offset); None gives each
        triangle a frame from its normal (horizontal: east/north; steep: along-surface/up)."""
        verts = np.asarray(verts, float).reshape(-1, 3)
        tris = np.asarray(tris, np.int64).reshape(-1, 3)
        shift = self.rng.random(2) * 10.24
        for tri in tris:
            p = verts[tri]
            if frame is None:
                ua, va, uo, vo = _frame_from_normal(p)
            else:
                ua, va, uo, vo = frame
            self.attrs.append((LABELS[label], MATERIAL_ID[material], building, facade, ua, va, (uo, vo),
                               shift, tint))
        self.verts.append(verts)
        self.tris.append(tris + self.n_verts)
        self.n_verts += len(verts)

    def arrays(self) -> dict:
        a = self.attrs
        return {
            "vertices": np.concatenate(self.verts).astype(np.float32),
            "triangles": np.concatenate(self.tris).astype(np.int32),
            "label": np.array([x[0] for x in a], np.uint8),
            "material": np.array([x[1] for x in a], np.int16),
            "building": np.array([x[2] for x in a], np.int16),
            "facade": np.array([x[3] for x in a], np.int32),
            "u_axis": np.array([x[4] for x in a], np.float32),
            "v_axis": np.array([x[5] for x in a], np.float32),
            "uv_offset": np.array([x[6] for x in a], np.float32),
            "tex_shift": np.array([x[7] for x in a], np.float32),
            "tint": np.array([x[8] for x in a], np.float32),
        }


def _frame_from_normal(p: np.ndarray):
    n = np.cross(p[1] - p[0], p[2] - p[0])
    norm = np.linalg.norm(n)
    n = n / norm if norm > 0 else np.array([0.0, 0.0, 1.0])
    if abs(n[2]) > 0.7:
        return np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.0, 0.0
    ua = np.array([-n[1], n[0], 0.0])
    ua /= np.linalg.norm(ua)
    return ua, np.array([0, 0, 1.0]), 0.0, 0.0


# ---------------------------------------------------------------------------------------------
# buildings


def _hash01(*values) -> float:
    h = math.sin(sum(v * k for v, k in zip(values, (12.9898, 78.233, 37.719, 4.581)))) * 43758.5453
    return h - math.floor(h)


def _name_key(name: str) -> float:
    return (sum(ord(c) * (i + 1) for i, c in enumerate(name)) % 997) / 997.0


def _wall(mb: _MeshBuilder, world_facades: list, b_index: int, name: str, p0, p1, top_m: float,
          material: str, tint, gable_apex=None, door: bool = False) -> None:
    """One vertical wall from ground to ``top_m`` (plus a triangle up to ``gable_apex``)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.hypot(*(p1 - p0)))
    if length < 1e-6:
        return
    ua = np.array([(p1 - p0)[0] / length, (p1 - p0)[1] / length, 0.0])
    n_bays = max(1, round(length / BAY_WIDTH_M))
    key = _hash01(_name_key(name), p0[0], p0[1], mb.rng.random())
    door_bay = int(n_bays // 2) if door else -1
    world_facades.append(Facade(name, (float(p0[0]), float(p0[1])), (float(p1[0]), float(p1[1])), length,
                                length / n_bays, FLOOR_HEIGHT_M, top_m, door_bay, key))
    f_index = len(world_facades) - 1
    frame = (ua, np.array([0.0, 0.0, 1.0]), -float(ua[:2] @ p0), 0.0)
    verts = [(p0[0], p0[1], 0.0), (p1[0], p1[1], 0.0), (p1[0], p1[1], top_m), (p0[0], p0[1], top_m)]
    tris = [(0, 1, 2), (0, 2, 3)]
    if gable_apex is not None:
        verts.append(tuple(gable_apex))
        tris.append((3, 2, 4))
    mb.add(verts, tris, "facade", material, b_index, f_index, frame, tint)


def _pitched_roof(footprint: Polygon, kind: str, height_m: float):
    """Ridge geometry for a gable or hip roof on a 4-corner footprint, or None when impossible.

    Returns (corners p0..p3 with p0p1 a long side, ridge ends r0 (near p3/p0) and r1 (near
    p1/p2), eave height)."""
    ring = np.asarray(footprint.exterior.coords)[:-1, :2]
    if len(ring) != 4 or footprint.area < 0.97 * footprint.minimum_rotated_rectangle.area:
        return None
    lengths = [np.hypot(*(ring[(i + 1) % 4] - ring[i])) for i in range(4)]
    start = int(np.argmax(lengths))
    p = np.roll(ring, -start, axis=0)
    width = 0.5 * (np.hypot(*(p[2] - p[1])) + np.hypot(*(p[0] - p[3])))
    rise = min(0.5 * width * math.tan(math.radians(ROOF_PITCH_DEG)), 0.35 * height_m)
    eave = height_m - rise
    r0, r1 = 0.5 * (p[3] + p[0]), 0.5 * (p[1] + p[2])
    if kind == "hip":
        axis = r1 - r0
        length = float(np.hypot(*axis))
        inset = min(0.5 * width, 0.5 * length)
        r0, r1 = r0 + axis / length * inset, r1 - axis / length * inset
    return p, r0, r1, eave


def _add_building(mb: _MeshBuilder, world_facades: list, b_index: int, b, roof_built: dict, eaves: dict):
    key = _name_key(b.name)
    wall_material = _FACADE_MATERIALS[int(key * 1000) % len(_FACADE_MATERIALS)]
    wall_tint = tuple(0.9 + 0.2 * np.array([_hash01(key, 1), _hash01(key, 2), _hash01(key, 3)]))
    fp = b.footprint_enu
    pitched = _pitched_roof(fp, b.roof, b.height_m) if b.roof in ("gable", "hip") else None
    roof_built[b.name] = b.roof if pitched is not None else "flat"
    ring = np.asarray(fp.exterior.coords)[:-1, :2]
    longest = int(np.argmax([np.hypot(*(ring[(i + 1) % len(ring)] - ring[i])) for i in range(len(ring))]))
    if pitched is None:
        eaves[b.name] = b.height_m
        for i in range(len(ring)):
            _wall(mb, world_facades, b_index, b.name, ring[i], ring[(i + 1) % len(ring)], b.height_m,
                  wall_material, wall_tint, door=(i == longest))
        for interior in fp.interiors:
            hole = np.asarray(interior.coords)[:-1, :2]
            for i in range(len(hole)):
                _wall(mb, world_facades, b_index, b.name, hole[i], hole[(i + 1) % len(hole)], b.height_m,
                      wall_material, wall_tint)
        tris = shapely.constrained_delaunay_triangles(fp)
        verts, idx = [], []
        for t in shapely.get_parts(tris):
            c = np.asarray(t.exterior.coords)[:3, :2]
            if Polygon(c).area < 1e-9:
                continue
            if (c[1, 0] - c[0, 0]) * (c[2, 1] - c[0, 1]) - (c[1, 1] - c[0, 1]) * (c[2, 0] - c[0, 0]) < 0:
                c = c[::-1]
            base = len(verts)
            verts.extend((x, y, b.height_m) for x, y in c)
            idx.append((base, base + 1, base + 2))
        mb.add(verts, idx, "roof", "roof_concrete", b_index)
        return
    p, r0, r1, eave = pitched
    eaves[b.name] = eave
    top = b.height_m
    gable = b.roof == "gable"
    # p0p1 and p2p3 are the long sides; p1p2 and p3p0 the ends (gable triangles)
    _wall(mb, world_facades, b_index, b.name, p[0], p[1], eave, wall_material, wall_tint, door=True)
    _wall(mb, world_facades, b_index, b.name, p[1], p[2], eave, wall_material, wall_tint,
          gable_apex=(r1[0], r1[1], top) if gable else None)
    _wall(mb, world_facades, b_index, b.name, p[2], p[3], eave, wall_material, wall_tint)
    _wall(mb, world_facades, b_index, b.name, p[3], p[0], eave, wall_material, wall_tint,
          gable_apex=(r0[0], r0[1], top) if gable else None)
    c = [(x, y, eave) for x, y in p]
    q0, q1 = (r0[0], r0[1], top), (r1[0], r1[1], top)
    mb.add([c[0], c[1], q1, q0], [(0, 1, 2), (0, 2, 3)], "roof", "roof_tiles", b_index)
    mb.add([c[2], c[3], q0, q1], [(0, 1, 2), (0, 2, 3)], "roof", "roof_tiles", b_index)
    if not gable:
        mb.add([c[1], c[2], q1], [(0, 1, 2)], "roof", "roof_tiles", b_index)
        mb.add([c[3], c[0], q0], [(0, 1, 2)], "roof", "roof_tiles", b_index)


def roof_height_at(world_or_building, east_m: float, north_m: float, eave_m: float | None = None) -> float:
    """Roof surface height at a plan point (flat roof: ``height_m``)."""
    b = world_or_building
    if b.roof not in ("gable", "hip"):
        return b.height_m
    pitched = _pitched_roof(b.footprint_enu, b.roof, b.height_m)
    if pitched is None:
        return b.height_m
    p, r0, r1, eave = pitched
    width = 0.5 * (np.hypot(*(p[2] - p[1])) + np.hypot(*(p[0] - p[3])))
    axis = (r1 - r0) / max(np.hypot(*(r1 - r0)), 1e-9)
    across = abs(float((np.array([east_m, north_m]) - r0) @ np.array([-axis[1], axis[0]])))
    return float(eave + (b.height_m - eave) * max(0.0, 1.0 - across / (0.5 * width)))


# ---------------------------------------------------------------------------------------------
# rooftop objects and vegetation


def _nse_outline(kind: str, centre, size_m, yaw_deg: float) -> np.ndarray:
    w, l = float(size_m[0]), float(size_m[1])
    if kind in _CYLINDER_KINDS:
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        local = np.column_stack([0.5 * w * np.cos(a), 0.5 * l * np.sin(a)])
    else:
        local = np.array([[-w / 2, -l / 2], [w / 2, -l / 2], [w / 2, l / 2], [-w / 2, l / 2]])
    y = math.radians(yaw_deg)
    rot = np.array([[math.cos(y), math.sin(y)], [-math.sin(y), math.cos(y)]])  # clockwise
    return local @ rot.T + np.asarray(centre, float)


def _add_prism(mb: _MeshBuilder, outline: np.ndarray, z0: float, z1: float, label: str, side: str, top: str,
               b_index: int = -1) -> None:
    """A vertical prism over a counter-clockwise outline: sides and a top (no bottom)."""
    n = len(outline)
    verts = [(x, y, z0) for x, y in outline] + [(x, y, z1) for x, y in outline]
    tris = []
    for i in range(n):
        j = (i + 1) % n
        tris += [(i, j, n + j), (i, n + j, n + i)]
    mb.add(verts, tris, label, side, b_index)
    top_verts = [(float(outline[:, 0].mean()), float(outline[:, 1].mean()), z1)] + [(x, y, z1) for x, y in outline]
    mb.add(top_verts, [(0, i + 1, (i + 1) % n + 1) for i in range(n)], label, top, b_index)


def _nse_from_props(b, props: dict, source) -> list[dict]:
    items = props.get("nse") or []
    if not isinstance(items, list):
        raise UserError(f"building {b.name!r}: 'nse' must be a list of objects", source)
    out = []
    for k, item in enumerate(items):
        try:
            kind = str(item.get("kind", "box"))
            centre = [float(v) for v in item.get("center_m", [0.0, 0.0])][:2]
            size = [float(v) for v in item["size_m"]]
            yaw = float(item.get("yaw_deg", 0.0))
        except (AttributeError, KeyError, TypeError, ValueError):
            raise UserError(f"building {b.name!r}: nse object {k} needs kind, center_m [e, n] and "
                            "size_m [width, length, height] in metres", source) from None
        if len(size) != 3 or min(size) <= 0:
            raise UserError(f"building {b.name!r}: nse object {k} size_m must be three positive numbers", source)
        if kind not in NSE_KINDS:
            raise UserError(f"building {b.name!r}: nse kind {kind!r} is not one of {', '.join(NSE_KINDS)}", source)
        out.append({"kind": kind, "center_m": centre, "size_m": size, "yaw_deg": yaw})
    return out


# kinds and sizes (width east, length north, height; metres) as on the demo site's roofs
_NSE_CATALOGUE = (
    ("water_tank", (2.0, 2.5), None, (1.6, 2.0), 0.3),
    ("ac_unit", (1.2, 1.5), (0.8, 1.0), (1.0, 1.1), 0.35),
    ("solar_panel", (4.0, 5.0), (2.0, 3.0), (0.4, 0.5), 0.2),
    ("vent", (0.8, 0.8), None, (1.2, 1.2), 0.15),
)
NSE_MARGIN_M = 0.8  # from the roof edge and between objects


def generated_nse(b, seed: int = 0) -> list[dict]:
    """Rooftop objects for a flat roof whose site entry lists none: about one per 120 m2 (1 to 8),
    kinds and sizes as on the demo site, boxes aligned with the longest edge, none touching the
    roof edge or each other. Deterministic for a given seed and building name."""
    if b.roof in ("gable", "hip") and _pitched_roof(b.footprint_enu, b.roof, b.height_m) is not None:
        return []
    rng = np.random.default_rng([seed, 29, int(_name_key(b.name) * 997)])
    fp = b.footprint_enu
    minx, miny, maxx, maxy = fp.bounds
    cx, cy = 0.5 * (minx + maxx), 0.5 * (miny + maxy)
    ring = np.asarray(fp.exterior.coords)[:, :2]
    edges = np.diff(ring, axis=0)
    e = edges[int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))]
    yaw = -math.degrees(math.atan2(e[1], e[0]))
    yaw = (yaw + 45.0) % 90.0 - 45.0  # the box's own symmetry: the smallest turn that aligns it
    weights = np.array([c[4] for c in _NSE_CATALOGUE])
    placed: list[Polygon] = []
    out = []
    for _ in range(int(np.clip(round(fp.area / 120.0), 1, 8))):
        kind, wr, lr, hr, _w = _NSE_CATALOGUE[int(rng.choice(len(_NSE_CATALOGUE), p=weights / weights.sum()))]
        w = float(rng.uniform(*wr))
        size = [w, w if lr is None else float(rng.uniform(*lr)), float(rng.uniform(*hr))]
        for _try in range(60):
            c = (float(rng.uniform(minx, maxx)), float(rng.uniform(miny, maxy)))
            poly = Polygon(_nse_outline(kind, c, size, yaw))
            if fp.buffer(-NSE_MARGIN_M).contains(poly) and all(poly.distance(q) > NSE_MARGIN_M for q in placed):
                placed.append(poly)
                out.append({"kind": kind, "center_m": [round(c[0] - cx, 3), round(c[1] - cy, 3)],
                            "size_m": [round(v, 3) for v in size], "yaw_deg": round(yaw, 3)})
                break
    return out


def load_nse_file(path: str | Path) -> dict[str, list[dict]]:
    """``--nse FILE``: JSON ``{"BUILDING": [{"kind", "center_m", "size_m", "yaw_deg"}, ...]}``."""
    from uvrsab_gcs.dataset import read_json_file

    obj = read_json_file(path, "NSE file")
    if not isinstance(obj, dict) or not all(isinstance(v, list) for v in obj.values()):
        raise UserError('NSE file must map building names to lists of objects: {"A": [{"kind": ...}]}', path)
    return obj


def _nse_items(b, props: dict, source, nse, seed: int) -> list[dict]:
    """The objects on one roof for the ``nse`` choice of ``build_world``."""
    if isinstance(nse, dict):
        return _nse_from_props(b, {"nse": nse.get(b.name, [])}, source)
    if nse == "none":
        return []
    if nse == "default" and "nse" not in props:
        return generated_nse(b, seed)
    return _nse_from_props(b, props, source)


def _add_nse(mb: _MeshBuilder, b_index: int, b, items: list[dict]) -> list[NSEObject]:
    minx, miny, maxx, maxy = b.footprint_enu.bounds
    cx, cy = 0.5 * (minx + maxx), 0.5 * (miny + maxy)
    out = []
    material = {"ac_unit": ("metal", "metal"), "water_tank": ("tank", "tank"), "solar_panel": ("metal", "solar"),
                "vent": ("metal", "metal"), "box": ("metal", "metal"), "cylinder": ("tank", "tank")}
    for item in items:
        centre = (cx + item["center_m"][0], cy + item["center_m"][1])
        outline = _nse_outline(item["kind"], centre, item["size_m"], item["yaw_deg"])
        poly = Polygon(outline)
        base = max(roof_height_at(b, x, y) for x, y in outline) if b.roof != "flat" else b.height_m
        height = item["size_m"][2]
        side, top = material[item["kind"]]
        _add_prism(mb, outline, base - 0.02, base + height, "nse", side, top, b_index)
        out.append(NSEObject(b.name, item["kind"], poly, height, base))
    return out


def _add_vegetation(mb: _MeshBuilder, v: Vegetation) -> None:
    import open3d as o3d

    sphere = o3d.geometry.TriangleMesh.create_icosahedron(1.0).subdivide_loop(2 if v.kind == "tree" else 1)
    dirs = np.asarray(sphere.vertices)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rng = mb.rng
    bump = np.zeros(len(dirs))
    for _ in range(6):  # a few random lobes make the crown irregular
        w = rng.normal(size=3)
        bump += rng.uniform(0.04, 0.09) * np.sin(dirs @ w * rng.uniform(2, 4) + rng.uniform(0, 6.3))
    r = v.crown_radius_m
    r_up = min(r * 0.85, 0.5 * v.height_m)
    centre_z = v.height_m - r_up
    pts = dirs * (1.0 + bump)[:, None] * np.array([r, r, r_up])
    pts += np.array([v.east_m, v.north_m, centre_z])
    pts[:, 2] = np.maximum(pts[:, 2], 0.05)
    green = (0.85 + 0.3 * rng.random(), 0.9 + 0.2 * rng.random(), 0.8 + 0.3 * rng.random())
    mb.add(pts, np.asarray(sphere.triangles), "vegetation", "leaves", tint=green)
    if v.kind == "tree" and centre_z > 0.3:
        a = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        trunk_r = 0.12 + 0.04 * r
        outline = np.column_stack([v.east_m + trunk_r * np.cos(a), v.north_m + trunk_r * np.sin(a)])
        _add_prism(mb, outline, 0.0, centre_z, "vegetation", "bark", "bark")


def _vegetation_from_features(features: list[dict], site: Site) -> list[Vegetation]:
    out = []
    for i, feat in enumerate(features):
        geom = (feat or {}).get("geometry") or {}
        props = (feat or {}).get("properties") or {}
        kind = props.get("kind")
        if geom.get("type") != "Point" or kind not in ("tree", "shrub"):
            continue
        try:
            lon, lat = float(geom["coordinates"][0]), float(geom["coordinates"][1])
            r = float(props.get("crown_radius_m", 2.5 if kind == "tree" else 0.8))
            h = float(props.get("height_m", 8.0 if kind == "tree" else 1.5))
        except (KeyError, TypeError, ValueError, IndexError):
            raise UserError(f"{kind} feature {i}: needs [lon, lat] and numeric crown_radius_m, height_m",
                            site.source) from None
        if r <= 0 or h <= 0:
            raise UserError(f"{kind} feature {i}: crown_radius_m and height_m must be positive", site.source)
        e, n, _ = site.frame.to_enu(lat, lon, site.frame.alt0_m)
        out.append(Vegetation(kind, float(e), float(n), r, h))
    return out


GAP_SHRUB_MAX_HEIGHT_M = 1.4  # below the in-between planner's lowest row (2 m)
GAP_VEGETATION_MAX_GAP_M = 20.0


def gap_vegetation(site: Site, seed: int = 0) -> list[Vegetation]:
    """Shrubs inside, and trees at both ends of, every adjacent pair's gap where they fit (the
    paper's vegetation problem), for a site file that has no tree or shrub Points of its own.
    Deterministic for a given seed; nothing is put where it would touch a footprint."""
    rng = np.random.default_rng([seed, 17])
    names = list(site.buildings)
    union = unary_union([b.footprint_enu for b in site.buildings.values()])
    out: list[Vegetation] = []

    def free(e: float, n: float, r: float) -> bool:
        disc = shapely.Point(e, n).buffer(r + 0.3)
        return not disc.intersects(union) and all(
            math.hypot(e - v.east_m, n - v.north_m) > r + v.crown_radius_m for v in out)

    for i, na in enumerate(names):
        for nb in names[i + 1:]:
            a, b = site.buildings[na], site.buildings[nb]
            if a.footprint_enu.distance(b.footprint_enu) >= GAP_VEGETATION_MAX_GAP_M:
                continue
            try:
                pair = facing_facades(a, b)
            except UserError:
                continue
            p0, p1 = pair.profile[0][0], pair.profile[-1][0]
            along = (p1 - p0) / max(float(np.hypot(*(p1 - p0))), 1e-9)
            half = 0.5 * pair.min_gap_m
            mid = lambda p, g: p + 0.5 * g * pair.normal_a  # noqa: E731 - a point on the centreline
            r_shrub = min(0.8, half - 0.4)
            if r_shrub >= 0.3:
                for f in (0.3, 0.7):
                    k = int(round(f * (len(pair.profile) - 1)))
                    c = mid(*pair.profile[k]) + along * rng.uniform(-0.5, 0.5)
                    r = r_shrub * rng.uniform(0.8, 1.0)
                    if free(c[0], c[1], r):
                        out.append(Vegetation("shrub", float(c[0]), float(c[1]), float(r),
                                              float(rng.uniform(1.0, GAP_SHRUB_MAX_HEIGHT_M))))
            for (p, g), sign in ((pair.profile[0], -1.0), (pair.profile[-1], 1.0)):
                # past the in-between run-out (3 m) and inside the frontal plane (8 m out), as on the demo
                r = float(rng.uniform(1.4, 1.8))
                c = mid(p, g) + sign * along * (3.0 + 1.25 * r + rng.uniform(0.0, 0.3))
                if free(c[0], c[1], r):
                    out.append(Vegetation("tree", float(c[0]), float(c[1]), r, float(rng.uniform(6.0, 9.0))))
    return out


# ---------------------------------------------------------------------------------------------
# ground


def _ground(mb: _MeshBuilder, site: Site, cell_m: float = 0.25):
    union = unary_union([b.footprint_enu for b in site.buildings.values()])
    minx, miny, maxx, maxy = union.bounds
    gx0, gy0, gx1, gy1 = minx - GROUND_MARGIN_M, miny - GROUND_MARGIN_M, maxx + GROUND_MARGIN_M, maxy + GROUND_MARGIN_M
    mb.add([(gx0, gy0, 0.0), (gx1, gy0, 0.0), (gx1, gy1, 0.0), (gx0, gy1, 0.0)], [(0, 1, 2), (0, 2, 3)],
           "ground", "grass")
    # material map near the buildings: paving apron, asphalt yard, grass beyond
    import cv2

    mx0, my0 = minx - 40.0, miny - 40.0
    w, h = int((maxx - minx + 80.0) / cell_m), int((maxy - miny + 80.0) / cell_m)
    gmap = np.full((h, w), MATERIAL_ID["grass"], np.uint8)

    def fill(geom, value):
        for part in getattr(geom, "geoms", [geom]):
            if part.is_empty:
                continue
            pts = ((np.asarray(part.exterior.coords)[:, :2] - (mx0, my0)) / cell_m).round().astype(np.int32)
            cv2.fillPoly(gmap, [pts], int(value))

    fill(union.buffer(9.0, join_style="mitre").simplify(0.5), MATERIAL_ID["asphalt"])
    fill(union.buffer(2.0, join_style="mitre"), MATERIAL_ID["paving"])
    return gmap.astype(np.int16), (mx0, my0), cell_m


# ---------------------------------------------------------------------------------------------
# the world


def build_world(site: Site, features: list[dict] | None = None, seed: int = 0,
                vegetation: str = "auto", nse: str | dict = "site") -> World:
    """The world for ``site``; ``features`` are the site file's GeoJSON features (for ``nse``
    and vegetation; a KML site has neither). ``vegetation``: ``auto`` (the file's tree and
    shrub Points, else ``gap_vegetation``) or ``none``. Deterministic for a given seed."""
    if vegetation not in ("auto", "none"):
        raise UserError(f"vegetation must be auto or none, not {vegetation!r}")
    # nse: "site" (the file's nse lists only), "default" (those, else generated_nse on flat roofs),
    # "none", or {building: [objects]} (an NSE file)
    nse_choice = nse
    if not isinstance(nse_choice, dict) and nse_choice not in ("site", "default", "none"):
        raise UserError(f"nse must be site, default, none or a mapping, not {nse_choice!r}")
    features = features or []
    props_by_name = {}
    for feat in features:
        props = (feat or {}).get("properties") or {}
        if ((feat or {}).get("geometry") or {}).get("type") in ("Polygon", "MultiPolygon") and "name" in props:
            props_by_name[str(props["name"]).strip()] = props
    rng = np.random.default_rng(seed)
    mb = _MeshBuilder(rng)
    facades: list[Facade] = []
    roof_built: dict[str, str] = {}
    eaves: dict[str, float] = {}
    nse: list[NSEObject] = []
    for bi, b in enumerate(site.buildings.values()):
        _add_building(mb, facades, bi, b, roof_built, eaves)
        items = _nse_items(b, props_by_name.get(b.name, {}), site.source, nse_choice, seed)
        nse += _add_nse(mb, bi, b, items)
    plants = _vegetation_from_features(features, site) if vegetation == "auto" else []
    if vegetation == "auto" and not plants:
        plants = gap_vegetation(site, seed)
    for v in plants:
        _add_vegetation(mb, v)
    gmap, gorigin, gcell = _ground(mb, site)
    arrays = mb.arrays()
    table = np.array([[f.length_m, f.bay_width_m, f.floor_height_m, f.wall_top_m, f.door_bay, f.key]
                      for f in facades], np.float32).reshape(-1, 6)
    return World(site=site, seed=seed, **arrays, facades=facades, nse=nse, vegetation=plants,
                 roof_built=roof_built, eave_m=eaves, ground_map=gmap, ground_map_origin_m=gorigin,
                 ground_map_cell_m=gcell, facade_table=table)


def load_world(path: str | Path, seed: int = 0, vegetation: str = "auto", nse: str | dict = "site") -> World:
    """Read a site file (GeoJSON with optional ``nse`` and tree/shrub Points, or KML) and build its world."""
    site = load_site(path)
    features = []
    if Path(path).suffix.lower() != ".kml":
        try:
            obj = json.loads(Path(path).read_text(encoding="utf-8-sig"))
            features = obj.get("features", []) if isinstance(obj, dict) else []
        except (UnicodeDecodeError, json.JSONDecodeError):
            features = []
    return build_world(site, features, seed, vegetation=vegetation, nse=nse)


def world_from_geojson(obj: dict, seed: int = 0, name: str = "site", vegetation: str = "auto",
                       nse: str | dict = "site") -> World:
    """The world for an in-memory site GeoJSON."""
    return build_world(site_from_geojson(obj, name=name), obj.get("features", []), seed, vegetation=vegetation,
                       nse=nse)


# ---------------------------------------------------------------------------------------------
# truth


def _triangle_plan_areas(world: World, mask: np.ndarray) -> np.ndarray:
    p = world.vertices[world.triangles[mask]].astype(float)
    d1, d2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    return 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def _ring(poly: Polygon) -> list[list[float]]:
    return [[round(float(x), 4), round(float(y), 4)] for x, y in np.asarray(poly.exterior.coords)[:, :2]]


def pair_gap_from_geometry(world: World, name_a: str, name_b: str) -> dict:
    """Gap between two buildings measured on the world's meshes: from points along A's facing
    facade (half-way up the lower eave), the distance to B's wall triangles."""
    import open3d as o3d

    site = world.site
    a, b = site.building(name_a), site.building(name_b)
    pair = facing_facades(a, b)
    names = world.building_names
    walls_b = (world.label == LABELS["facade"]) & (world.building == names.index(name_b))
    scene = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(world.vertices)
    mesh.triangle.indices = o3d.core.Tensor(world.triangles[walls_b])
    scene.add_triangles(mesh)
    z = 0.5 * min(world.eave_m[name_a], world.eave_m[name_b])
    pts = np.array([[p[0], p[1], z] for p, _ in pair.profile], np.float32)
    metres = scene.compute_distance(o3d.core.Tensor(pts)).numpy().astype(float)
    return {
        "buildings": [name_a, name_b],
        "facades": {name_a: [list(map(float, q)) for q in pair.edge_a],
                    name_b: [list(map(float, q)) for q in pair.edge_b]},
        "gap_m": float(metres.mean()), "min_gap_m": float(metres.min()), "max_gap_m": float(metres.max()),
        "profile": [{"at_enu": [float(x), float(y), float(zz)], "metres": float(m)}
                    for (x, y, zz), m in zip(pts, metres)],
    }


def wing_gaps_from_geometry(world: World, name: str) -> list[dict]:
    """The gaps between the facing wings of one concave building (``site.facing_wings``),
    measured on the mesh like ``pair_gap_from_geometry``: from points along the first wing's
    facade (half-way up the eave) to the triangles of the facing wing's facade."""
    import open3d as o3d

    b = world.site.building(name)
    bi = world.building_names.index(name)
    out = []
    for pair in facing_wings(b):
        e0, e1 = np.asarray(pair.edge_b[0]), np.asarray(pair.edge_b[1])
        match = [k for k, f in enumerate(world.facades) if f.building == name
                 and min(np.hypot(*(np.asarray(f.start_enu) - e0)) + np.hypot(*(np.asarray(f.end_enu) - e1)),
                         np.hypot(*(np.asarray(f.start_enu) - e1)) + np.hypot(*(np.asarray(f.end_enu) - e0))) < 1e-3]
        tris = (world.label == LABELS["facade"]) & (world.building == bi) & np.isin(world.facade, match)
        if not match or not tris.any():
            continue
        scene = o3d.t.geometry.RaycastingScene()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(world.vertices)
        mesh.triangle.indices = o3d.core.Tensor(world.triangles[tris])
        scene.add_triangles(mesh)
        z = 0.5 * world.eave_m[name]
        pts = np.array([[p[0], p[1], z] for p, _ in pair.profile], np.float32)
        metres = scene.compute_distance(o3d.core.Tensor(pts)).numpy().astype(float)
        out.append({
            "building": name,
            "facades": [[list(map(float, q)) for q in pair.edge_a], [list(map(float, q)) for q in pair.edge_b]],
            "normal_a": [float(v) for v in pair.normal_a],
            "gap_m": float(metres.mean()), "min_gap_m": float(metres.min()), "max_gap_m": float(metres.max()),
            "profile": [{"at_enu": [float(x), float(y), float(zz)], "metres": float(m)}
                        for (x, y, zz), m in zip(pts, metres)],
        })
    return out


def world_truth(world: World, pairs: list[tuple[str, str]] | None = None) -> dict:
    """``truth.json`` from the geometry: per building height, plan roof area (sum of the roof
    triangles' plan areas), footprints, NSE outlines and occupancy; per pair the facing facades
    and the gap profile. ``pairs`` defaults to every pair closer than ``PAIR_MAX_GAP_M``."""
    site = world.site
    names = world.building_names
    buildings = {}
    for bi, name in enumerate(names):
        b = site.buildings[name]
        roof_mask = (world.label == LABELS["roof"]) & (world.building == bi)
        roof_area = float(_triangle_plan_areas(world, roof_mask).sum())
        body = np.isin(world.label, (LABELS["roof"], LABELS["facade"])) & (world.building == bi)
        top = float(world.vertices[world.triangles[body]][..., 2].max())
        roof_poly = b.footprint_enu
        objs = [o for o in world.nse if o.building == name]
        covered = unary_union([o.footprint_enu for o in objs]).intersection(roof_poly) if objs else None
        occupancy = 100.0 * (covered.area if covered is not None else 0.0) / roof_area
        ring = _ring(roof_poly)
        lat, lon, _ = site.frame.to_wgs84(np.array([p[0] for p in ring]), np.array([p[1] for p in ring]), 0.0)
        buildings[name] = {
            "height_m": round(top, 4),
            "roof": world.roof_built[name],
            "eave_m": round(world.eave_m[name], 4),
            "roof_area_m2": round(roof_area, 4),
            "footprint_enu": ring,
            "footprint_wgs84": [[round(float(lo), 9), round(float(la), 9)] for lo, la in zip(lon, lat)],
            "nse": [{"kind": o.kind, "footprint_enu": _ring(o.footprint_enu), "area_m2": round(o.footprint_enu.area, 4),
                     "height_m": round(o.height_m, 4)} for o in objs],
            "nse_occupancy_pct": round(occupancy, 4),
        }
    if pairs is None:
        pairs = []
        for i, na in enumerate(names):
            for nb in names[i + 1:]:
                if site.buildings[na].footprint_enu.distance(site.buildings[nb].footprint_enu) < PAIR_MAX_GAP_M:
                    pairs.append((na, nb))
    out_pairs = []
    for na, nb in pairs:
        try:
            out_pairs.append(pair_gap_from_geometry(world, na, nb))
        except UserError:
            continue  # buildings that do not face each other have no gap
    wings = [w for name in names for w in wing_gaps_from_geometry(world, name)]
    return {"site": site.name, "frame": site.frame.as_dict(), "buildings": buildings, "pairs": out_pairs,
            "wings": wings}
