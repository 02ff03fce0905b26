"""The distance stage against the synthetic world's truth, on point clouds sampled from the
world as the planned, flown mission's cameras see it (``simlogs.cloud``), written as a
dataset's sfm artefacts; and the world's own completions (wings in truth.json, trees in gaps)."""

from __future__ import annotations

import numpy as np
import pytest

from plugins.distance import DistanceStage
from simlogs.cloud import world_cloud
from simlogs.demo_site import demo_site_geojson
from simlogs.gen_sites import pair_site_geojson, rough_site_geojson
from simlogs.world import world_from_geojson, world_truth
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.artefacts.gap import Gap
from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.artefacts.reconstruction import SfmCameras, SfmScale
from uvrsab_gcs.site import site_from_geojson
from uvrsab_gcs.stages import run_stages

SCALE = {"scale": 1.0, "scale_uncertainty_pct": 0.3, "scale_sources": ["gps", "baro"], "residual_m": 0.01,
         "inlier_frames": 20, "rejected_frames": 0, "method": "test"}


def in_site_frame(points, poses, cloud_site: dict, site: dict):
    """Points and camera poses in ``cloud_site``'s ENU frame moved into ``site``'s, as a dataset
    ingested with ``site`` holds them: the site frame's origin is the footprints' mean vertex, so a
    rough map shifted 1 m moves the frame, and the true buildings appear 1 m off its footprints."""
    a, b = site_from_geojson(cloud_site).frame, site_from_geojson(site).frame
    pts = np.asarray(points, float)
    e, n, u = b.to_enu(*a.to_wgs84(pts[:, 0], pts[:, 1], pts[:, 2]))
    moved = []
    for p in poses:
        pe, pn, pu = b.to_enu(*a.to_wgs84(p["east_m"], p["north_m"], p["up_m"]))
        moved.append({**p, "east_m": float(pe), "north_m": float(pn), "up_m": float(pu)})
    return np.column_stack([e, n, u]), moved


def make_dataset(root, mode, site, buildings, points, colours, poses, scale=SCALE, models=None,
                 cloud_site=None) -> FlightDataset:
    """A dataset with the sfm stage's artefacts; ``models``: the SfM model of each point (as the sfm stage
    writes it) or None (a cloud written by another tool, without that property). ``cloud_site``: the
    site GeoJSON whose frame the points and poses are in (the exact world's, where ``site`` is a rough
    map of it); they are moved into ``site``'s frame."""
    if cloud_site is not None and site is not None:
        points, poses = in_site_frame(points, poses, cloud_site, site)
    capture = {"mode": mode, "site": site, "buildings": list(buildings)}
    ds = FlightDataset.create(root, capture={k: v for k, v in capture.items() if v is not None})
    if models is not None:
        rgb = np.clip(np.asarray(colours) * 255, 0, 255).astype(np.uint8)
        SfmCloud(np.asarray(points, float), rgb, np.asarray(models)).save(ds)
    else:
        SfmCloud.from_colours(points, colours).save(ds)
    SfmCameras.from_records(poses).save(ds)
    SfmScale(**scale).save(ds)
    return ds


def run_distance(ds, **settings) -> dict:
    res = run_stages(ds, ["distance"], settings={"distance": settings} if settings else None,
                     stages={"distance": DistanceStage()})
    return res["stages"]["distance"]


@pytest.fixture(scope="module")
def demo_world():
    return world_from_geojson(demo_site_geojson())


@pytest.fixture(scope="module")
def demo_truth(demo_world):
    return world_truth(demo_world, pairs=[("A", "B")])


@pytest.fixture(scope="module")
def clouds(demo_world):
    cache = {}

    def get(mode, buildings=("A", "B")):
        key = (mode, tuple(buildings))
        if key not in cache:
            cache[key] = world_cloud(demo_world, mode, list(buildings), density_per_m2=60.0, views=30)
        return cache[key]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["in-between", "frontal", "roof"])
