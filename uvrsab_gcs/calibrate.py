"""Camera calibration from views of a chessboard or ChArUco board (OpenCV): a video or photos in,
a calibrated camera file out (the format ``Camera.from_dict`` reads, ``calibrated: true``).

A user calibrates a drone's camera once (film the board from a dozen angles, filling the frame at
the corners too) and passes the file as ``uvrsab ingest --camera camera.json``; the sfm stage then
keeps its intrinsics fixed.

* ``parse_board("chessboard:9x6:0.025")``: 9 x 6 *inner* corners (OpenCV's pattern size), squares
  of 0.025 m; ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``: COLS x ROWS *squares*, the marker
  side, the ArUco dictionary (default ``DICT_6X6_250``).
* ``board_views(input, board)``: every photo, or ``max_frames`` video frames sampled evenly; a
  frame without the whole board (chessboard) or with fewer than ``CHARUCO_MIN_CORNERS`` corners is
  skipped (``cv2.findChessboardCorners`` + ``cornerSubPix``; ``cv2.aruco.CharucoDetector``).
* ``calibrate_views(views, size)``: ``cv2.calibrateCameraExtended``, square pixels
  (``CALIB_FIX_ASPECT_RATIO``), k1, k2, p1, p2 (k3 only when asked: it overfits a few views),
  with the 1-sigma of each intrinsic.
* ``calibrated_camera_dict(result, ...)``: the camera file; ``calibrate(...)`` does it all and
  writes atomically. Refused (``UserError`` naming the input and the value; nothing written):
  no board in any frame, fewer than ``min_views`` views, a calibration that does not converge,
  a reprojection error over ``max_error_px``, a focal length or principal point that is not a
  camera's, a distortion that folds the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from .camera import Camera, load_camera
from .dataset import atomic_write_json
from .errors import UserError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
DEFAULT_DICTIONARY = "DICT_6X6_250"
CHARUCO_MIN_CORNERS = 8  # fewer corners of a ChArUco board in a view constrain little
MIN_VIEWS = 5
DETECT_WIDTH_PX = 1600  # the chessboard is searched for on frames shrunk to this width
MAX_ERROR_PX = 2.0  # a board calibration that fits worse than this is wrong (a moved board, a wrong spec)
DEFAULT_MAX_FRAMES = 60
Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class Board:
    """A calibration board: ``cols`` x ``rows`` inner corners (chessboard) or squares (ChArUco)."""

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float | None = None
    dictionary: str | None = None

    @property
    def spec(self) -> str:
        base = f"{self.kind}:{self.cols}x{self.rows}:{self.square_m:g}"
        return base if self.kind == "chessboard" else f"{base}:{self.marker_m:g}:{self.dictionary}"

    def object_points(self) -> np.ndarray:
        """The chessboard's inner corners on the board plane (z = 0), metres, row by row."""
        grid = np.mgrid[0:self.cols, 0:self.rows].T.reshape(-1, 2)
        return np.hstack([grid * self.square_m, np.zeros((len(grid), 1))]).astype(np.float32)

    def charuco(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, dictionary)


def charuco_available() -> bool:
    return hasattr(cv2, "aruco") and hasattr(cv2.aruco, "CharucoDetector")


