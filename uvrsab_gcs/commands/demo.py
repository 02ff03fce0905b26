"""``uvrsab demo``: the end-to-end job on the built-in demo site."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import typer

from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(
        out: Path = typer.Option(None, "--out", help="output folder, new or empty (default demo-out/run-DATE-TIME)"),
        mode: list[str] = typer.Option([], "--mode", help="capture mode(s) to run (default: roof, frontal, in-between)"),
        resolution: str = typer.Option("640x360", "--resolution", help="rendered video size WIDTHxHEIGHT"),
        fps: float = typer.Option(4.0, "--fps", help="rendered video frame rate"),
        speedup: float = typer.Option(25.0, "--speedup", help="simulated seconds per real second in flight"),
        no_mavsdk: bool = typer.Option(False, "--no-mavsdk", help="fly by kinematic playback instead of MAVSDK"),
        exact_map: bool = typer.Option(False, "--exact-map",
                                       help="plan and ingest on the exact world's footprints instead of a rough "
                                            "map of them (every hint equal to the truth: not an honest test)"),
        json_out: bool = typer.Option(False, "--json", help="print the summary as JSON"),
        quick: bool = typer.Option(False, "--quick", help="fewer frames (640x360, 3 fps video, x40 "
                                                          "flight, roof_mask.work_px=320): what CI runs; replaces "
                                                          "--resolution/--fps/--speedup"),
    ) -> None:
        """Plan, fly (simulated vehicle via MAVSDK), render, ingest, analyse and report the demo site."""
        import os

        os.environ.setdefault("GLOG_minloglevel", "1")  # pycolmap's INFO lines would bury the demo's progress
        from simlogs.demo import MODES, DemoSettings, run_demo
        from simlogs.synthetic import parse_resolution

        w, h = parse_resolution(resolution)
        if out is None:
            import datetime as dt

            out = Path("demo-out") / dt.datetime.now().strftime("run-%Y%m%d-%H%M%S")
        common = {"fly_via_mavsdk": not no_mavsdk, "rough_map": not exact_map}
        settings = DemoSettings.quick(**common) if quick else DemoSettings(
            width_px=w, height_px=h, video_fps=fps, speedup=speedup, **common)
        t0 = time.perf_counter()
        summary = run_demo(out, tuple(mode) or MODES, settings,
                           progress=lambda msg: print(f"demo: {msg}", file=sys.stderr))
        summary["wall_s"] = round(time.perf_counter() - t0, 1)
        if json_out:
            print_json(summary)
            return
        _print_summary(summary)
        if summary.get("table") is not None:
            from simlogs.demo_table import format_table, table_heading

            print(f"\n{table_heading(summary)} ({summary['wall_s']:.0f} s in all):")
            print(format_table(summary["table"]))
        if summary.get("report"):
            print(f"\nreport: {summary['report']}")


def _print_summary(summary: dict) -> None:
    print(f"uvrsab demo: site {summary['site']}, pair {' / '.join(summary['buildings'])}")
    if summary.get("map"):
        print(f"  {summary['map']['description']}")
    for mode, e in summary["modes"].items():
        tc, flown, p = e["truth_check"], e.get("flown"), e["planned"]
        print(f"\n{mode}: {e['waypoints']} waypoints, {p['length_m']:.0f} m, GSD {p['gsd_cm_px']:.2f} cm/px, "
              f"min clearance {p['min_clearance_m']:.2f} m, {len(e['violations'])} violations")
        if flown:
            print(f"  flown via MAVSDK: {flown['items_reached']}/{flown['items_uploaded']} items reached "
                  f"in {flown['duration_s']:.1f} s wall; link log {flown['record']}")
        r = e["rendered"]
        print(f"  rendered {r['frames']} frames {r['resolution'][0]}x{r['resolution'][1]} at {r['fps']:g} fps; "
              f"ingested {e['ingested']['frames_kept']} frames ({e['ingested']['frames_rejected']} rejected)")
        print(f"  time sync: offset {tc['sync_offset_found_s']} s found, {tc['sync_offset_true_s']} s hidden "
              f"(error {tc['sync_error_s']} s, {tc['sync_method']})")
        print(f"  camera positions vs truth: RMS {tc['position_rms_horizontal_m']} m horizontal, "
              f"{tc['position_rms_vertical_m']} m vertical over {tc['poses_compared']} frames")
        for st, v in e["stages"].items():
            figs = ", ".join(f"{k} = {f['value']} {f['unit']}".rstrip() for k, f in v["figures"].items())
            print(f"  stage {st}: {v['status']}" + (f" ({v['error']})" if v.get("error") else "") +
                  (f": {figs}" if figs else ""))
        print(f"  report: {e['report']}")
    first = next(iter(summary["modes"].values()), None)
    if first and first.get("truth_gap_m") is not None:
        print(f"\ntruth: A/B gap {first['truth_gap_m']:.3f} m (from the exact world's geometry)")
    print(f"summary: {Path(summary['out']) / 'summary.json'}")
