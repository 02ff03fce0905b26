"""The Site screen: open a site file, list its buildings, choose one or a pair, see the map."""

from __future__ import annotations

from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widgets import DataTable, Footer, Input

from ...errors import UserError
from ..mapview import MapCanvas, layers_for
from ..session import building_rows, open_site, selection_summary, toggle_selection
from ..widgets import FilePicker, MessageLine, ScreenBar, SessionScreen


class SiteScreen(SessionScreen):
    """Buildings of the open site and their map."""

    AUTO_FOCUS = "#buildings"

    BINDINGS = [
        Binding("o", "open_picker", "Open site"),
        Binding("space", "toggle_row", "Select", show=False),
        Binding("question_mark", "app.help", "Help", show=False),
    ]

    def compose(self) -> ComposeResult:
        yield ScreenBar("site")
        with Horizontal(id="site-body"):
            with Vertical(id="site-left", classes="side"):
                yield Input(placeholder="site file (.geojson/.kml), enter opens", id="site-path", compact=True)
                yield DataTable(id="buildings", cursor_type="row", zebra_stripes=True)
                yield MessageLine(id="site-status")
            yield MapCanvas(id="site-map")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        table = self.query_one("#buildings", DataTable)
        table.add_columns("", "name", "h m", "roof", "area m²")
        self.refresh_from_session()
        table.focus()

    def on_screen_resume(self) -> None:
        self.refresh_from_session()

    def refresh_from_session(self) -> None:
        """Redraw the table, status and map from the session."""
        site = self.session.site
        table = self.query_one("#buildings", DataTable)
        cursor = table.cursor_row
        table.clear()
        status = self.query_one("#site-status", MessageLine)
        if site is None:
            status.info("no site open: press o to pick a file, or type its path above")
            self.query_one("#site-map", MapCanvas).layers = layers_for()
            return
        if site.source and Path(site.source).exists():
            self.query_one("#site-path", Input).value = site.source
        for name, height, roof, area in building_rows(site):
            mark = "●" if name in self.session.selected else " "
            table.add_row(mark, name, f"{height:g}", roof, f"{area:.0f}", key=name)
        if table.row_count:
            table.move_cursor(row=min(max(cursor, 0), table.row_count - 1))
        if site.warnings:
            status.error("warning: " + "; ".join(site.warnings))
        else:
            status.info(f"{site.name}: {len(site.buildings)} buildings. " + selection_summary(site, self.session.selected))
        self.query_one("#site-map", MapCanvas).layers = layers_for(site, self.session.selected)

    def load(self, path: str | Path) -> None:
        """Open ``path`` as the session's site (errors are shown, the old site stays)."""
        try:
            site = open_site(path)
        except UserError as exc:
            self.query_one("#site-status", MessageLine).error(str(exc))
            return
        self.app.set_site(site)
        self.refresh_from_session()

    @on(Input.Submitted, "#site-path")
    def _path_entered(self, event: Input.Submitted) -> None:
        if event.value.strip():
            self.load(event.value.strip())

    @work
    async def action_open_picker(self) -> None:
        start = Path(self.session.site.source).parent if self.session.site and self.session.site.source \
            and Path(self.session.site.source).exists() else Path.cwd()
        path = await self.app.push_screen_wait(FilePicker("Open a site (GeoJSON or KML)", start))
        if path is not None:
            self.load(path)

    @on(DataTable.RowSelected, "#buildings")
    def _row_selected(self, event: DataTable.RowSelected) -> None:
        self._toggle(event.row_key.value)

    def action_toggle_row(self) -> None:
        table = self.query_one("#buildings", DataTable)
        if table.row_count:
            self._toggle(table.coordinate_to_cell_key((table.cursor_row, 0)).row_key.value)

    def _toggle(self, name: str | None) -> None:
        if name is None or self.session.site is None:
            return
        self.app.set_selection(toggle_selection(self.session.selected, name))
        self.refresh_from_session()


__all__ = ["SiteScreen"]
