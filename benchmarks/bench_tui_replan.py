"""Plan-screen responsiveness: time from an edit in the form to the new summary on the screen,
against the baseline of calling ``missions.plan.plan_mission`` directly with the same settings.

    .venv/bin/python benchmarks/bench_tui_replan.py [--edits 5]

The TUI waits ``DEBOUNCE_S`` after the last keystroke before it plans (so typing "12.5" plans
once), then plans in a worker thread and redraws the map and summary; the goal is a redraw
within a fraction of a second of an edit. Run at 80x24, headless (Textual's test driver).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import tempfile
import time

from missions.plan import plan_mission
from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.tui import build_app
from uvrsab_gcs.tui.screens.plan import DEBOUNCE_S
from uvrsab_gcs.tui.session import demo_site

EDITS = {"roof": ("height_above_roof_m", ["14", "16", "18", "20", "22", "24", "26", "28"]),
         "frontal": ("standoff_m", ["7", "9", "10", "11", "12", "6", "8", "13"]),
         "in-between": ("front_overlap", ["0.85", "0.8", "0.88", "0.9", "0.82", "0.86", "0.84", "0.87"])}


def baseline_s(mode: str, field: str, values: list[str]) -> list[float]:
    site, cam = demo_site(), load_camera("mavic_mini")
    out = []
    for v in values:
        t0 = time.perf_counter()
        plan_mission(site, mode, ["A", "B"], cam, {field: v})
        out.append(time.perf_counter() - t0)
    return out


async def tui_s(mode: str, field: str, values: list[str]) -> list[float]:
    app = build_app(demo=True)
    app.session.mode = mode
    out = []
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        while not (screen.shown_generation == screen.generation and app.session.mission is not None):
            await pilot.pause(0.01)
        for v in values:
            inp = screen.field_input(field)
            t0 = time.perf_counter()
            inp.value = v  # one edit (as a paste or the last keystroke)
            while True:
                await asyncio.sleep(0.002)
                m = app.session.mission
                if screen.shown_generation == screen.generation and m is not None and \
                        str(m.settings.get(field)) in (v, str(float(v))):
                    break
            out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edits", type=int, default=5)
    args = ap.parse_args()
    os.environ.setdefault("UVRSAB_CONFIG_DIR", tempfile.mkdtemp())
    print(f"debounce {DEBOUNCE_S * 1000:.0f} ms; median of {args.edits} edits on the demo pair A+B")
    print(f"{'mode':<12} {'plan_mission ms':>16} {'edit->redraw ms':>16} {'max ms':>8}")
    for mode, (field, values) in EDITS.items():
        values = values[: args.edits]
        base = baseline_s(mode, field, values)
        tui = asyncio.run(tui_s(mode, field, values))
        print(f"{mode:<12} {statistics.median(base) * 1000:>16.1f} {statistics.median(tui) * 1000:>16.1f} "
              f"{max(tui) * 1000:>8.1f}")


if __name__ == "__main__":
    main()
