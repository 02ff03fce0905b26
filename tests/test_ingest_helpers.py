"""Synthetic inputs for the ingest, video and sync tests (no tests here).

A "flight": the camera yaws with a smooth random yaw-rate profile while flying north; the video
pans a textured panorama by the focal length times the yaw, so image motion and the log's yaw
rate are tied together by geometry. The log starts ``offset_s`` before the video.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

VIDEO_W, VIDEO_H = 320, 240
FOCAL_PX = 200.0


def yaw_profile_deg(t_s: np.ndarray, seed: int = 3) -> np.ndarray:
    """Heading (deg) over log time: a sum of slow random sinusoids (up to ~40 deg/s)."""
    rng = np.random.default_rng(seed)
    yaw = np.full_like(np.asarray(t_s, float), 40.0)
    for _ in range(6):
        f = rng.uniform(0.04, 0.35)
        a = rng.uniform(4.0, 15.0)
        yaw = yaw + a * np.sin(2 * np.pi * f * t_s + rng.uniform(0, 2 * np.pi))
    return yaw


def texture(width_px: int, height_px: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (height_px // 4, width_px // 4, 3), dtype=np.uint8)
    img = cv2.resize(base, (width_px, height_px), interpolation=cv2.INTER_CUBIC)
    for _ in range(300):
        x, y = int(rng.integers(0, width_px)), int(rng.integers(0, height_px))
        cv2.circle(img, (x, y), int(rng.integers(3, 14)), tuple(int(c) for c in rng.integers(0, 255, 3)), -1)
    return cv2.GaussianBlur(img, (3, 3), 0)


def make_pan_video(path: Path, offset_s: float, duration_s: float = 16.0, fps: float = 30.0,
                   blur_frames: tuple[int, ...] = (), seed: int = 3, yaw_fn=None) -> Path:
    """Video whose frame at video time t shows the panorama at the heading yaw(t + offset_s)
    (``yaw_fn(t_log)`` instead of the random profile when given)."""
    pano = texture(6000, VIDEO_H + 40)
    n = int(round(duration_s * fps))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (VIDEO_W, VIDEO_H))
    assert writer.isOpened()
    for i in range(n):
        t_log = i / fps + offset_s
        yaw = (yaw_fn or (lambda tt: yaw_profile_deg(tt, seed)))(np.array([t_log]))[0]
        x = 3000 + FOCAL_PX * np.radians(yaw)  # the view's centre column in the panorama
        m = np.float32([[1, 0, -(x - VIDEO_W / 2)], [0, 1, -20]])
        frame = cv2.warpAffine(pano, m, (VIDEO_W, VIDEO_H), flags=cv2.INTER_LINEAR)
        if i in blur_frames:
            frame = cv2.blur(frame, (15, 15))
        writer.write(frame)
    writer.release()
    return path


FLIGHT_LAT0, FLIGHT_LON0, FLIGHT_ALT0 = 26.51230, 80.23290, 126.0
GIMBAL_PITCH_DEG = -30.0
GIMBAL_YAW_REL_DEG = 10.0  # relative to the vehicle, as GIMBAL_DEVICE_ATTITUDE_STATUS with flags 0 logs it


def euler_to_quat(roll_deg, pitch_deg, yaw_deg):
    r, p, y = (np.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return [float(cr * cp * cy + sr * sp * sy), float(sr * cp * cy - cr * sp * sy),
            float(cr * sp * cy + sr * cp * sy), float(cr * cp * sy - sr * sp * cy)]
SPEED_N_M_S = 2.0
ALT_REL_M = 30.0


def flight_truth(t_log_s):
    """Ground truth of the synthetic flight at log times: lat, lon, alt_amsl_m, alt_rel_m, yaw."""
    t = np.asarray(t_log_s, float)
    north = SPEED_N_M_S * t
    east = 5.0 * np.sin(0.1 * t)
    from uvrsab_gcs.geo import LocalFrame

    frame = LocalFrame(FLIGHT_LAT0, FLIGHT_LON0, FLIGHT_ALT0)
    lat, lon, _ = frame.to_wgs84(east, north, ALT_REL_M)
    return {"lat": lat, "lon": lon, "alt_amsl_m": FLIGHT_ALT0 + ALT_REL_M + 0 * t, "alt_rel_m": ALT_REL_M + 0 * t,
            "east_m": east, "north_m": north, "yaw_deg": np.mod(yaw_profile_deg(t), 360.0)}


def write_tlog(path: Path, duration_s: float = 40.0, rate_hz: float = 25.0, utc0_s: float = 1.7e9,
               yaw_fn=None) -> Path:
    """A MAVLink .tlog of the synthetic flight (ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT and
    GIMBAL_DEVICE_ATTITUDE_STATUS), time-stamped as a ground station writes it."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    truth = flight_truth(t)
    vn = SPEED_N_M_S + 0 * t
    ve = 0.5 * np.cos(0.1 * t)
    yaw_rad = np.radians((yaw_fn or yaw_profile_deg)(t))
    out = bytearray()
    for i, ti in enumerate(t):
        boot_ms = int(ti * 1000)
        msgs = [
            mavlink.MAVLink_attitude_message(boot_ms, 0.01, -0.02, float((yaw_rad[i] + np.pi) % (2 * np.pi) - np.pi),
                                             0.0, 0.0, 0.0),
            mavlink.MAVLink_global_position_int_message(
                boot_ms, int(round(truth["lat"][i] * 1e7)), int(round(truth["lon"][i] * 1e7)),
                int(round(truth["alt_amsl_m"][i] * 1000)), int(round(truth["alt_rel_m"][i] * 1000)),
                int(round(vn[i] * 100)), int(round(ve[i] * 100)), 0, int(np.degrees(yaw_rad[i]) % 360 * 100)),
        ]
        if i % 5 == 0:
            msgs.append(mavlink.MAVLink_gimbal_device_attitude_status_message(
                0, 0, boot_ms, 0, euler_to_quat(0.0, GIMBAL_PITCH_DEG, GIMBAL_YAW_REL_DEG), 0.0, 0.0, 0.0, 0))
            msgs.append(mavlink.MAVLink_gps_raw_int_message(
                int(ti * 1e6), 3, int(round(truth["lat"][i] * 1e7)), int(round(truth["lon"][i] * 1e7)),
                int(round(truth["alt_amsl_m"][i] * 1000)), 80, 120, 200, 0, 14))
        for m in msgs:
            out += struct.pack(">Q", int(round((utc0_s + ti) * 1e6))) + m.pack(mav)
    path.write_bytes(bytes(out))
    return path


def make_nadir_video(path: Path, offset_s: float, duration_s: float = 14.0, fps: float = 30.0,
                     px_per_m: float = 20.0, seed: int = 3) -> Path:
    """A straight-down view of textured ground: the image turns with the heading yaw(t + offset)
    and slides with the synthetic flight's track (north at 2 m/s, a slow east sway)."""
    ground = texture(2400, 2400, seed=7)
    n = int(round(duration_s * fps))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (VIDEO_W, VIDEO_H))
    assert writer.isOpened()
    for i in range(n):
        t_log = i / fps + offset_s
        truth = flight_truth(np.array([t_log]))
        cx = 1200 + px_per_m * float(truth["east_m"][0])
        cy = 2000 - px_per_m * float(truth["north_m"][0])  # image rows grow southwards
        m = cv2.getRotationMatrix2D((cx, cy), float(yaw_profile_deg(np.array([t_log]), seed)[0]), 1.0)
        m[:, 2] += np.array([VIDEO_W / 2 - cx, VIDEO_H / 2 - cy])
        writer.write(cv2.warpAffine(ground, m, (VIDEO_W, VIDEO_H), flags=cv2.INTER_LINEAR))
    writer.release()
    return path
