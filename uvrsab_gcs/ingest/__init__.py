"""Ingest: video (or photos) and a flight log into a flight dataset.

``ingest_video`` samples frames, reads the log, syncs the two and writes the dataset;
``ingest_photos`` does the same for a folder of geotagged JPEGs (poses from EXIF/XMP, or from a
CSV). The whole dataset is built in a hidden temporary folder beside ``out`` and renamed into
place at the end, so a bad input or a crash never leaves a partial dataset.

Artefacts written (names relative to the dataset root; all JSON numbers in SI units):

``frames/``
    the kept frames: ``frame_NNNNNN.jpg`` (``NNNNNN`` = the frame's index in the video) or, for
    photos, the photo's own file name.
``frames.json``
    ``{"source", "video_fps", "sample_rate_hz", "video_width_px", "video_height_px",
    "blur_ratio", "frames": [...]}``, one entry per sample time: ``file`` (``frames/...``, null
    when rejected), ``index`` (frame index in the video), ``target_s`` (the sample time),
    ``t_video_s`` (presentation time), ``t_s`` (log time = ``t_video_s + offset_s``),
    ``sharpness`` (variance of the Laplacian), ``kept`` (bool) and ``reason`` (why rejected).
``poses.json``
    ``{"frame": {"lat0_deg", "lon0_deg", "alt0_m"}, "vertical_reference", "offset_s",
    "poses": [...]}``, one pose per kept frame: ``file``, ``t_s`` (log time), ``t_video_s``,
    ``lat``, ``lon``, ``alt_amsl_m``, ``alt_rel_m``, ``east_m``, ``north_m``, ``up_m`` (in the
    SITE's ENU frame, ``up_m`` above the site's ground), ``roll_deg``, ``pitch_deg``,
    ``yaw_deg``, ``gimbal_pitch_deg``, ``gimbal_yaw_deg`` (null where the log lacks them),
    ``has_position`` (bool). ``up_m`` is ``alt_rel_m`` (barometric, from the log) plus the
    take-off point's height above the site ground (the mission's ``home.up_m``, else 0), or
    the GPS altitude when the log has no relative altitude; ``vertical_reference`` says which.
``camera.json``
    ``Camera.as_dict()`` plus ``frame_width_px``, ``frame_height_px`` (the size written),
    ``K`` (3x3 for that size), ``camera_mode`` (``video``/``photo``), ``undistorted``,
    ``equalized``. The nominal camera comes from the files where they say (photos: EXIF focal
    length, sensor size and image size over the profile of the EXIF model; video: the DJI
    subtitle's ``focal_len``) and ``sources`` says where each value came from (``focal_length``,
    ``sensor_size``, ``image_size``, ``principal_point``, ``distortion``, ``video_crop``,
    ``profile``); ``calibrated`` is true only when the user's camera file says so.
``sync.json``
    ``{"offset_s", "method", "confidence", ...}`` (see ``uvrsab_gcs.ingest.sync``).
``telemetry.npz``
    the whole telemetry table (``TelemetryTable.to_arrays``; read back with
    ``TelemetryTable.from_arrays(dataset.read_arrays("telemetry.npz"))``).

and the manifest's ``capture``: ``mode``, ``site`` (GeoJSON or null), ``buildings``,
``camera`` (as in camera.json), ``mission`` (the planner's mission.json or null), ``sources``
(input files and the log format), ``ingest`` (the settings used) and ``simulated`` (null, or what
rendered the flight: ``uvrsab sim flight`` writes ``simulated.json`` beside its video and log, and
ingest records its description; the stages then publish their measured figures as ``simulated``).
"""

from __future__ import annotations

import os
import secrets
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from simlogs.demo_site import load_site_or_demo

from ..camera import CAMERAS, DEFAULT_CAMERA, Camera, load_camera, nominal_photo_camera, nominal_video_camera
from ..dataset import FlightDataset
from ..errors import UserError
from ..geo import LocalFrame
from ..site import Site, site_from_geojson, site_to_geojson
from ..telemetry import TelemetryTable, no_position_message, read_telemetry
from ..telemetry.photos import PhotoInfo, photo_infos
from ..telemetry.srt import srt_focal_length_35mm
from .sync import SyncResult, choose_offset, sidecar_subtitle
from .video import prepare_frame, probe_video, reject_blurred, sample_frames, undistort_maps

