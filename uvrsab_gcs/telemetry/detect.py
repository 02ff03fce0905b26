"""Which telemetry format a file holds, from its content (the file name is only a tie-breaker)."""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError

FORMATS = ("ulog", "dataflash", "dataflash-text", "tlog", "dji-srt", "csv", "photos")
ULOG_MAGIC = b"ULog\x01\x12\x35"


def _is_tlog(head: bytes) -> bool:
    """A tlog is records of an 8-byte big-endian microsecond stamp followed by a MAVLink frame."""
    if len(head) < 8 + 8:
        return False
    import struct

    pos = 0
    frames = 0
    while pos + 8 + 3 < len(head) and frames < 4:
        (stamp,) = struct.unpack(">Q", head[pos:pos + 8])
        magic = head[pos + 8]
        if not (1e15 < stamp < 1e17) or magic not in (0xFE, 0xFD):
            return False
        length = head[pos + 9]
        pos += 8 + (length + 8 if magic == 0xFE else length + 12 + (13 if head[pos + 10] & 1 else 0))
        frames += 1
    return frames >= 1


def detect_format(path: str | Path) -> str:
    """One of ``FORMATS`` for ``path``; raises ``UserError`` when the content is not recognised."""
    path = Path(path)
    if not path.exists():
        raise UserError("telemetry file not found", path)
    if path.is_dir():
        from .photos import JPEG_SUFFIXES

        if any(p.suffix.lower() in JPEG_SUFFIXES for p in path.iterdir()):
            return "photos"
        raise UserError("folder holds no JPEG photos", path)
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head.strip():
        raise UserError("the file is empty", path)
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head[:3] == b"\xa3\x95\x80":
        return "dataflash"
    if head.startswith(b"\xff\xd8\xff"):
        return "photos"
    if _is_tlog(head):
        return "tlog"
    text = head.decode("utf-8-sig", errors="replace")
    if text.lstrip().startswith("FMT,"):
        return "dataflash-text"
    from .csvlog import looks_like_csv
    from .srt import looks_like_dji_subtitle, looks_like_srt

    if looks_like_srt(text) or looks_like_dji_subtitle(text):
        return "dji-srt"  # a subtitle without GPS: its reader says so
    if looks_like_csv(text):
        return "csv"
    suffix = path.suffix.lower()
    by_name = {".ulg": "ulog", ".bin": "dataflash", ".tlog": "tlog", ".srt": "dji-srt", ".csv": "csv"}
    if suffix in by_name:
        raise UserError(f"the content is not a readable {by_name[suffix]} file (unrecognised data)", path)
    raise UserError("unrecognised telemetry format (expected PX4 ULog, ArduPilot .bin/.log, MAVLink .tlog, "
                    "DJI .SRT, CSV or a folder of photos)", path)
