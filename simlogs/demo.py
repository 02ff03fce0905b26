"""``uvrsab demo``: the whole flow on the built-in demo site, with nothing but this machine.

The demo is planned and ingested on a ROUGH map of the demo site, as a user's would be
(``site.geojson``: each footprint shifted up to 1 m, turned 2 degrees, grown 4 %, its height 0.5 m
off; ``simlogs.gen_sites.rough_map_geojson``, seeded), while the world is rendered from the EXACT
site (``world.geojson``); the figures are compared with the exact world's truth (``truth.json``).

For each capture mode (roof, frontal, in-between) over the demo pair A/B:

1. plan the mission (``missions.plan.plan_mission``) on the rough map, video capture, with the
   synthetic camera;
2. fly it through MAVSDK against the simulated vehicle (``simlogs.vehicle``, a child process on
   loopback UDP, faster than real time), recording the link's ``.tlog``; the vehicle writes its
   true trajectory;
3. render the video of the exact world along that true trajectory and write the noisy flight log
   the way a consumer drone would (``simlogs.synthetic``, with a hidden video-to-log offset);
4.-5. ``uvrsab_gcs.pipeline.process_flight``, the function ``uvrsab batch`` and the TUI's Process
   screen call too: ingest video + log into a flight dataset (frames sampled at the mode's rate, time sync,
   poses; the site is the rough map the mission carries), run the installed analysis stages and
   write the HTML report;
6. compare with the ground truth: the time offset found against the hidden one, the ingested
   camera positions against the true ones, each figure against the exact world's.

The summary lists each figure with its unit; every step is the same function the CLI and the TUI
call.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.dataset import FlightDataset, atomic_write_json
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.pipeline import process_flight, stage_figures
from uvrsab_gcs.site import load_site

from .demo_site import demo_site_geojson, write_demo_site

MODES = ("roof", "frontal", "in-between")
PAIR = ["A", "B"]


@dataclass
class DemoSettings:
    width_px: int = 640
    height_px: int = 360
    video_fps: float = 4.0
    sample_rate_hz: float | None = None  # frames ingested per second of video; None: ingest's default for
    # the mode (what SfM needs: 2 to 3 per second), at most the video's frame rate
    speedup: float = 25.0  # simulated seconds per real second while flying through MAVSDK
    fly_via_mavsdk: bool = True  # False: kinematic playback only (no MAVLink)
    seed: int = 0
    rough_map: bool = True  # plan and ingest on a rough map of the site (False: on the exact world's footprints)
    max_frames: int | None = None  # render only the first frames (tests)
    stages: list[str] | None = None  # the stages to run (None: every installed one; []: none, tests)
    stage_settings: dict[str, dict] | None = None  # STAGE -> {SETTING: VALUE} (None: every stage's defaults)
    oversample_modes: tuple[str, ...] = ()  # modes whose video is ingested at every frame (at most 3 per second)
    # while the flight is planned for the ingest rate: more views of each point at the same flight

    @classmethod
    def quick(cls, **changes) -> "DemoSettings":
        """``uvrsab demo --quick``: fewer video frames (3 fps instead of 4, flown at x40), what CI runs.
        The size stays 640x360: below it the sparse cloud is too thin for the walls and edges that
        the gap is measured on (at 320x180 and 480x270 the frontal and in-between gaps fail or are
        30 % off), and the stages ingest the same 2 to 3 frames per second either way. The classical
        roof segmenter works on 320 px images (``roof_mask.work_px``; its edges are still refined at
        640): a third of its time on the roof flight's 170-odd frames. The frontal flight, planned for
        2 frames/s, is ingested at all 3 (``oversample_modes``): on one quick demo's frontal flight the
        far facade's corner strip came out thin at 2 frames/s and the gap read +10.0 % (3.300 m for
        3.000; another flight -0.13 %), the same flight at 3 frames/s -0.27 %."""
        return cls(**{"width_px": 640, "height_px": 360, "video_fps": 3.0, "speedup": 40.0,
                      "stage_settings": {"roof_mask": {"work_px": 320}}, "oversample_modes": ("frontal",),
                      **changes})


def plan_rate_hz(mode: str, s: DemoSettings) -> float:
    """The frame rate the flight is planned for (its overlap between sampled frames)."""
    from uvrsab_gcs.ingest import default_fps_hz

    return s.sample_rate_hz if s.sample_rate_hz is not None else min(s.video_fps, default_fps_hz(mode))


def ingest_rate_hz(mode: str, s: DemoSettings) -> float:
    """The frame rate ingest samples: the planned one, or every frame up to 3 per second in the
    ``oversample_modes``."""
    return min(s.video_fps, 3.0) if mode in s.oversample_modes else plan_rate_hz(mode, s)


def planner_settings(mode: str, s: DemoSettings, site=None) -> dict:
    """Video capture planned for the plan rate (``plan_rate_hz``). Below 1280 px wide the synthetic camera cannot
    reach the 1 cm/px that distance work wants at the default standoffs (640x360 gives about
    1.7 cm/px), so the demo's GSD target follows its resolution instead of failing the plan. In the
    gap, the clearance follows the map (``site``, see ``inbetween_clearance_m``)."""
    settings = {"fps": plan_rate_hz(mode, s)}
    if mode != "in-between":
        settings["capture"] = "video"
    if mode != "roof" and s.width_px < 1280:
        settings["gsd_target_cm_px"] = round(1.0 * 1280 / s.width_px, 2)
    if mode == "in-between" and site is not None:
        clearance = inbetween_clearance_m(site)
        if clearance is not None:
            settings["min_clearance_m"] = clearance
    return settings


def inbetween_clearance_m(site, margin_m: float = 0.1, pair=tuple(PAIR)) -> float | None:
    """The clearance to plan the gap with when the map's gap is too narrow for the planner's
    default (None when it is not): a rough map narrows the demo's 3.0 m gap (seed 0: 1.84 m at
    its narrowest, footprints grown and moved towards each other), and the planner refuses it at
    its default 1 m, as it would a user's; a user lowers ``min_clearance_m`` to what the map's gap
    allows, and so does the demo (half of the gap less the vehicle and ``margin_m``, in 5 cm steps).
    Below 0.3 m it is left to the planner to refuse. ``pair``: the two buildings of the gap."""
    import math

    from missions.feasibility import load_vehicle
    from missions.settings import InBetweenSettings
    from uvrsab_gcs.site import facing_facades

    default = InBetweenSettings().min_clearance_m
    size = load_vehicle(None).size_m
    gap = facing_facades(site.building(pair[0]), site.building(pair[1])).min_gap_m
    if gap >= 2 * default + size:
        return None
    fit = math.floor(((gap - size) / 2 - margin_m) * 20 + 1e-9) / 20
    return fit if fit >= 0.3 else None


def demo_sites(out: Path, s: DemoSettings) -> dict:
    """Write the exact world (``world.geojson``, what the renderer builds and the truth is taken
    from) and the map the demo plans and ingests on (``site.geojson``: a rough copy of it, unless
    ``s.rough_map`` is False). Returns {"site": map path, "world": world path, "map": what the map's
    errors are}."""
    from uvrsab_gcs.dataset import atomic_write_json

    from .gen_sites import ROUGH_MAP, rough_map_geojson

    world = write_demo_site(out / "world.geojson")
    if not s.rough_map:
        site = write_demo_site(out / "site.geojson")
        return {"site": site, "world": world, "map": {
            "rough": False, "errors": {}, "description": "planned and ingested on the exact world's footprints "
                                                         "(every hint equal to the truth)"}}
    rough, errors = rough_map_geojson(demo_site_geojson(), seed=s.seed)
    rough["name"] = f"uvrsab demo site, rough map (seed {s.seed})"
    site = out / "site.geojson"
    atomic_write_json(site, rough)
    r = ROUGH_MAP
    return {"site": site, "world": world, "map": {
        "rough": True, "seed": s.seed, **r, "errors": errors,
        "description": f"planned and ingested on a rough map ({site.name}: each footprint shifted up to "
                       f"{r['max_shift_m']:g} m, turned {r['turn_deg']:g} degrees, grown {r['grow_pct']:g} %, "
                       f"its height {r['height_error_m']:g} m off; seed {s.seed}); rendered from the exact "
                       f"world ({world.name}), and the truth is the exact world's"}}


def fly_with_simulated_vehicle(mission, out_dir: Path, speedup: float) -> tuple[dict, Path]:
    """Upload and fly ``mission`` through MAVSDK against a simulated vehicle on loopback UDP.

    Returns the fly result and the path of the vehicle's true trajectory (.npz)."""
    from uvrsab_gcs.link import fly_mission
    from uvrsab_gcs.link.relay import free_udp_port

    from .vehicle import start_sim_vehicle_process

    port = free_udp_port()
    truth = out_dir / "vehicle_truth.npz"
    home = (mission.home.lat, mission.home.lon, mission.home.alt_amsl_m)
    proc = start_sim_vehicle_process(f"udpout://127.0.0.1:{port}", home=home, speedup=speedup,
                                     truth_path=truth, log_path=out_dir / "vehicle.log")
    try:
        result = asyncio.run(fly_mission(f"udpin://127.0.0.1:{port}", mission, record=out_dir / "link.tlog",
                                         timeout_s=600.0))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except Exception:
            proc.kill()
    if not truth.exists():
        raise RuntimeError(f"the simulated vehicle wrote no trajectory (see {out_dir / 'vehicle.log'})")
    return result, truth


