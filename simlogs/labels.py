"""Training data the project makes: labelled roof images with domain randomisation (issue 28 item 1).

``labelled_sample(seed, size_px)`` draws one aerial image and its labels, deterministically from the
seed: ``LABEL_CLASSES`` = other (ground, facade, trees, sky), roof (with dormers and skylights, as
the RID masks count them), NSE (solar arrays, water tanks, AC units, chimneys, vents, boxes). It is
a 2-D compositor, not the ray tracer in ``render``: the materials are the world's
(``textures.material_tile``, tinted and rescaled) plus flat membranes, gravel and coloured sheet
metal; what is randomised is what changes between roofs and flights:

* the scale, 0.02 to 0.3 m per pixel (log-uniform), and the view: nadir, or oblique (the facade
  swept between the footprint and the roof displaced by the tilt, then a keystone warp);
* footprints (rectangle, L, T, U; turned), one building or a street of them, the main one under
  the centre; a ground that looks like roof in places (roads with sidewalks and lane marks, yards
  and drives of concrete, gravel or tile-red paving, garden beds, cars);
  flat roofs (parapet or not) or gable roofs (two faces lit differently), roof colours and
  materials;
* rooftop objects of each kind in several layouts (solar arrays in rows and columns, framed or not,
  blue or black), their cast shadows at a random sun (azimuth, elevation 20 to 75 deg), the
  buildings' shadows on the ground, trees over the eaves;
* the camera: exposure, colour cast, haze, defocus and motion blur, sensor noise, JPEG 35 to 95.

The main building's roof (``main_roof``: its roof and objects, less what trees hide) is the truth a
roof segmenter seeded at the image centre is scored on. Nothing here reads a flight; nothing in
the pipeline reads this.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from .textures import TEXEL_M, material_tile

LABEL_CLASSES = ("other", "roof", "nse")
OTHER, ROOF, NSE = 0, 1, 2
M_PER_PX_RANGE = (0.02, 0.3)
TILE_PX = 512


@dataclass
class Sample:
    image_bgr: np.ndarray  # (H, W, 3) uint8
    labels: np.ndarray  # (H, W) uint8, LABEL_CLASSES
    main_roof: np.ndarray  # (H, W) bool: the main building's roof and its objects
    m_per_px: float
    oblique: bool


@functools.lru_cache(maxsize=64)
def _tile(name: str, variant: int) -> np.ndarray:
    return material_tile(name, seed=1000 + variant, size_px=TILE_PX)


def _texture(rng, name: str, mpp: float, shape, tint=None) -> np.ndarray:
    """A material tile at ``mpp`` metres per pixel over ``shape`` (H, W), float RGB 0..1, tinted."""
    t = _tile(name, int(rng.integers(3)))
    side = max(4, int(round(TILE_PX * TEXEL_M / mpp)))
    t = cv2.resize(t, (side, side), interpolation=cv2.INTER_AREA if side < TILE_PX else cv2.INTER_LINEAR)
    h, w = shape
    reps = (h // side + 2, w // side + 2)
    big = np.tile(t, (reps[0], reps[1], 1))
    oy, ox = int(rng.integers(side)), int(rng.integers(side))
    out = big[oy:oy + h, ox:ox + w]
    if tint is not None:
        out = out * np.asarray(tint, np.float32) / max(1e-3, float(np.mean(t)))
    return out


def _noise_field(rng, shape, cell_px: float, amp: float) -> np.ndarray:
    h, w = shape
    gh, gw = max(2, int(h / max(cell_px, 1)) + 2), max(2, int(w / max(cell_px, 1)) + 2)
    return amp * cv2.resize(rng.normal(0, 1, (gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)


def _roof_surface(rng, mpp: float, shape) -> np.ndarray:
    """One roof's surface, float RGB: a world material or a membrane, gravel or sheet of a random colour."""
    kind = rng.choice(["concrete", "tiles", "metal", "membrane", "gravel", "sheet"], p=[.22, .2, .12, .2, .14, .12])
    colour = rng.uniform(0.15, 0.9, 3).astype(np.float32)
    if rng.random() < 0.5:  # greys are most roofs
        colour = np.full(3, rng.uniform(0.2, 0.85), np.float32) * rng.uniform(0.92, 1.08, 3).astype(np.float32)
    if kind == "concrete":
        return _texture(rng, "roof_concrete", mpp, shape, colour if rng.random() < 0.3 else None)
    if kind == "tiles":
        tint = None if rng.random() < 0.5 else rng.uniform([0.25, 0.12, 0.08], [0.7, 0.45, 0.35]).astype(np.float32)
        return _texture(rng, "roof_tiles", mpp, shape, tint)
    if kind == "metal":
        return _texture(rng, "metal", mpp, shape, colour)
    base = np.broadcast_to(colour, (*shape, 3)).astype(np.float32)
    low = _noise_field(rng, shape, 3.0 / mpp, 0.05)[..., None]
    if kind == "gravel":
        grain = max(1.0, 0.03 / mpp)
        fine = _noise_field(rng, shape, grain, 0.12)[..., None] + rng.normal(0, 0.04, (*shape, 1)).astype(np.float32)
        return base * (1 + low + fine)
    if kind == "sheet":
        yy, xx = np.mgrid[:shape[0], :shape[1]]
        pitch = max(2.0, rng.uniform(0.2, 0.6) / mpp)
        ribs = (np.sin(2 * np.pi * (xx if rng.random() < 0.5 else yy) / pitch) > 0.8)[..., None]
        return base * (1 + low - 0.12 * ribs)
    return base * (1 + low + rng.normal(0, 0.015, (*shape, 1)).astype(np.float32))


