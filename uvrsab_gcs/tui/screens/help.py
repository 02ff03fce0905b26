"""The help screen: what each screen does and its keys."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Markdown

HELP_TEXT = """\
# uvrsab ground station

**Close this help with escape, q or F1.** Scroll with the arrows or page up/down.

Plan a capture flight for one building or an adjacent pair, fly it, watch it.

**F2 Site** — open a site file (`o`: file picker; GeoJSON or KML footprints with `height_m`).
Move with the arrows, **space/enter** (or a second click on a row) selects a building (two at
most: an adjacent pair).

**F3 Plan** — pick the mode with **ctrl+t** or the tabs (click, or left/right on them): *Roof* (nadir lawnmower over the roof),
*Frontal* (a vertical grid facing both facades), *In-between* (flying the gap).
Edit the form: the summary and the map redraw as you type; a red field says why it is wrong.
Choices (camera, capture, trigger...) open with enter. Violations are listed in red and
block upload; their message says what to change. **ctrl+s** saves the mission file named at the
bottom left (by default in a `missions/` folder beside the site file), **ctrl+o** loads one,
**ctrl+e** exports QGC `.plan`, WPL `.waypoints` and `.kml` next to it; the path is shown.

**F4 Fly** — connection URL (remembered; with `--sim` the built-in simulated vehicle's),
**c** connects, **u** uploads the plan (progress, then read back and compared), **s** start,
**p** hold (pause; **p** again or **r** resumes), **t** return to launch, **l** land; each asks
to confirm (**y**/**n**). The HUD shows altitude, speed, battery, GPS, mode and item
i of N; the map draws the vehicle's track over the planned path. Everything the vehicle sends
is recorded to a `.tlog` under `flights/` from connection until the mission has landed.
A replayed flight (`uvrsab sim replay LOG --connect URL`) shows on the same screen.

**F5 Process** — the cursor is in the video field: type a video, **enter**, its log (`.tlog`,
`.ulg`, `.bin`, DJI `.SRT`, CSV), **enter**, optionally its `mission.json`; letters typed in a
field stay in the field. **ctrl+l** takes the flight just flown (with `--sim` its video is
rendered by the synthetic camera along the vehicle's true path); **ctrl+r** runs. **escape**
leaves the fields for the stage list, where **f** (flight just flown), **i** (ingest: progress,
then the sync report: offset, confidence, method), **r** (run) and **v** (results) work too.
Choose stages with **space** (installed plugins, third-party ones too), edit the highlighted
stage's settings below the list. Before a run the screen estimates each stage's time from the
frames and their size (seconds per frame-megapixel, from the README's measurements and then
from this machine's past runs); while running, each bar shows the time spent and the time left;
**x** cancels; a failed stage shows its reason and the others still run.

**F6 Results** — every parameter with unit, 1-sigma uncertainty, where it comes from (*measured*,
*map*, *assumed*, or *simulated*: measured on a simulated flight, which a banner also says) and
method, grouped by stage, and the indicative screening indicators; **t** switches to the pictures (**n** next, **b** back);
**w** writes the report (HTML, JSON, CSV) and shows its path; **o** opens another dataset.

**F1** or **?** this help · **ctrl+p** command palette · **ctrl+q** quit · the mouse works too.

Map: white footprints (selected yellow), red standoff buffers, cyan path, green photo points,
magenta vehicle track, **H** home, **✈** the vehicle; the bar at the bottom left is the scale.
"""


class HelpScreen(ModalScreen[None]):
    """Keys and workflow; escape or q closes it."""

    BINDINGS = [Binding("escape,q,f1,question_mark", "close", "Close")]

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help"):
            yield Markdown(HELP_TEXT)

    def action_close(self) -> None:
        self.dismiss(None)
