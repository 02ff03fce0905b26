"""Helpers shared by the CLI commands."""

from __future__ import annotations

import sys

import typer

from ..dataset import dumps
from ..errors import UserError

# lets a command that is not built yet take any arguments and still say so plainly
PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True}


def not_built(command: str, what: str) -> None:
    """Say in one line that ``command`` is not built yet and exit 2; never pretend."""
    print(f"uvrsab {command}: not built yet ({what})", file=sys.stderr)
    raise typer.Exit(2)


def print_json(obj) -> None:
    """One JSON object on stdout (numpy values allowed)."""
    sys.stdout.write(dumps(obj) + "\n")


def parse_lat_lon_alt(text: str, option: str) -> tuple[float, float, float]:
    try:
        parts = [float(x) for x in text.split(",")]
    except ValueError:
        raise UserError(f"{option} takes LAT,LON[,ALT] in degrees and metres, got {text!r}") from None
    if len(parts) not in (2, 3):
        raise UserError(f"{option} takes LAT,LON[,ALT], got {text!r}")
    lat, lon = parts[0], parts[1]
    if abs(lat) > 90 or abs(lon) > 180:
        raise UserError(f"{option}: ({lat}, {lon}) is out of range (latitude first)")
    return lat, lon, parts[2] if len(parts) == 3 else 0.0

