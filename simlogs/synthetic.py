"""``uvrsab sim flight``: plan a capture mission, fly it, render the video, write real telemetry.

``synthetic_flight(site_path, mode, buildings, out_dir, ...)`` plans the mission with
``missions.plan.plan_mission``, flies it with the kinematic model (``simlogs.kinematics``: a
direct playback, no MAVLink), renders the camera along the flown path (``simlogs.render``) and
writes, atomically (a temporary folder renamed into place at the end):

``video.mp4``         the rendered video (mp4v), ``fps`` frames per second, the given resolution
``camera.json``       the camera as a user has it: the nominal profile (``--camera``) at the video's size,
                      also the camera in ``mission.json``; under ``--noise field`` the video was
                      filmed by a true camera that differs from it (``truth.json``'s ``camera``)
``flight.tlog``       MAVLink telemetry log (pymavlink): HEARTBEAT, SYSTEM_TIME, GLOBAL_POSITION_INT,
                      GPS_RAW_INT, ATTITUDE, SCALED_PRESSURE, GIMBAL_DEVICE_ATTITUDE_STATUS,
                      MOUNT_ORIENTATION, CAMERA_CAPTURE_STATUS and CAMERA_IMAGE_CAPTURED
``flight.SRT``        DJI-style subtitles, one per video frame (Mini 3 / Mavic 3 layout)
``mission.json``      the planned mission
``truth.json``        ground truth from the world's geometry (``simlogs.world.world_truth``), and
                      ``camera`` (nominal and true intrinsics, distortion, rolling-shutter readout),
                      ``field_draws`` (every value the noise profile drew for this flight),
                      ``gps_multipath`` (the steps) and ``video_encoding`` (codec, bitrates)
``simulated.json``    the marker that says the flight was rendered here (``{"simulator", "noise",
                      "seed", "description"}``, no truth): ingest finds it beside the video or log
                      and records ``capture["simulated"]``, so the stages publish their figures
                      as ``simulated``
``frames_truth/``     ``poses.json`` (per frame: true time, position, camera rotation; the true K and
                      distortion, the rolling shutter's row times, exposure and white-balance gains)
                      and the true telemetry offset; ``depth/NNNNN.npy`` and ``labels/NNNNN.png`` if
                      asked (as rendered: with the rolling shutter, of the frame's central instant)

The video records from the mission's ``video_start`` to ``video_stop`` events, or (photo
missions) from the first to the last photo. Noise follows ``simlogs.noise.NoiseModel``; the log's
video-start time is ``time_offset_s`` later than the true one, and nothing in the outputs but
``frames_truth/poses.json`` says so. The same seed gives the same files.

``--noise field`` (``simlogs.noise.FIELD_NOISE``) renders through the true camera (focal length
and principal point off the nominal, lens distortion), a rolling shutter (each band of rows from
the pose at its own time), motion blur, exposure and white-balance drift, vignetting and a tilted,
jittering gimbal; the kinematic flight is pushed by wind gusts (the logs follow the pushed path,
with their noise), the GPS has multipath steps and the barometer a slow drift. No H.264 encoder is
in this OpenCV build, so the codec loss is that of its MPEG-4 Part 2 encoder (mp4v, inter-frame
DCT coding like H.264) held to ``MPEG4_BITS_PER_H264_BIT`` times the H.264 bitrate of the profile.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import secrets
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from uvrsab_gcs.camera import Camera, load_camera
from uvrsab_gcs.dataset import atomic_write_json, dumps
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.rotations import euler_deg_to_quat

from .noise import (FieldDraws, NoiseModel, check_distortion_does_not_fold, draw_field_terms, exposure_gains,
                    load_noise, multipath_events, multipath_offsets_m, noise_name, random_walk, vignetting_map,
                    white_balance_gains, wind_of)
from .render import CameraPose, Renderer, world_from_camera
from .world import World, load_world, world_truth

DEFAULT_CAMERA = "sim_720p"
DEFAULT_FPS = 10.0
DEFAULT_RESOLUTION = (1280, 720)
LOG_START_UTC = dt.datetime(2022, 3, 15, 4, 30, 0, tzinfo=dt.timezone.utc)  # 10:00 at Kanpur
BOOT_BEFORE_START_S = 30.0  # the autopilot booted this long before the trajectory starts
SYSID, AUTOPILOT_COMP, CAMERA_COMP, GIMBAL_COMP = 1, 1, 100, 154
SIMULATED_MARKER = "simulated.json"  # uvrsab_gcs.ingest.SIMULATED_MARKER reads it
# No H.264 encoder here (OpenCV's wheel has none; its FFmpeg offers MPEG-4 Part 2, VP9, MJPEG): the
# field profile's codec loss is MPEG-4 Part 2's at this many times the H.264 bitrate. Codec
# comparisons put H.264 at the quality of MPEG-4 Part 2 with 1.5 to 2 times its bitrate, so 1.5 is
# the harsh end: the stand-in is no cleaner than the H.264 video it stands for.
MPEG4_BITS_PER_H264_BIT = 1.5


@dataclass
class FlightSettings:
    """What ``synthetic_flight`` renders and writes."""

    fps: float = DEFAULT_FPS
    width_px: int = DEFAULT_RESOLUTION[0]
    height_px: int = DEFAULT_RESOLUTION[1]
    camera: str = DEFAULT_CAMERA
    seed: int = 0
    shadows: bool = True
    sun_azimuth_deg: float = 135.0  # clockwise from north
    sun_elevation_deg: float = 55.0
    distortion: bool = True
    write_depth: bool = False
    write_labels: bool = False
    max_frames: int | None = None  # render only the first frames (tests, previews)
    vegetation: str = "auto"  # auto: the site's trees, else generated in the gaps; none: no vegetation
    nse: str = "default"  # rooftop objects: default (the site's, else generated on flat roofs), none, or a JSON file
    planner_settings: dict = field(default_factory=dict)


def _nse_choice(nse: str):
    """``FlightSettings.nse`` for ``build_world``: default, none, or the objects of a JSON file."""
    from .world import load_nse_file

    return nse if nse in ("default", "none", "site") else load_nse_file(nse)


def parse_resolution(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``1280x720``) to (width, height); ``UserError`` when malformed."""
    try:
        w, h = (int(x) for x in str(text).lower().split("x"))
    except ValueError:
        raise UserError(f"--resolution takes WIDTHxHEIGHT in pixels (e.g. 1280x720), got {text!r}") from None
    if not (16 <= w <= 7680 and 16 <= h <= 4320):
        raise UserError(f"--resolution {w}x{h} is out of range (16x16 to 7680x4320)")
    return w, h


