"""The ``uvrsab`` command line: a thin face over the library (the TUI is the other one).

Each command lives in ``uvrsab_gcs/commands/<area>.py`` and registers itself on ``app``.
Exit codes: 0 ok, 2 a user mistake (one line naming the file and the problem), 1 an internal
failure (set ``UVRSAB_DEBUG=1`` for the traceback).
"""

from __future__ import annotations

import os
import sys
import traceback

import typer

from .errors import UserError

app = typer.Typer(
    name="uvrsab",
    help="UAV-based visual remote sensing for building inspection: plan capture flights, fly them "
         "through MAVSDK, ingest video and flight logs, and compute gaps, roof area and NSE occupancy.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _register_commands() -> None:
    from .commands import analysis, batch, calibrate, demo, fly, ingest, masks, plan, report, sim, site, telemetry, tui

    for module in (tui, demo, plan, fly, sim, telemetry, ingest, calibrate, analysis, report, masks, batch, site):
        module.register(app)


_register_commands()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status.

    Usage errors (bad option, missing argument) are the CLI library's own: message and exit 2.
    """
    try:
        app(args=argv, prog_name="uvrsab")
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except UserError as exc:
        print(f"uvrsab: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uvrsab: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # internal failure
        if os.environ.get("UVRSAB_DEBUG"):
            traceback.print_exc()
        print(f"uvrsab: internal error: {type(exc).__name__}: {exc} (UVRSAB_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
