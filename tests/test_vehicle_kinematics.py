"""The kinematic multicopter and fly_waypoints: limits honoured, waypoints reached, events in order."""

import numpy as np

from missions.model import Mission, Waypoint
from simlogs.kinematics import Multicopter, Trajectory, VehicleDynamics, fly_waypoints


def _mission():
    pts = [(0.0, 30.0, 20.0), (30.0, 30.0, 25.0), (30.0, 0.0, 25.0), (10.0, -5.0, 20.0)]
    wps = [Waypoint(0, 0, u, e, n, u, yaw_deg=90.0 if i == 1 else None, gimbal_pitch_deg=-90.0, photo=True,
                    speed_m_s=8.0 if i == 2 else None) for i, (e, n, u) in enumerate(pts)]
    wps[0].camera_action = "start_video"
    wps[-1].camera_action = "stop_video"
    return Mission("roof", wps, home={"east_m": 2.0, "north_m": -3.0, "up_m": 0.0})


def test_fly_waypoints_reaches_every_waypoint_and_lands_home():
    m = _mission()
    dyn = VehicleDynamics()
    tr = fly_waypoints(m, dyn, dt_s=0.05)
    pos = tr.positions_m()
    for w in m.waypoints:
        d = np.linalg.norm(pos - [w.east_m, w.north_m, w.up_m], axis=1).min()
        assert d <= w.acceptance_radius_m
    assert np.hypot(tr.east_m[-1] - 2.0, tr.north_m[-1] + 3.0) < 1.0
    assert abs(tr.up_m[-1]) < 0.05
    # limits (the last sample is the touchdown, where the ground stops the vehicle): speed never above the waypoint's 8 m/s, climb and descent within their limits
    assert tr.speed_m_s.max() <= 8.0 + 1e-6
    vz = np.diff(tr.up_m) / np.diff(tr.t_s)
    assert vz.max() <= dyn.max_climb_m_s + 1e-6 and vz.min() >= -dyn.max_descent_m_s - 1e-6
    acc = np.abs(np.diff(tr.speed_m_s)) / np.diff(tr.t_s)
    assert acc[:-1].max() <= dyn.max_accel_m_s2 + 1e-6
    reached = [e[2] for e in tr.events_of("reached") if e[2] >= 0]
    assert reached == [0, 1, 2, 3]
    assert len(tr.events_of("photo")) == 4
    assert [e[2] for e in tr.events_of("video_start")] == [0] and [e[2] for e in tr.events_of("video_stop")] == [3]
    # at waypoint 1 the heading is the commanded 90 deg; every photo is taken with the gimbal down
    t1 = tr.events_of("reached")[2][0]
    assert abs(tr.interpolate(t1)["yaw_deg"] - 90.0) < 5.0
    for t, _, _ in tr.events_of("photo"):
        assert abs(tr.interpolate(t)["gimbal_pitch_deg"] + 90.0) < 0.5


def test_multicopter_flight_time_matches_trapezoid_profile():
    dyn = VehicleDynamics(cruise_speed_m_s=10.0, max_accel_m_s2=2.0)
    c = Multicopter(dyn)
    c.set_target((100.0, 0.0, 0.0))
    t = 0.0
    while c.distance_to_target_m() > 0.05:
        c.step(0.01)
        t += 0.01
    # accelerate 5 s (25 m), cruise 50 m at 10 m/s (5 s), brake 5 s: 15 s
    assert abs(t - 15.0) < 0.5
    assert abs(c.yaw_deg - 90.0) < 1e-6  # faced the direction of travel (east)


def test_trajectory_round_trip(tmp_path):
    tr = fly_waypoints(_mission())
    p = tr.save(tmp_path / "truth.npz")
    back = Trajectory.load(p)
    assert back.events == tr.events
    assert np.array_equal(back.north_m, tr.north_m)
    mid = float(tr.t_s[len(tr) // 2])
    assert abs(back.interpolate(mid)["east_m"] - tr.east_m[len(tr) // 2]) < 1e-9
