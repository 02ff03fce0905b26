"""Planned missions flown by the simulated vehicle's kinematics (``simlogs.kinematics``): the
photos it takes, how close it really comes to the buildings, how long it really takes."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from missions.coverage import shots
from missions.feasibility import VEHICLES
from missions.plan import plan_mission
from uvrsab_gcs.camera import CAMERAS

kinematics = pytest.importorskip("simlogs.kinematics")

CASES = [
    ("roof", ["A", "B"], {}),
    ("roof", ["C"], {"trigger": "distance"}),
    # photos by distance on vertical passes come at the climb rate: a front overlap that leaves the
    # camera its 2 s (photo_interval), and photos at waypoints, where the planner holds for the camera
    ("frontal", ["A", "B"], {"trigger": "distance", "passes": "columns", "front_overlap": 0.5}),
    ("frontal", ["A", "B"], {"passes": "columns"}),
    ("frontal", ["A", "B"], {"capture": "video"}),
    ("in-between", ["A", "B"], {}),
    ("in-between", ["A", "B"], {"capture": "photo", "trigger": "distance"}),
]


@pytest.mark.parametrize("mode,names,settings", CASES)
def test_flown_mission_matches_plan(demo, mode, names, settings):
    m = plan_mission(demo, mode, names, CAMERAS["mavic_mini"], settings)
    assert m.violations == []
    v = VEHICLES[m.summary["vehicle"]]
    dyn = kinematics.VehicleDynamics(max_speed_m_s=v.max_speed_m_s, cruise_speed_m_s=v.cruise_speed_m_s,
                                     max_climb_m_s=v.max_climb_m_s, max_descent_m_s=v.max_descent_m_s)
    tr = kinematics.fly_waypoints(m, dyn)
    pos = tr.positions_m()
    # the vehicle, cutting corners within its acceptance radius, keeps the clearance
    need = m.settings["min_clearance_m"]
    flown = min(float(np.min(np.hypot(shapely.distance(shapely.points(pos[:, :2]), b.footprint_enu),
                                      np.maximum(0.0, pos[:, 2] - b.height_m)))) for b in demo.buildings.values())
    assert flown >= need - 0.05
    radius = max(w.acceptance_radius_m for w in m.waypoints)
    assert flown == pytest.approx(m.summary["min_clearance_m"], abs=radius + 0.1)
    # every planned photo is taken, and where the plan put it (within the acceptance radius)
    photos = tr.events_of("photo")
    assert len(photos) == m.summary["photo_count"]
    if photos:
        planned = np.array([c for c, _, _ in shots(m)])
        taken = np.array([[tr.interpolate(t)[k] for k in ("east_m", "north_m", "up_m")] for t, _, _ in photos])
        gaps = np.min(np.linalg.norm(taken[:, None, :] - planned[None, :, :], axis=2), axis=1)
        assert gaps.max() <= radius + 0.1
        # and no faster than the camera takes them
        times = np.sort([t for t, _, _ in photos])
        assert np.diff(times).min() >= CAMERAS["mavic_mini"].min_photo_interval_s - 0.05
    if m.camera_mode == "video":
        assert len(tr.events_of("video_start")) == 1 and len(tr.events_of("video_stop")) == 1
    # the planner's estimate is within 30 % of the simulated flight (the kinematic model brakes at
    # every waypoint, the estimate only at corners: photo-waypoint plans come out about 0.77)
    assert 0.7 < m.summary["duration_s"] / tr.duration_s < 1.3
