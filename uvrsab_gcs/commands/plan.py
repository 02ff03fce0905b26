"""``uvrsab plan``: capture-mission planning."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def plan(ctx: typer.Context) -> None:
        """Plan a roof, frontal or in-between capture mission for one or two buildings."""
        not_built("plan", "mission planning is issue 3")
