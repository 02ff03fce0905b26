"""Classical NSE detection without weights: what stands out of the roof, minus its shadows.

Inside the roof segment the roof surface is the majority: its colour is estimated robustly
(median and MAD of CIELAB on a smoothed image), and a pixel whose colour is far from it is a
candidate object. A cast shadow darkens the roof without changing its hue, so a pixel that is
darker than the roof by a shadow's factor (``shadow_ratio_range``: ambient light over full
light) with the roof's chroma is a shadow, not an object; a very dark object (a black water
tank) is darker than any shadow and stays. Two colour cues of solar panels (PV modules are blue to
neutral; roofs are tile-red, brown or grey) do not depend on the roof's spread, which a roof of
faces lit differently makes wide: a pixel bluer than both the roof and neutral grey
(``blue_margin``), and, on a coloured roof (median chroma at least ``neutral_roof_chroma``), a
pixel that keeps less than ``neutral_frac`` of the roof's chroma for its lightness while not
darker than a shadow. Morphology and a minimum area in square metres
(through the mosaic's metres per pixel) remove speckle; holes inside an object are filled.
When a height map above the roof plane is given (from the ``sfm`` stage's points), pixels more
than ``min_height_m`` above the roof are objects whatever their colour. A found region of 4 m2 or
more of tile or brick colour (red to yellow, chromatic) is roof of another tile (a dormer, an
annex), not an object; a solar array's outline is taken as a polygon around its found parts (its
edge pixels and the frames between modules read as roof), its minimum-area rectangle where the
parts fill most of it, grown by its frame (pixels off the roof's colour along its edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from uvrsab_gcs.image_masks import fill_holes


@dataclass
class ClassicalNseSettings:
    smooth_m: float = 0.02  # Gaussian sigma of the smoothing before the colour test
    colour_sigmas: float = 4.0  # robust sigmas from the roof's colour that make an object
    min_sigma: float = 3.0  # floor on the roof lightness's spread (CIELAB units)
    min_chroma_sigma: float = 1.5  # floor on the spread of a and b (a uniform roof's MAD can be 0)
    shadow_ratio_range: tuple[float, float] = (0.35, 0.85)  # lightness of a shadow over the lit roof
    shadow_chroma_sigmas: float = 3.0
    min_area_m2: float = 0.15
    open_m: float = 0.2  # parts narrower than this are not objects (slivers along the roof edge)
    close_m: float = 0.12
    edge_margin_m: float = 0.10  # the roof's own border (parapet, segmentation edge) is not an object
    min_height_m: float = 0.3
    blue_margin: float | None = 2.0  # CIELAB b below both the roof's and 0 (neutral) makes a panel; None: off
    neutral_roof_chroma: float | None = 4.0  # a roof this chromatic (CIELAB) has the neutral test; None: off
    neutral_frac: float = 0.35  # chroma per lightness kept, relative to the roof's, below which a pixel is neutral
    array_gap_m: float | None = 0.4  # gaps this wide between found parts are closed (an array's modules); None: off
    array_fill_frac: float = 0.5
    min_region_frac: float = 0.05
    face_clusters: int = 3  # colour clusters sought per roof for its faces; below 2: one face
    face_smooth_m: float = 0.5
    face_min_frac: float = 0.15  # a face holds at least this share of its roof
    face_min_step: float = 10.0  # CIELAB distance between two faces' colours
    face_hue_deg: float = 25.0
    face_open_m: float = 1.0  # a roof region with this share of the roof has its own colour statistics
    tile_region_m2: float | None = 4.0  # a region this large of tile colour is roof (a dormer, an annex); None: off
    tile_chroma: float = 10.0  # CIELAB chroma of tile colour (red to yellow hue: a > 0, b > 0)
    tile_panel_frac: float = 0.5  # ... unless this share of it has solar-panel colours
    outline_tolerance_m: float | None = 0.3  # a solar array's outline: a polygon this close to its found parts; None: off
    outline_min_m2: float = 4.0  # ... for arrays this large, of at least ``tile_panel_frac`` panel colours
    array_rect_fill: float | None = 0.8  # an array filling this share of its minimum-area rectangle is that rectangle; None: off
    array_edge_m: float | None = 0.2  # a solar array grows this far into pixels off the roof's colour (its frame); None: off
    array_edge_sigmas: float = 2.0  # ... pixels this many robust sigmas from the roof's colour


def _odd(px: float) -> int:
    k = max(1, int(round(px)))
    return k if k % 2 == 1 else k + 1


def roof_colour(lab: np.ndarray, roof: np.ndarray, s: ClassicalNseSettings) -> tuple[np.ndarray, np.ndarray]:
    """Median and robust spread (1.4826 MAD, floored) of the roof's CIELAB colour."""
    pix = lab[roof]
    med = np.median(pix, axis=0)
    mad = 1.4826 * np.median(np.abs(pix - med), axis=0)
    return med, np.maximum(mad, [s.min_sigma, s.min_chroma_sigma, s.min_chroma_sigma])


