"""The survey adjustment (plugins/stitch/survey.py) on frames cast from a textured ground plane by
tilted cameras: a gimbal mounted off nadir and a focal length off the nominal, neither in the log;
GPS with a bias and noise. The frames are cast ray by ray (world_from_camera, the plane z = 0),
not through the adjustment's own homographies."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from plugins.stitch.chain import umeyama_2d, work_grey
from plugins.stitch.survey import SurveyPriors, SurveySettings, survey_mosaic, tolerance_m
from uvrsab_gcs.camera_pose import world_from_camera

SIZE_PX = (320, 240)
TEX_M_PER_PX = 0.25
TEX_ORIGIN_M = (-250.0, 250.0)  # east, north of the texture's top-left corner
HEIGHT_M = 150.0
F_NOMINAL_PX = 260.0


def ground_texture(seed=0, size_px=(2000, 2000)):
    rng = np.random.default_rng(seed)
    w, h = size_px
    acc = np.zeros((h, w), np.float32)
    for cell, amp in ((200, 40.0), (50, 25.0), (12, 18.0), (4, 12.0)):
        small = rng.normal(0, 1, (h // cell + 2, w // cell + 2)).astype(np.float32)
        acc += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    img = np.clip(130 + acc, 0, 255).astype(np.uint8)
    for _ in range(1500):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.rectangle(img, (x, y), (x + int(rng.integers(8, 40)), y + int(rng.integers(8, 40))),
                      int(rng.integers(30, 240)), -1)
    return img


def cast(tex, C, R, K):
    """The frame seen from camera centre C (ENU) with world-from-camera R: each pixel's ray to z = 0."""
    w, h = SIZE_PX
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) @ R.T
    t = -C[2] / d[..., 2]
    east, north = C[0] + t * d[..., 0], C[1] + t * d[..., 1]
    mx = ((east - TEX_ORIGIN_M[0]) / TEX_M_PER_PX).astype(np.float32)
    my = ((TEX_ORIGIN_M[1] - north) / TEX_M_PER_PX).astype(np.float32)
    return cv2.remap(tex, mx, my, cv2.INTER_LINEAR)


def _rot(w):
    return cv2.Rodrigues(np.asarray(w, float).reshape(3, 1))[0]


def survey(seed=0, lanes=3, per_lane=7, mount_deg=(2.5, -2.0, 0.5), focal_error=0.03, alien=None):
    """Frames, the priors the log gives and the true ground point under each frame centre."""
    rng = np.random.default_rng(seed)
    tex = ground_texture(seed)
    K_true = np.array([[F_NOMINAL_PX * (1 + focal_error), 0, SIZE_PX[0] / 2], [0, F_NOMINAL_PX * (1 + focal_error),
                                                                             SIZE_PX[1] / 2], [0, 0, 1]])
    K = K_true.copy()
    K[0, 0] = K[1, 1] = F_NOMINAL_PX
    gsd = HEIGHT_M / F_NOMINAL_PX
    frames, enu, yaw, truth = [], [], [], []
    bias = rng.normal(0, 1.0, 2)
    for q in range(lanes):
        e = (q - (lanes - 1) / 2) * 0.35 * SIZE_PX[0] * gsd
        ns = (np.arange(per_lane) - (per_lane - 1) / 2) * 0.25 * SIZE_PX[1] * gsd
        heading = 0.0 if q % 2 == 0 else 180.0
        for nn in (ns if q % 2 == 0 else ns[::-1]):
            jitter = np.radians(rng.normal(0, 0.3, 3))
            R = world_from_camera(heading, -90.0, 0.0) @ _rot(np.radians(mount_deg)) @ _rot(jitter)
            C = np.array([e + rng.normal(0, 0.5), nn + rng.normal(0, 0.5), HEIGHT_M + rng.normal(0, 0.3)])
            frames.append(cast(tex, C, R, K_true))
            d = R @ [0.0, 0.0, 1.0]
            truth.append(C[:2] - C[2] / d[2] * d[:2])
            enu.append([C[0] + bias[0] + rng.normal(0, 0.3), C[1] + bias[1] + rng.normal(0, 0.3), HEIGHT_M])
            yaw.append(heading + rng.normal(0, 0.5))
    if alien is not None:  # a frame of somewhere else, logged as if it were here
        frames[alien] = cast(ground_texture(99), np.array([0.0, 0.0, HEIGHT_M]), world_from_camera(0, -90), K_true)
    n = len(frames)
    priors = SurveyPriors(np.array(enu), np.array(yaw), np.full(n, -90.0), np.zeros(n), K)
    return frames, priors, np.array(truth)


def centres_m(res, frames):
    c = np.array([SIZE_PX[0] / 2, SIZE_PX[1] / 2, 1.0])
    out = []
    for k in frames:
        q = res.transforms[k] @ c
        out.append([q[0] / q[2], -q[1] / q[2]])
    return np.array(out)


