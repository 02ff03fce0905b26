"""The vegetation stage: ExGR masks and the ONNX backend on a tiny graph built here."""

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from plugins.vegetation import exgr_mask
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.models import OnnxMaskModel
from uvrsab_gcs.stages import discover_stages, run_stages


def scene(seed=0, size=(240, 320)):
    """Brick-red, grey and sky-blue background with green blobs of several shades; returns image and truth."""
    rng = np.random.default_rng(seed)
    h, w = size
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 3] = (200, 170, 120)  # sky-ish blue (BGR)
    img[h // 3: 2 * h // 3] = (60, 80, 160)  # brick
    img[2 * h // 3:] = (110, 110, 110)  # asphalt
    truth = np.zeros((h, w), bool)
    for _ in range(6):
        cx, cy, r = rng.integers(30, w - 30), rng.integers(30, h - 30), rng.integers(12, 30)
        g = rng.integers(90, 200)
        cv2.circle(img, (int(cx), int(cy)), int(r), (int(g * 0.35), int(g), int(g * 0.45)), -1)
        cv2.circle(truth.view(np.uint8), (int(cx), int(cy)), int(r), 1, -1)
    noise = rng.normal(0, 6, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8), truth


def iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def test_exgr_finds_green_blobs():
    img, truth = scene()
    mask = exgr_mask(img)
    assert iou(mask, truth) > 0.95


def tiny_green_minus_red_model(path):
    """A 1x1 convolution computing g - r from RGB in 0..1: a stand-in for an exported segmenter."""
    w = helper.make_tensor("w", TensorProto.FLOAT, [1, 3, 1, 1], [-1.0, 1.0, 0.0])
    node = helper.make_node("Conv", ["image", "w"], ["score"])
    graph = helper.make_graph([node], "g_minus_r",
                              [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 64, 64])],
                              [helper.make_tensor_value_info("score", TensorProto.FLOAT, [1, 1, 64, 64])], [w])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_onnx_backend_runs_a_tiny_graph(tmp_path):
    model = OnnxMaskModel(str(tiny_green_minus_red_model(tmp_path / "m.onnx")), threshold=0.2)
    assert model.input_size_px == (64, 64)
    img = np.zeros((128, 96, 3), np.uint8)
    img[:, :48] = (0, 200, 20)  # green left half (BGR)
    img[:, 48:] = (0, 20, 200)  # red right half
    mask = model.predict_mask(img)
    assert mask.shape == (128, 96)
    assert mask[:, :44].all() and not mask[:, 52:].any()


def test_onnx_backend_bad_files(tmp_path):
    with pytest.raises(UserError, match="not found"):
        OnnxMaskModel(str(tmp_path / "none.onnx"))
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(UserError, match="not a loadable ONNX model"):
        OnnxMaskModel(str(bad))


def test_vegetation_stage_through_the_runner(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "in-between"})
    scenes = [scene(seed=i) for i in range(3)]
    truths = [t for _, t in scenes]
    ds.write_frames([(f"frame_{i:06d}.png", img) for i, (img, _) in enumerate(scenes)])
    stages, _ = discover_stages()
    assert "vegetation" in stages  # registered through pyproject's entry point
    res = run_stages(ds, ["vegetation"], stages=stages)["stages"]["vegetation"]
    assert res["status"] == "ok", res.get("error")
    masks = sorted(ds.path("masks/vegetation").iterdir())
    assert [m.name for m in masks] == ["frame_000000.png", "frame_000001.png", "frame_000002.png"]
    for m, t in zip(masks, truths):
        assert iou(cv2.imread(str(m), cv2.IMREAD_GRAYSCALE) > 0, t) > 0.95
    assert res["pictures"] == ["figures/vegetation_overlay.jpg"]
    shape = ds.read_image("figures/vegetation_overlay.jpg").shape[:2]
    assert shape[1] == 640 and 240 < shape[0] < 300  # frame and overlay side by side, a legend strip below
    expected = 100 * np.mean([t.mean() for t in truths])
    assert res["figures"]["vegetation_fraction_mean"]["value"] == pytest.approx(expected, abs=1.0)


@pytest.mark.slow
@pytest.mark.flight
def test_exgr_against_rendered_tree_labels(tmp_path):
    """On a rendered in-between flight (trees in the gap), the mask against the renderer's labels."""
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from simlogs.world import LABELS

    out = tmp_path / "flight"
    synthetic_flight(None, "in-between", ["A", "B"], out,
                     FlightSettings(fps=4, width_px=320, height_px=180, write_labels=True))
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    tp = fn = fp_built = 0
    k = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        if k % 4 == 0:
            lab = cv2.imread(str(out / "frames_truth" / "labels" / f"{k:05d}.png"), cv2.IMREAD_UNCHANGED)
            tree = lab == LABELS["vegetation"]
            built = np.isin(lab, [LABELS["facade"], LABELS["roof"], LABELS["nse"]])
            m = exgr_mask(img)
            tp += int((m & tree).sum())
            fn += int((tree & ~m).sum())
            fp_built += int((m & built).sum())
        k += 1
    assert tp + fn > 20000  # the clip does see the trees in the gap
    # grass on the ground is vegetation too but labelled ground: it is left out of the score
    assert tp / (tp + fn) > 0.85
    assert tp / (tp + fn + fp_built) > 0.8