def roof_reference(lab: np.ndarray, roof: np.ndarray, inner: np.ndarray, mpp: float,
                   s: ClassicalNseSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel roof colour (median) and spread: each connected roof region (two roofs in one
    outline are of different tiles) its own, from its inner pixels, and within a region each face
    of the roof its own (see ``roof_faces``); a region too small for statistics takes the whole
    roof's. Also per pixel the colour distance (robust sigmas) to the nearest of its region's
    faces in colour: a dormer's face lit like the roof's other side is roof, not an object."""
    med0, spread0 = roof_colour(lab, inner, s)
    med = np.broadcast_to(med0, lab.shape).copy()
    spread = np.broadcast_to(spread0, lab.shape).copy()
    roof_like = np.zeros(lab.shape[:2], bool)
    n, regions = cv2.connectedComponents(roof.astype(np.uint8), connectivity=8)
    for k in range(1, n):
        part = regions == k if n > 2 else roof
        core = part & inner
        if core.sum() < max(50, s.min_region_frac * inner.sum()):
            continue
        faces = roof_faces(lab, part, core, mpp, s)
        if faces is None:
            med[part], spread[part] = roof_colour(lab, core, s)
            continue
        owner, masks = faces
        stats = [roof_colour(lab, face & core, s) for face in masks]
        for j, (fm, fs) in enumerate(stats):
            here = part & (owner == j)
            med[here], spread[here] = fm, fs
        roof_like[part] = same_material(lab[part], stats, s)
    return med, spread, roof_like


def same_material(pix: np.ndarray, stats: list[tuple[np.ndarray, np.ndarray]], s: ClassicalNseSettings) -> np.ndarray:
    """Pixels (N x 3 CIELAB) of a roof's material in any light between its faces' (a dormer's
    face, the roof's ridge in half light): within ``colour_sigmas`` of one of the faces, or with
    the main face's hue and chroma per lightness (``_compatible_face``) and a lightness between the
    darkest and the brightest face's."""
    out = np.zeros(len(pix), bool)
    for fm, fs in stats:
        out |= np.sqrt((((pix - fm) / fs) ** 2).sum(-1)) <= s.colour_sigmas
    lo = min(fm[0] - s.colour_sigmas * fs[0] for fm, fs in stats)
    hi = max(fm[0] + s.colour_sigmas * fs[0] for fm, fs in stats)
    return out | ((pix[:, 0] >= lo) & (pix[:, 0] <= hi) & _compatible_face(pix, stats[0][0], s))


def _compatible_face(c: np.ndarray, main: np.ndarray, s: ClassicalNseSettings) -> np.ndarray:
    """Colours (OpenCV CIELAB, ... x 3) of the main face's material in another light: the same hue
    (within ``face_hue_deg``) and chroma per lightness within a factor of two (neutral when the
    main face is neutral), not bluer than the main face and neutral grey (a solar array)."""
    c = np.asarray(c, np.float32)
    ab, ab0 = c[..., 1:] - 128.0, np.asarray(main[1:], np.float32) - 128.0
    ch, ch0 = np.hypot(ab[..., 0], ab[..., 1]), float(np.hypot(*ab0))
    neutral = s.neutral_roof_chroma or 4.0
    ok = np.ones(ch.shape, bool)
    if s.blue_margin is not None:
        ok &= ab[..., 1] >= min(0.0, float(ab0[1])) - s.blue_margin
    if ch0 < neutral:
        return ok & (ch < neutral)
    cos = (ab @ ab0) / np.maximum(ch * ch0, 1e-6)
    ratio = (ch / np.maximum(c[..., 0], 20.0)) / (ch0 / max(float(main[0]), 20.0))
    return ok & (cos > np.cos(np.radians(s.face_hue_deg))) & (ratio > 0.5) & (ratio < 2.0)


def roof_faces(lab: np.ndarray, part: np.ndarray, core: np.ndarray, mpp: float,
               s: ClassicalNseSettings) -> tuple[np.ndarray, list[np.ndarray]] | None:
    """The faces of one roof lit differently (a pitched roof's sunny and shaded sides): the roof's
    colours, smoothed over ``face_smooth_m``, in ``face_clusters`` k-means clusters; the largest
    is the main face, and a cluster holding at least ``face_min_frac`` of the roof whose colour is
    the main face's material in another light (``_compatible_face``) and differs from it by at
    least ``face_min_step`` (CIELAB) is a face too. Returns per pixel the index of the nearest
    face and the faces' masks, or None for a roof of one face."""
    if s.face_clusters < 2:
        return None
    sig = max(1.0, s.face_smooth_m / mpp)
    ys, xs = np.nonzero(part)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    pad = int(3 * sig)
    win = (slice(max(0, y0 - pad), y1 + pad), slice(max(0, x0 - pad), x1 + pad))
    w = core[win].astype(np.float32)
    num = cv2.GaussianBlur(lab[win] * w[..., None], (0, 0), sig)
    den = cv2.GaussianBlur(w, (0, 0), sig)[..., None]
    smooth = num / np.maximum(den, 1e-3)
    pix = smooth[core[win]]
    step = max(1, len(pix) // 20000)
    cv2.setRNGSeed(0)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)
    _, lab_k, centres = cv2.kmeans(np.ascontiguousarray(pix[::step]), s.face_clusters, None, crit, 3,
                                   cv2.KMEANS_PP_CENTERS)
    share = np.bincount(lab_k.ravel(), minlength=s.face_clusters) / len(lab_k)
    order = np.argsort(-share)
    main = centres[order[0]]
    faces = [order[0]]
    for j in order[1:]:
        if share[j] < s.face_min_frac or np.linalg.norm(centres[j] - main) < s.face_min_step:
            continue
        if _compatible_face(centres[j], main, s).item():
            faces.append(j)
    if len(faces) < 2:
        return None
    nearest = np.argmin(np.stack([((smooth - c) ** 2).sum(-1) for c in centres]), axis=0)
    k_open = _odd(s.face_open_m / mpp)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open))
    masks, dists = [], []
    for j in faces:
        m = ((nearest == j) & core[win]).astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
        if m.sum() < 0.5 * s.face_min_frac * core[win].sum():
            continue
        full = np.zeros(part.shape, bool)
        full[win] = m > 0
        masks.append(full)
        dists.append(cv2.distanceTransform((1 - m).astype(np.uint8), cv2.DIST_L2, 3))
    if len(masks) < 2:
        return None
    owner = np.zeros(part.shape, np.int32)
    owner[win] = np.argmin(np.stack(dists), axis=0)
    return owner, masks


