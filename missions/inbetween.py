"""In-between mode: rows along the centreline of the gap between two facing facades.

The centreline is the bisector of the two facade lines (``site.facing_facades``): every point
of it is equally far from both facades, also when they are not parallel. It is flown only where
the perpendicular feet on both facade segments exist (the part of the gap that has a facade on
both sides), plus ``approach_m`` outside at each end to enter and leave the gap level.

Rows are stacked from ``min_alt_m`` up to the lower roof less ``top_margin_m``, serpentine,
climbing outside the gap. The camera faces forward along the path (as in the paper), or toward
a facade (``yaw_mode``; ``alternate`` flies every level twice, out looking at A and back looking
at B). The default, ``auto``, is forward where a forward camera sees both facades within
``look_distance_m`` ahead (a gap up to about 11 m with the default camera) and ``alternate`` in a
wider gap, where a forward camera would see little more than the walls' far ends. Overlap for a forward camera is counted at ``look_distance_m`` ahead: consecutive frames
are ``look_distance_m * (1 - front_overlap)`` apart (so the speed is that times ``fps``, capped
at ``max_speed_m_s``), rows are the frame height at ``look_distance_m``
times ``(1 - side_overlap)`` apart. A camera turned to a facade counts overlap on the facade at
the narrowest half gap, like a frontal pass: frames ``frame width * (1 - front_overlap)`` apart,
rows ``frame height * (1 - side_overlap)`` apart.

The plan is refused when the narrowest gap is less than ``2 * min_clearance_m`` plus the
vehicle's size.
"""

from __future__ import annotations

import math

import numpy as np

from uvrsab_gcs.camera import Camera
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Site, facing_facades

from .capture import add_capture_counts, photo_speed_m_s
from .feasibility import VehicleProfile
from .geometry import heading_deg, left_normal
from .model import Waypoint
from .settings import InBetweenSettings


def gap_centreline(site: Site, a_name: str, b_name: str) -> dict:
    """The equidistant line of the gap: ``origin``, unit ``direction`` (along A's facade), the
    parameter range ``[s_lo, s_hi]`` with facades on both sides, and the half-gap there."""
    a, b = site.building(a_name), site.building(b_name)
    pair = facing_facades(a, b)
    pa0, pa1 = pair.edge_a
    pb0, pb1 = pair.edge_b
    n_a = pair.normal_a
    ub = (pb1 - pb0) / np.linalg.norm(pb1 - pb0)
    n_b = left_normal(ub)
    if n_b @ n_a > 0:
        n_b = -n_b
    c_a, c_b = float(n_a @ pa0), float(n_b @ pb0)
    w = n_a - n_b
    wn = float(np.linalg.norm(w))
    w_hat = w / wn
    origin = w_hat * (c_a - c_b) / wn
    d = left_normal(w_hat)
    ua = (pa1 - pa0) / np.linalg.norm(pa1 - pa0)
    if d @ ua < 0:
        d = -d
    lo, hi = -math.inf, math.inf
    for p0, p1 in ((pa0, pa1), (pb0, pb1)):
        seg = p1 - p0
        L2 = float(seg @ seg)
        # foot parameter tau(s) = ((origin + s d) - p0) . seg / L2 must be within [0, 1]
        k0 = float((origin - p0) @ seg) / L2
        k1 = float(d @ seg) / L2
        if abs(k1) < 1e-12:
            raise UserError(f"in-between: the facades of {a_name!r} and {b_name!r} do not run along each other")
        r = sorted(((0.0 - k0) / k1, (1.0 - k0) / k1))
        lo, hi = max(lo, r[0]), min(hi, r[1])
    if hi - lo < 0.5:
        raise UserError(f"in-between: the facing facades of {a_name!r} and {b_name!r} overlap by only "
                        f"{max(0.0, hi - lo):.2f} m along the gap")
    half = [float(n_a @ (origin + s * d) - c_a) for s in (lo, hi)]
    return {"origin": origin, "direction": d, "s_lo": lo, "s_hi": hi, "half_gap_m": half,
            "normal_a": n_a, "pair": pair}


def forward_sight_m(camera: Camera, capture: str, half_gap_m: float) -> float:
    """How far ahead along the gap a forward camera first sees a facade ``half_gap_m`` to its side:
    where the facade enters the frame's edge, ``half_gap / tan(HFOV / 2)``."""
    hfov_deg, _ = camera.fov_deg(capture)
    return half_gap_m / math.tan(math.radians(hfov_deg) / 2.0)


def auto_yaw_mode(camera: Camera, capture: str, half_gap_m: float, look_distance_m: float) -> str:
    """``forward`` (the paper's camera) where it sees both facades within ``look_distance_m``
    ahead; in a wider gap a forward camera sees little more than the walls' far ends, so the
    camera is turned to the facades (``alternate``)."""
    return "forward" if forward_sight_m(camera, capture, half_gap_m) <= look_distance_m else "alternate"