Progress = Callable[[float, str], None]
POSE_FIELDS = ("lat", "lon", "alt_amsl_m", "alt_rel_m", "roll_deg", "pitch_deg", "yaw_deg",
               "gimbal_pitch_deg", "gimbal_yaw_deg")
EXIF_MODEL_CAMERAS = {"FC300S": "phantom3_fc300s", "FC300X": "phantom3_fc300s", "FC7103": "mavic_mini",
                      "FC7303": "mini_2", "FC6310": "phantom4_pro", "FC6310S": "phantom4_pro",
                      "L1D-20C": "mavic2_pro", "FC3411": "air_2s", "L2D-20C": "mavic3"}


@dataclass
class Capture:
    """How the flight was captured: mode, site, buildings, and the mission when planned here."""

    mode: str | None = None
    site: Site | None = None
    buildings: list[str] = field(default_factory=list)
    mission: dict | None = None
    camera: Camera | None = None
    home_up_m: float = 0.0
    site_geojson: dict | None = None  # the site as given (the mission's embedded GeoJSON), kept verbatim

    def as_dict(self) -> dict:
        site = self.site_geojson if self.site_geojson is not None else (
            site_to_geojson(self.site) if self.site else None)
        return {"mode": self.mode, "site": site,
                "buildings": list(self.buildings), "mission": self.mission}


def capture_from_options(mission: str | Path | None = None, mode: str | None = None,
                         site: str | Path | None = None, buildings: list[str] | None = None) -> Capture:
    """The capture from ``--mission`` or from ``--mode/--site/--building`` (checked)."""
    from missions.model import MODES, load_mission

    buildings = list(buildings or [])
    if mission is not None:
        if mode or site or buildings:
            raise UserError("give either --mission or --mode/--site/--building, not both")
        m = load_mission(mission)
        if not m.site:
            raise UserError("mission file has no site", mission)
        s = site_from_geojson(m.site, name=Path(mission).stem, source=str(mission))
        for b in m.buildings:
            s.building(b)
        known = set(Camera.__dataclass_fields__)
        cam = Camera.from_dict({k: v for k, v in m.camera.items() if k in known}, source=str(mission)) \
            if m.camera else None
        home_up = float(m.home.up_m or 0.0) if m.home else 0.0
        return Capture(m.mode, s, list(m.buildings), m.as_dict(), cam, home_up, site_geojson=m.site)
    if mode is not None and mode not in MODES:
        raise UserError(f"--mode must be one of {', '.join(MODES)}, not {mode!r}")
    s = load_site_or_demo(site) if site is not None else None
    if buildings and s is None:
        raise UserError("--building needs --site (the site file that has the building)")
    for b in buildings:
        s.building(b)
    if s is not None and mode is None:
        raise UserError("--site needs --mode (roof, frontal or in-between)")
    return Capture(mode, s, buildings, None, None, 0.0)


# ---------------------------------------------------------------------------------------------
# was this flight simulated?

SIMULATED_MARKER = "simulated.json"  # written by simlogs.synthetic beside the video and the log


def simulated_marker(*inputs: str | Path | None) -> str | None:
    """The description in ``simulated.json`` beside (or, for a folder of photos, inside) any of
    ``inputs``, e.g. "uvrsab simulator, noise default, seed 0"; None when there is none.
    ``UserError`` when the marker is there but unreadable."""
    import json

    seen = set()
    for item in inputs:
        if item is None:
            continue
        item = Path(item)
        for folder in ([item] if item.is_dir() else []) + [item.parent]:
            marker = folder / SIMULATED_MARKER
            if marker in seen or not marker.is_file():
                continue
            seen.add(marker)
            try:
                obj = json.loads(marker.read_text())
            except (OSError, UnicodeDecodeError, ValueError) as exc:
                raise UserError(f"not a readable simulator marker ({exc})", marker) from None
            desc = obj.get("description") if isinstance(obj, dict) else None
            if not isinstance(desc, str) or not desc.strip():
                raise UserError("a simulator marker needs a \"description\" (what rendered the flight)", marker)
            return desc.strip()
    return None


# ---------------------------------------------------------------------------------------------
# is this the flight of this site?

MAX_LOG_DISTANCE_M = 1000.0  # a log whose every position is farther than this from the site is refused