def _footprint(rng, size_m: float) -> Polygon:
    """A rectangle, L, T or U of about ``size_m``, centred on 0, turned at random."""
    w, l = size_m * rng.uniform(0.5, 1.0), size_m
    shape = rng.choice(["rect", "L", "T", "U"], p=[0.45, 0.2, 0.15, 0.2])
    rect = box(-l / 2, -w / 2, l / 2, w / 2)
    if shape == "L":
        rect = rect.difference(box(rng.uniform(-0.1, 0.3) * l, rng.uniform(-0.1, 0.2) * w, l, w))
    elif shape == "T":
        cut = rng.uniform(0.2, 0.35) * l
        rect = rect.difference(box(-l, rng.uniform(0, 0.25) * w, -cut, w)).difference(
            box(cut, rng.uniform(0, 0.25) * w, l, w))
    elif shape == "U":
        rect = rect.difference(box(-rng.uniform(0.12, 0.3) * l, rng.uniform(-0.2, 0.1) * w, rng.uniform(0.12, 0.3) * l, w))
    rect = max(getattr(rect, "geoms", [rect]), key=lambda g: g.area)
    return affinity.rotate(rect, rng.uniform(0, 180), origin=(0, 0))


def _px(poly, origin, mpp: float) -> list[np.ndarray]:
    """A shapely polygon (metres, y up) as OpenCV int32 rings (x right, y down, 4x fixed point)."""
    out = []
    for g in getattr(poly, "geoms", [poly]):
        if g.is_empty:
            continue
        xy = np.asarray(g.exterior.coords)
        out.append(np.round(((xy - origin) * [1, -1] / mpp) * 4).astype(np.int32))
    return out


def _fill(mask_shape, poly, origin, mpp) -> np.ndarray:
    m = np.zeros(mask_shape, np.uint8)
    rings = _px(poly, origin, mpp)
    if rings:
        cv2.fillPoly(m, rings, 1, shift=2)
    return m > 0