def test_gap_against_truth(mode, clouds, demo_truth, tmp_path):
    pts, cols, labels, poses = clouds(mode)
    ds = make_dataset(tmp_path / "ds", mode, demo_site_geojson(), ["A", "B"], pts, cols, poses)
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    truth = demo_truth["pairs"][0]
    f = {k: v["value"] for k, v in e["figures"].items()}
    assert abs(f["gap_m"] - truth["gap_m"]) < 0.01 * truth["gap_m"], (f, truth["gap_m"])
    assert f["min_gap_m"] <= f["gap_m"] <= f["max_gap_m"]
    # 1 sigma: the scale term alone is gap * 0.3 %
    assert f["uncertainty_m"] >= f["gap_m"] * 0.003 - 1e-4 and f["uncertainty_m"] < 0.05
    assert f["registered_frames"] == len(poses) and f["points"] == len(pts)
    assert f["scale_sources"] == "gps, baro" and f["scale_uncertainty_pct"] == 0.3
    d = Gap.load(ds).to_json()
    assert d["mode"] == mode and d["between"] == ["A", "B"]
    assert [x["label"] for x in d["distances"]] == ["L1", "L2", "L3", "L4", "L5"]
    assert np.mean([x["metres"] for x in d["distances"]]) == pytest.approx(f["gap_m"], abs=1e-3)
    assert {p["building"] for p in d["planes"]} == {"A", "B"} and all(p["inliers"] > 0 for p in d["planes"])
    assert d["scale"] == SCALE
    for name in ("distance/points.ply", "figures/distance_top.png", "figures/distance_along_gap.png"):
        assert ds.has(name), name


@pytest.mark.slow
def test_rough_footprints_give_the_same_gap(clouds, tmp_path):
    """Footprints shifted 1 m, grown 4 %, heights 0.8 m off: they only say where to look."""
    pts, cols, _, poses = clouds("in-between")
    exact = run_distance(make_dataset(tmp_path / "exact", "in-between", demo_site_geojson(), ["A", "B"],
                                      pts, cols, poses))
    rough_site = rough_site_geojson(demo_site_geojson(), shift_m=(1.0, 0.0), grow_pct=4.0, height_error_m=0.8)
    rough = run_distance(make_dataset(tmp_path / "rough", "in-between", rough_site, ["A", "B"], pts, cols, poses,
                                      cloud_site=demo_site_geojson()))
    turned = rough_site_geojson(demo_site_geojson(), shift_m=(-0.7, 0.7), grow_pct=-3.0, height_error_m=-0.8)
    other = run_distance(make_dataset(tmp_path / "other", "in-between", turned, ["A", "B"], pts, cols, poses,
                                      cloud_site=demo_site_geojson()))
    assert exact["status"] == rough["status"] == other["status"] == "ok"
    g = [e["figures"]["gap_m"]["value"] for e in (exact, rough, other)]
    assert max(g) - min(g) < 0.002, g


@pytest.mark.slow
def test_generated_pair_turned(tmp_path):
    """A generated site: a 6.5 m gap turned 33 degrees, planned on a rough map."""
    exact = pair_site_geojson(6.5, 33.0)
    world = world_from_geojson(exact)
    truth = world_truth(world, pairs=[("P", "Q")])["pairs"][0]["gap_m"]
    pts, cols, _, poses = world_cloud(world, "in-between", ["P", "Q"], density_per_m2=40.0, views=20)
    ds = make_dataset(tmp_path / "ds", "in-between", rough_site_geojson(exact), ["P", "Q"], pts, cols, poses,
                      cloud_site=exact)
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert abs(e["figures"]["gap_m"]["value"] - truth) < 0.01 * truth


