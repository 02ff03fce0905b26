"""The Process and Results screens, driven with Pilot: ingest a rendered flight with its sync
report, run stages with a bar each (a failing one shows its reason, the others run), cancel,
read every parameter and picture, write the report; and the whole flow plan -> fly (simulated
vehicle) -> process (the flight rendered by the synthetic camera) -> results."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from results_fixtures import FAKE_STAGES, make_dataset
from tui_helpers import connect_and_upload, text, wait_for
from uvrsab_gcs.stages import Figure, Stage, StageOutput
from uvrsab_gcs.tui import build_app

SIZE = (80, 24)


@pytest.fixture(autouse=True)
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


class Slow(Stage):
    """Reports progress every 50 ms for 30 s: long enough to be cancelled."""

    name = "slow"
    reads = ("frames",)
    writes = ("slow.json",)

    @dataclass
    class Settings:
        steps: int = 600

    def run(self, ctx):
        for i in range(ctx.settings.steps):
            time.sleep(0.05)
            ctx.progress(i / ctx.settings.steps, f"step {i}")
        ctx.dataset.write_json("slow.json", {}, by=self.name)
        return StageOutput(figures={"steps": Figure(ctx.settings.steps, "", "steps")})


@pytest.fixture(scope="module")
def rendered_flight(tmp_path_factory):
    from simlogs.synthetic import FlightSettings, synthetic_flight

    out = tmp_path_factory.mktemp("flight") / "roof"
    synthetic_flight(None, "roof", ["A", "B"], out,
                     settings=FlightSettings(fps=2, width_px=320, height_px=180, max_frames=60, shadows=False))
    return out


def test_stage_settings_from_the_form():
    from uvrsab_gcs.tui.processing import stage_choices, stage_settings

    class Counted(Stage):
        name = "counted"

        @dataclass
        class Settings:
            sequential_overlap: int = 10  # a count of neighbours, not a fraction
            voxel_m: float = 0.05

    choices, _ = stage_choices("roof", {"counted": Counted()})
    assert stage_settings(choices, {"counted": {"sequential_overlap": "20"}}) == ({"counted": {"sequential_overlap": 20}}, {})
    assert stage_settings(choices, {"counted": {"voxel_m": "0.05"}}) == ({}, {})  # the default: nothing to pass
    _, errors = stage_settings(choices, {"counted": {"voxel_m": "fine"}})
    assert "not a number" in errors["counted.voxel_m"]


def test_capture_of_a_picked_video_comes_from_the_plan():
    from uvrsab_gcs.errors import UserError
    from uvrsab_gcs.tui.processing import capture_for
    from uvrsab_gcs.tui.session import Session, demo_site

    site = demo_site()
    cap = capture_for(Session(site=site, selected=["A", "B"], mode="frontal"), None)
    assert (cap.mode, cap.buildings, cap.site is site) == ("frontal", ["A", "B"], True)
    with pytest.raises(UserError, match="no mission file and no site"):
        capture_for(Session(), None)


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
async def test_results_screen_shows_every_parameter_pictures_and_writes_the_report(tmp_path):
    ds = make_dataset(tmp_path / "ds", "roof", ("distance", "roof_area", "roof_layout", "broken"))
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = ds.root
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        res = app.screen
        assert type(res).__name__ == "ResultsScreen"
        table = res.query_one("#res-table")
        rows = [table.get_row_at(i) for i in range(table.row_count)]
        gap = next(r for r in rows if r[0] == "  gap_m")
        assert gap[1] == "3.015 ± 0.04 m"  # value, uncertainty, unit
        area = next(r for r in rows if r[0] == "  A.area_m2")  # roof_area measures A and B: A's rows say A too
        assert area[1:] == ["318.0 ± 9 m²", "measured", "roof area of A"]
        header = next(r for r in rows if r[0] == "▸ roof_area")
        assert header[1].startswith("ok") and header[3] == "method: segmentation"  # the stage's own method figure
        assert ["  reason", "", "", "ValueError: no facade found in the cloud; fly closer and try again"] in rows
        assert ["▸ broken", "failed", "", ""] in rows
        assert any(r[0] == "▸ screening" for r in rows)
        pounding = next(r for r in rows if r[0] == "  A / B: pounding (IS 1893)")
        assert pounding[1] == "3.015 m (≥ 0.42 m)" and "IS 1893 (Part 1):2016 cl. 7.11.3" in pounding[3]
        assert "failed: broken" in text(res, "#res-message")
        await pilot.press("n")
        await pilot.pause(0.2)
        assert "1/4" in text(res, "#res-caption")  # the first n shows the first picture
        assert res.query_one("#res-picture").path == Path(res.pictures[0][1])  # and the counter says so
        await pilot.press("n")
        await pilot.pause(0.2)
        assert "2/4" in text(res, "#res-caption") and res.query_one("#res-picture").path == Path(res.pictures[1][1])
        await pilot.press("w")
        await wait_for(pilot, lambda: res.report_path is not None, 30, "the report")
        assert res.report_path == ds.root / "report.html" and res.report_path.exists()
        assert str(res.report_path) in text(res, "#res-message")
        # another dataset typed in: opened, a bad one named with the reason
        await pilot.press("o")
        res.query_one("#res-dataset").value = str(tmp_path / "nowhere")
        await pilot.press("enter")
        await pilot.pause(0.2)
        assert "not a flight dataset" in text(res, "#res-message")


@pytest.mark.slow
@pytest.mark.flight
async def test_process_ingests_runs_stages_and_a_failure_does_not_stop_the_rest(tmp_path, rendered_flight):
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {n: FAKE_STAGES[n] for n in ("distance", "roof_area", "broken")}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        proc = app.screen
        assert type(proc).__name__ == "ProcessScreen"
        await pilot.press("ctrl+r")  # nothing picked yet: says what to do
        await pilot.pause(0.1)
        assert "pick the video" in text(proc, "#proc-message")
        proc.query_one("#proc-video").value = str(rendered_flight / "video.mp4")
        proc.query_one("#proc-log").value = str(rendered_flight / "nothing.tlog")
        await pilot.press("escape", "i")  # out of the path field: the letter keys work
        await pilot.pause(0.1)
        assert "flight log not found" in text(proc, "#proc-message")
        proc.query_one("#proc-log").value = str(rendered_flight / "flight.tlog")
        proc.query_one("#proc-mission").value = str(rendered_flight / "mission.json")
        await pilot.press("i")
        await wait_for(pilot, lambda: not proc.running and proc.result is not None, 120, "the ingest")
        assert "offset" in text(proc, "#proc-sync") and "confidence" in text(proc, "#proc-sync")
        dataset = Path(proc.query_one("#proc-dataset").value)
        assert (dataset / "manifest.json").is_file() and dataset == Path("datasets/video")
        # a setting typed wrong is refused with its reason before anything runs
        proc.query_one("#set-distance-slice_m").value = "wide"
        await pilot.press("ctrl+r")
        await pilot.pause(0.1)
        assert "distance.slice_m" in text(proc, "#proc-message") and "not a number" in text(proc, "#proc-message")
        proc.query_one("#set-distance-slice_m").value = "0.25"
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: not proc.running and proc.result.stages, 60, "the stages")
        assert "FAILED: ValueError: no facade found" in text(proc, "#row-broken .row-status")
        assert text(proc, "#row-distance .row-status") == "ok" and text(proc, "#row-roof_area .row-status") == "ok"
        assert proc.result.stages["distance"]["settings"] == {"slice_m": 0.25}
        assert "2 stage(s) ok, 1 failed (broken)" in text(proc, "#proc-message")
        await pilot.press("v")
        await pilot.pause(0.3)
        res = app.screen
        assert type(res).__name__ == "ResultsScreen" and Path(res.dataset.root) == dataset
        assert res.query_one("#res-table").row_count > 10


@pytest.mark.slow
async def test_process_run_is_cancellable(tmp_path):
    ds = make_dataset(tmp_path / "ds", "roof", (), run=False)
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {"slow": Slow(), "distance": FAKE_STAGES["distance"]}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        proc = app.screen
        proc.query_one("#proc-dataset").value = str(ds.root)  # an existing dataset: analysed again
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: "step" in text(proc, "#row-slow .row-status"), 20, "the slow stage")
        await pilot.press("x")
        await wait_for(pilot, lambda: not proc.running, 10, "the cancel")
        assert "cancelled" in text(proc, "#proc-message")
        assert text(proc, "#row-slow .row-status") == "stopped" and text(proc, "#row-distance .row-status") == "not run"
    assert "slow" not in ds.read_results()["stages"] and not ds.has("slow.json")


@pytest.mark.slow
@pytest.mark.flight
async def test_plan_fly_process_results_with_the_simulated_vehicle(tmp_path):
    from uvrsab_gcs.tui.sim import start_sim, stop_sim

    truth = tmp_path / "flights" / "sim-vehicle-truth.npz"
    truth.parent.mkdir(parents=True)
    proc_handle, url = start_sim(40.0, truth_path=truth)
    try:
        app = build_app(demo=True, url=url, sim_url=url, sim_process=proc_handle, tlog_dir=tmp_path / "flights")
        app.sim_truth_path = truth
        app.render_size, app.render_fps = (320, 180), 1.0
        app.installed_stages = {n: FAKE_STAGES[n] for n in ("roof_area", "roof_layout")}
        async with app.run_test(size=SIZE) as pilot:
            fly = await connect_and_upload(pilot, app, plan_s=30, health_s=40)
            await wait_for(pilot, lambda: fly.uploaded is not None, 30, "the upload")
            await pilot.press("s", "y")
            await wait_for(pilot, lambda: fly.mission_done, 120, "the end of the mission")
            await wait_for(pilot, lambda: fly.recorded_path is not None, 20, "the recording")
            await pilot.press("f5")
            await pilot.pause(0.3)
            proc = app.screen
            assert str(fly.recorded_path.name) in text(proc, "#proc-source")
            await pilot.press("ctrl+l")
            await wait_for(pilot, lambda: proc.rendered is not None, 180, "the render of the flight")
            assert truth.exists()  # rendered along the vehicle's true path
            await pilot.press("ctrl+r")
            await wait_for(pilot, lambda: not proc.running and proc.result is not None, 180, "the processing")
            assert proc.result.ingested["frames_kept"] > 10
            assert "stage(s) ok" in text(proc, "#proc-message")
            await pilot.press("f6")
            await pilot.pause(0.3)
            res = app.screen
            assert res.dataset is not None and res.query_one("#res-table").row_count > 3
    finally:
        stop_sim(proc_handle)


async def test_pictures_through_textual_image_when_the_terminal_shows_graphics(tmp_path, monkeypatch):
    from textual_image.widget import HalfcellImage

    from uvrsab_gcs.tui import pictures

    monkeypatch.setattr(pictures, "_GRAPHICS", HalfcellImage)  # as prepare() picks TGP or sixel in such a terminal
    ds = make_dataset(tmp_path / "ds", "roof", ("distance",))
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = ds.root
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        await pilot.press("n")
        await pilot.pause(0.3)
        shown = list(app.screen.query(HalfcellImage))
        assert len(shown) == 1 and not app.screen.query_one("#res-picture").display
        await pilot.press("n")
        await pilot.pause(0.3)
        assert len(list(app.screen.query(HalfcellImage))) == 1  # the previous picture's widget is replaced


def _record_actions(screen, fired: list) -> list[str]:
    """Replace the screen's single-letter actions by recorders; the letters bound."""
    letters = []
    for b in screen.BINDINGS:
        keys = [k for k in b.key.split(",") if len(k) == 1 and k.isalpha()]
        if not keys or b.action.startswith("app."):
            continue
        letters += keys
        name = b.action.split("(")[0]
        setattr(screen, f"action_{name}", lambda *a, n=name: fired.append(n))
    return sorted(set(letters))


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
async def test_process_focuses_the_video_field_and_no_letter_key_fires_in_a_field(tmp_path):
    """Issue 26: on Process the path fields were not focused, so typing a path fired the screen's
    keys ("f" took the last flight, "v" jumped to Results). Now the video field has the focus on
    entry; and on every screen a letter typed in a text field goes into the field."""
    from textual.widgets import Input

    from uvrsab_gcs.tui.app import SCREEN_NAMES

    flights = tmp_path / "flights"
    flights.mkdir()
    (flights / "flight-20260101-000000.tlog").write_bytes(b"")  # "f" would take it
    app = build_app(demo=True, start_screen="process", tlog_dir=flights)
    app.installed_stages = {"distance": FAKE_STAGES["distance"]}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.2)
        proc = app.screen
        assert app.focused is proc.query_one("#proc-video")
        await pilot.press(*"fvrix.mp4")
        assert type(app.screen).__name__ == "ProcessScreen"
        assert proc.query_one("#proc-video").value == "fvrix.mp4" and proc.query_one("#proc-log").value == ""
        await pilot.press("enter")  # on to the next field
        assert app.focused is proc.query_one("#proc-log")
        for mode in SCREEN_NAMES:
            app.switch_mode(mode)
            await pilot.pause(0.1)
            screen, fired = app.screen, []
            letters = _record_actions(screen, fired)
            fields = [w for w in screen.query(Input) if w.focusable and w.display][:2]
            assert fields, mode
            for field in fields:
                field.focus()
                field.value = ""
                await pilot.press(*letters)
                assert field.value == "".join(letters), (mode, field.id)
            assert fired == [], (mode, fired)
            assert type(app.screen).__name__.lower().startswith(mode), mode