# ---------------------------------------------------------------------------------------------
# trajectory sampling


def _interp_traj(traj, t_s: np.ndarray) -> dict[str, np.ndarray]:
    t = np.asarray(traj.t_s, float)
    out = {"t_s": np.asarray(t_s, float)}
    for k in traj.ARRAYS[1:]:
        v = np.asarray(getattr(traj, k), float)
        if k in ("yaw_deg", "gimbal_yaw_deg"):
            v = np.degrees(np.unwrap(np.radians(v)))
        out[k] = np.interp(t_s, t, v)
    return out


def recording_interval_s(traj) -> tuple[float, float]:
    """(start, stop) of the video in trajectory time: the video events, else the first and last
    photo, else the whole flight."""
    starts, stops = traj.events_of("video_start"), traj.events_of("video_stop")
    if starts:
        t0 = starts[0][0]
        t1 = next((e[0] for e in stops if e[0] > t0), float(traj.t_s[-1]))
        return float(t0), float(t1)
    photos = traj.events_of("photo")
    if len(photos) >= 2:
        return float(photos[0][0]), float(photos[-1][0])
    return float(traj.t_s[0]), float(traj.t_s[-1])


def frame_times_s(traj, fps: float, max_frames: int | None = None) -> np.ndarray:
    """True trajectory times of the video frames."""
    t0, t1 = recording_interval_s(traj)
    n = max(1, int(math.floor((t1 - t0) * fps)) + 1)
    if max_frames is not None:
        n = min(n, max_frames)  # the first frames: video, SRT and log stay consistent
    return t0 + np.arange(n) / fps


def camera_poses(traj, t_s: np.ndarray, draws: FieldDraws | None = None) -> list[CameraPose]:
    """Camera poses at ``t_s``: vehicle position, heading plus gimbal yaw, gimbal pitch (no roll:
    the gimbal is stabilised), plus the gimbal's tilt and jitter when ``draws`` hold them."""
    s = _interp_traj(traj, t_s)
    if draws is None or (draws.jitter is None and draws.gimbal_roll_deg == 0.0):
        return [CameraPose(float(e), float(n), float(u), float((y + gy) % 360.0), float(gp))
                for e, n, u, y, gy, gp in zip(s["east_m"], s["north_m"], s["up_m"], s["yaw_deg"],
                                               s["gimbal_yaw_deg"], s["gimbal_pitch_deg"])]
    d_roll, d_pitch, d_yaw = draws.gimbal_error_deg(s["t_s"])
    return [CameraPose(float(e), float(n), float(u), float((y + gy + dy) % 360.0), float(gp + dp), float(dr))
            for e, n, u, y, gy, gp, dr, dp, dy in zip(s["east_m"], s["north_m"], s["up_m"], s["yaw_deg"],
                                                       s["gimbal_yaw_deg"], s["gimbal_pitch_deg"], d_roll, d_pitch,
                                                       d_yaw)]


# ---------------------------------------------------------------------------------------------
# telemetry with noise


@dataclass
class NoisyTelemetry:
    """The flight's sensor readings on their own clocks (trajectory time, seconds)."""

    gps_t_s: np.ndarray
    gps_enu_m: np.ndarray  # (N, 3): what the GPS reports (truth + bias walk + white noise)
    baro_t_s: np.ndarray
    baro_up_m: np.ndarray  # barometric height above the site origin (truth + drift + noise)
    att_t_s: np.ndarray
    truth_att: dict[str, np.ndarray]  # interpolated truth at att_t_s
    roll_deg: np.ndarray
    pitch_deg: np.ndarray
    yaw_deg: np.ndarray
    gimbal_pitch_deg: np.ndarray
    gimbal_yaw_abs_deg: np.ndarray  # earth frame, clockwise from north
    multipath: list = field(default_factory=list)  # the GPS multipath steps (simlogs.noise.multipath_events)


