"""The learned backend of roof_mask and nse (issue 28 items 1-2): the project's labelled renders
(simlogs.labels), the shipped U-Net (uvrsab_gcs/learned/roof_nse_unet.onnx) on held-out renders,
bad model files (a clear error, exit 2 from the CLI, no file), and the training command itself."""

from __future__ import annotations

import json

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from plugins.nse import NseStage
from plugins.roof_mask import RoofMaskStage
from plugins.roof_mask.train_learned import HELD_OUT_SEED0
from simlogs.labels import M_PER_PX_RANGE, NSE, OTHER, ROOF, labelled_sample
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.models import LEARNED_MODEL, LearnedSegmenter

shipped = pytest.mark.skipif(not LEARNED_MODEL.is_file(), reason="no shipped model (run plugins.roof_mask.train_learned)")


def test_labelled_samples_are_deterministic_and_randomised():
    a, b = labelled_sample(7, (160, 120)), labelled_sample(7, (160, 120))
    assert np.array_equal(a.image_bgr, b.image_bgr) and np.array_equal(a.labels, b.labels)
    assert a.image_bgr.shape == (120, 160, 3) and a.labels.shape == (120, 160)
    draws = [labelled_sample(k, (96, 96)) for k in range(24)]
    assert {d.oblique for d in draws} == {True, False}
    mpp = [d.m_per_px for d in draws]
    assert M_PER_PX_RANGE[0] <= min(mpp) and max(mpp) <= M_PER_PX_RANGE[1] and max(mpp) / min(mpp) > 3
    for d in draws:
        assert set(np.unique(d.labels)) <= {OTHER, ROOF, NSE}
        assert not (d.main_roof & (d.labels == OTHER)).any()  # the main roof is roof or its objects
    assert sum((d.labels == NSE).any() for d in draws) >= 8  # objects on many of them


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


@shipped
def test_the_shipped_model_is_small_and_finds_held_out_roofs_and_objects():
    assert LEARNED_MODEL.stat().st_size <= 10 * 2 ** 20
    info = json.loads(LEARNED_MODEL.with_suffix(".json").read_text())
    assert info["sample_seeds"][1] < HELD_OUT_SEED0 and "no RID" in info["training_data"]
    roof_stage, nse_stage = RoofMaskStage(), NseStage()
    ious, tp, fp, fn = [], 0, 0, 0
    for k in range(6):  # held-out seeds: never drawn for training
        s = labelled_sample(HELD_OUT_SEED0 + k, (256, 256), oblique=False)
        if s.main_roof.sum() < 500:
            continue
        mask = roof_stage.roof_mask_image(s.image_bgr, {"backend": "learned", "use_site": False})
        ious.append(_iou(mask, s.main_roof))
        roof = s.labels != OTHER
        found = nse_stage.detect(s.image_bgr, roof, {"backend": "learned"}, m_per_px=s.m_per_px)
        truth = s.labels == NSE
        tp, fp, fn = tp + (found & truth).sum(), fp + (found & ~truth).sum(), fn + (~found & truth).sum()
    # measured with the shipped model: roof IoU 0.52 on these six (0.516 over the bench's 40 held-out seeds,
    # classical 0.395), NSE F1 0.76 (0.712 pooled over the 40); the floors sit below them (a retrained model must not do worse)
    assert len(ious) >= 3 and np.mean(ious) > 0.45, ious
    assert 2 * tp / max(1, 2 * tp + fp + fn) > 0.6, (tp, fp, fn)


def _graph_model(path, in_shape, out_shape, op="Identity", **attrs):
    node = helper.make_node(op, ["image"], ["out"], **attrs)
    graph = helper.make_graph([node], "g", [helper.make_tensor_value_info("image", TensorProto.FLOAT, in_shape)],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, out_shape)])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_a_model_that_is_not_the_kind_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model")
    with pytest.raises(UserError, match="not a loadable ONNX model") as err:
        LearnedSegmenter(junk)
    assert str(junk) in str(err.value)
    grey = _graph_model(tmp_path / "grey.onnx", [1, 1, "h", "w"], [1, 1, "h", "w"])
    with pytest.raises(UserError, match=r"expected a float RGB input \(1, 3, H, W\)"):
        LearnedSegmenter(grey)
    one = _graph_model(tmp_path / "one.onnx", [1, 3, "h", "w"], [1, 1, "h", "w"], "ReduceMean", axes=[1], keepdims=1)
    with pytest.raises(UserError, match=r"expected one output \(1, 3, H, W\) over other, roof, nse"):
        LearnedSegmenter(one)
    with pytest.raises(UserError, match="expected one output"):
        NseStage().detect(np.zeros((32, 32, 3), np.uint8), None, {"backend": f"learned:{one}"})


def test_the_cli_exits_2_on_a_bad_model_and_writes_nothing(tmp_path, capsys):
    img = labelled_sample(3, (128, 128)).image_bgr
    ip = tmp_path / "roof.png"
    cv2.imwrite(str(ip), img)
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model")
    assert main(["roof-mask", str(ip), "--out", str(tmp_path / "a.png"), "--backend", f"learned:{junk}"]) == 2
    assert main(["nse-mask", str(ip), "--out", str(tmp_path / "b.png"), "--backend", f"learned:{junk}"]) == 2
    err = capsys.readouterr().err
    assert err.count("not a loadable ONNX model") == 2 and "junk.onnx" in err
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "b.png").exists()


@shipped
def test_the_cli_runs_the_learned_backend(tmp_path, capsys):
    s = labelled_sample(HELD_OUT_SEED0 + 1, (256, 256), oblique=False)
    ip = tmp_path / "roof.png"
    cv2.imwrite(str(ip), s.image_bgr)
    assert main(["roof-mask", str(ip), "--out", str(tmp_path / "r.png"), "--backend", "learned", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["roof_fraction"] > 0
    mask = cv2.imread(str(tmp_path / "r.png"), cv2.IMREAD_GRAYSCALE)
    assert mask.shape == (256, 256) and set(np.unique(mask)) <= {0, 255}


@pytest.mark.slow
def test_the_training_command_builds_a_model_the_backend_loads(tmp_path):
    pytest.importorskip("torch", reason="the train extra (torch) is not installed")
    from plugins.roof_mask.train_learned import main as train_main

    out = tmp_path / "m.onnx"
    assert train_main(["--samples", "4", "--steps", "2", "--size-px", "64", "--crop-px", "32", "--batch", "2",
                       "--out", str(out)]) == 0
    p = LearnedSegmenter(out).probabilities(np.zeros((50, 70, 3), np.uint8))
    assert p.shape == (3, 50, 70) and np.allclose(p.sum(0), 1.0, atol=1e-4)
    assert json.loads(out.with_suffix(".json").read_text())["steps"] == 2


@shipped
def test_the_nse_stage_runs_learned_and_says_so(tmp_path):
    from tests.test_nse_objects import _dataset_with_mosaic
    from uvrsab_gcs.artefacts import NseObjects
    from uvrsab_gcs.stages import run_stages

    ds = _dataset_with_mosaic(tmp_path)
    res = run_stages(ds, ["nse"], stages={"nse": NseStage()}, settings={"nse": {"backend": "learned"}})["stages"]["nse"]
    assert res["status"] == "ok", res.get("error")
    assert res["figures"]["backend"]["value"] == "learned" and NseObjects.load(ds).backend == "learned"
    assert res["settings"]["backend"] == "learned"
