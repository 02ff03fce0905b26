"""Small widgets shared by the screens: the message line, the file picker, the confirm dialog;
and the screens' bases (the session they share, the message line they report on)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from rich.style import Style
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.screen import ModalScreen, Screen
from textual.widgets import Button, DirectoryTree, Input, Label, Static

from .session import SITE_SUFFIXES


def summarise_error(text: str) -> str:
    """An error as the message line shows it: a leading file path (``/a/b/site.geojson: ...``)
    cut to the file's name, so that the reason, not the folder, fills the lines."""
    head, sep, rest = text.partition(": ")
    if sep and ("/" in head or "\\" in head) and " " not in head.strip():
        return f"{Path(head).name}: {rest}"
    return text


class MessageLine(Static):
    """One line for the outcome of the last action: info, or an error with its reason
    (wrapped, up to five lines; a long path is cut to the file's name)."""

    DEFAULT_CSS = "MessageLine { height: auto; max-height: 5; }"

    def info(self, text: str) -> None:
        self.remove_class("error")
        self.update(Text(text))

    def error(self, text: str) -> None:
        self.add_class("error")
        self.update(Text("✗ " + summarise_error(text)))

    @property
    def text(self) -> str:
        return str(self.render())


def labelled(label: str, widget, **row) -> Horizontal:
    """A row of a label and the widget it names; ``row``: the row's ``id`` and ``classes``."""
    return Horizontal(Label(label), widget, **row)


SCREEN_KEYS = (("f1", "Help", "help"), ("f2", "Site", "site"), ("f3", "Plan", "plan"), ("f4", "Fly", "fly"),
               ("f5", "Process", "process"), ("f6", "Results", "results"))


class ScreenBar(Static):
    """The top line of every screen: the screen keys F1 to F6 (the current screen marked, each
    one clickable), then the site's name. The footer below is left to the screen's own
    keys, so that both fit 80 columns."""

    DEFAULT_CSS = "ScreenBar { height: 1; background: $panel; }"

    def __init__(self, current: str, **kwargs) -> None:
        super().__init__(**kwargs)
        self.current = current

    def on_mount(self) -> None:
        self.watch(self.app, "sub_title", lambda _: self.update(self.line()))

    def line(self) -> Text:
        text = Text(no_wrap=True, overflow="ellipsis")
        for key, label, target in SCREEN_KEYS:
            click = Style.from_meta({"@click": "app.help" if target == "help" else f"app.switch_mode('{target}')"})
            here = Style(reverse=True) if target == self.current else Style()
            text.append(f" {key.upper()} ", style=Style(bold=True) + here + click)
            text.append(f"{label} ", style=here + click)
        text.append("  uvrsab" + (f" · {self.app.sub_title}" if self.app.sub_title else ""), style="dim")
        return text

    def render(self) -> Text:
        return self.line()


class SessionScreen(Screen):
    """One of the app's screens: they all work on the app's ``Session``."""

    @property
    def session(self):
        return self.app.session


class MessageScreen(SessionScreen):
    """A screen that reports the outcome of its actions on its ``MessageLine`` (``MESSAGE_ID``)."""

    MESSAGE_ID = ""  # the selector of the screen's MessageLine, "#fly-message"

    def message(self, text: str, error: bool = False) -> None:
        """Show the outcome of the last action (workers may finish after the screen is gone)."""
        try:
            line = self.query_one(self.MESSAGE_ID, MessageLine)
        except NoMatches:
            return
        line.error(text) if error else line.info(text)


class SiteTree(DirectoryTree):
    """A directory tree that shows folders and site files only."""

    def filter_paths(self, paths: Iterable[Path]) -> Iterable[Path]:
        return [p for p in paths if not p.name.startswith(".")
                and (p.is_dir() or p.suffix.lower() in SITE_SUFFIXES)]


class FilePicker(ModalScreen[Path | None]):
    """Pick a file: type a path, or walk the tree; enter opens, escape cancels."""

    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, title: str, start: Path, suffixes: tuple[str, ...] = SITE_SUFFIXES) -> None:
        super().__init__()
        self.title_text = title
        self.start = start if start.is_dir() else start.parent
        self.suffixes = suffixes

    def compose(self) -> ComposeResult:
        with Vertical(id="picker"):
            yield Label(self.title_text, id="picker-title")
            yield Input(str(self.start) + "/", placeholder="path to a .geojson or .kml file", id="picker-path",
                        compact=True)
            yield SiteTree(self.start, id="picker-tree")
            with Horizontal(id="picker-buttons"):
                yield Button("Open", id="picker-open", variant="primary", compact=True)
                yield Button("Cancel", id="picker-cancel", compact=True)

    def on_directory_tree_file_selected(self, event: DirectoryTree.FileSelected) -> None:
        self.dismiss(Path(event.path))

    def on_directory_tree_directory_selected(self, event: DirectoryTree.DirectorySelected) -> None:
        self.query_one("#picker-path", Input).value = str(event.path) + "/"

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self._choose(event.value)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "picker-open":
            self._choose(self.query_one("#picker-path", Input).value)
        else:
            self.dismiss(None)

    def _choose(self, text: str) -> None:
        path = Path(text.strip()).expanduser()
        if path.is_dir():
            self.query_one("#picker-tree", SiteTree).path = path
            return
        self.dismiss(path)

    def action_cancel(self) -> None:
        self.dismiss(None)


class Confirm(ModalScreen[bool]):
    """Ask yes or no; ``y``/enter confirms, ``n``/escape declines."""

    BINDINGS = [Binding("y", "answer(True)", "Yes"), Binding("n,escape", "answer(False)", "No")]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="confirm"):
            yield Label(self.question, id="confirm-question")
            with Horizontal(id="confirm-buttons"):
                yield Button("Yes (y)", id="confirm-yes", variant="warning", compact=True)
                yield Button("No (n)", id="confirm-no", compact=True)

    def on_mount(self) -> None:
        self.query_one("#confirm-no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "confirm-yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)
