"""The stitch stage: mosaic geometry against the synthetic truth of frames cut from a known roof
plane (a lawnmower flight with 180-degree turns between lanes), anchoring on noisy telemetry,
broken chains reported as separate mosaics, the stage's artefacts and the ``uvrsab stitch`` tool."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import discover_stages, run_stages

TEX_M_PER_PX = 0.02
FRAME_PX = (320, 240)
GSD_M = 0.04


def roof_texture(seed=0, size_px=(2200, 1600)):
    """A textured plane (multi-scale noise, blobs and lines, like weathered concrete)."""
    rng = np.random.default_rng(seed)
    w, h = size_px
    acc = np.zeros((h, w), np.float32)
    for cell, amp in ((160, 40.0), (40, 25.0), (10, 18.0), (3, 10.0)):
        small = rng.normal(0, 1, (h // cell + 2, w // cell + 2)).astype(np.float32)
        acc += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    img = np.clip(140 + acc, 0, 255).astype(np.uint8)
    for _ in range(400):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.circle(img, (x, y), int(rng.integers(3, 14)), int(rng.integers(40, 230)), -1)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def plane_from_frame(east_m, north_m, yaw_deg, gsd_m=GSD_M, size_px=FRAME_PX):
    """The true 2x3 similarity frame pixel -> plane (X east, Y south, metres) of a nadir frame."""
    y = math.radians(yaw_deg)
    a, b = gsd_m * math.cos(y), gsd_m * math.sin(y)
    R = np.array([[a, -b], [b, a]])
    c = np.array([size_px[0] / 2, size_px[1] / 2])
    return np.hstack([R, (np.array([east_m, -north_m]) - R @ c)[:, None]])


def render_frame(tex, M_plane):
    """The frame seen through ``M_plane`` on the texture (plane origin at the texture's top-left)."""
    M_tex = M_plane / TEX_M_PER_PX
    return cv2.warpAffine(tex, M_tex, FRAME_PX, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def lawnmower(lanes_north_m=(-8.0, -15.0, -22.0), east_m=(8.0, 36.0), step_m=2.0):
    """Poses of a lawnmower: lanes along east, heading east then west (image up = heading)."""
    poses = []
    for k, n in enumerate(lanes_north_m):
        es = np.arange(east_m[0], east_m[1] + 1e-9, step_m)
        if k % 2:
            es = es[::-1]
        poses += [(float(e), n, 90.0 if k % 2 == 0 else 270.0) for e in es]
    return poses


def flight(seed=0, gps_noise_m=0.3, yaw_noise_deg=1.0, poses=None):
    tex = roof_texture(seed)
    poses = poses or lawnmower()
    truth = [plane_from_frame(e, n, y) for e, n, y in poses]
    frames = [render_frame(tex, M) for M in truth]
    rng = np.random.default_rng(seed + 1)
    fixes = [(e + rng.normal(0, gps_noise_m), n + rng.normal(0, gps_noise_m)) for e, n, _ in poses]
    yaws = [y + rng.normal(0, yaw_noise_deg) for _, _, y in poses]
    return frames, truth, fixes, yaws


def corners(M):
    w, h = FRAME_PX
    return np.array([[0, 0], [w, 0], [w, h], [0, h]], float) @ M[:, :2].T + M[:, 2]


def stitch_stage():
    return discover_stages()[0]["stitch"]


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_anchored_mosaic_corners_within_half_a_percent_of_the_extent():
    frames, truth, fixes, yaws = flight()
    res = stitch_stage().stitch_images(frames, fixes_en=fixes, yaws_deg=yaws)
    chain = res.chain
    assert chain.anchored and len(res.components) == 1 and len(res.components[0]) == len(frames)
    assert chain.gsd_m == pytest.approx(GSD_M, rel=0.01)  # measured from GPS against the image
    true_c = np.vstack([corners(M) for M in truth])
    ours = np.vstack([corners(chain.transforms[k]) for k in range(len(frames))])
    extent = float(np.max(true_c.max(0) - true_c.min(0)))
    err = np.linalg.norm(ours - true_c, axis=1)
    assert err.max() < 0.005 * extent, (err.max(), extent)
    assert chain.rmse_px < 1.0
    assert res.info["pairs"]["lane_to_lane"] > 10  # the lanes are tied to each other, not only chained
    # the canvas is sized from the transforms at the measured GSD
    assert res.info["m_per_px"] == pytest.approx(GSD_M, rel=0.01)
    w_m, h_m = (true_c.max(0) - true_c.min(0))
    assert res.canvases[0].width_px == pytest.approx(w_m / GSD_M, abs=8)
    assert res.canvases[0].height_px == pytest.approx(h_m / GSD_M, abs=8)


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_a_lane_logged_as_turned_takes_the_images_direction():
    """The middle lane flown backwards (the camera kept facing east) but logged with the yaw of a
    turned aircraft (270 deg): its images move against the logged heading, so the log's yaw is
    replaced by the images' direction along the GPS track; one mosaic, corners as accurate."""
    poses = lawnmower()
    true_poses = [(e, n, 90.0) for e, n, _ in poses]  # every lane's images face east
    frames, truth, fixes, _ = flight(poses=true_poses)
    yaws = [y + np.random.default_rng(7).normal(0, 1.0) for _, _, y in poses]  # the log: lane 2 at 270
    res = stitch_stage().stitch_images(frames, fixes_en=fixes, yaws_deg=yaws)
    chain = res.chain
    assert any("logged yaw is" in note for note in chain.notes), chain.notes
    assert len(res.components) == 1 and len(res.components[0]) == len(frames)
    true_c = np.vstack([corners(M) for M in truth])
    ours = np.vstack([corners(chain.transforms[k]) for k in range(len(frames))])
    extent = float(np.max(true_c.max(0) - true_c.min(0)))
    assert np.linalg.norm(ours - true_c, axis=1).max() < 0.005 * extent


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_mosaic_pixels_match_the_plane():
    """The blended mosaic shows the texture where the truth says (feathering leaves no seams to speak of)."""
    frames, truth, fixes, yaws = flight(seed=2)
    res = stitch_stage().stitch_images(frames, fixes_en=fixes, yaws_deg=yaws)
    A = np.asarray(res.info["enu_from_canvas"])
    tex = roof_texture(2)
    mosaic, cov = res.images[0], res.coverage[0]
    # the texture resampled onto the canvas through the mosaic's own ENU frame
    M = np.array([[A[0, 0], 0, A[0, 2]], [0, -A[1, 1], -A[1, 2]]]) / TEX_M_PER_PX
    expect = cv2.warpAffine(tex, M, (mosaic.shape[1], mosaic.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    inner = cv2.erode(cov.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0

    def band(img):  # the detail band (difference of Gaussians): placement errors show there
        g = img[..., 0].astype(np.float32)
        return (cv2.GaussianBlur(g, (0, 0), 1.5) - cv2.GaussianBlur(g, (0, 0), 6.0))[inner].astype(float)

    def ncc(a, b):
        a, b = band(a), band(b)
        a, b = a - a.mean(), b - b.mean()
        return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))

    aligned = ncc(mosaic, expect)
    shifted = ncc(mosaic, np.roll(expect, 6, axis=1))  # six pixels (24 cm) off
    assert aligned > 0.65 and shifted < aligned - 0.4, (aligned, shifted)


def test_without_telemetry_the_mosaic_is_in_pixels_and_self_consistent():
    frames, truth, _, _ = flight(seed=3, poses=lawnmower(lanes_north_m=(-8.0,)))
    res = stitch_stage().stitch_images(frames)
    chain = res.chain
    assert not chain.anchored and res.info["m_per_px"] is None and res.info["enu_from_canvas"] is None
    from plugins.stitch.chain import umeyama_2d  # the test may look inside; the host never does

    ours = np.vstack([corners(chain.transforms[k]) for k in range(len(frames))])
    true_c = np.vstack([corners(M) for M in truth])
    S = umeyama_2d(ours, true_c)
    err = np.linalg.norm(ours @ S[:, :2].T + S[:, 2] - true_c, axis=1)
    extent = float(np.max(true_c.max(0) - true_c.min(0)))
    assert err.max() < 0.005 * extent
    assert math.hypot(S[0, 0], S[1, 0]) == pytest.approx(GSD_M, rel=0.02)


def test_a_broken_chain_gives_separate_mosaics_reported():
    frames, truth, fixes, yaws = flight(seed=4, poses=lawnmower(lanes_north_m=(-8.0,)))
    # a gap in the video: four frames from elsewhere (another texture) in the middle
    other = roof_texture(99)
    alien = [render_frame(other, plane_from_frame(20 + 2 * k, -20, 0.0)) for k in range(4)]
    k0 = len(frames) // 2
    frames = frames[:k0] + alien + frames[k0:]
    n = len(frames)
    res = stitch_stage().stitch_images(frames)  # no telemetry: nothing can place the pieces together
    sizes = sorted((len(c) for c in res.components), reverse=True)
    assert len(res.components) >= 2 and res.chain.breaks
    assert sum(len(c) for c in res.chain.components) == n  # every frame accounted for
    assert res.info["mosaics"][0]["frames"] == res.components[0] and len(res.info["mosaics"]) == len(res.images)
    assert sizes[0] < n
    assert any("separate mosaics" in note for note in res.info["notes"])


def _dataset(tmp_path, frames, fixes, yaws, roof_masks=None):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    poses = [{"east_m": e, "north_m": n, "up_m": 30.0, "yaw_deg": y, "gimbal_yaw_deg": y, "has_position": True}
             for (e, n), y in zip(fixes, yaws)]
    written = ds.write_frames([(f"f_{k:03d}.png", img) for k, img in enumerate(frames)], poses=poses)
    if roof_masks is not None:
        with ds.writing_masks("roof_mask") as m:
            for f, mask in zip(written, roof_masks):
                m.write(f, mask)
    return ds


def test_stage_writes_mosaic_json_and_fuses_the_roof_masks(tmp_path):
    frames, truth, fixes, yaws = flight(seed=5, poses=lawnmower(lanes_north_m=(-8.0, -15.0)))
    # the "roof": a rectangle of the plane, east 14..30 m, north -16..-7 m, seen in each frame
    roof_enu = np.array([[14, -7], [30, -7], [30, -16], [14, -16]], float)
    masks = []
    for M in truth:
        inv = cv2.invertAffineTransform(M)
        pts = np.column_stack([roof_enu[:, 0], -roof_enu[:, 1]]) @ inv[:, :2].T + inv[:, 2]
        m = np.zeros(FRAME_PX[::-1], np.uint8)
        cv2.fillPoly(m, [np.round(pts).astype(np.int32)], 1)
        masks.append(m > 0)
    ds = _dataset(tmp_path, frames, fixes, yaws, masks)
    results = run_stages(ds, ["stitch"])
    entry = results["stages"]["stitch"]
    assert entry["status"] == "ok", entry.get("error")
    info = ds.read_json("stitch/mosaic.json")
    assert info["anchored"] and info["frames_used"] == len(frames) and len(info["frames"]) == len(frames)
    assert info["roof_source"].startswith("roof_mask stage")
    roof = ds.read_image("stitch/roof_mask.png", cv2.IMREAD_GRAYSCALE) > 127
    area_m2 = roof.sum() * info["m_per_px"] ** 2
    # the scale comes from 0.3 m GPS noise over a 28 x 7 m track (about 0.7 % here, 1.4 % in area),
    # plus the masks' rasterised edges
    assert area_m2 == pytest.approx(16 * 9, rel=0.035)
    # a frame's canvas transform takes its centre to its camera position through enu_from_canvas
    A = np.asarray(info["enu_from_canvas"])
    C = np.asarray(info["frames"][3]["canvas_from_frame"])
    xy = C @ [FRAME_PX[0] / 2, FRAME_PX[1] / 2, 1]
    east, north = A @ [xy[0], xy[1], 1]
    e_true, n_true = truth[3][:, :2] @ [FRAME_PX[0] / 2, FRAME_PX[1] / 2] + truth[3][:, 2]
    assert math.hypot(east - e_true, north + n_true) < 0.2
    assert set(entry["figures"]) >= {"frames_used", "mosaic_rmse_px", "anchored", "gsd_m", "placement_ms"}


def test_stitch_cli_on_a_folder_and_bad_input(tmp_path, capsys):
    frames, *_ = flight(seed=6, poses=lawnmower(lanes_north_m=(-8.0,), east_m=(8.0, 24.0)))
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{k:03d}.png"), img)
    (folder / "999_notes.png").write_text("not an image")
    out = tmp_path / "pano.png"
    assert main(["stitch", str(folder), "--out", str(out)]) == 0
    text = capsys.readouterr()
    pano = cv2.imread(str(out))
    assert pano is not None and pano.shape[1] > FRAME_PX[0] and (tmp_path / "pano.json").is_file()
    assert "not a readable image" in text.err and "not anchored" in text.out
    assert main(["stitch", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert main(["stitch", str(folder), "--out", str(tmp_path / "pano.txt")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    capsys.readouterr()
    assert main(["stitch", str(empty), "--out", str(out)]) == 2
    assert "no images" in capsys.readouterr().err
    assert main(["stitch", str(folder), "--log", str(tmp_path / "missing.tlog"), "--out", str(out)]) == 2
    assert "log not found" in capsys.readouterr().err


def test_stitch_cli_on_a_video_without_log(tmp_path, capsys):
    frames, *_ = flight(seed=7, poses=lawnmower(lanes_north_m=(-8.0,), east_m=(8.0, 20.0), step_m=0.5))
    video = tmp_path / "roof.mp4"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 4.0, FRAME_PX)
    for img in frames:
        vw.write(img)
    vw.release()
    capsys.readouterr()
    assert main(["stitch", str(video), "--out", str(tmp_path / "pano.png"), "--json"]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    assert summary["frames_total"] >= 10 and summary["frames_used"] == summary["frames_total"]
    assert not summary["anchored"]


def test_blending_lets_the_most_central_frame_dominate():
    """Two overlapping frames that disagree (an object above the roof seen shifted from one view to
    the next): with the feather weight to the 4th power, a canvas pixel a quarter of the overlap
    towards one frame's centre takes at least 90 % of that frame (to the 1st power: 75 %), so
    the object is not blended into a ghost; on the equal-weight line it is the mean."""
    from plugins.stitch.canvas import Canvas, blend, feather_weight

    size = (101, 101)
    a, b = np.full((101, 101, 3), 200, np.uint8), np.zeros((101, 101, 3), np.uint8)
    mats = [np.array([[1.0, 0, 0], [0, 1.0, 0]]), np.array([[1.0, 0, 50], [0, 1.0, 0]])]  # b 50 px right
    canvas = Canvas(151, 101, (0.0, 0.0), 1.0)
    for power, share in ((4.0, 0.9), (1.0, 0.74)):
        out, _ = blend([a, b], mats, canvas, size, feather_weight(size, power))
        assert out[50, 62, 0] >= share * 200, (power, out[50, 62, 0])  # nearer a's centre (50) than b's (100)
        assert out[50, 75, 0] == pytest.approx(100, abs=2)


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_lanes_placed_on_their_own_fixes_are_joined_by_agreeing_lane_matches():
    """Each lane's GPS off by its own 2-3 m (lanes flown minutes apart): the turns disagree with the
    log, the chain breaks into lanes, and a lane match lands farther from the prediction than
    four relative GPS sigmas; within four absolute sigmas, lane matches that agree on one offset
    join the lanes into one mosaic as accurate as the frames."""
    poses = lawnmower()
    frames, truth, fixes, yaws = flight(poses=poses)
    per_lane = len(poses) // 3
    bias = [(0.0, 0.0), (2.5, 1.5), (-1.0, 2.5)]
    fixes = [(e + bias[k // per_lane][0], n + bias[k // per_lane][1]) for k, (e, n) in enumerate(fixes)]
    res = stitch_stage().stitch_images(frames, fixes_en=fixes, yaws_deg=yaws)
    assert res.chain.breaks and len(res.components) == 1 and len(res.components[0]) == len(frames)
    true_c = np.vstack([corners(M) for M in truth])
    ours = np.vstack([corners(res.chain.transforms[k]) for k in range(len(frames))])
    from plugins.stitch.chain import umeyama_2d

    S = umeyama_2d(ours, true_c)
    extent = float(np.max(true_c.max(0) - true_c.min(0)))
    assert np.linalg.norm(ours @ S[:, :2].T + S[:, 2] - true_c, axis=1).max() < 0.005 * extent