def plan_in_between(site: Site, names: list[str], camera: Camera, s: InBetweenSettings,
                    vehicle: VehicleProfile) -> tuple[list[Waypoint], dict]:
    """Vertices and the mode's summary figures for a pair; refuses a gap too narrow to fly."""
    a, b = (site.building(n) for n in names)
    pair = facing_facades(a, b)
    need_m = _required_gap_m(a, b, pair, s, vehicle)
    cl = gap_centreline(site, a.name, b.name)
    lo, hi = cl["s_lo"], cl["s_hi"]
    mode = s.capture
    if s.yaw_mode == "auto":  # s is the planner's own copy: the mission records the choice made
        s.yaw_mode = auto_yaw_mode(camera, mode, max(cl["half_gap_m"]), s.look_distance_m)
    facing = s.yaw_mode != "forward"
    # a forward camera counts overlap at look_distance_m ahead; a camera turned to a facade
    # counts it on the facade, at the narrowest half gap (the nearest the facade comes)
    view_m = min(cl["half_gap_m"]) if facing else s.look_distance_m
    frame_w, frame_h = camera.footprint_m(view_m, mode)
    levels, nominal_row_m = _row_levels(a, b, s, frame_h)
    row_m = float(levels[1] - levels[0]) if len(levels) > 1 else 0.0
    along_m = frame_w if facing else s.look_distance_m
    step_m, n_steps, speed = _steps_and_speed(s, camera, vehicle, along_m, hi - lo)
    passes = _passes(s, levels, cl["normal_a"])
    verts, photo_count = _pass_waypoints(passes, cl, s, speed, step_m, n_steps)
    gap_len = hi - lo
    summary = {
        "lane_spacing_m": row_m,
        "row_spacing_nominal_m": nominal_row_m,
        "trigger_distance_m": step_m,
        "gsd_cm_px": camera.gsd_m(view_m, mode) * 100.0,
        "view_distance_m": view_m,
        "frame_m": [frame_w, frame_h],
        "passes": len(passes),
        "front_overlap": 1.0 - step_m / along_m,
        "side_overlap": (1.0 - row_m / frame_h) if len(levels) > 1 else None,
        "rows": len(levels),
        "row_alts_m": [float(z) for z in levels],
        "gap_m": pair.gap_m,
        "min_gap_m": pair.min_gap_m,
        "gap_length_m": gap_len,
        "required_gap_m": need_m,
        "centreline": {"origin_en": cl["origin"].tolist(), "direction_en": cl["direction"].tolist(),
                       "s_range_m": [lo, hi]},
        "speed_m_s": speed,
    }
    frame_count = len(passes) * (int(math.floor(gap_len / step_m)) + 1)
    return verts, add_capture_counts(summary, mode, frame_count, photo_count)


def _required_gap_m(a, b, pair, s: InBetweenSettings, vehicle: VehicleProfile) -> float:
    """The narrowest gap the vehicle may fly (2 x clearance + its size); refuses a narrower one."""
    need_m = 2 * s.min_clearance_m + vehicle.size_m
    if pair.min_gap_m < need_m - 1e-9:
        raise UserError(
            f"in-between: the gap between {a.name!r} and {b.name!r} is {pair.min_gap_m:.2f} m at its narrowest; "
            f"flying it needs 2 x min_clearance_m {s.min_clearance_m:.2f} m + vehicle size {vehicle.size_m:.2f} m "
            f"({vehicle.name}) = {need_m:.2f} m; use frontal or roof mode")
    return need_m


def _row_levels(a, b, s: InBetweenSettings, frame_h_m: float) -> tuple[np.ndarray, float]:
    """The rows' altitudes from ``min_alt_m`` up to the lower roof less ``top_margin_m``, and the
    nominal row spacing (``row_spacing_m`` or the frame height less the side overlap)."""
    z_hi = min(a.height_m, b.height_m) - s.top_margin_m
    z_lo = s.min_alt_m
    if z_hi < z_lo:
        raise UserError(f"in-between: the lower roof ({min(a.height_m, b.height_m):.1f} m) less top_margin_m "
                        f"{s.top_margin_m:.1f} m is below min_alt_m {z_lo:.1f} m: no row fits")
    nominal_row_m = s.row_spacing_m if s.row_spacing_m is not None else frame_h_m * (1.0 - s.side_overlap)
    if s.rows is not None:
        n_rows = s.rows
    else:
        n_rows = int(math.ceil((z_hi - z_lo) / nominal_row_m - 1e-9)) + 1 if z_hi > z_lo else 1
    levels = np.array([z_hi]) if n_rows == 1 else np.linspace(z_lo, z_hi, n_rows)
    return levels, nominal_row_m


