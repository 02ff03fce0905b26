"""The map: site footprints, standoff buffers, the planned path, photo points and the vehicle's
track, drawn in ENU metres on a braille canvas with north up and one scale on both axes.

``MapLayers`` is plain data built from a site and a mission (``layers_for``); ``render_map``
turns it into rich text of a given size; ``MapCanvas`` is the Textual widget that redraws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from rich.text import Text
from shapely.geometry import Polygon
from textual.reactive import reactive
from textual.widget import Widget

from .braille import BrailleCanvas

Point = tuple[float, float]

STYLE_FOOTPRINT = "bold white"
STYLE_SELECTED = "bold yellow"
STYLE_BUFFER = "red"
STYLE_PATH = "cyan"
STYLE_PHOTO = "bold green"
STYLE_TRACK = "magenta"
STYLE_VEHICLE = "bold magenta"
STYLE_LABEL = "bold yellow"


@dataclass(frozen=True)
class MapLayers:
    """Everything the map can draw, in ENU metres (east, north)."""

    footprints: tuple[tuple[str, tuple[Point, ...]], ...] = ()
    selected: tuple[str, ...] = ()
    buffers: tuple[tuple[Point, ...], ...] = ()
    path: tuple[Point, ...] = ()
    photos: tuple[Point, ...] = ()
    track: tuple[Point, ...] = ()
    vehicle: Point | None = None
    home: Point | None = None

    def points(self) -> list[Point]:
        pts: list[Point] = [p for _, ring in self.footprints for p in ring]
        pts += [p for ring in self.buffers for p in ring]
        pts += list(self.path) + list(self.photos) + list(self.track)
        pts += [p for p in (self.vehicle, self.home) if p is not None]
        return pts


@dataclass(frozen=True)
class MapView:
    """World-to-dot transform: ``scale`` dots per metre, dot (0, 0) at (``east0``, ``north0``)."""

    east0_m: float
    north0_m: float
    dots_per_m: float

    def to_dot(self, east_m: float, north_m: float) -> tuple[float, float]:
        return ((east_m - self.east0_m) * self.dots_per_m, (self.north0_m - north_m) * self.dots_per_m)

    @property
    def metres_per_cell(self) -> float:
        return 2.0 / self.dots_per_m


def fit_view(points: list[Point], width_dots: int, height_dots: int, margin_dots: int = 2) -> MapView:
    """The view that shows all ``points`` centred, same scale east and north.

    The bottom cell row is left free for the scale bar.
    """
    if not points:
        return MapView(-width_dots / 2, height_dots / 2, 1.0)
    if height_dots >= 12:
        height_dots -= 4
    es = [p[0] for p in points]
    ns = [p[1] for p in points]
    span_e = max(max(es) - min(es), 1.0)
    span_n = max(max(ns) - min(ns), 1.0)
    usable_w = max(width_dots - 2 * margin_dots, 1)
    usable_h = max(height_dots - 2 * margin_dots, 1)
    scale = min(usable_w / span_e, usable_h / span_n)
    ce, cn = (max(es) + min(es)) / 2, (max(ns) + min(ns)) / 2  # centre of the drawn area
    return MapView(ce - (width_dots - 1) / 2 / scale, cn + (height_dots - 1) / 2 / scale, scale)


def render_map(layers: MapLayers, width_cells: int, height_cells: int, view: MapView | None = None) -> Text:
    """The layers drawn on a ``width_cells`` x ``height_cells`` braille canvas, with a scale bar."""
    return draw_map(layers, width_cells, height_cells, view).to_text()


def draw_map(layers: MapLayers, width_cells: int, height_cells: int, view: MapView | None = None) -> BrailleCanvas:
    """Like ``render_map`` but returns the canvas (tests count its dots)."""
    canvas = BrailleCanvas(width_cells, height_cells)
    view = view or fit_view(layers.points(), canvas.width_dots, canvas.height_dots)
    for ring in layers.buffers:
        _polyline(canvas, view, ring, STYLE_BUFFER, closed=True)
    for name, ring in layers.footprints:
        style = STYLE_SELECTED if name in layers.selected else STYLE_FOOTPRINT
        _polyline(canvas, view, ring, style, closed=True)
    _polyline(canvas, view, layers.path, STYLE_PATH)
    for p in layers.photos:
        x, y = view.to_dot(*p)
        canvas.dot(round(x), round(y), STYLE_PHOTO)
    _polyline(canvas, view, layers.track, STYLE_TRACK)
    for name, ring in layers.footprints:
        poly = Polygon(ring) if len(ring) >= 3 else None
        if poly is not None and poly.is_valid:
            c = poly.representative_point()
            x, y = view.to_dot(c.x, c.y)
            label = map_label(name, canvas.width_cells)
            # centred on the footprint, moved in so that the whole name stays on the map
            cx = min(max(0, round(x) // 2 - len(label) // 2), max(0, canvas.width_cells - len(label)))
            canvas.char(2 * cx, round(y), label, STYLE_LABEL if name in layers.selected else STYLE_FOOTPRINT)
    if layers.home is not None:
        x, y = view.to_dot(*layers.home)
        canvas.char(round(x), round(y), "H", "bold blue")
    if layers.vehicle is not None:
        x, y = view.to_dot(*layers.vehicle)
        canvas.char(round(x), round(y), "✈", STYLE_VEHICLE)
    _scale_bar(canvas, view)
    return canvas


def map_label(name: str, width_cells: int) -> str:
    """A building's name as the map shows it: whole when the map is wide enough (it was cut to
    six characters), else its head and tail around an ellipsis (``North w…ing``)."""
    limit = max(3, width_cells)
    if len(name) <= limit:
        return name
    head = (limit - 1 + 1) // 2
    return name[:head] + "…" + name[len(name) - (limit - 1 - head):]


def _polyline(canvas: BrailleCanvas, view: MapView, pts, style: str, closed: bool = False) -> None:
    pts = list(pts)
    if closed and len(pts) > 2 and pts[0] != pts[-1]:
        pts.append(pts[0])
    if len(pts) == 1:
        x, y = view.to_dot(*pts[0])
        canvas.dot(round(x), round(y), style)
    for a, b in zip(pts, pts[1:]):
        x0, y0 = view.to_dot(*a)
        x1, y1 = view.to_dot(*b)
        canvas.line(x0, y0, x1, y1, style)


def nice_length_m(max_m: float) -> float:
    """The largest 1-2-5 x 10^k length not above ``max_m`` (for the scale bar)."""
    if max_m <= 0:
        return 0.0
    k = math.floor(math.log10(max_m))
    for f in (5, 2, 1):
        if f * 10 ** k <= max_m:
            return f * 10 ** k
    return 10 ** k


def _scale_bar(canvas: BrailleCanvas, view: MapView) -> None:
    if canvas.width_cells < 12 or canvas.height_cells < 3:
        return
    length_m = nice_length_m(canvas.width_cells / 4 * view.metres_per_cell)
    if length_m <= 0:
        return
    cells = max(1, round(length_m / view.metres_per_cell))
    label = f"{length_m:g} m"
    y = 4 * (canvas.height_cells - 1)
    canvas.char(0, y, "└" + "─" * max(cells - 1, 0) + "┘ " + label, "dim")
    canvas.char(2 * (canvas.width_cells - 1), 0, "N", "dim")


# ---------------------------------------------------------------------------------------------
# building layers from the domain objects


def ring_of(poly) -> tuple[Point, ...]:
    return tuple((float(x), float(y)) for x, y in list(poly.exterior.coords)[:-1])


def layers_for(site=None, selected=(), mission=None, buffer_m: float | None = None,
               track=(), vehicle=None, home=None) -> MapLayers:
    """Map layers from a ``Site``, the selected building names, a ``Mission`` and a vehicle track.

    The standoff buffers are the selected footprints grown by ``buffer_m`` (the planner's
    standoff or clearance), so the operator sees how close the path may come. ``home`` (ENU)
    replaces the mission's home, e.g. with the home the vehicle reports.
    """
    footprints = ()
    buffers = ()
    if site is not None:
        footprints = tuple((b.name, ring_of(b.footprint_enu)) for b in site.buildings.values())
        if buffer_m and buffer_m > 0:
            grown = [site.buildings[n].footprint_enu.buffer(buffer_m, join_style=2)
                     for n in selected if n in site.buildings]
            buffers = tuple(ring_of(g) for g in grown if g.geom_type == "Polygon")
    home_given, home = home, None
    path = photos = ()
    if mission is not None:
        path = tuple((w.east_m, w.north_m) for w in mission.waypoints)
        photos = tuple((w.east_m, w.north_m) for w in mission.waypoints if w.photo)
        if mission.home is not None and mission.home.has_enu:
            home = (float(mission.home.east_m), float(mission.home.north_m))
    if home_given is not None:
        home = (float(home_given[0]), float(home_given[1]))
    return MapLayers(footprints=footprints, selected=tuple(selected), buffers=buffers, path=path,
                     photos=photos, track=tuple(track), vehicle=vehicle, home=home)


class MapCanvas(Widget):
    """A map of ``MapLayers`` that fits the widget; set ``layers`` to redraw."""

    DEFAULT_CSS = """
    MapCanvas { height: 1fr; width: 1fr; min-height: 6; }
    """

    layers: reactive[MapLayers] = reactive(MapLayers, always_update=True)

    def render(self) -> Text:
        w, h = self.content_size.width, self.content_size.height
        if w < 4 or h < 2:
            return Text("")
        if not self.layers.points():
            return Text("(nothing to draw: open a site)", style="dim")
        return render_map(self.layers, w, h)

    def update_layers(self, **changes) -> None:
        """Replace some layers (e.g. ``track=...``) and redraw."""
        self.layers = replace(self.layers, **changes)
