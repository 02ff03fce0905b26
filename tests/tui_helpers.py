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


async def connect_and_upload(pilot, app, plan_s: float = 20, health_s: float = 30):
    """Once the mission is planned (within ``plan_s``): to the Fly screen (F4), connect, wait
    ``health_s`` for health, press u; the Fly screen."""
    await wait_for(pilot, lambda: app.session.mission is not None, plan_s, "the plan")
    await pilot.press("f4")
    await pilot.pause()
    fly = app.screen
    await pilot.press("c")
    await wait_for(pilot, lambda: "ready to fly" in text(fly, "#fly-status"), health_s, "health")
    await pilot.press("u")
    return fly


def focus_field(screen, name: str):
    """The Plan screen's input for setting ``name``, focused."""
    inp = screen.field_input(name)
    inp.focus()
    return inp


async def load_site_file(pilot, path):
    """Load the site file ``path`` on the Site screen; ``(its status line, what the line shows)``."""
    pilot.app.screen.load(path)
    await pilot.pause()
    status = pilot.app.screen.query_one("#site-status")
    return status, str(status.render())
