"""The stage runner: ordering, skipping, failure recording, settings, plugin discovery."""

from __future__ import annotations

import importlib
import json
import sys
import time
from dataclasses import dataclass

import pytest

from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.stages import (Figure, MeasurementUnavailable, Stage, StageOutput, discover_stages,
                               make_settings, parse_set_options, plan_stages, run_stages)

CALLS: list[str] = []
REPORT_SLEEP_S = 0.05


@dataclass
class ScaleSettings:
    factor: float = 2.0
    label: str = "x"
    enabled: bool = True


class Source(Stage):
    name = "source"
    reads = ("input.json",)
    writes = ("numbers.json",)

    def run(self, ctx):
        CALLS.append(self.name)
        values = ctx.dataset.read_json("input.json")["values"]
        ctx.dataset.write_json("numbers.json", values)
        ctx.progress(0.5, "half")
        return StageOutput(figures={"count": Figure(len(values), "1", "values read")})


class Scale(Stage):
    name = "scale"
    reads = ("numbers.json",)
    writes = ("scaled.json",)
    Settings = ScaleSettings

    def run(self, ctx):
        CALLS.append(self.name)
        vals = [v * ctx.settings.factor for v in ctx.dataset.read_json("numbers.json")]
        ctx.dataset.write_json("scaled.json", vals)
        return StageOutput(figures={"total_m": Figure(sum(vals), "m")})


class Report(Stage):
    name = "report"
    reads = ("scaled.json", "numbers.json")
    writes = ("summary.json",)

    def run(self, ctx):
        CALLS.append(self.name)
        time.sleep(REPORT_SLEEP_S)  # a known minimum run time for the wall-time record
        ctx.dataset.write_json("summary.json", {"n": len(ctx.dataset.read_json("scaled.json"))})
        return StageOutput()


class Broken(Stage):
    name = "broken"
    reads = ("numbers.json",)
    writes = ("broken.json",)

    def run(self, ctx):
        CALLS.append(self.name)
        raise ZeroDivisionError("division by zero in the fit")


class AfterBroken(Stage):
    name = "after_broken"
    reads = ("broken.json",)
    writes = ("after.json",)

    def run(self, ctx):
        CALLS.append(self.name)
        return StageOutput()


class RoofOnly(Stage):
    name = "roof_only"
    reads = ("numbers.json",)
    writes = ("roof.json",)
    modes = ("roof",)

    def run(self, ctx):
        CALLS.append(self.name)
        ctx.dataset.write_json("roof.json", 1)
        return StageOutput()


def stages(*classes):
    return {c.name: c() for c in classes}


@pytest.fixture
def ds(tmp_path):
    CALLS.clear()
    d = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal"})
    d.write_json("input.json", {"values": [1, 2, 3]})
    return d


def test_ordering_follows_reads_and_writes():
    all_ = stages(Report, Scale, Source)
    assert [s.name for s in plan_stages(all_, ["report"], None)] == ["source", "scale", "report"]
    assert [s.name for s in plan_stages(all_, ["scale"], None)] == ["source", "scale"]
    assert [s.name for s in plan_stages(all_, None, None)] == ["source", "scale", "report"]


def test_cycle_and_unknown_stage_are_user_errors():
    class A(Stage):
        name, reads, writes = "a", ("b.json",), ("a.json",)

    class B(Stage):
        name, reads, writes = "b", ("a.json",), ("b.json",)

    with pytest.raises(UserError, match="cycle"):
        plan_stages(stages(A, B), None, None)
    with pytest.raises(UserError, match="unknown stage nope"):
        plan_stages(stages(A, B), ["nope"], None)