def parse_board(text: str) -> Board:
    """``chessboard:COLSxROWS:SQUARE_M`` or ``charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT]``."""
    usage = ("--board takes chessboard:COLSxROWS:SQUARE_M (inner corners, e.g. chessboard:9x6:0.025) or "
             "charuco:COLSxROWS:SQUARE_M:MARKER_M[:DICT] (squares, e.g. charuco:7x5:0.04:0.03)")
    parts = text.strip().split(":")
    kind = parts[0].lower()
    if kind not in ("chessboard", "charuco") or len(parts) < 3:
        raise UserError(f"{usage}; got {text!r}")
    try:
        cols, rows = (int(x) for x in parts[1].lower().split("x"))
        square_m = float(parts[2])
    except ValueError:
        raise UserError(f"{usage}; got {text!r}") from None
    if kind == "chessboard":
        if len(parts) != 3:
            raise UserError(f"{usage}; got {text!r}")
        if cols < 3 or rows < 3 or cols == rows:
            raise UserError(f"a chessboard needs at least 3 x 3 inner corners and unequal sides (so its "
                            f"orientation is unambiguous), got {cols}x{rows}")
        if not (math.isfinite(square_m) and square_m > 0):
            raise UserError(f"the board's square size must be positive metres, got {parts[2]}")
        return Board("chessboard", cols, rows, square_m)
    if not charuco_available():
        raise UserError("ChArUco boards need cv2.aruco (opencv-python-headless 4.7 or later); use a chessboard")
    if len(parts) not in (4, 5):
        raise UserError(f"{usage}; got {text!r}")
    try:
        marker_m = float(parts[3])
    except ValueError:
        raise UserError(f"{usage}; got {text!r}") from None
    dictionary = parts[4].upper() if len(parts) == 5 else DEFAULT_DICTIONARY
    if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
        raise UserError(f"unknown ArUco dictionary {parts[4]!r} (e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)")
    if cols < 3 or rows < 3:
        raise UserError(f"a ChArUco board needs at least 3 x 3 squares, got {cols}x{rows}")
    if not (square_m > 0 and 0 < marker_m < square_m):
        raise UserError(f"a ChArUco board needs 0 < marker ({parts[3]} m) < square ({parts[2]} m)")
    return Board("charuco", cols, rows, square_m, marker_m, dictionary)


# ---------------------------------------------------------------------------------------------
# views of the board


@dataclass
class View:
    label: str  # the photo's name or "frame N" of the video
    object_points: np.ndarray  # (n, 3) float32, metres on the board
    image_points: np.ndarray  # (n, 2) float32, pixels