def _nse_items(rng, roof_poly: Polygon, flat: bool, axis_deg: float, mpp: float):
    """Objects on one roof: (polygon in metres, kind, height m, colour RGB or texture name)."""
    items = []
    area = roof_poly.area
    inner = roof_poly.buffer(-0.6)
    if inner.is_empty:
        return items
    n = int(rng.poisson(max(0.5, area / (40 if flat else 90)))) + (1 if rng.random() < 0.6 else 0)
    minx, miny, maxx, maxy = inner.bounds
    taken = []
    for _ in range(min(n, 14) * 4):
        if len(items) >= min(n, 14):
            break
        kind = rng.choice(["solar", "tank", "ac", "chimney", "vent", "box"],
                          p=[.3, .15, .2, .12, .13, .1] if flat else [.45, 0, .05, .3, .15, .05])
        c = np.array([rng.uniform(minx, maxx), rng.uniform(miny, maxy)])
        yaw = axis_deg + (0 if rng.random() < 0.8 else rng.uniform(0, 90))
        if kind == "solar":
            rows, cols = int(rng.integers(1, 5)), int(rng.integers(1, 9))
            mw, ml = (1.0, 1.7) if rng.random() < 0.5 else (1.7, 1.0)
            gap = rng.uniform(0.02, 0.3)
            poly = box(0, 0, cols * (mw + gap), rows * (ml + gap))
            poly = affinity.translate(poly, -poly.bounds[2] / 2, -poly.bounds[3] / 2)
            height = rng.uniform(0.05, 0.5)
            look = ("solar", rows, cols, gap)
        elif kind in ("tank", "vent"):
            r = rng.uniform(0.5, 1.3) if kind == "tank" else rng.uniform(0.08, 0.3)
            poly = Polygon([(r * np.cos(a), r * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)])
            height = rng.uniform(1.0, 2.2) if kind == "tank" else rng.uniform(0.3, 1.2)
            look = ("flat", rng.choice([[0.1, 0.1, 0.11], [0.85, 0.85, 0.82], [0.2, 0.35, 0.65], [0.55, 0.55, 0.55]]))
        else:
            s = {"ac": (rng.uniform(0.7, 1.6), rng.uniform(0.5, 1.0)), "chimney": (rng.uniform(0.35, 1.0),) * 2,
                 "box": (rng.uniform(1.2, 4.0), rng.uniform(1.0, 3.0))}[kind]
            poly = box(-s[0] / 2, -s[1] / 2, s[0] / 2, s[1] / 2)
            height = {"ac": rng.uniform(0.6, 1.2), "chimney": rng.uniform(0.6, 1.8), "box": rng.uniform(1.0, 2.8)}[kind]
            look = ("brick",) if kind == "chimney" and rng.random() < 0.6 else (
                "flat", rng.uniform(0.5, 0.92, 1).repeat(3) * rng.uniform(0.93, 1.07, 3) if kind != "box"
                else rng.uniform(0.3, 0.9, 3))
        poly = affinity.translate(affinity.rotate(poly, yaw, origin=(0, 0)), *c)
        if not inner.contains(poly) or any(poly.buffer(0.3).intersects(t) for t in taken):
            continue
        taken.append(poly)
        items.append((poly, kind, height, look))
    return items


def _paint_object(rng, img, poly, look, origin, mpp, shape) -> np.ndarray:
    """Paint one object into ``img`` (float RGB); its pixels (bool mask)."""
    m = _fill(shape, poly, origin, mpp)
    if not m.any():
        return m
    ys, xs = np.nonzero(m)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    sub, part = m[y0:y1, x0:x1], img[y0:y1, x0:x1]
    bshape = sub.shape
    if look[0] == "solar":
        cell = np.array(rng.choice([[0.08, 0.12, 0.28], [0.05, 0.05, 0.07], [0.12, 0.16, 0.3]]), np.float32)
        part[sub] = _texture(rng, "solar", mpp, bshape, cell * rng.uniform(0.8, 1.5))[sub]
        if look[3] > 0.08:  # light frames round the array
            edge = cv2.morphologyEx(sub.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
            part[edge & sub] = rng.uniform(0.5, 0.85)
    elif look[0] == "brick":
        part[sub] = _texture(rng, "brick", mpp, bshape)[sub]
    else:
        col = np.asarray(look[1], np.float32)
        part[sub] = col * (1 + _noise_field(rng, bshape, 0.3 / mpp, 0.04)[sub][:, None])
        if rng.random() < 0.5:  # a fan or lid: a dark disc in the middle
            c = np.asarray(poly.centroid.coords[0])
            r = 0.3 * np.sqrt(poly.area)
            disc = _fill(shape, Polygon([(c[0] + r * np.cos(a), c[1] + r * np.sin(a))
                                         for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)]), origin, mpp)
            img[disc & m] *= 0.4
    return m


def _shadow(poly: Polygon, height_m: float, sun_az: float, sun_el: float) -> Polygon:
    """The shadow an upright prism casts on the plane below it: its footprint swept along the sun."""
    d = height_m / np.tan(np.radians(sun_el))
    dx, dy = -d * np.sin(np.radians(sun_az)), -d * np.cos(np.radians(sun_az))
    moved = affinity.translate(poly, dx, dy)
    return unary_union([poly, moved, unary_union([poly, moved]).convex_hull]).convex_hull if poly.area < 50 else \
        unary_union([affinity.translate(poly, dx * t, dy * t) for t in np.linspace(0, 1, 6)])


