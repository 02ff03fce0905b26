"""The facing surfaces of two buildings (or two wings) and the gap between them.

Geometry in the gap's own frame: ``n`` is the horizontal unit vector from side A towards side
B, ``u = z x n`` runs along the facades, ``s = p . n`` is a point's position across the gap.

* ``split_at_gap`` cuts the points of a pair into A and B at the widest empty band across
  ``n`` (the gap as the cloud shows it; the footprints only say roughly where to look).
* ``wall_plane`` slices a side parallel to the plane of interest (slabs of constant ``s``),
  RANSACs a vertical plane per slice and keeps the one nearest the other side among those with
  the most inliers and a normal along ``n``: the facing wall (in-between and frontal flights
  see it, a nadir flight often does near the image edges).
* ``edge_position`` finds a boundary that is seen as the end of a surface (a roof edge from
  above, a facade corner from the front): where the point count across ``s`` would reach zero
  if the surface's density stayed uniform up to its edge. Unlike the outermost point it is
  biased neither by the point spacing nor by noise.
* ``measure_gap`` puts them together: the direction from the facing planes, distances at
  ``samples`` places along the overlap (L1..Ln), each from the local wall offsets (or edges).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uvrsab_gcs.settings_fields import setting


class GapError(ValueError):
    """Nothing measurable: the reason and what to try."""


@dataclass
class SidePlane:
    """A facing boundary of one side: ``normal`` (unit, horizontal, pointing to the other
    side), ``offset_m`` (``p . normal`` on the plane), the supporting points' indices."""

    normal: np.ndarray  # (2,)
    offset_m: float
    inliers: np.ndarray  # indices into the side's points
    rms_m: float
    kind: str  # wall | edge
    ghost_m: float = 0.0  # a parallel copy of the wall this far behind it (SfM models that disagree)
    from_pixels: bool = False  # an edge whose offset was found in the frames' pixels (distance.edges)


@dataclass
class GapMeasurement:
    n: np.ndarray  # (2,) A -> B
    distances: list[dict]  # label, metres, at_enu
    planes: dict[str, SidePlane]  # "a", "b"
    fit_sigma_m: float
    axis: str  # along | up: where the places L1..Ln are spread; apart: one place between boundaries that share no stretch
    notes: list[str] = field(default_factory=list)

    @property
    def metres(self) -> np.ndarray:
        return np.array([d["metres"] for d in self.distances])


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)[:2]
    return v / max(float(np.hypot(*v)), 1e-12)


def perp(n: np.ndarray) -> np.ndarray:
    """``u = z x n``: along the facades."""
    return np.array([-n[1], n[0]])


# ---------------------------------------------------------------------------------------------
# splitting a pair


def split_at_gap(points: np.ndarray, n: np.ndarray, lo_m: float, hi_m: float, bin_m: float = 0.1,
                 min_height_m: float | None = None) -> tuple[float, float]:
    """(split position, empty width) along ``n``: the centre of the widest run of (nearly)
    empty bins of ``s = p . n`` between ``lo_m`` and ``hi_m`` with points on both sides. ``min_height_m`` ignores low
    points (shrubs left in the gap)."""
    pts = points if min_height_m is None else points[points[:, 2] > min_height_m]
    s = pts[:, :2] @ n
    s = s[(s >= lo_m) & (s <= hi_m)]
    if hi_m - lo_m < 2 * bin_m:
        raise GapError("the search window for the gap is empty")
    edges = np.arange(lo_m, hi_m + bin_m, bin_m)
    hist, edges = np.histogram(s, bins=edges)
    full = hist[hist > 0]
    limit = max(1, int(0.02 * np.median(full))) if len(full) else 1
    empty = hist <= limit
    best, start = (0, 0), None
    for k, e in enumerate(np.append(empty, False)):
        if e and start is None:
            start = k
        elif not e and start is not None:
            inside = start > 0 and k < len(empty)  # a gap has points on both sides, not a window end
            if inside and k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    width = (best[1] - best[0]) * bin_m
    centre = 0.5 * (edges[best[0]] + edges[best[1]])
    return float(centre), float(width)