def noisy_telemetry(traj, noise: NoiseModel, rng: np.random.Generator, draws: FieldDraws | None = None,
                    seed: int = 0) -> NoisyTelemetry:
    """Sample the trajectory at each sensor's rate and add the noise model's errors (and, with
    ``draws``, the field terms: GPS multipath steps, the barometer's drift, the gimbal's jitter,
    which its attitude report sees in pitch and yaw; its roll it reports as 0)."""
    tel = _noisy_telemetry(traj, noise, rng)
    if draws is None:
        return tel
    tel.multipath = multipath_events(noise, seed, float(traj.t_s[0]), float(traj.t_s[-1]))
    if tel.multipath:
        tel.gps_enu_m[:, :2] += multipath_offsets_m(tel.multipath, tel.gps_t_s)
    if draws.altitude_drift_m_per_min:
        tel.baro_up_m = tel.baro_up_m + draws.altitude_drift_m_per_min * (tel.baro_t_s - tel.baro_t_s[0]) / 60.0
    if draws.jitter is not None:
        _, d_pitch, d_yaw = draws.gimbal_error_deg(tel.att_t_s)
        tel.gimbal_pitch_deg = tel.gimbal_pitch_deg + d_pitch
        tel.gimbal_yaw_abs_deg = tel.gimbal_yaw_abs_deg + d_yaw
    return tel


def _noisy_telemetry(traj, noise: NoiseModel, rng: np.random.Generator) -> NoisyTelemetry:
    t0, t1 = float(traj.t_s[0]), float(traj.t_s[-1])
    gps_t = np.arange(t0, t1 + 1e-9, 1.0 / noise.gps_rate_hz)
    g = _interp_traj(traj, gps_t)
    truth = np.column_stack([g["east_m"], g["north_m"], g["up_m"]])
    bias = np.zeros_like(truth)
    bias[:, :2] = random_walk(rng, gps_t, noise.gps_bias_m_at_300s, dims=2)
    bias[:, 2] = random_walk(rng, gps_t, noise.gps_bias_m_at_300s / math.sqrt(2.0), dims=1)[:, 0]
    white = rng.normal(size=truth.shape) * [noise.gps_horizontal_sigma_m, noise.gps_horizontal_sigma_m,
                                            noise.gps_vertical_sigma_m]
    baro_t = np.arange(t0, t1 + 1e-9, 1.0 / noise.baro_rate_hz)
    b = _interp_traj(traj, baro_t)
    baro = b["up_m"] + random_walk(rng, baro_t, noise.baro_drift_m_at_300s)[:, 0] + rng.normal(size=len(baro_t)) * noise.baro_sigma_m
    att_t = np.arange(t0, t1 + 1e-9, 1.0 / noise.attitude_rate_hz)
    a = _interp_traj(traj, att_t)
    n = len(att_t)
    rp, ys, gs = noise.roll_pitch_sigma_deg, noise.yaw_sigma_deg, noise.gimbal_sigma_deg
    return NoisyTelemetry(
        gps_t_s=gps_t, gps_enu_m=truth + bias + white, baro_t_s=baro_t, baro_up_m=baro, att_t_s=att_t, truth_att=a,
        roll_deg=a["roll_deg"] + rng.normal(size=n) * rp, pitch_deg=a["pitch_deg"] + rng.normal(size=n) * rp,
        yaw_deg=a["yaw_deg"] + rng.normal(size=n) * ys,
        gimbal_pitch_deg=a["gimbal_pitch_deg"] + rng.normal(size=n) * gs,
        gimbal_yaw_abs_deg=a["yaw_deg"] + a["gimbal_yaw_deg"] + rng.normal(size=n) * gs,
    )


def _wrap180(a):
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0


def _isa_pressure_hpa(alt_amsl_m):
    return 1013.25 * (1.0 - 2.25577e-5 * np.asarray(alt_amsl_m, float)) ** 5.25588