@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
async def test_f5_right_after_f4_shows_process_while_the_stages_are_found(tmp_path, monkeypatch):
    """Issue 26: F5 right after F4 looked ignored: the Process screen imported every plugin in its
    on_mount (1.5 s on this box) with the screen frozen, so a second F5 was pressed. The stages
    are found in a thread now (and prefetched after start): the screen comes without waiting."""
    from uvrsab_gcs.tui import processing

    def slow_choices(mode, installed=None):
        time.sleep(3.0)  # importing the installed plugins (1.5 s on an idle 2-core box)
        return [processing.StageChoice("distance", "", True, [])], {}

    monkeypatch.setattr(processing, "stage_choices", slow_choices)
    app = build_app(demo=True, start_screen="plan", tlog_dir=tmp_path / "flights")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.2)
        await pilot.press("f4")
        await pilot.pause(0.1)
        t0 = time.monotonic()
        await pilot.press("f5")
        await pilot.pause(0.1)
        shown_after_s = time.monotonic() - t0
        proc = app.screen
        assert type(proc).__name__ == "ProcessScreen"
        assert shown_after_s < 2.5, shown_after_s  # switching itself: 0.2 s idle, 1.2 s at load 8
        assert not proc.stages_loaded and "finding the installed stages" in str(
            proc.query_one("#proc-stages").get_option_at_index(0).prompt)
        await wait_for(pilot, lambda: proc.stages_loaded, 10, "the stages")
        assert proc._chosen() == ["distance"]