def true_sync_offset_s(dataset: FlightDataset, truth: dict) -> float:
    """The offset (log time = video time + offset) that ingest should have found: the true video
    start on the log's own time axis, which starts at the log's first record."""
    import datetime as dt

    from uvrsab_gcs.telemetry import TelemetryTable

    table = TelemetryTable.from_arrays(dataset.read_arrays("telemetry.npz"))
    log_start_unix = dt.datetime.fromisoformat(truth["log_start_utc"]).timestamp()
    return float(truth["video_start_true_s"]) - (float(table.utc_start_s) - log_start_unix)


def compare_with_truth(dataset: FlightDataset, render_dir: Path, world_frame=None) -> dict:
    """Sync error against the true offset and position error of the ingested camera poses. The
    true positions are in the world's ENU frame (``world_frame``, a ``LocalFrame``; None: the
    dataset's own), the ingested ones in the frame of the site they were ingested with (a rough
    map's origin is not the world's): the truth is moved into the dataset's frame first."""
    from uvrsab_gcs.geo import LocalFrame

    truth = json.loads((render_dir / "frames_truth" / "poses.json").read_text())
    found = float(dataset.sync()["offset_s"])
    true = true_sync_offset_s(dataset, truth)
    ds_frame = LocalFrame.from_dict(dataset.read_json("poses.json")["frame"])
    true_by_index = {}
    for f in truth["frames"]:
        e, n, u = f["east_m"], f["north_m"], f["up_m"]
        if world_frame is not None:
            lat, lon, alt = world_frame.to_wgs84(e, n, u)
            e, n, _ = ds_frame.to_enu(lat, lon, alt)
            u = u + world_frame.alt0_m - ds_frame.alt0_m  # heights above each frame's ground
        true_by_index[f["index"]] = (float(e), float(n), float(u))
    errs = []
    for frame in dataset.frames():
        t = true_by_index.get(frame.index)
        enu = frame.pose.enu_m if frame.pose else None
        if t is None or enu is None:
            continue
        errs.append([enu[0] - t[0], enu[1] - t[1], enu[2] - t[2]])
    e = np.asarray(errs) if errs else np.zeros((0, 3))
    return {
        "sync_offset_found_s": round(found, 3),
        "sync_offset_true_s": round(true, 3),
        "sync_error_s": round(abs(found - true), 3),
        "sync_method": dataset.sync().get("method"),
        "poses_compared": int(len(e)),
        "position_rms_horizontal_m": round(float(np.sqrt((e[:, :2] ** 2).sum(1).mean())), 3) if len(e) else None,
        "position_rms_vertical_m": round(float(np.sqrt((e[:, 2] ** 2).mean())), 3) if len(e) else None,
    }