def write_tlog(path: Path, traj, tel: NoisyTelemetry, frame: LocalFrame, home: dict, video: tuple[float, float] | None,
               photos: list[float], start_utc: dt.datetime = LOG_START_UTC) -> int:
    """Write a MAVLink ``.tlog`` (each message prefixed by its Unix time in microseconds, as
    ground stations record). ``video`` is the (start, stop) as the log reports it, in
    trajectory time. Returns the number of messages written."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    path = Path(path)
    path.touch()  # mavlink_connection opens an existing path as a log file (else it tries a serial port)
    conn = mavutil.mavlink_connection(str(path), write=True)
    mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=AUTOPILOT_COMP)  # MAVLink 2 framing
    epoch_s = start_utc.timestamp()
    messages: list[tuple[float, int, object]] = []  # (trajectory time, component, message)

    def boot_ms(t):
        return int(round((t + BOOT_BEFORE_START_S) * 1000))

    t_end = float(traj.t_s[-1])
    home_up = float(home.get("up_m", 0.0))
    for t in np.arange(float(traj.t_s[0]), t_end + 1e-9, 1.0):
        messages.append((t, AUTOPILOT_COMP, mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE)))
        messages.append((t, AUTOPILOT_COMP, mav.system_time_encode(int(round((epoch_s + t) * 1e6)), boot_ms(t))))
    lat, lon, alt = frame.to_wgs84(tel.gps_enu_m[:, 0], tel.gps_enu_m[:, 1], tel.gps_enu_m[:, 2])
    lat, lon, alt = np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt)
    # a GPS measures velocity by Doppler, far better than differenced positions: the true velocity
    g = _interp_traj(traj, tel.gps_t_s)
    true_pos = np.column_stack([g["east_m"], g["north_m"], g["up_m"]])
    vel = np.gradient(true_pos, tel.gps_t_s, axis=0) if len(tel.gps_t_s) > 1 else np.zeros((1, 3))
    for i, t in enumerate(tel.gps_t_s):
        speed = float(np.hypot(vel[i, 0], vel[i, 1]))
        cog = (math.degrees(math.atan2(vel[i, 0], vel[i, 1])) % 360.0) if speed > 0.2 else 0.0
        messages.append((t, AUTOPILOT_COMP, mav.gps_raw_int_encode(
            int(round((epoch_s + t) * 1e6)), 3, int(round(lat[i] * 1e7)), int(round(lon[i] * 1e7)),
            int(round(alt[i] * 1000)), 80, 120, int(round(speed * 100)), int(round(cog * 100)) % 36000, 14)))
    # the fused position: GPS horizontally (linearly interpolated to the attitude rate), barometer vertically
    ta = tel.att_t_s
    fe = np.interp(ta, tel.gps_t_s, tel.gps_enu_m[:, 0])
    fn = np.interp(ta, tel.gps_t_s, tel.gps_enu_m[:, 1])
    fu_gps = np.interp(ta, tel.gps_t_s, tel.gps_enu_m[:, 2])
    fu_baro = np.interp(ta, tel.baro_t_s, tel.baro_up_m)
    flat, flon, falt = (np.atleast_1d(x) for x in frame.to_wgs84(fe, fn, fu_gps))
    tv = tel.truth_att
    ve = np.gradient(tv["east_m"], ta) if len(ta) > 1 else np.zeros(1)
    vn = np.gradient(tv["north_m"], ta) if len(ta) > 1 else np.zeros(1)
    vu = np.gradient(tv["up_m"], ta) if len(ta) > 1 else np.zeros(1)
    # a stabilised gimbal reporting its attitude in the earth frame (yaw clockwise from north)
    q_status_flags = (mavlink2.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mavlink2.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                      | mavlink2.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
    for i, t in enumerate(ta):
        yaw = float(tel.yaw_deg[i]) % 360.0
        messages.append((t, AUTOPILOT_COMP, mav.global_position_int_encode(
            boot_ms(t), int(round(flat[i] * 1e7)), int(round(flon[i] * 1e7)), int(round(falt[i] * 1000)),
            int(round((fu_baro[i] - home_up) * 1000)), int(round(vn[i] * 100)), int(round(ve[i] * 100)),
            int(round(-vu[i] * 100)), int(round(yaw * 100)) % 36000)))
        messages.append((t, AUTOPILOT_COMP, mav.attitude_encode(
            boot_ms(t), math.radians(tel.roll_deg[i]), math.radians(tel.pitch_deg[i]),
            math.radians(float(_wrap180(tel.yaw_deg[i]))), 0.0, 0.0, 0.0)))
        gyaw = float(_wrap180(tel.gimbal_yaw_abs_deg[i]))
        messages.append((t, GIMBAL_COMP, mav.gimbal_device_attitude_status_encode(
            0, 0, boot_ms(t), q_status_flags, euler_deg_to_quat(0.0, float(tel.gimbal_pitch_deg[i]), gyaw),
            0.0, 0.0, 0.0, 0)))
        messages.append((t, GIMBAL_COMP, mav.mount_orientation_encode(
            boot_ms(t), 0.0, float(tel.gimbal_pitch_deg[i]), float(_wrap180(gyaw - yaw)), gyaw % 360.0)))
    for i, t in enumerate(tel.baro_t_s):
        press = float(_isa_pressure_hpa(frame.alt0_m + tel.baro_up_m[i]))
        messages.append((t, AUTOPILOT_COMP, mav.scaled_pressure_encode(boot_ms(t), press, 0.0, 2500)))
    if video is not None:
        v0, v1 = video
        for t in np.arange(float(traj.t_s[0]), t_end + 1e-9, 1.0):
            recording = v0 <= t <= v1
            messages.append((t, CAMERA_COMP, mav.camera_capture_status_encode(
                boot_ms(t), 0, 1 if recording else 0, 0.0, int(round((t - v0) * 1000)) if recording else 0, 10000.0)))
        for t in (v0, v1):  # the status at the moment recording starts and stops
            recording = t == v0
            messages.append((t, CAMERA_COMP, mav.camera_capture_status_encode(
                boot_ms(t), 0, 1 if recording else 0, 0.0, 0 if recording else int(round((v1 - v0) * 1000)), 10000.0)))
    for k, t in enumerate(photos):
        j = min(int(np.searchsorted(tel.att_t_s, t)), len(ta) - 1)
        messages.append((t, CAMERA_COMP, mav.camera_image_captured_encode(
            boot_ms(t), int(round((epoch_s + t) * 1e6)), 0, int(round(flat[j] * 1e7)), int(round(flon[j] * 1e7)),
            int(round(falt[j] * 1000)), int(round((fu_baro[j] - home_up) * 1000)),
            euler_deg_to_quat(0.0, float(tel.gimbal_pitch_deg[j]), float(_wrap180(tel.gimbal_yaw_abs_deg[j]))), k, 1,
            f"IMG_{k:04d}.JPG".encode())))
    messages.sort(key=lambda m: m[0])
    seq = {}
    try:
        for t, comp, msg in messages:
            mav.srcSystem, mav.srcComponent = SYSID, comp
            mav.seq = seq.get(comp, 0)
            seq[comp] = (mav.seq + 1) % 256
            conn.write(struct.pack(">Q", int(round((epoch_s + t) * 1e6))) + msg.pack(mav))
    finally:
        conn.close()
    return len(messages)


def _srt_time(t_s: float) -> str:
    ms = int(round(t_s * 1000))
    return f"{ms // 3600000:02d}:{ms // 60000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def srt_text(frame_t_s: np.ndarray, fps: float, tel: NoisyTelemetry, frame: LocalFrame, home: dict,
             start_utc: dt.datetime = LOG_START_UTC, camera: Camera | None = None) -> str:
    """DJI-style subtitles (Mini 3 / Mavic 3 layout), one record per frame: the GPS reading held
    from the latest fix, barometric relative altitude, gimbal and aircraft attitude."""
    home_up = float(home.get("up_m", 0.0))
    focal = f"{camera.focal_length_mm * 43.27 / math.hypot(camera.sensor_width_mm, camera.sensor_height_mm):.2f}" \
        if camera else "24.00"
    idx_gps = np.clip(np.searchsorted(tel.gps_t_s, frame_t_s, side="right") - 1, 0, len(tel.gps_t_s) - 1)
    gps = tel.gps_enu_m[idx_gps]
    lat, lon, alt = (np.atleast_1d(x) for x in frame.to_wgs84(gps[:, 0], gps[:, 1], gps[:, 2]))
    baro = np.interp(frame_t_s, tel.baro_t_s, tel.baro_up_m)
    ia = np.clip(np.searchsorted(tel.att_t_s, frame_t_s), 0, len(tel.att_t_s) - 1)
    lines = []
    local = start_utc + dt.timedelta(hours=5, minutes=30)  # DJI writes the aircraft's local time
    for k, t in enumerate(frame_t_s):
        v_t = k / fps
        clock = local + dt.timedelta(seconds=float(t))
        j = ia[k]
        lines.append(
            f"{k + 1}\n{_srt_time(v_t)} --> {_srt_time(v_t + 1.0 / fps)}\n"
            f"<font size=\"28\">FrameCnt: {k + 1}, DiffTime: {int(round(1000 / fps))}ms\n"
            f"{clock.strftime('%Y-%m-%d %H:%M:%S')}.{clock.microsecond // 1000:03d}\n"
            f"[iso: 100] [shutter: 1/500.0] [fnum: 2.8] [ev: 0] [color_md: default] [focal_len: {focal}] "
            f"[latitude: {lat[k]:.6f}] [longitude: {lon[k]:.6f}] "
            f"[rel_alt: {baro[k] - home_up:.3f} abs_alt: {alt[k]:.3f}] "
            f"[gb_yaw: {_wrap180(tel.gimbal_yaw_abs_deg[j]):.1f} gb_pitch: {tel.gimbal_pitch_deg[j]:.1f} gb_roll: 0.0] "
            f"[Drone: Yaw:{_wrap180(tel.yaw_deg[j]):.1f}, Pitch:{tel.pitch_deg[j]:.1f}, Roll:{tel.roll_deg[j]:.1f}] </font>\n")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the whole flight


def load_trajectory(path: str | Path):
    """A ``simlogs.kinematics.Trajectory`` from its ``.npz``; ``UserError`` when unreadable."""
    from simlogs.kinematics import Trajectory

    path = Path(path)
    if not path.is_file():
        raise UserError("trajectory file not found", path)
    try:
        traj = Trajectory.load(path)
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"not a uvrsab trajectory (.npz from Trajectory.save): {exc}", path) from None
    if len(traj) < 2:
        raise UserError("the trajectory has fewer than two samples", path)
    return traj


def in_site_frame(traj, frame: LocalFrame):
    """A trajectory in the site's ENU frame: the simulated vehicle records its path relative to its
    home (``frame["enu_origin"] == "home"``), which is metres away from the site's origin."""
    import dataclasses

    info = traj.frame or {}
    home = info.get("home")
    if info.get("enu_origin") != "home" or not home:
        return traj
    e, n, u = (float(v) for v in frame.to_enu(home["lat"], home["lon"], home.get("alt_amsl_m", frame.alt0_m)))
    return dataclasses.replace(traj, east_m=traj.east_m + e, north_m=traj.north_m + n, up_m=traj.up_m + u,
                               frame={**info, "enu_origin": "site", "home_enu_m": [e, n, u]})


