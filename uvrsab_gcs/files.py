"""Reading a user's JSON file (a camera, a mission, a QGC plan, a noise profile ...) with an error
that names the file: the one reader under the camera, the flight dataset, missions and simlogs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .errors import UserError


def read_json_file(path: str | Path, what: str) -> Any:
    """The JSON in ``path``; a ``UserError`` naming ``what`` (e.g. "mission file") and the file
    when it is missing or not valid JSON."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} not found", path)
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{what} is not valid JSON ({exc})", path) from None
