"""Camera models: named profiles for survey drones (``cameras.json``, in the format of a user's
camera file, read by the same ``Camera.from_dict``), intrinsics, and the survey formulas.

The formulas are QGroundControl's (``CameraCalc``):

* ground-sampling distance ``GSD = D * sensor_width / (image_width * focal_length)``,
* image footprint ``width = GSD * image_width``, ``height = GSD * image_height``,
* lane spacing ``= footprint across track * (1 - side overlap)``,
* trigger distance ``= footprint along track * (1 - front overlap)``,

with the camera in landscape (its long side across the track). ``D`` is the distance from the
camera to the surface being imaged (the roof or facade, not the ground).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .dataset import read_json_file
from .errors import UserError


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with a photo mode and a video mode on the same sensor.

    Video modes keep the sensor's full width and crop its height (as DJI and most drone
    cameras do), so video intrinsics scale with ``video_width_px``. ``distortion`` holds Brown
    coefficients (k1, k2, p1, p2, k3) in OpenCV order for the photo mode's normalised
    coordinates (they are the same for the video crop).
    """

    name: str
    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int
    video_width_px: int
    video_height_px: int
    video_fps: float = 30.0
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    description: str = ""
    # the shortest time between two photos the camera takes (saving a 12 MP JPEG): DJI's interval
    # shots start at 2 s on the Mini/Mavic class; the planner's check flags a plan that asks for less
    min_photo_interval_s: float = 2.0

    def size_px(self, mode: str = "photo") -> tuple[int, int]:
        if mode == "photo":
            return self.image_width_px, self.image_height_px
        if mode == "video":
            return self.video_width_px, self.video_height_px
        raise ValueError(f"camera mode must be 'photo' or 'video', not {mode!r}")

    def focal_px(self, mode: str = "photo", width_px: int | None = None) -> float:
        """Focal length in pixels for the mode, optionally for frames resized to ``width_px``."""
        w = width_px or self.size_px(mode)[0]
        return self.focal_length_mm / self.sensor_width_mm * w

    def intrinsics(self, mode: str = "photo", width_px: int | None = None,
                   height_px: int | None = None) -> np.ndarray:
        """3x3 pinhole matrix K for the mode (square pixels, principal point at the centre)."""
        w0, h0 = self.size_px(mode)
        w = width_px or w0
        h = height_px or (round(h0 * w / w0) if width_px else h0)
        f = self.focal_px(mode, w)
        return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])

    def fov_deg(self, mode: str = "photo") -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees."""
        w, h = self.size_px(mode)
        f = self.focal_px(mode)
        return math.degrees(2 * math.atan(w / (2 * f))), math.degrees(2 * math.atan(h / (2 * f)))

    def gsd_m(self, distance_m: float, mode: str = "photo") -> float:
        """Ground-sampling distance (metres per pixel) at ``distance_m`` from the camera."""
        w, _ = self.size_px(mode)
        return distance_m * self.sensor_width_mm / (w * self.focal_length_mm)

    def footprint_m(self, distance_m: float, mode: str = "photo") -> tuple[float, float]:
        """Width and height in metres of the image on a surface ``distance_m`` away, square on."""
        w, h = self.size_px(mode)
        gsd = self.gsd_m(distance_m, mode)
        return gsd * w, gsd * h

    def lane_spacing_m(self, distance_m: float, side_overlap: float, mode: str = "photo") -> float:
        """Distance between adjacent survey lanes for ``side_overlap`` (0..1), landscape."""
        _check_overlap(side_overlap, "side_overlap")
        return self.footprint_m(distance_m, mode)[0] * (1.0 - side_overlap)

    def trigger_distance_m(self, distance_m: float, front_overlap: float, mode: str = "photo") -> float:
        """Distance between consecutive photos along a lane for ``front_overlap`` (0..1), landscape."""
        _check_overlap(front_overlap, "front_overlap")
        return self.footprint_m(distance_m, mode)[1] * (1.0 - front_overlap)

    def distance_for_gsd_m(self, gsd_m: float, mode: str = "photo") -> float:
        """Distance at which the camera achieves ``gsd_m`` metres per pixel."""
        w, _ = self.size_px(mode)
        return gsd_m * w * self.focal_length_mm / self.sensor_width_mm

    def as_dict(self) -> dict:
        d = asdict(self)
        d["distortion"] = list(self.distortion)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "Camera":
        required = ("name", "sensor_width_mm", "sensor_height_mm", "focal_length_mm",
                    "image_width_px", "image_height_px")
        missing = [k for k in required if k not in d]
        if missing:
            raise UserError(f"camera file is missing {', '.join(missing)}", source)
        unknown = set(d) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise UserError(f"camera file has unknown fields: {', '.join(sorted(unknown))}", source)
        try:
            vals = dict(d)
            vals.setdefault("video_width_px", vals["image_width_px"])
            vals.setdefault("video_height_px", round(vals["video_width_px"] * 9 / 16))
            for k in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm", "video_fps"):
                if k in vals:
                    vals[k] = float(vals[k])
            for k in ("image_width_px", "image_height_px", "video_width_px", "video_height_px"):
                vals[k] = int(vals[k])
            dist = tuple(float(x) for x in vals.get("distortion", (0, 0, 0, 0, 0)))
            vals["distortion"] = (dist + (0.0,) * 5)[:5]
        except (TypeError, ValueError) as exc:
            raise UserError(f"camera file has a non-numeric value ({exc})", source) from None
        cam = cls(**vals)
        for k in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm", "image_width_px",
                  "image_height_px", "video_width_px", "video_height_px"):
            if getattr(cam, k) <= 0:
                raise UserError(f"camera {k} must be positive", source)
        return cam

    def with_video(self, width_px: int, height_px: int, fps: float | None = None) -> "Camera":
        """The same camera recording video at another resolution (and frame rate)."""
        return replace(self, video_width_px=width_px, video_height_px=height_px,
                       video_fps=self.video_fps if fps is None else fps)


def _check_overlap(value: float, name: str) -> None:
    if not 0.0 <= value < 1.0:
        raise UserError(f"{name} must be in [0, 1), got {value}")


PROFILES_FILE = Path(__file__).with_name("cameras.json")  # the built-in profiles, as camera files are written
CAMERAS: dict[str, Camera] = {d["name"]: Camera.from_dict(d, source=str(PROFILES_FILE))
                              for d in read_json_file(PROFILES_FILE, "camera profiles")}

DEFAULT_CAMERA = "mavic_mini"


def load_camera(name_or_path: str | Path | None = None) -> Camera:
    """A camera by profile name, or from a JSON file with ``Camera``'s fields."""
    if name_or_path is None:
        return CAMERAS[DEFAULT_CAMERA]
    key = str(name_or_path)
    if key in CAMERAS:
        return CAMERAS[key]
    path = Path(key)
    if not path.suffix and not path.exists():
        raise UserError(f"unknown camera {key!r}; profiles: {', '.join(CAMERAS)} (or a camera.json file)")
    d = read_json_file(path, "camera file")
    if not isinstance(d, dict):
        raise UserError("camera file must hold a JSON object", path)
    d.setdefault("name", path.stem)
    return Camera.from_dict(d, source=str(path))
