"""The one exception type for user mistakes.

A ``UserError`` is something the user can fix (a missing file, a bad site, an impossible plan).
The CLI prints its message on one line and exits with status 2; anything else is an internal
failure (status 1).
"""

from __future__ import annotations

from pathlib import Path


class UserError(Exception):
    """A mistake in the user's input: the message names the file (if any) and the problem."""

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)
