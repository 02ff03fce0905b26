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
        area = next(r for r in rows if r[0] == "  area_m2")
        assert area[1:] == ["318.0 ± 9 m²", "roof area of A"]
        header = next(r for r in rows if r[0] == "▸ roof_area")
        assert header[1].startswith("ok") and header[2] == "method: segmentation"  # the stage's own method figure
        assert ["  reason", "", "ValueError: no facade found in the cloud; fly closer and try again"] in rows
        assert ["▸ broken", "failed", ""] in rows
        assert any(r[0] == "▸ screening" for r in rows)
        pounding = next(r for r in rows if r[0] == "  pounding (IS 1893) A / B")
        assert pounding[1] == "3.015 m (≥ 0.42 m)" and "IS 1893 (Part 1):2016 cl. 7.11.3" in pounding[2]
        assert "failed: broken" in text(res, "#res-message")
        await pilot.press("n")
        await pilot.pause(0.2)
        assert "2/4" in text(res, "#res-caption")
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
async def test_process_ingests_runs_stages_and_a_failure_does_not_stop_the_rest(tmp_path, rendered_flight):
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {n: FAKE_STAGES[n] for n in ("distance", "roof_area", "broken")}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause(0.3)
        proc = app.screen
        assert type(proc).__name__ == "ProcessScreen"
        await pilot.press("r")  # nothing picked yet: says what to do
        await pilot.pause(0.1)
        assert "pick the video" in text(proc, "#proc-message")
        proc.query_one("#proc-video").value = str(rendered_flight / "video.mp4")
        proc.query_one("#proc-log").value = str(rendered_flight / "nothing.tlog")
        await pilot.press("i")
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
        await pilot.press("r")
        await pilot.pause(0.1)
        assert "distance.slice_m" in text(proc, "#proc-message") and "not a number" in text(proc, "#proc-message")
        proc.query_one("#set-distance-slice_m").value = "0.25"
        await pilot.press("r")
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
        await pilot.press("r")
        await wait_for(pilot, lambda: "step" in text(proc, "#row-slow .row-status"), 20, "the slow stage")
        await pilot.press("x")
        await wait_for(pilot, lambda: not proc.running, 10, "the cancel")
        assert "cancelled" in text(proc, "#proc-message")
        assert text(proc, "#row-slow .row-status") == "stopped" and text(proc, "#row-distance .row-status") == "not run"
    assert "slow" not in ds.read_results()["stages"] and not ds.has("slow.json")


@pytest.mark.slow
async def test_plan_fly_process_results_with_the_simulated_vehicle(tmp_path):
    from uvrsab_gcs.tui.sim import start_sim, stop_sim

    truth = tmp_path / "flights" / "sim-vehicle-truth.npz"
    truth.parent.mkdir(parents=True)
    proc_handle, url = start_sim(40.0, truth_path=truth)
    try:
        app = build_app(demo=True, url=url, sim_url=url, sim_process=proc_handle, tlog_dir=tmp_path / "flights")
        app.sim_truth_path = truth
        app.render_size, app.render_fps = (320, 180), 2.0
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
            await pilot.press("f")
            await wait_for(pilot, lambda: proc.rendered is not None, 180, "the render of the flight")
            assert truth.exists()  # rendered along the vehicle's true path
            await pilot.press("r")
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
