"""``uvrsab demo``: the end-to-end job on the built-in demo site."""

import typer

from .common import PASS_THROUGH, not_built


def register(app: typer.Typer) -> None:
    @app.command(context_settings=PASS_THROUGH)
    def demo(ctx: typer.Context) -> None:
        """Plan, fly (simulated), ingest and analyse the built-in demo site end to end."""
        not_built("demo", "needs the planner, simulated flight and ingest")
