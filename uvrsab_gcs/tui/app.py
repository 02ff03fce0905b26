"""The Textual ground station: an ``App`` with five screens (Site, Plan, Fly, Process, Results) as modes.

Keyboard first (F1 to F6 on the top line, the screen's keys in the footer, ctrl+p the palette), usable at
80x24, mouse too. The app holds the ``Session``; screens call library functions through it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from textual.app import App, SystemCommand
from textual.binding import Binding
from textual.screen import Screen

from .session import Session, default_selection

SCREEN_NAMES = ("site", "plan", "fly", "process", "results")


class GroundStationApp(App):
    """``uvrsab tui``: plan, fly and follow capture missions."""

    CSS_PATH = "uvrsab.tcss"
    TITLE = "uvrsab ground station"
    ENABLE_COMMAND_PALETTE = True
    BINDINGS = [
        # the screen keys are on every screen's top line (widgets.ScreenBar), not in the footer
        Binding("f1", "help", "Help", show=False),
        Binding("f2", "switch_mode('site')", "Site", show=False),
        Binding("f3", "switch_mode('plan')", "Plan", show=False),
        Binding("f4", "switch_mode('fly')", "Fly", show=False),
        Binding("f5", "switch_mode('process')", "Process", show=False),
        Binding("f6", "switch_mode('results')", "Results", show=False),
        Binding("ctrl+q", "quit", "Quit", priority=True, show=False),
    ]

    def __init__(self, session: Session | None = None, start_screen: str = "site",
                 sim_process=None, tlog_dir: str | Path = "flights", connect_timeout_s: float = 20.0) -> None:
        from .screens.fly import FlyScreen
        from .screens.plan import PlanScreen
        from .screens.process import ProcessScreen
        from .screens.results import ResultsScreen
        from .screens.site import SiteScreen

        self.MODES = {"site": SiteScreen, "plan": PlanScreen, "fly": FlyScreen, "process": ProcessScreen,
                      "results": ResultsScreen}
        super().__init__()
        self.session = session or Session()
        self.start_screen = start_screen if start_screen in SCREEN_NAMES else "site"
        self.sim_process = sim_process
        self.tlog_dir = Path(tlog_dir)
        self.connect_timeout_s = connect_timeout_s
        self.installed_stages = None  # None: the stages installed (entry points); tests give their own
        self.sim_truth_path: Path | None = None  # --sim: the simulated vehicle's true trajectory (.npz)
        self.render_size = (640, 360)  # --sim: the synthetic camera's video of the flight just flown
        self.render_fps = 4.0

    notice: str | None = None  # shown once at start (e.g. why the simulated vehicle did not start)

    def on_mount(self) -> None:
        self.switch_mode(self.start_screen)
        if self.notice:
            self.notify(self.notice, severity="warning", timeout=10)
        self.set_timer(1.0, self._prefetch_stages)

    def _prefetch_stages(self) -> None:
        """Import the analysis plugins in the background once the first screen is up: the Process
        screen then lists them at once (F5 looked ignored while it imported them)."""
        if self.installed_stages is None:
            from .processing import prefetch_stages

            prefetch_stages()

    def on_unmount(self) -> None:
        if self.sim_process is not None:
            stop = getattr(self.sim_process, "stop", None) or getattr(self.sim_process, "terminate", None)
            if stop is not None:
                try:
                    stop()
                except Exception:  # the vehicle process may be gone already
                    pass

    # --- state changes shared by the screens --------------------------------------------------

    def set_site(self, site) -> None:
        """Make ``site`` the current site, choose its adjacent pair, forget the old plan."""
        self.session.site = site
        self.session.selected = default_selection(site)
        self.session.mission = None
        self.sub_title = site.name

    def set_selection(self, names: list[str]) -> None:
        self.session.selected = list(names)
        self.session.mission = None

    # --- actions ------------------------------------------------------------------------------

    def action_help(self) -> None:
        from .screens.help import HelpScreen

        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen())

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        yield SystemCommand("Site screen", "Open a site and choose buildings (F2)",
                            lambda: self.switch_mode("site"))
        yield SystemCommand("Plan screen", "Plan roof, frontal and in-between missions (F3)",
                            lambda: self.switch_mode("plan"))
        yield SystemCommand("Fly screen", "Connect, upload, fly and follow (F4)", lambda: self.switch_mode("fly"))
        yield SystemCommand("Process screen", "Ingest a flight and run the analysis stages (F5)",
                            lambda: self.switch_mode("process"))
        yield SystemCommand("Results screen", "Every parameter, the pictures, the report (F6)",
                            lambda: self.switch_mode("results"))
        yield SystemCommand("Help", "Keys and workflow (F1)", self.action_help)
        for name, help_text in getattr(screen, "PALETTE_COMMANDS", ()):
            yield SystemCommand(help_text.split(":")[0], help_text, lambda n=name: screen.run_action(n))