def _scene_buildings(rng, extent_m: float):
    size = float(np.clip(extent_m * rng.uniform(0.35, 1.3), 5.0, 60.0))
    main = affinity.translate(_footprint(rng, size), *rng.uniform(-0.1, 0.1, 2) * extent_m)
    out = [main]
    for _ in range(int(rng.integers(0, 4 + int(extent_m / 8)))):
        fp = _footprint(rng, float(np.clip(extent_m * rng.uniform(0.2, 0.8), 4.0, 50.0)))
        fp = affinity.translate(fp, *rng.uniform(-0.8, 0.8, 2) * extent_m)
        if all(not fp.buffer(1.0).intersects(o) for o in out):
            out.append(fp)
    return out


def _ground(rng, mpp, shape) -> np.ndarray:
    kind = rng.choice(["grass", "asphalt", "paving", "soil"])
    if kind == "soil":
        col = rng.uniform([0.3, 0.25, 0.15], [0.6, 0.5, 0.35]).astype(np.float32)
        return col * (1 + _noise_field(rng, shape, 2.0 / mpp, 0.15)[..., None])
    return _texture(rng, kind, mpp, shape, None if rng.random() < 0.7 else rng.uniform(0.2, 0.6, 3))


def _ground_clutter(rng, img, mpp, origin, shape, extent):
    """What a real ground holds that looks like roof (all label ``other``): roads with their
    sidewalks and lane marks, paved yards, driveways and terraces of concrete, gravel or tile-red
    paving, garden beds, cars."""
    def rect(c, length, width, ang):
        return affinity.translate(affinity.rotate(box(-length / 2, -width / 2, length / 2, width / 2), ang,
                                                  origin=(0, 0)), *c)

    def paint(poly, tex):
        m = _fill(shape, poly, origin, mpp)
        img[m] = tex[m]
        return m

    for _ in range(int(rng.poisson(0.4 + extent / 40))):  # roads
        c, ang, width = rng.uniform(-0.5, 0.5, 2) * extent, rng.uniform(0, 180), rng.uniform(4, 10)
        walk = rng.uniform(1.2, 3.0)
        paint(rect(c, 4 * extent, width + 2 * walk, ang), _texture(rng, "paving", mpp, shape))
        paint(rect(c, 4 * extent, width, ang), _texture(rng, "asphalt", mpp, shape, rng.uniform(0.2, 0.45) * np.ones(3)))
        if rng.random() < 0.6:
            dash = unary_union([rect(c + np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))]) * t, 3.0, 0.15, ang)
                                for t in np.arange(-2 * extent, 2 * extent, 6.0)])
            img[_fill(shape, dash, origin, mpp)] = rng.choice([[0.9, 0.9, 0.88], [0.85, 0.75, 0.3]])
    for _ in range(int(rng.poisson(1 + extent / 12))):  # yards, drives, terraces, beds
        c = rng.uniform(-0.6, 0.6, 2) * extent
        poly = rect(c, rng.uniform(2, 15), rng.uniform(2, 10), rng.uniform(0, 180))
        kind = rng.choice(["paving", "roof_concrete", "gravel", "roof_tiles", "soil", "grass"])
        if kind == "gravel":
            tex = np.full((*shape, 3), rng.uniform(0.45, 0.8), np.float32) * (1 + _noise_field(
                rng, shape, max(1.0, 0.03 / mpp), 0.12)[..., None])
        elif kind == "soil":
            tex = rng.uniform([0.3, 0.22, 0.12], [0.55, 0.45, 0.3]).astype(np.float32) * (
                1 + _noise_field(rng, shape, 0.5 / mpp, 0.2)[..., None])
        else:
            tex = _texture(rng, kind, mpp, shape, None if rng.random() < 0.6 else rng.uniform(0.25, 0.8, 3))
        paint(poly, tex)
    for _ in range(int(rng.poisson(extent / 8))):  # cars
        c = rng.uniform(-0.6, 0.6, 2) * extent
        ang = rng.uniform(0, 180)
        col = rng.uniform(0.05, 0.95, 3) if rng.random() < 0.4 else np.full(3, rng.choice([0.08, 0.5, 0.9]))
        img[_fill(shape, rect(c, 4.4, 1.8, ang), origin, mpp)] = col
        glass = rect(c + 0.5 * np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang))]), 1.4, 1.5, ang)
        img[_fill(shape, glass, origin, mpp)] = 0.12