def detect_classical(image_bgr: np.ndarray, roof: np.ndarray, m_per_px: float | None,
                     s: ClassicalNseSettings | None = None, height_above_roof_m: np.ndarray | None = None,
                     valid: np.ndarray | None = None) -> np.ndarray:
    """Boolean NSE mask (inside ``roof`` only). ``m_per_px`` None: sizes assume 2 cm pixels.
    ``valid``: pixels that hold image data (a mosaic's coverage); default all."""
    s = s or ClassicalNseSettings()
    roof = np.asarray(roof, bool)
    if valid is not None:
        roof = roof & np.asarray(valid, bool)
    if not roof.any():
        return np.zeros(roof.shape, bool)
    mpp = m_per_px or 0.02
    sigma_px = max(0.5, s.smooth_m / mpp)
    img = cv2.GaussianBlur(image_bgr, (0, 0), sigma_px)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    margin = _odd(2 * s.edge_margin_m / mpp)
    inner = cv2.erode(roof.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (margin, margin))) > 0
    if inner.sum() < 50:
        inner = roof
    med, spread, roof_like = roof_reference(lab, roof, inner, mpp, s)
    z = (lab - med) / spread
    dist = np.sqrt((z ** 2).sum(-1))
    chroma = np.sqrt((z[..., 1:] ** 2).sum(-1))
    ratio = lab[..., 0] / np.maximum(med[..., 0], 1.0)
    lo, hi = s.shadow_ratio_range
    shadow = (ratio >= lo) & (ratio <= hi) & (chroma < s.shadow_chroma_sigmas)
    panels = panel_like(lab, med, s) & inner
    objects = ((dist > s.colour_sigmas) & ~roof_like & ~shadow | panels) & inner
    by_height = np.zeros(objects.shape, bool)
    if height_above_roof_m is not None:
        by_height = (np.nan_to_num(height_above_roof_m, nan=0.0) > s.min_height_m) & inner & ~objects
        objects |= by_height
    m = objects.astype(np.uint8)
    k_open, k_close = _odd(s.open_m / mpp), _odd(s.close_m / mpp)
    if k_open > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open)))
    if k_close > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_close, k_close)))
    m = join_arrays(m, mpp, s)
    m = fill_holes(m).astype(np.uint8)
    min_px = s.min_area_m2 / (mpp * mpp)
    n, lab_img, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    keep &= ~tile_regions(lab, lab_img, stats, panels, mpp, s)
    found = keep[lab_img]
    arrays = array_outlines(np.where(by_height, 0, lab_img), stats, keep, panels, mpp, s)
    arrays = grow_arrays(arrays, (dist > s.array_edge_sigmas) & ~roof_like & ~shadow & inner, mpp, s)
    return (found | arrays) & roof


