"""One flight from its files to its findings: ingest (when needed), analyse, report.

``process_flight`` is the one function that every face calls for a flight: ``uvrsab demo`` (after it
has simulated the flight), the TUI's Process screen and ``uvrsab batch`` (one Dask task per flight).

* **ingest** runs only when ``dataset_dir`` holds no flight dataset yet; the dataset is built in a
  hidden folder beside it and renamed into place (``uvrsab_gcs.ingest``), so a crash leaves no
  partial dataset;
* **analyse** is ``run_stages``: the requested stages (all applicable ones by default) in
  dependency order, each skipped when its outputs exist and its inputs and settings are unchanged;
* **report** writes ``report.html``/``report.json`` in the dataset, unless nothing changed and the
  report is already there.

Progress goes to ``on_event`` as the stage runner's ``ProgressEvent``; ingest and the report come as
the pseudo-stages ``"ingest"`` and ``"report"`` (kinds ``start``, ``progress``, ``done``).

The result is a small record: what was done (``status``: ``done`` when something ran, ``skipped``
when everything was up to date, ``failed`` with ``error`` when ingest or a stage failed), the
ingest summary (``None`` when the dataset existed), every stage's ``results.json`` entry, the
report's path and the wall time.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from .dataset import FlightDataset
from .errors import UserError
from .stages import ProgressEvent, Stage, run_stages

FAILED_STATUSES = ("failed", "blocked")


@dataclass
class FlightResult:
    """What ``process_flight`` did to one flight."""

    dataset: str
    status: str  # done | skipped | failed
    error: str | None = None
    ingested: dict | None = None  # the ingest summary; None when the dataset was there already
    stages: dict[str, dict] = field(default_factory=dict)  # name -> results.json entry
    ran: list[str] = field(default_factory=list)  # stages that ran this time (the others were up to date)
    report: str | None = None
    wall_s: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def has_dataset(dataset_dir: str | Path) -> bool:
    return (Path(dataset_dir) / "manifest.json").is_file()


def ingest_flight(dataset_dir: str | Path, *, video: str | Path | None = None, log: str | Path | None = None,
                  photos: str | Path | None = None, telemetry: str | Path | None = None,
                  subtitle: str | Path | None = None, mission: str | Path | None = None,
                  mode: str | None = None, site: str | Path | None = None, buildings: list[str] | None = None,
                  camera: str | Path | None = None, capture=None, fps_hz: float | None = None,
                  ingest_options: dict | None = None,
                  progress: Callable[[float, str], None] | None = None) -> dict:
    """Video + log (or photos) into a new flight dataset at ``dataset_dir``; the ingest summary.

    ``capture`` (an ``ingest.Capture``) replaces ``mission``/``mode``/``site``/``buildings``."""
    from .ingest import capture_from_options, ingest_photos, ingest_video

    if (video is None) == (photos is None):
        raise UserError("give a video and its log, or a folder of photos")
    if capture is None:
        capture = capture_from_options(mission, mode, site, buildings or [])
    options = dict(ingest_options or {})
    if video is not None:
        if log is None:
            raise UserError("the video needs a flight log (or the DJI .SRT)", video)
        return ingest_video(video, log, dataset_dir, capture, fps_hz=fps_hz, subtitle=subtitle, camera=camera,
                            progress=progress, **options)
    return ingest_photos(photos, dataset_dir, capture, telemetry=telemetry, camera=camera, progress=progress,
                         **options)


def process_flight(dataset_dir: str | Path, *, video: str | Path | None = None, log: str | Path | None = None,
                   photos: str | Path | None = None, telemetry: str | Path | None = None,
                   subtitle: str | Path | None = None, mission: str | Path | None = None,
                   mode: str | None = None, site: str | Path | None = None, buildings: list[str] | None = None,
                   camera: str | Path | None = None, capture=None, fps_hz: float | None = None,
                   ingest_options: dict | None = None, stages: list[str] | None = None,
                   settings: dict[str, dict] | None = None, installed: dict[str, Stage] | None = None,
                   on_event: Callable[[ProgressEvent], None] | None = None, force: bool = False,
                   report: bool = True) -> FlightResult:
    """Ingest (when ``dataset_dir`` is not a dataset yet), analyse and report one flight.

    A user mistake in the inputs (unreadable video, no GPS, unknown stage) raises ``UserError``
    before anything is written; a failing stage does not raise: it is recorded in ``results.json``
    and the result's ``status`` is ``failed`` with the stage's reason."""
    t0 = time.perf_counter()
    emit = on_event or (lambda ev: None)
    ingested = None
    if not has_dataset(dataset_dir):
        if video is None and photos is None:
            raise UserError("not a flight dataset, and no video or photos to ingest into it", dataset_dir)
        emit(ProgressEvent("start", "ingest", 0, 1))
        ingested = ingest_flight(
            dataset_dir, video=video, log=log, photos=photos, telemetry=telemetry, subtitle=subtitle,
            mission=mission, mode=mode, site=site, buildings=buildings, camera=camera, capture=capture,
            fps_hz=fps_hz, ingest_options=ingest_options,
            progress=lambda f, m="": emit(ProgressEvent("progress", "ingest", 0, 1, float(f), m)))
        emit(ProgressEvent("done", "ingest", 0, 1, 1.0, f"{ingested['frames_kept']} frames"))
    ds = FlightDataset(dataset_dir)
    ran: list[str] = []
    plan: list[str] = []

    def on_stage_event(ev: ProgressEvent) -> None:
        if ev.kind == "plan":
            plan.append(ev.stage)
        elif ev.kind == "start":
            ran.append(ev.stage)
        emit(ev)

    results = run_stages(ds, stages, settings, stages=installed, on_event=on_stage_event, force=force)
    entries = {name: e for name, e in results.get("stages", {}).items() if name in plan}
    report_path = ds.root / "report.html"
    if report and (ingested is not None or ran or not report_path.exists()):
        from .report import write_report

        emit(ProgressEvent("start", "report", 0, 1))
        report_path = write_report(ds)[0]
        emit(ProgressEvent("done", "report", 0, 1, 1.0, str(report_path)))
    failed = {n: e for n, e in entries.items() if e.get("status") in FAILED_STATUSES}
    error = "; ".join(f"stage {n} {e['status']}: {e.get('error')}" for n, e in failed.items()) or None
    status = "failed" if failed else ("done" if ingested is not None or ran else "skipped")
    return FlightResult(str(dataset_dir), status, error, ingested, entries, ran,
                        str(report_path) if report and report_path.exists() else None,
                        round(time.perf_counter() - t0, 3))


def stage_figures(entries: dict[str, dict]) -> dict[str, Any]:
    """``{stage: {"status", "figures", "error"}}``: the part of results.json a summary shows."""
    return {k: {"status": v["status"], "figures": v.get("figures", {}), "error": v.get("error")}
            for k, v in entries.items()}
