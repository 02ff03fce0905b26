"""``uvrsab fly``: upload and fly a mission through MAVSDK."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def fly(ctx: typer.Context) -> None:
        """Upload, verify and fly a planned mission; record the flight as a .tlog."""
        not_built("fly", "the MAVSDK link is issue 5")
