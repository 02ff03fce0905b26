"""``uvrsab report``: HTML and JSON report of a dataset's results."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..dataset import FlightDataset
from ..report import write_report
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def report(
        dataset: Path = typer.Argument(..., help="Flight dataset folder with results.json."),
        out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default DATASET/report.html)."),
        json_out: bool = typer.Option(False, "--json", help="Print the report data as JSON."),
    ) -> None:
        """Write an HTML report (figures with units, inputs and pictures) and its JSON twin."""
        html_path, json_path, data = write_report(FlightDataset(dataset), out)
        if json_out:
            print_json({"html": str(html_path), "json": str(json_path), **data})
        else:
            print(f"report: {html_path} ({sum(len(s['figures']) for s in data['stages'])} figures "
                  f"from {len(data['stages'])} stages)")
