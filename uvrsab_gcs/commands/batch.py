"""``uvrsab batch``: a survey of flights on a Dask cluster, one table and one map layer."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def batch(
        survey: Path = typer.Argument(..., help="CSV or JSON list of flights (columns name, video, log, photos, "
                                                "telemetry, srt, mission, mode, site, buildings, camera, fps; "
                                                "paths relative to the file; buildings as A;B), or a folder "
                                                "of flight datasets"),
        out: Path = typer.Option(..., "--out", help="output folder: flights/, survey.csv, survey.geojson"),
        scheduler: str = typer.Option("local", "--scheduler", help="'local' (a LocalCluster of worker processes "
                                                                   "on loopback) or tcp://HOST:8786"),
        workers: int = typer.Option(2, "--workers", help="worker processes of the local cluster"),
        stage: list[str] = typer.Option([], "--stage", "-s", help="run this stage (and what it needs); "
                                                                  "repeatable; default: all"),
        set_: list[str] = typer.Option([], "--set", help="a stage setting, STAGE.SETTING=VALUE; repeatable"),
        threads: int = typer.Option(None, "--threads", help="threads for each flight's stages (default: the "
                                                            "cores shared among the local workers)"),
        json_out: bool = typer.Option(False, "--json", help="print the flights' records as JSON"),
    ) -> None:
        """Ingest and analyse every flight of a survey, one Dask task each; resumable."""
        from ..batch import run_batch
        from ..stages import parse_set_options

        settings = parse_set_options(set_)
        show = _plain_line if json_out or not sys.stderr.isatty() else None
        if show is None:
            summary = _with_progress_bar(survey, out, scheduler, workers, stage or None, settings, threads)
        else:
            summary = run_batch(survey, out, scheduler, workers, stage or None, settings, threads, on_flight=show)
        if json_out:
            print_json({"flights": summary.flights, "counts": summary.counts, "wall_s": summary.wall_s,
                        "outputs": summary.outputs})
        for rec in summary.flights:
            if rec["status"] == "failed":
                print(f"failed: {rec['name']} ({rec.get('origin')}): {rec.get('error')}", file=sys.stderr)
        print(summary.line, file=sys.stderr if json_out else sys.stdout)
        if summary.counts["failed"]:
            raise typer.Exit(1)


def _plain_line(rec: dict, n: int, total: int) -> None:
    why = f": {rec['error']}" if rec.get("error") else ""
    print(f"[{n}/{total}] {rec['name']} {rec['status']}{why}", file=sys.stderr)


def _with_progress_bar(survey, out, scheduler, workers, stages, settings, threads):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..batch import run_batch

    with Progress(TextColumn("flights"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[note]}"),
                  TimeElapsedColumn(), transient=False) as bar:
        task = bar.add_task("flights", total=None, note="starting the cluster")

        def on_flight(rec: dict, n: int, total: int) -> None:
            bar.update(task, total=total, completed=n, note=f"{rec['name']} {rec['status']}")

        return run_batch(survey, out, scheduler, workers, stages, settings, threads, on_flight=on_flight)
