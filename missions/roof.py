"""Roof mode: a nadir lawnmower over one or more roofs at a fixed height above the highest roof.

Unlike QGroundControl's Survey (which assumes the ground is at home altitude), the lane spacing
and trigger distance come from the camera footprint at the distance to the ROOF:
``D = height_above_roof_m`` over the highest surveyed roof (the lower roofs then get more
overlap, never less). Lanes run along the dominant edge of the roofs' minimum-area rectangle
unless ``grid_heading_deg`` is given; they reach half a footprint past the roof edges (or
``margin_m``) so that the edges get the full overlap, and each lane has a straight run-in and
run-out of ``turnaround_m`` outside that margin where no photo is taken.

Photos: one waypoint per photo (``trigger="waypoints"``) or DO_SET_CAM_TRIGG_DIST along each
lane (``trigger="distance"``). Video: the speed is ``fps * trigger distance`` (the video
frame's along-track footprint), capped at the vehicle's maximum.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import MultiPoint

from uvrsab_gcs.camera import Camera
from uvrsab_gcs.site import Site

from .capture import add_capture_counts, survey_speed
from .feasibility import VehicleProfile
from .geometry import (dominant_heading_deg, footprints_union, from_grid, heading_deg, heading_vector,
                       lawnmower_lanes, serpentine, stations)
from .model import Waypoint
from .settings import RoofSettings


def plan_roof(site: Site, names: list[str], camera: Camera, s: RoofSettings,
              vehicle: VehicleProfile) -> tuple[list[Waypoint], dict]:
    """Vertices (dicts of ENU ``enu`` and waypoint fields) and the mode's summary figures."""
    roofs = [site.building(n) for n in names]
    top_m = max(b.height_m for b in roofs)
    low_m = min(b.height_m for b in roofs)
    alt_m = top_m + s.height_above_roof_m
    dist_m = s.height_above_roof_m
    mode = s.capture
    width_m, length_m = camera.footprint_m(dist_m, mode)  # across, along track (landscape)
    lane_m = camera.lane_spacing_m(dist_m, s.side_overlap, mode)
    trigger_m = camera.trigger_distance_m(dist_m, s.front_overlap, mode)
    region = footprints_union(site, names)
    if s.grid_heading_deg is None:
        hull = MultiPoint([p for b in roofs for p in b.footprint_enu.exterior.coords]).convex_hull
        grid_heading = dominant_heading_deg(hull)
    else:
        grid_heading = float(s.grid_heading_deg) % 360.0
    u = heading_vector(grid_heading)
    across_m = width_m / 2 if s.margin_m is None else s.margin_m
    along_m = length_m / 2 if s.margin_m is None else s.margin_m
    lanes = serpentine(lawnmower_lanes(region, u, lane_m, width_m / 2, across_m, along_m))

    speed, frame_step_m, front = survey_speed(s, vehicle, trigger_m, length_m, camera.min_photo_interval_s)
    base = {"gimbal_pitch_deg": s.gimbal_pitch_deg, "speed_m_s": speed, "acceptance_radius_m": s.acceptance_radius_m}
    verts: list[Waypoint] = []
    photo_count = 0
    video_length_m = 0.0
    for k, (t, a, b) in enumerate(lanes):
        sign = 1.0 if b >= a else -1.0
        yaw = heading_deg(sign * u)
        run_in = a - sign * s.turnaround_m
        run_out = b + sign * s.turnaround_m
        lane = {**base, "yaw_deg": yaw}
        verts.append(Waypoint.at(_p(run_in, t, alt_m, u), **lane, segment="turn" if k else "approach"))
        if mode == "video":
            start = Waypoint.at(_p(a, t, alt_m, u), **lane, segment="lane")
            if k == 0:
                start.camera_action = "start_video"
            verts.append(start)
            verts.append(Waypoint.at(_p(b, t, alt_m, u), **lane, segment="lane"))
            video_length_m += abs(b - a)
        elif s.trigger == "distance":
            st = stations(a, b, trigger_m)
            verts.append(Waypoint.at(_p(a, t, alt_m, u), **lane, segment="lane", camera_action="photo_distance",
                                     photo_distance_m=trigger_m))
            # stop past the last photo by half a trigger distance and more than the acceptance
            # radius (an autopilot runs a waypoint's commands that early): no race with the trigger
            past = max(trigger_m / 2, s.acceptance_radius_m + 0.25)
            verts.append(Waypoint.at(_p(st[-1] + sign * past, t, alt_m, u), **lane, segment="lane",
                                     camera_action="stop_photo_distance"))
            photo_count += len(st)
        else:
            for j, x in enumerate(stations(a, b, trigger_m)):
                verts.append(Waypoint.at(_p(x, t, alt_m, u), **lane, segment="lane", photo=True))
                photo_count += 1
        last = verts[-1].enu_m
        end_s = float(np.dot(last[:2], u))
        verts.append(Waypoint.at(_p(end_s + sign * s.turnaround_m, t, alt_m, u), **lane, segment="lane"))
    if mode == "video" and verts:
        # stop recording on the last lane's end, before the run-out
        verts[-2].camera_action = "stop_video"
    summary = {
        "lane_spacing_m": lane_m,
        "trigger_distance_m": frame_step_m,
        "gsd_cm_px": camera.gsd_m(dist_m, mode) * 100.0,
        "gsd_lowest_roof_cm_px": camera.gsd_m(alt_m - low_m, mode) * 100.0,
        "front_overlap": front,
        "side_overlap": 1.0 - lane_m / width_m,
        "flight_alt_m": alt_m,
        "height_above_roof_m": dist_m,
        "grid_heading_deg": grid_heading,
        "lanes": len(lanes),
        "footprint_m": [width_m, length_m],
        "speed_m_s": speed,
    }
    frame_count = int(math.floor(video_length_m / frame_step_m)) + len(lanes)
    return verts, add_capture_counts(summary, mode, frame_count, photo_count)


def _p(s_m: float, t_m: float, alt_m: float, u: np.ndarray) -> np.ndarray:
    e, n = from_grid(s_m, t_m, u)
    return np.array([e, n, alt_m])
