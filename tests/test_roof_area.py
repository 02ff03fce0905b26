"""Roof area and plan shape: the geometry on exact numbers, then a rendered roof flight planned on
rough footprints (area against the world's truth, the same area with exact footprints), and the
recorded failures for a roof that never fits in the frame and for a log without position."""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import Polygon, box

sys.path.insert(0, str(Path(__file__).parent))


# -- plan shape -------------------------------------------------------------------------------

U_PLAN = Polygon([(-20, 25), (20, 25), (20, 50), (8, 50), (8, 35), (-8, 35), (-8, 50), (-20, 50)])
L_PLAN = Polygon([(0, 0), (20, 0), (20, 8), (8, 8), (8, 16), (0, 16)])
T_PLAN = Polygon([(0, 12), (0, 20), (30, 20), (30, 12), (19, 12), (19, 0), (11, 0), (11, 12)])


@pytest.mark.parametrize("poly,cls,ratio,irregular", [
    (box(0, 0, 20, 16), "rectangular", 0.0, False),
    (L_PLAN, "L", min(12 / 20, 8 / 16), True),
    (T_PLAN, "T", min(11 / 30, 12 / 20), True),
    (U_PLAN, "U/C", min(16 / 40, 15 / 25), True),
    (Polygon([(0, 0), (20, 0), (20, 14), (18, 14), (18, 16), (0, 16)]), "rectangular", 0.1, False),  # small notch
    (affinity.rotate(L_PLAN, 33, origin="centroid"), "L", 0.5, True),
])
def test_plan_shape(poly, cls, ratio, irregular):
    from plugins.roof_area.shape import plan_shape

    s = plan_shape(poly)
    assert s["shape_class"] == cls
    assert s["reentrant_ratio"] == pytest.approx(ratio, abs=0.02)
    assert s["plan_irregular"] is irregular
    assert s["rectangularity"] == pytest.approx(poly.area / poly.minimum_rotated_rectangle.area, abs=0.02)


def test_formula_and_back_projection_agree_at_nadir_and_back_projection_is_exact_oblique():
    from plugins.roof_area.area import backproject, formula_area_m2
    from uvrsab_gcs.camera_pose import project_enu, world_from_camera

    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    roof = np.array([[0, 0], [20, 0], [20, 8], [8, 8], [8, 16], [0, 16]], float)  # L plan, 10 m up
    pts = np.column_stack([roof, np.full(len(roof), 10.0)])
    for pitch, centre in [(-90.0, (10.0, 8.0, 50.0)), (-60.0, (10.0, 8.0 - 40 * math.tan(math.radians(30)), 50.0))]:
        R = world_from_camera(0.0, pitch)
        uv, z = project_enu(K, R, np.array(centre), pts)
        assert (z > 0).all()
        px = Polygon(uv)
        back = backproject(px, K, R, np.array(centre), 10.0)
        assert back.area == pytest.approx(L_PLAN.area, rel=1e-9)
        if pitch == -90.0:
            assert formula_area_m2(px.area, 40.0, 900.0) == pytest.approx(L_PLAN.area, rel=1e-9)
        else:  # the formula does not hold for an oblique view
            assert abs(formula_area_m2(px.area, 40.0, 900.0) / L_PLAN.area - 1) > 0.1


def test_outline_follows_pixel_edges():
    from plugins.roof_area.area import outline_px

    m = np.zeros((60, 80), bool)
    m[10:40, 20:70] = True
    m[20:25, 30:35] = False  # a hole (a rooftop object left out)
    poly = outline_px(m)
    assert poly.area == pytest.approx(m.sum(), abs=1.0)


# -- a rendered flight --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def roof_flight_ds(tmp_path_factory):
    from roof_flights import roof_flight

    out = tmp_path_factory.mktemp("roofA")
    ds_dir, truth = roof_flight(out, "A", 40.0, -90.0, resolution=(640, 360), fps=2.0, length_m=6.0, shadows=False)
    return ds_dir, truth


def _run(ds_dir, stage="roof_area", settings=None):
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    ds = FlightDataset(ds_dir)
    return ds, run_stages(ds, [stage], settings or {})["stages"]


