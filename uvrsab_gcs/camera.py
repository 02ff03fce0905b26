"""Camera models: named profiles for survey drones (``cameras.json``, in the format of a user's
camera file, read by the same ``Camera.from_dict``), intrinsics, and the survey formulas.

The formulas are QGroundControl's (``CameraCalc``):

* ground-sampling distance ``GSD = D * sensor_width / (image_width * focal_length)``,
* image footprint ``width = GSD * image_width``, ``height = GSD * image_height``,
* lane spacing ``= footprint across track * (1 - side overlap)``,
* trigger distance ``= footprint along track * (1 - front overlap)``,

with the camera in landscape (its long side across the track). ``D`` is the distance from the
camera to the surface being imaged (the roof or facade, not the ground).

A camera file may also be a calibration (``uvrsab calibrate`` writes one): ``focal_length_px`` and
``principal_point_px`` at the file's image size, ``calibrated: true``, ``reprojection_error_px`` and
``calibration`` (board, frames used); its sensor size may then be unknown (null). ``sources`` says
where each nominal value came from (EXIF, a DJI subtitle, a profile, a calibration).
Loading refuses a focal length of 0 or less and a distortion that folds the image inside the frame
(``check_distortion_monotonic``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import UserError
from .files import read_json_file


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with a photo mode and a video mode on the same sensor.

    Video modes keep the sensor's full width and crop its height (as DJI and most drone
    cameras do), so video intrinsics scale with ``video_width_px``. ``distortion`` holds Brown
    coefficients (k1, k2, p1, p2, k3) in OpenCV order for the photo mode's normalised
    coordinates (they are the same for the video crop).
    """

    name: str
    sensor_width_mm: float | None  # None only for a calibration made without a known sensor
    sensor_height_mm: float | None
    focal_length_mm: float | None  # None only when focal_length_px is given and the sensor unknown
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
    # a calibration's (or a nominal value without a sensor size): the focal length in pixels at
    # image_width_px, and the principal point (cx, cy) at the image size; None: from the mm values, the centre
    focal_length_px: float | None = None
    principal_point_px: tuple[float, float] | None = None
    calibrated: bool = False  # the intrinsics were measured (a board calibration): the sfm stage keeps them
    reprojection_error_px: float | None = None
    calibration: dict | None = field(default=None, compare=False)  # board, frames used, input (a record)
    sources: dict = field(default_factory=dict, compare=False)  # value -> where it came from

    def size_px(self, mode: str = "photo") -> tuple[int, int]:
        if mode == "photo":
            return self.image_width_px, self.image_height_px
        if mode == "video":
            return self.video_width_px, self.video_height_px
        raise ValueError(f"camera mode must be 'photo' or 'video', not {mode!r}")

    def focal_px(self, mode: str = "photo", width_px: int | None = None) -> float:
        """Focal length in pixels for the mode, optionally for frames resized to ``width_px``
        (both modes span the sensor's width, so the focal length scales with the width)."""
        w = width_px or self.size_px(mode)[0]
        if self.focal_length_px is not None:
            return self.focal_length_px * w / self.image_width_px
        return self.focal_length_mm / self.sensor_width_mm * w

    def intrinsics(self, mode: str = "photo", width_px: int | None = None,
                   height_px: int | None = None) -> np.ndarray:
        """3x3 pinhole matrix K for the mode (square pixels; the principal point at the centre, or
        the calibrated one's offset from the centre scaled to the size)."""
        w0, h0 = self.size_px(mode)
        w = width_px or w0
        h = height_px or (round(h0 * w / w0) if width_px else h0)
        f = self.focal_px(mode, w)
        cx, cy = w / 2.0, h / 2.0
        if self.principal_point_px is not None:
            scale = w / self.image_width_px
            cx += (self.principal_point_px[0] - self.image_width_px / 2.0) * scale
            cy += (self.principal_point_px[1] - self.image_height_px / 2.0) * scale
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def fov_deg(self, mode: str = "photo") -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees."""
        w, h = self.size_px(mode)
        f = self.focal_px(mode)
        return math.degrees(2 * math.atan(w / (2 * f))), math.degrees(2 * math.atan(h / (2 * f)))

    def gsd_m(self, distance_m: float, mode: str = "photo") -> float:
        """Ground-sampling distance (metres per pixel) at ``distance_m`` from the camera."""
        return distance_m / self.focal_px(mode)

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
        return gsd_m * self.focal_px(mode)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["distortion"] = list(self.distortion)
        if self.principal_point_px is not None:
            d["principal_point_px"] = list(self.principal_point_px)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> "Camera":
        d = {k: v for k, v in d.items() if not (v is None and k in _NULLABLE)}
        has_px = "focal_length_px" in d
        required = ("name", "image_width_px", "image_height_px") + (
            () if has_px else ("sensor_width_mm", "sensor_height_mm", "focal_length_mm"))
        missing = [k for k in required if k not in d]
        if missing:
            raise UserError(f"camera file is missing {', '.join(missing)}", source)
        unknown = set(d) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise UserError(f"camera file has unknown fields: {', '.join(sorted(unknown))}", source)
        try:
            vals = dict(d)
            vals.setdefault("video_width_px", vals["image_width_px"])
            vals.setdefault("video_height_px", round(int(vals["video_width_px"]) * 9 / 16))
            for k in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm", "video_fps", "focal_length_px",
                      "reprojection_error_px"):
                if k in vals:
                    vals[k] = float(vals[k])
            for k in ("image_width_px", "image_height_px", "video_width_px", "video_height_px"):
                vals[k] = int(vals[k])
            dist = tuple(float(x) for x in vals.get("distortion", (0, 0, 0, 0, 0)))
            vals["distortion"] = (dist + (0.0,) * 5)[:5]
            if "principal_point_px" in vals:
                cx, cy = (float(x) for x in vals["principal_point_px"])
                vals["principal_point_px"] = (cx, cy)
        except (TypeError, ValueError) as exc:
            raise UserError(f"camera file has a non-numeric value ({exc})", source) from None
        if not isinstance(vals.get("calibrated", False), bool):
            raise UserError(f"camera calibrated must be true or false, not {vals['calibrated']!r}", source)
        for k in ("sources", "calibration"):
            if k in vals and not isinstance(vals[k], dict):
                raise UserError(f"camera {k} must be a JSON object, not {vals[k]!r}", source)
        _check_positive(vals, source)
        if ("sensor_width_mm" in vals) != ("sensor_height_mm" in vals):
            raise UserError("camera file gives one of sensor_width_mm and sensor_height_mm: give both, or neither "
                            "with focal_length_px", source)
        if "principal_point_px" in vals:
            cx, cy = vals["principal_point_px"]
            if not (0 < cx < vals["image_width_px"] and 0 < cy < vals["image_height_px"]):
                raise UserError(f"camera principal_point_px ({cx:g}, {cy:g}) is outside the {vals['image_width_px']} x "
                                f"{vals['image_height_px']} px image", source)
        if has_px and vals.get("sensor_width_mm") is not None:
            implied_mm = vals["focal_length_px"] * vals["sensor_width_mm"] / vals["image_width_px"]
            given_mm = vals.setdefault("focal_length_mm", implied_mm)
            if abs(given_mm / implied_mm - 1.0) > 0.01:
                raise UserError(f"camera focal_length_px {vals['focal_length_px']:g} (at {vals['image_width_px']} px "
                                f"on a {vals['sensor_width_mm']:g} mm wide sensor: {implied_mm:.3f} mm) disagrees with "
                                f"focal_length_mm {given_mm:g}; give one of them", source)
        for k in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm"):
            vals.setdefault(k, None)
        cam = cls(**vals)
        check_distortion_monotonic(cam, source)
        return cam

    def with_video(self, width_px: int, height_px: int, fps: float | None = None) -> "Camera":
        """The same camera recording video at another resolution (and frame rate)."""
        return replace(self, video_width_px=width_px, video_height_px=height_px,
                       video_fps=self.video_fps if fps is None else fps)


_NULLABLE = ("sensor_width_mm", "sensor_height_mm", "focal_length_mm", "focal_length_px", "principal_point_px",
             "reprojection_error_px", "calibration")


def _check_positive(vals: dict, source: str | None) -> None:
    """A size or focal length of 0 or less is a typo (or a unit mix-up), never a camera."""
    for k in ("focal_length_mm", "focal_length_px", "sensor_width_mm", "sensor_height_mm", "image_width_px",
              "image_height_px", "video_width_px", "video_height_px"):
        v = vals.get(k)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UserError(f"camera {k} must be positive, got {v:g}", source)


def corner_radius(cam: Camera) -> float:
    """The normalised radius (pixels over the focal length) of the image corner farthest from the
    principal point, in the photo mode (the video modes are crops of it)."""
    K = cam.intrinsics("photo")
    w, h = cam.image_width_px, cam.image_height_px
    dx = max(K[0, 2], w - K[0, 2])
    dy = max(K[1, 2], h - K[1, 2])
    return math.hypot(dx, dy) / K[0, 0]


def radial_fold_radius(k1: float, k2: float, k3: float, r_image: float) -> float | None:
    """Where the radial mapping ``r_d(r) = r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` stops increasing
    before it reaches the distorted radius ``r_image`` (the image corner): the ideal radius ``r``
    at the turn, or None when ``r_d`` rises monotonically past ``r_image`` (then every pixel of
    the frame has one ray; a turn beyond the frame is harmless and common in calibrations)."""
    r = np.linspace(0.0, 4.0 * r_image, 8001)[1:]
    r2 = r * r
    slope = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 ** 2 + 7.0 * k3 * r2 ** 3
    r_d = r * (1.0 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3)
    reached = np.flatnonzero(r_d >= r_image)
    end = reached[0] if len(reached) else len(r)
    bad = np.flatnonzero(slope[:end + 1] <= 0.0)
    if len(bad):
        return float(r[bad[0]])
    return None if len(reached) else float(r[-1])


def check_distortion_monotonic(cam: Camera, source: str | None = None) -> None:
    """``UserError`` when the camera's radial distortion folds the image inside the frame (two rays
    on one pixel): ``r_d(r)`` must increase from the centre out to the image corner."""
    k1, k2, _, _, k3 = cam.distortion
    if not (k1 or k2 or k3):
        return
    if not all(math.isfinite(k) for k in cam.distortion):
        raise UserError(f"camera distortion {list(cam.distortion)} is not finite", source)
    r_image = corner_radius(cam)
    fold = radial_fold_radius(k1, k2, k3, r_image)
    if fold is not None:
        f_px = cam.focal_px("photo")
        raise UserError(f"camera distortion k1={k1:g}, k2={k2:g}, k3={k3:g} folds the image: the radial mapping "
                        f"r_d(r) stops increasing at r = {fold:.3f} ({fold * f_px:.0f} px from the centre), inside "
                        f"the frame (its corner at r_d = {r_image:.3f}, {r_image * f_px:.0f} px); is a sign or an "
                        "exponent wrong?", source)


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


# ---------------------------------------------------------------------------------------------
# the nominal camera from the files themselves (photo EXIF, a DJI subtitle's focal length)

FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # 43.27 mm: what "35 mm equivalent" is measured against


def _mm(v: float) -> str:
    return f"{v:.4g} mm"


def nominal_photo_camera(width_px: int, height_px: int, *, model: str = "", focal_length_mm: float | None = None,
                         focal_length_35mm_mm: float | None = None, focal_plane_sensor_mm: tuple[float, float] | None = None,
                         exif_size_px: tuple[int, int] | None = None, profile: Camera | None = None,
                         profile_why: str = "") -> Camera:
    """The nominal camera of photos ``width_px`` x ``height_px`` from their EXIF, over a built-in
    ``profile`` (the one of the EXIF model name, or the one the user named; ``profile_why`` says
    which): the focal length from EXIF ``FocalLength``; the sensor's size from EXIF
    ``FocalPlaneXResolution`` (``focal_plane_sensor_mm``), else the profile's, else from the 35 mm
    equivalent (the image's diagonal against 43.27 mm, as CIPA defines it); the 35 mm equivalent
    alone gives the focal length in pixels when there is nothing else. ``sources`` says which."""
    src: dict[str, str] = {}
    name = profile.name if profile else (model or "exif")
    pname = f"profile {profile.name}" if profile else ""
    diag_px = math.hypot(width_px, height_px)
    f_mm, sw_mm, sh_mm, f_px = None, None, None, None
    if focal_length_mm:
        f_mm = focal_length_mm
        src["focal_length"] = f"exif FocalLength {_mm(f_mm)}"
    elif profile:
        f_mm = profile.focal_length_mm
        src["focal_length"] = f"{pname} ({_mm(f_mm)}; no FocalLength in EXIF)"
    if focal_plane_sensor_mm:
        sw_mm, sh_mm = focal_plane_sensor_mm
        src["sensor_size"] = (f"exif FocalPlaneXResolution and ExifImageWidth ({sw_mm:.4g} x {sh_mm:.4g} mm)")
    elif profile and profile.sensor_width_mm:
        sw_mm, sh_mm = profile.sensor_width_mm, profile.sensor_height_mm
        src["sensor_size"] = f"{pname} ({sw_mm:.4g} x {sh_mm:.4g} mm)"
    elif focal_length_35mm_mm and f_mm:
        diag_mm = FULL_FRAME_DIAGONAL_MM * f_mm / focal_length_35mm_mm
        sw_mm, sh_mm = diag_mm * width_px / diag_px, diag_mm * height_px / diag_px
        src["sensor_size"] = (f"exif FocalLengthIn35mmFilm {focal_length_35mm_mm:g} mm over FocalLength "
                              f"{_mm(f_mm)}: the image's diagonal {diag_mm:.4g} mm ({sw_mm:.4g} x {sh_mm:.4g} mm)")
    elif focal_length_35mm_mm:
        f_px = focal_length_35mm_mm / FULL_FRAME_DIAGONAL_MM * diag_px
        src["focal_length"] = (f"exif FocalLengthIn35mmFilm {focal_length_35mm_mm:g} mm: {f_px:.1f} px on the "
                               f"image's diagonal ({diag_px:.0f} px against 43.27 mm)")
        src["sensor_size"] = "unknown (no FocalPlaneXResolution, no profile)"
    if f_px is None and not (f_mm and sw_mm):
        fallback = CAMERAS[DEFAULT_CAMERA]
        f_mm = f_mm or fallback.focal_length_mm
        sw_mm, sh_mm = fallback.sensor_width_mm, fallback.sensor_height_mm
        src.setdefault("focal_length", f"assumed: default profile {fallback.name} ({_mm(f_mm)})")
        src["sensor_size"] = (f"assumed: default profile {fallback.name} ({sw_mm:.4g} x {sh_mm:.4g} mm); "
                              "EXIF gives no sensor size and no 35 mm equivalent")
    if focal_length_35mm_mm and f_mm and sw_mm and "FocalLengthIn35mmFilm" not in src["sensor_size"]:
        implied = f_mm * FULL_FRAME_DIAGONAL_MM / math.hypot(sw_mm, sh_mm)
        agree = abs(implied / focal_length_35mm_mm - 1.0)
        src["focal_length_35mm"] = (f"exif FocalLengthIn35mmFilm {focal_length_35mm_mm:g} mm; the focal length on "
                                    f"the sensor gives {implied:.1f} mm ({100 * agree:.1f} % apart"
                                    f"{': check the camera' if agree > 0.05 else ''})")
    size = f"the photo files ({width_px} x {height_px} px)"
    if exif_size_px and tuple(exif_size_px) != (width_px, height_px):
        size += f", downscaled from EXIF ExifImageWidth/Length {exif_size_px[0]} x {exif_size_px[1]} px"
    src["image_size"] = size
    src["principal_point"] = "assumed: the image centre"
    dist = profile.distortion if profile else (0.0,) * 5
    src["distortion"] = f"{pname}" if profile and any(dist) else "assumed: none (zero)"
    if profile:
        src["profile"] = f"{profile.name}" + (f" ({profile_why})" if profile_why else "")
    video_w, video_h = (profile.video_width_px, profile.video_height_px) if profile else (width_px, height_px)
    return Camera(name=name, sensor_width_mm=sw_mm, sensor_height_mm=sh_mm, focal_length_mm=f_mm,
                  image_width_px=int(width_px), image_height_px=int(height_px),
                  video_width_px=int(video_w), video_height_px=int(video_h),
                  video_fps=profile.video_fps if profile else 30.0, distortion=tuple(dist),
                  description=profile.description if profile else f"{model} (from EXIF)".strip(),
                  min_photo_interval_s=profile.min_photo_interval_s if profile else 2.0,
                  focal_length_px=f_px, sources=src)


def video_crop_text(cam: Camera) -> str:
    """Which part of the sensor the video mode records: the full width, the height cropped to the
    video's aspect (the whole sensor when the aspects agree within 3 %)."""
    w, h = cam.video_width_px, cam.video_height_px
    g = math.gcd(w, h)
    aspect = f"{w // g}:{h // g}" if g > 1 else f"{w}x{h}"
    if cam.sensor_width_mm:
        width, height, unit = cam.sensor_width_mm, cam.sensor_height_mm, "mm"
    else:
        width, height, unit = cam.image_width_px, cam.image_height_px, "px"
    crop_h = width * h / w
    if abs(crop_h / height - 1.0) <= 0.03:
        return f"the whole sensor ({width:.4g} x {height:.4g} {unit}; a {aspect} video)"
    if crop_h > height:
        return (f"assumed: the sensor's full width ({width:.4g} {unit}); a {aspect} video is taller than the "
                f"sensor's {width:.4g} x {height:.4g} {unit}, which this model does not crop: check the focal length")
    return (f"the sensor's full width ({width:.4g} {unit}), its height cropped to {aspect}: "
            f"{width:.4g} x {crop_h:.3g} {unit} of {width:.4g} x {height:.4g} {unit}")


# DJI quotes (and its subtitles write) 35 mm equivalents rounded to the millimetre: 24 mm for the
# Mavic Mini whose 4.49 mm lens on its 1/2.3" sensor is 25.3 mm; a subtitle further than this from the
# profile's own equivalent is another lens or a zoom (or the wrong profile), nearer it is the same lens
SRT_FOCAL_AGREES = 0.08


def nominal_video_camera(cam: Camera, width_px: int, height_px: int, fps: float | None = None, *,
                         camera_why: str = "", srt_focal_35mm_mm: float | None = None,
                         srt_detail: str = "", from_profile: bool = True, default_profile: bool = False) -> Camera:
    """The nominal camera of a video ``width_px`` x ``height_px``: ``cam`` (a profile, or the
    user's camera file when ``from_profile`` is false: kept as given) recording at that size. The
    focal length comes from the DJI subtitle's ``focal_len`` (a 35 mm equivalent, on the sensor's
    diagonal) where the aircraft writes one: always over the ``default_profile`` (no camera named),
    over a named profile when it is more than ``SRT_FOCAL_AGREES`` from the profile's own equivalent
    (a zoom or another lens); nearer, the profile's millimetres are the more precise figure.
    ``sources`` says where each value came from and which crop of the sensor the video is."""
    cam = cam.with_video(width_px, height_px, fps)
    if cam.calibrated or not from_profile:
        src = dict(cam.sources) or {k: camera_why for k in ("focal_length", "principal_point", "distortion")}
        src["video_crop"] = video_crop_text(cam)
        return replace(cam, sources=src)
    src = {"profile": cam.name + (f" ({camera_why})" if camera_why else ""),
           "focal_length": f"profile {cam.name} ({_mm(cam.focal_length_mm)})",
           "sensor_size": f"profile {cam.name} ({cam.sensor_width_mm:.4g} x {cam.sensor_height_mm:.4g} mm)",
           "image_size": f"the video ({width_px} x {height_px} px)",
           "principal_point": "assumed: the image centre",
           "distortion": f"profile {cam.name}" if any(cam.distortion) else "assumed: none (zero)"}
    if srt_focal_35mm_mm and cam.sensor_width_mm:
        diag_mm = math.hypot(cam.sensor_width_mm, cam.sensor_height_mm)
        f_mm = srt_focal_35mm_mm * diag_mm / FULL_FRAME_DIAGONAL_MM
        profile_35mm = cam.focal_length_mm * FULL_FRAME_DIAGONAL_MM / diag_mm
        apart = srt_focal_35mm_mm / profile_35mm - 1.0
        srt_text = (f"srt focal_len {srt_focal_35mm_mm:g} mm (35 mm equivalent{', ' + srt_detail if srt_detail else ''}) "
                    f"on profile {cam.name}'s sensor diagonal: {_mm(f_mm)}")
        if default_profile or abs(apart) > SRT_FOCAL_AGREES:
            src["focal_length"] = (f"{srt_text} ({100 * apart:+.1f} % from the profile's {_mm(cam.focal_length_mm)}, "
                                   f"{profile_35mm:.1f} mm equivalent)")
            cam = replace(cam, focal_length_mm=f_mm)
        else:
            src["focal_length"] += (f"; the subtitle's {srt_text} agrees within {100 * abs(apart):.1f} % (a rounded "
                                    "35 mm equivalent): the profile's millimetres kept")
    src["video_crop"] = video_crop_text(cam)
    return replace(cam, sources=src)
