"""``uvrsab ingest``: video and flight log into a flight dataset."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def ingest(ctx: typer.Context) -> None:
        """Sample video frames, read the log, time-sync them and write a flight dataset."""
        not_built("ingest", "ingest is issue 4")