def _steps_and_speed(s: InBetweenSettings, camera: Camera, vehicle: VehicleProfile, along_m: float,
                     gap_len_m: float) -> tuple[float, int, float]:
    """The step between frames (or the trigger distance), the number of photo steps along the gap
    and the speed: the overlap's step times ``fps`` (or the user's speed), capped, and slowed to the
    camera's photo interval for photos."""
    step_m = along_m * (1.0 - s.front_overlap)
    speed = s.speed_m_s if s.speed_m_s is not None else s.fps * step_m
    speed = min(speed, s.max_speed_m_s, vehicle.max_speed_m_s)
    # photos at waypoints: the gap's length in equal steps of at most step_m (a last, shorter step
    # would leave the camera less than its photo interval there)
    n_steps = max(1, int(math.ceil(gap_len_m / step_m - 1e-9))) if gap_len_m > 0 else 1
    photo_step_m = gap_len_m / n_steps if s.capture == "photo" and s.trigger != "distance" and gap_len_m > 0 else step_m
    if s.capture == "photo" and s.speed_m_s is None:  # the camera's photo interval
        speed = photo_speed_m_s(speed, photo_step_m, camera.min_photo_interval_s)
    if s.capture == "video":
        step_m = speed / s.fps
    return step_m, n_steps, speed


def _passes(s: InBetweenSettings, levels: np.ndarray, n_a: np.ndarray) -> list[tuple[float, float | None]]:
    """(altitude, camera yaw or None for forward) of each pass, in flying order."""
    yaw_a, yaw_b = heading_deg(-n_a), heading_deg(n_a)
    if s.yaw_mode == "alternate":  # every level twice: out looking at A, back looking at B
        return [(z, yaw) for z in levels for yaw in (yaw_a, yaw_b)]
    return [(z, {"toward_a": yaw_a, "toward_b": yaw_b}.get(s.yaw_mode)) for z in levels]


def _pass_waypoints(passes, cl: dict, s: InBetweenSettings, speed: float, step_m: float,
                    n_steps: int) -> tuple[list[Waypoint], int]:
    """The serpentine passes' waypoints (run-in, the gap, run-out) and the photos they take."""
    origin, d, lo, hi = cl["origin"], cl["direction"], cl["s_lo"], cl["s_hi"]
    verts: list[Waypoint] = []
    photo_count = 0
    for k, (z, facade_yaw) in enumerate(passes):
        s0, s1 = (lo, hi) if k % 2 == 0 else (hi, lo)
        sign = 1.0 if s1 >= s0 else -1.0
        yaw = heading_deg(sign * d) if facade_yaw is None else facade_yaw
        base = {"yaw_deg": yaw, "gimbal_pitch_deg": s.gimbal_pitch_deg, "speed_m_s": speed,
                "acceptance_radius_m": min(s.acceptance_radius_m, 0.5)}

        def at(x: float) -> np.ndarray:
            p = origin + x * d
            return np.array([p[0], p[1], z])

        verts.append(Waypoint.at(at(s0 - sign * s.approach_m), **base, segment="turn" if k else "approach"))
        if s.capture == "video":
            if k == 0:  # record from the run-in so the facades' ends get the overlap too
                verts[-1].camera_action = "start_video"
            verts += [Waypoint.at(at(s0), **base, segment="approach"), Waypoint.at(at(s1), **base, segment="gap")]
        elif s.trigger == "distance":
            photo_count += _distance_trigger_pass(verts, at, s0, s1, sign, step_m, base, s.approach_m)
        else:
            st = np.linspace(s0, s1, n_steps + 1)  # ends at s1: never leave the gap part with facades on both sides
            verts.append(Waypoint.at(at(s0), **base, segment="approach", photo=True))
            for x in st[1:]:
                verts.append(Waypoint.at(at(x), **base, segment="gap", photo=True))
            photo_count += len(st)
        verts.append(Waypoint.at(at(s1 + sign * s.approach_m), **base, segment="approach"))
    if s.capture == "video":
        verts[-1].camera_action = "stop_video"
    return verts, photo_count


def _distance_trigger_pass(verts: list[Waypoint], at, s0: float, s1: float, sign: float, step_m: float,
                           base: dict, approach_m: float) -> int:
    """One pass's photos by distance (DO_SET_CAM_TRIGG_DIST) appended to ``verts``; their count."""
    verts.append(Waypoint.at(at(s0), **base, segment="approach", camera_action="photo_distance",
                             photo_distance_m=step_m))
    # stop past the last photo by half a trigger distance and more than the acceptance
    # radius (an autopilot runs a waypoint's commands that early): never racing it
    rest_m = abs(s1 - s0) - step_m * math.floor(abs(s1 - s0) / step_m + 1e-9)
    need_m = max(step_m / 2, base["acceptance_radius_m"] + 0.25)
    if rest_m >= need_m:
        verts.append(Waypoint.at(at(s1), **base, segment="gap", camera_action="stop_photo_distance"))
    else:
        past = min(need_m - rest_m, approach_m / 2)
        verts.append(Waypoint.at(at(s1), **base, segment="gap"))
        verts.append(Waypoint.at(at(s1 + sign * past), **base, segment="approach",
                                 camera_action="stop_photo_distance"))
    return int(math.floor(abs(s1 - s0) / step_m + 1e-9)) + 1
