"""Telemetry readers: every flight-log format into one ``TelemetryTable``.

``read_telemetry(path)`` detects the format from the content (``detect_format``) and calls the
reader: PX4 ULog (``ulog``), ArduPilot DataFlash (``dataflash``), MAVLink tlog (``tlog``), DJI
subtitles (``srt``), CSV (``csvlog``) and photo EXIF/XMP (``photos``). Bad files give a
``UserError`` or a partial table with ``warnings``, never another exception.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError
from .detect import FORMATS, detect_format
from .table import COLUMNS, TelemetryTable


def read_telemetry(path: str | Path, format: str | None = None) -> TelemetryTable:
    """Read any supported flight log (format from the content unless ``format`` is given)."""
    path = Path(path)
    fmt = format or detect_format(path)
    if fmt == "ulog":
        from .ulog import read_ulog as reader
    elif fmt == "dataflash":
        from .dataflash import read_dataflash as reader
    elif fmt == "dataflash-text":
        from .dataflash import read_dataflash

        def reader(p):
            return read_dataflash(p, text=True)
    elif fmt == "tlog":
        from .tlog import read_tlog as reader
    elif fmt == "dji-srt":
        from .srt import read_srt as reader
    elif fmt in ("csv", "airdata-csv"):
        from .csvlog import read_csv as reader
    elif fmt == "photos":
        from .photos import read_photos as reader
    else:
        raise UserError(f"unknown telemetry format {fmt!r} (formats: {', '.join(FORMATS)})", path)
    try:
        return reader(path)
    except (UserError, MemoryError, KeyboardInterrupt):
        raise
    except (OSError, ValueError, IndexError, KeyError, TypeError, OverflowError, AttributeError,
            UnicodeError, ZeroDivisionError, EOFError) as exc:
        # damaged content that slipped past a reader's own checks: a clear message, not a traceback
        raise UserError(f"damaged {fmt} data ({type(exc).__name__}: {exc})", path) from None


def no_position_message(table: TelemetryTable) -> str:
    """Why a table read without error cannot place anything: the words for the user's error."""
    if table.format == "photos":
        return "no photo has a GPS position (EXIF GPS or DJI XMP)"
    why = "; ".join(table.warnings)
    if table.format == "dji-srt":
        return (f"the DJI subtitle file records no GPS ({why or 'no record has a position'}): it cannot place the "
                "frames; give a flight log with positions as --log (and this file as --srt for its clock)")
    return f"the log has no position ({why})" if why else "the log has no position"


__all__ = ["COLUMNS", "FORMATS", "TelemetryTable", "detect_format", "no_position_message", "read_telemetry"]
