"""Distance between adjacent buildings (pounding risk), or between the facing wings of one
concave building: the paper's headline measurement, on the sfm stage's metric point cloud.

1. The cloud (``sfm/points.ply``, ENU metres in the site frame) is cleaned: the ground level
   (the densest level among the lowest points) and everything within ``ground_tolerance_m`` of
   it, vegetation-coloured points (ExGR on the point colours: a second guard after the sfm
   stage's masked tree pixels) and isolated points go.
2. DBSCAN on a ``cluster_voxel_m`` grid cuts it into clusters. With a site, a cluster is named
   after the footprint (grown by ``footprint_margin_m``) that holds most of it; without one the
   two largest clusters are the pair.
3. The pair's points are cut at the widest empty band across the gap (the cloud's own gap;
   the footprints only say where to look and which facades face each other).
4. Each side is sliced parallel to the plane of interest and a vertical plane RANSACed per
   slice; the facing planes with parallel normals and most inliers are kept (walls, seen in
   the gap or from the front). Where a side shows no wall, its boundary is the end of the
   surface seen from the camera (a roof edge from above, a facade corner from the front).
5. Distances at ``samples`` places along the overlap (L1..Ln); the gap is their mean, with a
   1-sigma uncertainty from the plane fits and the scale (``gap * scale_uncertainty_pct / 100``).

No footprint coordinate enters a reported number: shifting the footprints by a metre, growing
them by a few percent or changing their heights leaves the gap as it is (tested).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Point
from shapely.ops import unary_union

from uvrsab_gcs.artefacts.gap import Gap
from uvrsab_gcs.artefacts.point_cloud import GapCloud, SfmCloud
from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.settings_fields import setting
from uvrsab_gcs.site import facing_facades, facing_wings
from uvrsab_gcs.stages import Figure, Stage, StageOutput

from . import cloud as cl
from . import pictures
from .edges import FrameSource, image_edge
from .planes import GapError, GapSettings, measure_gap, perp, sample_gap, split_at_gap, unit
from .tail import edge_tail_m


@dataclass
class DistanceSettings(GapSettings):  # the plane-fitting settings (slice_m ... samples) and these
    voxel_m: float = setting(0.03, "one point per voxel of this size before anything else", "m",
                             minimum=0.001, maximum=1.0)
    ground_tolerance_m: float = setting(0.3, "points this close above the ground level are ground", "m",
                                        minimum=0.0, maximum=5.0)
    exgr_threshold: float = setting(0.1, "vegetation colour index (ExGR) above which a point is dropped", "index",
                                    minimum=-3.0, maximum=3.0)
    cluster_voxel_m: float = setting(0.25, "the grid on which DBSCAN cuts the cloud into clusters", "m",
                                     minimum=0.01, maximum=5.0)
    cluster_eps_m: float = setting(0.6, "DBSCAN neighbourhood radius", "m", minimum=0.01, maximum=20.0)
    cluster_min_points: int = setting(8, "DBSCAN: fewest grid points to start a cluster", minimum=1, maximum=100000)
    footprint_margin_m: float = setting(2.0, "footprints are a rough map: grown this much to name clusters", "m",
                                        minimum=0.0, maximum=50.0)
    search_margin_m: float = setting(2.5, "how far from the map's facades the cloud's gap is looked for", "m",
                                     minimum=0.0, maximum=50.0)
    low_points_m: float = setting(1.6, "points below this above the ground are ignored when finding the gap "
                                  "(shrubs)", "m", minimum=0.0, maximum=50.0)
    min_points: int = setting(300, "fewest points a side needs to be measured", minimum=10, maximum=10000000)
    per_model: bool = setting(True, "measure each separately placed SfM model on its own, then combine")
    edges_in_images: bool = setting(True, "a side measured on an edge: find the edge in the frames' pixels")
    edge_search_m: float = setting(0.25, "the pixel edge is sought this far either side of the cloud's edge", "m",
                                   minimum=0.0, maximum=5.0)
    edge_pixel_sigma_m: float = setting(0.01, "the pixel edge's own bias counted in its uncertainty, 1 sigma", "m",
                                        minimum=0.0, maximum=1.0)


class DistanceStage(Stage):
    name = "distance"
    description = "gap between adjacent buildings (or a building's facing wings) from the metric point cloud"
    version = "6"  # 5: the artefacts carry their schema tags; 6: the edges' sparse tails in the 1-sigma
    reads = (SfmCloud.FILE, SfmCameras.FILE, SfmScale.FILE)
    optional_reads = ("frames", "frames.json", "camera.json", CameraRefined.FILE)  # edges found in the frames' pixels
    writes = (Gap.FILE, GapCloud.FILE, "figures/distance_top.png", "figures/distance_along_gap.png")
    libraries = ("open3d", "scipy", "opencv-python-headless")
    Settings = DistanceSettings

    def run(self, ctx) -> StageOutput:
        s: DistanceSettings = ctx.settings
        ds = ctx.dataset
        cloud, cameras, scale = SfmCloud.load(ds), SfmCameras.load(ds).records(), SfmScale.load(ds)
        if len(cloud) < s.min_points:
            raise UserError(f"too few points in {SfmCloud.FILE} ({len(cloud)}, at least {s.min_points}); "
                            "sample more frames (ingest --fps) or densify in the sfm stage")
        scene = scene_of(ds)
        measured, failures = measure_parts(scene, cloud, cameras, scale, s, ctx.progress)
        if not measured:
            raise UserError(failures[0] if len(failures) == 1 else "; ".join(failures))
        best = min(measured, key=lambda p: p.sigma_m)
        gap = gap_result(scene.mode, measured, best, scale, cameras, cloud.points)
        _write(ds, self.name, best, gap)
        notes = best.m.notes + best.target.notes + [f"not measured on {why}" for why in failures]
        if len(measured) > 1:
            notes.append("the gap combines " + ", ".join(f"{p.label} {p.gap_m:.3f} +- {p.sigma_m:.3f} m"
                                                         for p in measured))
        if not scale.scale_uncertainty_pct:
            notes.append("the sfm scale carries no uncertainty: uncertainty_m is the plane fits' alone")
        return StageOutput(figures=distance_figures(gap, best.target.between, len(cameras), len(cloud)),
                           pictures=["figures/distance_top.png", "figures/distance_along_gap.png"], notes=notes)


def distance_figures(gap: Gap, between: list[str], n_cameras: int, n_points: int) -> dict:
    f = gap.figures()
    return {
        "gap_m": Figure(f["gap_m"], "m", f"mean gap between {' and '.join(between)} over "
                                          f"{len(gap.distances)} places"),
        "min_gap_m": Figure(f["min_gap_m"], "m", "smallest sampled gap"),
        "max_gap_m": Figure(f["max_gap_m"], "m", "largest sampled gap"),
        "uncertainty_m": Figure(f["uncertainty_m"], "m",
                                "1 sigma: plane fits, scale, model placement and the edges' sparse tails"),
        "scale_uncertainty_pct": Figure(f["scale_uncertainty_pct"], "%", "the sfm scale's 1-sigma uncertainty"),
        "scale_sources": Figure(f["scale_sources"], "", "what fixed the metric scale"),
        "registered_frames": Figure(n_cameras, "frames", "frames registered by the sfm stage"),
        "points": Figure(n_points, "points", "points in the sfm cloud"),
    }


@dataclass
class Scene:
    """What the measurement takes from the dataset besides the cloud: the mode, the site and the
    capture's buildings (hints: where to look, which facades face each other), and the frames for
    the edge search (``frames()``: a ``FrameSource`` read on first use; None without frames)."""
    mode: str | None
    site: object
    buildings: list[str]
    frames: object = None


def scene_of(ds) -> Scene:
    source = None
    if ds.has("frames.json") and ds.has("camera.json"):
        source = functools.cache(lambda: FrameSource(ds))
    return Scene(ds.mode, ds.site(), list(dict.fromkeys(ds.capture.get("buildings") or [])), source)


def measure_parts(scene: Scene, cloud: SfmCloud, cameras: list[dict], scale: SfmScale, s: DistanceSettings,
                  progress=lambda f, m="": None) -> tuple[list["Part"], list[str]]:
    """Each part of the cloud (``cloud_parts``) measured, and why the others could not be."""
    points, colours, model_ids = cloud.points, cloud.colours, cloud.model_ids()
    measured, failures = [], []
    parts = cloud_parts(model_ids, s)
    for k, (label, sel) in enumerate(parts):
        if label == "all models" and measured:
            break  # one model saw both sides: never mix models placed apart by the log's noise
        progress(0.1 + 0.8 * k / len(parts), f"measuring {label or 'the cloud'}")
        try:
            part = measure_part(scene, label, points[sel], colours[sel], _model_scale_pct(scale, label), s,
                                _cameras_of(cameras, label))
            if label == "all models":  # each side may come from another model: their placement counts
                residual = float(scale.residual_m or 0.0)
                part.placement_sigma_m = residual if math.isfinite(residual) else 0.0
                part.m.notes.append(f"the sides come from separately placed SfM models: their relative "
                                    f"placement ({part.placement_sigma_m:.2f} m, the camera centres' RMS against "
                                    "the log) is in the uncertainty")
            measured.append(part)
        except UserError as exc:
            failures.append(f"{label}: {exc}" if label else str(exc))
    return measured, failures


def cloud_parts(model_ids: np.ndarray, s: DistanceSettings) -> list[tuple[str, np.ndarray]]:
    """What to measure, in order: each SfM model with enough points (largest first), then, only
    when no single model sees both sides, the models together."""
    ids, counts = np.unique(model_ids, return_counts=True)
    everything = ("all models" if len(ids) > 1 else "", np.ones(len(model_ids), bool))
    if len(ids) < 2 or not s.per_model:
        return [everything]
    big = [int(k) for k, c in sorted(zip(ids, counts), key=lambda kc: -kc[1]) if c >= s.min_points]
    return [(f"model {k}", model_ids == k) for k in big] + [everything]


def _model_scale_pct(scale: SfmScale, label: str) -> float | None:
    return scale.model_uncertainty_pct(int(label.split()[1]) if label.startswith("model ") else None)


@dataclass
class Part:
    """One cloud (an SfM model, or all of them) measured."""
    label: str
    m: object  # planes.GapMeasurement
    target: "Target"
    clean: cl.CleanCloud
    labels: np.ndarray
    scale_pct: float | None
    points: int
    placement_sigma_m: float = 0.0  # across separately placed models: how well the log places one against another
    tail_sigma_m: float = 0.0  # the edges' sparse tails (distance.tail): where the surfaces really end

    @property
    def gap_m(self) -> float:
        return float(self.m.metres.mean())

    @property
    def scale_sigma_m(self) -> float:
        return self.gap_m * float(self.scale_pct) / 100.0 if self.scale_pct is not None else 0.0

    @property
    def sigma_m(self) -> float:
        return math.sqrt(self.m.fit_sigma_m ** 2 + self.scale_sigma_m ** 2 + self.placement_sigma_m ** 2
                         + self.tail_sigma_m ** 2)


def _cameras_of(cameras: list[dict], label: str) -> list[dict]:
    """The placed, log-agreeing cameras of one SfM model (all of them for the models together)."""
    k = int(label.split()[1]) if label.startswith("model ") else None
    return [c for c in cameras if c.get("inlier", True) and (k is None or c.get("model", 0) == k)]


def measure_part(scene: Scene, label: str, points, colours, scale_pct, s: DistanceSettings, cameras=()) -> Part:
    clean = cl.clean_cloud(points, colours, s.ground_tolerance_m, s.exgr_threshold, s.voxel_m)
    if len(clean.points) < s.min_points:
        raise UserError(f"only {len(clean.points)} points are left without ground and vegetation "
                        f"(of {len(points)}); the flight may not see the facades")
    labels = cl.cluster_labels(clean.points, s.cluster_voxel_m, s.cluster_eps_m, s.cluster_min_points)
    target = choose_sides(scene, clean, labels, s)
    try:
        m = measure_gap(target.pa, target.pb, target.n0, s)
        if (s.edges_in_images and cameras and scene.frames is not None
                and any(p.kind == "edge" for p in m.planes.values())):
            m = refine_edges_in_images(scene.frames(), m, target, list(cameras), s)
    except GapError as exc:
        raise UserError(f"{' / '.join(target.between)}: {exc}") from None
    tail_sigma = edge_tails_sigma_m(points, m, target, (clean.ground_m or 0.0) + s.low_points_m)
    return Part(label, m, target, clean, labels, scale_pct, len(points), tail_sigma_m=tail_sigma)


def edge_tails_sigma_m(points: np.ndarray, m, target: "Target", above_m: float) -> float:
    """1 sigma (m) on the gap from the sides measured on edges whose surface's raw points run on
    past the edge (``tail.edge_tail_m``): the true end anywhere along the tail, tail / sqrt(3)
    per side; each such side named in ``m.notes``."""
    var = 0.0
    for key, pts in (("a", target.pa), ("b", target.pb)):
        p = m.planes[key]
        if p.kind != "edge":
            continue
        tail = edge_tail_m(points, pts[p.inliers], p.normal, p.offset_m,
                           reach_m=min(1.5, 0.45 * float(m.metres.mean())), above_m=above_m)
        if tail >= 0.05:
            var += tail ** 2 / 3.0
            m.notes.append(f"side {key.upper()}: the sfm cloud's points on its surface run on {tail:.2f} m past "
                           f"the edge (thinly: the edge is where the dense points stop): its end is uncertain "
                           f"by that much, {tail / math.sqrt(3):.2f} m (1 sigma) in the uncertainty")
    return math.sqrt(var)


def refine_edges_in_images(source: FrameSource, m, target: "Target", cameras: list[dict], s: DistanceSettings,
                           passes: int = 3):
    """Each side measured on an edge (not a wall) gets its edge from the frames' pixels
    (``edges.image_edge``); the places L1..Ln are sampled again on the refined boundaries. Two
    level edges (roof edges) also give the direction across the gap; the search is repeated on
    the refined lines, since a cloud's direction a degree or two off moves a 16 m edge's ends by
    more than the search window."""
    planes, notes, found, n = dict(m.planes), list(m.notes), {}, m.n
    for _ in range(passes):
        found, turned = {}, False
        for key, pts in (("a", target.pa), ("b", target.pb)):
            p = planes[key]
            if m.planes[key].kind == "edge":
                got = image_edge(source, cameras, pts[p.inliers], p.normal, p.offset_m, s.edge_search_m)
                if got is not None:
                    found[key] = got
        if not found:
            break
        if (len(found) == 2 and all(m.planes[k].kind == "edge" for k in ("a", "b"))
                and all(f.direction_xy is not None for f in found.values())):
            da, db = found["a"].direction_xy, found["b"].direction_xy
            d = da + np.sign(da @ db) * db
            n_new = unit(np.array([d[1], -d[0]]))
            n = n_new if n_new @ m.n > 0 else -n_new
            turned = True
        for key, sign in (("a", 1.0), ("b", -1.0)):
            if key in found:
                sigma = math.hypot(found[key].sigma_m, s.edge_pixel_sigma_m)
                planes[key] = dataclasses.replace(planes[key], normal=sign * n,
                                                  offset_m=float(found[key].point_xy @ (sign * n)),
                                                  rms_m=sigma * math.sqrt(max(len(planes[key].inliers), 1)),
                                                  from_pixels=True)
        if not turned:
            break  # an upright edge (a facade corner) or a wall opposite: one search is all there is
    for key in ("a", "b"):
        if m.planes[key].kind != "edge":
            continue
        if key not in found:
            notes.append(f"side {key.upper()}: too few frames show its edge clearly; the cloud's edge is used")
            planes[key] = m.planes[key]
            continue
        moved = (f", {(planes[key].offset_m - m.planes[key].offset_m) * 100:+.1f} cm from the cloud's"
                 if np.allclose(n, m.n) else "")
        notes.append(f"side {key.upper()}: edge found in {found[key].views} views of the frames{moved}")
    if not any(p.from_pixels for p in planes.values()):
        return m
    if not np.allclose(n, m.n):
        notes.append(f"direction across the gap from the edges in the pixels: "
                     f"{math.degrees(math.atan2(n[1], n[0])):.2f} deg from east")
    refined = sample_gap(target.pa, target.pb, n, planes, s, [])
    refined.notes = notes
    return refined


def combine(parts: list[Part]) -> tuple[float, float, float]:
    """(gap, 1-sigma uncertainty, Birge ratio): the inverse-variance mean of the parts, its
    uncertainty inflated by how much more the parts disagree than their own sigmas say."""
    gaps = np.array([p.gap_m for p in parts])
    w = 1.0 / np.maximum([p.sigma_m for p in parts], 1e-4) ** 2
    gap = float((w * gaps).sum() / w.sum())
    sigma = math.sqrt(1.0 / w.sum())
    birge = math.sqrt(float((w * (gaps - gap) ** 2).sum()) / (len(parts) - 1)) if len(parts) > 1 else 1.0
    return gap, sigma * max(1.0, birge), birge


# ---------------------------------------------------------------------------------------------
# what to measure


@dataclass
class Target:
    kind: str  # pair | wings
    between: list[str]
    pa: np.ndarray
    pb: np.ndarray
    n0: np.ndarray
    members: np.ndarray  # bool per clean point: on side A (1), side B (2), else 0
    notes: list[str]


def choose_sides(scene: Scene, clean: cl.CleanCloud, labels: np.ndarray, s: DistanceSettings) -> Target:
    """The two sides to measure: the capture's pair, the wings of its one concave building, or
    (no site) the two largest clusters."""
    site, names = scene.site, scene.buildings
    pts = clean.points
    ground = clean.ground_m if clean.ground_m is not None else 0.0
    if site is None or not names or any(n not in site.buildings for n in names):
        return _largest_two(pts, labels, ground, s)
    if len(names) > 2:
        raise UserError(f"the capture names {len(names)} buildings ({', '.join(names)}); the distance is "
                        "measured for one pair or the wings of one building")
    footprints = {n: b.footprint_enu for n, b in site.buildings.items()}
    named = cl.name_clusters(pts, labels, footprints, s.footprint_margin_m)
    # a cluster joined across the gap (stray points, shrubs) lies in neither footprint but in both
    joined = cl.name_clusters(pts, labels, {"pair": unary_union([footprints[n] for n in names])},
                              s.footprint_margin_m)
    on = np.isin(labels, [c for c, n in named.items() if n in names] + list(joined))
    if len(names) == 2:
        a, b = site.building(names[0]), site.building(names[1])
        pair = facing_facades(a, b)
        kind, between = "pair", names
    else:
        wings = sorted(facing_wings(site.building(names[0])), key=lambda w: -w.overlap_length_m)
        if not wings:
            raise UserError(f"nothing to measure: building {names[0]!r} has no wings facing each other "
                            "(give a pair with --building twice, or a U-shaped building)")
        pair = wings[0]
        kind, between = "wings", [names[0], names[0]]
    return _split_pair(pts, on, pair, ground, s, kind, between,
                       footprints[names[0]] if kind == "wings" else None)


def _closed_ends(pair, footprint, u: np.ndarray, n0: np.ndarray, step_m: float = 1.0) -> tuple[bool, bool]:
    """Which ends of a courtyard's overlap (its low and high ``t = p . u``) the building closes:
    a point in the courtyard's middle, ``step_m`` past that end, lies in the footprint. Where the
    map cannot tell (no footprint, or it holds neither or both), both ends are treated as closed."""
    if footprint is None:
        return True, True
    profile = sorted(pair.profile, key=lambda pg: float(pg[0] @ u))
    ends = []
    for (p, gap), sign in ((profile[0], -1.0), (profile[-1], 1.0)):
        q = np.asarray(p, float)[:2] + 0.5 * gap * n0 + sign * step_m * u
        ends.append(bool(footprint.contains(Point(q))))
    return (True, True) if ends[0] == ends[1] else (ends[0], ends[1])


def _split_pair(pts, on, pair, ground, s: DistanceSettings, kind, between, footprint=None) -> Target:
    n0 = unit(pair.normal_a)
    u = perp(n0)
    t_rough = np.array([p @ u for p, _ in pair.profile])
    sa = float(np.mean([p @ n0 for p, _ in pair.profile]))
    sb = sa + pair.gap_m
    if kind == "wings":  # keep clear of the courtyard's closed end and of the wing tips
        closed_lo, closed_hi = _closed_ends(pair, footprint, u, n0)
        t_lo = t_rough.min() + (s.search_margin_m if closed_lo else 0.5)
        t_hi = t_rough.max() - (s.search_margin_m if closed_hi else 0.5)
    else:
        t_lo, t_hi = t_rough.min() - s.search_margin_m, t_rough.max() + s.search_margin_m
    t = pts[:, :2] @ u
    roi = on & (t >= t_lo) & (t <= t_hi)
    if roi.sum() < 2 * s.min_plane_points:
        raise UserError(f"{' / '.join(between)}: only {int(roi.sum())} cloud points on the facing sides; "
                        "the reconstruction does not cover them (fly the gap, or check the building names)")
    sel = pts[roi]
    try:
        split, width = split_at_gap(sel, n0, sa - s.search_margin_m, sb + s.search_margin_m,
                                    min_height_m=ground + s.low_points_m)
    except GapError as exc:
        raise UserError(f"{' / '.join(between)}: {exc}") from None
    notes = [f"empty band in the cloud {width:.2f} m wide"]
    if width < 0.2:
        # points fill the gap (trees the masks missed, stray points): cut at the map's centreline
        # instead; it only sorts points into sides, the planes found on each side give the number
        split = 0.5 * (sa + sb)
        notes = [f"no empty band across the gap in the cloud (widest {width:.2f} m): the sides are cut at "
                 "the map's centreline; check masks/vegetation"]
    across = sel[:, :2] @ n0
    pa, pb = sel[across < split], sel[across > split]
    if min(len(pa), len(pb)) < s.min_plane_points:
        raise UserError(f"{' / '.join(between)}: only one side has points ({len(pa)} and {len(pb)}); "
                        "one cluster only: the flight did not see both")
    members = np.zeros(len(pts), np.uint8)
    idx = np.nonzero(roi)[0]
    members[idx[across < split]] = 1
    members[idx[across > split]] = 2
    return Target(kind, between, pa, pb, n0, members, notes)


def _largest_two(pts, labels, ground, s: DistanceSettings) -> Target:
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    big = ids[counts >= max(s.min_plane_points, 0.05 * len(pts))]
    if len(big) < 2:
        raise UserError(f"only {len(big)} building cluster in the cloud (of {len(ids)} clusters); "
                        "a pair needs two: give the site and the buildings (ingest --site, --building)")
    pa, pb = pts[labels == big[0]], pts[labels == big[1]]
    n0 = unit(np.median(pb[:, :2], axis=0) - np.median(pa[:, :2], axis=0))
    members = np.where(labels == big[0], 1, np.where(labels == big[1], 2, 0)).astype(np.uint8)
    return Target("pair", ["cluster 1", "cluster 2"], pa, pb, n0, members,
                  ["no site: the two largest clusters are the pair"])


# ---------------------------------------------------------------------------------------------
# results


def gap_result(mode: str | None, parts: list[Part], best: Part, scale: SfmScale, cameras: list, points) -> Gap:
    gap, sigma, birge = combine(parts)
    m, target = best.m, best.target
    sampled = np.concatenate([p.m.metres for p in parts])
    pct = max((p.scale_pct for p in parts if p.scale_pct is not None), default=None)
    sources = scale.scale_sources or []
    planes = []
    for key, name, pts in (("a", target.between[0], target.pa), ("b", target.between[1], target.pb)):
        p = m.planes[key]
        sup = pts[p.inliers]
        centre = sup.mean(axis=0)
        normal = p.normal  # each side's own, pointing to the other side
        planes.append({"building": name, "side": key.upper(), "kind": p.kind,
                       "normal_enu": [round(float(normal[0]), 6), round(float(normal[1]), 6), 0.0],
                       "point_enu": [round(float(v), 4) for v in centre],
                       "inliers": int(len(p.inliers)), "rms_m": round(float(p.rms_m), 5)})
    figures = {"gap_m": round(gap, 4), "min_gap_m": round(float(sampled.min()), 4),
               "max_gap_m": round(float(sampled.max()), 4), "uncertainty_m": round(sigma, 4),
               "scale_uncertainty_pct": pct, "scale_sources": ", ".join(map(str, sources)) if isinstance(
                   sources, (list, tuple)) else str(sources)}
    parts_out = [{"cloud": p.label or "all", "gap_m": round(p.gap_m, 4), "uncertainty_m": round(p.sigma_m, 4),
                  "fit_sigma_m": round(p.m.fit_sigma_m, 5), "scale_uncertainty_pct": p.scale_pct,
                  "points": p.points, "places": len(p.m.distances)} for p in parts]
    return Gap(mode=mode, kind=target.kind, between=target.between, **figures,
               fit_sigma_m=round(m.fit_sigma_m, 5), scale_sigma_m=round(best.scale_sigma_m, 5),
               direction_enu=[round(float(m.n[0]), 6), round(float(m.n[1]), 6), 0.0], places_along=m.axis,
               distances=m.distances, planes=planes, scale=scale.to_json(), parts=parts_out,
               birge_ratio=round(birge, 3), pictured=best.label or "all",
               cloud={"points": int(len(points)), "clean_points": int(len(best.clean.points)),
                      "ground_m": best.clean.ground_m, "removed": best.clean.removed},
               registered_frames=len(cameras))


def _write(ds, stage: str, best: Part, gap: Gap) -> None:
    m, target, clean, labels = best.m, best.target, best.clean, best.labels
    colours = np.where(labels[:, None] >= 0, 0.55, 0.3) * np.ones((1, 3))
    colours[target.members == 1] = (0.85, 0.2, 0.2)
    colours[target.members == 2] = (0.2, 0.4, 0.85)
    GapCloud.from_colours(clean.points, colours).save(ds, by=stage)
    title = (f"{' / '.join(target.between)} ({target.kind}, {gap.mode}): gap {gap.gap_m:.3f} m "
             f"+/- {gap.uncertainty_m:.3f} m (1 sigma; min {gap.min_gap_m:.3f} m, "
             f"max {gap.max_gap_m:.3f} m)")
    others = clean.points[target.members == 0]
    ds.write_picture(stage, "distance_top.png", pictures.top_view(others, target.pa, target.pb, m, title,
                                                                     target.between))
    ds.write_picture(stage, "distance_along_gap.png", pictures.along_gap_view(target.pa, target.pb, m, title,
                                                                               target.between))
    gap.save(ds, by=stage)
