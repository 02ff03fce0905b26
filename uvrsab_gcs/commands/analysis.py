"""``uvrsab stages`` and ``uvrsab analyze``: list installed stages, run them on a dataset."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from ..dataset import FlightDataset
from ..stages import ProgressEvent, check_stage_settings, discover_stages, parse_set_options, run_stages
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def stages(json_out: bool = typer.Option(False, "--json", help="Print the stages as JSON.")) -> None:
        """List the installed analysis stages (entry-point group uvrsab.stages)."""
        found, broken = discover_stages()
        if json_out:
            print_json({"stages": [s.describe() for s in found.values()], "broken": broken})
            return
        from rich.console import Console
        from rich.table import Table

        table = Table(title="installed analysis stages")
        for col in ("name", "reads", "writes", "modes", "description"):
            table.add_column(col)
        for s in found.values():
            table.add_row(s.name, ", ".join(s.reads), ", ".join(s.writes),
                          ", ".join(s.modes) if s.modes else "all", s.description)
        Console().print(table)
        for name, why in broken.items():
            print(f"broken plugin {name}: {why}", file=sys.stderr)

    @app.command()
    def analyze(
        dataset: Path = typer.Argument(..., help="Flight dataset folder (made by 'uvrsab ingest')."),
        stage: list[str] = typer.Option([], "--stage", "-s", help="Run this stage (and what it needs); repeatable. Default: all."),
        set_: list[str] = typer.Option([], "--set", help="A stage setting, STAGE.SETTING=VALUE; repeatable."),
        force: bool = typer.Option(False, "--force", help="Re-run stages even when up to date."),
        json_out: bool = typer.Option(False, "--json", help="Print results.json's stage entries as JSON."),
    ) -> None:
        """Run analysis stages on a flight dataset, writing DATASET/results.json."""
        ds = FlightDataset(dataset)
        settings = parse_set_options(set_)
        check_stage_settings(discover_stages()[0], settings)  # a bad --set is the user's mistake: exit 2
        if json_out or not sys.stderr.isatty():
            results = run_stages(ds, stage or None, settings, force=force,
                                 on_event=None if json_out else _plain_events)
        else:
            results = _run_with_progress_bar(ds, stage or None, settings, force)
        ran = {k: v for k, v in results.get("stages", {}).items()}
        if json_out:
            print_json({"dataset": str(dataset), "stages": ran})
        else:
            _print_summary(ran)
        if any(v.get("status") == "failed" for v in ran.values()):
            raise typer.Exit(1)


def _plain_events(ev: ProgressEvent) -> None:
    if ev.kind in ("start", "done", "skipped", "failed", "blocked", "not-applicable"):
        extra = f": {ev.message}" if ev.message else ""
        print(f"[{ev.index + 1}/{ev.total}] {ev.stage} {ev.kind}{extra}", file=sys.stderr)


def _run_with_progress_bar(ds, names, settings, force) -> dict:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[note]}"),
                  TimeElapsedColumn(), transient=False) as bar:
        tasks: dict[str, int] = {}

        def on_event(ev: ProgressEvent) -> None:
            if ev.kind == "plan":
                tasks[ev.stage] = bar.add_task(ev.stage, total=1.0, note="waiting")
                return
            t = tasks[ev.stage]
            if ev.kind == "progress":
                bar.update(t, completed=ev.fraction, note=ev.message)
            elif ev.kind == "start":
                bar.update(t, note="running")
            else:
                bar.update(t, completed=1.0, note=ev.kind + (f": {ev.message}" if ev.message else ""))

        return run_stages(ds, names, settings, force=force, on_event=on_event)


def _print_summary(entries: dict) -> None:
    for name, e in entries.items():
        print(f"{name}: {e.get('status')}" + (f" ({e['error']})" if e.get("error") else ""))
        for fig, v in e.get("figures", {}).items():
            print(f"  {fig} = {v['value']} {v['unit']}")
