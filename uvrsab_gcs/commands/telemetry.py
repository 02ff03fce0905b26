"""``uvrsab telemetry``: read and summarise a flight log."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def telemetry(ctx: typer.Context) -> None:
        """Read a flight log (ULog, .bin, .tlog, SRT, CSV) and print a summary."""
        not_built("telemetry", "telemetry readers are issue 4")
