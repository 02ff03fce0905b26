"""Mission planning geometry against formulas and ground truth on sites built here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from missions.coverage import coverage_report, required_views
from missions.feasibility import VEHICLES, load_vehicle
from missions.plan import plan_mission
from missions.settings import coerce_settings, settings_class
from site_helpers import enu_site_geojson
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.site import site_from_geojson

ORIGIN = LocalFrame(26.5123, 80.2329, 126.0)
CAM = CAMERAS["mavic_mini"]


def rot(points, deg, centre=(0.0, 0.0)):
    r = math.radians(deg)
    c, s = math.cos(r), math.sin(r)
    out = []
    for x, y in points:
        x0, y0 = x - centre[0], y - centre[1]
        out.append((centre[0] + c * x0 - s * y0, centre[1] + s * x0 + c * y0))
    return out


def make_site(buildings, name="test"):
    """A site from (name, ENU ring, height_m) tuples, written as WGS84 GeoJSON and read back."""
    return site_from_geojson(enu_site_geojson(buildings, ORIGIN), name=name)


def rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def footprint_m(distance_m, mode="photo"):
    """Image width and height on a surface at distance_m (pinhole, square pixels), by hand."""
    w, h = CAM.size_px(mode)
    gsd = distance_m * CAM.sensor_width_mm / (w * CAM.focal_length_mm)
    return gsd * w, gsd * h


def enu_of(site, wps):
    lat = np.array([w.lat for w in wps])
    lon = np.array([w.lon for w in wps])
    up = np.array([w.up_m for w in wps])
    e, n, u = site.frame.to_enu(lat, lon, site.frame.alt0_m + up)
    return np.column_stack([e, n, u])


def photo_lanes(mission):
    """Runs of consecutive photo waypoints (one per lane or row)."""
    runs, cur = [], []
    for w in mission.waypoints:
        if w.photo:
            cur.append(w)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return runs


def dense_clearance(mission, site, names=None, step=0.05):
    """Smallest 3D distance from the flown path (takeoff climb included) to building prisms."""
    pts = enu_of(site, mission.waypoints)
    h = mission.home
    home = np.array([h["east_m"], h["north_m"], 0.0])
    path = [home, np.array([home[0], home[1], pts[0, 2]])] + list(pts)
    best = math.inf
    for a, b in zip(path[:-1], path[1:]):
        n = max(2, int(np.linalg.norm(b - a) / step) + 2)
        t = np.linspace(0, 1, n)[:, None]
        p = a + t * (b - a)
        for name, bld in site.buildings.items():
            if names and name not in names:
                continue
            d = shapely.distance(shapely.points(p[:, :2]), bld.footprint_enu)
            dz = np.maximum(0.0, p[:, 2] - bld.height_m)
            best = min(best, float(np.min(np.hypot(d, dz))))
    return best


# ---------------------------------------------------------------------------------------------
# sites

PAIR = [("A", rect(-21.5, -8, -1.5, 8), 12.0), ("B", rect(1.5, -7, 17.5, 9), 9.0)]
L_SHAPE = [("L", [(0, 0), (30, 0), (30, 10), (12, 10), (12, 25), (0, 25)], 10.0)]


@pytest.fixture(scope="module")
def rotated_pair():
    return make_site([(n, rot(r, 30.0), h) for n, r, h in PAIR])


@pytest.fixture(scope="module")
def l_site():
    return make_site([(n, rot(r, -20.0), h) for n, r, h in L_SHAPE])


@pytest.fixture(scope="module")
def angled_pair():
    # B's facing facade leans away: the gap widens from 3.0 m to 6.0 m along 16 m (10.6 deg);
    # the pair is rotated 15 degrees
    b = [(1.5, -8.0), (18.0, -8.0), (18.0, 8.0), (4.5, 8.0)]
    return make_site([("A", rot(rect(-21.5, -8, -1.5, 8), 15.0), 12.0), ("B", rot(b, 15.0), 9.0)])


# ---------------------------------------------------------------------------------------------
# roof


@pytest.mark.parametrize("site_name,names", [("rotated_pair", ["A", "B"]), ("l_site", ["L"])])
def test_roof_lane_spacing_and_trigger_match_formula_at_roof_distance(request, site_name, names):
    site = request.getfixturevalue(site_name)
    s = {"height_above_roof_m": 14.0, "front_overlap": 0.75, "side_overlap": 0.65}
    m = plan_mission(site, "roof", names, CAM, s)
    top = max(site.buildings[n].height_m for n in names)
    W, L = footprint_m(14.0)
    lane_formula, trigger_formula = W * (1 - 0.65), L * (1 - 0.75)
    lanes = photo_lanes(m)
    assert len(lanes) >= 3
    # every photo at the fixed altitude above the highest roof
    assert all(abs(w.up_m - (top + 14.0)) < 1e-6 for ln in lanes for w in ln)
    pts = [enu_of(site, ln) for ln in lanes]
    steps = np.concatenate([np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) for p in pts])
    assert np.all(np.abs(steps / trigger_formula - 1) < 0.01)
    u = pts[0][-1, :2] - pts[0][0, :2]
    u /= np.linalg.norm(u)
    v = np.array([-u[1], u[0]])
    offsets = sorted(float(np.mean(p[:, :2] @ v)) for p in pts)
    assert np.all(np.abs(np.diff(offsets) / lane_formula - 1) < 0.01)
    # QGC's survey would use the distance to the ground (home): 1.7 to 2.4 times wider lanes here
    ground_lane = footprint_m(top + 14.0)[0] * (1 - 0.65)
    assert ground_lane / lane_formula > 1.5
    assert abs(m.summary["lane_spacing_m"] / lane_formula - 1) < 0.01
    assert abs(m.summary["trigger_distance_m"] / trigger_formula - 1) < 0.01


def test_roof_grid_follows_dominant_edge(rotated_pair, l_site):
    m = plan_mission(rotated_pair, "roof", ["A"], CAM)
    # A's long side runs east before rotating 30 degrees counter-clockwise: heading 60 (or 240)
    assert abs((m.summary["grid_heading_deg"] - 60.0 + 90) % 180 - 90) < 0.5
    lane = enu_of(rotated_pair, photo_lanes(m)[0])
    d = lane[-1, :2] - lane[0, :2]
    assert abs((math.degrees(math.atan2(d[0], d[1])) - 60.0 + 90) % 180 - 90) < 0.5
    m2 = plan_mission(rotated_pair, "roof", ["A"], CAM, {"grid_heading_deg": 15.0})
    lane = enu_of(rotated_pair, photo_lanes(m2)[0])
    d = lane[-1, :2] - lane[0, :2]
    assert abs((math.degrees(math.atan2(d[0], d[1])) - 15.0 + 90) % 180 - 90) < 0.5


@pytest.mark.parametrize("site_name,names,extra", [
    ("rotated_pair", ["A", "B"], {}),
    ("l_site", ["L"], {}),
    ("l_site", ["L"], {"trigger": "distance"}),
    ("rotated_pair", ["A"], {"capture": "video", "fps": 1.0}),
])
def test_roof_coverage_every_point_seen_by_overlap_implied_count(request, site_name, names, extra):
    site = request.getfixturevalue(site_name)
    s = {"front_overlap": 0.8, "side_overlap": 0.7, **extra}
    m = plan_mission(site, "roof", names, CAM, s)
    need = required_views(0.8, 0.7)
    assert need == 15
    rep = coverage_report(m, site)
    assert rep["required_views"] == need
    assert rep["min_views"] >= need, rep
    assert rep["fraction_at_required"] == 1.0
    # without the edge margins the roof edges lose overlap: the check is not vacuous
    tight = plan_mission(site, "roof", names, CAM, {**s, "margin_m": 0.0})
    assert coverage_report(tight, site)["min_views"] < need


def test_roof_l_shape_lanes_stop_at_the_inner_corner(l_site):
    m = plan_mission(l_site, "roof", ["L"], CAM, {"height_above_roof_m": 6.0, "grid_heading_deg": 70.0})
    lengths = [np.linalg.norm(enu_of(l_site, ln)[-1, :2] - enu_of(l_site, ln)[0, :2]) for ln in photo_lanes(m)]
    # lanes over the L's foot are longer than lanes over its upright: not one bounding box
    assert max(lengths) - min(lengths) > 10.0


def test_roof_video_speed_gives_front_overlap(rotated_pair):
    m = plan_mission(rotated_pair, "roof", ["A", "B"], CAM, {"capture": "video", "fps": 1.5, "front_overlap": 0.85})
    _, Lv = footprint_m(15.0, "video")
    expected = 1.5 * Lv * (1 - 0.85)
    speeds = {w.speed_m_s for w in m.waypoints}
    assert len(speeds) == 1 and abs(speeds.pop() / expected - 1) < 0.01
    assert abs(m.summary["front_overlap"] - 0.85) < 1e-6
    acts = [w.camera_action for w in m.waypoints if w.camera_action]
    assert acts == ["start_video", "stop_video"]


def test_roof_layout_preset_defaults_and_override(rotated_pair):
    s = coerce_settings("roof", {"preset": "layout"})
    assert (s.capture, s.height_above_roof_m, s.front_overlap) == ("video", 10.0, 0.8)
    s2 = coerce_settings("roof", {"preset": "layout", "height_above_roof_m": "12"})
    assert s2.height_above_roof_m == 12.0 and s2.capture == "video"
    m = plan_mission(rotated_pair, "roof", ["A"], CAM, {"preset": "layout"})
    assert m.camera_mode == "video"
    assert all(abs(w.up_m - 22.0) < 1e-6 for w in m.waypoints if w.segment == "lane")


def test_roof_clearance_at_least_requested(rotated_pair):
    m = plan_mission(rotated_pair, "roof", ["A", "B"], CAM, {"height_above_roof_m": 8.0, "min_clearance_m": 7.0})
    dense = dense_clearance(m, rotated_pair)
    assert dense >= 7.0 - 0.05
    assert abs(m.summary["min_clearance_m"] - dense) < 0.06
    assert not [v for v in m.violations if v["code"] == "clearance"]


# ---------------------------------------------------------------------------------------------
# frontal


@pytest.fixture(scope="module")
def setback_pair():
    # B stands 2 m back from A's front; the whole pair is rotated 25 degrees
    return make_site([("A", rot(rect(-21.5, -8, -1.5, 8), 25.0), 12.0), ("B", rot(rect(1.5, -6, 17.5, 10), 25.0), 9.0)])


@pytest.mark.parametrize("passes", ["rows", "columns"])
def test_frontal_plane_at_standoff(setback_pair, passes):
    m = plan_mission(setback_pair, "frontal", ["A", "B"], CAM, {"standoff_m": 7.0, "passes": passes,
                                                                "facing": "south"})
    targets = unary_union([setback_pair.buildings[n].footprint_enu for n in "AB"])
    pts = enu_of(setback_pair, m.waypoints)
    d = np.array([targets.distance(Point(p[:2])) for p in pts])
    assert d.min() == pytest.approx(7.0, abs=0.1)
    assert np.all(d >= 7.0 - 0.1)
    # one vertical plane: every vertex on the line through the first two, parallel to the front
    line_dir = pts[np.argmax(np.linalg.norm(pts[:, :2] - pts[0, :2], axis=1)), :2] - pts[0, :2]
    line_dir /= np.linalg.norm(line_dir)
    normal = np.array([-line_dir[1], line_dir[0]])
    assert np.all(np.abs((pts[:, :2] - pts[0, :2]) @ normal) < 0.01)
    front_dir = np.array([math.cos(math.radians(25.0)), math.sin(math.radians(25.0))])
    assert abs(abs(line_dir @ front_dir) - 1.0) < 1e-6
    # the camera faces the facades: yaw along the inward normal (north rotated by 25 degrees)
    assert all(abs(((w.yaw_deg - (360 - 25.0)) + 180) % 360 - 180) < 0.01 for w in m.waypoints)
    assert dense_clearance(m, setback_pair, ["A", "B"]) >= 7.0 - 0.05


def test_frontal_spacing_formula_and_coverage(setback_pair):
    s = {"standoff_m": 9.0, "front_overlap": 0.75, "side_overlap": 0.6, "facing": "south"}
    m = plan_mission(setback_pair, "frontal", ["A", "B"], CAM, s)
    W, H = footprint_m(9.0)
    rows = photo_lanes(m)
    pts = [enu_of(setback_pair, r) for r in rows]
    steps = np.concatenate([np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1) for p in pts])
    assert np.all(np.abs(steps / (W * 0.25) - 1) < 0.01)
    alts = sorted(float(p[0, 2]) for p in pts)
    assert np.all(np.abs(np.diff(alts) / (H * 0.4) - 1) < 0.01)
    assert alts[0] == pytest.approx(2.0, abs=1e-3)
    assert alts[-1] >= 12.0 + H / 2 - 1e-3
    rep = coverage_report(m, setback_pair)
    assert rep["required_views"] == required_views(0.75, 0.6) == 8
    assert rep["min_views"] >= 8 and rep["fraction_at_required"] == 1.0
    assert rep["fraction_seen_from_ground"] == 1.0


def test_frontal_auto_side_avoids_other_building():
    c_north = ("C", rect(-20, 14, 20, 30), 10.0)
    site = make_site(PAIR + [c_north])
    m = plan_mission(site, "frontal", ["A", "B"], CAM, {"standoff_m": 8.0})
    # C is 5 m north of the pair: the plane goes south, camera looking north
    assert all(abs(((w.yaw_deg + 180) % 360) - 180) < 0.01 for w in m.waypoints)
    north = plan_mission(site, "frontal", ["A", "B"], CAM, {"standoff_m": 8.0, "facing": "north"})
    codes = {(v["code"], v.get("building")) for v in north.violations}
    assert ("clearance", "C") in codes


# ---------------------------------------------------------------------------------------------
# in-between


def _gap_points(site, m, step=0.25):
    pts = enu_of(site, m.waypoints)
    out = []
    for i, w in enumerate(m.waypoints):
        if w.segment == "gap" and i > 0:
            a, b = pts[i - 1], pts[i]
            n = max(2, int(np.linalg.norm(b - a) / step) + 1)
            out += [a + t * (b - a) for t in np.linspace(0, 1, n)]
    return np.array(out)


@pytest.mark.parametrize("site_name", ["rotated_pair", "angled_pair"])
@pytest.mark.parametrize("capture", ["video", "photo"])
def test_in_between_path_equidistant(request, site_name, capture):
    site = request.getfixturevalue(site_name)
    m = plan_mission(site, "in-between", ["A", "B"], CAM, {"capture": capture})
    gp = _gap_points(site, m)
    assert len(gp) > 20
    dA = np.array([site.buildings["A"].footprint_enu.distance(Point(p[:2])) for p in gp])
    dB = np.array([site.buildings["B"].footprint_enu.distance(Point(p[:2])) for p in gp])
    assert np.max(np.abs(dA - dB)) < 0.1
    assert dA.min() >= 1.0  # min_clearance_m default
    if site_name == "angled_pair":
        assert dA.max() - dA.min() > 1.0  # the path really follows the widening gap
    assert dense_clearance(m, site) >= 1.0 - 0.05
    assert not m.violations


def test_in_between_rows_speed_and_refusal():
    m = plan_mission(make_site(PAIR), "in-between", ["A", "B"], CAM,
                     {"look_distance_m": 8.0, "front_overlap": 0.9, "fps": 2.0, "max_speed_m_s": 3.0})
    # frames 8 * (1 - 0.9) = 0.8 m apart at 2 fps: 1.6 m/s
    assert m.summary["speed_m_s"] == pytest.approx(1.6, rel=1e-6)
    alts = m.summary["row_alts_m"]
    assert alts[0] == pytest.approx(2.0) and alts[-1] == pytest.approx(9.0 - 1.0)
    _, Hv = footprint_m(8.0, "video")
    assert len(alts) == math.ceil((8.0 - 2.0) / (Hv * 0.5)) + 1
    assert all(w.up_m <= 9.0 - 1.0 + 1e-6 for w in m.waypoints if w.segment == "gap")
    narrow = make_site([("A", rect(-21, -8, -1, 8), 12.0), ("B", rect(1, -7, 17, 9), 9.0)])
    with pytest.raises(UserError) as exc:
        plan_mission(narrow, "in-between", ["A", "B"], CAM)
    msg = str(exc.value)
    assert "2.00 m" in msg and "2.30 m" in msg and "min_clearance_m" in msg
    # a smaller clearance makes the same gap flyable: 2 * 0.8 + 0.3 = 1.9 < 2.0
    ok = plan_mission(narrow, "in-between", ["A", "B"], CAM, {"min_clearance_m": 0.8})
    assert ok.summary["min_clearance_m"] == pytest.approx(1.0, abs=0.02)


def test_in_between_yaw_modes(rotated_pair):
    fwd = plan_mission(rotated_pair, "in-between", ["A", "B"], CAM)
    gap = [w for w in fwd.waypoints if w.segment == "gap"]
    # facades run north-south before the 30 degree rotation: path heading 330 or 150
    assert all(min(abs(w.yaw_deg - 330.0), abs(w.yaw_deg - 150.0)) < 0.5 for w in gap)
    toward_b = plan_mission(rotated_pair, "in-between", ["A", "B"], CAM, {"yaw_mode": "toward_b"})
    assert all(abs(w.yaw_deg - 60.0) < 0.5 for w in toward_b.waypoints if w.segment == "gap")


def test_in_between_auto_yaw_turns_the_camera_to_the_facades_in_a_wide_gap():
    """A forward camera (HFOV 69 degrees) sees a facade 7.5 m to its side only from 10.9 m ahead,
    past look_distance_m (8 m): in a 15 m gap the default plan faces the walls, every level out
    toward A and back toward B; in a 4.2 m gap (first sight 3.1 m ahead) it stays forward."""
    from simlogs.gen_sites import pair_site_geojson

    for gap_m, want in ((15.0, "alternate"), (4.2, "forward")):
        site = site_from_geojson(pair_site_geojson(gap_m, 0.0))
        m = plan_mission(site, "in-between", ["P", "Q"], CAM)
        assert m.settings["yaw_mode"] == want, gap_m
        yaws = {round(w.yaw_deg) % 360 for w in m.waypoints if w.segment == "gap"}
        # P's facing facade looks east at Q: toward P is west (270), toward Q east (90); forward is
        # along the north-south gap
        assert yaws == ({90, 270} if want == "alternate" else {0, 180}), (gap_m, yaws)


# ---------------------------------------------------------------------------------------------
# requests that cannot be planned, and settings


def test_refusals_name_the_problem(rotated_pair):
    with pytest.raises(UserError, match="no building named 'Z'"):
        plan_mission(rotated_pair, "roof", ["Z"], CAM)
    with pytest.raises(UserError, match="exactly two"):
        plan_mission(rotated_pair, "in-between", ["A"], CAM)
    with pytest.raises(UserError, match="exactly two"):
        plan_mission(rotated_pair, "frontal", ["A"], CAM)
    with pytest.raises(UserError, match="unknown setting 'standoff_m' for roof"):
        plan_mission(rotated_pair, "roof", ["A"], CAM, {"standoff_m": 5})
    with pytest.raises(UserError, match="front_overlap .* below 1"):
        plan_mission(rotated_pair, "roof", ["A"], CAM, {"front_overlap": 1.2})
    with pytest.raises(UserError, match="height_above_roof_m .* must be a number"):
        plan_mission(rotated_pair, "roof", ["A"], CAM, {"height_above_roof_m": "high"})
    with pytest.raises(UserError, match="passes .* must be one of rows, columns"):
        plan_mission(rotated_pair, "frontal", ["A", "B"], CAM, {"passes": "diagonal"})
    with pytest.raises(UserError, match="unknown mission mode"):
        plan_mission(rotated_pair, "orbit", ["A"], CAM)
    apart = make_site([("A", rect(0, 0, 10, 10), 10.0), ("B", rect(0, 40, 10, 50), 10.0),
                       ("X", rect(30, 0, 40, 10), 5.0)])
    with pytest.raises(UserError, match="touch or overlap|no facades facing"):
        plan_mission(make_site([("A", rect(0, 0, 10, 10), 10.0), ("B", rect(5, 5, 15, 15), 10.0)]),
                     "in-between", ["A", "B"], CAM)
    with pytest.raises(UserError, match="lower roof"):
        plan_mission(apart, "in-between", ["A", "X"], CAM, {"top_margin_m": 4.0})


def test_settings_dataclasses_and_conversion():
    assert settings_class("roof").__name__ == "RoofSettings"
    assert settings_class("frontal").__name__ == "FrontalSettings"
    assert settings_class("in-between").__name__ == "InBetweenSettings"
    s = coerce_settings("frontal", {"standoff_m": "6.5", "side_margin_m": "auto", "passes": "COLUMNS"})
    assert (s.standoff_m, s.side_margin_m, s.passes) == (6.5, None, "columns")
    ib = coerce_settings("in-between", {"rows": "3"})
    assert ib.rows == 3 and ib.min_clearance_m == 1.0
    with pytest.raises(UserError, match="rows .* whole number"):
        coerce_settings("in-between", {"rows": 2.5})
    # the demo pair (3.0 m gap) is flyable with the in-between defaults and the Mavic Mini
    assert 2 * ib.min_clearance_m + VEHICLES["mavic_mini"].size_m < 3.0


def test_summary_and_mission_fields(rotated_pair):
    m = plan_mission(rotated_pair, "roof", ["A", "B"], CAM)
    s = m.summary
    photos = sum(w.photo for w in m.waypoints)
    assert s["photo_count"] == photos
    pts = enu_of(rotated_pair, m.waypoints)
    assert s["length_m"] == pytest.approx(float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()), rel=1e-6)
    assert s["gsd_cm_px"] == pytest.approx(15.0 * CAM.sensor_width_mm / (4000 * CAM.focal_length_mm) * 100, rel=1e-9)
    assert s["battery_pct_used"] == pytest.approx(100 * s["duration_s"] / VEHICLES["mavic_mini"].flight_time_s)
    assert m.home["lat"] == pytest.approx(m.waypoints[0].lat, abs=1e-8)
    assert len(m.geofence) >= 8
    fence = Polygon([(lo, la) for la, lo in m.geofence])
    assert all(fence.contains(Point(w.lon, w.lat)) for w in m.waypoints)
    assert m.site["type"] == "FeatureCollection" and m.camera["name"] == "mavic_mini"
    assert m.settings["height_above_roof_m"] == 15.0
    # the last vertex is over home at a safe height: RTL lands from there
    last = m.waypoints[-1]
    assert (last.east_m, last.north_m) == pytest.approx((m.home["east_m"], m.home["north_m"]), abs=1e-6)
    assert last.up_m >= 12.0 + 5.0


def test_in_between_coverage(rotated_pair):
    # forward camera: every point of both facing facades, ground to the lower roof, in >= 2 frames
    fwd = plan_mission(rotated_pair, "in-between", ["A", "B"], CAM)
    rep = coverage_report(fwd, rotated_pair)
    assert rep["required_views"] == 2 and rep["fraction_at_required"] == 1.0
    assert set(rep["surfaces"]) == {"A facing facade", "B facing facade"}
    # one row flown one way sees only what is ahead of it: the check can fail
    one = plan_mission(rotated_pair, "in-between", ["A", "B"], CAM, {"rows": 1})
    assert coverage_report(one, rotated_pair)["fraction_at_required"] < 0.8
    # camera turned to the facades, each level flown out and back: a facade grid like frontal
    s = {"yaw_mode": "alternate", "front_overlap": 0.6, "side_overlap": 0.3}
    alt = plan_mission(rotated_pair, "in-between", ["A", "B"], CAM, s)
    W, H = footprint_m(1.5, "video")  # the half gap
    assert alt.summary["passes"] == 2 * alt.summary["rows"]
    assert alt.summary["rows"] == math.ceil((8.0 - 2.0) / (H * 0.7) - 1e-9) + 1
    assert alt.summary["speed_m_s"] == pytest.approx(min(1.5, 2.0 * W * 0.4), rel=1e-6)
    rep = coverage_report(alt, rotated_pair)
    assert rep["required_views"] == required_views(0.6, 0.3) == 2
    assert rep["min_views"] >= 2 and rep["fraction_at_required"] == 1.0


def test_l_shaped_pair_frontal_and_in_between():
    # A is an L whose foot faces B across a 3 m gap; its upright stands back 10 m from the gap
    a = [(0, 0), (20, 0), (20, 8), (10, 8), (10, 20), (0, 20)]
    site = make_site([("A", rot(a, 40.0), 12.0), ("B", rot(rect(23, 0, 35, 8), 40.0), 9.0)])
    ib = plan_mission(site, "in-between", ["A", "B"], CAM)
    gp = _gap_points(site, ib)
    dA = np.array([site.buildings["A"].footprint_enu.distance(Point(p[:2])) for p in gp])
    dB = np.array([site.buildings["B"].footprint_enu.distance(Point(p[:2])) for p in gp])
    assert np.max(np.abs(dA - dB)) < 0.1 and dA.min() == pytest.approx(1.5, abs=0.05)
    assert ib.summary["gap_length_m"] == pytest.approx(8.0, abs=0.01)
    assert not ib.violations and dense_clearance(ib, site) >= 1.0 - 0.05
    # north side: the L's upright protrudes 12 m beyond the foot and B; the plane keeps the standoff
    fr = plan_mission(site, "frontal", ["A", "B"], CAM, {"standoff_m": 7.0, "facing": "north", "front_overlap": 0.7,
                                                         "side_overlap": 0.6})
    pts = enu_of(site, fr.waypoints)
    targets = unary_union([site.buildings[n].footprint_enu for n in "AB"])
    d = np.array([targets.distance(Point(p[:2])) for p in pts])
    assert d.min() == pytest.approx(7.0, abs=0.1) and np.all(d >= 6.9)
    rep = coverage_report(fr, site)
    # three frontal facades: the upright's end, the foot's top behind it, B's top
    assert len(rep["surfaces"]) == 3
    assert rep["min_views"] >= required_views(0.7, 0.6) and rep["fraction_at_required"] == 1.0


def test_in_between_required_gap_is_the_vehicles_not_the_photo_triggers():
    """The summary's required_gap_m is 2 x min_clearance_m + the vehicle's size in every capture
    (a photo plan by distance once reported the last pass's trigger stop distance instead)."""
    size_m = load_vehicle(None).size_m
    for settings in ({"capture": "video"}, {"capture": "photo"}, {"capture": "photo", "trigger": "distance"}):
        m = plan_mission(make_site(PAIR), "in-between", ["A", "B"], CAM, {**settings, "min_clearance_m": 0.9})
        assert m.summary["required_gap_m"] == pytest.approx(2 * 0.9 + size_m), settings
