"""``uvrsab sim``: the simulated vehicle, replay of recorded flights, synthetic flights."""

import typer

from .common import PASS_THROUGH, not_built

sim_app = typer.Typer(help="Simulated vehicle, replay of recorded flights, synthetic flights with ground truth.",
                      no_args_is_help=True)


@sim_app.command(context_settings=PASS_THROUGH)
def vehicle(ctx: typer.Context) -> None:
    """Run a simulated MAVLink multicopter that flies uploaded missions."""
    not_built("sim vehicle", "the simulated vehicle is issue 5")


@sim_app.command(context_settings=PASS_THROUGH)
def replay(ctx: typer.Context) -> None:
    """Play a recorded flight log back as a live MAVLink vehicle."""
    not_built("sim replay", "replay is issue 5")


@sim_app.command(context_settings=PASS_THROUGH)
def flight(ctx: typer.Context) -> None:
    """Plan, fly and render a synthetic flight with ground truth."""
    not_built("sim flight", "synthetic flights are issue 7")


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")
