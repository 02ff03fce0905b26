"""A braille dot canvas: 2x4 dots per terminal cell, one colour per cell.

Plain data in, ``rich.text.Text`` out, so the map widget and the tests share one renderer.
A braille dot is about as wide as it is tall in a normal terminal font (a cell is roughly
twice as tall as it is wide and holds 2x4 dots), so metres map to dots with one scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rich.text import Text

# dot bit for (column 0..1, row 0..3) inside a cell, Unicode braille order
_DOT_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_BRAILLE_BASE = 0x2800


@dataclass
class BrailleCanvas:
    """``width_cells`` x ``height_cells`` terminal cells; dot (0, 0) is the top-left."""

    width_cells: int
    height_cells: int
    _bits: list[list[int]] = field(init=False, repr=False)
    _styles: list[list[str | None]] = field(init=False, repr=False)
    _chars: dict[tuple[int, int], tuple[str, str | None]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.width_cells = max(1, int(self.width_cells))
        self.height_cells = max(1, int(self.height_cells))
        self._bits = [[0] * self.width_cells for _ in range(self.height_cells)]
        self._styles = [[None] * self.width_cells for _ in range(self.height_cells)]
        self._chars = {}

    @property
    def width_dots(self) -> int:
        return 2 * self.width_cells

    @property
    def height_dots(self) -> int:
        return 4 * self.height_cells

    def dot(self, x: int, y: int, style: str | None = None) -> None:
        """Set the dot at column ``x``, row ``y`` (ignored outside the canvas)."""
        if not (0 <= x < self.width_dots and 0 <= y < self.height_dots):
            return
        cx, cy = x // 2, y // 4
        self._bits[cy][cx] |= _DOT_BITS[y % 4][x % 2]
        if style is not None:
            self._styles[cy][cx] = style

    def line(self, x0: float, y0: float, x1: float, y1: float, style: str | None = None) -> None:
        """A straight line between two dot positions (Bresenham on rounded ends)."""
        ix0, iy0, ix1, iy1 = round(x0), round(y0), round(x1), round(y1)
        # clip absurdly long lines cheaply: skip if both ends are far outside on one side
        w, h = self.width_dots, self.height_dots
        if (ix0 < 0 and ix1 < 0) or (iy0 < 0 and iy1 < 0) or (ix0 >= w and ix1 >= w) or (iy0 >= h and iy1 >= h):
            return
        dx, dy = abs(ix1 - ix0), -abs(iy1 - iy0)
        sx, sy = (1 if ix0 < ix1 else -1), (1 if iy0 < iy1 else -1)
        err = dx + dy
        steps = 0
        limit = 4 * (w + h) + dx - dy
        while True:
            self.dot(ix0, iy0, style)
            if (ix0 == ix1 and iy0 == iy1) or steps > limit:
                return
            steps += 1
            e2 = 2 * err
            if e2 >= dy:
                err += dy
                ix0 += sx
            if e2 <= dx:
                err += dx
                iy0 += sy

    def char(self, x: int, y: int, text: str, style: str | None = None) -> None:
        """Put literal characters at the cell holding dot (``x``, ``y``); they hide the dots there."""
        cx, cy = x // 2, y // 4
        for i, ch in enumerate(text):
            if 0 <= cx + i < self.width_cells and 0 <= cy < self.height_cells:
                self._chars[(cx + i, cy)] = (ch, style)

    def dots_set(self) -> int:
        """How many dots are set (for tests and sanity checks)."""
        return sum(bin(b).count("1") for row in self._bits for b in row)

    def cell_style(self, cx: int, cy: int) -> str | None:
        return self._styles[cy][cx]

    def rows(self) -> list[str]:
        """The canvas as plain strings, one per cell row."""
        out = []
        for cy in range(self.height_cells):
            row = []
            for cx in range(self.width_cells):
                if (cx, cy) in self._chars:
                    row.append(self._chars[(cx, cy)][0])
                else:
                    bits = self._bits[cy][cx]
                    row.append(chr(_BRAILLE_BASE + bits) if bits else " ")
            out.append("".join(row))
        return out

    def to_text(self) -> Text:
        """The canvas as styled rich text (runs of one style are merged)."""
        text = Text(no_wrap=True, overflow="crop")
        plain = self.rows()
        for cy, line in enumerate(plain):
            run_style: str | None = None
            run = []
            for cx, ch in enumerate(line):
                style = self._chars[(cx, cy)][1] if (cx, cy) in self._chars else self._styles[cy][cx]
                if ch == " ":
                    style = None
                if style != run_style and run:
                    text.append("".join(run), run_style or "")
                    run = []
                run_style = style
                run.append(ch)
            if run:
                text.append("".join(run), run_style or "")
            if cy < len(plain) - 1:
                text.append("\n")
        return text
