"""The Plan screen: a tab per mode, the settings form validated as you type, the live map
preview and summary, violations (which block upload), save, load and export."""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.widgets import Footer, Input, Label, Select, Static, Tab, Tabs

from ...errors import UserError
from ...site import site_from_geojson
from .. import planning
from ..forms import FieldSpec, field_rows, parse_form
from ..mapview import MapCanvas, layers_for
from ..widgets import FilePicker, MessageLine, ScreenBar, SessionScreen, labelled

MODES = tuple(planning.MODE_TITLES)
DEBOUNCE_S = 0.12


class PlanScreen(SessionScreen):
    """Plan roof, frontal and in-between missions with a live preview."""

    BINDINGS = [
        Binding("ctrl+t", "next_mode", "Mode", priority=True),
        Binding("ctrl+s", "save", "Save", priority=True),
        Binding("ctrl+o", "load", "Load", priority=True),
        Binding("ctrl+e", "export", "Export", priority=True),
        Binding("question_mark", "app.help", "Help", show=False),
    ]
    PALETTE_COMMANDS = (
        ("save", "Save mission: write mission.json (ctrl+s)"),
        ("load", "Load mission: read a mission.json (ctrl+o)"),
        ("export", "Export mission: QGC .plan, WPL, KML, Litchi CSV and DJI WPML (ctrl+e)"),
        ("next_mode", "Next mode: roof, frontal, in-between (ctrl+t)"),
    )

    def __init__(self) -> None:
        super().__init__()
        self.specs: list[FieldSpec] = []
        self.form_errors: dict[str, str] = {}
        self.plan_error: str | None = None
        self.generation = 0  # bumped on every edit; a plan from an older edit is dropped
        self.shown_generation = -1  # the edit whose plan (or error) is on the screen
        self._timer = None
        self.form_request = 0  # rebuilds asked for (a mode change, a mission loaded)
        self.form_built = 0  # the last one mounted
        self.form_serial = 0  # the serial of the form on the screen
        self.form_mode: str | None = None  # the mode of the form on the screen (None while rebuilding)
        self._form_busy = False

    def compose(self) -> ComposeResult:
        yield ScreenBar("plan")
        yield Tabs(*(Tab(planning.MODE_TITLES[m], id=f"mode-{m}") for m in MODES), id="plan-modes",
                   active=f"mode-{self.app.session.mode}")
        with Horizontal(id="plan-body"):
            with Vertical(id="plan-left", classes="side"):
                with VerticalScroll(id="plan-form"):
                    yield labelled("camera", Select(planning.camera_choices(), value=self.app.session.camera_name,
                                                    allow_blank=False, id="plan-camera", compact=True),
                                   classes="form-row")
                    yield Vertical(id="plan-fields")
                with Vertical(id="plan-out-row"):  # the label above: the whole side's width for the path
                    yield Label("mission file (ctrl+s saves it)", id="plan-out-label")
                    yield Input(self._default_out(), id="plan-out", compact=True)
            with Vertical(id="plan-right"):
                yield MapCanvas(id="plan-map")
                yield Static("", id="plan-summary")
                yield Static("", id="plan-violations")
                yield MessageLine(id="plan-status")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self._build_form()
        self.call_after_refresh(self._show_file_name)

    def _show_file_name(self) -> None:
        """Scroll the mission file field to its end: a long path showed its folders and cut the
        file name ("/home/me/sites/missions/demo-roo")."""
        out = self.query_one("#plan-out", Input)
        if not out.has_focus:
            out.cursor_position = 0
            out.cursor_position = len(out.value)

    def on_screen_resume(self) -> None:
        self._schedule(0)

    def _default_out(self) -> str:
        if self.session.mission_path:
            return str(self.session.mission_path)
        return str(planning.default_mission_path(self.session.site, self.session.mode))

    # --- the form ------------------------------------------------------------------------------

    def _build_form(self) -> None:
        """Replace the form with the current mode's fields (then replan).

        One rebuild at a time, never cancelled half-way: a request that comes while one runs
        (ctrl+t twice within a second) is served when it ends, with the mode current then. A
        rebuild cancelled inside its mount left the old form's widgets half-mounted (the app
        crashed in Select) or let their ``Changed`` messages, still bubbling, write the old
        mode's values into the new mode's settings."""
        self.generation += 1  # a plan of the old form must not be shown
        self.form_request += 1
        if not self._form_busy:
            self._form_busy = True
            self._rebuild_form()

    @work(group="form")
    async def _rebuild_form(self) -> None:
        try:
            while self.form_built < self.form_request:
                serial = self.form_request
                await self._mount_form(self.session.mode, serial)
                self.form_built = serial
        finally:
            self._form_busy = False
        self._schedule(0)

    async def _mount_form(self, mode: str, serial: int) -> None:
        box = self.query_one("#plan-fields", Vertical)
        status = self.query_one("#plan-status", MessageLine)
        self.specs = []
        self.form_mode = None  # no widget's Changed counts until the new form is up
        await box.remove_children()
        try:
            specs = planning.mode_fields(mode)
        except UserError as exc:
            status.error(str(exc))
            return
        texts = self.session.settings_text.setdefault(mode, {})
        rows = []
        for spec in specs:
            text = texts.get(spec.name, spec.default_text())
            if spec.kind == "choice":
                value = text if text in map(str, spec.choices) else spec.default_text()
                widget = Select([(str(c), str(c)) for c in spec.choices], value=value, allow_blank=False,
                                id=f"f-{spec.name}", compact=True, tooltip=spec.help or None)
            else:
                widget = Input(text, id=f"f-{spec.name}", compact=True, tooltip=spec.help or None,
                               placeholder="auto" if spec.optional else "")
            widget.form_serial = serial  # type: ignore[attr-defined]
            rows += field_rows(spec.label[:22], widget, spec, classes="form-row")  # the row, then its help (dim)
        await box.mount_all(rows)
        self.specs = specs
        self.form_mode = mode
        self.form_serial = serial

    def _current_field(self, widget) -> str | None:
        """The setting a form widget edits, or ``None`` for a widget of a form that is gone or
        not up yet (its ``Changed`` messages arrive late and must not count)."""
        if not (widget.id or "").startswith("f-") or self.form_mode != self.session.mode:
            return None
        if getattr(widget, "form_serial", None) != self.form_serial:
            return None
        return widget.id[2:]

    def field_input(self, name: str):
        """The form widget of a settings field (an ``Input``, or a ``Select`` for choices)."""
        return self.query_one(f"#f-{name}")

    @on(Tabs.TabActivated, "#plan-modes")
    def _mode_changed(self, event: Tabs.TabActivated) -> None:
        mode = event.tab.id.removeprefix("mode-")
        if mode != self.session.mode:
            self.session.mode = mode
            self.session.mission = None
            self.query_one("#plan-out", Input).value = self._default_out() if not self.session.mission_path \
                else self.query_one("#plan-out", Input).value
            self.call_after_refresh(self._show_file_name)
            self._build_form()

    def action_next_mode(self) -> None:
        # from the tab shown, not the session's mode: a second ctrl+t may come before the first
        # one's TabActivated is handled, and must then go on to the mode after
        tabs = self.query_one("#plan-modes", Tabs)
        shown = (tabs.active or "").removeprefix("mode-")
        i = MODES.index(shown if shown in MODES else self.session.mode)
        self.query_one("#plan-modes", Tabs).active = f"mode-{MODES[(i + 1) % len(MODES)]}"

    @on(Input.Changed)
    def _field_changed(self, event: Input.Changed) -> None:
        name = self._current_field(event.input)
        if name is not None:
            texts = self.session.settings_text.setdefault(self.session.mode, {})
            if texts.get(name) != event.value:
                texts[name] = event.value
                self._schedule()

    @on(Select.Changed)
    def _select_changed(self, event: Select.Changed) -> None:
        if event.value is Select.BLANK:
            return
        if event.select.id == "plan-camera":
            if event.value != self.session.camera_name:
                self.session.camera_name = str(event.value)
                self._schedule()
        elif (name := self._current_field(event.select)) is not None:
            texts = self.session.settings_text.setdefault(self.session.mode, {})
            if texts.get(name) != str(event.value):
                texts[name] = str(event.value)
                self._schedule()

    # --- planning ------------------------------------------------------------------------------

    def _schedule(self, delay_s: float = DEBOUNCE_S) -> None:
        """Replan after a short quiet spell, so typing '12.5' plans once, not four times."""
        self.generation += 1
        if self._timer is not None:
            self._timer.stop()
        self._timer = self.set_timer(delay_s, self._replan) if delay_s > 0 else None
        if delay_s <= 0:
            self.call_later(self._replan)

    def _replan(self) -> None:
        self._timer = None
        texts = self.session.settings_text.get(self.session.mode, {})
        values, errors = parse_form(self.specs, texts)
        self.form_errors = errors
        for spec in self.specs:
            try:
                self.field_input(spec.name).set_class(spec.name in errors, "-invalid")
            except Exception:  # the form is being rebuilt
                pass
        if errors or not self.specs:
            reasons = "; ".join(f"{name.replace('_', ' ')} {why}" for name, why in errors.items())
            field = "field" if len(errors) == 1 else "fields"
            self._show(None, f"invalid {field}: {reasons}" if errors else None, self.generation)
            return
        self._plan_worker(self.session.site, self.session.mode, list(self.session.selected),
                          self.session.camera_name, values, self.generation)

    @work(thread=True, exclusive=True, group="plan")
    def _plan_worker(self, site, mode, buildings, camera_name, values, generation) -> None:
        try:
            mission, error = planning.plan(site, mode, buildings, camera_name, values), None
        except UserError as exc:
            mission, error = None, str(exc)
        except Exception as exc:  # a planner bug is shown, never a traceback
            mission, error = None, f"internal planner error: {type(exc).__name__}: {exc}"
        self.app.call_from_thread(self._show, mission, error, generation, values)

    def _show(self, mission, error, generation, values=None) -> None:
        if generation != self.generation:
            return  # an edit came in meanwhile; its own plan follows
        self.shown_generation = generation
        self.plan_error = error
        self.session.plan_problem = error
        site = self.session.site
        summary = self.query_one("#plan-summary", Static)
        viol = self.query_one("#plan-violations", Static)
        status = self.query_one("#plan-status", MessageLine)
        self.session.mission = mission
        buffer_m = planning.buffer_for(self.session.mode, values or {})
        self.query_one("#plan-map", MapCanvas).layers = layers_for(site, self.session.selected, mission, buffer_m)
        if mission is None:
            summary.update("")
            viol.update("")
            if error:
                status.error(error)
            return
        summary.update("\n".join(planning.summary_lines(mission)))
        reason = planning.upload_block_reason(mission)
        viol.set_class(reason is None, "ok")
        viol.update("feasible: ready to upload (F4 Fly)" if reason is None else "upload blocked — " + reason)
        status.info("")

    # --- files ---------------------------------------------------------------------------------

    def _out_path(self) -> Path:
        return Path(self.query_one("#plan-out", Input).value.strip() or self._default_out())

    def action_save(self) -> None:
        status = self.query_one("#plan-status", MessageLine)
        if self.session.mission is None:
            status.error("nothing to save: the plan is not ready (" + (self.plan_error or "fix the form") + ")")
            return
        try:
            path = planning.save(self.session.mission, self._out_path())
        except (UserError, OSError) as exc:
            status.error(f"could not save: {exc}")
            return
        except Exception as exc:
            status.error(f"could not save (internal error): {type(exc).__name__}: {exc}")
            return
        self.session.mission_path = path
        status.info(f"saved {path.resolve()}")

    def action_export(self) -> None:
        status = self.query_one("#plan-status", MessageLine)
        if self.session.mission is None:
            status.error("nothing to export: the plan is not ready")
            return
        try:
            paths = planning.export_all(self.session.mission, self.session.site, self._out_path())
        except (UserError, OSError) as exc:
            status.error(f"could not export: {exc}")
            return
        except Exception as exc:  # an exporter bug is shown, never a traceback
            status.error(f"could not export (internal error): {type(exc).__name__}: {exc}")
            return
        status.info("exported " + ", ".join(p.name for p in paths) + f" in {paths[0].parent.resolve()}")

    @work
    async def action_load(self) -> None:
        start = self._out_path().parent if self._out_path().parent.is_dir() else Path.cwd()
        path = await self.app.push_screen_wait(FilePicker("Load a mission (mission.json)", start, (".json",)))
        if path is not None:
            self.load_mission_file(path)

    def load_mission_file(self, path: str | Path) -> None:
        """Show a saved mission: its site, buildings, mode and settings come with it."""
        status = self.query_one("#plan-status", MessageLine)
        try:
            mission = planning.load(path)
            site = site_from_geojson(mission.site, name=Path(path).stem, source=str(path)) \
                if mission.site else self.session.site
        except UserError as exc:
            status.error(str(exc))
            return
        except Exception as exc:  # a damaged file the loader did not foresee
            status.error(f"{path}: cannot load this mission ({type(exc).__name__}: {exc})")
            return
        if site is not None:
            self.session.site = site
        self.session.selected = list(mission.buildings)
        self.session.mode = mission.mode
        if mission.camera and mission.camera.get("name") in dict(planning.camera_choices()):
            self.session.camera_name = mission.camera["name"]
        self.session.settings_text[mission.mode] = {k: planning.format_setting(v)
                                                    for k, v in mission.settings.items()}
        self.session.mission_path = Path(path)
        self.query_one("#plan-out", Input).value = str(path)
        self.call_after_refresh(self._show_file_name)
        self.query_one("#plan-camera", Select).value = self.session.camera_name
        self.query_one("#plan-modes", Tabs).active = f"mode-{mission.mode}"
        self._build_form()
        status.info(f"loaded {path}")
