"""``plan_mission``: one entry point for the three capture modes (the CLI and the TUI call it).

It validates the request, runs the mode's planner (``missions.roof``, ``missions.frontal``,
``missions.inbetween``), wraps the pattern with a safe entry and exit (take off, climb or
descend to the first vertex; after the last, climb to ``transit_margin_m`` over the tallest
building and fly back over home, where the mission's RETURN_TO_LAUNCH lands), fills the summary,
the geofence and the embedded site and camera, and runs the feasibility check. An infeasible
plan is returned with ``mission.violations`` filled; an impossible request raises ``UserError``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np
from shapely.geometry import Point
from shapely.ops import nearest_points, unary_union

from uvrsab_gcs.camera import Camera, load_camera
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import Site, site_to_geojson

from .coverage import SUMMARY_SAMPLES, coverage_report
from .feasibility import (VehicleProfile, check_mission, estimate_duration_s, load_vehicle, min_clearance_m,
                          mission_clearances, path_length_m)
from .frontal import plan_frontal
from .geometry import refresh_wgs84
from .inbetween import plan_in_between
from .model import MODES, Home, Mission, MissionSummary, Waypoint
from .roof import plan_roof
from .settings import (FrontalSettings, InBetweenSettings, RoofSettings, coerce_settings, settings_class,
                       settings_help)

__all__ = ["plan_mission", "settings_class", "settings_help", "RoofSettings", "FrontalSettings",
           "InBetweenSettings", "PAIR_MODES"]

PAIR_MODES = ("frontal", "in-between")
_PLANNERS = {"roof": plan_roof, "frontal": plan_frontal, "in-between": plan_in_between}


def plan_mission(site: Site, mode: str, buildings: list[str], camera: Camera | str | None = None,
                 settings: object | dict | None = None, vehicle: VehicleProfile | str | None = None) -> Mission:
    """Plan a ``mode`` mission over ``buildings`` of ``site`` with ``camera``.

    ``settings`` is the mode's dataclass, a dict of its fields (validated: ``UserError`` names a
    bad field), or ``None`` for the defaults. ``vehicle`` defaults to the paper's Mavic Mini.
    """
    t0 = time.perf_counter()
    if mode not in MODES:
        raise UserError(f"unknown mission mode {mode!r}; modes: {', '.join(MODES)}")
    s = coerce_settings(mode, settings)
    cam = camera if isinstance(camera, Camera) else load_camera(camera)
    veh = load_vehicle(vehicle)
    names = _check_buildings(site, mode, buildings)
    verts, summary = _PLANNERS[mode](site, names, cam, s, veh)
    if not verts:
        raise UserError(f"{mode}: the plan has no waypoints (is the survey area empty?)")
    home_en = _home(s, verts, site)
    transit_up = max(b.height_m for b in site.buildings.values()) + s.transit_margin_m
    verts = _with_entry_and_exit(verts, home_en, transit_up)
    home_up = 0.0
    refresh_wgs84(site, home_up, verts)
    hlat, hlon, _ = site.frame.to_wgs84(home_en[0], home_en[1], home_up)
    mission = Mission(
        mode=mode, waypoints=verts, buildings=names, site=_site_geojson(site), camera=cam.as_dict(),
        home=Home(lat=float(hlat), lon=float(hlon), alt_amsl_m=site.frame.alt0_m + home_up,
                  east_m=float(home_en[0]), north_m=float(home_en[1]), up_m=home_up),
        settings=asdict(s), camera_mode=s.capture,
    )
    mission.geofence = _geofence(site, home_en, s.geofence_margin_m)
    if s.capture == "photo":
        _hold_for_photo_interval(mission, veh, cam.min_photo_interval_s)
    table = mission_clearances(mission, site)
    _fill_summary(mission, site, summary, s, veh, table)
    mission.summary.coverage = coverage_report(mission, site, cam, max_samples=SUMMARY_SAMPLES)
    mission.violations = check_mission(mission, site, veh, clearance_table=table)
    mission.summary.planning_time_s = time.perf_counter() - t0
    return mission


def _hold_for_photo_interval(mission: Mission, vehicle: VehicleProfile, min_interval_s: float) -> None:
    """On vertical passes (frontal columns) the vehicle climbs at its climb rate whatever the
    survey speed: hold at a photo waypoint (the photo follows the hold, in every export) long
    enough that it comes at least the camera's ``min_interval_s`` after the previous photo.
    An autopilot counts a waypoint reached within its acceptance radius, so only the climb beyond
    both waypoints' radii is counted as time between the photos (at a column's end the turn
    waypoint lies within the first photo's radius). Horizontal passes get their interval from the
    survey speed (``missions.capture.photo_speed_m_s``); what is still too fast is the check's
    ``photo_interval``."""
    wps = mission.waypoints
    last = None
    for j, w in enumerate(wps):
        if not w.photo:
            continue
        if last is not None:
            legs = range(last, j)
            rise = [wps[k + 1].up_m - wps[k].up_m for k in legs]
            flat = [math.hypot(wps[k + 1].east_m - wps[k].east_m, wps[k + 1].north_m - wps[k].north_m) for k in legs]
            if all(abs(dz) > h for dz, h in zip(rise, flat)):
                length = sum(math.hypot(dz, h) for dz, h in zip(rise, flat))
                rate = vehicle.max_climb_m_s if sum(rise) > 0 else vehicle.max_descent_m_s
                sure_m = max(0.0, length - wps[last].acceptance_radius_m - w.acceptance_radius_m)
                between_s = sure_m / rate + sum(float(wps[k].hold_s or 0.0) for k in range(last + 1, j))
                need = min_interval_s - between_s
                if float(w.hold_s or 0.0) < need - 1e-9:
                    w.hold_s = float(need)
        last = j


def _site_geojson(site: Site) -> dict:
    """The site as GeoJSON; footprints built in ENU only (no WGS84 ring kept) are converted."""
    gj = site_to_geojson(site)
    for feat, b in zip(gj["features"], site.buildings.values()):
        if not b.footprint_wgs84:
            xy = np.asarray(b.footprint_enu.exterior.coords)
            lat, lon, _ = site.frame.to_wgs84(xy[:, 0], xy[:, 1], 0.0)
            feat["geometry"]["coordinates"] = [[[float(a), float(c)] for a, c in zip(lon, lat)]]
    return gj


def _check_buildings(site: Site, mode: str, buildings) -> list[str]:
    if isinstance(buildings, str):
        buildings = [buildings]
    names = [str(b) for b in (buildings or [])]
    if not names:
        raise UserError(f"{mode}: name the building(s) to survey (--building A [--building B])")
    for n in names:
        site.building(n)
    if len(set(names)) != len(names):
        raise UserError(f"{mode}: building named twice: {', '.join(names)}")
    if mode in PAIR_MODES and len(names) != 2:
        raise UserError(f"{mode} mode surveys a pair of adjacent buildings: give exactly two "
                        f"(got {len(names)}: {', '.join(names)})")
    return names


def _home(s, verts: list[Waypoint], site: Site) -> np.ndarray:
    """The given home, or the ground below the first vertex moved out to ``min_clearance_m``
    from every building (the takeoff climb is a leg like any other)."""
    if (s.home_east_m is None) != (s.home_north_m is None):
        raise UserError("give both home_east_m and home_north_m (or neither)")
    if s.home_east_m is not None:
        return np.array([s.home_east_m, s.home_north_m])
    p = verts[0].enu_m[:2]
    blocks = unary_union([b.footprint_enu for b in site.buildings.values()])
    need = s.min_clearance_m + 0.5
    for _ in range(50):
        d = blocks.distance(Point(p))
        if d >= need - 1e-9:
            break
        q = np.asarray(nearest_points(blocks, Point(p))[0].coords[0])
        away = p - q if d > 1e-9 else p - np.asarray(blocks.centroid.coords[0])
        p = p + away / np.linalg.norm(away) * (need - d + 0.01)
    return p


def _with_entry_and_exit(verts: list[Waypoint], home_en: np.ndarray, transit_up: float) -> list[Waypoint]:
    first, last = verts[0], verts[-1]
    keep = {"gimbal_pitch_deg": first.gimbal_pitch_deg, "speed_m_s": first.speed_m_s, "yaw_deg": first.yaw_deg}
    out = []
    if np.hypot(first.east_m - home_en[0], first.north_m - home_en[1]) > 0.5:
        # take off to the transit height, cross over to the first vertex, then descend to it
        up = max(transit_up, first.up_m)
        out.append(Waypoint.at((home_en[0], home_en[1], up), segment="transit", **keep))
        out.append(Waypoint.at((first.east_m, first.north_m, up), segment="transit", **keep))
    out += verts
    end = {"gimbal_pitch_deg": last.gimbal_pitch_deg, "speed_m_s": last.speed_m_s, "yaw_deg": last.yaw_deg}
    up = max(transit_up, last.up_m)
    if up > last.up_m + 1e-6:
        out.append(Waypoint.at((last.east_m, last.north_m, up), segment="exit", **end))
    if np.hypot(last.east_m - home_en[0], last.north_m - home_en[1]) > 0.5:
        out.append(Waypoint.at((home_en[0], home_en[1], up), segment="transit", **end))
    return out


def _geofence(site: Site, home_en: np.ndarray, margin_m: float) -> list[list[float]]:
    """Inclusion polygon [[lat, lon], ...]: the site's footprints and home, buffered by the margin."""
    shapes = [b.footprint_enu for b in site.buildings.values()] + [Point(home_en)]
    hull = unary_union(shapes).convex_hull.buffer(margin_m, quad_segs=4).simplify(0.2)
    xy = np.asarray(hull.exterior.coords)[:-1]
    lat, lon, _ = site.frame.to_wgs84(xy[:, 0], xy[:, 1], 0.0)
    return [[float(a), float(b)] for a, b in zip(lat, lon)]


