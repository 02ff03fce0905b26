"""What the Process and Results screens call: plain functions over the library.

The Process screen ingests a video and its log (or the flight just flown; with ``--sim`` rendered
by the synthetic camera first) and runs stages through ``uvrsab_gcs.pipeline.process_flight``,
the same function as ``uvrsab demo`` and ``uvrsab batch``. The Results screen shows
``report.build_report`` of the dataset and writes the report with ``report.write_report``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import UserError
from ..stages import ProgressEvent, Stage, discover_stages
from .forms import FieldSpec, form_fields, parse_form

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v")
LOG_SUFFIXES = (".tlog", ".ulg", ".bin", ".log", ".srt", ".csv")


class ProcessCancelled(BaseException):
    """Raised inside the pipeline's progress callback when the operator cancels (a BaseException
    so that no stage's own ``except Exception`` swallows it; the dataset's atomic writes leave
    nothing half-written)."""


@dataclass
class StageChoice:
    """One installed stage as the Process screen offers it."""

    name: str
    description: str
    applicable: bool
    fields: list[FieldSpec]


_FOUND: tuple[dict, dict] | None = None  # discover_stages() once per process: the plugins' imports take seconds
_FOUND_LOCK = threading.Lock()


def installed_stages() -> tuple[dict[str, Stage], dict[str, str]]:
    """``discover_stages()``, the first call's answer kept (a plugin installed later needs a restart)."""
    global _FOUND
    with _FOUND_LOCK:
        if _FOUND is None:
            _FOUND = discover_stages()
        return _FOUND


def prefetch_stages() -> None:
    """Find the installed stages in a background thread, so that the Process screen has them at once."""
    threading.Thread(target=installed_stages, daemon=True, name="uvrsab-find-stages").start()


def stage_choices(mode: str | None, installed: dict[str, Stage] | None = None) -> tuple[list[StageChoice], dict]:
    """Installed stages (entry points, third-party ones included) with their settings as form
    fields, and the entry points that failed to load (name -> reason)."""
    if installed is None:
        installed, broken = installed_stages()
    else:
        broken = {}
    out = []
    for name, st in installed.items():
        applicable = st.modes is None or mode is None or mode in st.modes
        try:
            fields = form_fields(st.Settings)
        except TypeError:  # NoSettings or not a dataclass
            fields = []
        out.append(StageChoice(name, st.description or "", applicable, fields))
    return out, broken


def stage_settings(choices: list[StageChoice], texts: dict[str, dict[str, str]]) -> tuple[dict, dict]:
    """Typed form texts -> (``{stage: {setting: value}}`` of the changed ones, ``{stage.setting: reason}``)."""
    settings, errors = {}, {}
    for c in choices:
        given = texts.get(c.name, {})
        values, errs = parse_form([f for f in c.fields if f.name in given], given)  # only what was typed
        for k, why in errs.items():
            errors[f"{c.name}.{k}"] = why
        changed = {f.name: values[f.name] for f in c.fields
                   if f.name in values and f.name in given and values[f.name] != f.default}
        if changed:
            settings[c.name] = changed
    return settings, errors


def newest_flight(tlog_dir: str | Path) -> Path | None:
    """The most recent recording (``flight-*.tlog``) in the Fly screen's folder."""
    folder = Path(tlog_dir).expanduser()
    if not folder.is_dir():
        return None
    logs = sorted(folder.glob("flight-*.tlog"), key=lambda p: p.stat().st_mtime)
    return logs[-1] if logs else None


def default_dataset_dir(source: str | Path, base: str | Path = "datasets") -> Path:
    """A new dataset folder named after the video or log: ``datasets/NAME`` (``NAME-2`` ... when taken)."""
    stem = Path(source).stem or "flight"
    base = Path(base)
    cand = base / stem
    n = 2
    while cand.exists() and any(cand.iterdir()):
        cand = base / f"{stem}-{n}"
        n += 1
    return cand


def capture_for(session, mission_path: str | Path | None):
    """The capture of a video the operator picked: its mission file, else the session's plan
    (site, mode, buildings). ``UserError`` when neither says what was flown."""
    from ..ingest import Capture, capture_from_options

    if mission_path:
        return capture_from_options(mission=Path(mission_path).expanduser())
    mission = session.mission
    if mission is not None:
        from ..site import site_to_geojson

        return Capture(mission.mode, session.site, list(mission.buildings), mission.as_dict(), None, 0.0,
                       site_geojson=site_to_geojson(session.site) if session.site else None)
    if session.site is None:
        raise UserError("no mission file and no site: give the mission.json of the flight, or open the "
                        "site (F2) and plan the mode (F3)")
    return Capture(session.mode, session.site, list(session.selected), None, None, 0.0)


