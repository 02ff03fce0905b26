"""Pictures in the terminal: textual-image (Kitty graphics protocol or sixel) where the terminal
speaks one, else a half-block rendering (two pixels a cell: ``▀`` in the top colour on the bottom
colour), which every colour terminal shows and which is the same in every run."""

from __future__ import annotations

from pathlib import Path

from rich.style import Style
from rich.text import Text
from textual.widgets import Static

_GRAPHICS = None  # the textual-image widget class when the terminal shows real pictures


def prepare() -> None:
    """Probe the terminal once, before the app starts (textual-image cannot ask it afterwards)."""
    global _GRAPHICS
    try:
        from textual_image.renderable import Image as Auto
        from textual_image.renderable.halfcell import Image as Halfcell
        from textual_image.renderable.unicode import Image as Unicode
        from textual_image.widget import Image as Widget
    except Exception:  # not installed, or no terminal to ask
        _GRAPHICS = None
        return
    _GRAPHICS = None if Auto in (Halfcell, Unicode) else Widget


def graphics_widget():
    """The textual-image widget class, or None (half-block rendering)."""
    return _GRAPHICS


def halfblock(path: str | Path, width_cells: int, height_cells: int) -> Text:
    """The picture fitted into ``width_cells`` x ``height_cells`` (aspect kept) as half blocks."""
    from PIL import Image

    width_cells, height_cells = max(width_cells, 4), max(height_cells, 2)
    with Image.open(path) as im:
        im = im.convert("RGB")
        scale = min(width_cells / im.width, 2 * height_cells / im.height)
        w, h = max(1, int(im.width * scale)), max(2, int(im.height * scale))
        h += h % 2
        px = im.resize((w, h), Image.BILINEAR).load()
    text = Text(no_wrap=True, overflow="crop")
    for y in range(0, h, 2):
        for x in range(w):
            top, bottom = px[x, y], px[x, y + 1]
            text.append("▀", Style(color=f"#{top[0]:02x}{top[1]:02x}{top[2]:02x}",
                                   bgcolor=f"#{bottom[0]:02x}{bottom[1]:02x}{bottom[2]:02x}"))
        if y + 2 < h:
            text.append("\n")
    return text


class HalfBlockPicture(Static):
    """A picture file drawn with half blocks, redrawn to fit when the widget is resized."""

    DEFAULT_CSS = "HalfBlockPicture { width: 1fr; height: 1fr; }"

    def __init__(self, path: str | Path | None = None, **kwargs) -> None:
        super().__init__("", **kwargs)
        self.path = Path(path) if path else None

    def show(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self._draw()

    def on_resize(self) -> None:
        self._draw()

    def _draw(self) -> None:
        if self.path is None or not self.path.is_file():
            self.update("no picture")
            return
        w, h = self.size.width or 40, self.size.height or 12
        try:
            self.update(halfblock(self.path, w, h))
        except OSError as exc:
            self.update(f"cannot show {self.path.name}: {exc}")
