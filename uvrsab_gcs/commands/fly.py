"""``uvrsab fly``: upload and fly a mission through MAVSDK."""

from __future__ import annotations

import asyncio
import signal
import sys

import typer

from ..errors import UserError


def register(app: typer.Typer) -> None:
    @app.command()
    def fly(
        mission_path: str = typer.Argument(..., metavar="MISSION.json", help="a mission written by uvrsab plan --out"),
        connect: str = typer.Option("udpin://0.0.0.0:14540", "--connect",
                                    help="MAVSDK connection URL (udpin://, udpout://, tcpin://, tcpout://, serial://)"),
        record: str = typer.Option(None, "--record", help="record every MAVLink message to this .tlog"),
        json_out: bool = typer.Option(False, "--json", help="print the result as one JSON object"),
        timeout_s: float = typer.Option(3600.0, "--timeout-s", help="give up if the mission takes longer"),
        connect_timeout_s: float = typer.Option(20.0, "--connect-timeout-s", help="wait this long for an autopilot"),
        transfer_timeout_s: float = typer.Option(None, "--transfer-timeout-s",
                                                 help="MAVSDK's per-step timeout (default 0.5 s; lower on fast links)"),
        force: bool = typer.Option(False, "--force", help="fly even when the feasibility check finds violations "
                                   "or the vehicle is far from the mission"),
        max_start_distance_m: float = typer.Option(None, "--max-start-distance-m", show_default=False,
                                                   help="refuse when the vehicle or its home is farther than this "
                                                        "from the first waypoint [default: 300]"),
        on_interrupt: str = typer.Option("hold", "--on-interrupt",
                                         help="what Ctrl-C tells a flying vehicle: hold, rtl or continue"),
    ) -> None:
        """Upload, verify and fly a planned mission; record the flight as a .tlog."""
        from missions.model import load_mission

        from ..link import MAX_START_DISTANCE_M, ON_INTERRUPT, FlightInterrupted, check_url, fly_mission
        from .common import print_json

        if on_interrupt not in ON_INTERRUPT:
            raise UserError(f"--on-interrupt must be one of {', '.join(ON_INTERRUPT)}, not {on_interrupt!r}")
        max_start_distance_m = MAX_START_DISTANCE_M if max_start_distance_m is None else max_start_distance_m
        if not max_start_distance_m > 0:
            raise UserError(f"--max-start-distance-m must be positive, got {max_start_distance_m:g}")
        mission = load_mission(mission_path)
        check_url(connect)
        bar = _ProgressBar(enabled=not json_out and sys.stderr.isatty())
        flight = fly_mission(connect, mission, record=record, progress=bar.update, timeout_s=timeout_s,
                             connect_timeout_s=connect_timeout_s, transfer_timeout_s=transfer_timeout_s,
                             check_feasibility=not force, check_location=not force,
                             max_start_distance_m=max_start_distance_m, on_interrupt=on_interrupt)
        try:
            result = asyncio.run(_interruptible(flight))
        except (FlightInterrupted, asyncio.CancelledError) as exc:
            bar.close()
            told = str(exc) if isinstance(exc, FlightInterrupted) else "interrupted twice: the vehicle may not have " \
                "been told anything; check it now"
            print(f"uvrsab: {told}", file=sys.stderr)
            raise typer.Exit(130) from None
        finally:
            bar.close()
        if json_out:
            print_json(result)
        else:
            rec = f", recorded to {result['record']}" if result["record"] else ""
            print(f"flew {result['items_reached']} of {result['items_uploaded']} items in "
                  f"{result['duration_s']:.1f} s{rec}")


async def _interruptible(flight):
    """Run ``flight`` with Ctrl-C (SIGINT) cancelling it, so that ``fly_mission`` can tell the
    vehicle what to do and close the recording before the command exits."""
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    loop.add_signal_handler(signal.SIGINT, task.cancel)
    try:
        return await flight
    finally:
        loop.remove_signal_handler(signal.SIGINT)


class _ProgressBar:
    """A rich progress bar on stderr for the upload and the flight (nothing when not a terminal)."""

    def __init__(self, enabled: bool):
        self.progress = None
        self.tasks = {}
        if enabled:
            from rich.console import Console
            from rich.progress import Progress

            self.progress = Progress(console=Console(stderr=True), transient=False)
            self.progress.start()

    def update(self, phase: str, fraction: float) -> None:
        if self.progress is None:
            return
        if phase not in self.tasks:
            self.tasks[phase] = self.progress.add_task({"upload": "upload", "fly": "mission"}.get(phase, phase),
                                                       total=1.0)
        self.progress.update(self.tasks[phase], completed=fraction)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None
