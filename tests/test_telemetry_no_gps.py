"""A DJI subtitle file that records no GPS is named as such (issue 26): not "not a readable
dji-srt file", not "no position" without a reason."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from uvrsab_gcs.cli import main
from uvrsab_gcs.telemetry import detect_format

DJI = Path(__file__).resolve().parents[2] / "shared" / "data" / "telemetry" / "dji"

# a DJI Mini 3 style subtitle of a video recorded without GPS: camera fields, no position
NO_GPS_SRT = """1
00:00:00,000 --> 00:00:00,033
<font size="28">FrameCnt: 1, DiffTime: 33ms
2023-05-01 10:00:00.123
[iso: 100] [shutter: 1/500.0] [fnum: 1.7] [ev: 0] [color_md: default] [focal_len: 24.00] [dzoom_ratio: 1.00]</font>

2
00:00:00,033 --> 00:00:00,066
<font size="28">FrameCnt: 2, DiffTime: 33ms
2023-05-01 10:00:00.156
[iso: 100] [shutter: 1/500.0] [fnum: 1.7] [ev: 0] [color_md: default] [focal_len: 24.00] [dzoom_ratio: 1.00]</font>
"""


def _error_line(capsys, path: Path) -> str:
    assert main(["telemetry", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_a_subtitle_without_gps_says_no_gps(tmp_path, capsys):
    srt = tmp_path / "DJI_0001.SRT"
    srt.write_text(NO_GPS_SRT)
    assert detect_format(srt) == "dji-srt"
    line = _error_line(capsys, srt)
    assert str(srt) in line and "records no GPS" in line and "not a readable" not in line


def _real(name: str) -> Path:
    path = DJI / name
    if not path.exists():
        pytest.skip(f"real sample {path} is absent (../shared/data not mounted)")
    return path


def test_a_real_subtitle_stripped_of_its_positions_says_no_gps(tmp_path, capsys):
    text = _real("broken_incomplete2.SRT").read_text(encoding="utf-8-sig")
    stripped = re.sub(r"\[\s*(latitude|longtitude|longitude)\s*:[^\]]*\]\s*", "", text)
    assert stripped != text
    srt = tmp_path / "stripped.SRT"
    srt.write_text(stripped)
    line = _error_line(capsys, srt)
    assert str(srt) in line and "records no GPS" in line


def test_a_real_subtitle_without_a_fix_says_no_gps(tmp_path, capsys):
    """DJI writes 0.0 for both coordinates before a GPS fix."""
    text = _real("broken_incomplete2.SRT").read_text(encoding="utf-8-sig")
    zero = re.sub(r"(\[\s*(?:latitude|longtitude)\s*:)\s*[-0-9.]+", r"\1 0.000000", text)
    srt = tmp_path / "nofix.SRT"
    srt.write_text(zero)
    line = _error_line(capsys, srt)
    assert str(srt) in line and "records no GPS" in line and "no GPS fix" in line


def test_the_real_broken_subtitles_still_read_or_say_why(capsys):
    assert "the file is empty" in _error_line(capsys, _real("broken_empty.SRT"))
    for name in ("broken_incomplete.SRT", "broken_incomplete2.SRT"):
        assert main(["telemetry", str(_real(name))]) == 0
        assert "dji-srt" in capsys.readouterr().out