def _check_out_dir(out_dir: Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise UserError("output folder exists and is not empty (choose another --out)", out_dir)


def render_video(renderer: Renderer, poses: list[CameraPose], times_s: np.ndarray, fps: float, path: Path,
                 noise: NoiseModel, seed: int, traj=None, frames_dir: Path | None = None,
                 write_depth: bool = False, write_labels: bool = False,
                 progress: Callable[[int, int], None] | None = None, draws: FieldDraws | None = None) -> int:
    """Render ``poses`` into an mp4 at ``path`` (and depth/labels under ``frames_dir``); returns
    the number of frames. Each frame's noise comes from its own seeded generator. With ``draws``
    (and ``traj``) the field terms apply: rolling shutter, gimbal jitter in the motion-blur and
    row-band poses, white balance, vignetting, the codec's bitrate."""
    gains = exposure_gains(np.random.default_rng([seed, 7]), times_s, noise)
    wb = white_balance_gains(np.random.default_rng([seed, 13]), times_s, noise) if draws is not None else None
    vignette = vignetting_map(renderer.width_px, renderer.height_px, noise.vignetting_corner, renderer.K) \
        if draws is not None else None
    size = (renderer.width_px, renderer.height_px)
    if noise.video_bits_per_pixel > 0:
        bitrate = video_bitrate_bps(noise, renderer.width_px, renderer.height_px, fps)["mpeg4_bitrate_bps"]
        writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size,
                                 [cv2.VIDEOWRITER_PROP_BITRATE, int(round(bitrate))])
    else:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
    if not writer.isOpened():
        raise RuntimeError("OpenCV cannot write mp4 video here (no mp4v encoder)")
    row_offsets = rolling_shutter_row_offsets_s(renderer, noise) if draws is not None else None
    try:
        for k, (pose, t) in enumerate(zip(poses, times_s)):
            blur = None
            sub = t + np.linspace(-0.5, 0.5, noise.motion_blur_samples + 2)[1:-1] * noise.shutter_s \
                if noise.motion_blur_samples > 0 and traj is not None else None
            if row_offsets is not None and traj is not None:
                pose = camera_poses(traj, t + row_offsets, draws)
                if sub is not None:
                    blur = [camera_poses(traj, ts + row_offsets, draws) for ts in sub]
            elif sub is not None:
                blur = camera_poses(traj, sub, draws)
            f = renderer.render(pose, noise, np.random.default_rng([seed, 11, k]), float(gains[k]), blur,
                                channel_gains=None if wb is None or noise.white_balance_sigma <= 0 else wb[k],
                                vignetting=vignette)
            writer.write(cv2.cvtColor(f.rgb, cv2.COLOR_RGB2BGR))
            if frames_dir is not None and write_depth:
                np.save(frames_dir / "depth" / f"{k:05d}.npy", f.depth_m.astype(np.float32))
            if frames_dir is not None and write_labels:
                cv2.imwrite(str(frames_dir / "labels" / f"{k:05d}.png"), f.labels)
            if progress:
                progress(k + 1, len(poses))
    finally:
        writer.release()
    return len(poses)


