"""The feasibility check: is a mission safe and flyable for this site and vehicle?

``check_mission`` runs on every plan (the planner fills ``mission.violations`` with it) and
again before upload (the link calls it on the mission it is about to send). It never raises for
an unsafe plan: it returns a list of violations, each a dict

``{"code", "item", "message", "value", "limit", ...}``

(a ``missions.model.Violation``; its ``as_dict()`` is that dict) where ``item`` is the waypoint
index the problem starts at (``None`` for whole-mission problems) and ``message`` names the
item and the numbers. Codes:

* ``clearance``: a path segment passes closer than ``min_clearance_m`` to a building (every
  building of the site, surveyed or not; the building is a prism from the ground to its roof, so
  flying over a roof counts the vertical distance). Horizontal and vertical segments are exact;
  oblique ones are sampled every ``CLEARANCE_SAMPLE_M``.
* ``max_altitude`` / ``min_altitude``: above ``max_alt_m`` (default 120 m above ground) or below
  ``min_alt_m`` above ground (the takeoff and landing at home are not counted).
* ``geofence``: outside the mission's inclusion polygon, or farther than ``geofence_radius_m``
  from home.
* ``battery``: the estimated duration uses more than ``100 - reserve_pct`` % of the vehicle's
  flight time.
* ``item_count``: more MAVLink mission items than the vehicle accepts.
* ``gsd``: the ground-sampling distance is coarser than the target (the paper's distance work
  needs about 1 cm/px).
* ``speed``: a leg is faster than the vehicle's maximum speed.
* ``photo_interval``: photos (at waypoints or by distance) come faster than the camera can take
  them: the estimated time between two photos (``waypoint_times_s``, or the trigger distance over
  the leg's speed) is below the camera's ``min_photo_interval_s`` (2 s unless the camera profile
  says otherwise). One violation for the mission, at the first such photo, with the shortest
  interval as its value.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Site

from .model import Mission, Violation, Waypoint

CLEARANCE_SAMPLE_M = 0.05
ACCEL_M_S2 = 3.0  # a multicopter brakes and re-accelerates at a sharp corner: about v / a extra
SHARP_TURN_DEG = 30.0


@dataclass(frozen=True)
class VehicleProfile:
    """What the planner and the check need to know about an aircraft."""

    name: str
    max_speed_m_s: float
    cruise_speed_m_s: float
    max_climb_m_s: float
    flight_time_s: float  # endurance on a full battery, hover/cruise mix
    size_m: float  # diagonal span including propellers
    max_mission_items: int
    max_descent_m_s: float = 2.0
    description: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


VEHICLES: dict[str, VehicleProfile] = {v.name: v for v in [
    VehicleProfile("mavic_mini", 13.0, 5.0, 2.0, 18 * 60, 0.30, 1000, 1.5,
                   "Mavic Mini class (249 g, 30 min rated, 18 min planned endurance; the paper's aircraft) "
                   "flown through a MAVLink autopilot or the simulated vehicle"),
    VehicleProfile("mini_2", 16.0, 5.0, 5.0, 20 * 60, 0.32, 99, 3.5, "DJI Mini 2 (DJI waypoint limit 99)"),
    VehicleProfile("phantom4_pro", 20.0, 8.0, 6.0, 22 * 60, 0.50, 99, 4.0, "DJI Phantom 4 Pro V2"),
    VehicleProfile("mavic3", 21.0, 8.0, 6.0, 30 * 60, 0.50, 99, 6.0, "DJI Mavic 3"),
    VehicleProfile("x500", 12.0, 5.0, 3.0, 18 * 60, 0.65, 2000, 1.5, "Holybro X500 v2 (PX4 reference frame)"),
    VehicleProfile("px4_sitl", 12.0, 5.0, 3.0, 25 * 60, 0.50, 2000, 1.5, "PX4 SITL iris/x500 and the simulated vehicle"),
]}

DEFAULT_VEHICLE = "mavic_mini"


def load_vehicle(name: str | VehicleProfile | None) -> VehicleProfile:
    """A vehicle profile by name (``None``: the default, the paper's Mavic Mini)."""
    if isinstance(name, VehicleProfile):
        return name
    key = name or DEFAULT_VEHICLE
    if key not in VEHICLES:
        raise UserError(f"unknown vehicle {key!r}; profiles: {', '.join(VEHICLES)}")
    return VEHICLES[key]


_LIMIT_SETTINGS = {  # planner setting -> the Limits field it sets
    "min_clearance_m": "min_clearance_m", "max_alt_m": "max_alt_m", "min_alt_m": "min_alt_m",
    "geofence_radius_m": "geofence_radius_m", "reserve_pct": "reserve_pct", "gsd_target_cm_px": "max_gsd_cm_px",
}


@dataclass(frozen=True)
class Limits:
    """The numbers the check compares against; ``None`` switches a check off."""

    min_clearance_m: float = 3.0
    max_alt_m: float = 120.0  # above the site's ground
    min_alt_m: float = 2.0
    geofence_radius_m: float | None = None
    reserve_pct: float = 25.0
    max_gsd_cm_px: float | None = None

    @classmethod
    def from_settings(cls, settings: dict | None) -> "Limits":
        """Limits taken from a mission's settings (same field names where they exist)."""
        s = settings or {}
        return cls(**{limit: float(s[name]) for name, limit in _LIMIT_SETTINGS.items() if s.get(name) is not None})

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------------------------------
# the check


def check_mission(mission: Mission, site: Site, vehicle: VehicleProfile | str | None = None,
                  limits: Limits | dict | None = None, *, clearance_table: list | None = None) -> list[Violation]:
    """Every way ``mission`` is unsafe or unflyable for ``site`` and ``vehicle``; ``[]`` when none.

    ``limits`` defaults to ``Limits.from_settings(mission.settings)``; a dict overrides single
    fields of that default. ``clearance_table`` is ``clearances(...)`` when the caller has it.
    """
    vehicle = load_vehicle(vehicle)
    base = Limits.from_settings(mission.settings)
    if isinstance(limits, dict):
        unknown = set(limits) - {f.name for f in fields(Limits)}
        if unknown:
            raise UserError(f"unknown limits: {', '.join(sorted(unknown))}")
        limits = Limits(**{**base.as_dict(), **limits})
    limits = limits or base
    wps = mission.waypoints
    out: list[Violation] = []
    if not wps:
        return [_v("empty", None, "the mission has no waypoints")]
    pts = waypoint_points(wps)
    home = home_point(mission, pts)
    table = clearance_table if clearance_table is not None else clearances(pts, home, site)
    out += _check_clearance(table, limits.min_clearance_m)
    out += _check_altitude(pts, limits)
    out += _check_geofence(mission, pts, site, home, limits)
    out += _check_speed(wps, vehicle)
    out += _check_photo_interval(mission, vehicle)
    duration_s = estimate_duration_s(mission, vehicle)
    usable_pct = 100.0 - limits.reserve_pct
    used_pct = 100.0 * duration_s / vehicle.flight_time_s
    if used_pct > usable_pct:
        out.append(_v("battery", None,
                      f"estimated flight {duration_s / 60:.1f} min uses {used_pct:.0f} % of the "
                      f"{vehicle.name}'s {vehicle.flight_time_s / 60:.0f} min battery; at most "
                      f"{usable_pct:.0f} % allowed ({limits.reserve_pct:.0f} % reserve)",
                      value=round(used_pct, 1), limit=usable_pct))
    from .export import mavlink_items  # local: export imports nothing from here, but keep it lazy

    n_items = len(mavlink_items(mission))
    if n_items > vehicle.max_mission_items:
        out.append(_v("item_count", None,
                      f"the mission needs {n_items} MAVLink items; the {vehicle.name} accepts at most "
                      f"{vehicle.max_mission_items} (use trigger=distance or fewer lanes)",
                      value=n_items, limit=vehicle.max_mission_items))
    gsd = mission.summary.gsd_cm_px if mission.summary else None
    if limits.max_gsd_cm_px is not None and gsd is not None and gsd > limits.max_gsd_cm_px + 1e-9:
        out.append(_v("gsd", None,
                      f"ground-sampling distance {gsd:.2f} cm/px is coarser than the target "
                      f"{limits.max_gsd_cm_px:.2f} cm/px (fly closer)",
                      value=round(gsd, 3), limit=limits.max_gsd_cm_px))
    return out


def check_saved_mission(mission: Mission, vehicle: VehicleProfile | str | None = None,
                        limits: Limits | dict | None = None) -> list[Violation]:
    """``check_mission`` against the site embedded in the mission (what the link runs before
    upload). The vehicle defaults to the one the mission was planned for."""
    if not mission.site:
        raise UserError("the mission carries no site: cannot check clearances (plan it with uvrsab plan)")
    from uvrsab_gcs.site import site_from_geojson

    site = site_from_geojson(mission.site, name="mission site")
    if vehicle is None:
        vehicle = mission.summary.vehicle if mission.summary else None
    return check_mission(mission, site, vehicle, limits)


def _v(code: str, item: int | None, message: str, value=None, limit=None, **extra) -> Violation:
    return Violation(code, item, message, value, limit, extra)


def waypoint_points(wps: list[Waypoint]) -> np.ndarray:
    """(N, 3) ENU positions of the waypoints."""
    return np.array([[w.east_m, w.north_m, w.up_m] for w in wps], float)


def home_point(mission: Mission, pts: np.ndarray | None = None) -> np.ndarray:
    """ENU position of home (on the ground below the first waypoint when the mission has none)."""
    h = mission.home
    if h is not None and h.has_enu:
        return np.array([h.east_m, h.north_m, h.up_m or 0.0], float)
    pts = waypoint_points(mission.waypoints) if pts is None else pts
    return np.array([pts[0, 0], pts[0, 1], 0.0])


def path_with_takeoff(pts: np.ndarray, home: np.ndarray) -> list[tuple[int | None, np.ndarray, np.ndarray]]:
    """Flown legs as (waypoint index the leg ends at, start, end): the climb over home, then the path.

    The takeoff leg goes straight up from home to the first waypoint's altitude and then across;
    its index is 0. After the last waypoint the vehicle returns to launch (not a leg here: the
    planner ends every mission over home at a safe height).
    """
    legs = []
    top = np.array([home[0], home[1], pts[0, 2]])
    legs.append((0, home, top))
    legs.append((0, top, pts[0]))
    for i in range(1, len(pts)):
        legs.append((i, pts[i - 1], pts[i]))
    return legs


def segment_clearance_m(p0: np.ndarray, p1: np.ndarray, footprint: Polygon, height_m: float) -> float:
    """Smallest 3D distance from the segment p0-p1 (ENU) to a prism (footprint x [0, height_m])."""
    dz0, dz1 = p0[2] - height_m, p1[2] - height_m
    horiz = float(np.hypot(*(p1[:2] - p0[:2])))
    if horiz < 1e-9:  # vertical: the horizontal distance is fixed, the lowest point is nearest
        d = footprint.distance(Point(p0[:2]))
        dz = max(0.0, min(dz0, dz1))
        return math.hypot(d, dz)
    if abs(p1[2] - p0[2]) < 1e-9:  # level: exact
        d = footprint.distance(LineString([p0[:2], p1[:2]]))
        return math.hypot(d, max(0.0, dz0))
    # oblique: zero if the part below the roof crosses the footprint, else sample and refine
    t_lo, t_hi = 0.0, 1.0
    tz = (height_m - p0[2]) / (p1[2] - p0[2])
    if p1[2] > p0[2]:
        t_hi = min(1.0, tz)
    else:
        t_lo = max(0.0, tz)
    if t_hi > t_lo:
        q0, q1 = p0[:2] + t_lo * (p1[:2] - p0[:2]), p0[:2] + t_hi * (p1[:2] - p0[:2])
        if footprint.intersects(LineString([q0, q1]) if t_hi - t_lo > 1e-12 else Point(q0)):
            return 0.0

    def clear(t):
        xy = p0[:2] + np.atleast_1d(t)[:, None] * (p1[:2] - p0[:2])
        z = p0[2] + np.atleast_1d(t) * (p1[2] - p0[2])
        return np.hypot(shapely.distance(shapely.points(xy), footprint), np.maximum(0.0, z - height_m))

    from scipy.optimize import minimize_scalar  # only oblique legs need it; keep imports light

    n = max(2, int(math.ceil(math.dist(p0, p1) / CLEARANCE_SAMPLE_M)) + 1)
    t = np.linspace(0.0, 1.0, n)
    c = clear(t)
    k = int(np.argmin(c))
    a, b = t[max(0, k - 1)], t[min(n - 1, k + 1)]
    res = minimize_scalar(lambda x: float(clear(x)[0]), bounds=(a, b), method="bounded",
                          options={"xatol": 1e-4 / max(1.0, math.dist(p0, p1))})
    return float(min(c[k], res.fun))


def clearances(pts: np.ndarray, home: np.ndarray, site: Site) -> list[tuple[int, str, float]]:
    """(leg end index, building, clearance in m) for every leg and building."""
    out = []
    for idx, a, b in path_with_takeoff(pts, home):
        for name, bld in site.buildings.items():
            out.append((idx, name, segment_clearance_m(a, b, bld.footprint_enu, bld.height_m)))
    return out


def mission_clearances(mission: Mission, site: Site) -> list[tuple[int, str, float]]:
    """``clearances`` for a mission's legs (takeoff climb included)."""
    pts = waypoint_points(mission.waypoints)
    return clearances(pts, home_point(mission, pts), site)


def min_clearance_m(mission: Mission, site: Site, buildings: list[str] | None = None,
                    clearance_table: list | None = None) -> float:
    """The smallest clearance from any leg of the mission to any (or the named) building."""
    table = clearance_table if clearance_table is not None else mission_clearances(mission, site)
    vals = [c for _, name, c in table if buildings is None or name in buildings]
    return float(min(vals)) if vals else float("inf")


def _check_clearance(table, need_m: float) -> list[Violation]:
    worst: dict[tuple[int, str], float] = {}
    for idx, name, c in table:
        if c < need_m - 1e-6:
            worst[(idx, name)] = min(c, worst.get((idx, name), math.inf))
    out = []
    for (idx, name), c in sorted(worst.items()):
        leg = "takeoff climb to waypoint 0" if idx == 0 else f"leg from waypoint {idx - 1} to {idx}"
        out.append(_v("clearance", idx,
                      f"{leg} passes {c:.2f} m from building {name!r} (needs {need_m:.2f} m)",
                      building=name, value=round(c, 3), limit=need_m))
    return out


def _check_altitude(pts: np.ndarray, limits: Limits) -> list[Violation]:
    out = []
    for i, p in enumerate(pts):
        if limits.max_alt_m is not None and p[2] > limits.max_alt_m + 1e-6:
            out.append(_v("max_altitude", i, f"waypoint {i} is {p[2]:.1f} m above ground, over the "
                          f"{limits.max_alt_m:.0f} m limit", value=round(float(p[2]), 2), limit=limits.max_alt_m))
        if limits.min_alt_m is not None and p[2] < limits.min_alt_m - 1e-6:
            out.append(_v("min_altitude", i, f"waypoint {i} is {p[2]:.1f} m above ground, under the "
                          f"{limits.min_alt_m:.1f} m minimum", value=round(float(p[2]), 2), limit=limits.min_alt_m))
    return out


def geofence_polygon_enu(mission: Mission, site: Site) -> Polygon | None:
    """The mission's inclusion geofence in ENU metres (``None`` when it has none)."""
    if len(mission.geofence) < 3:
        return None
    lat = np.array([p[0] for p in mission.geofence])
    lon = np.array([p[1] for p in mission.geofence])
    e, n, _ = site.frame.to_enu(lat, lon, site.frame.alt0_m)
    return Polygon(np.column_stack([e, n])).buffer(0)


def _check_geofence(mission: Mission, pts, site: Site, home, limits: Limits) -> list[Violation]:
    out = []
    fence = geofence_polygon_enu(mission, site)
    if fence is not None:
        inside = shapely.contains_xy(fence.buffer(1e-6), pts[:, 0], pts[:, 1])
        for i in np.flatnonzero(~inside):
            d = fence.exterior.distance(Point(pts[i, :2]))
            out.append(_v("geofence", int(i), f"waypoint {i} is {d:.1f} m outside the geofence polygon",
                          value=round(float(d), 2), limit=0.0))
    if limits.geofence_radius_m is not None:
        r = np.hypot(pts[:, 0] - home[0], pts[:, 1] - home[1])
        for i in np.flatnonzero(r > limits.geofence_radius_m + 1e-6):
            out.append(_v("geofence", int(i), f"waypoint {i} is {r[i]:.1f} m from home, beyond the "
                          f"{limits.geofence_radius_m:.0f} m radius", value=round(float(r[i]), 2),
                          limit=limits.geofence_radius_m))
    return out


def _check_speed(wps: list[Waypoint], vehicle: VehicleProfile) -> list[Violation]:
    out = []
    for i, w in enumerate(wps):
        if w.speed_m_s is not None and w.speed_m_s > vehicle.max_speed_m_s + 1e-9:
            out.append(_v("speed", i, f"waypoint {i} asks for {w.speed_m_s:.1f} m/s; the {vehicle.name} "
                          f"flies at most {vehicle.max_speed_m_s:.1f} m/s", value=w.speed_m_s,
                          limit=vehicle.max_speed_m_s))
    return out


# ---------------------------------------------------------------------------------------------
# duration and length


def path_length_m(mission: Mission) -> float:
    """3D length of the path through the waypoints (takeoff climb and return not included)."""
    pts = waypoint_points(mission.waypoints)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def _timeline(mission: Mission, vehicle: VehicleProfile) -> tuple[np.ndarray, np.ndarray, float]:
    """(time each waypoint is reached, seconds from take-off; each leg's flying time (the leg
    leaving waypoint i, the last 0); time leaving the last waypoint): the model of
    ``estimate_duration_s``."""
    wps = mission.waypoints
    pts = waypoint_points(wps)
    home = home_point(mission, pts)
    t = max(0.0, pts[0, 2] - home[2]) / vehicle.max_climb_m_s
    speed = vehicle.cruise_speed_m_s
    t += float(np.hypot(*(pts[0, :2] - home[:2]))) / speed
    arrive, legs = np.zeros(len(pts)), np.zeros(len(pts))
    for i in range(len(pts)):
        arrive[i] = t
        t += wps[i].hold_s
        if wps[i].speed_m_s:
            speed = min(wps[i].speed_m_s, vehicle.max_speed_m_s)
        if i + 1 == len(pts):
            break
        d = pts[i + 1] - pts[i]
        h = float(np.hypot(d[0], d[1]))
        rate = vehicle.max_climb_m_s if d[2] > 0 else vehicle.max_descent_m_s
        leg_s = max(h / speed, abs(float(d[2])) / rate)
        legs[i] = leg_s
        t += leg_s
        if 0 < i and leg_s > 0 and _turn_deg(pts[i - 1], pts[i], pts[i + 1]) > SHARP_TURN_DEG:
            t += math.hypot(h, float(d[2])) / leg_s / ACCEL_M_S2
    return arrive, legs, float(t)


def waypoint_times_s(mission: Mission, vehicle: VehicleProfile | str | None = None) -> np.ndarray:
    """Estimated time (seconds from take-off) at which the vehicle reaches each waypoint."""
    if not mission.waypoints:
        return np.zeros(0)
    return _timeline(mission, load_vehicle(vehicle))[0]


def estimate_duration_s(mission: Mission, vehicle: VehicleProfile) -> float:
    """Flight time estimate: takeoff climb, every leg at its speed (horizontal and vertical
    limits), braking and re-accelerating at each sharp corner (``v / ACCEL_M_S2``), waypoint
    holds, and the return to launch and descent.

    A waypoint's ``speed_m_s`` applies to the leg leaving it (as DO_CHANGE_SPEED does);
    ``None`` keeps the previous speed (the vehicle's cruise speed at the start).
    """
    wps = mission.waypoints
    if not wps:
        return 0.0
    pts = waypoint_points(wps)
    home = home_point(mission, pts)
    t = _timeline(mission, vehicle)[2]
    # return to launch at cruise speed, then descend
    t += float(np.hypot(*(pts[-1, :2] - home[:2]))) / vehicle.cruise_speed_m_s
    t += max(0.0, pts[-1, 2] - home[2]) / vehicle.max_descent_m_s
    return float(t)


DEFAULT_MIN_PHOTO_INTERVAL_S = 2.0  # uvrsab_gcs.camera.Camera.min_photo_interval_s's default


def photo_intervals_s(mission: Mission, vehicle: VehicleProfile | str | None = None) -> list[tuple[int, float]]:
    """(waypoint index, seconds since the previous photo) for every photo a photo-mode mission
    takes: photos at waypoints from the estimated arrival times, photos by distance from the
    trigger distance over the speed of each leg that triggers them."""
    wps = mission.waypoints
    if not wps or mission.camera_mode != "photo":
        return []
    arrive, legs, _ = _timeline(mission, load_vehicle(vehicle))
    pts = waypoint_points(wps)
    out, last, every_m = [], None, None
    for i, w in enumerate(wps):
        if w.photo:  # taken after the waypoint's hold, in every export
            at_s = float(arrive[i] + (w.hold_s or 0.0))
            if last is not None:
                out.append((i, at_s - last))
            last = at_s
        if w.camera_action == "photo_distance" and w.photo_distance_m:
            every_m = float(w.photo_distance_m)
        elif w.camera_action == "stop_photo_distance":
            every_m = None
        if every_m and i + 1 < len(wps) and legs[i] > 0:
            length = float(np.linalg.norm(pts[i + 1] - pts[i]))
            if length >= every_m:  # at least two photos on the leg
                out.append((i, every_m * legs[i] / length))
    return out


def _check_photo_interval(mission: Mission, vehicle: VehicleProfile) -> list[Violation]:
    need = float((mission.camera or {}).get("min_photo_interval_s") or DEFAULT_MIN_PHOTO_INTERVAL_S)
    fast = [(i, dt) for i, dt in photo_intervals_s(mission, vehicle) if dt < need - 1e-9]
    if not fast:
        return []
    first = fast[0][0]
    worst_i, worst = min(fast, key=lambda x: x[1])
    rate = f"{1.0 / worst:.1f} photos a second" if worst > 0 else "photos at no interval"
    cam = (mission.camera or {}).get("name", "camera")
    pts = waypoint_points(mission.waypoints)
    a, b = (worst_i, worst_i + 1) if worst_i + 1 < len(pts) else (worst_i - 1, worst_i)
    d = pts[b] - pts[a]
    if abs(float(d[2])) > float(np.hypot(d[0], d[1])):  # a vertical pass: the climb rate sets the pace
        fix = ("the vehicle climbs and descends at its own rate on vertical passes: lower the front overlap, "
               "use trigger=waypoints (the planner then holds for the camera), or capture video")
    else:
        fix = "lower the front overlap, fly slower, or capture video"
    return [_v("photo_interval", first,
               f"{len(fast)} photo(s) from waypoint {first} come faster than the {cam} can take them: "
               f"{worst:.2f} s apart at waypoint {worst_i} ({rate}); it needs at least {need:g} s between photos "
               f"({fix})", value=round(worst, 3), limit=need, photos=len(fast))]


def _turn_deg(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    u = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    v = (c[0] - b[0], c[1] - b[1], c[2] - b[2])
    nu, nv = math.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2), math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if nu < 1e-9 or nv < 1e-9:
        return 0.0
    cos = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (nu * nv)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))