def log_distance_from_site_m(table: TelemetryTable, site: Site) -> float:
    """Horizontal distance from the site's footprints (their bounding circle about the site's
    origin) to the log's nearest position, in metres (0 when the log passes over the site)."""
    rows = table.position_rows()
    frame = site.frame
    e, n, _ = frame.to_enu(table["lat"][rows], table["lon"][rows], frame.alt0_m)
    corners = np.concatenate([np.asarray(b.footprint_enu.exterior.coords) for b in site.buildings.values()])
    radius_m = float(np.hypot(corners[:, 0], corners[:, 1]).max())
    return max(0.0, float(np.hypot(e, n).min()) - radius_m)


def check_log_near_site(table: TelemetryTable, capture: Capture, force: bool = False,
                        max_distance_m: float = MAX_LOG_DISTANCE_M) -> None:
    """``UserError`` when the log was flown somewhere else than the capture's site (or mission):
    its nearest position is over ``max_distance_m`` away. ``force`` skips the check."""
    if force or capture.site is None or not len(table.position_rows()):
        return
    d = log_distance_from_site_m(table, capture.site)
    if d > max_distance_m:
        where = "the mission's site" if capture.mission else f"site {capture.site.name!r}"
        far = f"{d / 1000:,.0f} km" if d >= 10_000 else f"{d:,.0f} m"
        raise UserError(f"the log's positions are {far} from {where} (at most {max_distance_m:,.0f} m "
                        "expected): is it the log of this flight? (--force ingests it anyway)", table.source)


# ---------------------------------------------------------------------------------------------
# poses


def local_frame_for(capture: Capture, table: TelemetryTable) -> LocalFrame:
    """The site's ENU frame, or (no site) one at the first fix's take-off ground."""
    if capture.site is not None:
        return capture.site.frame
    rows = table.position_rows()
    if not len(rows):
        raise UserError("the log has no position", table.source)
    i = rows[0]
    alt = table["alt_amsl_m"][i]
    rel = table["alt_rel_m"][i]
    ground = float(alt - rel) if np.isfinite(alt) and np.isfinite(rel) else float(alt) if np.isfinite(alt) else 0.0
    return LocalFrame(float(table["lat"][i]), float(table["lon"][i]), ground)


def poses_at(table: TelemetryTable, times_s, frame: LocalFrame, home_up_m: float = 0.0) -> tuple[list[dict], str]:
    """Interpolated poses at log times: (list of pose dicts, vertical reference)."""
    vals = table.at(times_s, max_gap_s=5.0)
    lat, lon, amsl, rel = vals["lat"], vals["lon"], vals["alt_amsl_m"], vals["alt_rel_m"]
    e, n, u_gps = frame.to_enu(np.nan_to_num(lat), np.nan_to_num(lon),
                               np.where(np.isfinite(amsl), amsl, frame.alt0_m))
    if np.isfinite(rel).any():
        up = rel + home_up_m
        vertical = f"alt_rel_m + {home_up_m:g} m (take-off point above the site ground)"
    else:
        up = np.where(np.isfinite(amsl), u_gps, np.nan)
        vertical = "GPS altitude AMSL minus the site ground altitude"
    poses = []
    for k in range(len(lat)):
        has = bool(np.isfinite(lat[k]) and np.isfinite(lon[k]))
        p = {f: _num(vals[f][k]) for f in POSE_FIELDS}
        p.update({"east_m": _num(e[k]) if has else None, "north_m": _num(n[k]) if has else None,
                  "up_m": _num(up[k]), "has_position": has})
        poses.append(p)
    return poses, vertical


def _num(v) -> float | None:
    v = float(v)
    return round(v, 9) if np.isfinite(v) else None


# ---------------------------------------------------------------------------------------------
# the dataset folder