def rolling_shutter_row_offsets_s(renderer: Renderer, noise: NoiseModel) -> np.ndarray | None:
    """The time of each band of rows relative to the frame's time (its middle row's), or None
    without a rolling shutter: row r is read at (r / (H - 1) - 0.5) * readout_s."""
    if noise.readout_s <= 0:
        return None
    h = renderer.height_px
    rows = renderer.band_rows(max(1, min(int(noise.rolling_shutter_bands), h)))
    centre = (rows[:-1] + rows[1:] - 1) / 2.0
    return (centre / max(h - 1, 1) - 0.5) * noise.readout_s


def video_bitrate_bps(noise: NoiseModel, width_px: int, height_px: int, fps: float) -> dict:
    """The H.264 bitrate the profile stands for and the MPEG-4 Part 2 bitrate that stands in for it."""
    h264 = noise.video_bits_per_pixel * width_px * height_px * fps
    return {"h264_bitrate_bps": h264, "mpeg4_bitrate_bps": h264 * MPEG4_BITS_PER_H264_BIT}


def true_intrinsics(camera: Camera, width_px: int, height_px: int, draws: FieldDraws) -> np.ndarray:
    """The true K: the nominal one with the drawn focal scale and principal point offset."""
    K = camera.intrinsics("video", width_px, height_px)
    K[0, 0] *= draws.focal_scale
    K[1, 1] *= draws.focal_scale
    K[0, 2] += draws.principal_offset_px[0]
    K[1, 2] += draws.principal_offset_px[1]
    return K


def camera_truth(camera: Camera, renderer: Renderer, noise: NoiseModel) -> dict:
    """``truth.json``'s ``camera``: the nominal camera (what the flight ships) and the true one."""
    K_nom = camera.intrinsics("video", renderer.width_px, renderer.height_px)
    K = renderer.K
    return {
        "width_px": renderer.width_px, "height_px": renderer.height_px,
        "nominal": {"focal_px": float(K_nom[0, 0]), "principal_point_px": [float(K_nom[0, 2]), float(K_nom[1, 2])],
                    "distortion": list(map(float, camera.distortion)), "K": K_nom.tolist(), "name": camera.name},
        "true": {"focal_px": float(K[0, 0]), "principal_point_px": [float(K[0, 2]), float(K[1, 2])],
                 "distortion": list(renderer.distortion), "K": K.tolist(), "readout_s": float(noise.readout_s),
                 "rolling_shutter_bands": int(min(noise.rolling_shutter_bands, renderer.height_px))
                 if noise.readout_s > 0 else 0},
        "focal_change_pct": float((K[0, 0] / K_nom[0, 0] - 1.0) * 100.0),
        "distortion_model": "OpenCV Brown (k1, k2, p1, p2, k3) on normalised coordinates",
        "row_time": "t_flight_s + (row / (height_px - 1) - 0.5) * readout_s",
    }


