"""What the ground station remembers between runs (the connection URL, the last site).

Kept in ``$UVRSAB_CONFIG_DIR/tui.json`` (default ``~/.config/uvrsab/tui.json``); a missing or
unreadable file is the same as an empty one, so a broken config never stops the TUI.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..dataset import atomic_write_json

DEFAULT_URL = "udpin://0.0.0.0:14540"


def config_path() -> Path:
    base = os.environ.get("UVRSAB_CONFIG_DIR") or os.path.join(
        os.environ.get("XDG_CONFIG_HOME") or os.path.expanduser("~/.config"), "uvrsab")
    return Path(base) / "tui.json"


def load_config() -> dict:
    """The remembered settings (an empty dict when there are none)."""
    try:
        data = json.loads(config_path().read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def remember(**values) -> None:
    """Store ``values`` on top of what is remembered; failures to write are ignored."""
    data = load_config()
    data.update(values)
    try:
        atomic_write_json(config_path(), data)
    except OSError:
        pass