def find_board(gray: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points, image points) of the board in a grey image, or None when it is not seen."""
    if board.kind == "chessboard":
        size = (board.cols, board.rows)
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        # the search on a 4K frame takes seconds; on a copy DETECT_WIDTH_PX wide it takes a fraction,
        # and cornerSubPix then refines the corners on the full frame
        scale = min(1.0, DETECT_WIDTH_PX / gray.shape[1])
        small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        found, corners = cv2.findChessboardCorners(small, size, flags=flags)
        if not found:
            return None
        corners = ((corners + 0.5) / scale - 0.5).astype(np.float32)
        # the search window scales with the squares' size in the image (at least 3 px either side)
        spacing = float(np.median(np.linalg.norm(np.diff(corners.reshape(-1, 2), axis=0), axis=1)))
        half = int(max(3, min(11, spacing / 4)))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)
        return board.object_points(), corners.reshape(-1, 2).astype(np.float32)
    ch = board.charuco()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(ch).detectBoard(gray)
    if ids is None or len(ids) < CHARUCO_MIN_CORNERS:
        return None
    obj, img = ch.matchImagePoints(corners, ids)
    if obj is None or len(obj) < CHARUCO_MIN_CORNERS:
        return None
    return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


def _images(source: Path, max_frames: int) -> tuple[Iterator[tuple[str, np.ndarray]], int, dict]:
    """(label, BGR image) of every photo of a folder (or one photo), or ``max_frames`` frames of a
    video sampled evenly; the count and what the input is."""
    if source.is_dir() or source.suffix.lower() in IMAGE_SUFFIXES:
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) \
            if source.is_dir() else [source]
        if not files:
            raise UserError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", source)

        def photos():
            for p in files:
                img = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if img is None:
                    raise UserError("not a readable image", p)
                yield p.name, img
        return photos(), len(files), {"kind": "photos", "fps": None}
    from .ingest.video import iter_frames, probe_video

    info = probe_video(source)
    n = min(max_frames, info.frame_count)
    wanted = set(np.unique(np.round(np.linspace(0, info.frame_count - 1, n)).astype(int)).tolist())

    def frames():
        for i, _, img in iter_frames(source, every=lambda i, t: i in wanted):
            if img is not None:
                yield f"frame {i}", img
    return frames(), len(wanted), {"kind": "video", "fps": info.fps}


def board_views(source: str | Path, board: Board, max_frames: int = DEFAULT_MAX_FRAMES,
                progress: Progress | None = None) -> tuple[list[View], tuple[int, int], int, dict]:
    """The views of the board in ``source`` (photos or a video): (views, image size, frames
    looked at, what the input is). ``UserError`` when the input is unreadable or its images
    differ in size."""
    source = Path(source)
    if not source.exists():
        raise UserError("calibration input not found (a video, a photo or a folder of photos)", source)
    images, count, meta = _images(source, max_frames)
    views, size, tried = [], None, 0
    for label, img in images:
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise UserError(f"{label} is {w}x{h} px, the first image {size[0]}x{size[1]}: calibrate one camera "
                            "setting at a time", source)
        tried += 1
        found = find_board(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), board)
        if found is not None:
            views.append(View(label, *found))
        if progress:
            progress(tried / max(count, 1), f"{label}: {'board' if found is not None else 'no board'}")
    if size is None:
        raise UserError("no frame could be read", source)
    return views, size, tried, meta


# ---------------------------------------------------------------------------------------------
# the calibration


@dataclass
class Calibration:
    K: np.ndarray
    distortion: np.ndarray  # k1, k2, p1, p2, k3
    rms_px: float
    per_view_error_px: list[float]
    sigma: dict  # 1-sigma of fx, cx, cy, k1, k2, p1, p2 (and k3 when fitted), calibrateCameraExtended's
    image_size: tuple[int, int]
    labels: list[str]


def calibrate_views(views: list[View], image_size: tuple[int, int], *, fit_k3: bool = False,
                    source: str | Path | None = None) -> Calibration:
    """OpenCV's calibration of the views; ``UserError`` when it does not converge."""
    flags = cv2.CALIB_FIX_ASPECT_RATIO | (0 if fit_k3 else cv2.CALIB_FIX_K3)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
    try:
        rms, K, dist, _, _, std_in, _, per_view = cv2.calibrateCameraExtended(
            [v.object_points for v in views], [v.image_points for v in views], image_size,
            np.eye(3), np.zeros(5), flags=flags, criteria=criteria)
    except cv2.error as exc:
        raise UserError(f"the calibration did not converge (OpenCV: {str(exc).strip().splitlines()[-1]})",
                        source) from None
    dist = np.asarray(dist, float).ravel()[:5]
    std = np.asarray(std_in, float).ravel()
    if not (np.isfinite(rms) and np.isfinite(K).all() and np.isfinite(dist).all()):
        raise UserError(f"the calibration did not converge (reprojection error {rms}, focal {K[0, 0]})", source)
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
    sigma = {n: float(s) for n, s in zip(names, std) if np.isfinite(s) and s > 0}
    # with the aspect ratio fixed OpenCV frees fy and ties fx to it: fy's 1 sigma is the focal length's
    if "fy" in sigma:
        sigma["fx"] = sigma.pop("fy")
    return Calibration(np.asarray(K, float), dist, float(rms), [float(e) for e in np.ravel(per_view)], sigma,
                       tuple(image_size), [v.label for v in views])


def check_calibration(cal: Calibration, source: str | Path, max_error_px: float = MAX_ERROR_PX) -> None:
    """``UserError`` for a calibration that is not a camera: a reprojection error over
    ``max_error_px``, a focal length of 0 or less or over 20 image widths, a principal point
    outside the image's middle half. (The folding check is ``Camera.from_dict``'s.)"""
    w, h = cal.image_size
    f = float(cal.K[0, 0])
    cx, cy = float(cal.K[0, 2]), float(cal.K[1, 2])
    if cal.rms_px > max_error_px:
        worst = sorted(zip(cal.per_view_error_px, cal.labels), reverse=True)[:3]
        raise UserError(f"the calibration's reprojection error is {cal.rms_px:.2f} px (at most {max_error_px:g} px "
                        f"expected; worst views: {', '.join(f'{n} {e:.1f} px' for e, n in worst)}): a board that "
                        "moved or bent, a wrong --board, or frames of more than one camera setting", source)
    if not (0 < f < 20 * w):
        raise UserError(f"the calibration's focal length is {f:.1f} px for a {w} px wide image: it did not "
                        "converge (give views of the board at more angles)", source)
    if not (w / 4 < cx < 3 * w / 4 and h / 4 < cy < 3 * h / 4):
        raise UserError(f"the calibration's principal point ({cx:.0f}, {cy:.0f}) px is far from the centre of the "
                        f"{w}x{h} px image: it did not converge (give views of the board at more angles)", source)


