"""Frontal mode: a vertical flight plane before the common frontal facade line of a pair.

The pair's axis is the normal of their facing facades (A towards B); the *frontal* facades are
the ones facing across that axis, on one side (``facing``). Each building's frontal edge is its
footprint edge whose outward normal points most nearly to that side; the common line runs along
their length-weighted mean direction, and the flight plane is parallel to it, ``standoff_m``
in front of the most protruding footprint corner (so no point of either footprint is closer).

Passes cover both buildings, the gap and ``side_margin_m`` beyond them (default half the image
footprint so the outer edges get the full overlap), from ``min_alt_m`` up to the higher roof
plus ``top_margin_m`` (default half the image height, for the same reason). The camera faces the
facades (yaw along the plane's inward normal). With the camera in landscape:

* rows (horizontal passes): photo spacing ``= image width on the facade * (1 - front_overlap)``,
  row spacing ``= image height on the facade * (1 - side_overlap)``;
* columns (vertical passes): photo spacing ``= image height * (1 - front_overlap)`` (the
  camera module's ``trigger_distance_m``), column spacing ``= image width * (1 - side_overlap)``
  (``lane_spacing_m``),

at the distance along the optical axis ``standoff_m / cos(gimbal pitch)``.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import LineString

from uvrsab_gcs.camera import Camera
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Building, Site, facing_facades

from .capture import add_capture_counts, survey_speed
from .feasibility import VehicleProfile
from .geometry import heading_deg, heading_vector, left_normal, stations
from .model import Waypoint
from .settings import FrontalSettings

COMPASS = {"north": 0.0, "east": 90.0, "south": 180.0, "west": 270.0}


def frontal_line(a: Building, b: Building, side: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(direction d, outward normal n, offset c) of the frontal facade line on ``side``.

    ``d`` runs from A towards B; points of the line satisfy ``p . n = c`` where ``c`` is the
    largest ``p . n`` over both footprints (the most protruding corner).
    """
    pair = facing_facades(a, b)
    axis = pair.normal_a
    dirs = []
    for bld in (a, b):
        best = None
        for p, q in bld.edges():
            e = q - p
            ln = float(np.hypot(*e))
            if ln < 1e-6:
                continue
            out = np.array([e[1], -e[0]]) / ln  # outward for a counter-clockwise ring
            score = float(out @ side)
            if best is None or score > best[0] + 1e-9 or (abs(score - best[0]) < 1e-9 and ln > best[2]):
                best = (score, e / ln, ln)
        d = best[1] if best[1] @ axis >= 0 else -best[1]
        dirs.append(d * best[2])
    d = np.sum(dirs, axis=0)
    d = d / np.linalg.norm(d)
    n = left_normal(d)
    if n @ side < 0:
        n = -n
    pts = np.vstack([np.asarray(bl.footprint_enu.exterior.coords)[:, :2] for bl in (a, b)])
    return d, n, float(np.max(pts @ n))


def candidate_sides(a: Building, b: Building) -> list[np.ndarray]:
    """The two unit directions across the pair's axis."""
    axis = facing_facades(a, b).normal_a
    v = left_normal(axis)
    return [v, -v]


def choose_side(site: Site, a: Building, b: Building, s: FrontalSettings) -> np.ndarray:
    """The side to fly: the named compass side, or (auto) the one farthest from other buildings."""
    sides = candidate_sides(a, b)
    if s.facing != "auto":
        want = heading_vector(COMPASS[s.facing])
        return max(sides, key=lambda v: float(v @ want))
    others = [bl for name, bl in site.buildings.items() if name not in (a.name, b.name)]
    scored = []
    for v in sides:
        d, n, c = frontal_line(a, b, v)
        s_lo, s_hi = _extent(a, b, d)
        p0 = d * (s_lo - 5.0) + n * (c + s.standoff_m)
        p1 = d * (s_hi + 5.0) + n * (c + s.standoff_m)
        line = LineString([p0, p1])
        clear = min((line.distance(bl.footprint_enu) for bl in others), default=math.inf)
        scored.append((min(clear, 1e6), -heading_deg(v), v))
    scored.sort(key=lambda x: (x[0], x[1]), reverse=True)
    return scored[0][2]


def _extent(a: Building, b: Building, d: np.ndarray) -> tuple[float, float]:
    pts = np.vstack([np.asarray(bl.footprint_enu.exterior.coords)[:, :2] for bl in (a, b)])
    proj = pts @ d
    return float(proj.min()), float(proj.max())


def _pass_stations(m0: float, m1: float, step: float, passes: str) -> np.ndarray:
    """Photo positions along a pass; a column's always start at its bottom (never below min_alt_m)."""
    if passes == "columns" and m1 < m0:
        return stations(m1, m0, step)[::-1]
    return stations(m0, m1, step)