async def test_process_estimates_each_stage_then_shows_elapsed_and_remaining(tmp_path):
    """Issue 26: no time estimate on Process (a 1280x720 roof flight took 13 minutes). Before a run:
    each stage's estimate from the frames and their size (s per frame-megapixel, the README's or
    this machine's past runs); while running: elapsed and remaining; after: the run is recorded."""
    import json

    from uvrsab_gcs.tui import estimate

    ds = make_dataset(tmp_path / "ds", "roof", (), run=False)
    work = estimate.dataset_workload(ds.root)
    assert (work.frames, work.width_px, work.height_px) == (6, 64, 36)
    history = estimate.history_path()
    history.parent.mkdir(parents=True, exist_ok=True)
    history.write_text(json.dumps({"slow": [{"frame_mp": 0.01, "wall_s": 100.0}]}))  # 10000 s per frame-MP
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {"slow": Slow(), "distance": FAKE_STAGES["distance"]}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        proc = app.screen
        assert "pick a video" in text(proc, "#proc-estimate")
        proc.query_one("#proc-dataset").value = str(ds.root)
        await wait_for(pilot, lambda: "frames" in text(proc, "#proc-estimate"), 5, "the estimate")
        shown = text(proc, "#proc-estimate")
        slow_s = 10000 * work.frame_mp  # 138 s
        distance_s = estimate.DEFAULT_S_PER_FRAME_MP["distance"] * work.frame_mp
        assert f"slow: {estimate.clock(slow_s)}" in shown and f"distance: {estimate.clock(distance_s)}" in shown
        assert f"estimate {estimate.clock(slow_s + distance_s)} for 6 frames at 64x36" in shown
        assert "1 past run" in shown and "README" in shown
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: "left" in text(proc, "#row-slow .row-status")
                       and "left" in text(proc, "#proc-estimate"), 20, "the time left")
        row = text(proc, "#row-slow .row-status")  # "0:01, ~2:17 left · step 3" (from the progress later)
        assert row.startswith("0:0") and "step" in row
        assert "elapsed 0:0" in text(proc, "#proc-estimate") and "left" in text(proc, "#proc-estimate")
        await pilot.press("x")
        await wait_for(pilot, lambda: not proc.running, 10, "the cancel")
        # a finished stage's wall time is kept for the next estimate
        proc.query_one("#proc-stages").deselect("slow")
        await pilot.pause(0.2)
        await pilot.press("ctrl+r")  # a second run: its rows replace the first run's (DuplicateIds before)
        await wait_for(pilot, lambda: not proc.running, 30, "the distance stage")
    runs = estimate.load_history()["distance"]
    assert len(runs) == 1 and runs[0]["frames"] == 6 and runs[0]["frame_mp"] == round(work.frame_mp, 3)