def test_run_records_figures_settings_wall_time_and_versions(ds):
    events = []
    results = run_stages(ds, ["report"], {"scale": {"factor": "3"}}, stages=stages(Source, Scale, Report),
                         on_event=events.append)
    assert CALLS == ["source", "scale", "report"]
    st = results["stages"]
    assert st["scale"]["status"] == "ok"
    assert st["scale"]["figures"]["total_m"] == {"value": 18.0, "unit": "m", "description": "",
                                                 "provenance": "measured", "source": ""}
    assert st["scale"]["settings"] == {"factor": 3.0, "label": "x", "enabled": True}
    assert st["source"]["figures"]["count"]["value"] == 3
    assert REPORT_SLEEP_S <= st["report"]["wall_s"] < REPORT_SLEEP_S + 5.0 and st["report"]["versions"]["uvrsab"]
    assert set(st["scale"]["inputs"]) == {"numbers.json"}
    assert ds.read_json("summary.json") == {"n": 3}
    kinds = [(e.kind, e.stage) for e in events if e.kind != "plan"]
    assert kinds[:3] == [("start", "source"), ("progress", "source"), ("done", "source")]
    on_disk = json.loads((ds.root / "results.json").read_text())
    assert on_disk["stages"]["scale"]["figures"]["total_m"]["value"] == 18.0


def test_unchanged_stages_are_skipped_and_changes_rerun(ds):
    all_ = stages(Source, Scale, Report)
    run_stages(ds, None, stages=all_)
    CALLS.clear()
    events = []
    run_stages(ds, None, stages=all_, on_event=events.append)
    assert CALLS == []
    assert [e.kind for e in events if e.kind != "plan"] == ["skipped"] * 3
    # new settings for scale: scale reruns, and report too because scaled.json changed
    run_stages(ds, None, {"scale": {"factor": 5}}, stages=all_)
    assert CALLS == ["scale", "report"]
    CALLS.clear()
    # a changed input reruns everything downstream
    ds.write_json("input.json", {"values": [1, 2]})
    run_stages(ds, None, {"scale": {"factor": 5}}, stages=all_)
    assert CALLS == ["source", "scale", "report"]
    CALLS.clear()
    # a deleted output reruns its stage
    ds.path("summary.json").unlink()
    run_stages(ds, None, {"scale": {"factor": 5}}, stages=all_)
    assert CALLS == ["report"]
    CALLS.clear()
    run_stages(ds, ["scale"], {"scale": {"factor": 5}}, stages=all_, force=True)
    assert CALLS == ["source", "scale"]


def test_failure_is_recorded_dependents_blocked_others_run(ds):
    results = run_stages(ds, None, stages=stages(Source, Broken, AfterBroken, Scale))
    st = results["stages"]
    assert st["broken"]["status"] == "failed"
    assert "ZeroDivisionError: division by zero in the fit" in st["broken"]["error"]
    assert "Traceback" in st["broken"]["traceback"]
    assert st["after_broken"]["status"] == "blocked" and "broken" in st["after_broken"]["error"]
    assert st["scale"]["status"] == "ok"
    assert "after_broken" not in CALLS


def test_missing_input_and_not_applicable(tmp_path):
    CALLS.clear()
    d = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal"})
    results = run_stages(d, ["source", "roof_only"], stages=stages(Source, RoofOnly))
    assert results["stages"]["source"]["status"] == "failed"
    assert "missing input input.json" in results["stages"]["source"]["error"]
    # the mode is checked first: a roof-only stage on a frontal capture does not apply (whatever it reads)
    roof_only = results["stages"]["roof_only"]
    assert roof_only["status"] == "not-applicable" and "this dataset is frontal" in roof_only["error"]
    # running all stages on a frontal capture leaves the roof-only stage out
    assert [s.name for s in plan_stages(stages(Source, RoofOnly), None, "frontal")] == ["source"]


def test_settings_conversion_and_errors():
    s = make_settings(ScaleSettings, {"factor": "0.5", "enabled": "no"}, "scale")
    assert s.factor == 0.5 and s.enabled is False
    with pytest.raises(UserError, match="has no setting voxel_m"):
        make_settings(ScaleSettings, {"voxel_m": "1"}, "scale")
    with pytest.raises(UserError, match="not a valid float"):
        make_settings(ScaleSettings, {"factor": "big"}, "scale")
    assert parse_set_options(["scale.factor=2", "a.b = c"]) == {"scale": {"factor": "2"}, "a": {"b": "c"}}
    with pytest.raises(UserError, match="STAGE.SETTING=VALUE"):
        parse_set_options(["factor=2"])


PLUGIN_SOURCE = '''
from uvrsab_gcs.stages import Figure, Stage, StageOutput

class CountFrames(Stage):
    name = "count_frames"
    description = "test-only plugin"
    reads = ("input.json",)
    writes = ("count.json",)

    def run(self, ctx):
        n = len(ctx.dataset.read_json("input.json")["values"])
        ctx.dataset.write_json("count.json", n)
        return StageOutput(figures={"n": Figure(n, "1")})

NOT_A_STAGE = object()
'''