def plan_frontal(site: Site, names: list[str], camera: Camera, s: FrontalSettings,
                 vehicle: VehicleProfile) -> tuple[list[Waypoint], dict]:
    """Vertices and the mode's summary figures for a pair."""
    a, b = (site.building(n) for n in names)
    side = choose_side(site, a, b, s)
    d, n, c = frontal_line(a, b, side)
    plane_c = c + s.standoff_m
    top_m = max(a.height_m, b.height_m)
    mode = s.capture
    pitch = math.radians(s.gimbal_pitch_deg)
    dist_m = s.standoff_m / max(math.cos(pitch), 1e-3)
    width_m, height_m = camera.footprint_m(dist_m, mode)
    if s.passes == "rows":
        trigger_m = width_m * (1.0 - s.front_overlap)
        spacing_m = height_m * (1.0 - s.side_overlap)
        along_len, across_len = width_m, height_m
    else:
        trigger_m = camera.trigger_distance_m(dist_m, s.front_overlap, mode)
        spacing_m = camera.lane_spacing_m(dist_m, s.side_overlap, mode)
        along_len, across_len = height_m, width_m
    side_margin = width_m / 2 if s.side_margin_m is None else s.side_margin_m
    top_margin = height_m / 2 if s.top_margin_m is None else s.top_margin_m
    s_lo, s_hi = _extent(a, b, d)
    s_lo, s_hi = s_lo - side_margin, s_hi + side_margin
    z_lo, z_hi = s.min_alt_m, top_m + top_margin
    if z_hi <= z_lo:
        raise UserError(f"frontal: the roofs ({top_m:.1f} m) plus top margin {top_margin:.1f} m are not "
                        f"above min_alt_m {z_lo:.1f} m")
    yaw = heading_deg(-n)
    speed, frame_step, front = survey_speed(s, vehicle, trigger_m, along_len, camera.min_photo_interval_s)
    base = {"yaw_deg": yaw, "gimbal_pitch_deg": s.gimbal_pitch_deg, "speed_m_s": speed,
            "acceptance_radius_m": s.acceptance_radius_m}

    def at(along_s: float, z: float) -> np.ndarray:
        p = d * along_s + n * plane_c
        return np.array([p[0], p[1], z])

    verts: list[Waypoint] = []
    photo_count = 0
    video_len = 0.0
    passes = _serpentine(s.passes, (s_lo, s_hi), (z_lo, z_hi), spacing_m)
    if s.passes == "rows":
        point = lambda fixed, moving: at(moving, fixed)  # noqa: E731
        turn = s.turnaround_m
    else:
        point = lambda fixed, moving: at(fixed, moving)  # noqa: E731
        turn = 0.0  # a multicopter needs no run-in for a vertical pass; never go below min_alt_m
    for k, (fixed, m0, m1) in enumerate(passes):
        sign = 1.0 if m1 >= m0 else -1.0
        verts.append(Waypoint.at(point(fixed, m0 - sign * turn), **base, segment="turn" if k else "approach"))
        if mode == "video":
            v0 = Waypoint.at(point(fixed, m0), **base, segment="row")
            if k == 0:
                v0.camera_action = "start_video"
            verts += [v0, Waypoint.at(point(fixed, m1), **base, segment="row")]
            video_len += abs(m1 - m0)
            end = m1
        elif s.trigger == "distance":
            st, end = _distance_trigger_span(m0, m1, trigger_m, s)
            verts.append(Waypoint.at(point(fixed, st[0]), **base, segment="row", camera_action="photo_distance",
                                     photo_distance_m=trigger_m))
            verts.append(Waypoint.at(point(fixed, end), **base, segment="row", camera_action="stop_photo_distance"))
            photo_count += len(st)
        else:
            st = _pass_stations(m0, m1, trigger_m, s.passes)
            for x in st:
                verts.append(Waypoint.at(point(fixed, x), **base, segment="row", photo=True))
            photo_count += len(st)
            end = st[-1]
        if turn > 0:
            verts.append(Waypoint.at(point(fixed, end + sign * turn), **base, segment="row"))
    if mode == "video":
        (verts[-2] if s.passes == "rows" and s.turnaround_m > 0 else verts[-1]).camera_action = "stop_video"
    summary = {
        "lane_spacing_m": spacing_m,
        "trigger_distance_m": frame_step,
        "gsd_cm_px": camera.gsd_m(dist_m, mode) * 100.0,
        "front_overlap": front,
        "side_overlap": 1.0 - spacing_m / across_len,
        "standoff_m": s.standoff_m,
        "facing_heading_deg": yaw,
        "plane": {"direction_en": d.tolist(), "normal_en": n.tolist(), "offset_m": plane_c,
                  "along_m": [s_lo, s_hi], "up_m": [z_lo, z_hi]},
        "passes": len(passes),
        "footprint_m": [width_m, height_m],
        "speed_m_s": speed,
    }
    frame_count = int(math.floor(video_len / frame_step)) + len(passes)
    return verts, add_capture_counts(summary, mode, frame_count, photo_count)


def _serpentine(passes: str, along_m: tuple[float, float], up_m: tuple[float, float],
                spacing_m: float) -> list[tuple[float, float, float]]:
    """(fixed coordinate, start, end) of each pass, alternating direction: rows at levels from
    ``up_m[0]`` to ``up_m[1]`` flown along, or columns along the line flown up and down."""
    (s_lo, s_hi), (z_lo, z_hi) = along_m, up_m
    if passes == "rows":
        return [(lv, s_lo, s_hi) if k % 2 == 0 else (lv, s_hi, s_lo)
                for k, lv in enumerate(stations(z_lo, z_hi, spacing_m))]
    return [(cs, z_lo, z_hi) if k % 2 == 0 else (cs, z_hi, z_lo)
            for k, cs in enumerate(stations(s_lo, s_hi, spacing_m))]


def _distance_trigger_span(m0: float, m1: float, trigger_m: float, s: FrontalSettings) -> tuple[np.ndarray, float]:
    """The photo stations of a pass by distance and where the trigger stops: past the last photo
    by half a trigger distance and more than the acceptance radius (an autopilot runs a waypoint's
    commands that early), so the last trigger never races the stop; a downward column cannot go
    below min_alt_m: its photos move up."""
    sign = 1.0 if m1 >= m0 else -1.0
    past = max(trigger_m / 2, s.acceptance_radius_m + 0.25)
    if s.passes == "columns" and sign < 0:
        return stations(m1 + past, m0, trigger_m)[::-1], m1
    st = _pass_stations(m0, m1, trigger_m, s.passes)
    return st, st[-1] + sign * past