def _screen_text(app) -> str:
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())


async def _table_columns(pilot, table) -> list[str]:
    """What each column of a DataTable shows, scrolled through from top to bottom: the text of
    its cells' lines (wrapped ones joined), spaces collapsed."""
    import re

    spans, x = [], 0
    for col in table.ordered_columns:
        w = col.get_render_width(table)
        spans.append((x, x + w))
        x += w
    lines: dict[int, str] = {}
    header = table.header_height
    view = table.scrollable_content_region.height - header
    y = 0
    while True:
        table.scroll_to(y=y, animate=False)
        await pilot.pause()
        top = round(table.scroll_y)
        for i in range(header, header + view):
            lines[top + i - header] = table.render_line(i).text
        if top + view >= table.virtual_size.height - header:
            break
        y = top + view
    ordered = [lines[k] for k in sorted(lines)]
    return [re.sub(r"\s+", " ", " ".join(line[a:b] for line in ordered)) for a, b in spans]


@pytest.mark.parametrize("size", [(80, 24), (100, 30)])
async def test_results_text_is_whole_at_80_and_100_columns(tmp_path, size):
    """Issue 26: at 80 to 100 columns the Results table cut its text: the method column,
    "plan irregularity (re-en" twice without the building, "pounding (FEMA P-154 sty". Every cell
    of every row, rendered and scrolled through, is now there whole (cells wrap)."""
    import re

    from uvrsab_gcs.report import build_report
    from uvrsab_gcs.tui.screens.results import table_rows

    ds = make_dataset(tmp_path / "ds", "roof", ("distance", "roof_area", "roof_layout", "broken"))
    rows = table_rows(build_report(ds))
    labels = [r[0].strip() for r in rows]
    assert {"A: plan irregularity (re-entrant corner), IS 1893", "A: plan irregularity (re-entrant corner), FEMA P-154",
            "B: plan irregularity (re-entrant corner), IS 1893", "A / B: pounding (FEMA P-154 style)"} <= set(labels)
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = ds.root
    async with app.run_test(size=size) as pilot:
        await pilot.pause(0.3)
        table = app.screen.query_one("#res-table")
        assert sum(c.get_render_width(table) for c in table.ordered_columns) <= size[0]
        shown = await _table_columns(pilot, table)
        for row in rows:
            for col, cell in zip(shown, row):
                cell = re.sub(r"\s+", " ", cell).strip()
                assert cell in col, (size, cell)