class _Staging:
    """Build the dataset in a hidden folder beside ``out``; rename into place on success."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise UserError("output exists and is not an empty folder; choose another --out", self.out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        for stale in self.out.parent.glob(f".{self.out.name}.tmp-*"):  # left by a killed ingest
            shutil.rmtree(stale, ignore_errors=True)
        self.tmp = self.out.parent / f".{self.out.name}.tmp-{secrets.token_hex(4)}"

    def __enter__(self) -> FlightDataset:
        return FlightDataset.create(self.tmp)

    def __exit__(self, kind, exc, tb):
        if kind is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        if self.out.exists():
            self.out.rmdir()  # empty, checked above
        os.replace(self.tmp, self.out)
        return False


def _camera_dict(cam: Camera, w: int, h: int, mode: str, undistorted: bool, equalized: bool) -> dict:
    K = cam.intrinsics(mode, w, h)
    return {**cam.as_dict(), "frame_width_px": int(w), "frame_height_px": int(h), "K": K.tolist(),
            "camera_mode": mode, "undistorted": undistorted, "equalized": equalized}


# ---------------------------------------------------------------------------------------------
# video


# frames per second sampled when ``--fps`` is not given: SfM needs neighbouring frames that overlap
# well (at 1 frame/s a roof or in-between flight barely registers); in the gap the walls are a few
# metres away and sweep fast through the image
DEFAULT_FPS_BY_MODE = {"in-between": 3.0, "frontal": 2.0, "roof": 2.0}
DEFAULT_FPS = 2.0  # a capture without a mode


def default_fps_hz(mode: str | None) -> float:
    """The default video sampling rate for a capture mode (``DEFAULT_FPS_BY_MODE``)."""
    return DEFAULT_FPS_BY_MODE.get(mode or "", DEFAULT_FPS)


def ingest_video(video: str | Path, log: str | Path, out: str | Path, capture: Capture | None = None, *,
                 fps_hz: float | None = None, offset_s: float | None = None, auto_sync: bool = True,
                 camera: str | Path | None = None, undistort: bool = False, equalize: bool = False,
                 blur_ratio: float = 0.5, window_s: float = 0.05, max_width_px: int | None = None,
                 flow_rate_hz: float = 10.0, subtitle: str | Path | None = None,
                 progress: Progress | None = None, force: bool = False,
                 max_log_distance_m: float = MAX_LOG_DISTANCE_M, force_sync: bool = False) -> dict:
    """Video + flight log -> flight dataset at ``out``; returns a summary (see the module doc).
    A log flown farther than ``max_log_distance_m`` from the capture's site is refused unless ``force``;
    a DJI subtitle log whose length does not match the video's (``sync.srt_sync``) unless ``force_sync``."""
    progress = progress or (lambda f, m="": None)
    capture = capture or Capture()
    fps_hz = default_fps_hz(capture.mode) if fps_hz is None else fps_hz
    video, log = Path(video), Path(log)
    staging = _Staging(out)  # refuses a non-empty --out before any work
    chosen = chosen_camera(camera, capture)  # a bad camera file is refused before any work too
    simulated = simulated_marker(video, log)
    info = probe_video(video)
    table = read_telemetry(log)
    if not table.has_position:
        raise UserError(no_position_message(table), log)
    check_log_near_site(table, capture, force, max_log_distance_m)
    frame = local_frame_for(capture, table)
    progress(0.05, "time sync")
    if subtitle is not None and not Path(subtitle).is_file():
        raise UserError("subtitle file not found", subtitle)
    subtitle = subtitle if subtitle is not None else subtitle_beside(video, log)
    cam = video_camera(chosen, info.width_px, info.height_px, info.fps,
                       log if table.format == "dji-srt" else subtitle)
    sync = choose_offset(video, table, offset_s, auto=auto_sync, flow_rate_hz=flow_rate_hz, subtitle=subtitle)
    if sync.details.get("mismatch") and not force_sync:
        raise UserError(f"{sync.details['mismatch']}; give the video's own .SRT, or --force-sync to ingest "
                        "it anyway (sync.json then says so)", log)
    progress(0.2, "sampling frames")
    samples = sample_frames(video, fps_hz, window_s,
                            progress=lambda f, m="": progress(0.2 + 0.6 * f, m))
    keep = reject_blurred([s.sharpness for s in samples], blur_ratio)
    t_log = np.asarray([s.t_video_s for s in samples]) + sync.offset_s
    lo, hi = table.t_s[table.position_rows()[[0, -1]]]
    maps = undistort_maps(cam, info.width_px, info.height_px) if undistort and any(cam.distortion) else None
    entries, written = [], []
    out_w = out_h = None
    with staging as ds:
        with ds.writing("frames", folder=True, by="ingest") as folder:
            for s, k, tl in zip(samples, keep, t_log):
                reason = None if k else f"blurred (sharpness below {blur_ratio:g} x its neighbours')"
                if k and not (lo - 0.5 <= tl <= hi + 0.5):
                    k, reason = False, "outside the log's position records"
                name = f"frame_{s.index:06d}.jpg" if k else None
                if k:
                    img = prepare_frame(s.image, maps, equalize, max_width_px)
                    out_h, out_w = img.shape[:2]
                    if not cv2.imwrite(str(folder / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95]):
                        raise UserError("could not write a frame image", folder / name)
                    written.append((name, s, tl))
                entries.append({"file": f"frames/{name}" if name else None, "index": s.index,
                                "target_s": round(s.target_s, 6), "t_video_s": round(s.t_video_s, 6),
                                "t_s": round(float(tl), 6), "sharpness": round(s.sharpness, 3),
                                "kept": bool(k), "reason": reason})
            if not written:
                raise UserError("no frame could be kept: the video does not overlap the log's positions "
                                f"(offset {sync.offset_s:+.3f} s, method {sync.method}); check --offset-s", video)
        progress(0.9, "poses")
        poses, vertical = poses_at(table, [tl for _, _, tl in written], frame, capture.home_up_m)
        for (name, s, tl), p in zip(written, poses):
            p.update({"file": f"frames/{name}", "t_s": round(float(tl), 6), "t_video_s": round(s.t_video_s, 6)})
        ds.write_json("frames.json", {"source": str(video), "video_fps": info.fps, "sample_rate_hz": fps_hz,
                                      "video_width_px": info.width_px, "video_height_px": info.height_px,
                                      "blur_ratio": blur_ratio, "frames": entries}, by="ingest")
        ds.write_json("poses.json", {"frame": frame.as_dict(), "vertical_reference": vertical,
                                     "offset_s": sync.offset_s, "poses": poses}, by="ingest")
        cam_d = _camera_dict(cam, out_w or info.width_px, out_h or info.height_px, "video", maps is not None, equalize)
        ds.write_json("camera.json", cam_d, by="ingest")
        ds.write_json("sync.json", sync.as_dict(), by="ingest")
        ds.write_arrays("telemetry.npz", by="ingest", **table.to_arrays())
        ds.update_capture({**capture.as_dict(), "camera": cam_d,
                           "sources": {"video": str(video), "log": str(log), "log_format": table.format},
                           "simulated": simulated,
                           "ingest": {"fps_hz": fps_hz, "blur_ratio": blur_ratio, "window_s": window_s,
                                      "undistort": undistort, "equalize": equalize, "max_width_px": max_width_px,
                                      "force_sync": force_sync, "sync_warning": sync.details.get("warning")}})
    progress(1.0, "done")
    return {**_summary(out, entries, poses, sync, table), "simulated": simulated, "camera": _camera_summary(cam_d)}