@pytest.mark.slow
@pytest.mark.flight
def test_roof_area_of_a_rendered_flight_and_rough_footprints(roof_flight_ds, tmp_path):
    ds_dir, truth = roof_flight_ds
    ds, res = _run(ds_dir)
    assert res["roof_mask"]["status"] == "ok" and res["roof_area"]["status"] == "ok", res["roof_area"].get("error")
    fig = {k: v["value"] for k, v in res["roof_area"]["figures"].items()}
    units = {k: v["unit"] for k, v in res["roof_area"]["figures"].items()}
    assert set(fig) >= {"area_m2", "area_uncertainty_m2", "method", "d_m", "f_px", "frames_used", "shape_class",
                        "rectangularity", "reentrant_ratio", "plan_irregular"}
    assert units["area_m2"] == "m2" and units["d_m"] == "m" and units["f_px"] == "px"
    true_area = truth["buildings"]["A"]["roof_area_m2"]
    assert fig["area_m2"] == pytest.approx(true_area, rel=0.03)  # half resolution, rough footprints
    assert fig["method"] == "formula" and fig["shape_class"] == "rectangular" and fig["plan_irregular"] is False
    assert fig["d_m"] == pytest.approx(40.0, abs=1.5)  # measured by parallax, not the site's height
    assert fig["f_px"] == pytest.approx(4.49 / 6.17 * 640, rel=1e-6)
    art = ds.read_json("roof_area.json")
    assert art["roof_plane"]["source"] == "parallax"
    assert {"frame", "area_m2", "d_m", "contour_px", "touches_border"} <= set(art["per_frame"][0])
    plan = ds.read_json("roof_plan.geojson")
    ring = plan["features"][0]["geometry"]["coordinates"][0]
    assert len(ring) >= 5 and all(abs(lon - 80.233) < 0.01 and abs(lat - 26.512) < 0.01 for lon, lat in ring)
    assert Polygon(art["polygon_enu"]).area == pytest.approx(true_area, rel=0.05)
    assert any(p.endswith(".png") or p.endswith(".jpg") for p in res["roof_area"]["pictures"])
    masks = ds.read_json("roof_mask.json")["frames"]
    assert {"backend", "tta", "touches_border", "roof_fraction"} <= set(masks[0])

    # the same flight with the exact footprints: the same area (the footprints only seed the search)
    exact_dir = tmp_path / "exact"
    shutil.copytree(ds_dir, exact_dir)
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.dataset import FlightDataset

    FlightDataset(exact_dir).update_capture({"site": demo_site_geojson()})
    _, res2 = _run(exact_dir, settings={})
    fig2 = {k: v["value"] for k, v in res2["roof_area"]["figures"].items()}
    assert res2["roof_mask"]["status"] == "ok"
    assert fig2["area_m2"] == pytest.approx(fig["area_m2"], rel=0.005)