def grow_arrays(arrays: np.ndarray, off_roof: np.ndarray, mpp: float, s: ClassicalNseSettings) -> np.ndarray:
    """Solar arrays grown pixel by pixel, up to ``array_edge_m``, into the pixels next to them that
    are off the roof's colour (``off_roof``): a module's frame (light aluminium, or dark) at the
    array's edge is neither panel-coloured nor roof; the outline drawn around an array is its
    frame's outer edge."""
    if s.array_edge_m is None or not arrays.any():
        return arrays
    out = arrays.astype(np.uint8)
    allowed = (off_roof | arrays).astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    for _ in range(int(round(s.array_edge_m / mpp))):
        out = cv2.dilate(out, cross) & allowed
    return out > 0


def array_outlines(regions: np.ndarray, stats: np.ndarray, keep: np.ndarray, panels: np.ndarray, mpp: float,
                   s: ClassicalNseSettings) -> np.ndarray:
    """The outlines of solar arrays as polygons: a kept region of at least ``outline_min_m2`` with
    ``tile_panel_frac`` of panel colours is filled to its minimum-area rectangle where it fills
    ``array_rect_fill`` of it (modules are laid in rows and columns: the rectangle's missing
    share is edge modules and gaps the colour tests did not find), else to the polygon
    (Douglas-Peucker, tolerance ``outline_tolerance_m``) of its outer contour (``regions`` without the pixels only the height
    test found: its splats are not the array's edge). The pixels along an array's edge mix module
    and roof and fall below the colour tests, and the frames and gaps between modules read as
    roof, so the parts found lie a pixel or two inside the array's outline."""
    out = np.zeros(regions.shape, np.uint8)
    if s.outline_tolerance_m is None:
        return out > 0
    big = stats[:, cv2.CC_STAT_AREA] * mpp * mpp >= s.outline_min_m2
    for k in np.nonzero(keep & big)[0]:
        here = regions == k
        if panels[here].mean() < s.tile_panel_frac:
            continue
        box = panel_rectangle(here, panels, s)
        if box is not None:
            cv2.fillPoly(out, [box], 1)
        else:
            contours, _ = cv2.findContours(here.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.fillPoly(out, [cv2.approxPolyDP(max(contours, key=len), s.outline_tolerance_m / mpp, True)], 1)
    return out > 0


def panel_rectangle(region: np.ndarray, panels: np.ndarray, s: ClassicalNseSettings) -> np.ndarray | None:
    """The minimum-area rectangle (4 x 2 int32 corners) around a region's panel-coloured pixels
    (its modules; pixels joined to it by the closing are not the array's edge) when the region
    fills at least ``array_rect_fill`` of it; else None."""
    if s.array_rect_fill is None:
        return None
    ys, xs = np.nonzero(region & panels)
    if len(xs) < 3:
        return None
    box = np.round(cv2.boxPoints(cv2.minAreaRect(np.column_stack([xs, ys]).astype(np.float32)))).astype(np.int32)
    inside = np.zeros(region.shape, np.uint8)
    cv2.fillPoly(inside, [box], 1)
    return box if (region & (inside > 0)).sum() >= s.array_rect_fill * inside.sum() else None


def tile_regions(lab: np.ndarray, regions: np.ndarray, stats: np.ndarray, panels: np.ndarray, mpp: float,
                 s: ClassicalNseSettings) -> np.ndarray:
    """Per found region (``regions`` labels, ``stats`` from connectedComponentsWithStats): True
    where it is roof of another tile, not an object: at least ``tile_region_m2`` (larger than a
    brick chimney) with a median colour of tile or brick (red to yellow hue, CIELAB chroma at
    least ``tile_chroma``), under ``tile_panel_frac`` of it coloured like solar panels. Rooftop
    objects are metal, glass, solar modules or small chimneys; a dormer or annex of red tiles on
    a grey roof is its own roof."""
    n = len(stats)
    out = np.zeros(n, bool)
    if s.tile_region_m2 is None:
        return out
    big = np.nonzero(stats[:, cv2.CC_STAT_AREA] * mpp * mpp >= s.tile_region_m2)[0]
    for k in big[big > 0]:
        here = regions == k
        a, b = np.median(lab[here][:, 1:], axis=0) - 128.0
        out[k] = a > 0 and b > 0 and np.hypot(a, b) >= s.tile_chroma and panels[here].mean() < s.tile_panel_frac
    return out


def join_arrays(m: np.ndarray, mpp: float, s: ClassicalNseSettings) -> np.ndarray:
    """Modules of an array found one by one (the gaps between them read as roof) joined into the
    array: a closing over ``array_gap_m``, kept where the parts found fill at least
    ``array_fill_frac`` of the joined region (two objects far apart are not joined, a bridge
    between two near ones adds little)."""
    if s.array_gap_m is None:
        return m
    k = _odd(s.array_gap_m / mpp)
    if k <= 1:
        return m
    closed = fill_holes(cv2.morphologyEx(m, cv2.MORPH_CLOSE,
                                         cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))).astype(np.uint8)
    n, regions, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    found = np.bincount(regions[m > 0], minlength=n)
    ok = np.zeros(n, bool)
    ok[1:] = found[1:] >= s.array_fill_frac * stats[1:, cv2.CC_STAT_AREA]
    return np.where(ok[regions], closed, m).astype(np.uint8)