def chosen_camera(camera: str | Path | None, capture: Capture) -> tuple[Camera | None, str, bool]:
    """(camera, why, is a profile) from ``--camera`` or the mission; (None, ...) when neither
    names one. A user's camera file is used as given; a profile is a nominal start."""
    if camera is not None:
        if str(camera) in CAMERAS:
            return CAMERAS[str(camera)], "named with --camera", True
        cam = load_camera(camera)
        return cam, f"camera file {camera}", False
    if capture.camera is not None:
        return capture.camera, "the mission's camera", not capture.camera.calibrated
    return None, "", True


def video_camera(chosen: tuple[Camera | None, str, bool], width_px: int, height_px: int, fps: float,
                 subtitle: str | Path | None) -> Camera:
    """The nominal camera of the video (``nominal_video_camera``) from the ``chosen_camera``:
    the user's camera file as given; a profile (named, the mission's, else the default) with the
    DJI subtitle's focal length."""
    cam, why, is_profile = chosen
    default = cam is None
    if default:
        cam, why = CAMERAS[DEFAULT_CAMERA], "the default profile: no --camera given"
    focal = srt_focal_length_35mm(subtitle) if subtitle is not None and is_profile else None
    return nominal_video_camera(cam, width_px, height_px, fps, camera_why=why, from_profile=is_profile,
                                default_profile=default, srt_focal_35mm_mm=focal[0] if focal else None,
                                srt_detail=f"{Path(subtitle).name}, {focal[1]}" if focal else "")


