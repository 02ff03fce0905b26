"""What the survey planners (roof, frontal) share about the capture: the speed, the distance
between captures and the front overlap that follow from the settings; the capture counts of the
mode's summary (all three planners)."""

from __future__ import annotations

from .feasibility import DEFAULT_MIN_PHOTO_INTERVAL_S, VehicleProfile

# the slowest survey speed the planner picks by itself to give the camera its photo interval (the
# ``speed_m_s`` setting's own minimum): a plan that would need slower is flagged (photo_interval)
MIN_PHOTO_SURVEY_SPEED_M_S = 0.1


def photo_speed_m_s(speed_m_s: float, step_m: float, min_photo_interval_s: float | None) -> float:
    """``speed_m_s`` slowed so that photos ``step_m`` apart are at least the camera's
    ``min_photo_interval_s`` apart in time (as DJI's mapping apps do), but not below
    ``MIN_PHOTO_SURVEY_SPEED_M_S``."""
    interval = DEFAULT_MIN_PHOTO_INTERVAL_S if min_photo_interval_s is None else float(min_photo_interval_s)
    if interval <= 0 or step_m <= 0:
        return speed_m_s
    return min(speed_m_s, max(MIN_PHOTO_SURVEY_SPEED_M_S, step_m / interval))


def survey_speed(s, vehicle: VehicleProfile, trigger_m: float, along_m: float,
                 min_photo_interval_s: float | None = None) -> tuple[float, float, float]:
    """``(speed_m_s, capture_step_m, front_overlap)`` of a pass for settings ``s`` (``capture``,
    ``speed_m_s``, ``fps``, ``front_overlap``). Photos: the given speed, or the vehicle's cruise
    speed slowed to give the camera ``min_photo_interval_s`` between photos (``photo_speed_m_s``),
    one photo every ``trigger_m``. Video: the speed at which frames sampled at ``fps`` are
    ``trigger_m`` apart (or the given speed), capped at the vehicle's maximum; the frames are then
    ``speed / fps`` apart, and the front overlap is what that leaves of ``along_m``, the image's
    footprint along the pass."""
    if s.capture == "video":
        speed = s.speed_m_s if s.speed_m_s is not None else s.fps * trigger_m
        speed = min(speed, vehicle.max_speed_m_s)
        step_m = speed / s.fps
        return speed, step_m, 1.0 - step_m / along_m
    if s.speed_m_s is not None:  # the user's speed: the feasibility check says if photos come too fast
        return s.speed_m_s, trigger_m, s.front_overlap
    return photo_speed_m_s(vehicle.cruise_speed_m_s, trigger_m, min_photo_interval_s), trigger_m, s.front_overlap


def add_capture_counts(summary: dict, mode: str, frame_count: int, photo_count: int) -> dict:
    """The summary's last keys: ``frame_count`` and ``photo_count`` 0 for video, else
    ``photo_count``."""
    if mode == "video":
        summary["frame_count"] = frame_count
        summary["photo_count"] = 0
    else:
        summary["photo_count"] = photo_count
    return summary
