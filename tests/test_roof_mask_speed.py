"""The classical roof segmenter's cost: GrabCut's iterations and box, test-time augmentation on
threads (the same answer), and the RID IoU it keeps (timings live in benchmarks/bench_roof_area.py)."""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest

from test_roof_mask import _iou, synthetic_roof


@pytest.fixture(scope="module")
def stage():
    from uvrsab_gcs.segmentation import roof_segmenter

    return roof_segmenter()


@pytest.fixture
def grabcut_calls(monkeypatch):
    """cv2.grabCut recorded: (image shape, iterations) per call, then run as it is."""
    calls = []
    real = cv2.grabCut

    def recorder(img, mask, rect, bgd, fgd, iterations, mode):
        calls.append((img.shape[:2], iterations))
        return real(img, mask, rect, bgd, fgd, iterations, mode)

    monkeypatch.setattr(cv2, "grabCut", recorder)
    return calls


def test_centre_passes_run_the_centre_iterations(stage, grabcut_calls):
    img, truth = synthetic_roof()
    mask = stage.roof_mask_image(img)
    assert [it for _, it in grabcut_calls] == [3, 3]  # the coarse pass and the second pass, 3 each
    assert _iou(mask, truth) > 0.92
    grabcut_calls.clear()
    stage.roof_mask_image(img, {"centre_iterations": 2})
    assert [it for _, it in grabcut_calls] == [2, 2]
    grabcut_calls.clear()
    stage.roof_mask_image(img, prior=truth)  # with a site: grabcut_iterations
    assert [it for _, it in grabcut_calls] == [4]


def test_grabcut_box_is_the_band_plus_a_border(grabcut_calls):
    from plugins.roof_mask.classical import grabcut_probability

    img = np.random.default_rng(0).integers(0, 255, (400, 400, 3), dtype=np.uint8)
    prior = np.zeros((400, 400), bool)
    prior[150:250, 150:250] = True  # 100 px
    grabcut_probability(img, prior, margin_px=10.0)  # as with a site prior: a border of twice the band
    grabcut_probability(img, prior, margin_px=10.0, border_px=14)  # as in the second pass without a site
    # the undecided zone reaches 10 px out, the certain background around it 24 or 14 px more
    assert [shape for shape, _ in grabcut_calls] == [(100 + 2 * 10 + 2 * 24,) * 2, (100 + 2 * 10 + 2 * 14,) * 2]


def test_second_centre_pass_box_is_its_band_plus_one_band(stage, grabcut_calls):
    img, truth = synthetic_roof()
    stage.roof_mask_image(img)
    (_, _), (shape, _) = grabcut_calls
    # the first pass finds the roof, 130 x 100 px, perhaps with the 8 px facade strip beside it: the
    # band is 0.15 of its size; a border of twice the band would make the box 2 m wider (~250 px)
    m = 0.15 * np.sqrt(138 * 100)
    assert max(shape) < 138 + 2 * m + 2 * (m + 4) + 6


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_tta_on_two_threads_gives_the_same_probability(stage):
    img, truth = synthetic_roof()
    one = stage.segment_image(img, {"tta": True, "tta_threads": 1})
    two = stage.segment_image(img, {"tta": True, "tta_threads": 2})
    assert np.array_equal(one, two)
    assert _iou(one >= 0.5, truth) > 0.9


def test_tta_average_threads_keep_the_views_order():
    from plugins.roof_mask.backends import tta_average

    img = np.random.default_rng(1).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    fn = lambda im, pr: im[..., 1].astype(np.float32) / 255  # noqa: E731 (equivariant)
    assert np.allclose(tta_average(fn, img, threads=2), img[..., 1] / 255, atol=1e-6)


@pytest.mark.slow
def test_rid_mean_iou_without_a_site(stage, shared_data):
    """RID (roof outlines as truth, the roof at the image centre), classical without a site: all
    13 images 0.837 (0.818 with 5 and 4 GrabCut iterations, a 256 px seed and twice the border),
    tuning half (odd indices) 0.809 (0.772), held-out half 0.862 (0.856); image 1246 (a roof of
    several materials) 0.564 (0.437)."""
    from plugins.roof_mask.classical import component_at

    files = sorted(glob.glob(str(shared_data / "rid" / "images" / "*.png")))
    if len(files) != 13:
        pytest.skip(f"expected the 13 RID images, found {len(files)}")
    ious = {}
    for f in files:
        img = cv2.imread(f, cv2.IMREAD_COLOR)
        truth = component_at(cv2.imread(f.replace("images", "roof_outlines"), cv2.IMREAD_GRAYSCALE) == 0)
        cv2.setRNGSeed(0)
        ious[f.rsplit("/", 1)[-1]] = _iou(stage.roof_mask_image(img), truth)
    v = list(ious.values())
    assert np.mean(v) > 0.83
    assert np.mean(v[1::2]) > 0.80 and np.mean(v[0::2]) > 0.856
    assert ious["1246.png"] > 0.5