def synthetic_flight(site_path: str | Path | None, mode: str, buildings: list[str], out_dir: str | Path,
                     settings: FlightSettings | None = None, noise: NoiseModel | str | None = None,
                     progress: Callable[[str, int, int], None] | None = None, world: World | None = None,
                     mission=None, trajectory=None) -> dict:
    """Plan, fly, render and write a synthetic flight (see the module docstring); returns a
    summary dict. ``site_path`` None means the built-in demo site. ``mission`` (a ``Mission`` or
    a mission.json path) replaces planning; ``trajectory`` (a ``Trajectory`` or its ``.npz``,
    e.g. the simulated vehicle's true path) replaces the kinematic playback. Inputs are all
    checked before anything is written; the output folder appears only when complete."""
    from missions.model import save_mission

    s = settings or FlightSettings()
    _check_flight_settings(s)
    model = noise if isinstance(noise, NoiseModel) else load_noise(noise)
    out_dir = Path(out_dir)
    _check_out_dir(out_dir)
    world = world if world is not None else _world_of(site_path, s)
    site = world.site
    camera = load_camera(s.camera).with_video(s.width_px, s.height_px, s.fps)  # nominal: what the user has
    draws = draw_field_terms(model, s.seed, s.width_px) if model.has_field_terms else None
    true_K, true_dist = _true_camera(camera, s, draws, noise)
    mission = _mission_of(mission, site, mode, buildings, camera, s)
    wind = wind_of(model, draws) if draws is not None else None
    traj = in_site_frame(_trajectory_of(trajectory, mission, wind), site.frame)
    times = frame_times_s(traj, s.fps, s.max_frames)
    poses = camera_poses(traj, times, draws)
    rng = np.random.default_rng([s.seed, 3])
    tel = noisy_telemetry(traj, model, rng, draws, s.seed)
    v0_true, v1_true = float(times[0]), float(times[0]) + len(times) / s.fps
    video_logged = (v0_true + model.time_offset_s, v1_true + model.time_offset_s)
    photos = [e[0] for e in traj.events_of("photo")]
    pairs = [tuple(buildings)] if len(buildings) == 2 else None
    truth = world_truth(world, pairs=pairs) if pairs else world_truth(world)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{secrets.token_hex(4)}"
    tmp.mkdir()
    try:
        ftruth = tmp / "frames_truth"
        ftruth.mkdir()
        if s.write_depth:
            (ftruth / "depth").mkdir()
        if s.write_labels:
            (ftruth / "labels").mkdir()
        save_mission(mission, tmp / "mission.json")
        atomic_write_json(tmp / "camera.json", camera.as_dict())
        atomic_write_json(tmp / SIMULATED_MARKER, simulated_marker(noise, s))
        renderer = Renderer(world, camera, s.width_px, s.height_px, distortion=s.distortion, shadows=s.shadows,
                            sun_azimuth_deg=s.sun_azimuth_deg, sun_elevation_deg=s.sun_elevation_deg,
                            intrinsics=true_K, distortion_coeffs=true_dist)
        n_msgs = write_tlog(tmp / "flight.tlog", traj, tel, site.frame, mission.home or {}, video_logged, photos)
        (tmp / "flight.SRT").write_text(srt_text(times, s.fps, tel, site.frame, mission.home or {}, camera=camera))
        atomic_write_json(ftruth / "poses.json", _poses_truth(renderer, poses, times, s, model, v0_true, video_logged,
                                                              draws))
        n = render_video(renderer, poses, times, s.fps, tmp / "video.mp4", model, s.seed, traj, ftruth,
                         s.write_depth, s.write_labels,
                         (lambda k, total: progress("render", k, total)) if progress else None, draws)
        truth = {**truth, "camera": camera_truth(camera, renderer, model),
                 "field_draws": draws.as_dict() if draws is not None else None,
                 "wind_applied": wind is not None and trajectory is None,
                 "gps_multipath": tel.multipath,
                 "video_encoding": _video_encoding(model, s, tmp / "video.mp4", n)}
        atomic_write_json(tmp / "truth.json", truth)
        if out_dir.exists():
            out_dir.rmdir()  # empty (checked above)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {
        "out": str(out_dir), "mode": mode, "buildings": list(buildings), "frames": n, "fps": s.fps,
        "simulated": simulated_marker(noise, s)["description"],
        "resolution": [s.width_px, s.height_px], "duration_s": traj.duration_s,
        "video_s": [v0_true, v1_true], "tlog_messages": n_msgs, "waypoints": len(mission.waypoints),
        "violations": len(mission.violations), "noise": _noise_name(noise),
        "truth": {"pairs": [{"buildings": p["buildings"], "gap_m": p["gap_m"]} for p in truth["pairs"]],
                  "roof_area_m2": {k: b["roof_area_m2"] for k, b in truth["buildings"].items()}},
    }


def _check_flight_settings(s: FlightSettings) -> None:
    if s.fps <= 0 or s.fps > 120:
        raise UserError(f"--fps must be in (0, 120], got {s.fps}")
    if not 0.0 < s.sun_elevation_deg <= 90.0:
        raise UserError(f"the sun's elevation must be in (0, 90] degrees, got {s.sun_elevation_deg}")


def _world_of(site_path: str | Path | None, s: FlightSettings) -> World:
    """The world rendered: the site file's, or the built-in demo site's (``site_path`` None)."""
    if site_path is None:
        from .demo_site import demo_site_geojson
        from .world import world_from_geojson

        return world_from_geojson(demo_site_geojson(), seed=s.seed, name="demo", vegetation=s.vegetation,
                                  nse=_nse_choice(s.nse))
    return load_world(site_path, seed=s.seed, vegetation=s.vegetation, nse=_nse_choice(s.nse))


