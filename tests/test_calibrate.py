"""``uvrsab calibrate``: board images rendered here through a known K and lens distortion (each
output pixel's ray, undistorted exactly, meets the board plane at a known pose), calibrated back;
and every refusal (no board, too few views, a fit that is not a camera, a folding distortion)
leaves no file behind."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from uvrsab_gcs.calibrate import Board, calibrate, charuco_available, parse_board
from uvrsab_gcs.camera import Camera, load_camera
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError

SIZE = (800, 600)
F_PX = 700.0
CX, CY = 407.0, 293.0
DIST = (-0.15, 0.05, 0.0008, -0.0005, 0.0)
SUPERSAMPLE = 2
TEXTURE_PX_PER_M = 8000.0  # 200 texture pixels per 25 mm square


def true_K(f_px: float = F_PX) -> np.ndarray:
    return np.array([[f_px, 0, CX], [0, f_px, CY], [0, 0, 1.0]])


@lru_cache(maxsize=4)
def _rays(f_px: float, dist: tuple) -> np.ndarray:
    """The undistorted normalised ray (x, y) of every supersampled output pixel's centre."""
    w, h = SIZE[0] * SUPERSAMPLE, SIZE[1] * SUPERSAMPLE
    u, v = np.meshgrid((np.arange(w) + 0.5) / SUPERSAMPLE - 0.5, (np.arange(h) + 0.5) / SUPERSAMPLE - 0.5)
    xd, yd = (u - CX) / f_px, (v - CY) / f_px
    k1, k2, p1, p2, k3 = dist
    x, y = xd.copy(), yd.copy()
    for _ in range(12):  # OpenCV's fixed-point inversion of the Brown model, run to convergence
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        x = (xd - (2 * p1 * x * y + p2 * (r2 + 2 * x * x))) / radial
        y = (yd - (p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)) / radial
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    back_x = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    assert np.abs(back_x - xd).max() * f_px < 1e-4  # the inversion is exact to 1e-4 px
    return np.stack([x, y], axis=2)


def chessboard_texture(board: Board) -> tuple[np.ndarray, tuple[float, float], float]:
    """The board's picture: (cols + 1) x (rows + 1) squares in a white margin of one square;
    (image, the board coordinates in metres of its top-left pixel corner, pixels per metre)."""
    sq_px = int(round(board.square_m * TEXTURE_PX_PER_M))
    nx, ny = board.cols + 1, board.rows + 1
    tex = np.full(((ny + 2) * sq_px, (nx + 2) * sq_px), 255, np.uint8)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                tex[(j + 1) * sq_px:(j + 2) * sq_px, (i + 1) * sq_px:(i + 2) * sq_px] = 0
    # the inner corner (0, 0) is where squares (0, 0) and (1, 1) meet: two squares in from the edge
    return tex, (-2 * board.square_m, -2 * board.square_m), sq_px / board.square_m


def charuco_texture(board: Board) -> tuple[np.ndarray, tuple[float, float], float]:
    sq_px = int(round(board.square_m * TEXTURE_PX_PER_M / 2))
    w, h = board.cols * sq_px, board.rows * sq_px
    margin = sq_px
    img = board.charuco().generateImage((w + 2 * margin, h + 2 * margin), marginSize=margin)
    ppm = sq_px / board.square_m
    return img, (-margin / ppm, -margin / ppm), ppm


def render_view(board: Board, rvec, tvec, *, f_px: float = F_PX, dist: tuple = DIST,
                texture=None) -> np.ndarray:
    """The board seen by the camera (K, dist) at pose (rvec, tvec): a grey 8-bit image."""
    tex, (x0, y0), ppm = texture or chessboard_texture(board)
    xy = _rays(f_px, tuple(dist))
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec, float).ravel()
    n = R[:, 2]
    d = np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=2)
    s = (n @ t) / (d @ n)
    pts_c = d * s[..., None] - t
    board_xy = pts_c @ R  # R^T (X_c - t), rows
    map_x = ((board_xy[..., 0] - x0) * ppm - 0.5).astype(np.float32)
    map_y = ((board_xy[..., 1] - y0) * ppm - 0.5).astype(np.float32)
    behind = s <= 0
    map_x[behind] = -1e6
    big = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    return cv2.resize(big, SIZE, interpolation=cv2.INTER_AREA)


