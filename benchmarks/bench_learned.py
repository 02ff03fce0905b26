"""The roof and NSE backends side by side (issue 28): classical against the shipped learned U-Net.

    nice -n 10 python benchmarks/bench_learned.py [--synthetic 40] [--rid ../shared/data/rid]

Splits: held-out synthetic roofs (``simlogs.labels`` seeds from ``train_learned.HELD_OUT_SEED0``;
the model trained on seeds 0 .. samples-1), and the 13 RID roofs in shared (real, 0.1 m/px): the
learned model never saw them (nothing from RID is trained on); the classical rules were designed
on them, so for classical they are the design fit. Per backend: roof IoU of the roof nearest the
image centre without a site (against the main building's roof / RID's outline), NSE occupancy
error in points inside the true roof (the detector given the true roof), NSE pixel F1 inside the
true roof (pooled over the split's pixels, and the mean of the images'), and the wall time of a
1280x720 frame (roof at ``work_px`` 640, NSE at 2 cm/px) against classical in the same run.

Measured 2026-12-23 (the shipped model: 1200 samples, 2500 steps, seed 0; 2 shared cores at load
20 to 26, so the times are relative only):

| split | backend | roof IoU | NSE occupancy error (pts, mean / max) | NSE F1 pooled / mean |
| --- | --- | --- | --- | --- |
| synthetic held-out, seeds 1000000-1000039 | classical | 0.395 | 5.22 / 28.1 (empty mask 4.97) | 0.604 / 0.500 |
| synthetic held-out, seeds 1000000-1000039 | learned | 0.516 | 1.72 / 13.4 | 0.712 / 0.556 |
| RID 13 in shared (classical: design fit; learned: never seen) | classical | 0.837 | 2.94 / 7.4 (empty 20.9) | 0.737 / 0.613 |
| RID 13 in shared | learned | 0.217 | 13.05 / 35.5 | 0.389 / 0.351 |

1280x720: roof 1.98 s classical, 0.66 s learned (TTA 4.19 s); NSE 2.80 s classical, 1.18 s
learned. The learned model does not carry over to real imagery (it takes RID's gardens, yards and
roads for roof): classical stays the default of both stages.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plugins.nse import NseStage  # noqa: E402
from plugins.roof_mask import RoofMaskStage  # noqa: E402
from plugins.roof_mask.train_learned import HELD_OUT_SEED0  # noqa: E402
from simlogs.labels import NSE, OTHER, labelled_sample  # noqa: E402
from uvrsab_gcs.errors import UserError  # noqa: E402
from uvrsab_gcs.image_masks import component_at  # noqa: E402

BACKENDS = ["classical", "learned"]
RID_NSE_CLASSES = (0, 3, 4, 7)  # pv module, ladder, chimney, unknown


def roof_iou(stage: RoofMaskStage, img, truth, backend: str) -> float:
    cv2.setRNGSeed(0)  # GrabCut's k-means start, as bench_roof_area
    try:
        mask = stage.roof_mask_image(img, {"backend": backend, "use_site": False})
    except UserError:
        mask = np.zeros(truth.shape, bool)
    return float((mask & truth).sum() / max(1, (mask | truth).sum()))


def nse_scores(stage: NseStage, img, roof, truth, mpp, backend: str) -> dict:
    found = stage.detect(img, roof, {"backend": backend}, m_per_px=mpp) & roof
    truth = truth & roof
    tp, fp, fn = int((found & truth).sum()), int((found & ~truth).sum()), int((~found & truth).sum())
    n = max(1, int(roof.sum()))
    return {"occ_err": abs(100.0 * (found.sum() - truth.sum()) / n), "tp": tp, "fp": fp, "fn": fn,
            "f1": 2 * tp / max(1, 2 * tp + fp + fn), "empty": 100.0 * truth.sum() / n}


def synthetic_cases(n: int, size_px: int):
    for k in range(n):
        s = labelled_sample(HELD_OUT_SEED0 + k, (size_px, size_px))
        if s.main_roof.sum() < 200:
            continue
        yield s.image_bgr, s.main_roof, s.labels != OTHER, s.labels == NSE, s.m_per_px


def rid_cases(root: Path):
    for p in sorted((root / "images").glob("*.png")):
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        outline = cv2.imread(str(root / "roof_outlines" / p.name), cv2.IMREAD_GRAYSCALE) == 0
        labels = cv2.imread(str(root / "superstructure_masks" / p.name), cv2.IMREAD_GRAYSCALE)
        # the roof scored is the one at the image centre (as bench_roof_area); NSE inside the whole outline
        yield img, component_at(outline), outline, np.isin(labels, RID_NSE_CLASSES) & outline, 0.1


def score_split(cases, roof_stage, nse_stage) -> dict:
    rows = {b: {"iou": [], "occ_err": [], "f1": [], "tp": 0, "fp": 0, "fn": 0, "empty": []} for b in BACKENDS}
    for img, main_roof, roof_truth, nse_truth, mpp in cases:
        for b in BACKENDS:
            r = rows[b]
            r["iou"].append(roof_iou(roof_stage, img, main_roof, b))
            sc = nse_scores(nse_stage, img, roof_truth, nse_truth, mpp, b)
            for key in ("occ_err", "f1", "empty"):
                r[key].append(sc[key])
            for key in ("tp", "fp", "fn"):
                r[key] += sc[key]
    out = {}
    for b, r in rows.items():
        out[b] = {"images": len(r["iou"]), "roof_iou": round(float(np.mean(r["iou"])), 3),
                  "occupancy_error_pts": round(float(np.mean(r["occ_err"])), 2),
                  "occupancy_error_max_pts": round(float(np.max(r["occ_err"])), 2),
                  "empty_mask_error_pts": round(float(np.mean(r["empty"])), 2),
                  "nse_f1_pooled": round(2 * r["tp"] / max(1, 2 * r["tp"] + r["fp"] + r["fn"]), 3),
                  "nse_f1_mean": round(float(np.mean(r["f1"])), 3)}
    return out


def speed(roof_stage, nse_stage, repeats: int = 3) -> dict:
    s = labelled_sample(HELD_OUT_SEED0 + 999, (1280, 720), m_per_px=0.02)
    roof = s.labels != OTHER
    out = {}
    for b in BACKENDS:
        roof_stage.segment_image(s.image_bgr, {"backend": b, "use_site": False})  # warm (model load)
        nse_stage.detect(s.image_bgr, roof, {"backend": b}, m_per_px=0.02)
        times_r, times_n = [], []
        for _ in range(repeats):
            t = time.perf_counter()
            roof_stage.segment_image(s.image_bgr, {"backend": b, "use_site": False})
            times_r.append(time.perf_counter() - t)
            t = time.perf_counter()
            nse_stage.detect(s.image_bgr, roof, {"backend": b}, m_per_px=0.02)
            times_n.append(time.perf_counter() - t)
        out[b] = {"roof_s": round(float(np.median(times_r)), 3), "nse_s": round(float(np.median(times_n)), 3)}
    if "learned" in out:
        t = time.perf_counter()
        roof_stage.segment_image(s.image_bgr, {"backend": "learned", "use_site": False, "tta": True})
        out["learned"]["roof_tta_s"] = round(time.perf_counter() - t, 3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--synthetic", type=int, default=40)
    ap.add_argument("--size-px", type=int, default=320)
    ap.add_argument("--rid", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data" / "rid")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--backends", default=",".join(BACKENDS), help="comma-separated, of classical, learned")
    a = ap.parse_args(argv)
    BACKENDS[:] = a.backends.split(",")
    roof_stage, nse_stage = RoofMaskStage(), NseStage()
    report = {"synthetic_held_out": score_split(synthetic_cases(a.synthetic, a.size_px), roof_stage, nse_stage)}
    report["synthetic_held_out"]["seeds"] = [HELD_OUT_SEED0, HELD_OUT_SEED0 + a.synthetic - 1]
    if (a.rid / "images").is_dir():
        report["rid_13_shared"] = score_split(rid_cases(a.rid), roof_stage, nse_stage)
    if not a.no_speed:
        report["speed_1280x720"] = speed(roof_stage, nse_stage)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
