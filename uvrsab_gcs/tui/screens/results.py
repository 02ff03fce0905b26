"""The Results screen: every parameter of a flight dataset with its unit, uncertainty and method,
one row per figure, grouped by stage (failed stages with their reason), the screening indicators,
the stages' pictures in the terminal, and a key that writes the report."""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.widgets import DataTable, Footer, Input, Static, TabbedContent, TabPane

from ...dataset import RESULTS
from ...errors import UserError
from ..pictures import HalfBlockPicture, graphics_widget
from ..widgets import MessageLine, MessageScreen, ScreenBar, labelled


def _value_text(value, unc, unit: str) -> str:
    from ...report import fmt_value

    text = fmt_value(value)
    if unc is not None:
        text += f" ± {fmt_value(unc)}"
    return f"{text} {unit}".strip() if unit and value is not None else text


def _main_building(entry: dict, stage: str, prefixes: set[str]) -> str | None:
    """The building a stage's unprefixed figures describe, when the stage measures several: the
    ``main`` of an artefact the stage wrote (the roof areas, ``RoofAreas.main``), else the flight's first building
    that no figure is prefixed with."""
    for name, art in (entry.get("artefacts") or {}).items():
        if (entry.get("producers") or {}).get(name) == stage and isinstance(art, dict) \
                and isinstance(art.get("main"), str):
            return art["main"]
    if prefixes:
        return next((b for b in entry.get("buildings") or [] if b not in prefixes), None)
    return None


def _figure_name(name: str, main: str | None) -> str:
    """A per-building figure as ``BUILDING.name`` (the main building's are stored without it)."""
    return f"{main}.{name}" if main and "." not in name else name


def _code_of(rule: str) -> str:
    for code in ("IS 1893", "FEMA P-154", "ASCE 7"):
        if code in rule:
            return code
    return ""


def screening_label(sc: dict) -> str:
    """An indicator's row: the buildings first, then the indicator and the code when the indicator
    does not name it (both re-entrant corner rules read the same otherwise)."""
    code = _code_of(sc.get("rule", ""))
    text = f"{sc['subject']}: {sc['indicator']}"
    return text + (f", {code}" if code and code.split()[0] not in sc["indicator"] else "")


def table_rows(report: dict) -> list[tuple[str, str, str, str]]:
    """(parameter, value ± uncertainty unit, provenance, method or meaning and source) rows: a
    header row per stage with its status, then its figures (a stage that measures several
    buildings prefixes each figure with its building); a failed stage's reason; then the screening
    indicators (indicative)."""
    by_stage: dict[tuple, list[dict]] = {}
    for r in report["parameters"]:
        by_stage.setdefault((r["dataset"], r["stage"]), []).append(r)
    rows = []
    several = len(report["datasets"]) > 1
    for entry in report["datasets"]:
        for st in entry["stages"]:
            wall = f" in {st['wall_s']:.1f} s" if st.get("wall_s") else ""
            title = f"{entry['name']}: {st['stage']}" if several else st["stage"]
            figures = by_stage.get((entry["name"], st["stage"]), [])
            method = figures[0]["method"] if figures else ""
            rows.append((f"▸ {title}", f"{st['status']}{wall}", "", f"method: {method}" if method else ""))
            if st["status"] != "ok" and st.get("error"):
                rows.append(("  reason", "", "", str(st["error"])))
            stored = st.get("figures") or {}
            prefixes = {k.rpartition(".")[0] for k in stored if "." in k}
            main = _main_building(entry, st["stage"], prefixes)
            for r in figures:
                fig = stored.get(r["parameter"]) if isinstance(stored.get(r["parameter"]), dict) else {}
                provenance = r.get("provenance") or fig.get("provenance") or ""
                source = r.get("source") if r.get("source") is not None else fig.get("source")
                meaning = r["description"] + (f" (from {source})" if source else "")
                rows.append((f"  {_figure_name(r['parameter'], main)}",
                             _value_text(r["value"], r["uncertainty"], r["unit"]), provenance, meaning))
    if report["screening"]:
        rows.append(("▸ screening", "indicative", "", "rule and result"))
        for sc in report["screening"]:
            unit = "" if sc["unit"] == "ratio" else sc["unit"]
            cmp = "≥" if "pounding" in sc["indicator"] else "≤"
            rows.append((f"  {screening_label(sc)}",
                         f"{_value_text(sc['measured'], None, unit)} ({cmp} {_value_text(sc['required'], None, unit)})",
                         sc.get("provenance") or "", f"{sc['result']} — {sc['rule']}"))
    return rows


