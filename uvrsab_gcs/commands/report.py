"""``uvrsab report``: HTML and JSON report of a dataset's results."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def report(ctx: typer.Context) -> None:
        """Write an HTML report (figures with units, inputs and pictures) for a dataset."""
        not_built("report", "the report comes with the analysis stages")