@pytest.mark.slow
def test_u_building_wings(demo_world, tmp_path):
    truth = world_truth(demo_world)["wings"]
    assert len(truth) == 1 and truth[0]["building"] == "C"
    assert truth[0]["gap_m"] == pytest.approx(16.0, abs=1e-3)
    assert set(truth[0]) >= {"building", "facades", "gap_m", "min_gap_m", "max_gap_m"}
    pts, cols, _, poses = world_cloud(demo_world, "roof", ["C"], density_per_m2=30.0, views=20)
    rough = rough_site_geojson(demo_site_geojson())
    ds = make_dataset(tmp_path / "ds", "roof", rough, ["C"], pts, cols, poses, cloud_site=demo_site_geojson())
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert abs(e["figures"]["gap_m"]["value"] - truth[0]["gap_m"]) < 0.01 * truth[0]["gap_m"]
    assert Gap.load(ds).kind == "wings"


@pytest.mark.slow
def test_u_building_wings_on_a_map_reaching_into_the_closed_end(demo_world, tmp_path):
    """A rough map 1 m south puts the courtyard's map end 1 m into the U's closed end (C's base,
    south, at the high end of the facing edge's run). The base's roof edge, blurred in a sparse
    SfM cloud, spills roof-height points 0.75 m into the courtyard: they must stay out of the
    search, or no empty band splits the wings."""
    truth = world_truth(demo_world)["wings"][0]["gap_m"]
    pts, cols, _, poses = world_cloud(demo_world, "roof", ["C"], density_per_m2=30.0, views=20)
    rng = np.random.default_rng(5)
    spill = np.column_stack([rng.uniform(-7.5, 8.5, 300), rng.uniform(14.0, 14.75, 300), np.full(300, 10.0)])
    pts, cols = np.vstack([pts, spill]), np.vstack([cols, np.full((300, 3), 0.6)])
    rough = rough_site_geojson(demo_site_geojson(), shift_m=(0.0, -1.0), grow_pct=4.0, height_error_m=0.8)
    e = run_distance(make_dataset(tmp_path / "ds", "roof", rough, ["C"], pts, cols, poses,
                                  cloud_site=demo_site_geojson()))
    assert e["status"] == "ok", e.get("error")
    assert abs(e["figures"]["gap_m"]["value"] - truth) < 0.01 * truth
    band = [n for n in e["notes"] if n.startswith("empty band in the cloud")]
    assert band and float(band[0].split()[-3]) > 15.0, e["notes"]  # the courtyard, not a cut at the map's line


def _failed(e: dict, needle: str) -> None:
    assert e["status"] == "failed" and needle in e["error"], e.get("error")
    assert e["figures"] == {} and "Traceback" not in e["error"]


def test_too_few_points(tmp_path):
    rng = np.random.default_rng(0)
    ds = make_dataset(tmp_path / "ds", "in-between", None, [], rng.uniform(0, 5, (100, 3)),
                      np.full((100, 3), 0.5), [])
    _failed(run_distance(ds), "too few points")
    assert not Gap.exists(ds)


def _box_walls(x0, x1, y0, y1, h, rng, step=0.08):
    """Points on the four walls and the roof of a box building, grey."""
    out = []
    for xa, ya, xb, yb in ((x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)):
        n = int(np.hypot(xb - xa, yb - ya) * h / step ** 2)
        f, z = rng.random(n), rng.uniform(0, h, n)
        out.append(np.column_stack([xa + f * (xb - xa), ya + f * (yb - ya), z]))
    n = int((x1 - x0) * (y1 - y0) / step ** 2)
    out.append(np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.full(n, h)]))
    return np.vstack(out) + rng.normal(size=(sum(len(o) for o in out), 3)) * 0.01


def test_boxes_without_a_site(tmp_path):
    """No site: the two largest clusters; the gap between two box buildings 4.0 m apart."""
    rng = np.random.default_rng(1)
    pts = np.vstack([_box_walls(-10, -2, -5, 5, 6, rng), _box_walls(2, 9, -4, 6, 5, rng)])
    ds = make_dataset(tmp_path / "ds", "in-between", None, [], pts, np.full((len(pts), 3), 0.5), [])
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert e["figures"]["gap_m"]["value"] == pytest.approx(4.0, abs=0.01)
    assert Gap.load(ds).between == ["cluster 1", "cluster 2"]