def _focal_plane_sensor_mm(info: PhotoInfo) -> tuple[float, float] | None:
    """The sensor's size along the file's width and height from EXIF FocalPlaneXResolution (square
    pixels), matching ExifImageWidth/Length to the stored pixels' orientation."""
    if not (info.focal_plane_px_per_mm and info.exif_width_px and info.exif_height_px):
        return None
    ew, eh = info.exif_width_px, info.exif_height_px
    if (ew > eh) != (info.width_px > info.height_px) and ew != eh:
        ew, eh = eh, ew
    return ew / info.focal_plane_px_per_mm, eh / info.focal_plane_px_per_mm


def photo_camera(chosen: tuple[Camera | None, str, bool], infos: list[PhotoInfo], w: int, h: int) -> Camera:
    """The nominal camera of the photos (``nominal_photo_camera``) from the ``chosen_camera``: the
    user's camera file as given; else the EXIF focal length, sensor and image size over a profile
    (named, the mission's, else the one of the EXIF model)."""
    cam, why, is_profile = chosen
    first = infos[0]
    if not is_profile:
        src = dict(cam.sources) or {k: why for k in ("focal_length", "principal_point", "distortion")}
        return replace(cam, sources=src)
    if cam is None:
        cam = _guess_camera(first.model)
        why = f"EXIF model {first.model}" if cam else ""
    focals = sorted({round(i.focal_length_mm, 3) for i in infos if i.focal_length_mm})
    nominal = nominal_photo_camera(w, h, model=first.model, focal_length_mm=first.focal_length_mm,
                                   focal_length_35mm_mm=first.focal_length_35mm_mm,
                                   focal_plane_sensor_mm=_focal_plane_sensor_mm(first),
                                   exif_size_px=(first.exif_width_px, first.exif_height_px)
                                   if first.exif_width_px and first.exif_height_px else None,
                                   profile=cam, profile_why=why)
    if len(focals) > 1:
        src = dict(nominal.sources)
        src["focal_length"] += (f" (of the first photo; the photos' EXIF focal lengths are {', '.join(map(str, focals))} "
                                "mm: ingest one zoom setting at a time for one camera)")
        nominal = replace(nominal, sources=src)
    return nominal


def subtitle_beside(video: Path, log: Path) -> Path | None:
    """The DJI subtitle recorded with the video: ``VIDEO.SRT``, else the only ``.SRT`` in the
    video's folder (``uvrsab sim flight`` writes ``flight.SRT`` beside ``video.mp4``); the log
    itself does not count."""
    same = sidecar_subtitle(video)
    if same is not None:
        return same
    srts = [p for p in Path(video).parent.iterdir()
            if p.suffix.lower() == ".srt" and p.is_file() and p.resolve() != Path(log).resolve()]
    return srts[0] if len(srts) == 1 else None


def _camera_summary(cam_d: dict) -> dict:
    """What the CLI says of the camera: its focal length in the frames written and where it came from."""
    return {"name": cam_d["name"], "focal_px": round(float(cam_d["K"][0][0]), 2), "calibrated": cam_d["calibrated"],
            "focal_length_source": cam_d.get("sources", {}).get("focal_length")}


def _summary(out, entries, poses, sync: SyncResult, table: TelemetryTable) -> dict:
    return {"dataset": str(out), "samples": len(entries), "frames_kept": sum(e["kept"] for e in entries),
            "frames_rejected": sum(not e["kept"] for e in entries),
            "poses_with_position": sum(p["has_position"] for p in poses), "sync": sync.as_dict(),
            "log_format": table.format, "log_samples": len(table), "warnings": table.warnings}


# ---------------------------------------------------------------------------------------------
# photos


def _guess_camera(model: str) -> Camera | None:
    name = EXIF_MODEL_CAMERAS.get(model.strip().upper())
    return CAMERAS[name] if name else None


def _match_rows(names: list[str], table: TelemetryTable) -> list[int]:
    if table.names is not None:
        index = {Path(n).name.lower(): i for i, n in enumerate(table.names)}
        missing = [n for n in names if n.lower() not in index]
        if missing:
            raise UserError(f"the telemetry has no row for {len(missing)} photos (first: {missing[0]})", table.source)
        return [index[n.lower()] for n in names]
    if len(table) != len(names):
        raise UserError(f"the telemetry has {len(table)} rows and no photo names, but there are "
                        f"{len(names)} photos", table.source)
    return list(range(len(names)))


