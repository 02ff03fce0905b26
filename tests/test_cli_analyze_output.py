"""What ``uvrsab analyze`` and ``uvrsab ingest`` print (issue 26): figures rounded by unit, each
figure's provenance and source when it is not measured, the stages that do not apply to the
capture, a missing folder called missing, and one line saying what Ctrl-C kept."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

import uvrsab_gcs.commands.analysis as analysis
import uvrsab_gcs.stages as stages_mod
from results_fixtures import StandIn, make_dataset
from uvrsab_gcs.cli import main
from uvrsab_gcs.stages import Figure, StageOutput

OCCUPANCY = 0.8366934246327118


class Gap(StandIn):
    name = "gap"
    description = "a stand-in gap stage"
    writes = ("gap.json",)

    @dataclass
    class Settings:
        pass

    def run(self, ctx):
        ctx.dataset.write_json("gap.json", {"gap_m": 2.99123456}, by=self.name)
        return StageOutput(figures={
            "gap_m": Figure(2.99123456789, "m", "gap"),
            "occupancy_pct": Figure(OCCUPANCY, "%", "occupancy"),
            "roof_height_m": Figure(6.0, "m", "roof height", provenance="map", source="site file height_m"),
            "storey_height_m": Figure(3.0, "m", "storey", provenance="assumed"),
        })


class RoofOnly(StandIn):
    name = "roofy"
    description = "a stand-in roof stage"
    modes = ("roof",)
    writes = ("roofy.json",)

    @dataclass
    class Settings:
        pass

    def run(self, ctx):  # pragma: no cover - never runs on an in-between dataset
        raise AssertionError("a roof stage ran on an in-between dataset")


class Interrupted(StandIn):
    name = "zz_slow"
    description = "the user presses Ctrl-C while it runs"
    reads = ("gap.json",)
    writes = ("slow.json",)

    @dataclass
    class Settings:
        pass

    def run(self, ctx):
        raise KeyboardInterrupt


@pytest.fixture
def installed(monkeypatch):
    found = {"gap": Gap(), "roofy": RoofOnly()}

    def discover():
        return dict(found), {}

    monkeypatch.setattr(stages_mod, "discover_stages", discover)
    monkeypatch.setattr(analysis, "discover_stages", discover)
    return found


def test_figures_are_rounded_by_unit_and_say_where_they_came_from(tmp_path, installed, capsys):
    ds = make_dataset(tmp_path / "ds", mode="in-between", run=False)
    assert main(["analyze", str(ds.root)]) == 0
    out = capsys.readouterr().out
    assert str(OCCUPANCY) not in out and "2.99123456789" not in out
    assert "  occupancy_pct = 0.84 %\n" in out and "  gap_m = 2.991 m\n" in out
    assert "  roof_height_m = 6.000 m  [map: site file height_m]\n" in out
    assert "  storey_height_m = 3.000 m  [assumed]\n" in out
    # the roof stage is not silently left out
    assert "roofy: skipped (does not apply: roofy is for roof captures, this dataset is in-between)" in out


def test_json_lists_the_stages_that_do_not_apply(tmp_path, installed, capsys):
    import json

    ds = make_dataset(tmp_path / "ds", mode="in-between", run=False)
    assert main(["analyze", str(ds.root), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert set(obj["stages"]) == {"gap"} and "in-between" in obj["not_applicable"]["roofy"]


def test_a_missing_folder_is_called_missing(tmp_path, capsys):
    missing = tmp_path / "no_such_flight"
    assert main(["analyze", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and "does not exist" in err[0]
    assert "manifest.json" not in err[0]


def test_ctrl_c_in_analyze_says_what_was_kept(tmp_path, installed, capsys):
    installed["zz_slow"] = Interrupted()
    ds = make_dataset(tmp_path / "ds", mode="in-between", run=False)
    assert main(["analyze", str(ds.root)]) == 130
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("uvrsab")]
    assert len(err) == 1
    line = err[0]
    assert "interrupted" in line and "zz_slow was running and is not recorded" in line
    assert f"kept in {ds.root / 'results.json'}: gap (ok)" in line
    assert ds.read_results()["stages"]["gap"]["status"] == "ok" and "zz_slow" not in ds.read_results()["stages"]


def test_ctrl_c_in_ingest_says_nothing_was_kept(tmp_path, monkeypatch, capsys):
    import uvrsab_gcs.ingest as ingest_mod
    from test_ingest_helpers import make_pan_video, write_tlog

    video = make_pan_video(tmp_path / "clip.mp4", 5.0, duration_s=3.0, fps=10.0)
    tlog = write_tlog(tmp_path / "flight.tlog", duration_s=12.0)

    def interrupt(*a, **k):  # the user presses Ctrl-C while the frames are being written
        raise KeyboardInterrupt

    monkeypatch.setattr(ingest_mod, "poses_at", interrupt)
    out = tmp_path / "ds"
    code = main(["ingest", "--video", str(video), "--log", str(tlog), "--out", str(out), "--offset-s", "5",
                 "--fps", "1"])
    assert code == 130
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("uvrsab")]
    assert len(err) == 1 and "interrupted" in err[0] and "nothing was kept" in err[0] and str(out) in err[0]
    assert not out.exists() and not list(tmp_path.glob(".ds.tmp-*"))
