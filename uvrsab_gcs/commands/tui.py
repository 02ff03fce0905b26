"""``uvrsab tui``: the Textual ground station."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def tui(ctx: typer.Context) -> None:
        """Open the Textual ground station (--sim: with the built-in simulated vehicle and demo site)."""
        not_built("tui", "the Textual ground station is issue 6")