def ingest_photos(photos: str | Path, out: str | Path, capture: Capture | None = None, *,
                  telemetry: str | Path | None = None, camera: str | Path | None = None,
                  undistort: bool = False, equalize: bool = False, max_width_px: int | None = None,
                  progress: Progress | None = None, force: bool = False,
                  max_log_distance_m: float = MAX_LOG_DISTANCE_M) -> dict:
    """A folder of geotagged photos (poses from EXIF/XMP or a CSV) -> flight dataset at ``out``.
    Photos taken farther than ``max_log_distance_m`` from the capture's site are refused unless ``force``."""
    progress = progress or (lambda f, m="": None)
    capture = capture or Capture()
    staging = _Staging(out)
    chosen = chosen_camera(camera, capture)  # a bad camera file is refused before any work
    simulated = simulated_marker(photos, telemetry)
    infos = photo_infos(photos)
    table = read_telemetry(telemetry) if telemetry is not None else read_telemetry(photos, format="photos")
    names = [i.path.name for i in infos]
    rows = _match_rows(names, table)
    check_log_near_site(table, capture, force, max_log_distance_m)
    sizes = {(i.width_px, i.height_px) for i in infos}
    if len(sizes) > 1:
        raise UserError(f"photos come in {len(sizes)} sizes; ingest one camera setting at a time", photos)
    w, h = sizes.pop()
    cam = photo_camera(chosen, infos, w, h)
    frame = local_frame_for(capture, table)
    maps = None
    if undistort and any(cam.distortion):
        import cv2 as _cv2

        K = cam.intrinsics("photo", w, h)
        maps = _cv2.initUndistortRectifyMap(K, np.asarray(cam.distortion), None, K, (w, h), _cv2.CV_16SC2)
    reencode = maps is not None or equalize or bool(max_width_px and w > max_width_px)
    entries, out_w, out_h = [], w, h
    with staging as ds:
        with ds.writing("frames", folder=True, by="ingest") as folder:
            for k, info in enumerate(infos):
                if reencode:
                    img = cv2.imread(str(info.path), cv2.IMREAD_COLOR)
                    if img is None:
                        raise UserError("not a readable JPEG image", info.path)
                    img = prepare_frame(img, maps, equalize, max_width_px)
                    out_h, out_w = img.shape[:2]
                    name = info.path.stem + ".jpg"
                    cv2.imwrite(str(folder / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
                else:
                    name = info.path.name
                    shutil.copyfile(info.path, folder / name)
                entries.append({"file": f"frames/{name}", "index": k, "target_s": None, "t_video_s": None,
                                "t_s": float(table.t_s[rows[k]]), "sharpness": None, "kept": True,
                                "reason": None, "source": str(info.path)})
                progress((k + 1) / len(infos), name)
        sub = TelemetryTable(t_s=np.arange(len(rows), dtype=float),
                             columns={c: table[c][rows] for c in POSE_FIELDS}, format=table.format)
        poses, vertical = poses_at(sub, np.arange(len(rows), dtype=float), frame, capture.home_up_m)
        for e, p in zip(entries, poses):
            p.update({"file": e["file"], "t_s": e["t_s"], "t_video_s": None})
        ds.write_json("frames.json", {"source": str(photos), "video_fps": None, "sample_rate_hz": None,
                                      "video_width_px": None, "video_height_px": None, "blur_ratio": None,
                                      "frames": entries}, by="ingest")
        ds.write_json("poses.json", {"frame": frame.as_dict(), "vertical_reference": vertical, "offset_s": 0.0,
                                     "poses": poses}, by="ingest")
        cam_d = _camera_dict(cam, out_w, out_h, "photo", maps is not None, equalize)
        ds.write_json("camera.json", cam_d, by="ingest")
        sync = SyncResult(0.0, "photos", 1.0, {"note": "each photo carries its own pose"})
        ds.write_json("sync.json", sync.as_dict(), by="ingest")
        ds.write_arrays("telemetry.npz", by="ingest", **table.to_arrays())
        ds.update_capture({**capture.as_dict(), "camera": cam_d,
                           "sources": {"photos": str(photos), "log": str(telemetry) if telemetry else None,
                                       "log_format": table.format},
                           "simulated": simulated,
                           "ingest": {"undistort": undistort, "equalize": equalize, "max_width_px": max_width_px}})
    return {**_summary(out, entries, poses, sync, table), "simulated": simulated, "camera": _camera_summary(cam_d)}
