"""Helpers for the tests that drive the TUI with Pilot."""

from __future__ import annotations

import time


async def wait_for(pilot, condition, timeout_s: float, what: str):
    """Let the app run until ``condition()`` holds; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        await pilot.pause(0.1)
        if condition():
            return
    raise AssertionError(f"timed out waiting for {what}")


def text(screen, selector: str) -> str:
    """What a widget shows, as plain text."""
    return str(screen.query_one(selector).render())