def test_doubled_wall_is_flagged(tmp_path):
    """Two SfM models placed 0.25 m apart show A's wall twice: the copy with the most points is
    measured, the note says so and half the separation enters the uncertainty."""
    rng = np.random.default_rng(5)
    a = _box_walls(-10, -2, -5, 5, 6, rng)
    ghost = a[np.abs(a[:, 0] + 2) < 0.05][::2] - [0.25, 0, 0]  # half as many points, behind the wall
    pts = np.vstack([a, ghost, _box_walls(2, 9, -4, 6, 5, rng)])
    ds = make_dataset(tmp_path / "ds", "in-between", None, [], pts, np.full((len(pts), 3), 0.5), [])
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert e["figures"]["gap_m"]["value"] == pytest.approx(4.0, abs=0.01)
    assert e["figures"]["uncertainty_m"]["value"] >= 0.12
    assert any("appears twice, 0.25 m apart" in n for n in e["notes"]), e["notes"]


def _two_models_dataset(root, model_0, model_1) -> FlightDataset:
    """An in-between dataset whose cloud (grey) holds two SfM models, the points ``model_0`` and
    ``model_1``, with their own scale uncertainties (0.3 and 0.6 %)."""
    pts = np.vstack([model_0, model_1])
    models = np.r_[np.zeros(len(model_0), np.uint16), np.ones(len(model_1), np.uint16)]
    scale = {**SCALE, "models": [{"model": 0, "scale_uncertainty_pct": 0.3}, {"model": 1, "scale_uncertainty_pct": 0.6}]}
    return make_dataset(root, "in-between", None, [], pts, np.full((len(pts), 3), 0.5), [], scale=scale, models=models)


def test_models_placed_apart_are_measured_each_on_its_own(tmp_path):
    """Two SfM models of the same pair, the second placed 0.4 m east by the log's noise: in one cloud
    every wall is doubled; measured model by model each gives the 4.0 m gap, and the two combine."""
    rng = np.random.default_rng(7)
    one = np.vstack([_box_walls(-10, -2, -5, 5, 6, rng), _box_walls(2, 9, -4, 6, 5, rng)])
    two = np.vstack([_box_walls(-10, -2, -5, 5, 6, rng), _box_walls(2, 9, -4, 6, 5, rng)])[::2] + [0.4, 0, 0]
    ds = _two_models_dataset(tmp_path / "ds", one, two)
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert e["figures"]["gap_m"]["value"] == pytest.approx(4.0, abs=0.01)
    parts = Gap.load(ds).parts
    assert [p["cloud"] for p in parts] == ["model 0", "model 1"]
    assert [p["scale_uncertainty_pct"] for p in parts] == [0.3, 0.6]  # each model's own scale
    assert all(p["gap_m"] == pytest.approx(4.0, abs=0.01) for p in parts)
    assert any(n.startswith("the gap combines model 0") for n in e["notes"]), e["notes"]


def test_sides_seen_by_different_models_are_measured_together(tmp_path):
    """One model sees only A, the other only B (a frontal pass broken in two): no model measures the
    gap alone, so the models are measured together, and the notes say why each alone could not."""
    rng = np.random.default_rng(8)
    a, b = _box_walls(-10, -2, -5, 5, 6, rng), _box_walls(2, 9, -4, 6, 5, rng)
    ds = _two_models_dataset(tmp_path / "ds", a, b)
    e = run_distance(ds)
    assert e["status"] == "ok", e.get("error")
    assert e["figures"]["gap_m"]["value"] == pytest.approx(4.0, abs=0.01)
    assert [p["cloud"] for p in Gap.load(ds).parts] == ["all models"]
    assert sum("not measured on model" in n for n in e["notes"]) == 2, e["notes"]