def _derived_dataset(src_dir, out_dir, crop=None, drop_position=False):
    """A dataset made from another's frames: centre crops (the principal point moved with them) or
    poses without position."""
    from uvrsab_gcs.dataset import FlightDataset

    src = FlightDataset(src_dir)
    frames = src.frames()
    images, poses = [], []
    for f in frames:
        img = src.frame_image(f)
        if crop:
            h, w = img.shape[:2]
            img = np.ascontiguousarray(img[(h - crop[1]) // 2:(h + crop[1]) // 2, (w - crop[0]) // 2:(w + crop[0]) // 2])
        images.append((Path(f.file).name, img))
        p = {k: getattr(f.pose, k) for k in f.pose.__dataclass_fields__}
        if drop_position:
            p.update(has_position=False, east_m=None, north_m=None, up_m=None, alt_rel_m=None)
        poses.append(p)
    ds = FlightDataset.create(out_dir, capture=src.capture)
    ds.write_frames(images, poses=poses)
    cam = src.read_json("camera.json")
    if crop:
        w, h = cam["frame_width_px"], cam["frame_height_px"]
        cam["K"][0][2] -= (w - crop[0]) // 2
        cam["K"][1][2] -= (h - crop[1]) // 2
        cam["frame_width_px"], cam["frame_height_px"] = crop
    ds.write_json("camera.json", cam)
    return out_dir


@pytest.mark.slow
@pytest.mark.flight
def test_bad_input_is_a_recorded_failure(roof_flight_ds, tmp_path):
    ds_dir, _ = roof_flight_ds
    cropped = _derived_dataset(ds_dir, tmp_path / "cropped", crop=(240, 140))
    _, res = _run(cropped)
    assert res["roof_mask"]["status"] in ("ok", "failed"), res["roof_mask"]
    assert res["roof_area"]["status"] == "failed"
    assert "touches the frame border" in res["roof_area"]["error"]
    blind = _derived_dataset(ds_dir, tmp_path / "blind", drop_position=True)
    _, res = _run(blind)
    assert res["roof_area"]["status"] == "failed" and "no altitude" in res["roof_area"]["error"]
    # a model that is not a model: the mask stage fails with the reason, the area stage is blocked
    junk = tmp_path / "m.onnx"
    junk.write_bytes(b"junk")
    _, res = _run(blind, settings={"roof_mask": {"backend": f"onnx:{junk}"}})
    assert res["roof_mask"]["status"] == "failed" and "not a loadable ONNX model" in res["roof_mask"]["error"]
    assert res["roof_area"]["status"] == "blocked"
    assert json.loads((Path(blind) / "results.json").read_text())["stages"]["roof_area"]["status"] == "blocked"


def test_roof_plane_from_an_sfm_cloud():
    """Cloud points that project into the roof mask's edge band give the roof height."""
    import cv2

    from plugins.roof_area.area import sfm_roof_height
    from uvrsab_gcs.camera_pose import project_enu, world_from_camera

    K = np.array([[800.0, 0, 400], [0, 800.0, 300], [0, 0, 1]])
    R, C = world_from_camera(0.0, -90.0), np.array([0.0, 0.0, 50.0])
    corners = np.array([[-10, -8, 12], [10, -8, 12], [10, 8, 12], [-10, 8, 12]], float)
    uv, _ = project_enu(K, R, C, corners)
    mask = np.zeros((600, 800), np.uint8)
    cv2.fillPoly(mask, [np.round(uv).astype(np.int32)], 1)
    rng = np.random.default_rng(0)
    roof = np.column_stack([rng.uniform(-10, 10, 3000), rng.uniform(-8, 8, 3000), 12 + rng.normal(0, 0.05, 3000)])
    ground = np.column_stack([rng.uniform(-25, 25, 3000), rng.uniform(-18, 18, 3000), rng.normal(0, 0.05, 3000)])
    ground = ground[(np.abs(ground[:, 0]) > 11) | (np.abs(ground[:, 1]) > 9)]
    cams = [{"frame": 0, "file": "frames/f0.jpg", "east_m": 0.0, "north_m": 0.0, "up_m": 50.0,
             "R_world_from_camera": R.tolist()}]
    got = sfm_roof_height(np.vstack([roof, ground]), cams, {"frames/f0.jpg": mask > 0}, K, (800, 600))
    assert got is not None and got["z_roof_m"] == pytest.approx(12.0, abs=0.05)


def test_area_from_the_stitched_roof_when_no_frame_holds_the_whole_roof(tmp_path):
    """A survey at low height: the roof on the stitch stage's mosaic (scale measured there) gives
    the area; a roof drawn from the site outline is never taken for a measured one."""
    from types import SimpleNamespace

    from plugins.roof_area import _read_mosaic
    from plugins.roof_area.fusion import mosaic_roof
    from uvrsab_gcs.artefacts import Mosaic
    from uvrsab_gcs.dataset import FlightDataset

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    assert _read_mosaic(ds) is None  # no stitch stage, no mosaic
    mask = np.zeros((300, 400), np.uint8)
    mask[50:250, 100:260] = 255  # 200 x 160 px
    mask[120:180, 300:340] = 255  # another building's roof
    ds.write_image("stitch/roof_mask.png", mask)
    mpp = 0.05
    info = Mosaic(anchored=True, units="m", gsd_m=mpp, gsd_measured=True, m_per_px=mpp, canvas_px=[400, 300],
                  origin_enu_m=None, enu_from_canvas=[[mpp, 0.0, -10.0], [0.0, -mpp, 10.0]], frames_total=42,
                  frames_used=42, frames_left_out=[], mosaics=[{}], breaks=[], rmse_px=0.4, gps_residual_m=None,
                  pairs={}, timing={}, notes=[],
                  roof_source="roof_mask stage (per-frame masks warped and fused, 42 of 42 frames)")
    info.save(ds)

    def _mosaic_roof(ds, b, s, label):
        return mosaic_roof(_read_mosaic(ds), b, s, label)

    settings = SimpleNamespace(border_px=2, simplify_m=0.1)
    # the roof spans east -5..3, north -2.5..7.5; the footprint (a rough map, metres off) only picks it
    footprint = Polygon([(-4.0, -2.0), (-1.0, -2.0), (-1.0, 8.0), (-4.0, 8.0)])
    r = _mosaic_roof(ds, SimpleNamespace(footprint_enu=footprint), settings, "A")
    assert r["method"] == "mosaic" and r["frames_used"] == 42
    assert r["area_m2"] == pytest.approx(200 * 160 * mpp * mpp, rel=1e-3)  # 80 m2, not the other roof's
    assert r["shape"]["shape_class"] == "rectangular"
    xs = [p[0] for p in r["polygon_enu"]]
    assert min(xs) == pytest.approx(-5.0, abs=0.06) and max(xs) == pytest.approx(3.0, abs=0.06)
    info.roof_source = "site outline (a rough map: run the roof_mask stage for a measured roof)"
    info.save(ds)
    assert _mosaic_roof(ds, SimpleNamespace(footprint_enu=footprint), settings, "A") is None
    info.roof_source = "roof_mask stage (fused)"
    info.save(ds)
    edge = mask.copy()
    edge[0:60, 100:260] = 255  # the roof runs off the mosaic: not all of it was flown over
    ds.write_image("stitch/roof_mask.png", edge)
    with pytest.raises(ValueError, match="edge of the stitched mosaic"):
        _mosaic_roof(ds, SimpleNamespace(footprint_enu=footprint), settings, "A")


def _views_of_roofs(roofs, centres, K, size_px, rng=None, pos_sigma_m=0.0):
    """Nadir frames (camera heading north) over flat rectangular roofs ``[(box, z_m)]``: per frame
    and roof the mask of its pixels whose centres fall on the roof (true pose), and the pose it is
    logged with."""
    from uvrsab_gcs.camera_pose import intersect_plane, rays_enu, world_from_camera

    R = world_from_camera(0.0, -90.0)
    w, h = size_px
    vv, uu = np.mgrid[0:h, 0:w]
    rays = rays_enu(K, R, np.column_stack([uu.ravel(), vv.ravel()]).astype(float))
    views = {i: [] for i in range(len(roofs))}
    for c in centres:
        c = np.asarray(c, float)
        logged = c + (np.r_[rng.normal(0, pos_sigma_m, 2), 0.0] if rng is not None else 0.0)
        for i, (poly, z) in enumerate(roofs):
            p = intersect_plane(c, rays, np.array([0.0, 0.0, 1.0]), z)  # pixel centres on the roof plane
            x0, y0, x1, y1 = poly.bounds
            m = (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)
            views[i].append((m.reshape(h, w), R, logged))
    return views


def test_fusion_on_each_roofs_own_plane_when_no_frame_holds_a_whole_roof():
    """Two roofs at different heights, never whole in one frame: each fused on its own plane from
    the logged poses gives its area, also with the positions 0.3 m off; a roof not all flown over
    is refused."""
    from plugins.roof_area.fuse import fuse_roof_plane, roof_component

    K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
    size = (320, 180)
    roofs = [(box(-21, -28, -1, -12), 12.0), (box(2, -27, 18, -11), 9.0)]  # 320 and 256 m2
    lanes = np.arange(-34.0, -4.0, 4.5)
    centres = [(x, y, 27.0) for y in lanes for x in np.arange(-28.0, 24.0, 2.2)]
    for sigma, rel in [(0.0, 0.01), (0.3, 0.02)]:
        views = _views_of_roofs(roofs, centres, K, size, np.random.default_rng(1), sigma)
        for i, (poly, z) in enumerate(roofs):
            bounds = poly.buffer(5).bounds
            frac, seen, G = fuse_roof_plane(views[i], K, z, bounds, 0.04)
            prior = np.zeros(frac.shape, bool)
            prior[frac.shape[0] // 2, frac.shape[1] // 2] = True
            comp, why = roof_component(frac, seen, prior)
            assert why is None
            assert comp.sum() * 0.04 ** 2 == pytest.approx(poly.area, rel=rel), (i, sigma)
    half = [c for c in centres if c[1] < -20]  # the lanes stop before the roofs' north halves
    views = _views_of_roofs(roofs, half, K, size)
    frac, seen, _ = fuse_roof_plane(views[0], K, 12.0, roofs[0][0].buffer(5).bounds, 0.04)
    prior = np.zeros(frac.shape, bool)
    prior[-60, frac.shape[1] // 2] = True
    assert "no frame saw" in roof_component(frac, seen, prior)[1]


def test_plan_from_the_vote_of_the_frames_not_one_frames_ragged_edge():
    """Frames that each hold the whole roof: one frame's mask misses a corner (as a ragged edge
    of paving or shadow does); the plan voted on the roof plane stays rectangular."""
    from types import SimpleNamespace

    from plugins.roof_area.context import RoofContext
    from plugins.roof_area.outline import voted_outline
    from plugins.roof_area.settings import RoofAreaSettings
    from plugins.roof_area.shape import plan_shape, simplify_polygon

    K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
    roof = box(-10, -6, 10, 6)
    centres = [(x, 0.0, 60.0) for x in (-3.0, -1.5, 0.0, 1.5, 3.0)]
    views = _views_of_roofs([(roof, 12.0)], centres, K, (320, 180))[0]
    frames, picked, used = [], {}, []
    for k, (mask, _, c) in enumerate(views):
        if k == 2:
            mask = mask.copy()
            ys, xs = np.nonzero(mask)
            mask[ys.min():ys.min() + 12, xs.min():xs.min() + 25] = False  # a notch in one frame only
        f = SimpleNamespace(file=f"frames/f{k}.jpg", pose=SimpleNamespace(
            enu_m=np.asarray(c), gimbal_yaw_deg=0.0, yaw_deg=0.0, gimbal_pitch_deg=-90.0))
        frames.append(f)
        picked[f.file] = mask
        used.append({"frame": f.file, "gsd_m": 48.0 / 230.0, "_polygon": roof})
    ctx = RoofContext(K=K, dist=None, size=(320, 180), settings=RoofAreaSettings(border_px=2), frames=frames, masks=picked)
    poly = voted_outline(ctx, used, picked, 12.0)
    assert poly is not None and poly.area == pytest.approx(roof.area, rel=0.03)
    assert plan_shape(simplify_polygon(poly))["shape_class"] == "rectangular"


@pytest.mark.slow
@pytest.mark.flight
def test_a_survey_too_low_for_parallax_has_no_area_without_sfm(tmp_path):
    """A lawnmower survey so low that no frame holds the whole roof (320x180, a frame every 2 s: 73
    frames): no frame pair shows enough ground for the parallax height, and without sfm there is no
    area (the site's height_m is not used): a recorded failure that says to run sfm."""
    from uvrsab_gcs.cli import main

    sim, ds_dir = tmp_path / "sim", tmp_path / "ds"
    assert main(["sim", "flight", "--site", "demo", "--mode", "roof", "-b", "A", "--resolution", "320x180",
                 "--fps", "0.5", "--no-shadows", "--out", str(sim)]) == 0
    assert main(["ingest", "--out", str(ds_dir), "--video", str(sim / "video.mp4"), "--log", str(sim / "flight.tlog"),
                 "--mission", str(sim / "mission.json"), "--fps", "0.5"]) == 0
    _, res = _run(ds_dir)
    assert res["roof_area"]["status"] == "failed" and res["roof_area"]["figures"] == {}
    assert "roof height not measured" in res["roof_area"]["error"] and "--stage sfm" in res["roof_area"]["fix"]


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.sfm
@pytest.mark.timeout(1800)  # waits for the quick demo (tests/conftest.py)
def test_the_demo_roof_survey_fused_on_the_roof_plane_the_same_on_the_exact_footprints(quick_demo, tmp_path):
    """The quick demo's roof flight: a lawnmower survey 15 m above the pair, so low that no frame
    holds a whole roof, planned and ingested on a rough map (footprints shifted up to 1 m, turned,
    grown 4 %, heights 0.5 m off). Each roof's area is fused from the frames on sfm's roof plane, its
    1 sigma covers its error, and with the exact world's footprints instead of the rough ones (the
    same frames, poses and sfm, which do not read the site; the masks again) it is the same within
    its 1 sigma: the footprints only pick the roof and bound the search."""
    from uvrsab_gcs.artefacts.roof_areas import RoofAreas
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    code, out, _, _ = quick_demo
    assert code == 0
    truth = json.loads((out / "roof" / "flight" / "truth.json").read_text())["buildings"]
    exact_dir = tmp_path / "exact"
    shutil.copytree(out / "roof" / "dataset", exact_dir)
    exact = FlightDataset(exact_dir)
    stages = exact.read_results()["stages"]
    assert stages["sfm"]["status"] == "ok" and stages["roof_area"]["status"] == "ok", stages["roof_area"].get("error")
    mask_settings = stages["roof_mask"]["settings"]  # the demo's own (tests/conftest.py runs it with --quick)
    rough = RoofAreas.load(exact)
    exact.update_capture({"site": json.loads((out / "world.geojson").read_text())})
    events = []
    res = run_stages(exact, ["roof_mask", "roof_area"], {"roof_mask": mask_settings}, on_event=events.append)["stages"]
    assert not any(e.kind == "start" and e.stage == "sfm" for e in events)  # up to date, not run again
    assert res["roof_mask"]["status"] == res["roof_area"]["status"] == "ok", res["roof_area"].get("error")
    measured = RoofAreas.load(exact)
    for name in ("A", "B"):
        for areas in (rough, measured):
            a = areas.buildings[name]
            assert a["roof_plane"]["source"] == "sfm" and a["method"] == "fused", a["method"]
            assert a["frames_touching_border"] == a["frames_seen"] > 5
            assert a["shape"]["shape_class"] == "rectangular"
            # the 1 sigma of an area no frame holds whole covers its error (it was 309.0 +- 1.7 m2, 6.5 sigma off)
            err = a["area_m2"] - truth[name]["roof_area_m2"]
            assert abs(err) <= 2.0 * a["area_uncertainty_m2"], (name, a["area_m2"], a["area_uncertainty_m2"], err)
        print(f"{name}: fused {rough.buildings[name]['area_m2']:.1f} m2 (rough map), "
              f"{measured.buildings[name]['area_m2']:.1f} m2 (exact footprints), truth {truth[name]['roof_area_m2']:.1f}")
        # the same within its 1 sigma (the quick demo of 2026-12-24: A 325.8 and 325.6 m2, B 250.9 and 253.7 m2
        # against 1 sigma of 3.1 to 4.2 m2)
        a, b = rough.buildings[name], measured.buildings[name]
        assert abs(a["area_m2"] - b["area_m2"]) <= min(a["area_uncertainty_m2"], b["area_uncertainty_m2"]), (a, b)


# -- roof height by plane plus parallax, the masks' height check ------------------------------


def _multiscale_texture(seed: int, size_px: int) -> np.ndarray:
    """Random texture at 2, 8 and 24 px scales, grey levels 20..235."""
    import cv2

    rng = np.random.default_rng(seed)
    tex = sum(cv2.GaussianBlur(rng.uniform(0, 1, (size_px, size_px)).astype(np.float32), (0, 0), s) * s
              for s in (2.0, 8.0, 24.0))
    return cv2.normalize(tex, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)


def _nadir_pose(e, n, up, yaw=0.0, pitch=-90.0):
    from uvrsab_gcs.dataset import FramePose

    return FramePose(east_m=e, north_m=n, up_m=up, alt_rel_m=up, yaw_deg=yaw, gimbal_pitch_deg=pitch,
                     gimbal_yaw_deg=yaw, has_position=True)


def _turned(R, deg_x, deg_y):
    import cv2

    return R @ cv2.Rodrigues(np.radians([deg_x, deg_y, 0.0]))[0]


def test_plane_parallax_height_ignores_the_logs_attitude_error_and_finds_the_ground_under_other_roofs():
    """Points on the ground, on the roof (12 m) and on a larger lower roof (9 m, most of the
    'ground' points, as without a site) seen by two cameras 10 m apart whose true attitude is
    0.4 degrees off the log's: the roof's depth below camera i comes out within 5 cm."""
    from plugins.roof_area.area import plane_parallax_below
    from uvrsab_gcs.camera_pose import pose_rotation, project_enu

    rng = np.random.default_rng(3)
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    log_i, log_j = _nadir_pose(0.0, 0.0, 60.0), _nadir_pose(0.0, 10.0, 60.0)
    R_i, R_j = _turned(pose_rotation(log_i), 0.4, -0.3), _turned(pose_rotation(log_j), -0.2, 0.4)
    ground = np.column_stack([rng.uniform(-30, 30, 300), rng.uniform(-15, 25, 300), np.zeros(300)])
    low_roof = np.column_stack([rng.uniform(5, 25, 500), rng.uniform(-10, 20, 500), np.full(500, 9.0)])
    roof = np.column_stack([rng.uniform(-15, -5, 200), rng.uniform(-5, 10, 200), np.full(200, 12.0)])
    pts = np.vstack([ground, low_roof, roof])
    p_i = project_enu(K, R_i, log_i.enu_m, pts)[0] + rng.normal(0, 0.1, (len(pts), 2))
    p_j = project_enu(K, R_j, log_j.enu_m, pts)[0] + rng.normal(0, 0.1, (len(pts), 2))
    is_ground = np.arange(len(pts)) < len(ground) + len(low_roof)
    below = plane_parallax_below(p_i, p_j, is_ground, K, log_i, log_j)
    assert abs(np.median(below[~is_ground]) - 48.0) < 0.05
    assert abs(np.median(below[:len(ground)]) - 60.0) < 0.05  # the ground, not the larger 9 m roof


def _render(K, pose, roof_box, z_roof, texture, cell_m, size=(320, 240)):
    """A nadir view of a textured ground with a box roof of the same texture at ``z_roof``."""
    import cv2

    from uvrsab_gcs.camera_pose import intersect_plane, pose_rotation, rays_enu

    w, h = size
    ys, xs = np.mgrid[0:h, 0:w]
    rays = rays_enu(K, pose_rotation(pose), np.column_stack([xs.ravel() + 0.0, ys.ravel() + 0.0]))
    C = pose.enu_m
    hit_r = intersect_plane(C, rays, np.array([0, 0, 1.0]), z_roof)
    hit_g = intersect_plane(C, rays, np.array([0, 0, 1.0]), 0.0)
    e0, n0, e1, n1 = roof_box
    on_roof = (hit_r[:, 0] >= e0) & (hit_r[:, 0] <= e1) & (hit_r[:, 1] >= n0) & (hit_r[:, 1] <= n1)
    hit = np.where(on_roof[:, None], hit_r, hit_g)
    mx = ((hit[:, 0] + 40.0) / cell_m).reshape(h, w).astype(np.float32)
    my = ((hit[:, 1] + 40.0) / cell_m).reshape(h, w).astype(np.float32)
    img = cv2.remap(texture, mx, my, cv2.INTER_LINEAR)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), on_roof.reshape(h, w)


def test_height_check_takes_paving_of_the_roofs_texture_off_the_mask():
    """A flat roof (9 m) on a ground of the same texture, and a mask that took a 1.2 m strip of
    the ground along one side for roof: the plane sweep against three partner frames removes the
    strip and keeps the roof."""
    import cv2

    from plugins.roof_area.area import pair_ground_homography
    from plugins.roof_area.height_mask import apply_removal, height_votes, not_roof_pixels, prepare_gray

    cell = 0.05
    # texture at several scales (paving and roof both), so that the tracker's pyramid has some
    tex = _multiscale_texture(5, 1600)
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    roof_box, z = (-4.0, -3.0, 4.0, 3.0), 9.0
    pose_i = _nadir_pose(0.0, -1.0, 30.0)
    img_i, roof_i = _render(K, pose_i, roof_box, z, tex, cell)
    # the mask: the roof and a strip of ground along its east side (1.2 m at the ground's scale)
    strip_px = int(round(1.2 * 300.0 / 30.0))
    cols = np.nonzero(roof_i.any(axis=0))[0]
    rows = np.nonzero(roof_i.any(axis=1))[0]
    mask = roof_i.copy()
    mask[rows.min():rows.max() + 1, cols.max() + 1:cols.max() + 1 + strip_px] = True
    assert mask.sum() > 1.08 * roof_i.sum()
    gray_i8 = cv2.cvtColor(img_i, cv2.COLOR_BGR2GRAY)
    gf_i = prepare_gray(img_i, K, None)
    region = ~cv2.dilate(mask.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    votes = []
    for base in (2.0, 2.5, 3.0):
        pose_j = _nadir_pose(0.0, -1.0 + base, 30.0)
        img_j, _ = _render(K, pose_j, roof_box, z, tex, cell)
        Hn = pair_ground_homography(gray_i8, cv2.cvtColor(img_j, cv2.COLOR_BGR2GRAY), region, K, None)
        assert Hn is not None
        votes.append(height_votes(gf_i, prepare_gray(img_j, K, None), (0, 0), Hn, K, pose_i, pose_j, z))
    remove = not_roof_pixels(mask, votes, (0, 0), band_px=max(6.0, 0.1 * math.sqrt(mask.sum())) + strip_px)
    out = apply_removal(mask, remove)
    assert abs(out.sum() / roof_i.sum() - 1.0) < 0.02
    assert (out & roof_i).sum() > 0.98 * roof_i.sum()


def _render_gable(K, pose, box_m, eave_m, top_m, tex, cell_m, size):
    """A view of a gable-roofed house (ridge east-west, walls and ground) by ray casting; textures
    from ``tex`` (roof and ground by plan position, walls by position along them and height); and
    the roof's pixels."""
    import cv2

    from uvrsab_gcs.camera_pose import pose_rotation, rays_enu

    w, h = size
    ys, xs = np.mgrid[0:h, 0:w]
    d = rays_enu(K, pose_rotation(pose), np.column_stack([xs.ravel() + 0.0, ys.ravel() + 0.0]))
    C = np.asarray(pose.enu_m, float)
    e0, n0, e1, n1 = box_m
    nc = 0.5 * (n0 + n1)
    best = np.full(len(d), np.inf)
    u, v, kind = np.zeros(len(d)), np.zeros(len(d)), np.zeros(len(d), int)

    def hit(t, ok, uu, vv, k):
        ok = ok & (t > 0) & (t < best)
        best[ok], u[ok], v[ok], kind[ok] = t[ok], uu[ok], vv[ok], k

    with np.errstate(divide="ignore", invalid="ignore"):
        t = -C[2] / d[:, 2]  # the ground
        p = C + t[:, None] * d
        hit(t, np.isfinite(t), p[:, 0], p[:, 1], 0)
        for sign in (-1.0, 1.0):  # the two slopes: up = eave + (top - eave) (1 - |n - nc| / half)
            half = 0.5 * (n1 - n0)
            a = (top_m - eave_m) / half  # up = top - a * sign * (n - nc) on the slope's side
            t = (top_m + a * sign * nc - C[2] - a * sign * C[1]) / (d[:, 2] + a * sign * d[:, 1])
            p = C + t[:, None] * d
            side = (p[:, 1] - nc) * sign >= 0
            hit(t, side & (p[:, 0] >= e0) & (p[:, 0] <= e1) & (np.abs(p[:, 1] - nc) <= half), p[:, 0], p[:, 1], 1)
        for n_wall in (n0, n1):  # long walls up to the eaves
            t = (n_wall - C[1]) / d[:, 1]
            p = C + t[:, None] * d
            on = (p[:, 0] >= e0) & (p[:, 0] <= e1) & (p[:, 2] >= 0) & (p[:, 2] <= eave_m)
            hit(t, on, p[:, 0] + 13.0, p[:, 2] + 30.0, 2)
        for e_wall in (e0, e1):  # gable ends up to the roof line
            t = (e_wall - C[0]) / d[:, 0]
            p = C + t[:, None] * d
            roof_up = top_m - (top_m - eave_m) * np.abs(p[:, 1] - nc) / (0.5 * (n1 - n0))
            hit(t, (p[:, 1] >= n0) & (p[:, 1] <= n1) & (p[:, 2] >= 0) & (p[:, 2] <= roof_up), p[:, 1] + 27.0,
                p[:, 2] + 30.0, 2)
    mx = ((u + 40.0) / cell_m).reshape(h, w).astype(np.float32)
    my = ((v + 40.0) / cell_m).reshape(h, w).astype(np.float32)
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR)
    img = np.where((kind == 1).reshape(h, w), np.clip(img.astype(np.int16) * 0.8 + 40, 0, 255), img).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), (kind == 1).reshape(h, w)


def test_oblique_gable_outline_on_its_own_heights_not_the_eaves_plane():
    """A gable roof (14 x 10 m, eaves 5.7 m, ridge 8 m) seen at -60 degrees from 40 m above it:
    its outline back-projected onto the eaves' plane puts each gable end's apex rise / tan(60)
    farther off and the area comes out about 3 % over; each vertex on the height measured
    against three partner frames (the roof_area stage's outline heights) gives it within 1 %."""
    import cv2

    from plugins.roof_area.area import backproject, outline_px, pair_ground_homography
    from plugins.roof_area.height_mask import prepare_gray
    from plugins.roof_area.outline_height import backproject_heights
    from plugins.roof_area.per_frame import outline_heights
    from uvrsab_gcs.camera_pose import pose_rotation

    cell = 0.05
    tex = _multiscale_texture(7, 1800)
    K = np.array([[600.0, 0, 240], [0, 600.0, 180], [0, 0, 1]])
    box_m, eave, top = (-7.0, -5.0, 7.0, 5.0), 5.7, 8.0
    back = 40.0 * math.tan(math.radians(30.0))
    pose_i = _nadir_pose(0.0, -back, top + 40.0, pitch=-60.0)
    img_i, roof_i = _render_gable(K, pose_i, box_m, eave, top, tex, cell, (480, 360))
    assert not roof_i[:2].any() and not roof_i[-2:].any() and not roof_i[:, :2].any() and not roof_i[:, -2:].any()
    gray_i8 = cv2.cvtColor(img_i, cv2.COLOR_BGR2GRAY)
    region = ~cv2.dilate(roof_i.astype(np.uint8), np.ones((41, 41), np.uint8)).astype(bool)
    partners = []
    for base in (4.8, 7.2, 9.6):
        pose_j = _nadir_pose(0.0, -back + base, top + 40.0, pitch=-60.0)
        img_j, _ = _render_gable(K, pose_j, box_m, eave, top, tex, cell, (480, 360))
        Hn = pair_ground_homography(gray_i8, cv2.cvtColor(img_j, cv2.COLOR_BGR2GRAY), region, K, None)
        assert Hn is not None
        partners.append((prepare_gray(img_j, K, None), Hn, pose_j))
    truth = 14.0 * 10.0
    R = pose_rotation(pose_i)
    on_plane = backproject(outline_px(roof_i), K, R, pose_i.enu_m, eave)
    assert on_plane.area / truth - 1 > 0.02  # the eaves' plane alone: the gable ends bulge out
    oz = outline_heights(roof_i, prepare_gray(img_i, K, None), partners, K, None, pose_i, eave)
    assert oz is not None and oz["summary"]["max_above_plane_m"] > 1.5  # the apexes found above the eaves
    own = backproject_heights(oz["ring_px"], oz["z_m"], K, R, pose_i.enu_m)
    print(f"eaves plane {100 * (on_plane.area / truth - 1):+.2f} %, own heights {100 * (own.area / truth - 1):+.2f} %")
    assert abs(own.area / truth - 1) < 0.01