def check_inputs(video: str, log: str) -> tuple[Path, Path]:
    """The picked files, checked: one line naming the file and the problem."""
    if not video.strip():
        raise UserError("pick the video (or f for the flight just flown)")
    v, lg = Path(video.strip()).expanduser(), Path(log.strip()).expanduser() if log.strip() else None
    if not v.is_file():
        raise UserError("video file not found", v)
    if lg is None:
        raise UserError("pick the flight log (.tlog, .ulg, .bin, DJI .SRT or CSV) for the video", v)
    if not lg.is_file():
        raise UserError("flight log not found", lg)
    return v, lg


@dataclass
class RenderedFlight:
    video: Path
    log: Path
    subtitle: Path
    mission: Path
    frames: int


def rendered_before(out_dir: str | Path) -> RenderedFlight | None:
    """The render ``render_flown`` made into ``out_dir`` before, when complete."""
    import json

    d = Path(out_dir) / "render"
    try:
        frames = len(json.loads((d / "frames_truth" / "poses.json").read_text())["frames"])
    except (OSError, ValueError, KeyError):
        return None
    if not (d / "video.mp4").is_file():
        return None
    return RenderedFlight(d / "video.mp4", d / "flight.tlog", d / "flight.SRT", d / "mission.json", frames)


def render_flown(session, out_dir: Path, truth_path: Path | None, width_px: int = 640, height_px: int = 360,
                 fps: float = 4.0, progress: Callable[[float, str], None] | None = None) -> RenderedFlight:
    """``--sim``: the flight just flown, rendered with the synthetic camera along the simulated
    vehicle's true path (its ``truth_path``, or the mission's kinematic playback when the vehicle
    wrote none), with the consumer-drone log that goes with the video."""
    from missions.model import save_mission
    from simlogs.synthetic import FlightSettings, synthetic_flight

    from ..site import site_to_geojson
    from ..dataset import atomic_write_json

    mission = session.mission
    if mission is None or session.site is None:
        raise UserError("plan (F3) and fly (F4) a mission first: the render follows the mission flown")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    site_path = out_dir / "site.geojson"
    atomic_write_json(site_path, site_to_geojson(session.site))
    save_mission(mission, out_dir / "planned_mission.json")
    say = progress or (lambda f, m="": None)
    trajectory = truth_path if truth_path is not None and Path(truth_path).is_file() else None
    camera = "sim_720p"
    if mission.camera:  # film with the camera the mission was planned for (ingest reads it from the mission)
        camera = str(out_dir / "camera.json")
        atomic_write_json(Path(camera), mission.camera)
    render_dir = out_dir / "render"
    say(0.0, "rendering along the vehicle's true path" if trajectory else "rendering the mission's playback")
    summary = synthetic_flight(site_path, mission.mode, list(mission.buildings), render_dir, mission=mission,
                               trajectory=trajectory,
                               settings=FlightSettings(fps=fps, width_px=width_px, height_px=height_px,
                                                       camera=camera),
                               progress=lambda what, k, total: say(k / max(total, 1), f"{what} {k}/{total}"))
    return RenderedFlight(render_dir / "video.mp4", render_dir / "flight.tlog", render_dir / "flight.SRT",
                          render_dir / "mission.json", int(summary["frames"]))


@dataclass
class Job:
    """One Process run: where the dataset goes and what feeds it."""

    dataset_dir: Path
    video: Path | None = None
    log: Path | None = None
    subtitle: Path | None = None
    mission: Path | None = None
    capture: object | None = None
    stages: list[str] | None = None
    settings: dict = field(default_factory=dict)
    cancel: threading.Event = field(default_factory=threading.Event)


def run_job(job: Job, on_event: Callable[[ProgressEvent], None], installed: dict[str, Stage] | None = None):
    """``process_flight`` for the job; ``ProcessCancelled`` as soon as a progress event comes after
    a cancel (a stage that reports no progress is stopped when it ends)."""
    from ..pipeline import process_flight

    def emit(ev: ProgressEvent) -> None:
        if job.cancel.is_set():
            raise ProcessCancelled()
        on_event(ev)

    capture = job.capture
    return process_flight(job.dataset_dir, video=job.video, log=job.log, subtitle=job.subtitle,
                          mission=job.mission if capture is None else None, capture=capture, stages=job.stages,
                          settings=job.settings, installed=installed, on_event=emit)


def sync_text(ds) -> str:
    """The sync report of an ingested dataset: offset, confidence, method."""
    try:
        s = ds.sync()
    except Exception:
        return "sync: none recorded"
    conf = s.get("confidence")
    return (f"sync: offset {s.get('offset_s', 0.0):+.3f} s, confidence "
            f"{'—' if conf is None else f'{conf:.2f}'}, method {s.get('method')}")