def panel_like(lab: np.ndarray, med: np.ndarray, s: ClassicalNseSettings) -> np.ndarray:
    """Pixels coloured like solar panels against this roof: bluer than the roof and than neutral
    grey, or (on a coloured roof) nearly neutral for their lightness and not in a shadow's range.
    ``lab``: OpenCV 8-bit CIELAB as float (a, b offset by 128); ``med``: the roof's median."""
    a, b, light = lab[..., 1] - 128.0, lab[..., 2] - 128.0, lab[..., 0]
    med = np.broadcast_to(med, lab.shape)
    out = np.zeros(lab.shape[:2], bool)
    if s.blue_margin is not None:
        out |= b < np.minimum(0.0, med[..., 2] - 128.0) - s.blue_margin
    ra, rb = med[..., 1] - 128.0, med[..., 2] - 128.0
    chroma = np.hypot(ra, rb)
    if s.neutral_roof_chroma is not None:
        coloured = chroma >= s.neutral_roof_chroma
        safe = np.maximum(chroma, 1e-6)
        kept = (a * ra + b * rb) / safe / np.maximum(light, 20.0)  # chroma along the roof's hue, per lightness
        lit = light >= s.shadow_ratio_range[1] * med[..., 0]
        out |= coloured & lit & (kept < s.neutral_frac * chroma / np.maximum(med[..., 0], 20.0))
    return out
