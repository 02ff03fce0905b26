"""``uvrsab tui --sim`` in a real terminal (tmux, 80x24): it starts without errors on the Plan
screen with the three mode tabs and the demo pair planned, and quits cleanly with ctrl+q."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]


def _capture(session: str) -> str:
    return subprocess.run(["tmux", "capture-pane", "-p", "-t", session], capture_output=True, text=True).stdout


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install -y tmux)")
def test_tui_sim_starts_at_80x24_in_tmux(tmp_path):
    session = f"uvrsab-tui-{uuid.uuid4().hex[:8]}"
    uvrsab = Path(sys.executable).with_name("uvrsab")
    status = tmp_path / "status.txt"
    cmd = (f"cd {tmp_path} && UVRSAB_CONFIG_DIR={tmp_path / 'config'} {uvrsab} tui --sim; "
           f"echo $? > {status}; sleep 30")
    env = dict(os.environ, TERM="xterm-256color")
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "80", "-y", "24", cmd], check=True, env=env)
    try:
        screen = ""
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            time.sleep(0.5)
            screen = _capture(session)
            if "feasible" in screen or "upload blocked" in screen or "Traceback" in screen:
                break
        lines = screen.splitlines()
        assert "Traceback" not in screen and "Error" not in screen, screen
        assert "Roof" in lines[1] and "Frontal" in lines[1] and "In-between" in lines[1], screen
        assert "Roof over A+B" in screen, screen  # the demo pair is selected and planned
        assert "no simulated vehicle" not in screen, screen
        assert len(lines) <= 24 and max(len(line) for line in lines) <= 80
        subprocess.run(["tmux", "send-keys", "-t", session, "C-q"], check=True)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not status.exists():
            time.sleep(0.2)
        assert status.exists() and status.read_text().strip() == "0", _capture(session)
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