def _fill_summary(mission: Mission, site: Site, mode_summary: dict, s, veh: VehicleProfile, table: list) -> None:
    """``mission.summary`` from the planner's figures (``mode_summary``: the shared fields it
    has, and its own, which go to ``extra``), the path and the vehicle."""
    duration = estimate_duration_s(mission, veh)
    shared = ("photo_count", "gsd_cm_px", "lane_spacing_m", "trigger_distance_m", "front_overlap", "side_overlap")
    summary = MissionSummary(
        **{k: mode_summary.get(k) for k in shared},
        length_m=path_length_m(mission),
        duration_s=duration,
        min_clearance_m=min_clearance_m(mission, site, clearance_table=table),
        min_clearance_surveyed_m=min_clearance_m(mission, site, mission.buildings, clearance_table=table),
        battery_pct_used=100.0 * duration / veh.flight_time_s,
        waypoint_count=len(mission.waypoints),
        capture=s.capture,
        vehicle=veh.name,
        extra={k: v for k, v in mode_summary.items() if k not in MissionSummary.field_names()},
    )
    if summary.photo_count is None:
        summary.photo_count = 0
    from .export import mavlink_items

    summary.mission_item_count = len(mavlink_items(mission))
    mission.summary = summary


def mission_figures(mission: Mission) -> dict:
    """The summary as the CLI's ``--json`` prints it: mode, waypoints, summary, violations."""
    keys = ("lat", "lon", "alt_rel_m", "east_m", "north_m", "up_m", "yaw_deg", "gimbal_pitch_deg",
            "speed_m_s", "photo", "camera_action")
    return {
        "mode": mission.mode,
        "waypoints": [{k: getattr(w, k) for k in keys} for w in mission.waypoints],
        "summary": mission.summary.as_dict() if mission.summary else {},
        "violations": [v.as_dict() for v in mission.violations],
    }