def simulated_note(report: dict) -> str | None:
    """The banner of a report that holds a simulated flight (``capture["simulated"]`` or a figure
    published as ``simulated``), else ``None``."""
    names = [e["name"] for e in report["datasets"] if (e.get("capture") or {}).get("simulated")]
    names += [r["dataset"] for r in report["parameters"] if r.get("provenance") == "simulated"]
    for e in report["datasets"]:
        for st in e["stages"]:
            if any(isinstance(f, dict) and f.get("provenance") == "simulated" for f in (st.get("figures") or {}).values()):
                names.append(e["name"])
    names = list(dict.fromkeys(names))
    if not names:
        return None
    if len(report["datasets"]) == 1:
        return ("SIMULATED FLIGHT — synthetic video and log: these figures test the method, "
                "they measure no real building")
    return f"SIMULATED — {', '.join(names)}: synthetic video and log; their figures measure no real building"


def picture_list(report: dict) -> list[tuple[str, str]]:
    """(caption, absolute path) of every stage's picture in the datasets."""
    out = []
    for entry in report["datasets"]:
        for st in entry["stages"]:
            for pic in st["pictures"]:
                out.append((f"{entry['name']} · {st['stage']}: {pic}", str(Path(entry["path"]) / pic)))
    return out


class ResultsScreen(MessageScreen):
    """Read the findings of a flight dataset."""

    MESSAGE_ID = "#res-message"

    AUTO_FOCUS = "#res-table"

    DEFAULT_CSS = """
    #res-row { height: 1; }
    #res-row Label { width: 9; }
    #res-row Input { width: 1fr; }
    #res-tabs { height: 1fr; }
    #res-table { height: 1fr; }
    #res-caption { height: auto; max-height: 2; color: $text-muted; }
    #res-banner { height: auto; background: $warning; color: $background; text-style: bold; padding: 0 1; }
    #res-picture-box { height: 1fr; }
    """

    BINDINGS = [
        Binding("w", "write_report", "Report"),
        Binding("n", "picture(1)", "Picture"),
        Binding("b", "picture(-1)", "Previous picture", show=False),
        Binding("o", "open", "Open"),
        Binding("t", "toggle_tab", "Tab", show=False),
        Binding("question_mark", "app.help", "Help", show=False),
    ]
    PALETTE_COMMANDS = (
        ("write_report", "Write the report: HTML, JSON and CSV of the parameters (w)"),
        ("open", "Open another flight dataset (o)"),
    )

    def __init__(self) -> None:
        super().__init__()
        self.dataset = None
        self.report: dict | None = None
        self.pictures: list[tuple[str, str]] = []
        self.picture_index = 0
        self.report_path: Path | None = None

    def compose(self) -> ComposeResult:
        yield ScreenBar("results")
        yield labelled("dataset", Input(id="res-dataset", compact=True, placeholder="a flight dataset folder (enter opens it)"),
                       id="res-row")
        yield Static("", id="res-banner")
        with TabbedContent(id="res-tabs"):
            with TabPane("Parameters", id="res-tab-params"):
                yield DataTable(id="res-table", zebra_stripes=True, cursor_type="row")
            with TabPane("Pictures", id="res-tab-pics"):
                with Vertical(id="res-picture-box"):
                    yield Static("", id="res-caption")
                    yield HalfBlockPicture(id="res-picture")
        yield MessageLine(id="res-message")
        yield Footer(compact=True, show_command_palette=False)

    # the columns: fixed widths, the last one takes the rest of the screen; every cell wraps (a row
    # as high as its longest cell) so that nothing is cut at 80 columns
    PARAM_W, VALUE_W, FROM_W = 24, 16, 9

    def on_mount(self) -> None:
        self.query_one("#res-banner", Static).display = False
        self.rows: list[tuple[str, str, str, str]] = []
        self._table_width = 0
        self._fill_table()
        self._load_session_dataset()

    def on_resize(self) -> None:
        if self.size.width != self._table_width:
            self._fill_table()

    def _fill_table(self) -> None:
        """(Re)build the table for the screen's width."""
        table = self.query_one("#res-table", DataTable)
        self._table_width = self.size.width
        padding = 2 * table.cell_padding * 4
        rest = max(16, (self.size.width or 80) - self.PARAM_W - self.VALUE_W - self.FROM_W - padding - 2)
        table.clear(columns=True)
        table.add_column("parameter", width=self.PARAM_W, key="parameter")
        table.add_column("value ± 1σ", width=self.VALUE_W, key="value")
        table.add_column("from", width=self.FROM_W, key="from")
        table.add_column("method / meaning", width=rest, key="meaning")
        for row in self.rows:
            table.add_row(*row, height=None)

    def on_screen_resume(self) -> None:
        self._load_session_dataset()

    def _load_session_dataset(self) -> None:
        d = self.session.dataset_dir
        if d is None:
            if self.report is None:
                self.message("no dataset yet: process a flight (F5), or type a dataset folder above (o)")
            return
        if self.dataset is None or Path(self.dataset.root) != Path(d) or self._stale():
            self.query_one("#res-dataset", Input).value = str(d)
            self.load(d)

    def _stale(self) -> bool:
        results = Path(self.dataset.root) / RESULTS
        return results.exists() and results.stat().st_mtime > getattr(self, "_loaded_mtime", 0.0)

    def load(self, path: str | Path) -> None:
        from ...dataset import FlightDataset
        from ...report import build_report

        try:
            ds = FlightDataset(Path(path).expanduser())
            report = build_report(ds)
        except UserError as exc:
            self.message(str(exc), error=True)
            return
        self.dataset, self.report = ds, report
        results = Path(ds.root) / RESULTS
        self._loaded_mtime = results.stat().st_mtime if results.exists() else 0.0
        self.session.dataset_dir = Path(ds.root)
        self.rows = table_rows(report)
        self._fill_table()
        banner = self.query_one("#res-banner", Static)
        note = simulated_note(report)
        banner.update(note or "")
        banner.display = note is not None
        self.pictures = picture_list(report)
        self.picture_index = 0
        self._show_picture()
        n = len(report["parameters"])
        failed = [s["stage"] for s in report["stages"] if s["status"] in ("failed", "blocked")]
        self.message(f"{ds.root}: {n} parameters, {len(self.pictures)} pictures"
                     + (f"; failed: {', '.join(failed)}" if failed else "") + "; w writes the report",
                     error=bool(failed))

    @on(Input.Submitted, "#res-dataset")
    def _open_submitted(self, event: Input.Submitted) -> None:
        if event.value.strip():
            self.load(event.value.strip())
            self.query_one("#res-table", DataTable).focus()

    def action_open(self) -> None:
        self.query_one("#res-dataset", Input).focus()

    def action_toggle_tab(self) -> None:
        tabs = self.query_one("#res-tabs", TabbedContent)
        tabs.active = "res-tab-pics" if tabs.active == "res-tab-params" else "res-tab-params"

    # --- pictures ------------------------------------------------------------------------------

    def action_picture(self, step: int) -> None:
        """n / b: the next or previous picture. From the Parameters tab the first press shows the
        picture the counter stands at (1 of N at first), not the one after it: picture 1 had been
        drawn on the hidden tab, so the first n showed 2 of 9 and picture 1 was never seen."""
        if not self.pictures:
            self.message("no picture in this dataset", error=True)
            return
        tabs = self.query_one("#res-tabs", TabbedContent)
        if tabs.active == "res-tab-pics":
            self.picture_index = (self.picture_index + step) % len(self.pictures)
        tabs.active = "res-tab-pics"
        self._show_picture()

    def _show_picture(self) -> None:
        caption = self.query_one("#res-caption", Static)
        if not self.pictures:
            caption.update("no pictures")
            self.query_one("#res-picture", HalfBlockPicture).show(None)
            return
        name, path = self.pictures[self.picture_index]
        caption.update(f"{self.picture_index + 1}/{len(self.pictures)} {name}  (n next, b back)")
        widget_cls = graphics_widget()
        box = self.query_one("#res-picture-box", Vertical)
        if widget_cls is None:
            self.query_one("#res-picture", HalfBlockPicture).show(path)
            return
        for old in box.query(".graphics-picture"):  # textual-image: a new widget for each picture
            old.remove()
        self.query_one("#res-picture", HalfBlockPicture).display = False
        box.mount(widget_cls(path, classes="graphics-picture"))

    # --- report --------------------------------------------------------------------------------

    def action_write_report(self) -> None:
        if self.dataset is None:
            self.message("no dataset open: process a flight (F5) or open one (o)", error=True)
            return
        self.message("writing the report …")
        self._write_report(self.dataset)

    @work(thread=True, exclusive=True, group="report")
    def _write_report(self, ds) -> None:
        from ...report import write_report

        try:
            html_path, json_path, _ = write_report(ds)
        except UserError as exc:
            self.app.call_from_thread(self.message, str(exc), True)
            return
        except Exception as exc:
            self.app.call_from_thread(self.message, f"report failed: {type(exc).__name__}: {exc}", True)
            return
        self.report_path = html_path
        self.app.call_from_thread(self.message, f"report written: {html_path} (and {json_path.name}, "
                                                f"{html_path.with_suffix('.csv').name})")