def calibrated_camera_dict(cal: Calibration, board: Board, source: str | Path, *, frames_tried: int,
                           input_kind: str, fps: float | None = None, profile: Camera | None = None,
                           name: str | None = None, fit_k3: bool = False) -> dict:
    """The camera file of a calibration (``Camera.from_dict`` reads it back)."""
    w, h = cal.image_size
    f_px = float(cal.K[0, 0])
    has_sensor = profile is not None and profile.sensor_width_mm
    sensor_w = float(profile.sensor_width_mm) if has_sensor else None
    sensor_h = float(profile.sensor_height_mm) if has_sensor else None
    what = f"calibration: {board.spec}, {len(cal.labels)} views of {Path(source).name}"
    sources = {"focal_length": what, "principal_point": what, "distortion": what,
               "image_size": f"the calibration images ({w} x {h} px)",
               "sensor_size": f"profile {profile.name}" if has_sensor else "unknown (no --camera profile given)"}
    d = {"name": name or (f"{profile.name}_calibrated" if profile else Path(source).stem),
         "sensor_width_mm": sensor_w, "sensor_height_mm": sensor_h,
         "focal_length_mm": f_px * sensor_w / w if has_sensor else None,
         "focal_length_px": f_px, "principal_point_px": [float(cal.K[0, 2]), float(cal.K[1, 2])],
         "distortion": [float(x) for x in cal.distortion],
         "image_width_px": int(w), "image_height_px": int(h),
         "video_width_px": int(w), "video_height_px": int(h),
         "video_fps": float(fps) if fps else (profile.video_fps if profile else 30.0),
         "description": f"calibrated with uvrsab calibrate ({board.spec})"
                        + (f" on {profile.description}" if profile else ""),
         "calibrated": True, "reprojection_error_px": round(cal.rms_px, 4),
         "calibration": {"board": board.spec, "input": str(source), "input_kind": input_kind,
                         "frames_tried": int(frames_tried), "frames_used": len(cal.labels), "views": cal.labels,
                         "per_view_error_px": [round(e, 4) for e in cal.per_view_error_px],
                         "sigma": {k: round(v, 6) for k, v in cal.sigma.items()},
                         "fixed": ["aspect ratio (square pixels)"] + ([] if fit_k3 else ["k3 = 0"]),
                         "opencv": cv2.__version__},
         "sources": sources}
    if profile is not None:
        d["min_photo_interval_s"] = profile.min_photo_interval_s
    return d


def calibrate(source: str | Path, board: str | Board, out: str | Path, *, camera: str | None = None,
              max_frames: int = DEFAULT_MAX_FRAMES, min_views: int = MIN_VIEWS,
              max_error_px: float = MAX_ERROR_PX, fit_k3: bool = False, name: str | None = None,
              progress: Progress | None = None) -> dict:
    """Calibrate from ``source`` (a video, a photo folder or a photo) and write the camera file
    ``out`` atomically; returns its contents. Nothing is written on any refusal."""
    board = parse_board(board) if isinstance(board, str) else board
    profile = load_camera(camera) if camera is not None else None
    if min_views < 3:
        raise UserError(f"--min-views must be at least 3, got {min_views}")
    views, size, tried, meta = board_views(source, board, max_frames, progress)
    if not views:
        raise UserError(f"the board {board.spec} was not found in any of the {tried} frames looked at (check "
                        f"--board: a chessboard counts inner corners, {board.cols}x{board.rows} here)", source)
    if len(views) < min_views:
        raise UserError(f"the board {board.spec} was found in only {len(views)} of the {tried} frames looked at "
                        f"({', '.join(v.label for v in views)}); at least {min_views} views are needed, from "
                        "different angles", source)
    cal = calibrate_views(views, size, fit_k3=fit_k3, source=source)
    check_calibration(cal, source, max_error_px)
    d = calibrated_camera_dict(cal, board, source, frames_tried=tried, input_kind=meta["kind"], fps=meta["fps"],
                               profile=profile, name=name, fit_k3=fit_k3)
    Camera.from_dict(d, source=f"{source} (calibration result)")  # refuses a folding distortion, a bad focal
    atomic_write_json(Path(out), d)
    return d
