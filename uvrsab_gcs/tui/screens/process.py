"""The Process screen: a video and its log (or the flight just flown) into a flight dataset, then
the installed analysis stages, each with its progress bar; cancellable; a failed stage shows its
reason and the others still run. Everything goes through ``uvrsab_gcs.pipeline.process_flight``."""

from __future__ import annotations

import time
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.css.query import NoMatches
from textual.widgets import Footer, Input, Label, ProgressBar, SelectionList, Static
from textual.widgets.selection_list import Selection

from ...errors import UserError
from .. import estimate, processing
from ..forms import field_rows, help_text, parse_value
from ..widgets import MessageLine, MessageScreen, ScreenBar, labelled

STATUS_TEXT = {"start": "running", "done": "ok", "skipped": "up to date", "failed": "FAILED",
               "blocked": "blocked", "not-applicable": "not for this mode"}


SOURCE_ROWS = (  # (label, input id, placeholder): what a flight is ingested from, and where to
    ("video", "proc-video", "video.mp4 (ctrl+l: the flight just flown)"),
    ("log", "proc-log", ".tlog / .ulg / .bin / DJI .SRT / CSV"),
    ("mission", "proc-mission", "mission.json (empty: the plan on the Plan screen)"),
    ("dataset", "proc-dataset", "output folder (default datasets/NAME)"),
)


class StageRow(Horizontal):
    """One line of the progress panel: name, bar, status."""

    DEFAULT_CSS = """
    StageRow { height: 1; }
    StageRow .row-name { width: 12; }
    StageRow ProgressBar { width: 14; }
    StageRow ProgressBar Bar { width: 10; }
    StageRow .row-status { width: 1fr; }
    StageRow.failed .row-status, StageRow.blocked .row-status { color: $error; text-style: bold; }
    StageRow.done .row-status { color: $success; }
    """

    def __init__(self, stage: str) -> None:
        super().__init__(id=f"row-{stage}")
        self.stage = stage

    def compose(self) -> ComposeResult:
        yield Label(self.stage[:11], classes="row-name")
        yield ProgressBar(total=100, show_eta=False, show_percentage=False)
        yield Static("waiting", classes="row-status")

    state = "waiting"  # waiting | running | a finished kind (done, failed, ...)
    started: float | None = None  # time.monotonic() when the stage started
    fraction: float | None = None
    status_text = "waiting"
    estimate_s: float | None = None  # the estimate before the run (estimate.estimate_s)
    took_s: float | None = None  # from start to its end

    def set(self, fraction: float | None = None, status: str | None = None, kind: str | None = None) -> None:
        self.state = kind or ("running" if status not in (None, "waiting") else self.state)
        if self.state == "running" and self.started is None:
            self.started = time.monotonic()
        if fraction is not None:
            self.fraction = fraction
        if status is not None:
            self.status_text = status
        if kind is not None and kind != "running" and self.started is not None and self.took_s is None:
            self.took_s = time.monotonic() - self.started
        if kind is not None:
            for k in ("failed", "blocked", "done"):
                self.set_class(kind == k, k)
        self._draw()

    def on_mount(self) -> None:
        self._draw()  # what was set before the row was composed (a run's first events)

    def _draw(self) -> None:
        try:
            bar, status = self.query_one(ProgressBar), self.query_one(".row-status", Static)
        except NoMatches:  # not composed yet: on_mount draws it
            return
        if self.fraction is not None:
            bar.update(progress=round(100 * max(0.0, min(1.0, self.fraction))))
        status.update(self.status_line())

    def elapsed_s(self) -> float | None:
        return None if self.started is None else time.monotonic() - self.started

    def remaining_s(self) -> float | None:
        elapsed = self.elapsed_s()
        if self.state == "waiting":
            return self.estimate_s
        if self.state != "running" or elapsed is None:
            return 0.0
        return estimate.remaining_s(self.estimate_s, elapsed, self.fraction)

    def status_line(self) -> str:
        """The status, and while running the time spent and the time left."""
        if self.state != "running" or self.started is None:
            return self.status_text
        left = self.remaining_s()
        return (f"{estimate.clock(self.elapsed_s())}" + (f", ~{estimate.clock(left)} left" if left is not None else "")
                + f" · {self.status_text}")

    def tick(self) -> None:
        if self.state == "running":
            self._draw()