# ---------------------------------------------------------------------------------------------
# walls


def _line_ransac(xy: np.ndarray, tol_m: float, rng: np.random.Generator, iterations: int = 200):
    """Best 2D line (unit normal, offset) by inlier count; ``xy`` at most a few thousand points."""
    if len(xy) < 2:
        return None
    i = rng.integers(0, len(xy), size=(iterations, 2))
    d = xy[i[:, 1]] - xy[i[:, 0]]
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 1e-6
    if not ok.any():
        return None
    nrm = np.column_stack([-d[ok, 1], d[ok, 0]]) / length[ok, None]
    off = np.einsum("ij,ij->i", nrm, xy[i[ok, 0]])
    counts = (np.abs(xy @ nrm.T - off) < tol_m).sum(axis=0)
    k = int(np.argmax(counts))
    return nrm[k], float(off[k]), int(counts[k])


def _parallel_copy(xy: np.ndarray, normal: np.ndarray, off: float, inl: np.ndarray, tol_m: float,
                   ghost_m: float, z: np.ndarray, min_share: float = 0.3):
    """(separation, indices) of a parallel copy of the plane up to ``ghost_m`` behind it, with
    at least ``min_share`` of its points, along the same stretch and height of wall (a roof
    seen edge-on behind a wall is no copy); None without one."""
    t = xy @ perp(normal)
    lo, hi = np.quantile(t[inl], [0.02, 0.98])
    d = xy @ normal - off
    behind = np.nonzero((d < -3 * tol_m) & (d > -ghost_m) & (t >= lo) & (t <= hi))[0]
    if len(behind) < min_share * len(inl):
        return None
    hist, edges = np.histogram(d[behind], bins=np.arange(-ghost_m, -3 * tol_m + tol_m, tol_m))
    k = int(np.argmax(hist))
    centre = 0.5 * (edges[k] + edges[k + 1])
    near = behind[np.abs(d[behind] - centre) < tol_m]
    if len(near) < min_share * len(inl) or not fills_plane(np.column_stack([t[near], z[near]]), 0.5):
        return None  # too few, or not a wall (a roof seen edge-on behind the wall, a strip)
    return float(-np.median(d[near])), near