def test_one_cluster(tmp_path):
    rng = np.random.default_rng(2)
    pts = _box_walls(-10, -2, -5, 5, 6, rng)
    ds = make_dataset(tmp_path / "ds", "in-between", None, [], pts, np.full((len(pts), 3), 0.5), [])
    _failed(run_distance(ds), "only 1 building cluster")


def test_no_facing_planes(tmp_path):
    """Two scattered blobs (grey bushes the masks missed: no wall, no edge): a failure, no number."""
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.normal(size=(20000, 3)) * 1.2 + [-5, 0, 4], rng.normal(size=(20000, 3)) * 1.2 + [5, 0, 4]])
    ds = make_dataset(tmp_path / "ds", "in-between", None, [], pts, np.full((len(pts), 3), 0.5), [])
    _failed(run_distance(ds), "no facing wall or edge")


def test_nothing_to_measure_on_a_convex_building(clouds, tmp_path):
    rng = np.random.default_rng(4)
    pts = _box_walls(-10, -2, -5, 5, 6, rng)
    ds = make_dataset(tmp_path / "ds", "roof", demo_site_geojson(), ["B"], pts, np.full((len(pts), 3), 0.5), [])
    _failed(run_distance(ds), "no wings facing each other")


def test_gap_vegetation_on_a_user_site():
    """A user site without tree Points gets shrubs in the gap and trees at its ends, the same
    for the same seed, none touching a footprint, and none with vegetation="none"."""
    site = pair_site_geojson(4.0, 20.0)
    w1, w2 = world_from_geojson(site, seed=5), world_from_geojson(site, seed=5)
    kinds = [v.kind for v in w1.vegetation]
    assert kinds.count("shrub") == 2 and kinds.count("tree") == 2
    assert [(v.east_m, v.north_m, v.height_m) for v in w1.vegetation] == \
        [(v.east_m, v.north_m, v.height_m) for v in w2.vegetation]
    from shapely.geometry import Point

    for v in w1.vegetation:
        for b in w1.site.buildings.values():
            assert b.footprint_enu.distance(Point(v.east_m, v.north_m)) > v.crown_radius_m
    assert max(v.height_m for v in w1.vegetation if v.kind == "shrub") <= 1.4
    assert world_from_geojson(site, seed=5, vegetation="none").vegetation == []
    from missions.plan import plan_mission
    from simlogs.kinematics import fly_waypoints

    for mode in ("in-between", "frontal"):  # off the flight paths, as on the demo site
        traj = fly_waypoints(plan_mission(w1.site, mode, ["P", "Q"], "sim_720p"))
        pos = traj.positions_m()[traj.up_m > 0.5]
        for v in w1.vegetation:
            d = np.hypot(pos[:, 0] - v.east_m, pos[:, 1] - v.north_m)
            assert not ((d < v.crown_radius_m * 1.2) & (pos[:, 2] < v.height_m * 1.1)).any(), (mode, v)
    assert world_from_geojson(pair_site_geojson(1.2, 0.0)).vegetation  # trees at the ends still fit
    assert not [v for v in world_from_geojson(pair_site_geojson(1.2, 0.0)).vegetation if v.kind == "shrub"]


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
def test_end_to_end_rendered_in_between_flight(rendered_inbetween_sfm, tmp_path):
    """The real chain on a short rendered flight: video and log -> ingest -> vegetation, sfm,
    distance (36 frames of 640x360 along the demo gap, 2 frames/s: the session's rendered in-between
    flight, tests/conftest.py, whose sfm run tests/test_sfm.py checks against the true cameras)."""
    import shutil

    ds0, _, _, world = rendered_inbetween_sfm
    shutil.copytree(ds0.root, tmp_path / "ds")
    ds = FlightDataset(tmp_path / "ds")
    # one sfm thread, as the fixture ran it: the sfm stage is up to date and not run again
    stages = run_stages(ds, ["distance"], settings={"sfm": {"num_threads": 1}})["stages"]
    assert stages["sfm"]["status"] == "ok", stages["sfm"].get("error")
    e = stages["distance"]
    assert e["status"] == "ok", e.get("error")
    f = {k: v["value"] for k, v in e["figures"].items()}
    assert set(f) == {"gap_m", "min_gap_m", "max_gap_m", "uncertainty_m", "scale_uncertainty_pct", "scale_sources",
                      "registered_frames", "points"}
    truth = world["pairs"][0]["gap_m"]
    assert abs(f["gap_m"] - truth) < 0.02 * truth, (f, truth)
    assert f["registered_frames"] >= 30 and f["points"] > 500


