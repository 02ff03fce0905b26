"""``uvrsab stages`` and ``uvrsab analyze``: list installed stages, run them on a dataset."""

from __future__ import annotations

import dataclasses
import shutil
import sys
import textwrap
from pathlib import Path
from typing import Optional

import typer

from ..dataset import FlightDataset
from ..errors import UserError
from ..settings_fields import number_text, setting_fields
from ..stages import ProgressEvent, check_stage_settings, discover_stages, parse_set_options, run_stages
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def stages(
        names: list[str] = typer.Argument(None, help="Show only these stages (default: all)."),
        json_out: bool = typer.Option(False, "--json", help="Print the stages as JSON."),
    ) -> None:
        """List the installed analysis stages (entry-point group uvrsab.stages) and their settings:
        unit, default, choices or bounds and help, wrapped to the terminal's width (COLUMNS)."""
        found, broken = discover_stages()
        unknown = [n for n in names or [] if n not in found]
        if unknown:
            raise UserError(f"unknown stage {', '.join(unknown)} (installed: {', '.join(found) or 'none'})")
        shown = {n: s for n, s in found.items() if not names or n in names}
        if json_out:
            print_json({"stages": [s.describe() for s in shown.values()], "broken": broken})
            return
        sys.stdout.write(stages_text(shown, shutil.get_terminal_size((100, 24)).columns))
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
        if not dataset.exists():
            raise UserError("not a flight dataset: the folder does not exist (make one with 'uvrsab ingest')",
                            dataset)
        if not dataset.is_dir():
            raise UserError("not a flight dataset: this is a file, not a folder (made by 'uvrsab ingest')", dataset)
        ds = FlightDataset(dataset)
        settings = parse_set_options(set_)
        installed = discover_stages()[0]
        check_stage_settings(installed, settings)  # a bad --set is the user's mistake: exit 2
        watch = _Watch()
        try:
            if json_out or not sys.stderr.isatty():
                results = run_stages(ds, stage or None, settings, force=force,
                                     on_event=watch.wrap(None if json_out else _plain_events))
            else:
                results = _run_with_progress_bar(ds, stage or None, settings, force, watch)
        except KeyboardInterrupt:
            print(f"uvrsab analyze: interrupted; {watch.kept_text(ds.root)}", file=sys.stderr)
            raise typer.Exit(130) from None
        ran = {k: v for k, v in results.get("stages", {}).items()}
        skipped = {} if stage else not_applicable(installed, ds.capture.get("mode"))
        if json_out:
            print_json({"dataset": str(dataset), "stages": ran, "not_applicable": skipped})
        else:
            _print_summary(ran, skipped)
        if any(v.get("status") == "failed" for v in ran.values()):
            raise typer.Exit(1)


def not_applicable(installed: dict, mode: str | None) -> dict[str, str]:
    """Stage name -> why it was not run: the installed stages whose modes leave out this
    dataset's capture mode (``run_stages`` leaves them out of a full run)."""
    if mode is None:
        return {}
    return {n: f"does not apply: {n} is for {', '.join(s.modes)} captures, this dataset is {mode}"
            for n, s in installed.items() if s.modes is not None and mode not in s.modes}


class _Watch:
    """Which stages finished (and were recorded in results.json) and which one is running, for
    the line printed when the user presses Ctrl-C."""

    FINISHED = {"done": "ok", "skipped": "up to date", "failed": "failed", "blocked": "blocked",
                "not-applicable": "not applicable"}

    def __init__(self):
        self.finished: dict[str, str] = {}
        self.running: str | None = None

    def wrap(self, inner):
        def on_event(ev: ProgressEvent) -> None:
            if ev.kind == "start":
                self.running = ev.stage
            elif ev.kind in self.FINISHED:
                self.finished[ev.stage] = self.FINISHED[ev.kind]
                if self.running == ev.stage:
                    self.running = None
            if inner is not None:
                inner(ev)
        return on_event

    def kept_text(self, root) -> str:
        kept = ", ".join(f"{n} ({s})" for n, s in self.finished.items())
        running = (f"{self.running} was running and is not recorded (run analyze again to redo it); "
                   if self.running else "")
        if not kept:
            return running + "no stage had finished: results.json is as it was"
        return running + f"kept in {root / 'results.json'}: {kept}"


