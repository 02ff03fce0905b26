"""``uvrsab report``: the inspection report over one or several flight datasets of a site."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from ..dataset import FlightDataset
from ..report import write_report
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def report(
        datasets: list[Path] = typer.Argument(..., help="Flight dataset folder(s) with results.json; several "
                                                        "flights of one site make one report."),
        out: Optional[Path] = typer.Option(None, "--out", help="HTML file to write (default DATASET/report.html; "
                                                               "several datasets: the folder they share)."),
        json_out: bool = typer.Option(False, "--json", help="Print the report data as JSON."),
    ) -> None:
        """Write the inspection report: HTML (pictures embedded), its JSON twin and a CSV of the parameters."""
        t0 = time.perf_counter()
        html_path, json_path, data = write_report([FlightDataset(d) for d in datasets], out)
        if json_out:
            print_json({"html": str(html_path), "json": str(json_path), **data})
            return
        n_raised = sum(1 for s in data["screening"] if s["flag"])
        print(f"report: {html_path} ({len(data['parameters'])} parameters from {len(data['datasets'])} dataset(s), "
              f"{len(data['screening'])} screening indicators, {n_raised} raised; "
              f"{html_path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s)")
        print(f"        {json_path} and {html_path.with_suffix('.csv')}")
        if data.get("simulated"):
            print("        simulated input (" + ", ".join(x["dataset"] for x in data["simulated"])
                  + "): the report says so in a banner at the top")
        guessed = [n for n, h in (data.get("heights") or {}).items() if h.get("estimated")]
        if guessed:
            print(f"        height of {', '.join(guessed)} estimated from OSM building:levels (marked in the report)")