@pytest.mark.parametrize("size", [(80, 24), (100, 30)])
async def test_map_labels_and_the_mission_file_name_are_whole(tmp_path, size):
    """Issue 26: map labels were cut to six characters and the Plan screen's mission file name
    to what fits beside its label ("missions/demo-roo")."""
    import json

    from simlogs.demo_site import demo_site_geojson

    site = demo_site_geojson()
    names = {"A": "Library", "B": "Gymnasium", "C": "Workshops"}
    for f in site["features"]:
        if f["properties"].get("name") in names:
            f["properties"]["name"] = names[f["properties"]["name"]]
    path = tmp_path / "campus.geojson"
    path.write_text(json.dumps(site))
    app = build_app(site_path=path, start_screen="plan")
    async with app.run_test(size=size) as pilot:
        await wait_for(pilot, lambda: app.session.mission is not None, 30, "the plan")
        await pilot.pause(0.2)
        screen = _screen_text(app)
        assert "missions/campus-roof.json" in screen
        app.switch_mode("site")
        await pilot.pause(0.3)
        screen = _screen_text(app)
        for name in names.values():
            assert name in screen, (size, name)


async def test_results_show_each_figures_provenance_and_mark_a_simulated_flight(tmp_path):
    """Issue 26: the Results screen says where each figure comes from (measured, map, assumed,
    simulated, with its source), and a simulated flight carries a visible banner."""
    from uvrsab_gcs.stages import Figure, StageOutput, run_stages

    class Mixed(Stage):
        name = "mixed"
        reads = ("frames",)
        writes = ("mixed.json",)

        def run(self, ctx):
            ctx.dataset.write_json("mixed.json", {}, by=self.name)
            return StageOutput(figures={
                "gap_m": Figure(3.0, "m", "gap", provenance="measured"),
                "height_m": Figure(12.0, "m", "roof height", provenance="map", source="site file height_m"),
                "storey_m": Figure(3.0, "m", "storey height", provenance="assumed", source="3 m a storey")})

    real = make_dataset(tmp_path / "real", "roof", (), run=False)
    run_stages(real, None, stages={"mixed": Mixed()})
    app = build_app(demo=True, start_screen="results")
    app.session.dataset_dir = real.root
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        res = app.screen
        table = res.query_one("#res-table")
        rows = {r[0].strip(): r for r in (table.get_row_at(i) for i in range(table.row_count))}
        assert rows["gap_m"][2] == "measured"
        assert rows["height_m"][2] == "map" and "site file height_m" in rows["height_m"][3]
        assert rows["storey_m"][2] == "assumed" and "3 m a storey" in rows["storey_m"][3]
        assert not res.query_one("#res-banner").display
        sim = make_dataset(tmp_path / "sim", "roof", (), run=False)
        sim.update_capture({"simulated": "rendered by simlogs.synthetic"})
        run_stages(sim, None, stages={"mixed": Mixed()})
        res.load(sim.root)
        await pilot.pause(0.2)
        rows = {r[0].strip(): r for r in (table.get_row_at(i) for i in range(table.row_count))}
        assert rows["gap_m"][2] == "simulated" and rows["height_m"][2] == "map"
        banner = res.query_one("#res-banner")
        assert banner.display and "SIMULATED" in str(banner.render())
        assert "SIMULATED" in _screen_text(app)