def _value_text(value) -> str:
    """A default as ``--set`` takes it: yes/no, none, comma-separated lists, numbers as typed."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return ",".join(_value_text(v) for v in value) or "(empty)"
    return number_text(value) if isinstance(value, (int, float)) else str(value)


def _kind_text(f) -> str:
    kinds = {"float": "number", "int": "whole number", "bool": "yes/no", "choice": "one of", "str": "text"}
    if f.kind in ("list", "tuple"):
        items = {"float": "numbers", "int": "whole numbers"}.get(f.item, "names")
        text = f"{f.length} {items}" if f.length else f"{items}, comma-separated"
    else:
        text = "file path" if f.kind == "str" and f.name.endswith("_path") else kinds.get(f.kind, f.kind)
    return text + (" or none" if f.optional else "")


def stages_text(stages: dict, width: int = 100) -> str:
    """``uvrsab stages`` as text no wider than ``width`` (at least 40): per stage its description,
    modes, reads and writes, then per setting a line with its unit, default and choices or bounds
    and its help below it, every line wrapped (never cut)."""
    width = max(40, int(width))

    def wrap(text: str, indent: str, rest: str | None = None) -> list[str]:
        return textwrap.wrap(text, width, initial_indent=indent, subsequent_indent=rest or indent,
                             break_on_hyphens=False) or [indent.rstrip()]

    out: list[str] = []
    for s in stages.values():
        head = f"{s.name}: "
        out += wrap(s.description or "(no description)", head, " " * len(head))
        out += wrap(", ".join(s.modes) if s.modes else "all", "  modes: ", "         ")
        reads = ", ".join(s.reads) + (f"; optional: {', '.join(s.optional_reads)}" if s.optional_reads else "")
        out += wrap(reads or "nothing", "  reads: ", "         ")
        out += wrap(", ".join(s.writes) or "nothing", "  writes: ", "          ")
        fields = setting_fields(s.Settings)
        if not fields:
            out += ["  settings: none", ""]
            continue
        out += wrap(f"settings (--set {s.name}.NAME=VALUE):", "  ")
        for f in fields:
            default = "(required)" if f.default is dataclasses.MISSING else _value_text(f.default)
            symbol = 0 < len(f.unit) <= 4  # m, px, s, °, %, m/s, m²: after the value; fraction, sigma: in words
            unit = "" if not symbol or f.default is None else (f.unit if f.unit in ("°", "%") else f" {f.unit}")
            line = f"{f.name} = {default}{unit}"
            detail = [_kind_text(f)]
            if f.bounds_text:
                each = "each " if f.kind in ("list", "tuple") else ""
                detail[0] += f" {f.bounds_text}" if f.kind == "choice" else f", {each}{f.bounds_text}"
            if f.unit and not unit:
                detail.append(f.unit)
            out += wrap(f"{line}  [{'; '.join(detail)}]", "    ", "        ")
            out += wrap(f.help or "(no help)", "        ")
        out.append("")
    return "\n".join(out) + ("\n" if out else "no stages installed\n")


def _plain_events(ev: ProgressEvent) -> None:
    if ev.kind in ("start", "done", "skipped", "failed", "blocked", "not-applicable"):
        extra = f": {ev.message}" if ev.message else ""
        print(f"[{ev.index + 1}/{ev.total}] {ev.stage} {ev.kind}{extra}", file=sys.stderr)


def _run_with_progress_bar(ds, names, settings, force, watch: "_Watch | None" = None) -> dict:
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

        return run_stages(ds, names, settings, force=force, on_event=watch.wrap(on_event) if watch else on_event)


def _print_summary(entries: dict, not_applicable: dict[str, str] | None = None) -> None:
    """Each stage's status and figures (rounded by unit, with the provenance and source of any
    figure not measured), then the stages left out because they do not apply to this capture."""
    from .common import figure_text

    for name, e in entries.items():
        print(f"{name}: {e.get('status')}" + (f" ({e['error']})" if e.get("error") else ""))
        for fig, v in e.get("figures", {}).items():
            print(f"  {figure_text(fig, v)}")
    for name, why in (not_applicable or {}).items():
        if name not in entries:
            print(f"{name}: skipped ({why})")