def _camera(rng, img: np.ndarray, mpp: float) -> np.ndarray:
    """Exposure, colour cast, haze, blur, noise, JPEG: float RGB 0..1 in, uint8 BGR out."""
    img = np.clip(img * rng.uniform(0.7, 1.3) * rng.uniform(0.9, 1.1, 3), 0, 1) ** rng.uniform(0.8, 1.25)
    if rng.random() < 0.4:
        h = rng.uniform(0.05, 0.35)
        img = img * (1 - h) + h * rng.uniform(0.6, 0.9, 3)
    bgr = (np.clip(img, 0, 1)[..., ::-1] * 255).astype(np.uint8)
    if rng.random() < 0.5:
        bgr = cv2.GaussianBlur(bgr, (0, 0), rng.uniform(0.4, 1.6))
    if rng.random() < 0.2:
        k = int(rng.integers(3, 8))
        kern = np.zeros((k, k), np.float32)
        kern[k // 2] = 1.0 / k
        rot = cv2.getRotationMatrix2D((k / 2 - 0.5, k / 2 - 0.5), rng.uniform(0, 180), 1.0)
        bgr = cv2.filter2D(bgr, -1, cv2.warpAffine(kern, rot, (k, k)) / max(1e-6, cv2.warpAffine(kern, rot, (k, k)).sum()))
    noisy = bgr.astype(np.float32) + rng.normal(0, rng.uniform(0, 6), bgr.shape).astype(np.float32)
    bgr = np.clip(noisy, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(35, 96))])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def labelled_sample(seed: int, size_px: tuple[int, int] = (256, 256), m_per_px: float | None = None,
                    oblique: bool | None = None) -> Sample:
    """One labelled image (see the module's doc); ``size_px`` (width, height)."""
    rng = np.random.default_rng([28, int(seed)])
    w, h = size_px
    mpp = float(m_per_px or np.exp(rng.uniform(*np.log(M_PER_PX_RANGE))))
    obl = bool(rng.random() < 0.35) if oblique is None else bool(oblique)
    pad = 0.25 if obl else 0.0  # oblique: drawn larger, then keystoned down
    W, H = int(w * (1 + pad)), int(h * (1 + pad))
    shape = (H, W)
    origin = np.array([-W / 2 * mpp, H / 2 * mpp])
    img = _ground(rng, mpp, shape)
    lab = np.zeros(shape, np.uint8)
    main = np.zeros(shape, bool)
    sun_az, sun_el = rng.uniform(0, 360), rng.uniform(20, 75)
    shade = rng.uniform(0.35, 0.75)
    tilt_px = np.zeros(2)
    if obl:
        ang = rng.uniform(0, 2 * np.pi)
        tilt_px = np.array([np.cos(ang), np.sin(ang)]) * np.tan(np.radians(rng.uniform(15, 45)))
    extent = max(W, H) * mpp
    _ground_clutter(rng, img, mpp, origin, shape, extent)
    buildings = _scene_buildings(rng, extent)
    for k, fp in enumerate(buildings):
        height = rng.uniform(3, 20)
        sh = _fill(shape, _shadow(fp, height, sun_az, sun_el), origin, mpp) & (lab == OTHER)
        img[sh] *= shade
        shift = tilt_px * height
        shift *= min(1.0, 0.25 * extent / max(1e-6, float(np.hypot(*shift))))  # the roof stays in view
        roof_poly = affinity.translate(fp, *shift)
        if obl:
            walls = unary_union([affinity.translate(fp, *(shift * t)) for t in np.linspace(0, 1, 8)])
            wall = _fill(shape, walls, origin, mpp) & ~_fill(shape, roof_poly, origin, mpp)
            facade = _texture(rng, str(rng.choice(["brick", "plaster_warm", "plaster_grey"])), mpp, shape)
            img[wall] = facade[wall] * rng.uniform(0.5, 1.0)
            lab[wall] = OTHER
        _paint_roof(rng, img, lab, roof_poly, mpp, origin, shape, sun_az, sun_el, shade)
        if k == 0:
            main = _fill(shape, roof_poly, origin, mpp)
    _trees(rng, img, lab, mpp, origin, shape, extent, sun_az, sun_el, shade)
    main &= lab != OTHER
    if obl:
        img, lab, main = _keystone(rng, img, lab, main, (w, h))
    return Sample(_camera(rng, img, mpp), lab, main, mpp, obl)


