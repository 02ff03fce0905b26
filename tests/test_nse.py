"""NSE detection and occupancy: the classical backend on a painted roof (objects and their shadows),
the ONNX backend on tiny graphs built here (class masks and YOLO-style boxes), the class vocabulary,
``uvrsab nse-mask``, and stitch -> nse -> roof_layout against the painted truth."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from plugins.nse.classical import ClassicalNseSettings, detect_classical
from plugins.nse.onnx_backend import is_nse_class
from plugins.roof_layout import layout_objects, occupancy
from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.stages import discover_stages, run_stages

M_PER_PX = 0.02


def concrete(shape, seed=0):
    rng = np.random.default_rng(seed)
    h, w = shape
    acc = np.zeros((h, w), np.float32)
    for cell, amp in ((60, 10.0), (12, 8.0), (3, 6.0)):
        small = rng.normal(0, 1, (h // cell + 2, w // cell + 2)).astype(np.float32)
        acc += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    grey = np.clip(165 + acc, 0, 255)
    return np.dstack([grey - 4, grey, grey + 6]).clip(0, 255).astype(np.uint8)  # a warm grey


def painted_roof(shape=(600, 800), seed=0, shadow_ratio=0.6, offset_px=(0, 0)):
    """A concrete roof (the whole image but a 40 px border of grass) with a black tank, a blue
    solar panel and a light AC unit, each casting a shadow to the north-west; returns the image,
    the roof mask, the objects' truth and the shadows' truth."""
    img = concrete(shape, seed)
    h, w = shape
    roof = np.zeros(shape, bool)
    roof[40:h - 40, 40:w - 40] = True
    img[~roof] = (40, 120, 50)
    objects = np.zeros(shape, np.uint8)
    shadows = np.zeros(shape, np.uint8)
    ox, oy = offset_px
    items = [("circle", (220 + ox, 220 + oy), 55, (35, 35, 38)),
             ("rect", (420 + ox, 330 + oy, 620 + ox, 430 + oy), None, (120, 60, 30)),
             ("rect", (250 + ox, 420 + oy, 320 + ox, 470 + oy), None, (215, 205, 195))]  # bluish metal
    for kind, a, b, colour in items:
        obj = np.zeros(shape, np.uint8)
        if kind == "circle":
            cv2.circle(obj, a, b, 1, -1)
        else:
            cv2.rectangle(obj, a[:2], a[2:], 1, -1)
        shadow = np.roll(np.roll(obj, -30, axis=0), -30, axis=1) & (1 - obj)
        shadows |= shadow
        objects |= obj
        img[obj > 0] = colour
    sh = (shadows > 0) & (objects == 0)
    img[sh] = (img[sh] * shadow_ratio).astype(np.uint8)
    return img, roof, objects > 0, sh


def iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def nse_stage():
    return discover_stages()[0]["nse"]


def test_classical_finds_the_objects_and_not_their_shadows():
    img, roof, truth, shadows = painted_roof()
    mask = nse_stage().detect(img, roof, m_per_px=M_PER_PX)
    assert iou(mask, truth) > 0.88  # the smoothing softens the outlines by a pixel or two
    assert (mask & shadows).sum() < 0.05 * shadows.sum()
    assert not (mask & ~roof).any()
    occ = occupancy(roof, mask, M_PER_PX)
    true_pct = 100 * truth.sum() / roof.sum()
    assert occ["occupancy_pct"] == pytest.approx(true_pct, abs=1.0)


def test_a_bare_roof_has_no_objects():
    img = concrete((400, 500), seed=3)
    roof = np.ones((400, 500), bool)
    mask = nse_stage().detect(img, roof, m_per_px=M_PER_PX)
    assert mask.sum() < 0.002 * mask.size


def test_occupancy_counts_only_nse_inside_the_roof():
    roof = np.zeros((100, 100), bool)
    roof[:, :50] = True
    nse = np.zeros((100, 100), bool)
    nse[40:60, 40:60] = True  # half inside the roof
    occ = occupancy(roof, nse, 0.1)
    assert occ["nse_px"] == 200 and occ["nse_outside_roof_px"] == 200
    assert occ["occupancy_pct"] == pytest.approx(100 * 200 / 5000)
    assert occ["roof_area_m2"] == pytest.approx(50.0) and occ["nse_area_m2"] == pytest.approx(2.0)
    objs = layout_objects(nse & roof, 0.1, [[0.1, 0, 100.0], [0, -0.1, 50.0]])
    assert len(objs) == 1 and objs[0]["bbox_px"] == [40, 40, 10, 20] and objs[0]["area_m2"] == pytest.approx(2.0)
    assert objs[0]["centre_enu"] == pytest.approx([100 + 0.1 * 44.5, 50 - 0.1 * 49.5])


def test_nse_vocabulary():
    for name in ("AC unit", "water_tank", "PV module", "chimney", "ladder", "unknown", "Solar-Panel", "vent"):
        assert is_nse_class(name), name
    for name in ("roof", "background", "tree", "window", "dormer", "shadow"):
        assert not is_nse_class(name), name


def _save(model, path):
    model.ir_version = 8
    onnx.save(model, str(path))
    return str(path)


def tiny_mask_model(path, size=64):
    """Two classes (roof, ac_unit): logit(ac_unit) = 10 r - 5, logit(roof) = 0."""
    w = helper.make_tensor("w", TensorProto.FLOAT, [2, 3, 1, 1], [0, 0, 0, 10.0, 0, 0])
    b = helper.make_tensor("b", TensorProto.FLOAT, [2], [0.0, -5.0])
    node = helper.make_node("Conv", ["image", "w", "b"], ["scores"])
    graph = helper.make_graph([node], "red_is_nse",
                              [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, size, size])],
                              [helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 2, size, size])], [w, b])
    return _save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)


def tiny_box_model(path, rows, size=64, transposed=False):
    """A detector that always answers ``rows`` (cx, cy, w, h, class scores...; input pixels)."""
    arr = np.asarray(rows, np.float32)[None]
    if transposed:
        arr = arr.transpose(0, 2, 1)
    const = helper.make_tensor("boxes_value", TensorProto.FLOAT, list(arr.shape), arr.ravel().tolist())
    # the image goes through a zero-weighted sum so the graph uses its input
    nodes = [helper.make_node("ReduceSum", ["image"], ["total"], keepdims=0),
             helper.make_node("Mul", ["total", "zero"], ["nothing"]),
             helper.make_node("Constant", [], ["boxes_raw"], value=const),
             helper.make_node("Add", ["boxes_raw", "nothing"], ["boxes"])]
    zero = helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])
    graph = helper.make_graph(nodes, "fixed_boxes",
                              [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, size, size])],
                              [helper.make_tensor_value_info("boxes", TensorProto.FLOAT, list(arr.shape))], [zero])
    return _save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), path)


def test_onnx_mask_backend(tmp_path):
    path = tiny_mask_model(tmp_path / "seg.onnx")
    img = np.full((128, 160, 3), 90, np.uint8)
    img[30:70, 40:100] = (0, 0, 255)  # red (BGR)
    settings = {"backend": f"onnx:{path}", "onnx_classes": "roof,ac_unit"}
    mask = nse_stage().detect(img, None, settings)
    truth = np.zeros(img.shape[:2], bool)
    truth[30:70, 40:100] = True
    assert mask.shape == truth.shape and iou(mask, truth) > 0.85
    roof = np.zeros(img.shape[:2], bool)
    roof[:, :70] = True
    assert not (nse_stage().detect(img, roof, settings) & ~roof).any()


@pytest.mark.parametrize("transposed", [False, True])
def test_onnx_box_backend_maps_classes_and_suppresses(tmp_path, transposed):
    rows = [[16, 16, 8, 8, 0.9, 0.05],  # an AC unit
            [17, 16, 8, 8, 0.8, 0.05],  # the same one again (suppressed)
            [44, 44, 10, 10, 0.1, 0.95]]  # a tree: not NSE
    path = tiny_box_model(tmp_path / "det.onnx", rows, transposed=transposed)
    img = np.zeros((128, 128, 3), np.uint8)  # twice the model's input: boxes scale by 2
    mask = nse_stage().detect(img, None, {"backend": f"onnx:{path}", "onnx_classes": "ac_unit,tree"})
    truth = np.zeros((128, 128), bool)
    truth[24:40, 24:40] = True
    assert iou(mask, truth) > 0.8 and not mask[80:100, 80:100].any()


def test_onnx_backend_bad_input(tmp_path):
    stage = nse_stage()
    img = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(UserError, match="not found"):
        stage.detect(img, None, {"backend": f"onnx:{tmp_path / 'none.onnx'}", "onnx_classes": "ac_unit"})
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(UserError, match="not a loadable ONNX model"):
        stage.detect(img, None, {"backend": f"onnx:{bad}", "onnx_classes": "ac_unit"})
    path = tiny_mask_model(tmp_path / "seg.onnx")
    with pytest.raises(UserError, match="class names"):
        stage.detect(img, None, {"backend": f"onnx:{path}"})
    with pytest.raises(UserError, match="rooftop object"):
        stage.detect(img, None, {"backend": f"onnx:{path}", "onnx_classes": "roof,tree"})
    with pytest.raises(UserError, match="classical"):
        stage.detect(img, None, {"backend": "yolo"})


def test_nse_mask_cli(tmp_path, capsys):
    img, roof, truth, _ = painted_roof()
    ip, rp, out = tmp_path / "roof.png", tmp_path / "roof_mask.png", tmp_path / "nse.png"
    cv2.imwrite(str(ip), img)
    cv2.imwrite(str(rp), roof.astype(np.uint8) * 255)
    assert main(["nse-mask", str(ip), "--roof", str(rp), "--out", str(out), "--m-per-px", "0.02", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    mask = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert mask.shape == img.shape[:2] and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    assert iou(mask > 127, truth) > 0.9 and summary["objects"] == 3
    # bad input: exit 2, one line, no file
    junk = tmp_path / "junk.png"
    junk.write_text("no image")
    assert main(["nse-mask", str(junk), "--out", str(tmp_path / "a.png")]) == 2
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 10), np.uint8))
    assert main(["nse-mask", str(ip), "--roof", str(small), "--out", str(tmp_path / "b.png")]) == 2
    assert main(["nse-mask", str(ip), "--out", str(tmp_path / "c.jpg")]) == 2
    assert main(["nse-mask", str(tmp_path / "missing.png"), "--out", str(tmp_path / "d.png")]) == 2
    err = capsys.readouterr().err
    assert "not a readable image" in err and "roof mask is 10x10" in err
    assert not any((tmp_path / n).exists() for n in ("a.png", "b.png", "c.jpg", "d.png"))


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_stitch_nse_roof_layout_against_the_painted_truth(tmp_path):
    """Frames cut from a painted roof plane -> stitch -> nse -> roof_layout: occupancy and objects."""
    from tests.test_stitch import FRAME_PX, lawnmower, plane_from_frame, render_frame

    # the texture is 2 cm per pixel (44 x 32 m), the objects painted in the middle of the flown area
    tex, roof_tex, truth_tex, _ = painted_roof(shape=(1600, 2200), seed=4, offset_px=(600, 400))
    poses = lawnmower(lanes_north_m=(-8.0, -15.0, -22.0), east_m=(8.0, 36.0), step_m=2.0)
    rng = np.random.default_rng(0)
    frames, masks, fixes, yaws = [], [], [], []
    for e, n, y in poses:
        M = plane_from_frame(e, n, y)
        frames.append(render_frame(tex, M))
        masks.append(render_frame(roof_tex.astype(np.uint8)[..., None].repeat(3, 2) * 255, M)[..., 0] > 127)
        fixes.append((e + rng.normal(0, 0.3), n + rng.normal(0, 0.3)))
        yaws.append(y + rng.normal(0, 1.0))
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    poses_d = [{"east_m": e, "north_m": n, "up_m": 30.0, "yaw_deg": y, "gimbal_yaw_deg": y, "has_position": True}
               for (e, n), y in zip(fixes, yaws)]
    written = ds.write_frames([(f"f_{k:03d}.png", img) for k, img in enumerate(frames)], poses=poses_d)
    with ds.writing_masks("roof_mask") as mw:
        for f, m in zip(written, masks):
            mw.write(f, m)
    results = run_stages(ds, ["roof_layout"])
    for name in ("stitch", "nse", "roof_layout"):
        assert results["stages"][name]["status"] == "ok", results["stages"][name].get("error")
    figures = {k: v["value"] for k, v in results["stages"]["roof_layout"]["figures"].items()}
    assert set(figures) == {"occupancy_pct", "occupancy_uncertainty_pct", "roof_area_m2", "nse_area_m2", "objects",
                            "frames_used", "mosaic_rmse_px", "anchored"}
    assert 0 < figures["occupancy_uncertainty_pct"] < 0.5 * figures["occupancy_pct"]
    # the truth on the plane, seen by the frames (the texture's covered part)
    covered = np.zeros(tex.shape[:2], bool)
    for M in (plane_from_frame(e, n, y) for e, n, y in poses):
        inv = np.vstack([M / 0.02, [0, 0, 1]])[:2]
        corner = np.array([[0, 0], [FRAME_PX[0], 0], [FRAME_PX[0], FRAME_PX[1]], [0, FRAME_PX[1]]], float)
        cv2.fillPoly(covered.view(np.uint8), [np.round(corner @ inv[:, :2].T + inv[:, 2]).astype(np.int32)], 1)
    roof_true = roof_tex & covered
    true_pct = 100 * (truth_tex & roof_true).sum() / roof_true.sum()
    assert figures["occupancy_pct"] == pytest.approx(true_pct, abs=1.0)
    assert figures["roof_area_m2"] == pytest.approx(roof_true.sum() * 0.02 ** 2, rel=0.04)
    assert figures["objects"] == 3 and figures["anchored"] == "yes"
    layout = ds.read_json("roof_layout.json")
    centres = [o["centre_enu"] for o in layout["objects"]]
    # the tank is painted at texture pixel (820, 620): east 16.4 m, north -12.4 m, 2.2 m across
    tank = min(layout["objects"], key=lambda o: math.hypot(o["centre_enu"][0] - 16.4, o["centre_enu"][1] + 12.4))
    assert math.hypot(tank["centre_enu"][0] - 16.4, tank["centre_enu"][1] + 12.4) < 0.15
    assert tank["area_m2"] == pytest.approx(math.pi * 1.1 ** 2, rel=0.1)
    assert ds.has("figures/roof_layout_overlay.jpg") and ds.has("stitch/nse_mask.png") and len(centres) == 3


# ---------------------------------------------------------------------------------------------
# the synthetic world: rooftop objects on any user site, so occupancy has a truth everywhere


def _user_site(rotation_deg=25.0):
    from simlogs.gen_sites import pair_site_geojson

    return pair_site_geojson(3.0, rotation_deg, size_a_m=(24.0, 20.0))


def test_world_puts_objects_on_user_flat_roofs_deterministically():
    from shapely.geometry import Polygon

    from simlogs.world import world_from_geojson, world_truth

    site = _user_site()
    a = world_from_geojson(site, seed=4, nse="default", vegetation="none")
    b = world_from_geojson(site, seed=4, nse="default", vegetation="none")
    c = world_from_geojson(site, seed=5, nse="default", vegetation="none")
    assert [o.footprint_enu.wkt for o in a.nse] == [o.footprint_enu.wkt for o in b.nse]
    assert [o.footprint_enu.wkt for o in a.nse] != [o.footprint_enu.wkt for o in c.nse]
    truth = world_truth(a)
    for name, bt in truth["buildings"].items():
        fp = Polygon(bt["footprint_enu"])
        assert 1 <= len(bt["nse"]) <= 8
        for o in bt["nse"]:
            poly = Polygon(o["footprint_enu"])
            assert fp.buffer(-0.7).contains(poly) and o["kind"] in ("water_tank", "ac_unit", "solar_panel", "vent")
        covered = sum(o["area_m2"] for o in bt["nse"])  # they do not overlap
        assert bt["nse_occupancy_pct"] == pytest.approx(100 * covered / bt["roof_area_m2"], rel=1e-3)
    assert not world_from_geojson(site, seed=4, nse="none", vegetation="none").nse
    assert not world_from_geojson(site, seed=4, vegetation="none").nse  # build_world's own default: the file's only


def test_world_nse_file_and_the_demo_keeps_its_own(tmp_path):
    from simlogs.demo_site import demo_site_geojson
    from simlogs.world import load_nse_file, world_from_geojson

    path = tmp_path / "nse.json"
    path.write_text(json.dumps({"P": [{"kind": "box", "center_m": [0, 0], "size_m": [2, 1, 1]}]}))
    w = world_from_geojson(_user_site(), nse=load_nse_file(path), vegetation="none")
    assert [(o.building, o.kind) for o in w.nse] == [("P", "box")]
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    with pytest.raises(UserError, match="NSE file"):
        load_nse_file(bad)
    demo = world_from_geojson(demo_site_geojson(), nse="default", vegetation="none")
    assert len(demo.nse) == 9  # the demo's own objects, none generated


@pytest.mark.slow
@pytest.mark.flight
def test_occupancy_of_a_rendered_user_site_roof_flight(tmp_path):
    """sim flight (a user site turned 25 degrees, generated rooftop objects) -> ingest -> roof_layout:
    occupancy within 2 points of truth.json."""
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from tests.conftest import write_geojson
    from uvrsab_gcs.ingest import capture_from_options, ingest_video

    site = write_geojson(tmp_path / "site.geojson", _user_site())
    # half a frame per second (94 frames, every other one of the same flight, still enough overlap for the
    # stitch): occupancy 4.66 % against 4.49 % at 1 frame/s (truth 3.96 %), in half the CPU time
    settings = FlightSettings(fps=0.5, width_px=640, height_px=360, seed=3, nse="default", vegetation="none")
    out = tmp_path / "flight"
    synthetic_flight(site, "roof", ["P"], out, settings)
    truth = json.loads((out / "truth.json").read_text())["buildings"]["P"]
    ds_path = tmp_path / "ds"
    ingest_video(out / "video.mp4", out / "flight.tlog", ds_path, capture_from_options(mission=out / "mission.json"),
                 fps_hz=0.5, camera="sim_720p")
    # the roof measured, not the map; the classical roof segmenter on 320 px frames (its edges refined at the
    # full 640 px): at 1 frame/s, 187 frames in a third of the time at 640, and the same occupancy (4.49 %
    # against 4.50 % at 640, truth 3.96 %)
    results = run_stages(FlightDataset(ds_path), ["roof_mask", "roof_layout"], {"roof_mask": {"work_px": 320}})
    entry = results["stages"]["roof_layout"]
    assert entry["status"] == "ok", entry.get("error")
    occ = entry["figures"]["occupancy_pct"]["value"]
    assert occ == pytest.approx(truth["nse_occupancy_pct"], abs=2.0), (occ, truth["nse_occupancy_pct"])


def test_height_above_the_roof_plane_from_sfm_points():
    """A grey box on a grey roof fails the colour test; SfM points standing on it mark it."""
    from plugins.nse import height_map_from_points
    from uvrsab_gcs.point_cloud import ply_points, read_ply_vertices

    img = concrete((300, 400), seed=8)
    roof = np.ones((300, 400), bool)
    # the canvas: 2 cm pixels, pixel (0, 0) at east 0, north 0 (north decreases downwards)
    A = [[0.02, 0.0, 0.0], [0.0, -0.02, 0.0]]
    rng = np.random.default_rng(1)
    e = rng.uniform(0, 8, 3000)
    n = -rng.uniform(0, 6, 3000)
    box = (e > 3) & (e < 4.2) & (n < -2) & (n > -3)  # a 1.2 x 1 m box, 1 m tall, roof at 10 m
    z = 10.0 + rng.normal(0, 0.03, 3000) + box * 1.0
    xyz = np.column_stack([e, n, z]).astype(np.float32)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(xyz)}\nproperty float x\n"
              "property float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
              "end_header\n").encode()
    rec = np.zeros(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    back = ply_points(read_ply_vertices(header + rec.tobytes()))
    assert np.allclose(back, xyz, atol=1e-5)
    height = height_map_from_points(back, roof, A, splat_m=0.1)
    stage = nse_stage()
    without = stage.detect(img, roof, m_per_px=0.02)
    with_h = stage.detect(img, roof, m_per_px=0.02, height_above_roof_m=height)
    truth = np.zeros_like(roof)
    truth[100:150, 150:210] = True  # rows: north -2..-3 m, columns: east 3..4.2 m
    assert without.sum() < 0.01 * roof.sum()
    assert iou(with_h, truth) > 0.7


def test_height_cue_two_roofs_at_their_own_heights_and_stray_points():
    """A pair of flat roofs at 12 m and 9 m (one mosaic, one roof mask of two parts) with a noisy
    sparse cloud and a few stray high points: no object but the one box standing on the high roof
    (the demo's A+B flight read the whole 12 m roof as 3 m above one shared plane)."""
    from plugins.nse import height_map_from_points

    h, w = 300, 700
    roof = np.zeros((h, w), bool)
    roof[20:280, 20:330] = True  # A, 12 m, east 0.4..6.6 m
    roof[20:280, 370:680] = True  # B, 9 m, east 7.4..13.6 m
    A = [[0.02, 0.0, 0.0], [0.0, -0.02, 0.0]]
    rng = np.random.default_rng(3)
    e = rng.uniform(0.5, 13.5, 4000)
    n = -rng.uniform(0.5, 5.5, 4000)
    on_a, on_b = e < 6.5, e > 7.5
    z = np.where(on_a, 12.0 + rng.normal(0, 0.12, 4000), 9.0 + rng.normal(0, 0.04, 4000))
    box = on_a & (e > 2) & (e < 3) & (n < -2) & (n > -3)  # 1 x 1 m, 1.2 m tall
    z = z + box * 1.2
    keep = on_a | on_b
    stray = np.array([[10.0, -1.5, 10.5], [5.0, -4.5, 13.2], [12.0, -4.0, 9.8]])  # single spikes
    xyz = np.vstack([np.column_stack([e, n, z])[keep], stray])
    height = height_map_from_points(xyz, roof, A, splat_m=0.1)
    stage = nse_stage()
    img = concrete((h, w), seed=2)
    found = stage.detect(img, roof, m_per_px=0.02, height_above_roof_m=height)
    truth = np.zeros_like(roof)
    truth[100:150, 100:150] = True
    assert iou(found, truth) > 0.6, iou(found, truth)
    near = cv2.dilate(truth.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0  # the splat's reach
    assert (found & ~near).sum() < 0.001 * roof.sum()


def _two_face_roof(tile_bgr, shape=(300, 500), seed=5, shaded_frac=0.4):
    """A pitched roof of two faces lit differently (the north face, ``shaded_frac`` of the roof, at
    55 % of the south one's light), a grid of solar modules (dark blue-grey frames, lighter cells)
    on the south face and a cast shadow on it; returns the image, the roof mask and the panel's truth."""
    rng = np.random.default_rng(seed)
    h, w = shape
    img = np.clip(np.array(tile_bgr, np.float32) + rng.normal(0, 6, (h, w, 1)), 0, 255)
    img[: int(shaded_frac * h)] *= 0.55
    panel = np.zeros(shape, bool)
    panel[170:260, 60:300] = True
    cells = np.full((90, 240, 3), (150, 120, 110), np.float32)  # bluish grey module cells
    cells[::15] = cells[:, ::20] = (90, 70, 65)  # module frames
    img[170:260, 60:300] = cells
    img[160:280, 340:420] *= 0.5  # a shadow of something off the roof
    return img.astype(np.uint8), np.ones(shape, bool), panel


@pytest.mark.parametrize("tile_bgr", [(60, 80, 150), (95, 100, 110)], ids=["red tiles", "grey concrete"])
def test_solar_modules_on_a_roof_of_two_faces(tile_bgr):
    """The roof's lit and shaded faces widen its colour spread: the modules are found by their
    colour (bluer than the roof and neutral, or neutral on a coloured roof), the shaded face and
    the shadow are not objects."""
    img, roof, panel = _two_face_roof(tile_bgr)
    found = nse_stage().detect(img, roof, m_per_px=0.05)
    assert iou(found, panel) > 0.8, iou(found, panel)
    assert (found & ~panel).sum() < 0.01 * roof.sum()


def test_the_lit_face_of_a_roof_mostly_in_shade_is_roof():
    """The shaded face is 60 % of the roof: its colour is the roof's median, and the lit face (the
    same tiles in full light) would read as an object; found as a face of its own (a colour cluster
    of the roof's hue, 15 % of the roof or more), it is judged against its own colour."""
    rng = np.random.default_rng(5)
    img = np.clip(np.array((60, 80, 150), np.float32) + rng.normal(0, 6, (300, 500, 1)), 0, 255)
    img[:180] *= 0.55
    img = img.astype(np.uint8)
    roof = np.ones((300, 500), bool)
    panel = np.zeros(roof.shape, bool)
    panel[200:280, 100:340] = True
    cells = np.full((80, 240, 3), (150, 120, 110), np.uint8)
    cells[::16] = cells[:, ::20] = (90, 70, 65)
    img[200:280, 100:340] = cells
    found = nse_stage().detect(img, roof, m_per_px=0.05)
    assert iou(found, panel) > 0.8, iou(found, panel)
    assert (found & ~panel).sum() < 0.01 * roof.sum(), (found & ~panel).sum() / roof.sum()


def test_an_array_found_module_by_module_is_one_array():
    """Solar modules 1 x 1.6 m with 0.2 m gaps of roof between them (at 0.1 m pixels the gaps read as
    roof): the array, gaps included, is one object; two boxes 1.5 m apart stay two."""
    roof = np.ones((300, 400), bool)
    img = concrete(roof.shape, 3)
    array = np.zeros(roof.shape, bool)
    array[40:40 + 3 * 18 - 2, 40:40 + 6 * 12 - 2] = True
    for r in range(3):
        for c in range(6):
            img[40 + 18 * r:40 + 18 * r + 16, 40 + 12 * c:40 + 12 * c + 10] = (120, 70, 50)  # blue modules
    boxes = np.zeros(roof.shape, bool)
    for x0 in (250, 275):  # 10 px boxes, 15 px (1.5 m) apart
        img[200:210, x0:x0 + 10] = (235, 235, 235)
        boxes[200:210, x0:x0 + 10] = True
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert iou(found & ~boxes, array) > 0.9, iou(found & ~boxes, array)
    n_boxes = cv2.connectedComponents((found & ~array).astype(np.uint8))[0] - 1
    assert n_boxes == 2 and iou(found & ~array, boxes) > 0.7


def _roof_with_a_tile_dormer(seed=2):
    """A grey roof at 0.1 m pixels with a dormer of red tiles (4 x 5 m, tile rows) and a brick
    chimney (1 x 1 m); returns the image, the roof mask, the dormer and the chimney."""
    rng = np.random.default_rng(seed)
    shape = (240, 320)
    img = np.clip(np.array((80, 82, 88), np.float32) + rng.normal(0, 5, shape + (1,)), 0, 255)
    dormer = np.zeros(shape, bool)
    dormer[60:100, 200:250] = True
    rows = 0.85 + 0.15 * ((np.mgrid[0:40, 0:50][0] % 4) > 0)
    img[dormer] = (np.array((60, 85, 165), np.float32) * rows[..., None]).reshape(-1, 3) + rng.normal(
        0, 5, (int(dormer.sum()), 1))
    chimney = np.zeros(shape, bool)
    chimney[150:160, 80:90] = True
    img[chimney] = (55, 75, 150)
    return img.clip(0, 255).astype(np.uint8), np.ones(shape, bool), dormer, chimney


def test_a_dormer_of_red_tiles_on_a_grey_roof_is_roof_a_brick_chimney_an_object():
    """A region of 4 m2 or more of tile colour is roof of another tile (RID 1246: a red-tiled
    dormer on a dark roof read as 13 points of NSE); a 1 m2 brick chimney stays an object."""
    img, roof, dormer, chimney = _roof_with_a_tile_dormer()
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert found[dormer].mean() < 0.05, found[dormer].mean()
    assert found[chimney].mean() > 0.8, found[chimney].mean()
    assert (found & ~chimney).sum() < 20


def test_a_solar_array_outline_spans_the_gaps_at_its_edge():
    """Modules with 0.3 m gaps of roof between them at 0.1 m pixels: the joined array's outline is
    scalloped where each gap meets the edge; the array is the polygon around its modules."""
    roof = np.ones((200, 260), bool)
    img = concrete(roof.shape, 1)
    array = np.zeros(roof.shape, bool)
    for r in range(3):
        for c in range(6):
            img[50 + 19 * r:50 + 19 * r + 16, 60 + 13 * c:60 + 13 * c + 10] = (125, 80, 60)  # blue modules
    array[50:50 + 3 * 19 - 3, 60:60 + 6 * 13 - 3] = True
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert (array & ~found).sum() < 0.015 * array.sum(), (array & ~found).sum() / array.sum()
    assert (found & ~array).sum() < 0.005 * array.sum()
    # a splat of SfM points next to the array's corner is an object, not a corner of the array's outline
    height = np.zeros(roof.shape, np.float32)
    height[88:100, 45:60] = 1.0
    found = nse_stage().detect(img, roof, m_per_px=0.1, height_above_roof_m=height)
    assert found[height > 0].mean() > 0.9 and (found & ~array & ~(height > 0)).sum() < 10


def _framed_array(frame_bgr, seed=3):
    """A dark grey roof at 0.1 m pixels with 3 x 6 blue modules in a 2 px frame a little lighter
    than the roof (2 to 4 of the roof's sigmas: the frame mixed with roof in its pixels); returns
    the image, the roof mask and the array with its frame."""
    rng = np.random.default_rng(seed)
    shape = (160, 220)
    img = np.clip(np.array((92, 95, 100), np.float32) + rng.normal(0, 4, shape + (1,)), 0, 255)
    array = np.zeros(shape, bool)
    array[40:40 + 4 + 3 * 17, 50:50 + 4 + 6 * 11] = True
    img[array] = frame_bgr
    for r in range(3):
        for c in range(6):
            img[42 + 17 * r:42 + 17 * r + 16, 52 + 11 * c:52 + 11 * c + 10] = (125, 80, 60)
    return img.astype(np.uint8), np.ones(shape, bool), array


def test_a_solar_array_takes_its_frame():
    """The frame around an array is neither panel-coloured nor a colour outlier (RID: the arrays'
    outer 1-3 pixels missed, 2-3.5 points of several roofs); the array grows into the pixels off
    the roof's colour along its edge, and not into the roof."""
    img, roof, array = _framed_array((101, 104, 109))
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert (array & ~found).sum() < 0.04 * array.sum(), (array & ~found).sum() / array.sum()
    assert (found & ~array).sum() < 0.005 * array.sum()
    without = detect_classical(img, roof, 0.1, ClassicalNseSettings(array_edge_m=None))
    assert (array & ~without).sum() > 0.12 * array.sum()  # the frame, missed without the growth


def _module_grid(cells, hidden=(), seed=6):
    """Blue modules (1 x 1.6 m, 0.1 m gaps) on concrete at 0.1 m pixels at grid ``cells`` (row,
    column); the ``hidden`` ones are in glare, roof-coloured. Returns the image and the roof mask."""
    roof = np.ones((200, 300), bool)
    img = concrete(roof.shape, seed)
    for r, c in cells:
        if (r, c) not in hidden:
            img[40 + 17 * r:40 + 17 * r + 16, 40 + 11 * c:40 + 11 * c + 10] = (125, 80, 60)
    return img, roof


def test_a_solar_array_that_nearly_fills_its_rectangle_is_the_rectangle():
    """Modules are laid in rows and columns: an array of 3 x 8 modules with two edge modules in
    glare (read as roof, notches in the found outline) is its rectangle; an L of modules (half
    its rectangle) stays an L."""
    img, roof = _module_grid([(r, c) for r in range(3) for c in range(8)], hidden={(0, 3), (2, 5)})
    rect = np.zeros(roof.shape, bool)
    rect[40:40 + 3 * 17 - 1, 40:40 + 8 * 11 - 1] = True
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert (rect & ~found).sum() < 0.01 * rect.sum(), (rect & ~found).sum() / rect.sum()
    assert (found & ~rect).sum() < 0.03 * rect.sum()
    without = detect_classical(img, roof, 0.1, ClassicalNseSettings(array_rect_fill=None))
    assert (rect & ~without).sum() > 0.05 * rect.sum()  # the glare modules' notches
    cells = [(r, c) for r in range(3) for c in range(8) if r == 2 or c < 2]
    img, roof = _module_grid(cells)
    ell = np.zeros(roof.shape, bool)
    for r, c in cells:
        ell[40 + 17 * r:40 + 17 * r + 17, 40 + 11 * c:40 + 11 * c + 11] = True
    found = nse_stage().detect(img, roof, m_per_px=0.1)
    assert iou(found, ell) > 0.85 and (found & ~ell).sum() < 0.08 * ell.sum(), (iou(found, ell), (found & ~ell).sum())


def test_rid_occupancy_against_the_masks(shared_data):
    """RID (13 real roofs, classes pv module, ladder, chimney, unknown inside the roof outline):
    the classical detector's mean occupancy error (2.94 points; 2.62 on images 1, 3, 5 ... by
    name, 3.31 on the others) is within the goal, 3 points, and well below an empty mask's (20.9
    points). What is left: ladders, chimneys and ridge strips (1-3 pixels wide, not colour
    outliers) missed; roof windows, glass dormers and shadows darker than the shadow range read
    as objects."""
    root = shared_data / "rid"
    errs, empty = [], []
    stage = nse_stage()
    for p in sorted((root / "images").glob("*.png")):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        outline = cv2.imread(str(root / "roof_outlines" / p.name), cv2.IMREAD_GRAYSCALE) == 0
        labels = cv2.imread(str(root / "superstructure_masks" / p.name), cv2.IMREAD_GRAYSCALE)
        truth = 100 * (np.isin(labels, (0, 3, 4, 7)) & outline).sum() / outline.sum()
        found = 100 * (stage.detect(img, outline, m_per_px=0.1) & outline).sum() / outline.sum()
        errs.append(abs(found - truth))
        empty.append(truth)
    assert len(errs) == 13
    assert np.mean(errs) < 3.0 and np.mean(errs) < 0.2 * np.mean(empty), (np.mean(errs), np.mean(empty))
    assert np.mean(errs[0::2]) < 2.7 and np.mean(errs[1::2]) < 3.4, (np.mean(errs[0::2]), np.mean(errs[1::2]))


def _u_mosaic(shape=(420, 448), seed=0):
    """A whole mosaic of a U-shaped building: grass, an asphalt apron, a concrete U roof whose
    courtyard (asphalt) holds the image centre, a black tank on the roof, no data along the top."""
    rng = np.random.default_rng(seed)
    h, w = shape
    img = np.clip(np.array((50, 130, 60), np.float32) + rng.normal(0, 8, (h, w, 1)), 0, 255).astype(np.uint8)
    apron = np.clip(np.array((105, 100, 98), np.float32) + rng.normal(0, 5, (h, w, 1)), 0, 255).astype(np.uint8)
    img[42:h - 42, 42:w - 42] = apron[42:h - 42, 42:w - 42]
    roof = np.zeros(shape, np.uint8)
    s = w / 640
    u = np.array([[120, 120], [260, 120], [260, 300], [380, 300], [380, 120], [520, 120], [520, 480], [120, 480]]) * s
    cv2.fillPoly(roof, [np.round(u).astype(np.int32)], 1)
    roof = roof > 0
    img[roof] = concrete(shape, seed)[roof]
    tank = np.zeros(shape, np.uint8)
    cv2.circle(tank, (int(150 * s), int(430 * s)), 14, 1, -1)
    img[tank > 0] = (30, 30, 32)
    img[:20] = 0
    return img, roof, tank > 0


def test_nse_mask_without_roof_on_a_u_mosaic_takes_the_roof_not_the_courtyard(tmp_path, capsys):
    """Without --roof the roof segmentation seeds at the image centre, which on a whole mosaic of a
    U-shaped building is the courtyard; the roof around it is taken instead."""
    img, roof, tank = _u_mosaic()
    ip, out = tmp_path / "u.png", tmp_path / "nse.png"
    cv2.imwrite(str(ip), img)
    assert main(["nse-mask", str(ip), "--out", str(out), "--m-per-px", "0.05", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert "courtyard" in summary["roof_source"]
    assert summary["roof_px"] == pytest.approx(roof.sum(), rel=0.05) and summary["objects"] == 1
    mask = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE) > 127
    assert iou(mask, tank) > 0.7


def test_height_cue_per_sfm_model():
    """One roof seen by two SfM models that the log placed 0.8 m apart in height: together, a fifth of the
    roof's points stand 0.8 m above its plane and read as objects everywhere; model by model the roof
    is flat and only the box stands on it."""
    from plugins.nse import height_map_by_model, height_map_from_points

    h, w = 300, 350
    roof = np.zeros((h, w), bool)
    roof[20:280, 20:330] = True
    A = [[0.02, 0.0, 0.0], [0.0, -0.02, 0.0]]
    rng = np.random.default_rng(4)
    e, n = rng.uniform(0.5, 6.5, 6000), -rng.uniform(0.5, 5.5, 6000)
    model = (rng.random(6000) < 0.2).astype(np.uint16)  # the second model sees a fifth of the roof
    box = (e > 2) & (e < 3) & (n < -2) & (n > -3)
    z = 12.0 + 0.8 * model + rng.normal(0, 0.03, 6000) + 1.2 * box
    xyz = np.column_stack([e, n, z])
    together = height_map_from_points(xyz, roof, A, splat_m=0.1)
    apart = height_map_by_model(xyz, model, roof, A)
    off_box = roof.copy()
    off_box[80:170, 80:170] = False  # the box and the 0.25 m splat around its points
    assert np.nanmax(apart[off_box]) < 0.1 <= np.nanmax(apart[100:150, 100:150]) - 1.0
    assert np.nanmean(together[off_box] > 0.1) > 0.05  # the second copy of the roof, read as objects
