"""``uvrsab telemetry``: read and summarise a flight log."""

from __future__ import annotations

from pathlib import Path

import typer

from ..errors import UserError
from .common import print_json


def register(app: typer.Typer) -> None:
    @app.command()
    def telemetry(
        file: Path = typer.Argument(..., help="flight log: PX4 .ulg, ArduPilot .bin/.log, MAVLink .tlog, "
                                              "DJI .SRT, Airdata or plain CSV, or a folder of geotagged JPEGs"),
        json_out: bool = typer.Option(False, "--json", help="print one JSON object"),
        format: str = typer.Option(None, "--format", help="skip detection: ulog, dataflash, dataflash-text, "
                                                          "tlog, dji-srt, csv, photos"),
    ) -> None:
        """Read a flight log (format detected from the content) and print a summary.

        Plain CSV columns: t_s (or time(millisecond), datetime(utc)), lat/latitude, lon/longitude,
        alt_amsl_m, alt_rel_m, roll_deg, pitch_deg, yaw_deg, gimbal_pitch_deg, gimbal_yaw_deg,
        and image (a photo's file name).
        """
        from ..telemetry import no_position_message, read_telemetry

        table = read_telemetry(file, format=format)
        if not table.has_position:
            raise UserError(no_position_message(table), file)
        s = table.summary()
        if json_out:
            print_json(s)
            return
        typer.echo(f"{file}: {s['format']}, {s['samples']} samples over {s['duration_s']:.1f} s"
                   + (f", UTC start {s['utc_start']}" if s["utc_start"] else ""))
        for key in ("first", "last"):
            p = s[key]
            if p:
                alt = "?" if p["alt_rel_m"] is None else f"{p['alt_rel_m']:.1f} m"
                typer.echo(f"  {key:5s} lat {p['lat']:.7f} lon {p['lon']:.7f} alt above home {alt}")
        typer.echo(f"  attitude: {'yes' if s['has_attitude'] else 'no'}, gimbal: {'yes' if s['has_gimbal'] else 'no'}")
        typer.echo(f"  columns: {', '.join(s['columns'])}")
        for w in s["warnings"]:
            typer.echo(f"  warning: {w}")