def _true_camera(camera: Camera, s: FlightSettings, draws, noise) -> tuple[np.ndarray | None, tuple | None]:
    """The true intrinsics and distortion the field draws give (None, None without them); a drawn
    distortion that folds the image inside its corners is refused."""
    if draws is None:
        return None, None
    true_K = true_intrinsics(camera, s.width_px, s.height_px, draws)
    true_dist = tuple(a + b for a, b in zip(camera.distortion, draws.distortion))
    if s.distortion:
        corners = np.array([[0, 0], [s.width_px - 1, 0], [0, s.height_px - 1], [s.width_px - 1, s.height_px - 1]])
        r_max = float(np.hypot((corners[:, 0] - true_K[0, 2]) / true_K[0, 0],
                               (corners[:, 1] - true_K[1, 2]) / true_K[1, 1]).max())
        check_distortion_does_not_fold(true_dist, 1.25 * r_max, _noise_name(noise))
    return true_K, true_dist


def _mission_of(mission, site, mode: str, buildings, camera: Camera, s: FlightSettings):
    """The mission flown: planned here (None), a ``Mission``, or a mission.json path; of ``mode``."""
    from missions.plan import plan_mission

    if mission is None:
        mission = plan_mission(site, mode, list(buildings), camera, s.planner_settings or None)
    elif not hasattr(mission, "waypoints"):
        from missions.model import load_mission

        mission = load_mission(mission)
    if mission.mode != mode:
        raise UserError(f"the mission is a {mission.mode} mission, not {mode}")
    return mission


def _trajectory_of(trajectory, mission, wind):
    """The true path: the kinematic playback of ``mission`` (pushed by ``wind``), a ``Trajectory``,
    or its ``.npz``."""
    from simlogs.kinematics import fly_waypoints

    if trajectory is None:
        return fly_waypoints(mission, wind=wind) if wind is not None else fly_waypoints(mission)
    if hasattr(trajectory, "t_s"):
        return trajectory
    return load_trajectory(trajectory)


def _noise_name(noise) -> str:
    """``default``, ``none``, ``field``, the noise file's path, or ``custom``."""
    if isinstance(noise, (str, Path)):
        return str(noise)
    if noise is None:
        return "default"
    return noise_name(noise) or "custom"


def _video_encoding(model: NoiseModel, s: FlightSettings, path: Path, frames: int) -> dict:
    """What the video went through: the codec, the bitrate asked and the one the file has."""
    out = {"codec": "mp4v (MPEG-4 Part 2)", "frames": frames,
           "file_bitrate_bps": path.stat().st_size * 8.0 * s.fps / max(frames, 1)}
    if model.video_bits_per_pixel > 0:
        out.update(video_bitrate_bps(model, s.width_px, s.height_px, s.fps),
                   stands_in_for="H.264 at h264_bitrate_bps (no H.264 encoder in this OpenCV build)",
                   mpeg4_bits_per_h264_bit=MPEG4_BITS_PER_H264_BIT)
    else:
        out["bitrate"] = "OpenCV's mp4v default"
    return out


def simulated_marker(noise, s: FlightSettings) -> dict:
    """What ``simulated.json`` holds: which simulator rendered the flight and with what noise;
    nothing of the truth."""
    name = _noise_name(noise)
    return {"simulator": "uvrsab sim flight", "noise": name, "seed": int(s.seed),
            "description": f"uvrsab simulator, noise {name}, seed {int(s.seed)}"}


def _poses_truth(renderer: Renderer, poses, times, s: FlightSettings, model: NoiseModel, v0_true: float,
                 video_logged, draws: FieldDraws | None = None) -> dict:
    frames = []
    for k, (p, t) in enumerate(zip(poses, times)):
        R = world_from_camera(p.yaw_deg, p.pitch_deg, p.roll_deg)
        frames.append({"index": k, "t_video_s": round(float(t - v0_true), 6), "t_flight_s": round(float(t), 6),
                       "east_m": p.east_m, "north_m": p.north_m, "up_m": p.up_m, "yaw_deg": p.yaw_deg,
                       "pitch_deg": p.pitch_deg, "roll_deg": p.roll_deg,
                       "R_world_from_camera": np.round(R, 9).tolist()})
    return {
        "frame": "ENU metres around the site origin; camera axes x right, y down, z forward (OpenCV)",
        "K": renderer.K.tolist(), "width_px": renderer.width_px, "height_px": renderer.height_px,
        "fps": s.fps, "distortion": list(renderer.distortion),
        "log_start_utc": LOG_START_UTC.isoformat(), "video_start_true_s": v0_true,
        "video_start_logged_s": video_logged[0], "video_to_log_offset_s": model.time_offset_s,
        "noise": model.as_dict(), "frames": frames,
        "rolling_shutter": {"readout_s": float(model.readout_s) if draws is not None else 0.0,
                            "row_time": "t_flight_s + (row / (height_px - 1) - 0.5) * readout_s",
                            "bands": int(min(model.rolling_shutter_bands, renderer.height_px))
                            if draws is not None and model.readout_s > 0 else 0},
        "exposure_gains": np.round(exposure_gains(np.random.default_rng([s.seed, 7]), times, model), 9).tolist(),
        "white_balance_gains": np.round(white_balance_gains(np.random.default_rng([s.seed, 13]), times, model),
                                        9).tolist() if draws is not None else None,
    }
