"""The Textual ground station (``uvrsab tui``): Site, Plan and Fly screens over the library."""

from __future__ import annotations

from pathlib import Path


def build_app(site_path: str | Path | None = None, demo: bool = False, start_screen: str | None = None,
              url: str | None = None, sim_url: str | None = None, sim_process=None,
              tlog_dir: str | Path = "flights", camera: str | None = None, notice: str | None = None):
    """The ground-station app, with a site opened (a file, or the demo site) when given.

    Raises ``UserError`` when the site file cannot be read, before any screen opens.
    """
    from .app import GroundStationApp
    from .session import Session, default_selection, demo_site, open_site

    session = Session(url=url, sim_url=sim_url)
    if camera:
        from ..camera import load_camera

        session.camera_name = load_camera(camera).name
    site = open_site(site_path) if site_path else (demo_site() if demo else None)
    if site is not None:
        session.site = site
        session.selected = default_selection(site)
    screen = start_screen or ("plan" if site is not None else "site")
    app = GroundStationApp(session, start_screen=screen, sim_process=sim_process, tlog_dir=tlog_dir)
    if site is not None:
        app.sub_title = site.name
    app.notice = notice
    return app