def board_poses(board: Board, n: int = 12, distance_m: float = 0.42, seed: int = 3) -> list[tuple]:
    """Poses that put the whole board (with its margin) in the frame, tilted up to 35 degrees and
    spread over the image, corners included (distortion shows there)."""
    rng = np.random.default_rng(seed)
    if board.kind == "chessboard":
        centre = np.array([(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0])
        outline = np.array([[-2, -2], [board.cols + 1, -2], [board.cols + 1, board.rows + 1], [-2, board.rows + 1]],
                           float) * board.square_m
    else:
        centre = np.array([board.cols * board.square_m / 2, board.rows * board.square_m / 2, 0.0])
        outline = np.array([[0, 0], [board.cols, 0], [board.cols, board.rows], [0, board.rows]],
                           float) * board.square_m
    outline = np.hstack([outline, np.zeros((4, 1))])
    targets = [(0.5, 0.5), (0.3, 0.3), (0.7, 0.3), (0.3, 0.7), (0.7, 0.7), (0.5, 0.35), (0.5, 0.65),
               (0.35, 0.5), (0.65, 0.5), (0.28, 0.5), (0.72, 0.5), (0.5, 0.5), (0.4, 0.4), (0.6, 0.6)]
    poses = []
    tries = 0
    while len(poses) < n and tries < 500:
        tries += 1
        fx, fy = targets[len(poses) % len(targets)]
        angles = np.radians(rng.uniform(-35, 35, 2))
        rvec = np.array([angles[0], angles[1], rng.uniform(-0.3, 0.3)])
        R, _ = cv2.Rodrigues(rvec)
        ray = np.array([(fx * SIZE[0] - CX) / F_PX, (fy * SIZE[1] - CY) / F_PX, 1.0])
        target = ray / np.linalg.norm(ray) * distance_m * rng.uniform(0.9, 1.15)
        tvec = target - R @ centre
        proj, _ = cv2.projectPoints(outline, rvec, tvec, true_K(), np.asarray(DIST))
        proj = proj.reshape(-1, 2)
        if (proj.min(axis=0) > 4).all() and (proj[:, 0].max() < SIZE[0] - 4) and (proj[:, 1].max() < SIZE[1] - 4):
            poses.append((rvec, tvec))
    assert len(poses) == n
    return poses


BOARD = parse_board("chessboard:9x6:0.025")


@pytest.fixture(scope="module")
def board_photos(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("board_photos")
    for k, (rvec, tvec) in enumerate(board_poses(BOARD, 12)):
        cv2.imwrite(str(folder / f"board_{k:02d}.png"), render_view(BOARD, rvec, tvec))
    return folder


def _calibrated(out: Path) -> Camera:
    d = json.loads(out.read_text())
    assert d["calibrated"] is True
    return Camera.from_dict(d, source=str(out))


def test_render_puts_the_corners_where_the_model_projects_them():
    """The renderer's own check: corners found in a rendered view sit where cv2.projectPoints
    (the same K and distortion) puts them."""
    rvec, tvec = board_poses(BOARD, 1)[0]
    img = render_view(BOARD, rvec, tvec)
    from uvrsab_gcs.calibrate import find_board

    obj, found = find_board(img, BOARD)
    proj, _ = cv2.projectPoints(obj.astype(float), rvec, tvec, true_K(), np.asarray(DIST))
    proj = proj.reshape(-1, 2)
    # the board is symmetric under a half turn: OpenCV may number its corners from either end
    err = min((np.linalg.norm(f - proj, axis=1) for f in (found, found[::-1])), key=lambda e: e.max())
    assert err.mean() < 0.08 and err.max() < 0.25, err


def test_calibrate_photos_recovers_focal_and_distortion(board_photos, tmp_path):
    out = tmp_path / "camera.json"
    d = calibrate(board_photos, "chessboard:9x6:0.025", out)
    cam = _calibrated(out)
    assert cam.focal_px("photo") == pytest.approx(F_PX, rel=0.005)
    assert abs(cam.distortion[0] - DIST[0]) < 0.02 and abs(cam.distortion[1] - DIST[1]) < 0.05
    K = cam.intrinsics("photo")
    assert abs(K[0, 2] - CX) < 2.0 and abs(K[1, 2] - CY) < 2.0
    assert d["reprojection_error_px"] < 0.2 and d["calibration"]["frames_used"] == 12
    assert (cam.image_width_px, cam.image_height_px) == SIZE and cam.sensor_width_mm is None
    assert d["calibration"]["board"] == "chessboard:9x6:0.025"
    # the 1 sigma that OpenCV gives covers the truth (within 3 sigma)
    assert abs(cam.focal_px() - F_PX) < 3 * d["calibration"]["sigma"]["fx"] + 0.5


def test_calibrate_with_a_profile_gives_millimetres(board_photos, tmp_path):
    out = tmp_path / "camera.json"
    d = calibrate(board_photos, BOARD, out, camera="mavic_mini")
    assert d["focal_length_mm"] == pytest.approx(d["focal_length_px"] * 6.17 / SIZE[0], rel=1e-9)
    assert d["sensor_width_mm"] == 6.17 and d["name"] == "mavic_mini_calibrated"
    cam = load_camera(out)
    assert cam.calibrated and cam.focal_px() == pytest.approx(F_PX, rel=0.005)


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, SIZE)
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.fixture(scope="module")
def board_video(tmp_path_factory) -> Path:
    """Board views with a blank frame between each two (frames without the board are skipped)."""
    blank = np.full(SIZE[::-1], 140, np.uint8)
    frames = []
    for rvec, tvec in board_poses(BOARD, 10, seed=5):
        frames += [render_view(BOARD, rvec, tvec)] * 2 + [blank]
    return _write_video(tmp_path_factory.mktemp("board_video") / "board.mp4", frames)


def test_cli_calibrate_video(board_video, tmp_path):
    out = tmp_path / "cam" / "camera.json"
    rc = main(["calibrate", str(board_video), "--board", "chessboard:9x6:0.025", "--out", str(out),
               "--frames", "30"])
    assert rc == 0
    d = json.loads(out.read_text())
    cam = _calibrated(out)
    assert cam.focal_px() == pytest.approx(F_PX, rel=0.005) and abs(cam.distortion[0] - DIST[0]) < 0.02
    c = d["calibration"]
    assert c["input_kind"] == "video" and c["frames_tried"] == 30 and c["frames_used"] == 20
    assert d["video_fps"] == pytest.approx(10.0)
    # ingest takes the file as the camera: calibrated, its focal length
    from uvrsab_gcs.ingest import Capture, chosen_camera, video_camera

    v = video_camera(chosen_camera(out, Capture()), SIZE[0], SIZE[1], 10.0, None)
    assert v.calibrated and v.intrinsics("video")[0, 0] == pytest.approx(cam.focal_px())


def test_board_not_found_names_the_file_and_writes_nothing(tmp_path, capsys):
    blank = [np.full(SIZE[::-1], 90 + k, np.uint8) for k in range(12)]
    video = _write_video(tmp_path / "empty.mp4", blank)
    out = tmp_path / "camera.json"
    rc = main(["calibrate", str(video), "--board", "chessboard:9x6:0.025", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "empty.mp4" in err and "not found in any of the 12 frames" in err
    assert not out.exists() and not list(tmp_path.glob(".camera.json*"))


def test_too_few_views(board_photos, tmp_path, capsys):
    few = tmp_path / "few"
    few.mkdir()
    for p in sorted(board_photos.iterdir())[:3]:
        (few / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "camera.json"
    rc = main(["calibrate", str(few), "--board", "chessboard:9x6:0.025", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "found in only 3 of the 3 frames" in err and "at least 5 views" in err
    assert not out.exists()


def test_views_of_two_lenses_are_refused_by_their_reprojection_error(tmp_path, capsys):
    """Half the views through the lens (k1 -0.15), half through another (k1 +0.25): no single
    camera fits them (RMS about 0.87 px against 0.05 px for one lens), over --max-error-px 0.5."""
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for k, (rvec, tvec) in enumerate(board_poses(BOARD, 8, seed=11)):
        dist = DIST if k % 2 else (0.25, 0.0, 0.0, 0.0, 0.0)
        cv2.imwrite(str(mixed / f"v{k}.png"), render_view(BOARD, rvec, tvec, dist=dist))
    out = tmp_path / "camera.json"
    rc = main(["calibrate", str(mixed), "--board", "chessboard:9x6:0.025", "--out", str(out),
               "--max-error-px", "0.5"])
    err = capsys.readouterr().err
    assert rc == 2 and "mixed" in err and "reprojection error is 0.8" in err and "worst views" in err, err
    assert not out.exists()


def test_a_failed_calibration_keeps_the_old_file(tmp_path, board_photos):
    out = tmp_path / "camera.json"
    calibrate(board_photos, BOARD, out)
    before = out.read_bytes()
    with pytest.raises(UserError):
        calibrate(board_photos, "chessboard:7x5:0.025", out)  # the wrong board: not found
    assert out.read_bytes() == before


@pytest.mark.parametrize("spec, needle", [
    ("chessboard:9x6", "--board takes"), ("chessboard:9x9:0.02", "unequal"), ("chessboard:9x6:-1", "positive"),
    ("checkers:9x6:0.02", "--board takes"), ("charuco:7x5:0.04:0.05", "marker"),
])
def test_bad_board_specs(spec, needle):
    with pytest.raises(UserError, match=needle):
        parse_board(spec)


@pytest.mark.skipif(not charuco_available(), reason="cv2.aruco.CharucoDetector is not in this OpenCV")
def test_calibrate_charuco(tmp_path):
    board = parse_board("charuco:7x5:0.04:0.03:DICT_5X5_100")
    tex = charuco_texture(board)
    folder = tmp_path / "charuco"
    folder.mkdir()
    for k, (rvec, tvec) in enumerate(board_poses(board, 10, distance_m=0.55, seed=2)):
        cv2.imwrite(str(folder / f"c{k}.png"), render_view(board, rvec, tvec, texture=tex))
    out = tmp_path / "camera.json"
    d = calibrate(folder, board, out)
    cam = _calibrated(out)
    assert cam.focal_px() == pytest.approx(F_PX, rel=0.005) and abs(cam.distortion[0] - DIST[0]) < 0.02
    assert d["calibration"]["board"] == "charuco:7x5:0.04:0.03:DICT_5X5_100"


def _calibration(f_px=F_PX, cx=CX, cy=CY, dist=DIST, rms=0.1):
    from uvrsab_gcs.calibrate import Calibration

    K = np.array([[f_px, 0, cx], [0, f_px, cy], [0, 0, 1.0]])
    return Calibration(K, np.asarray(dist, float), rms, [rms] * 6, {"fx": 0.5}, SIZE, [f"v{k}" for k in range(6)])


@pytest.mark.parametrize("kwargs, needle", [
    ({"f_px": -40.0}, "focal length is -40.0 px"),
    ({"f_px": 1e6}, "focal length is 1000000.0 px"),
    ({"cx": 5.0}, "principal point (5, 293) px is far from the centre"),
])
def test_a_fit_that_is_no_camera_did_not_converge(kwargs, needle):
    from uvrsab_gcs.calibrate import check_calibration

    with pytest.raises(UserError, match=needle.replace("(", r"\(").replace(")", r"\)")) as e:
        check_calibration(_calibration(**kwargs), "board.mp4")
    assert "board.mp4" in str(e.value) and "did not converge" in str(e.value)


def test_a_folding_calibration_writes_nothing(board_photos, tmp_path, monkeypatch):
    """A fit whose k1 (-0.9) folds the image inside the frame (r_d(r) turns at r = 0.61, where it is
    0.41; the corner is at 0.73) is refused by the camera file check, and no file is written."""
    import uvrsab_gcs.calibrate as calib

    monkeypatch.setattr(calib, "calibrate_views", lambda *a, **k: _calibration(dist=(-0.9, 0, 0, 0, 0)))
    out = tmp_path / "camera.json"
    with pytest.raises(UserError, match="k1=-0.9, k2=0, k3=0 folds the image") as e:
        calib.calibrate(board_photos, BOARD, out)
    assert "calibration result" in str(e.value) and not out.exists() and not list(tmp_path.iterdir())


def test_a_large_frame_is_searched_shrunk_and_refined_at_full_size(monkeypatch):
    """A 2400 px frame (a view enlarged 3 times) is searched at 1600 px and refined on the full
    frame: the same corners as a search on the full frame, and near the true corners."""
    import uvrsab_gcs.calibrate as calib

    rvec, tvec = board_poses(BOARD, 1)[0]
    img = render_view(BOARD, rvec, tvec)
    big = cv2.resize(img, (SIZE[0] * 3, SIZE[1] * 3), interpolation=cv2.INTER_CUBIC)
    assert big.shape[1] > calib.DETECT_WIDTH_PX
    obj, shrunk = calib.find_board(big, BOARD)
    monkeypatch.setattr(calib, "DETECT_WIDTH_PX", 10 ** 6)
    _, full = calib.find_board(big, BOARD)
    assert np.abs(shrunk - full).max() < 0.01 or np.abs(shrunk - full[::-1]).max() < 0.01
    proj, _ = cv2.projectPoints(obj.astype(float), rvec, tvec, true_K(), np.asarray(DIST))
    expected = (proj.reshape(-1, 2) + 0.5) * 3 - 0.5
    err = min((np.linalg.norm(b - expected, axis=1) for b in (shrunk, shrunk[::-1])), key=lambda e: e.max())
    assert err.mean() < 0.4 and err.max() < 1.0, err  # the enlargement blurs: 0.28 px mean, 0.72 px at most