def run_demo(out_dir: str | Path, modes: tuple[str, ...] = MODES, settings: DemoSettings | None = None,
             progress: Callable[[str], None] | None = None) -> dict:
    """Run the demo into ``out_dir`` (created; must not hold a previous demo). Returns the summary."""
    from missions.model import save_mission
    from missions.plan import plan_mission

    from .synthetic import FlightSettings, synthetic_flight

    s = settings or DemoSettings()
    say = progress or (lambda msg: None)
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise UserError("folder exists and is not empty (choose another --out or remove it)", out)
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        raise UserError(f"unknown mode {', '.join(unknown)} (modes: {', '.join(MODES)})")
    out.mkdir(parents=True, exist_ok=True)
    sites = demo_sites(out, s)
    site_path, world_path = sites["site"], sites["world"]
    site = load_site(site_path)  # the map: what the user has
    world = load_site(world_path)  # the exact footprints: what the renderer builds
    camera = load_camera("sim_720p").with_video(s.width_px, s.height_px, s.video_fps)
    summary = {"out": str(out), "site": str(site_path), "world": str(world_path), "map": sites["map"],
               "buildings": PAIR, "modes": {}}
    say(sites["map"]["description"])
    for mode in modes:
        t0 = time.perf_counter()
        mode_dir = out / mode
        mode_dir.mkdir()
        say(f"{mode}: planning")
        mission = plan_mission(site, mode, PAIR, camera, planner_settings(mode, s, site))
        save_mission(mission, mode_dir / "mission.json")
        planned = mission.summary
        entry = {"waypoints": len(mission.waypoints), "violations": [v.as_dict() for v in mission.violations],
                 "planned": {"length_m": planned.length_m, "duration_s": planned.duration_s,
                             "gsd_cm_px": planned.gsd_cm_px, "min_clearance_m": planned.min_clearance_m,
                             "front_overlap": planned.front_overlap}}
        trajectory = None
        if s.fly_via_mavsdk:
            say(f"{mode}: flying {len(mission.waypoints)} waypoints through MAVSDK (simulated vehicle, "
                f"x{s.speedup:g})")
            flown, trajectory = fly_with_simulated_vehicle(mission, mode_dir, s.speedup)
            entry["flown"] = flown
        say(f"{mode}: rendering the video of the exact world and writing the flight log")
        render_dir = mode_dir / "flight"
        rendered = synthetic_flight(world_path, mode, PAIR, render_dir, mission=mission, trajectory=trajectory,
                                    settings=FlightSettings(fps=s.video_fps, width_px=s.width_px,
                                                            height_px=s.height_px, seed=s.seed,
                                                            max_frames=s.max_frames))
        entry["rendered"] = {k: rendered[k] for k in ("frames", "fps", "resolution", "duration_s")}
        say(f"{mode}: ingesting {rendered['frames']} frames with the flight log, analysing, reporting")
        processed = process_flight(mode_dir / "dataset", video=render_dir / "video.mp4",
                                   log=render_dir / "flight.tlog", mission=render_dir / "mission.json",
                                   subtitle=render_dir / "flight.SRT", fps_hz=ingest_rate_hz(mode, s),
                                   stages=s.stages, settings=s.stage_settings,
                                   on_event=lambda ev: ev.kind == "start" and say(f"{mode}: {ev.stage}"))
        entry["ingested"] = {k: processed.ingested[k] for k in ("frames_kept", "frames_rejected")}
        entry["stages"] = stage_figures(processed.stages)
        entry["report"] = processed.report
        entry["truth_check"] = compare_with_truth(FlightDataset(processed.dataset), render_dir, world.frame)
        entry["truth_gap_m"] = rendered["truth"]["pairs"][0]["gap_m"] if rendered["truth"]["pairs"] else None
        entry["wall_s"] = round(time.perf_counter() - t0, 1)
        summary["modes"][mode] = entry
        say(f"{mode}: done in {entry['wall_s']} s")
    if summary["modes"]:  # one report of the site over every mode's dataset, then the table
        from uvrsab_gcs.report import write_report

        from .demo_table import demo_table

        say("writing the site's report over all flights")
        summary["report"] = str(write_report([FlightDataset(out / m / "dataset") for m in summary["modes"]],
                                             out / "report.html")[0])
        summary["table"] = demo_table(summary)
    atomic_write_json(out / "summary.json", summary)
    return summary
