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



# decimals a figure is printed with, by unit (at least two significant digits for a small value)
UNIT_DECIMALS = {"m": 3, "m2": 1, "m²": 1, "%": 1, "px": 1, "deg": 1, "°": 1, "s": 2, "m/s": 2, "cm/px": 2,
                 "min": 1, "frames": 0, "points": 0, "objects": 0, "models": 0}
SIGNIFICANT_DIGITS = 3  # a unit not listed above (m/px, ratio, none): three significant digits


def number_for_unit(value: float, unit: str = "") -> str:
    """A number rounded to what its unit means: ``0.84`` for 0.8366934246327118 %, ``2.991`` for a
    gap in metres, ``309.0`` for an area in m2, ``0.00515`` for m/px."""
    import math

    v = float(value)
    if not math.isfinite(v):
        return "none"
    if v == 0:
        return "0"
    magnitude = math.floor(math.log10(abs(v)))
    if unit in UNIT_DECIMALS:
        decimals = max(UNIT_DECIMALS[unit], 1 - magnitude) if abs(v) < 1 else UNIT_DECIMALS[unit]
    else:
        decimals = max(0, SIGNIFICANT_DIGITS - 1 - magnitude)
    return f"{v:.{decimals}f}"


def value_text(value, unit: str = "") -> str:
    """A figure's value with its unit as the CLI prints it: rounded by unit, yes/no for a flag,
    lists joined, ``none`` for a missing value."""
    if value is None:
        text = "none"
    elif isinstance(value, bool):
        return "yes" if value else "no"
    elif isinstance(value, float):
        text = number_for_unit(value, unit)
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, (list, tuple)):
        return ", ".join(value_text(v, unit) for v in value)
    elif isinstance(value, dict):
        return "; ".join(f"{k}: {value_text(v)}" for k, v in value.items())
    else:
        text = str(value)
    return f"{text} {unit}" if unit and text != "none" else text


def figure_text(name: str, fig: dict) -> str:
    """One figure as ``name = value unit``, with its provenance and source when it is not
    ``measured`` (``[map: site file height_m]``)."""
    line = f"{name} = {value_text(fig.get('value'), fig.get('unit') or '')}"
    prov = fig.get("provenance") or "measured"
    if prov != "measured":
        source = fig.get("source") or ""
        line += f"  [{prov}{': ' + source if source else ''}]"
    return line