def _fit_vertical_plane(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares line through ``xy``: (unit normal, offset)."""
    c = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - c, full_matrices=False)
    normal = vt[1]
    return normal, float(normal @ c)


def fills_plane(uv: np.ndarray, min_fill: float = 0.25) -> bool:
    """True when in-plane coordinates ``uv`` (N, 2) cover their bounding box like a surface
    (a wall, a roof) rather than trace a curve (the cut through a round object): the share of
    occupied cells, on a grid of cells twice the mean point spacing."""
    if len(uv) < 10:
        return False
    lo, hi = np.quantile(uv, 0.05, axis=0), np.quantile(uv, 0.95, axis=0)  # a few far points do not count
    uv = uv[np.all((uv >= lo) & (uv <= hi), axis=1)]
    span = hi - lo
    area = max(float(span[0] * span[1]), 1e-9)
    cell = 2.0 * math.sqrt(area / max(len(uv), 1))
    if cell <= 0 or len(uv) < 10:
        return False
    shape = np.maximum(np.ceil(span / cell).astype(int), 1)
    keys = np.minimum(((uv - lo) / cell).astype(int), shape - 1)
    occupied = len(np.unique(keys[:, 0] * shape[1] + keys[:, 1]))
    return occupied >= min_fill * shape[0] * shape[1]


def wall_plane(points: np.ndarray, n: np.ndarray, slice_m: float = 0.6, search_m: float = 8.0,
               tol_m: float = 0.05, max_angle_deg: float = 20.0, min_points: int = 60,
               min_extent_m: float = 1.0, keep_share: float = 0.3, ghost_m: float = 0.6,
               seed: int = 0) -> SidePlane | None:
    """The facing wall of a side whose boundary is at the largest ``s = p . n`` (see the module
    docstring), or None when no slice holds a vertical plane along ``n``."""
    if len(points) < min_points:
        return None
    rng = np.random.default_rng(seed)
    xy = points[:, :2]
    s = xy @ n
    top = float(np.quantile(s, 0.999))
    cos_max = math.cos(math.radians(max_angle_deg))
    candidates = []
    for start in np.arange(top + 0.5 * slice_m, top - search_m, -0.5 * slice_m):
        idx = np.nonzero((s <= start) & (s > start - slice_m))[0]
        if len(idx) < min_points:
            continue
        sub = idx if len(idx) <= 3000 else idx[rng.choice(len(idx), 3000, replace=False)]
        found = _line_ransac(xy[sub], tol_m, rng)
        if found is None:
            continue
        normal, off, _ = found
        if normal @ n < 0:
            normal, off = -normal, -off
        if normal @ n < cos_max:
            continue
        inl = idx[np.abs(xy[idx] @ normal - off) < tol_m]
        if len(inl) < min_points:
            continue
        along = xy[inl] @ perp(normal)
        if np.ptp(points[inl, 2]) < min_extent_m or np.ptp(along) < min_extent_m:
            continue  # a roof edge or a thin strip, not a wall
        if not fills_plane(np.column_stack([along, points[inl, 2]])):
            continue  # a curve (the cut through a round object), not a wall
        t_all = xy @ perp(normal)
        beyond = (xy @ normal > off + max(3 * tol_m, 0.15)) & (t_all >= along.min()) & (t_all <= along.max())
        candidates.append((len(inl), off, normal, inl, beyond.sum() / len(inl)))
    if not candidates:
        return None
    most = max(c[0] for c in candidates)
    strong = [c for c in candidates if c[0] >= keep_share * most]
    # the facing wall is the outermost strong plane that the side does not go on past (past a
    # rooftop object's side or a recess it does)
    outer = [c for c in strong if c[4] <= 0.2]
    if not outer:
        return None
    count, off, normal, inl, _ = max(outer, key=lambda c: c[1])
    ghost = 0.0
    for attempt in range(2):
        for _ in range(2):  # refine on every point of the side near the plane
            normal, off = _fit_vertical_plane(xy[inl])
            if normal @ n < 0:
                normal, off = -normal, -off
            inl = np.nonzero(np.abs(xy @ normal - off) < tol_m)[0]
            if len(inl) < 3:
                return None
        if attempt:
            break
        # a parallel copy just behind it is the same wall from another SfM model placed a little
        # apart: keep the copy with the most points and say how far apart they are
        copy = _parallel_copy(xy, normal, off, inl, tol_m, ghost_m, points[:, 2])
        if copy is None:
            break
        ghost, copy_inl = copy
        if len(copy_inl) <= len(inl):
            break
        inl = copy_inl
    res = xy[inl] @ normal - off
    return SidePlane(normal, float(off), inl, float(np.sqrt(np.mean(res ** 2))), "wall", float(ghost))


# ---------------------------------------------------------------------------------------------
# edges


def edge_position(s: np.ndarray, band_m: float = 0.8, tol_m: float = 0.05, min_points: int = 20,
                  max_blur_m: float | None = None) -> tuple[float, float] | None:
    """(edge, sigma) of a surface that ends at the largest ``s``: see the module docstring. A
    wall seen along the edge (a spike of points at one ``s``) is taken as the edge itself.
    ``max_blur_m``: the most the points can be blurred across the edge (their noise)."""
    s = np.asarray(s, float)
    if len(s) < min_points:
        return None
    top = np.sort(s)[::-1]
    e0 = float(top[min(len(top) - 1, max(2, int(0.005 * len(top))))])  # past a few stray points
    band = s[s >= e0 - band_m]
    if len(band) < min_points:
        return None
    hist, edges = np.histogram(band, bins=np.arange(e0 - band_m, e0 + 2 * tol_m, tol_m))
    k = int(np.argmax(hist))
    if hist[k] > 0.35 * len(band) and edges[k] > e0 - 3 * tol_m:
        on = band[np.abs(band - 0.5 * (edges[k] + edges[k + 1])) < tol_m]
        return float(on.mean()), float(on.std() / math.sqrt(len(on)))
    return _fit_blurred_edge(s, e0, band_m, max_blur_m)


def _fit_blurred_edge(s: np.ndarray, e0: float, band_m: float, max_blur_m: float | None = None) -> tuple[float, float] | None:
    """Maximum-likelihood edge of a surface of uniform density ending at ``e``, blurred by
    Gaussian noise ``sigma``: the points beyond ``a = e0 - band_m`` have the density
    ``Phi((e - s) / sigma)`` normalised over ``[a, inf)``. Returns (e, its standard error).
    A sparse cloud thins out towards a corner (fewer features there), which the fit would read
    as blur and put the edge inside the surface: ``sigma`` is held to ``max_blur_m``, the
    points' own noise, when given."""
    from scipy.optimize import minimize
    from scipy.special import log_ndtr, ndtr

    a = e0 - band_m
    x = s[s >= a]
    if len(x) < 15:
        return None

    def nll(q):
        e, log_sig = q
        sig = math.exp(log_sig)
        d = (e - a) / sig
        z = (e - a) * ndtr(d) + sig * math.exp(-0.5 * d * d) / math.sqrt(2 * math.pi)
        return -(np.sum(log_ndtr((e - x) / sig)) - len(x) * math.log(max(z, 1e-12)))

    best = None
    for sig0 in (0.01, 0.04):
        fit = minimize(nll, [float(x.max()), math.log(sig0)], method="Nelder-Mead",
                       options={"xatol": 1e-5, "fatol": 1e-6, "maxiter": 400})
        if best is None or fit.fun < best.fun:
            best = fit
    e, log_sig = best.x
    if max_blur_m is not None and math.exp(log_sig) > max_blur_m:
        log_sig = math.log(max(max_blur_m, 1e-4))
        fit = minimize(lambda q: nll([q[0], log_sig]), [float(e0)], method="Nelder-Mead",
                       options={"xatol": 1e-5, "fatol": 1e-6, "maxiter": 200})
        e = float(fit.x[0])
    sig = min(max(math.exp(log_sig), 1e-4), 0.5)
    if not (a < e < e0 + band_m / 2):
        return None
    rho = len(x) / max(e - a, 1e-6)
    # the endpoint of a uniform density is known to about one spacing, a blurred one to sigma/sqrt(n near it)
    near = max(1.0, rho * 2 * sig)
    return float(e), 2.0 * float(math.hypot(1.0 / rho, sig / math.sqrt(near)))  # x2: checked on simulated edges


def _plane_ransac(pts: np.ndarray, tol_m: float, rng: np.random.Generator, iterations: int = 200):
    """Best 3D plane (unit normal, offset, inlier mask) by inlier count."""
    if len(pts) < 3:
        return None
    sub = pts if len(pts) <= 3000 else pts[rng.choice(len(pts), 3000, replace=False)]
    i = rng.integers(0, len(sub), size=(iterations, 3))
    nrm = np.cross(sub[i[:, 1]] - sub[i[:, 0]], sub[i[:, 2]] - sub[i[:, 0]])
    length = np.linalg.norm(nrm, axis=1)
    ok = length > 1e-9
    if not ok.any():
        return None
    nrm = nrm[ok] / length[ok, None]
    off = np.einsum("ij,ij->i", nrm, sub[i[ok, 0]])
    k = int(np.argmax((np.abs(sub @ nrm.T - off) < tol_m).sum(axis=0)))
    mask = np.abs(pts @ nrm[k] - off[k]) < tol_m
    return nrm[k], float(off[k]), mask


def edge_plane(points: np.ndarray, n: np.ndarray, band_m: float = 0.8, tol_m: float = 0.05,
               seed: int = 0) -> SidePlane | None:
    """A side's boundary at the largest ``s`` seen as the end of a surface: the dominant plane
    of the points within ``band_m`` of the boundary (a roof, a front facade: it must run along
    ``n``), and ``edge_position`` on its points. None when no such surface ends there."""
    s = points[:, :2] @ n
    if len(s) < 20:
        return None
    e0 = float(np.quantile(s, 0.995)) if len(s) >= 400 else float(s.max())
    band = np.nonzero(s >= e0 - 2 * band_m)[0]  # twice the fit window: room for the local fits
    rng = np.random.default_rng(seed)
    left = np.ones(len(band), bool)
    best = None
    for _ in range(3):  # the surfaces that end here (a roof, a front facade), one at a time
        if left.sum() < 20:
            break
        found = _plane_ransac(points[band[left]], 2.5 * tol_m, rng)
        if found is None:
            break
        normal, _, mask = found
        idx = np.nonzero(left)[0][mask]
        left[idx] = False
        # tighter, from the surface's own scatter: the top strip of a wall below a roof edge is
        # not roof (it would crowd the edge and push it out)
        sub = points[band[idx]]
        centre = sub.mean(axis=0)
        normal = np.linalg.svd(sub - centre, full_matrices=False)[2][2]
        res = (sub - centre) @ normal
        scatter = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        idx = idx[np.abs(res - np.median(res)) < max(2.5 * scatter, 0.01)]
        if len(idx) < max(30, 0.1 * len(band)) or abs(float(normal[:2] @ n)) > 0.35:
            continue  # not a surface running along n up to the boundary
        inl = band[idx]
        e1 = np.cross(normal, [n[0], n[1], 0.0])  # in the surface, across n
        if not fills_plane(np.column_stack([points[inl, :2] @ n, points[inl] @ e1])):
            continue
        edge = edge_position(s[inl], band_m, tol_m, max_blur_m=max(scatter, 0.01))
        if edge is None:
            continue
        # no surface reaches past the boundary, and one seen thinly near its end (hidden by the
        # other building, at a grazing angle) looks shorter: the outermost edge wins
        if best is None or edge[0] > best[0]:
            best = (edge[0], edge, inl)
    if best is None:
        return None  # no surface ends at the boundary (a blob, a corner of many surfaces)
    _, edge, inl = best
    return SidePlane(np.asarray(n, float), edge[0], inl, edge[1] * math.sqrt(len(inl)), "edge")


def edge_direction(points: np.ndarray, n: np.ndarray, bin_m: float = 0.5, tol_m: float = 0.08,
                   max_angle_deg: float = 20.0, seed: int = 0) -> np.ndarray | None:
    """The direction across a roof-like edge: a line through the outermost point of each bin
    along ``u`` (None when the edge spans under 3 m or no line is found)."""
    xy = points[:, :2]
    s, t = xy @ n, xy @ perp(n)
    if len(t) < 20 or np.ptp(t) < 3.0:
        return None
    keys = np.floor((t - t.min()) / bin_m).astype(int)
    order = np.lexsort((-s, keys))
    first = order[np.r_[True, keys[order][1:] != keys[order][:-1]]]
    if len(first) < 6:
        return None
    found = _line_ransac(xy[first], tol_m, np.random.default_rng(seed), 300)
    if found is None or found[2] < 6:
        return None
    normal = found[0] if found[0] @ n >= 0 else -found[0]
    inl = first[np.abs(xy[first] @ normal - (found[1] if found[0] @ n >= 0 else -found[1])) < tol_m]
    normal, _ = _fit_vertical_plane(xy[inl])
    normal = normal if normal @ n >= 0 else -normal
    return normal if normal @ n >= math.cos(math.radians(max_angle_deg)) else None


def facade_direction(points: np.ndarray, n: np.ndarray, tol_m: float = 0.05, seed: int = 0) -> np.ndarray | None:
    """Across the gap from a front facade: the horizontal perpendicular to the largest vertical
    plane of the side, when that plane runs along ``n`` (within 25 degrees)."""
    if len(points) < 60:
        return None
    rng = np.random.default_rng(seed)
    sub = points if len(points) <= 4000 else points[rng.choice(len(points), 4000, replace=False)]
    found = _line_ransac(sub[:, :2], tol_m, rng, 300)
    if found is None or found[2] < 40:
        return None
    inl = sub[np.abs(sub[:, :2] @ found[0] - found[1]) < tol_m]
    if np.ptp(inl[:, 2]) < 1.0:
        return None
    f, _ = _fit_vertical_plane(inl[:, :2])
    d = perp(f)
    d = d if d @ n >= 0 else -d
    return d if d @ n >= math.cos(math.radians(25.0)) else None


# ---------------------------------------------------------------------------------------------
# the gap


@dataclass
class GapSettings:
    slice_m: float = setting(0.6, "thickness of the slabs (parallel to the wall) in which a wall plane is sought",
                             "m", minimum=0.05, maximum=10.0)
    search_m: float = setting(8.0, "how deep into a side, from its boundary, the wall is sought", "m",
                              minimum=0.1, maximum=100.0)
    plane_tolerance_m: float = setting(0.05, "RANSAC inlier distance of a wall or edge plane", "m",
                                       minimum=0.001, maximum=1.0)
    max_normal_angle_deg: float = setting(20.0, "a wall's normal at most this far from the direction across the "
                                          "gap", "°", minimum=0.0, maximum=90.0)
    parallel_tolerance_deg: float = setting(5.0, "the two facing walls count as parallel within this", "°",
                                            minimum=0.0, maximum=90.0)
    min_plane_points: int = setting(60, "fewest points on a wall plane", minimum=3, maximum=1000000)
    edge_band_m: float = setting(0.8, "width of the band in which a side's edge (roof edge, corner) is sought",
                                 "m", minimum=0.05, maximum=10.0)
    samples: int = setting(5, "places along the overlap where the gap is measured (L1..Ln)", minimum=1,
                           maximum=1000)


def _side_planes(pa: np.ndarray, pb: np.ndarray, n: np.ndarray, g: GapSettings):
    kw = dict(slice_m=g.slice_m, search_m=g.search_m, tol_m=g.plane_tolerance_m,
              max_angle_deg=g.max_normal_angle_deg, min_points=g.min_plane_points)
    return wall_plane(pa, n, **kw), wall_plane(pb, -n, **kw)


def measure_gap(pa: np.ndarray, pb: np.ndarray, n0: np.ndarray, g: GapSettings | None = None) -> GapMeasurement:
    """The gap between side A's points ``pa`` and side B's ``pb`` (see the module docstring);
    ``n0`` is the rough direction A -> B. Raises ``GapError`` with the reason."""
    g = g or GapSettings()
    notes = []
    n = unit(n0)
    wa = wb = None
    for _ in range(2):
        wa, wb = _side_planes(pa, pb, n, g)
        if wa is not None and wb is not None:
            angle = math.degrees(math.acos(min(1.0, float(wa.normal @ -wb.normal))))
            if angle > g.parallel_tolerance_deg:
                raise GapError(f"the facing walls are {angle:.1f} degrees from parallel (at most "
                               f"{g.parallel_tolerance_deg:g}); check the building pair or raise "
                               "distance.parallel_tolerance_deg")
            # the common normal, the better-supported wall weighing more
            n = unit(wa.normal * len(wa.inliers) - wb.normal * len(wb.inliers))
        else:
            found = [d for d in (edge_direction(pa, n), _neg(edge_direction(pb, -n)),
                                 facade_direction(pa, n), facade_direction(pb, n)) if d is not None]
            if found:
                n = unit(np.mean(found, axis=0))
            break
    planes = {}
    for key, pts, w, sign in (("a", pa, wa, 1.0), ("b", pb, wb, -1.0)):
        if w is None:
            w = edge_plane(pts, sign * n, g.edge_band_m, g.plane_tolerance_m)
        if w is None:
            raise GapError(f"no facing wall or edge on side {key.upper()} ({len(pts)} points); "
                           "the cloud may be too thin there: fly closer or sample more frames")
        planes[key] = w
    kinds = {planes["a"].kind, planes["b"].kind}
    if kinds != {"wall"}:
        notes.append("measured on edges (" + ", ".join(f"{k.upper()} {p.kind}" for k, p in planes.items()) + ")")
    return sample_gap(pa, pb, n, planes, g, notes)


def _neg(v):
    return None if v is None else -v


def _support(pts: np.ndarray, plane: SidePlane) -> np.ndarray:
    return pts[plane.inliers]


def sample_gap(pa, pb, n, planes, g: GapSettings, notes) -> GapMeasurement:
    u = perp(n)
    sa, sb = _support(pa, planes["a"]), _support(pb, planes["b"])
    ta, tb = sa[:, :2] @ u, sb[:, :2] @ u
    lo, hi = max(np.quantile(ta, 0.01), np.quantile(tb, 0.01)), min(np.quantile(ta, 0.99), np.quantile(tb, 0.99))
    axis = "along"
    if hi - lo < 1.5:  # the boundaries are vertical lines (facade corners seen from the front)
        axis = "up"
        ta, tb = sa[:, 2], sb[:, 2]
        lo, hi = max(np.quantile(ta, 0.02), np.quantile(tb, 0.02)), min(np.quantile(ta, 0.98), np.quantile(tb, 0.98))
        if hi - lo < 0.5:
            return _sample_apart(sa, sb, n, u, planes, notes)
    k = max(1, int(g.samples))
    margin = 0.05 * (hi - lo)
    centres = np.linspace(lo + margin, hi - margin, k) if k > 1 else np.array([0.5 * (lo + hi)])
    half = max(0.5 * (hi - lo - 2 * margin) / k, 0.25)
    out = []
    for i, c in enumerate(centres):
        off_a = _local_offset(sa, ta, c, half, n, u, planes["a"], g, axis)
        off_b = -_local_offset(sb, tb, c, half, -n, u, planes["b"], g, axis)
        metres = off_b - off_a
        if axis == "along":
            z = float(np.median(np.concatenate([sa[np.abs(ta - c) < half, 2], sb[np.abs(tb - c) < half, 2]])
                                if len(sa) + len(sb) else [0.0]))
            xy = off_a * n + c * u
        else:
            z = float(c)
            xy = off_a * n + float(np.median(np.concatenate([sa[:, :2] @ u, sb[:, :2] @ u]))) * u
        out.append({"label": f"L{i + 1}", "metres": round(float(metres), 4),
                    "at_enu": [round(float(xy[0]), 4), round(float(xy[1]), 4), round(z, 4)]})
    sig = [planes[key].rms_m / math.sqrt(max(len(planes[key].inliers), 1)) for key in ("a", "b")]
    # a doubled wall: which copy is right is not known, half their separation counts as 1 sigma
    sig += [0.5 * planes[key].ghost_m for key in ("a", "b")]
    for key in ("a", "b"):
        if planes[key].ghost_m:
            notes.append(f"side {key.upper()}: the wall appears twice, {planes[key].ghost_m:.2f} m apart (SfM models "
                         "placed apart); the copy with the most points is used")
    fit_sigma = math.sqrt(sum(x * x for x in sig) + (float(np.std([d["metres"] for d in out])) ** 2 / k))
    return GapMeasurement(n, out, planes, fit_sigma, axis, notes)


def _span(v: np.ndarray) -> float:
    lo, hi = np.quantile(v, [0.02, 0.98])
    return float(hi - lo)


def _sample_apart(sa, sb, n, u, planes, notes, max_apart_m: float = 3.0,
                  tilt_sigma_deg: float = 1.0) -> GapMeasurement:
    """Two boundaries that share no stretch along the facade nor in height: an upright one (a
    facade corner seen from the front) and a level one (the other building's roof edge running
    away from the camera, its wall below unseen). Both lie on their side walls, which the
    measurement takes as upright and parallel everywhere, so the gap is the distance across it
    between the two lines, at one place between them; the walls' possible tilt over the stretch
    between the lines (``tilt_sigma_deg``) is added to the uncertainty. Not more than
    ``max_apart_m`` apart, else ``GapError``."""
    def kind(sup):
        along, up = _span(sup[:, :2] @ u), _span(sup[:, 2])
        return "upright" if along < 1.5 and up >= 1.5 else "level" if up < 0.5 and along >= 1.5 else "other"

    kinds = [kind(sa), kind(sb)]
    if sorted(kinds) != ["level", "upright"]:
        raise GapError("the facing boundaries of the two sides do not overlap; fly a pass that sees both")
    up, lv = (sa, sb) if kinds[0] == "upright" else (sb, sa)
    t_up, z_lv = float(np.median(up[:, :2] @ u)), float(np.median(lv[:, 2]))
    t_lv = float(np.clip(t_up, *np.quantile(lv[:, :2] @ u, [0.02, 0.98])))  # the level line's nearest end
    z_up = float(np.clip(z_lv, *np.quantile(up[:, 2], [0.02, 0.98])))
    apart_m = math.hypot(t_up - t_lv, z_lv - z_up)
    if apart_m > max_apart_m:
        raise GapError(f"the facing boundaries of the two sides do not overlap (an upright corner and a level "
                       f"edge {apart_m:.1f} m apart); fly a pass that sees both")
    off_a, off_b = planes["a"].offset_m, -planes["b"].offset_m
    xy = off_a * n + 0.5 * (t_up + t_lv) * u
    distances = [{"label": "L1", "metres": round(float(off_b - off_a), 4),
                  "at_enu": [round(float(xy[0]), 4), round(float(xy[1]), 4), round(0.5 * (z_up + z_lv), 4)]}]
    sig = [planes[k].rms_m / math.sqrt(max(len(planes[k].inliers), 1)) for k in ("a", "b")]
    sig.append(apart_m * math.tan(math.radians(tilt_sigma_deg)))
    notes.append(f"the facing boundaries share no stretch: side {'A' if kinds[0] == 'upright' else 'B'}'s upright "
                 f"corner and the other's level edge are {apart_m:.2f} m apart; measured once between the two "
                 f"lines, the walls taken as parallel over that stretch")
    return GapMeasurement(n, distances, planes, math.sqrt(sum(x * x for x in sig)), "apart", notes)


def _local_offset(support: np.ndarray, t: np.ndarray, centre: float, half: float, n: np.ndarray,
                  u: np.ndarray, plane: SidePlane, g: GapSettings, axis: str) -> float:
    """The boundary's offset along ``n`` near one sample place (the whole plane's when too few
    points lie there)."""
    near = support[np.abs(t - centre) < half]
    s = near[:, :2] @ n
    if plane.kind == "wall":
        # the plane's own orientation: a wall not quite parallel to the other changes the gap along it
        if len(s) >= 10:
            return float(np.mean(s))
        # too few points here: the wall's mean offset across the gap, not its plane carried on
        # (a sparse patch's small tilt grows over the length of a facade)
        return float(np.mean(support[:, :2] @ n))
    if len(s) < 600 or plane.from_pixels:  # few points: the whole side's edge; found in pixels: that one
        return plane.offset_m
    found = edge_position(s, g.edge_band_m, g.plane_tolerance_m)
    return found[0] if found is not None else plane.offset_m