class ProcessScreen(MessageScreen):
    """Ingest and analyse a flight."""

    MESSAGE_ID = "#proc-message"

    # the first path field: what a new user types first. Letters typed in a field are the field's
    # (an Input consumes printable keys); the screen's keys there are ctrl+r / ctrl+l, and escape
    # leaves the field for the stage list, where the letters f, i, r, x and v work too
    AUTO_FOCUS = "#proc-video"
    PATH_FIELDS = tuple(row[1] for row in SOURCE_ROWS)

    DEFAULT_CSS = """
    .proc-row { height: 1; }
    .proc-row Label { width: 9; }
    .proc-row Input { width: 1fr; }
    #proc-source { height: auto; max-height: 2; color: $text-muted; }
    #proc-body { height: 1fr; }
    #proc-left { width: 38; height: 1fr; border-right: solid $primary-darken-2; }
    #proc-stages { height: 7; border: none; padding: 0; }
    #proc-form { height: 1fr; }
    #proc-form .form-row { height: 1; }
    #proc-form .form-row Label { width: 18; }
    #proc-form .form-row Input { width: 1fr; }
    #proc-form .form-row Input.-invalid { color: $error; text-style: bold reverse; }
    #proc-right { width: 1fr; height: 1fr; padding: 0 0 0 1; }
    #proc-rows { height: auto; }
    #proc-sync { height: auto; }
    #proc-estimate { height: auto; color: $text-muted; }
    """

    BINDINGS = [
        Binding("ctrl+r", "run", "Run", priority=True),  # in a path field too
        Binding("ctrl+l", "flown", "Last flight", priority=True),
        Binding("x", "cancel", "Cancel"),
        Binding("escape", "leave_field", "Keys"),
        Binding("f", "flown", "Flown", show=False),  # the letters: outside the fields only
        Binding("i", "ingest", "Ingest", show=False),  # r ingests too; the help and palette say so
        Binding("r", "run", "Run", show=False),
        Binding("v", "results", "Results", show=False),  # = F6
        Binding("question_mark", "app.help", "Help", show=False),
    ]
    PALETTE_COMMANDS = (
        ("flown", "Use the flight just flown: its log (and with --sim its rendered video) (ctrl+l, f)"),
        ("ingest", "Ingest: video + log into a flight dataset, with the sync report (i)"),
        ("run", "Run the chosen stages (ingesting first when needed) (ctrl+r, r)"),
        ("cancel", "Cancel the run (x)"),
    )

    def __init__(self) -> None:
        super().__init__()
        self.choices: list[processing.StageChoice] = []
        self.broken: dict[str, str] = {}
        self.setting_texts: dict[str, dict[str, str]] = {}
        self.form_stage: str | None = None
        self.job: processing.Job | None = None
        self.rendered: processing.RenderedFlight | None = None  # --sim: the flown flight, rendered
        self.result = None  # the last pipeline result
        self.running = False
        self.stages_loaded = False  # the installed stages are discovered in a thread (1 to 3 s of imports)
        self.workload: estimate.Workload | None = None  # what the estimate is for
        self.history = estimate.load_history()
        self.run_started: float | None = None
        self.rows: dict[str, StageRow] = {}  # the progress rows of the run on the screen
        self._estimate_timer = None

    def compose(self) -> ComposeResult:
        yield ScreenBar("process")
        for label, input_id, placeholder in SOURCE_ROWS:
            yield labelled(label, Input(id=input_id, compact=True, placeholder=placeholder), classes="proc-row")
        yield Static("", id="proc-source")
        with Horizontal(id="proc-body"):
            with Vertical(id="proc-left"):
                yield SelectionList[str](id="proc-stages")
                yield VerticalScroll(id="proc-form")
            with VerticalScroll(id="proc-right"):
                yield Static("sync: not ingested yet\n\nctrl+r ingests (when needed) and runs the chosen stages, "
                             "each with its bar here; x cancels; F6 shows the results", id="proc-sync")
                yield Static("", id="proc-estimate")
                yield Vertical(id="proc-rows")
        yield MessageLine(id="proc-message")
        yield Footer(compact=True, show_command_palette=False)

    def on_mount(self) -> None:
        self.query_one("#proc-stages", SelectionList).add_option(
            Selection("finding the installed stages …", "", False, disabled=True))
        self._load_stages()
        self._show_source()
        self.set_interval(1.0, self._tick)

    def on_screen_resume(self) -> None:
        self._show_source()

    # --- stages and their settings ---------------------------------------------------------------

    def _mode(self) -> str | None:
        m = self.session.mission
        return m.mode if m is not None else self.session.mode

    @work(thread=True, exclusive=True, group="discover")
    def _load_stages(self) -> None:
        """Discover the installed stages off the UI thread: importing the plugins takes seconds, and
        in on_mount it froze the screen switch (F5 right after F4 looked ignored, a second F5 worked)."""
        try:
            found = processing.stage_choices(self._mode(), getattr(self.app, "installed_stages", None))
        except Exception as exc:  # a broken plugin environment is said, the screen stays
            found = ([], {"stages": f"{type(exc).__name__}: {exc}"})
        self.app.call_from_thread(self._stages_found, *found)

    def _stages_found(self, choices, broken) -> None:
        self.choices, self.broken = choices, broken
        self.stages_loaded = True
        sel = self.query_one("#proc-stages", SelectionList)
        sel.clear_options()
        for c in self.choices:
            label = c.name + ("" if c.applicable else " (other modes)")
            sel.add_option(Selection(label, c.name, c.applicable))
        if self.broken:
            self.message("plugins that did not load: " + "; ".join(f"{k}: {v}" for k, v in self.broken.items()),
                         error=True)
        if self.choices:
            self._show_form(self.choices[0].name)
        self._update_estimate()

    @on(SelectionList.SelectionHighlighted, "#proc-stages")
    def _highlighted(self, event: SelectionList.SelectionHighlighted) -> None:
        if event.selection.value:
            self._show_form(event.selection.value)

    @on(SelectionList.SelectedChanged, "#proc-stages")
    def _chosen_changed(self) -> None:
        if not self.running:
            self._update_estimate()

    def _show_form(self, stage: str) -> None:
        if stage == self.form_stage:
            return
        self.form_stage = stage
        choice = next(c for c in self.choices if c.name == stage)
        form = self.query_one("#proc-form", VerticalScroll)
        form.remove_children()
        texts = self.setting_texts.setdefault(stage, {})
        rows = [Static(f"settings of {stage}:", classes="form-title")]
        form.tooltip = choice.description or None
        if not choice.fields:
            rows.append(Static("no settings"))
        for f in choice.fields:
            inp = Input(texts.get(f.name, f.default_text()), id=f"set-{stage}-{f.name}", compact=True,
                        tooltip=f.help or None)
            inp.spec = f  # type: ignore[attr-defined]
            inp.stage = stage  # type: ignore[attr-defined]
            rows += field_rows(f.label[:17], inp, f, classes="form-row")  # the row, then its help (dim)
        form.mount_all(rows)

    @on(Input.Changed)
    def _setting_changed(self, event: Input.Changed) -> None:
        if event.input.id in ("proc-video", "proc-dataset") and not self.running:
            if self._estimate_timer is not None:
                self._estimate_timer.stop()
            self._estimate_timer = self.set_timer(0.3, self._update_estimate)
        spec = getattr(event.input, "spec", None)
        if spec is None:
            return
        self.setting_texts.setdefault(event.input.stage, {})[spec.name] = event.value
        try:
            parse_value(spec, event.value)
            event.input.remove_class("-invalid")
            event.input.tooltip = help_text(spec)
        except ValueError as exc:
            event.input.add_class("-invalid")
            event.input.tooltip = str(exc)
            self.message(f"{event.input.stage}.{spec.name}: {exc}", error=True)

    def _chosen(self) -> list[str]:
        return [s for s in self.query_one("#proc-stages", SelectionList).selected if s]

    # --- the keys in and out of the path fields ----------------------------------------------------

    @on(Input.Submitted)
    def _path_submitted(self, event: Input.Submitted) -> None:
        """enter in a path field goes on to the next one; after the last, to the stage list."""
        if event.input.id in self.PATH_FIELDS:
            i = self.PATH_FIELDS.index(event.input.id)
            nxt = self.PATH_FIELDS[i + 1] if i + 1 < len(self.PATH_FIELDS) else "proc-stages"
            self.query_one(f"#{nxt}").focus()

    def action_leave_field(self) -> None:
        """escape: out of the field, onto the stage list (where the letter keys work)."""
        self.query_one("#proc-stages", SelectionList).focus()

    # --- the time estimate -------------------------------------------------------------------------

    def _planned_stages(self) -> tuple[list[str], estimate.Workload | None]:
        """(the stages a run would do, ingest first when needed; the frames they would read)."""
        out = self.query_one("#proc-dataset", Input).value.strip()
        chosen = self._chosen()
        if out and (Path(out) / "manifest.json").is_file():
            return chosen, estimate.dataset_workload(out)
        video = self.query_one("#proc-video", Input).value.strip()
        work = None
        if video and Path(video).expanduser().is_file():
            work = estimate.video_workload(Path(video).expanduser(), self._mode())
        return ["ingest"] + chosen, work

    def _update_estimate(self) -> None:
        self._estimate_timer = None
        box = self.query_one("#proc-estimate", Static)
        stages, work = self._planned_stages()
        self.workload = work
        if work is None:
            box.update("estimate: pick a video (or a dataset) to see how long the run takes")
            return
        box.update("\n".join(estimate.plan_lines(stages, work, self.history)))

    def _tick(self) -> None:
        """While running: each running row's elapsed and remaining time, and the run's."""
        if not self.running or self.run_started is None:
            return
        rows = list(self.rows.values())
        for row in rows:
            row.tick()
        left = [r.remaining_s() for r in rows if r.state in ("waiting", "running")]
        known = [t for t in left if t is not None]
        text = f"elapsed {estimate.clock(time.monotonic() - self.run_started)}"
        if known:
            text += f", about {estimate.clock(sum(known))} left" + (" (some stages not estimated)"
                                                                  if len(known) < len(left) else "")
        self.query_one("#proc-estimate", Static).update(text)

    # --- the source ------------------------------------------------------------------------------

    def _show_source(self) -> None:
        latest = processing.newest_flight(self.app.tlog_dir)
        text = f"flight just flown: {latest} (f uses it)" if latest else "no flight recorded yet on Fly (F4)"
        if self.rendered is not None:
            text = f"rendered flight: {self.rendered.video.parent} ({self.rendered.frames} frames)"
        self.query_one("#proc-source", Static).update(text)

    def action_flown(self) -> None:
        """The flight just flown: with ``--sim`` render it with the synthetic camera first."""
        if self.running:
            self.message("a run is in progress (x cancels it)", error=True)
            return
        latest = processing.newest_flight(self.app.tlog_dir)
        if latest is None:
            self.message("no flight recorded yet: fly one on the Fly screen (F4)", error=True)
            return
        if self.session.sim_url is None:  # a real flight: its log; the video comes from the camera's card
            self.query_one("#proc-log", Input).value = str(latest)
            self.message(f"log {latest.name} picked: give the video from the drone's camera, then r runs")
            return
        self._render_flown(latest)

    @work(thread=True, exclusive=True, group="process")
    def _render_flown(self, tlog: Path) -> None:
        out_dir = Path(self.app.tlog_dir) / "processed" / tlog.stem
        earlier = processing.rendered_before(out_dir)
        if earlier is not None:  # this flight was rendered already (the render is kept beside the log)
            self.app.call_from_thread(self._rendered, earlier, out_dir)
            return
        self.running = True
        self.app.call_from_thread(self._reset_rows, ["render"])
        w, h = getattr(self.app, "render_size", (640, 360))
        try:
            rendered = processing.render_flown(
                self.session, out_dir, getattr(self.app, "sim_truth_path", None), w, h,
                getattr(self.app, "render_fps", 4.0),
                progress=lambda f, m="": self.app.call_from_thread(self._row, "render", f, m))
        except UserError as exc:
            self.app.call_from_thread(self._failed_source, str(exc))
            return
        except Exception as exc:  # a render failure is shown with its reason
            self.app.call_from_thread(self._failed_source, f"{type(exc).__name__}: {exc}")
            return
        finally:
            self.running = False
        self.app.call_from_thread(self._rendered, rendered, out_dir)

    def _failed_source(self, why: str) -> None:
        self._row("render", None, why, "failed")
        self.message(f"render failed: {why}", error=True)

    def _rendered(self, rendered: processing.RenderedFlight, out_dir: Path) -> None:
        self.rendered = rendered
        self.query_one("#proc-video", Input).value = str(rendered.video)
        self.query_one("#proc-log", Input).value = str(rendered.log)
        self.query_one("#proc-mission", Input).value = str(rendered.mission)
        self.query_one("#proc-dataset", Input).value = str(out_dir / "dataset")
        self._row("render", 1.0, "ok", "done")
        self._show_source()
        self.message("the flight just flown, rendered with the synthetic camera: i ingests, r runs the stages")

    # --- running ---------------------------------------------------------------------------------

    def _job(self, stages: list[str] | None) -> processing.Job:
        video = self.query_one("#proc-video", Input).value
        log = self.query_one("#proc-log", Input).value
        mission = self.query_one("#proc-mission", Input).value.strip() or None
        out = self.query_one("#proc-dataset", Input).value.strip()
        for inp in self.query("#proc-form Input"):  # what is typed now (ctrl+r may beat the Changed message)
            spec = getattr(inp, "spec", None)
            if spec is not None and (inp.value != spec.default_text() or spec.name in self.setting_texts.get(inp.stage, {})):
                self.setting_texts.setdefault(inp.stage, {})[spec.name] = inp.value
        settings, errors = processing.stage_settings(self.choices, self.setting_texts)
        if errors:
            raise UserError("fix the setting " + "; ".join(f"{k}: {v}" for k, v in errors.items()))
        if out and (Path(out) / "manifest.json").is_file():  # an existing dataset: analyse it again
            return processing.Job(Path(out), stages=stages, settings=settings)
        v, lg = processing.check_inputs(video, log)
        dataset = Path(out) if out else processing.default_dataset_dir(v)
        self.query_one("#proc-dataset", Input).value = str(dataset)
        subtitle = self.rendered.subtitle if self.rendered is not None and self.rendered.video == v else None
        capture = processing.capture_for(self.session, mission) if not mission else None
        return processing.Job(dataset, v, lg, subtitle, Path(mission) if mission else None, capture,
                              stages, settings)

    async def action_ingest(self) -> None:
        await self._start([])

    async def action_run(self) -> None:
        if not self.stages_loaded:
            self.message("the installed stages are still being found: a moment", error=True)
            return
        chosen = self._chosen()
        if not chosen:
            self.message("no stage chosen: space on a stage chooses it", error=True)
            return
        await self._start(chosen)

    async def _start(self, stages: list[str]) -> None:
        if self.running:
            self.message("a run is in progress (x cancels it)", error=True)
            return
        try:
            job = self._job(stages)
        except UserError as exc:
            self.message(str(exc), error=True)
            return
        self.job = job
        self.running = True
        self.run_started = time.monotonic()
        exists = (job.dataset_dir / "manifest.json").is_file()
        self._update_estimate()
        self._estimates = estimate.estimate_s((stages if exists else ["ingest"] + stages), self.workload,
                                              self.history) if self.workload is not None else {}
        await self._reset_rows([] if exists else ["ingest"])  # the old rows gone before the new events come
        self.query_one("#proc-stages", SelectionList).focus()  # x cancels from there
        if exists:
            self._show_sync()
        self.message(f"processing into {job.dataset_dir} … (x cancels)")
        self._process(job)

    def action_cancel(self) -> None:
        if self.job is None or not self.running:
            self.message("nothing is running")
            return
        self.job.cancel.set()
        self.message("cancelling: the stage in progress stops at its next progress report")

    @work(thread=True, exclusive=True, group="process")
    def _process(self, job: processing.Job) -> None:
        call = self.app.call_from_thread
        try:
            result = processing.run_job(job, lambda ev: call(self._on_event, ev),
                                        getattr(self.app, "installed_stages", None))
        except processing.ProcessCancelled:
            call(self._finished, None, "cancelled: the dataset keeps the stages that had finished")
            return
        except UserError as exc:
            call(self._finished, None, str(exc))
            return
        except Exception as exc:  # an internal failure is shown, the app stays up
            call(self._finished, None, f"{type(exc).__name__}: {exc}")
            return
        call(self._finished, result, None)

    async def _reset_rows(self, names: list[str]) -> None:
        box = self.query_one("#proc-rows", Vertical)
        self.rows = {}
        await box.remove_children()  # awaited: a new row of the same stage (same id) must not meet the old one
        self.rows = {n: self._new_row(n) for n in names}
        await box.mount_all(list(self.rows.values()))

    def _new_row(self, stage: str) -> StageRow:
        row = StageRow(stage)
        row.estimate_s = getattr(self, "_estimates", {}).get(stage)
        return row

    def _row(self, stage: str, fraction=None, status=None, kind=None) -> None:
        row = self.rows.get(stage)
        if row is None:
            row = self.rows[stage] = self._new_row(stage)
            self.query_one("#proc-rows", Vertical).mount(row)
        row.set(fraction, status, kind)

    def _on_event(self, ev) -> None:
        if ev.kind == "plan":
            self._row(ev.stage, 0.0, "waiting")
        elif ev.kind == "start":
            self._row(ev.stage, 0.0, "running")
        elif ev.kind == "progress":
            self._row(ev.stage, ev.fraction, ev.message or "running")
        else:
            status = STATUS_TEXT.get(ev.kind, ev.kind)
            if ev.kind in ("failed", "blocked", "not-applicable") and ev.message:
                status = f"{status}: {ev.message}"
            self._row(ev.stage, 1.0, status, ev.kind)
        if ev.stage == "ingest" and ev.kind == "done":
            self._show_sync()
            self._rescale_estimates()

    def _rescale_estimates(self) -> None:
        """Once ingested, the frames kept are known: the stages still to run re-estimated on them."""
        if self.job is None:
            return
        work = estimate.dataset_workload(self.job.dataset_dir)
        if work is None:
            return
        self.workload = work
        for row in list(self.rows.values()):
            if row.state in ("waiting", "running") and row.stage != "ingest":
                row.estimate_s = estimate.estimate_s([row.stage], work, self.history)[row.stage]

    def _show_sync(self) -> None:
        from ...dataset import FlightDataset

        if self.job is None:
            return
        try:
            ds = FlightDataset(self.job.dataset_dir)
        except UserError:
            return
        self.query_one("#proc-sync", Static).update(processing.sync_text(ds))

    def _finished(self, result, error: str | None) -> None:
        self.running = False
        self.result = result
        self._show_sync()
        self._record_times(result)
        if error is not None:
            for row in list(self.rows.values()):  # what the cancel or the failure left undone
                if row.state == "running":
                    row.set(None, "stopped" if result is None else None, "failed")
                elif row.state == "waiting":
                    row.set(None, "not run", "not-run")
            self.message(error, error=True)
            return
        self.session.dataset_dir = Path(result.dataset)
        failed = [n for n, e in result.stages.items() if e.get("status") in ("failed", "blocked")]
        ok = [n for n, e in result.stages.items() if e.get("status") == "ok"]
        text = f"{result.dataset}: {len(ok)} stage(s) ok" + (f", {len(failed)} failed ({', '.join(failed)})"
                                                             if failed else "")
        self.message(text + f" in {result.wall_s:.1f} s; v shows the results", error=bool(failed))

    def _record_times(self, result) -> None:
        """The wall time of each stage that finished, for the next estimates (``estimate.record_run``)."""
        if self.job is None:
            return
        work = estimate.dataset_workload(self.job.dataset_dir)
        if work is None:
            return
        walls = {}
        for row in list(self.rows.values()):
            if row.stage == "ingest" and row.state == "done" and row.took_s is not None:
                walls["ingest"] = row.took_s
        if result is not None:
            for name in result.ran:
                e = result.stages.get(name, {})
                if e.get("status") == "ok" and e.get("wall_s") is not None:
                    walls[name] = float(e["wall_s"])
        if walls:
            estimate.record_run(walls, work)
            self.history = estimate.load_history()
        total = time.monotonic() - self.run_started if self.run_started is not None else None
        if total is not None:
            self.query_one("#proc-estimate", Static).update(f"took {estimate.clock(total)}")

    def action_results(self) -> None:
        self.app.switch_mode("results")
