"""Roof segmentation: the classical backend with and without a prior, the ONNX backend on tiny
graphs built here, test-time augmentation, the interface the host uses, and the CLI."""

from __future__ import annotations

import json
import subprocess

import cv2
import numpy as np
import pytest

from uvrsab_gcs.errors import UserError


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def synthetic_roof(w=320, h=240, rect=(100, 70, 230, 170), seed=0):
    """A textured grey roof on textured ground with a darker band (a facade) on one side."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (70, 110, 95)  # ground: dull green-grey
    img = np.clip(img + rng.normal(0, 8, img.shape), 0, 255).astype(np.uint8)
    x0, y0, x1, y1 = rect
    img[y0:y1, x1:x1 + 8] = (40, 60, 120)  # a facade strip
    roof = np.clip(np.full((y1 - y0, x1 - x0, 3), 175.0) + rng.normal(0, 6, (y1 - y0, x1 - x0, 3)), 0, 255)
    img[y0:y1, x0:x1] = roof.astype(np.uint8)
    cv2.rectangle(img, (x0 + 30, y0 + 20), (x0 + 45, y0 + 35), (90, 90, 90), -1)  # a rooftop object
    truth = np.zeros((h, w), bool)
    truth[y0:y1, x0:x1] = True
    return img, truth


@pytest.fixture(scope="module")
def stage():
    from uvrsab_gcs.segmentation import roof_segmenter

    return roof_segmenter()


def test_interface_found_through_entry_points(stage):
    from uvrsab_gcs.segmentation import RoofSegmenter

    assert isinstance(stage, RoofSegmenter) and stage.name == "roof_mask"


def test_classical_centre_roof_without_site(stage):
    img, truth = synthetic_roof()
    prob = stage.segment_image(img)
    assert prob.dtype == np.float32 and prob.shape == truth.shape and 0 <= prob.min() and prob.max() <= 1
    mask = stage.roof_mask_image(img)
    # the rooftop object is a filled hole; without a site the 8 px facade strip beside the roof
    # (a colour found nowhere outside the search window) may be taken: IoU 0.94 here, not 1
    assert _iou(mask, truth) > 0.92
    assert mask[75:165, 105:225].all()


def test_centre_seed_stops_before_a_widening_that_leaks_into_paving():
    """A small roof and, next to it, a large paving of nearly its colour (14 Lab levels lighter):
    the flood fill's tolerance is widened while the roof is under the target share of the image;
    the widening that takes in the paving grows the seed sevenfold at once, and the seed before
    it, the roof alone, is kept."""
    from plugins.roof_mask.classical import centre_seed

    rng = np.random.default_rng(0)
    img = np.full((256, 256, 3), 40, np.uint8)
    img[108:148, 108:148] = (90, 100, 120)  # the roof: 2.4 % of the image
    img[108:148, 148:250] = (102, 113, 133)  # paving beside it
    img[148:230, 108:250] = (102, 113, 133)
    img = np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8)
    roof = np.zeros((256, 256), bool)
    roof[108:148, 108:148] = True
    seed = centre_seed(img, np.zeros((256, 256), bool))
    assert (seed & roof).sum() > 0.8 * roof.sum()
    assert (seed & ~roof).sum() < 0.2 * roof.sum()  # a pixel or two along its edge (smoothing, closing)
    leaked = centre_seed(img, np.zeros((256, 256), bool), max_jump=0.0)  # without the rule
    assert (leaked & ~roof).sum() > 2 * roof.sum()


def test_a_frame_that_is_all_roof_gives_a_whole_frame_mask(stage):
    """A low flight over a large roof (the demo's U building C at 15 m): the footprint covers the
    whole frame. The edge refinement once failed there ("zero-size array to reduction operation
    minimum": a mask without an outline has no edge band); it is a mask, with TTA too."""
    rng = np.random.default_rng(3)
    img = np.clip(np.full((180, 320, 3), 150.0) + rng.normal(0, 6, (180, 320, 3)), 0, 255).astype(np.uint8)
    prior = np.ones((180, 320), bool)
    for settings in ({}, {"tta": True}):
        prob = stage.segment_image(img, settings, prior)
        assert stage.mask_from_probability(prob, settings, prior).all()


def test_classical_prior_seeds_and_bounds(stage):
    """A prior shifted by 6 px and grown by 4 % gives the same roof as an exact one: the image decides."""
    img, truth = synthetic_roof()
    exact = stage.roof_mask_image(img, prior=truth)
    rough = np.zeros_like(truth)
    rough[68:174, 104:240] = True
    moved = stage.roof_mask_image(img, prior=rough)
    assert _iou(exact, truth) > 0.97 and _iou(moved, truth) > 0.97
    assert abs(int(exact.sum()) - int(moved.sum())) < 0.01 * truth.sum()


def test_classical_tta_with_a_prior(stage):
    """Eight views of the image and of the prior, each segmented and turned back, then the vote."""
    img, truth = synthetic_roof()
    rough = np.zeros_like(truth)
    rough[68:174, 104:240] = True
    mask = stage.roof_mask_image(img, {"tta": True}, prior=rough)
    assert _iou(mask, truth) > 0.97


def test_other_building_excluded(stage):
    """A neighbour of the same colour is kept out when its (eroded) footprint is given as background."""
    img, truth = synthetic_roof(w=400)
    img[70:170, 246:330] = img[70:170, 100:184]  # a second roof right of the facade strip
    other = np.zeros_like(truth)
    other[85:155, 262:315] = True
    mask = stage.roof_mask_image(img, prior=truth, exclude=other)
    assert _iou(mask, truth) > 0.95


def test_tta_is_the_mean_of_eight_views():
    from plugins.roof_mask.backends import tta_average

    img = np.random.default_rng(1).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    views = []

    def fn(im, pr):
        views.append(im.shape)
        return im[..., 0].astype(np.float32) / 255  # equivariant: TTA must give it back unchanged

    out = tta_average(fn, img)
    assert len(views) == 8 and {(30, 40, 3), (40, 30, 3)} == set(views)
    assert np.allclose(out, img[..., 0] / 255, atol=1e-6)


# -- ONNX ---------------------------------------------------------------------------------------


def _onnx_model(path, kind="logits", inputs=1, channels_in=3, out_rank=4):
    """A tiny roof model: the mean of the channels (0..1 after normalisation with mean 0, std 1),
    minus 0.5, times 20 (logits), so bright pixels are roof."""
    import onnx
    from onnx import TensorProto, helper

    ins = [helper.make_tensor_value_info(f"x{i}", TensorProto.FLOAT, [1, channels_in, None, None]) for i in range(inputs)]
    nodes = [helper.make_node("ReduceMean", ["x0"], ["m"], keepdims=1, axes=[1]),
             helper.make_node("Sub", ["m", "half"], ["c"]), helper.make_node("Mul", ["c", "gain"], ["logit"])]
    inits = [helper.make_tensor("half", TensorProto.FLOAT, [], [0.5]), helper.make_tensor("gain", TensorProto.FLOAT, [], [20.0])]
    out = "logit"
    if kind == "softmax2":  # two channels: background = -logit, roof = logit
        nodes += [helper.make_node("Neg", ["logit"], ["neg"]), helper.make_node("Concat", ["neg", "logit"], ["two"], axis=1)]
        out = "two"
    if out_rank == 2:
        nodes += [helper.make_node("Flatten", [out], ["flat"], axis=1)]
        out = "flat"
    outs = [helper.make_tensor_value_info(out, TensorProto.FLOAT, None)]
    graph = helper.make_graph(nodes, "tiny_roof", ins, outs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize("kind,extra", [("logits", {}), ("softmax2", {"onnx_output": "softmax"}),
                                        ("logits", {"tta": True, "onnx_input_size_px": (160, 120)})])
def test_onnx_backend(stage, tmp_path, kind, extra):
    img, truth = synthetic_roof()
    model = _onnx_model(tmp_path / "m.onnx", kind)
    s = {"backend": f"onnx:{model}", "onnx_mean": (0.0, 0.0, 0.0), "onnx_std": (1.0, 1.0, 1.0), "clahe": False, **extra}
    prob = stage.segment_image(img, s)
    assert prob.shape == truth.shape
    mask = stage.roof_mask_image(img, s)
    assert _iou(mask, truth) > 0.9


@pytest.mark.parametrize("kwargs,message", [({"inputs": 2}, "one 4-D image input"),
                                            ({"channels_in": 1}, "3-channel"),
                                            ({"out_rank": 2}, "expected (1, C, H, W)")])
def test_onnx_bad_models(stage, tmp_path, kwargs, message):
    img, _ = synthetic_roof()
    model = _onnx_model(tmp_path / "bad.onnx", **kwargs)
    with pytest.raises(UserError, match=message.replace("(", r"\(").replace(")", r"\)")):
        stage.segment_image(img, {"backend": f"onnx:{model}"})


def test_onnx_not_a_model(stage, tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(UserError, match="not a loadable ONNX model"):
        stage.segment_image(synthetic_roof()[0], {"backend": f"onnx:{junk}"})
    with pytest.raises(UserError, match="backend: must be one of classical, learned, learned:PATH, onnx:PATH"):
        stage.segment_image(synthetic_roof()[0], {"backend": "lednet"})


# -- CLI ----------------------------------------------------------------------------------------


def _cli(capsys, *args):
    from uvrsab_gcs.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def test_cli_roof_mask(tmp_path, capsys):
    img, truth = synthetic_roof()
    src = tmp_path / "roof.png"
    cv2.imwrite(str(src), img)
    out = tmp_path / "mask.png"
    res = _cli(capsys, "roof-mask", src, "--out", out, "--distance-m", "30", "--camera", "sim_720p", "--json")
    assert res.returncode == 0, res.stderr
    mask = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and mask.shape == truth.shape and set(np.unique(mask)) <= {0, 255}
    assert _iou(mask > 0, truth) > 0.92
    summary = json.loads(res.stdout)
    f_px = 4.49 / 6.17 * 320
    assert summary["area_m2"] == pytest.approx((mask > 0).sum() * (30 / f_px) ** 2, rel=1e-3)


def test_cli_roof_mask_bad_input(tmp_path, capsys):
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    junk = tmp_path / "m.onnx"
    junk.write_bytes(b"\x00" * 10)
    img = tmp_path / "roof.png"
    cv2.imwrite(str(img), synthetic_roof()[0])
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.zeros((64, 64, 3), np.uint8))
    for args in [(text, "--out", tmp_path / "a.png"), (tmp_path / "missing.png", "--out", tmp_path / "a.png"),
                 (img, "--out", tmp_path / "a.png", "--backend", f"onnx:{junk}"),
                 (img, "--out", tmp_path / "a.png", "--backend", "onnx:"),
                 (blank, "--out", tmp_path / "a.png")]:
        res = _cli(capsys, "roof-mask", *args)
        assert res.returncode == 2, (args, res.stderr)
        assert "Traceback" not in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
        assert not (tmp_path / "a.png").exists()
