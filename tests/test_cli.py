"""The CLI's shape: every command listed, --help everywhere, exit codes."""

import subprocess
import sys

import pytest

from uvrsab_gcs.cli import main

COMMANDS = ["tui", "demo", "plan", "fly", "sim", "telemetry", "ingest", "analyze", "report", "stages",
            "roof-mask", "nse-mask", "stitch"]


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in COMMANDS:
        assert f"  {cmd} " in out or f"  {cmd}\n" in out, cmd


@pytest.mark.parametrize("cmd", COMMANDS)
def test_every_command_has_help(cmd, capsys):
    assert main([cmd, "--help"]) == 0
    assert "Usage:" in capsys.readouterr().out


def test_user_mistake_exits_2_with_one_line(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing" in err[0] and "not a flight dataset" in err[0]


def test_console_script_runs():
    exe = [sys.executable, "-m", "uvrsab_gcs.cli", "--help"]
    proc = subprocess.run(exe, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "analyze" in proc.stdout