def _boundary_sides(corner_t_m: float, edge_t_m: tuple[float, float], rng):
    """Side A: an upright facade corner (x = 0, z 0.5..10 m) at along = ``corner_t_m``; side B: a
    level roof edge (x = 15 m, z = 7.8 m) running along ``edge_t_m``: the facing walls are 15 m
    apart, but the two boundaries share no stretch along the facade nor in height."""
    from plugins.distance.planes import SidePlane

    z = rng.uniform(0.5, 10.0, 130)
    pa = np.column_stack([rng.normal(0, 0.01, 130), corner_t_m + rng.normal(0, 0.02, 130), z])
    t = rng.uniform(*edge_t_m, 60)
    pb = np.column_stack([15.0 + rng.normal(0, 0.01, 60), t, 7.8 + rng.normal(0, 0.03, 60)])
    n = np.array([1.0, 0.0])
    planes = {"a": SidePlane(n, float(np.median(pa[:, 0])), np.arange(130), 0.01, "edge"),
              "b": SidePlane(-n, float(-np.median(pb[:, 0])), np.arange(60), 0.01, "edge")}
    return pa, pb, n, planes


def test_an_upright_corner_and_a_level_edge_that_share_no_stretch_are_measured_between_their_lines():
    """A frontal flight that sees A's front corner and only B's roof edge along its side wall (the
    benchmark's 15 m gap at -50 degrees): measured once between the lines, with the walls' possible
    tilt over the stretch between them in the uncertainty; too far apart, a clear failure."""
    from plugins.distance.planes import GapError, GapSettings, sample_gap

    rng = np.random.default_rng(4)
    pa, pb, n, planes = _boundary_sides(7.0, (-6.6, 4.7), rng)
    notes = []
    m = sample_gap(pa, pb, n, planes, GapSettings(), notes)
    assert m.axis == "apart" and len(m.distances) == 1
    assert abs(m.distances[0]["metres"] - 15.0) < 0.01
    assert 0.03 < m.fit_sigma_m < 0.06  # 2.3 m apart x tan(1 deg) = 4 cm
    assert "share no stretch" in notes[-1]
    pa, pb, n, planes = _boundary_sides(12.0, (-6.6, 4.7), rng)  # 7.3 m past the edge's end
    with pytest.raises(GapError, match="do not overlap"):
        sample_gap(pa, pb, n, planes, GapSettings(), [])


def test_ground_height_ignores_a_point_triangulated_far_below_and_allocates_little():
    """A point 10,000 km below the ground (a diverged triangulation) once stretched the ground
    histogram to millions of bins (the quick demo's frontal cloud asked for 4.8 GiB and was killed)."""
    import tracemalloc

    from plugins.distance.cloud import ground_height

    rng = np.random.default_rng(3)
    ground = np.c_[rng.uniform(0, 30, (3000, 2)), rng.normal(0.0, 0.03, 3000)]
    wall = np.c_[rng.uniform(0, 30, 2000), np.full(2000, 10.0), rng.uniform(0, 9, 2000)]
    cloud = np.vstack([ground, wall, [[5.0, 5.0, -1.0e7]]])
    tracemalloc.start()
    try:
        z = ground_height(cloud)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert z is not None and abs(z) < 0.05
    assert peak < 20e6, peak
