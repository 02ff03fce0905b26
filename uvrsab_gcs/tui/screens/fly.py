"""The Fly screen: connect (URL remembered), health, upload with progress and verification,
start / pause / resume / return / land (each confirmed), the live HUD, the vehicle's track over
the planned path, and the recording. A replayed flight (``uvrsab sim replay``) shows the same.

The flight follows ``uvrsab fly``'s policy: after a start, a worker runs ``link.follow_mission``
(link-loss handling, return home after the last item, timeouts) and reports by messages
(``Telemetry``, ``FlightEnded``); while no flight runs, a watcher reports the telemetry alone.
An upload is refused, as by ``uvrsab fly``, when the vehicle is far from the mission
(``link.refuse_far_vehicle``)."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, Footer, Input, Label, ProgressBar, Static

from ... import link as link_mod
from ...errors import UserError
from .. import flying, planning
from ..config import DEFAULT_URL, load_config, remember
from ..mapview import MapCanvas, layers_for
from ..widgets import Confirm, MessageLine, MessageScreen, ScreenBar

MAP_REDRAW_S = 0.25
TRACK_MIN_STEP_M = 0.3


FAR_FROM_SITE_M = 2000.0  # a flight farther than this from the site is drawn on its own
FLIGHT_TIMEOUT_S = 3600.0  # as uvrsab fly's --timeout-s
LINK_LOST_S = 5.0


class Telemetry(Message):
    """A snapshot of the vehicle and how far its mission has come."""

    def __init__(self, snap, progress) -> None:
        super().__init__()
        self.snap = snap
        self.progress = progress


class FlightEnded(Message):
    """The flight policy has finished: ``result`` (``follow_mission``'s) or ``error`` (one line)."""

    def __init__(self, result: dict | None = None, error: str | None = None) -> None:
        super().__init__()
        self.result = result
        self.error = error


class FlyScreen(MessageScreen):
    """Connect, upload, fly and follow."""

    MESSAGE_ID = "#fly-message"

    AUTO_FOCUS = "#fly-connect"  # not the URL field: letters must reach the key bindings

    BINDINGS = [
        Binding("c", "connect", "Connect"),
        Binding("u", "upload", "Upload"),
        Binding("s", "command('start')", "Start"),
        Binding("p", "hold_or_resume", "Hold"),
        Binding("r", "command('resume')", "Resume", show=False),
        Binding("t", "command('return')", "RTL"),
        Binding("l", "command('land')", "Land"),
        Binding("question_mark", "app.help", "Help", show=False),
    ]
    PALETTE_COMMANDS = (
        ("connect", "Connect: to the vehicle at the URL (c)"),
        ("upload", "Upload: the planned mission, verified (u)"),
        ("command('start')", "Start mission: arm, take off, fly (s)"),
        ("command('return')", "Return to launch (t)"),
        ("command('land')", "Land (l)"),
    )

    def __init__(self) -> None:
        super().__init__()
        self.link = None
        self.track: list[tuple[float, float]] = []
        self.last_snapshot = None
        self.last_progress = None
        self.last_command: str | None = None  # the last command the vehicle accepted
        self.uploaded = None  # the mission that the vehicle holds (verified)
        self.flying = False  # a start was sent and the mission is not finished
        self.paused = False  # holding after p
        self.tlog_path: Path | None = None  # the recording in progress
        self.recorded_path: Path | None = None  # the last finished recording
        self.connected_url: str | None = None
        self.mission_done = False
        self._map_dirty = False
        self._health_shown_s = 0.0
        self.track_frame = None  # set when the vehicle is far from the site
        self.vehicle_home: tuple[float, float] | None = None  # ENU of the home the vehicle reports

    def compose(self) -> ComposeResult:
        yield ScreenBar("fly")
        with Horizontal(id="fly-url-row"):
            yield Label("URL ")
            yield Input(self._initial_url(), id="fly-url", compact=True,
                        placeholder="udpin://0.0.0.0:14540 or tcpout://host:5760 or serial:///dev/ttyUSB0:57600")
            yield Button("Connect", id="fly-connect", compact=True)
        with Horizontal(id="fly-body"):
            with Vertical(id="fly-left", classes="side"):
                yield Static("not connected: c connects", id="fly-status")
                yield Static("", id="fly-plan")
                yield ProgressBar(total=100, show_eta=False, id="fly-progress")
                yield Static("\n".join(flying.hud_lines(None)), id="fly-hud")
                yield Static("recording: not yet (starts on connect)", id="fly-record")
                with Horizontal(id="fly-buttons"):
                    yield Button("Upload", id="fly-upload", compact=True)
                    yield Button("Start", id="fly-start", compact=True, variant="success")
                    yield Button("RTL", id="fly-return", compact=True, variant="warning")
                    yield Button("Land", id="fly-land", compact=True, variant="error")
                yield MessageLine(id="fly-message")
            yield MapCanvas(id="fly-map")
        yield Footer(compact=True, show_command_palette=False)  # the keys fill 80 columns; ctrl+p still works

    def _initial_url(self) -> str:
        return self.session.url or self.session.sim_url or load_config().get("url") or DEFAULT_URL

    def on_mount(self) -> None:
        self.set_interval(MAP_REDRAW_S, self._redraw_map)
        self.refresh_plan()

    def on_screen_resume(self) -> None:
        self.refresh_plan()

    def refresh_plan(self) -> None:
        """Show which mission would be uploaded, or why none can be."""
        mission = self.session.mission
        reason = planning.upload_block_reason(mission, self.session.plan_problem)
        plan = self.query_one("#fly-plan", Static)
        if mission is not None:
            plan.update(f"plan: {planning.MODE_TITLES.get(mission.mode, mission.mode)}, "
                        f"{len(mission.waypoints)} waypoints" + (f"\nupload blocked — {reason}" if reason else ""))
        else:
            plan.update(f"upload blocked — {reason}")
        if self.uploaded is not None and mission is not None and self.uploaded is not mission and reason is None:
            plan.update(f"plan: {planning.MODE_TITLES.get(mission.mode, mission.mode)}, {len(mission.waypoints)} "
                        "waypoints — changed since the upload: u uploads it")
        plan.set_class(reason is not None, "blocked")
        self._map_dirty = True
        self._redraw_map()

    def _redraw_map(self) -> None:
        if not self._map_dirty:
            return
        self._map_dirty = False
        site, mission = self.session.site, self.session.mission
        if self.track_frame is not None:  # a flight elsewhere (e.g. a replayed log): its track alone
            site, mission = None, None
        vehicle = self.track[-1] if self.track else None
        self.query_one("#fly-map", MapCanvas).layers = layers_for(site, self.session.selected, mission,
                                                                  None, tuple(self.track), vehicle,
                                                                  self.vehicle_home)

    # --- connect -------------------------------------------------------------------------------

    @on(Button.Pressed, "#fly-connect")
    def _connect_pressed(self) -> None:
        self.action_connect()

    @on(Input.Submitted, "#fly-url")
    def _url_submitted(self) -> None:
        self.action_connect()

    def action_connect(self) -> None:
        url = self.query_one("#fly-url", Input).value.strip() or DEFAULT_URL
        try:
            link_mod.check_url(url)
        except UserError as exc:
            self.message(str(exc), error=True)
            return
        self.session.url = url
        if url != self.session.sim_url:  # the simulated vehicle's port changes every run
            remember(url=url)
        self._connect(url)

    @work(exclusive=True, group="connect")
    async def _connect(self, url: str) -> None:
        status = self.query_one("#fly-status", Static)
        status.update(f"connecting to {url} …")
        try:
            if self.link is not None:  # a new connection: the old one's flight and recording end here
                self.workers.cancel_group(self, "telemetry")
                self.flying = False
                await self.disconnect()
            self.link = await link_mod.Link.connect(url, timeout_s=self.app.connect_timeout_s)
            health = self.link.health_now()
        except UserError as exc:
            status.update(f"not connected: {exc}")
            self.message(str(exc), error=True)
            return
        except Exception as exc:  # a link failure is shown with its reason
            status.update("not connected")
            self.message(f"connection failed: {type(exc).__name__}: {exc}", error=True)
            return
        self.connected_url = url
        self.track.clear()
        self.track_frame = None
        self.vehicle_home = None
        self._show_health(health)
        self.message("connected: u uploads the plan" if self.uploaded is None else "connected")
        await self._start_recording()
        self._watch()

    def _show_health(self, health) -> None:
        self.query_one("#fly-status", Static).update(f"connected {self.connected_url}\n" + _health_text(health))

    async def _start_recording(self) -> None:
        """Record everything the vehicle sends from now on (the ``.tlog`` is complete once closed)."""
        mission = self.uploaded or self.session.mission
        path = flying.default_tlog_path(self.app.tlog_dir, mission.mode if mission is not None else None)
        record = self.query_one("#fly-record", Static)
        try:
            await self.link.start_recording(path)
        except (UserError, OSError) as exc:
            record.update(f"recording: failed ({exc})")
            return
        self.tlog_path = path
        self.recorded_path = None
        record.update(f"recording to {path}")

    async def _finish_recording(self, why: str) -> None:
        """Close the ``.tlog`` (it appears under its final name) and say where it is."""
        if self.link is None or self.tlog_path is None:
            return
        path = await self.link.stop_recording()
        self.tlog_path = None
        self.recorded_path = path
        if not self.is_attached:
            return
        record = self.query_one("#fly-record", Static)
        record.update(f"recorded ({why}): {path}" if path else f"recording stopped ({why}): nothing received")

    def _site_frame(self):
        return self.session.site.frame if self.session.site else None

    @work(exclusive=True, group="telemetry")
    async def _watch(self) -> None:
        """Report the telemetry while no flight runs (after a connect, after a flight)."""
        try:
            async for snap in self.link.telemetry():
                self.post_message(Telemetry(snap, self.link.progress(snap)))
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self.message(f"telemetry stopped: {type(exc).__name__}: {exc}", error=True)

    @work(exclusive=True, group="telemetry")
    async def _fly(self) -> None:
        """The flight policy of ``uvrsab fly`` after a start, reporting by messages."""
        try:
            result = await link_mod.follow_mission(
                self.link, timeout_s=FLIGHT_TIMEOUT_S, link_lost_s=LINK_LOST_S,
                on_telemetry=lambda snap, progress: self.post_message(Telemetry(snap, progress)))
        except UserError as exc:
            self.post_message(FlightEnded(error=str(exc)))
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self.post_message(FlightEnded(error=f"{type(exc).__name__}: {exc}"))
        else:
            self.post_message(FlightEnded(result=result))

    def on_telemetry(self, event: Telemetry) -> None:
        if not self.is_attached:  # the app is closing
            return
        snap = event.snap
        if self.track_frame is None and not self.track:
            far = flying.far_frame(snap, self._site_frame(), FAR_FROM_SITE_M)
            if far is not None:
                self.track_frame = far
                self.message("the vehicle is far from the site: the map shows its track alone")
        self._on_snapshot(snap, event.progress, self.track_frame or self._site_frame())

    def on_flight_ended(self, event: FlightEnded) -> None:
        self.flying = False
        self.paused = False
        if event.error is None:
            self.mission_done = True
            bar = self.query_one("#fly-progress", ProgressBar)
            total = self.last_progress.items if self.last_progress is not None else 1
            bar.update(total=total or 1, progress=total or 1)
            self.message("mission complete: landed; the recording is closed; F5 processes it")
            self.run_worker(self._finish_recording("mission complete"), group="record")
        else:  # after the operator's own return or landing, an early touch-down is no error
            self.message(f"flight ended: {event.error}; the recording is closed",
                         error=self.last_command not in ("return", "land"))
            self.run_worker(self._finish_recording("flight ended"), group="record")
        if self.link is not None:
            self._watch()

    def _on_snapshot(self, snap, progress, frame) -> None:
        self.last_snapshot = snap
        self.last_progress = progress
        self.query_one("#fly-hud", Static).update("\n".join(flying.hud_lines(snap, progress)))
        if self.vehicle_home is None:
            home = flying.home_enu(snap, frame)
            if home is not None:
                self.vehicle_home = home
                self._map_dirty = True
        pos = flying.snapshot_enu(snap, frame)
        if pos is not None:
            if not self.track or (abs(pos[0] - self.track[-1][0]) + abs(pos[1] - self.track[-1][1])) > TRACK_MIN_STEP_M:
                self.track.append(pos)
                self._map_dirty = True
        if self.flying and progress.items and progress.item is not None:
            self.query_one("#fly-progress", ProgressBar).update(total=progress.items, progress=progress.item)
        now = time.monotonic()
        if now - self._health_shown_s > 1.0 and self.link is not None:
            self._health_shown_s = now
            self._show_health(self.link.health_now())

    # --- upload and commands -------------------------------------------------------------------

    @on(Button.Pressed, "#fly-upload")
    def _upload_pressed(self) -> None:
        self.action_upload()

    def action_upload(self) -> None:
        reason = planning.upload_block_reason(self.session.mission, self.session.plan_problem)
        if reason:
            self.message(f"upload blocked: {reason}", error=True)
            return
        if self.link is None:
            self.message("not connected: press c to connect first", error=True)
            return
        self._upload(self.session.mission)

    @work(exclusive=True, group="upload")
    async def _upload(self, mission) -> None:
        bar = self.query_one("#fly-progress", ProgressBar)
        bar.update(total=100, progress=0)

        def progress(fraction: float) -> None:
            bar.update(progress=round(100 * max(0.0, min(1.0, fraction))))

        async def upload():
            link_mod.refuse_far_vehicle(self.link.snapshot(), mission, override=None)  # as uvrsab fly
            return await self.link.upload(mission, progress)

        self.message("uploading …")
        ok, result = await self._attempt("upload", "failed", upload())
        if not ok:
            return
        bar.update(total=100, progress=100)
        self.uploaded = mission
        self.message(f"uploaded and verified: {result} mission items ({len(mission.waypoints)} waypoints); "
                     "s starts")

    @on(Button.Pressed, "#fly-start")
    def _start_pressed(self) -> None:
        self.action_command("start")

    @on(Button.Pressed, "#fly-return")
    def _return_pressed(self) -> None:
        self.action_command("return")

    @on(Button.Pressed, "#fly-land")
    def _land_pressed(self) -> None:
        self.action_command("land")

    def action_hold_or_resume(self) -> None:
        """p: hold position while the mission flies; again: resume it."""
        self.action_command("resume" if self.paused else "pause")

    @work(group="command")
    async def action_command(self, name: str) -> None:
        method, question = flying.COMMANDS[name]
        if self.link is None:
            self.message("not connected: press c to connect first", error=True)
            return
        if name == "start" and self.uploaded is None:
            self.message("upload the mission first (u)", error=True)
            return
        if not await self.app.push_screen_wait(Confirm(question)):
            self.message(f"{name}: cancelled")
            return
        if name == "start":
            self.link.reset_progress()  # as uvrsab fly: the new flight is followed from item 0
            if self.tlog_path is None:
                await self._start_recording()
        ok, _ = await self._attempt(name, "refused", getattr(self.link, method)())
        if not ok:
            return
        self.paused = name == "pause"
        self.last_command = name
        if name == "start":
            self.track.clear()
            self.flying = True
            self.mission_done = False
            self._fly()
        self.message(f"{name}: accepted")

    async def _attempt(self, what: str, refused: str, coro) -> tuple[bool, object]:
        """Await ``coro``: (True, its result), or (False, None) with the reason shown in one line."""
        try:
            return True, await coro
        except UserError as exc:
            self.message(f"{what} {refused}: {exc}", error=True)
        except Exception as exc:
            self.message(f"{what} failed: {type(exc).__name__}: {exc}", error=True)
        return False, None

    async def on_unmount(self) -> None:
        self.workers.cancel_node(self)
        await self.disconnect()

    async def disconnect(self) -> None:
        """Close the recording cleanly and release the link."""
        link, self.link = self.link, None
        if link is not None:
            try:
                await link.close()  # closes the recording under its final name
            except Exception:
                pass
            if self.tlog_path is not None:
                self.recorded_path = self.tlog_path if self.tlog_path.exists() else None
                self.tlog_path = None


def _health_text(health) -> str:
    if health is None:
        return "health: unknown"
    problems = health.problems()
    return "health: ready to fly" if not problems else "health: not ready — " + "; ".join(problems)