def _paint_roof(rng, img, lab, roof_poly, mpp, origin, shape, sun_az, sun_el, shade):
    roof = _fill(shape, roof_poly, origin, mpp)
    surf = _roof_surface(rng, mpp, shape)
    flat = rng.random() < 0.6
    rect = roof_poly.minimum_rotated_rectangle
    xy = np.asarray(rect.exterior.coords)[:4]
    edges = xy[1:] - xy[:-1]
    long_edge = edges[np.argmax(np.hypot(*edges[:3].T))]
    axis_deg = float(np.degrees(np.arctan2(long_edge[1], long_edge[0])))
    if not flat:  # a gable: the two sides of the ridge lit differently
        c = np.asarray(roof_poly.centroid.coords[0])
        nrm = np.array([-np.sin(np.radians(axis_deg)), np.cos(np.radians(axis_deg))])
        yy, xx = np.mgrid[:shape[0], :shape[1]]
        mx, my = origin[0] + (xx + 0.5) * mpp, origin[1] - (yy + 0.5) * mpp
        side = ((mx - c[0]) * nrm[0] + (my - c[1]) * nrm[1]) > 0
        surf = surf * np.where(side, rng.uniform(0.55, 1.0), rng.uniform(0.85, 1.25))[..., None]
    img[roof] = surf[roof]
    lab[roof] = ROOF
    if flat and rng.random() < 0.6:  # a parapet
        band = roof & ~_fill(shape, roof_poly.buffer(-rng.uniform(0.15, 0.5)), origin, mpp)
        img[band] = img[band] * rng.uniform(0.6, 1.4)
    if not flat and rng.random() < 0.4:  # dormers and skylights: roof, as RID counts them
        for _ in range(int(rng.integers(1, 4))):
            d = affinity.rotate(box(-1, -0.8, 1, 0.8), axis_deg, origin=(0, 0))
            d = affinity.translate(d, *np.asarray(roof_poly.representative_point().coords[0]) + rng.normal(0, 2, 2))
            dm = _fill(shape, d, origin, mpp) & roof
            img[dm] = img[dm] * rng.uniform(0.4, 1.3) if rng.random() < 0.5 else np.float32([0.15, 0.18, 0.22])
    items = _nse_items(rng, roof_poly, flat, axis_deg, mpp)
    for poly, _kind, height, _look in items:
        sh = _fill(shape, _shadow(poly, height, sun_az, sun_el), origin, mpp) & roof & (lab == ROOF)
        img[sh] *= shade
    for poly, _kind, _height, look in items:
        lab[_paint_object(rng, img, poly, look, origin, mpp, shape) & roof] = NSE


def _trees(rng, img, lab, mpp, origin, shape, extent, sun_az, sun_el, shade):
    for _ in range(int(rng.poisson(1.5 * min(1.0, extent / 30.0)))):
        r = rng.uniform(1.5, 5.0) * min(1.0, extent / 20.0)
        c = rng.uniform(-0.6, 0.6, 2) * extent
        pts = [(c[0] + r * rng.uniform(0.7, 1.1) * np.cos(a), c[1] + r * rng.uniform(0.7, 1.1) * np.sin(a))
               for a in np.linspace(0, 2 * np.pi, 14, endpoint=False)]
        crown = Polygon(pts).buffer(0)
        sh = _fill(shape, _shadow(crown, rng.uniform(3, 12), sun_az, sun_el), origin, mpp)
        m = _fill(shape, crown, origin, mpp)
        img[sh & ~m] *= shade
        img[m] = _texture(rng, "leaves", mpp, shape)[m] * rng.uniform(0.7, 1.4)
        lab[m] = OTHER


def _keystone(rng, img, lab, main, size_px):
    """An oblique camera's perspective: the drawn square to a trapezoid, cropped to ``size_px``."""
    H, W = lab.shape
    w, h = size_px
    k = rng.uniform(0.6, 0.95)
    src = np.float32([[0, 0], [W, 0], [W, H], [0, H]])
    dx = (1 - k) * w / 2
    dst = np.float32([[-dx, 0], [w + dx, 0], [w, h], [0, h]]) if rng.random() < 0.5 else \
        np.float32([[0, 0], [w, 0], [w + dx, h], [-dx, h]])
    M = cv2.getPerspectiveTransform(src, dst)
    img = cv2.warpPerspective(img, M, (w, h), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REFLECT)
    lab = cv2.warpPerspective(lab, M, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
    main = cv2.warpPerspective(main.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST) > 0
    return img, lab, main