@pytest.fixture
def installed_plugin(tmp_path, monkeypatch):
    """A third-party distribution on sys.path that registers stages through the entry-point group."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "uvrsab_test_plugin.py").write_text(PLUGIN_SOURCE)
    info = site / "uvrsab_test_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: uvrsab-test-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[uvrsab.stages]\ncount_frames = uvrsab_test_plugin:CountFrames\n"
        "bad_one = uvrsab_test_plugin:NOT_A_STAGE\nmissing = uvrsab_no_such_module:Thing\n")
    monkeypatch.syspath_prepend(str(site))
    importlib.invalidate_caches()
    yield
    sys.modules.pop("uvrsab_test_plugin", None)


def test_plugin_discovery_through_entry_points(installed_plugin, ds):
    found, broken = discover_stages()
    assert "count_frames" in found
    assert found["count_frames"].describe()["writes"] == ["count.json"]
    assert set(broken) >= {"bad_one", "missing"}
    assert "ModuleNotFoundError" in broken["missing"]
    results = run_stages(ds, ["count_frames"], stages=found)
    assert results["stages"]["count_frames"]["figures"]["n"]["value"] == 3


def test_cli_stages_and_analyze(installed_plugin, ds, capsys):
    from uvrsab_gcs.cli import main

    assert main(["stages", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert "count_frames" in [s["name"] for s in listed["stages"]]
    assert main(["analyze", str(ds.root), "--stage", "count_frames", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stages"]["count_frames"]["figures"]["n"]["value"] == 3
    assert json.loads((ds.root / "results.json").read_text())["stages"]["count_frames"]["status"] == "ok"
    assert main(["analyze", str(ds.root), "--stage", "nope"]) == 2
    assert "unknown stage nope" in capsys.readouterr().err
    assert main(["analyze", str(ds.root), "--set", "oops"]) == 2


class NeedsRoofHeight(Stage):
    name = "needs_height"
    reads = ("numbers.json",)
    writes = ("height.json",)

    def run(self, ctx):
        raise MeasurementUnavailable("no roof height measured for building A", "run the sfm stage first")


class MapAndMeasured(Stage):
    name = "mixed"
    reads = ("numbers.json",)
    writes = ("mixed.json",)

    def run(self, ctx):
        ctx.dataset.write_json("mixed.json", {})
        return StageOutput(figures={
            "gap_m": Figure(3.0, "m", "gap"),
            "height_m": Figure(9.0, "m", "building height", provenance="map", source="site file height_m")})


def test_a_figure_must_say_where_it_came_from():
    assert Figure(1.0, "m").provenance == "measured"
    with pytest.raises(ValueError, match="provenance must be one of measured, map, assumed, simulated"):
        Figure(1.0, "m", provenance="guessed")


def test_a_missing_measurement_is_a_failure_with_the_fix_never_a_value(ds):
    results = run_stages(ds, ["needs_height"], stages=stages(Source, NeedsRoofHeight))
    entry = results["stages"]["needs_height"]
    assert entry["status"] == "failed" and entry["figures"] == {}
    assert "no roof height measured for building A" in entry["error"]
    assert entry["fix"] == "run the sfm stage first" and "Traceback" not in entry.get("traceback", "")


def test_figures_keep_their_provenance_and_a_simulated_flight_says_so(ds):
    figs = run_stages(ds, ["mixed"], stages=stages(Source, MapAndMeasured))["stages"]["mixed"]["figures"]
    assert figs["gap_m"]["provenance"] == "measured"
    assert figs["height_m"] == {"value": 9.0, "unit": "m", "description": "building height",
                                "provenance": "map", "source": "site file height_m"}
    ds.update_capture({"simulated": "uvrsab sim flight"})
    figs = run_stages(ds, ["mixed"], stages=stages(Source, MapAndMeasured), force=True)["stages"]["mixed"]["figures"]
    assert figs["gap_m"]["provenance"] == "simulated" and "uvrsab sim flight" in figs["gap_m"]["source"]
    assert figs["height_m"]["provenance"] == "map"