def run(frames, priors):
    greys, scale = zip(*(work_grey(f, 640) for f in frames))
    return survey_mosaic(list(greys), scale[0], SIZE_PX, priors, SurveySettings())


def test_tilted_survey_is_one_mosaic_and_the_mount_and_focal_are_found():
    frames, priors, truth = survey()
    res = run(frames, priors)
    assert len(res.components[0]) == len(frames), res.notes
    assert sum(p.j != p.i + 1 for p in res.pairs) >= 8  # the lanes are tied across, not only along
    est = centres_m(res, res.components[0])
    S = umeyama_2d(est, truth)
    aligned = np.linalg.norm(est @ S[:, :2].T + S[:, 2] - truth, axis=1)
    # the log alone puts the centres 150 m x tan(3.2 deg) = 8 m off; the mosaic's own shape is
    # within a fraction of a pixel (0.58 m/px)
    assert np.sqrt(np.mean(aligned ** 2)) < 0.3, aligned
    assert res.focal_scale == pytest.approx(1.03, abs=0.01)
    assert res.mount_deg[0] == pytest.approx(2.5, abs=0.4) and res.mount_deg[1] == pytest.approx(-2.0, abs=0.4)
    absolute = np.linalg.norm(est - truth, axis=1)
    assert np.sqrt(np.mean(absolute ** 2)) < 2.5  # the GPS's common bias (about 1.4 m here) stays
    assert res.gsd_per_frame_m[0] == pytest.approx(HEIGHT_M / (F_NOMINAL_PX * 1.03), rel=0.03)


def test_a_frame_that_matches_nothing_is_left_out_and_named():
    frames, priors, _ = survey(seed=1, lanes=2, alien=3)
    res = run(frames, priors)
    assert 3 not in res.components[0] and len(res.components[0]) == len(frames) - 1
    assert any("left out" in note and "3" in note for note in res.notes), res.notes


def test_tolerance_is_what_the_attitude_and_gps_allow_at_the_height():
    s = SurveySettings()
    low, high = tolerance_m(s, 50.0, 0.0, 0.0), tolerance_m(s, 190.0, 0.0, 0.0)
    # along a lane: three sigmas of two frames' attitude at the height and the relative GPS
    assert high == pytest.approx(3 * math.sqrt(2 * 0.4 ** 2 + 2 * (190 * math.tan(math.radians(1.0))) ** 2))
    assert high > 3 * low / 1.5
    # across lanes flown the other way, the mount's unknown rotation counts twice
    turned = tolerance_m(s, 190.0, 0.0, 180.0)
    assert turned - high == pytest.approx(2 * 190 * math.tan(math.radians(s.mount_max_deg)))


def test_the_stage_picks_the_survey_adjustment_and_keeps_its_json_names(tmp_path):
    """A survey dataset (camera.json, GPS, 150 m above take-off, gimbal yaw): ``method`` auto
    places it by the adjustment; mosaic.json keeps its names and each frame's 2x3
    canvas_from_frame, and adds the homography (canvas_from_frame_h)."""
    import dataclasses

    from uvrsab_gcs.camera import load_camera
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    frames, priors, truth = survey(seed=2, lanes=2, per_lane=6)
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    cam = dataclasses.asdict(load_camera(None))
    cam.update(K=priors.K.tolist(), frame_width_px=SIZE_PX[0], frame_height_px=SIZE_PX[1])
    ds.write_json("camera.json", cam)
    poses = [{"east_m": float(e), "north_m": float(n), "up_m": float(h), "alt_rel_m": float(h), "yaw_deg": float(y),
              "gimbal_yaw_deg": float(y), "gimbal_pitch_deg": -90.0, "has_position": True}
             for (e, n, h), y in zip(priors.enu_m, priors.yaw_deg)]
    ds.write_frames([(f"f_{k:03d}.png", img) for k, img in enumerate(frames)], poses=poses)
    entry = run_stages(ds, ["stitch"])["stages"]["stitch"]
    assert entry["status"] == "ok", entry.get("error")
    info = ds.read_json("stitch/mosaic.json")
    assert info["anchored"] and info["frames_used"] == len(frames) and info["frames_left_out"] == []
    assert any("gimbal mount" in note for note in info["notes"]), info["notes"]
    row = info["frames"][4]
    assert len(row["canvas_from_frame"]) == 2 and len(row["canvas_from_frame_h"]) == 3
    # the frame centre through its homography and enu_from_canvas lands on the true ground point
    H, A = np.asarray(row["canvas_from_frame_h"]), np.asarray(info["enu_from_canvas"])
    q = H @ [SIZE_PX[0] / 2, SIZE_PX[1] / 2, 1.0]
    east, north = A @ [q[0] / q[2], q[1] / q[2], 1.0]
    assert math.hypot(east - truth[4][0], north - truth[4][1]) < 3.0  # the GPS bias (about 1.4 m) stays
    assert entry["figures"]["placement_ms"]["value"] is not None
