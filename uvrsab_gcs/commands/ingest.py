"""``uvrsab ingest``: video and flight log (or photos) into a flight dataset."""

from __future__ import annotations

from pathlib import Path

import typer

from ..errors import UserError
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def ingest(
        out: Path = typer.Option(..., "--out", help="the flight dataset folder to create"),
        video: Path = typer.Option(None, "--video", help="the flight video"),
        log: Path = typer.Option(None, "--log", help="flight log (.ulg, .bin, .tlog, DJI .SRT, CSV)"),
        photos: Path = typer.Option(None, "--photos", help="folder of geotagged JPEGs (instead of --video)"),
        telemetry: Path = typer.Option(None, "--telemetry", help="with --photos: CSV with a row per photo"),
        fps: float = typer.Option(None, "--fps", help="frames sampled per second of video (default by mode: "
                                                      "in-between 3, frontal 2, roof 2, none given 2)"),
        offset_s: float = typer.Option(None, "--offset-s", help="log time minus video time, seconds "
                                                                  "(skips the automatic estimate)"),
        no_auto_sync: bool = typer.Option(False, "--no-auto-sync", help="do not estimate the offset from optical flow"),
        srt: Path = typer.Option(None, "--srt", help="the video's DJI .SRT when --log is another log: its clock "
                                                    "narrows the sync search (found beside the video otherwise)"),
        mission: Path = typer.Option(None, "--mission", help="the planner's mission.json"),
        mode: str = typer.Option(None, "--mode", help="capture mode: roof, frontal, in-between"),
        site: Path = typer.Option(None, "--site", help="site GeoJSON or KML, or 'demo' for the built-in demo site"),
        building: list[str] = typer.Option(None, "--building", help="building name in the site (repeat)"),
        camera: str = typer.Option(None, "--camera", help="camera profile name or camera file (e.g. from uvrsab "
                                                          "calibrate); default: the photos' EXIF over the profile "
                                                          "of their model, the video's DJI subtitle focal length"),
        undistort: bool = typer.Option(False, "--undistort", help="undistort frames with the camera model"),
        equalize: bool = typer.Option(False, "--equalize", help="equalise histograms (CLAHE)"),
        blur_ratio: float = typer.Option(0.5, "--blur-ratio", help="reject a frame below this fraction of its "
                                                                   "neighbours' sharpness"),
        window_s: float = typer.Option(0.05, "--window-s", help="keep the sharpest frame within this many "
                                                                "seconds of each sample time"),
        max_width: int = typer.Option(None, "--max-width", help="downscale frames wider than this (px)"),
        json_out: bool = typer.Option(False, "--json", help="print the summary as JSON"),
        force: bool = typer.Option(False, "--force", help="ingest a log whose positions are far from the site "
                                                          "or mission (refused otherwise)"),
        force_sync: bool = typer.Option(False, "--force-sync", help="ingest a DJI subtitle log whose length does "
                                                                    "not match the video's (refused otherwise)"),
        max_log_distance_m: float = typer.Option(None, "--max-log-distance-m", min=0.0,
                                                 help="refuse a log whose nearest position is farther than this "
                                                      "from the site or mission (default 1000)"),
    ) -> None:
        """Sample video frames, read the log, time-sync them and write a flight dataset."""
        from ..ingest import capture_from_options

        if (video is None) == (photos is None):
            raise UserError("give --video VIDEO --log LOG, or --photos DIR")
        if video is not None and log is None:
            raise UserError("--video needs --log (the flight log or the DJI .SRT)")
        if photos is not None and log is not None:
            raise UserError("with --photos, give a CSV as --telemetry (not --log)")
        capture = capture_from_options(mission, mode, site, building or [])
        near = {"force": force} if max_log_distance_m is None else {"force": force,
                                                                    "max_log_distance_m": max_log_distance_m}
        for w in capture.site.warnings if capture.site else ():
            typer.echo(f"uvrsab ingest: warning: {capture.site.source}: {w}", err=True)
        try:
            summary = _ingest(video, photos, log, out, capture, fps, offset_s, no_auto_sync, srt, camera, undistort,
                              equalize, blur_ratio, window_s, max_width, telemetry, force_sync, near)
        except KeyboardInterrupt:
            typer.echo(f"uvrsab ingest: interrupted; {_left_behind(out)}", err=True)
            raise typer.Exit(130) from None
        if json_out:
            print_json(summary)
            return
        s = summary["sync"]
        typer.echo(f"{out}: {summary['frames_kept']} frames kept, {summary['frames_rejected']} rejected, "
                   f"{summary['poses_with_position']} poses; sync {s['offset_s']:+.3f} s ({s['method']}, "
                   f"confidence {s['confidence']:.2f})")
        cam = summary.get("camera")
        if cam:
            typer.echo(f"  camera: {cam['name']}, focal {cam['focal_px']:.1f} px"
                       + (" (calibrated)" if cam["calibrated"] else "")
                       + (f" from {cam['focal_length_source']}" if cam.get("focal_length_source") else ""))
        for w in summary["warnings"]:
            typer.echo(f"  warning: {w}")
        if s.get("warning"):
            typer.echo(f"  warning: {s['warning']}")
            typer.echo(f"uvrsab ingest: warning: sync: {s['warning']}", err=True)


def _ingest(video, photos, log, out, capture, fps, offset_s, no_auto_sync, srt, camera, undistort, equalize,
            blur_ratio, window_s, max_width, telemetry, force_sync, near) -> dict:
    from ..ingest import ingest_photos, ingest_video

    if video is not None:
        return ingest_video(video, log, out, capture, fps_hz=fps, offset_s=offset_s, auto_sync=not no_auto_sync,
                            subtitle=srt, camera=camera, undistort=undistort, equalize=equalize,
                            blur_ratio=blur_ratio, window_s=window_s, max_width_px=max_width,
                            force_sync=force_sync, **near)
    return ingest_photos(photos, out, capture, telemetry=telemetry, camera=camera, undistort=undistort,
                         equalize=equalize, max_width_px=max_width, **near)


def _left_behind(out: Path) -> str:
    """What an interrupted ingest kept: the dataset is built in a hidden folder beside ``out``
    and renamed into place only when complete, so either all of it or nothing."""
    import shutil

    for stale in out.parent.glob(f".{out.name}.tmp-*"):  # removed by ingest itself; make sure
        shutil.rmtree(stale, ignore_errors=True)
    if (out / "manifest.json").is_file():
        return f"the dataset at {out} was complete before the interrupt and is kept"
    return f"nothing was kept: no partial dataset at {out} (its temporary folder was removed)"
