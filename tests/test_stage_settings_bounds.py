"""Every stage setting declares a one-line help, its unit and its choices or bounds, and every
path that builds stage settings (``analyze --set``, ``run_stages``, ``batch --set``, the TUI's
forms) refuses a value outside them before a stage runs: ``roof_area.relative_pose=typo`` once
ran the ``log`` branch silently. ``uvrsab stages`` shows them wrapped to 80 or 120 columns."""

from __future__ import annotations

import json
import re

import pytest

from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.settings_fields import convert_value, setting_fields
from uvrsab_gcs.stages import discover_stages, make_settings, run_stages

PROJECT_STAGES = ("vegetation", "sfm", "distance", "roof_mask", "roof_area", "stitch", "nse", "roof_layout")
# a name's unit suffix and the unit its setting() must declare
NAME_UNITS = {"_m_per_px": "m/px", "_m_s": "m/s", "_m2": "m²", "_deg": "°", "_pct": "%", "_px": "px",
              "_frac": "fraction", "_s": "s", "_m": "m"}


def _installed():
    stages, broken = discover_stages()
    assert set(PROJECT_STAGES) <= set(stages), (sorted(stages), broken)
    return stages


def _all_fields():
    return [(name, f) for name, st in _installed().items() for f in setting_fields(st.Settings)]


def test_every_stage_setting_declares_help_unit_and_choices_or_bounds():
    problems = []
    fields = _all_fields()
    assert len(fields) > 100  # the walk reached the stages' settings
    for stage, f in fields:
        where = f"{stage}.{f.name}"
        if not f.help.strip() or "\n" in f.help:
            problems.append(f"{where}: no one-line help")
        numeric = f.kind in ("int", "float") or (f.kind in ("list", "tuple") and f.item in ("int", "float"))
        if numeric and (f.minimum is None or (f.maximum is None and f.below is None)):
            problems.append(f"{where}: a number without a lower and an upper bound")
        if f.kind == "str" and not f.name.endswith("_path"):
            problems.append(f"{where}: a string mode without choices")
        for suffix, unit in NAME_UNITS.items():
            if f.name.endswith(suffix):
                if f.unit != unit:
                    problems.append(f"{where}: its name says {unit}, its setting() says {f.unit!r}")
                break
        try:  # the default is within its own choices and bounds
            convert_value(f, f.default)
        except ValueError as exc:
            problems.append(f"{where}: default {f.default!r} refused ({exc})")
    assert not problems, "\n".join(problems)


def test_string_modes_name_the_choices_the_stage_code_takes():
    fields = {f"{s}.{f.name}": f for s, f in _all_fields()}
    assert fields["roof_area.relative_pose"].choices == ("plane", "image", "log")
    assert fields["roof_area.method"].choices == ("auto", "formula", "perspective")
    assert fields["sfm.matching"].choices == ("auto", "sequential", "exhaustive")
    assert fields["sfm.rebuild_on_log"].choices == fields["sfm.densify"].choices == ("auto", "always", "never")
    assert fields["roof_mask.onnx_layout"].choices == ("nchw", "nhwc")
    assert fields["roof_mask.backend"].choices == fields["nse.backend"].choices == ("classical", "learned", "learned:PATH",
                                                                                   "onnx:PATH")


def test_a_bad_choice_or_an_out_of_bounds_number_names_the_setting(tmp_path):
    st = _installed()
    cases = [("roof_area", {"relative_pose": "typo"}, "roof_area.relative_pose: must be one of plane, image, log"),
             ("sfm", {"min_registered_pct": "150"}, "sfm.min_registered_pct: must be at most 100, got 150"),
             ("sfm", {"max_features": "0"}, "sfm.max_features: must be at least 100, got 0"),
             ("roof_mask", {"threshold": "-0.1"}, "roof_mask.threshold: must be at least 0"),
             ("roof_mask", {"onnx_mean": "0.4,0.4,4"}, "roof_mask.onnx_mean: must be at most 1, got 4"),
             ("roof_mask", {"onnx_mean": "0.4,0.4"}, "roof_mask.onnx_mean: needs 3 comma-separated values"),
             ("roof_mask", {"backend": "lednet"}, "roof_mask.backend: must be one of classical, learned, learned:PATH, onnx:PATH"),
             ("nse", {"backend": f"onnx:{tmp_path / 'none.onnx'}"}, "nse.backend: file not found"),
             ("vegetation", {"model_path": str(tmp_path / "none.onnx")}, "vegetation.model_path: file not found")]
    for stage, values, message in cases:
        with pytest.raises(UserError, match=re.escape(message)):
            make_settings(st[stage].Settings, values, stage)
    # the values inside the bounds and choices still convert (a choice in any case, onnx: an existing file)
    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    s = make_settings(st["roof_mask"].Settings, {"backend": f"onnx:{model}", "onnx_mean": "0,0.5,1",
                                                 "threshold": "1"}, "roof_mask")
    assert (s.backend, s.onnx_mean, s.threshold) == (f"onnx:{model}", (0.0, 0.5, 1.0), 1.0)
    assert make_settings(st["roof_area"].Settings, {"relative_pose": "LOG"}, "roof_area").relative_pose == "log"


@pytest.fixture
def roof_ds(tmp_path):
    return FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})


@pytest.mark.parametrize("pair, words", [
    ("roof_area.relative_pose=typo", ("roof_area.relative_pose", "plane, image, log", "'typo'")),
    ("sfm.min_registered_pct=150", ("sfm.min_registered_pct", "at most 100", "150")),
])
def test_analyze_exits_2_with_one_line_before_any_stage_runs(roof_ds, capsys, pair, words):
    assert main(["analyze", str(roof_ds.root), "--set", pair]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and all(w in err for w in words), err
    assert not (roof_ds.root / "results.json").exists()  # nothing ran, nothing recorded


def test_run_stages_checks_every_setting_before_the_first_stage(roof_ds):
    """The runner itself (the TUI's and batch's path, not only the CLI's): no stage recorded."""
    with pytest.raises(UserError, match=re.escape("roof_area.relative_pose: must be one of plane, image, log")):
        run_stages(roof_ds, ["roof_area"], {"roof_area": {"relative_pose": "typo"}})
    assert not (roof_ds.root / "results.json").exists()


def test_batch_refuses_a_bad_setting_for_the_whole_survey(tmp_path, capsys):
    survey = tmp_path / "survey.json"
    survey.write_text(json.dumps([{"video": "v/a.mp4", "log": "v/a.tlog", "mode": "roof"}]))
    out = tmp_path / "out"
    assert main(["batch", str(survey), "--out", str(out), "--set", "roof_area.relative_pose=typo"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "roof_area.relative_pose: must be one of plane, image, log" in err, err
    assert not (out / "flights").exists()  # refused before the cluster started


def test_the_tui_stage_form_refuses_a_bad_choice_and_an_out_of_bounds_number():
    from uvrsab_gcs.tui.processing import stage_choices, stage_settings

    choices, _ = stage_choices("roof", _installed())
    settings, errors = stage_settings(choices, {"roof_area": {"relative_pose": "typo", "max_pairs": "0"},
                                                "sfm": {"max_features": "2048"}})
    assert "must be one of plane, image, log" in errors["roof_area.relative_pose"]
    assert "at least 1" in errors["roof_area.max_pairs"]
    assert settings == {"sfm": {"max_features": 2048}}


def test_form_labels_take_the_declared_unit_over_the_names_suffix():
    from uvrsab_gcs.tui.forms import form_fields, help_text

    specs = {f"{n}.{f.name}": f for n, st in _installed().items() for f in form_fields(st.Settings)}
    assert specs["stitch.lane_overlap_min"].label == "lane overlap min (0..1)"  # a fraction, not minutes
    assert specs["roof_mask.fill_holes_frac"].label == "fill holes (0..1)"
    assert specs["stitch.mosaic_m_per_px"].label == "mosaic (m/px)"
    assert specs["sfm.reject_sigma"].label == "reject sigma"  # not "reject sigma (sigma)"
    assert specs["nse.min_sigma"].label == "min sigma (CIELAB L)"
    assert specs["sfm.max_image_px"].label == "max image (px)"
    assert help_text(specs["roof_area.max_pairs"]) == "most parallax pairs measured [1 to 10000]"


def _words(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize("width", [80, 120])
def test_stages_listing_fits_the_terminal_and_shows_every_setting(capsys, monkeypatch, width):
    monkeypatch.setenv("COLUMNS", str(width))
    assert main(["stages"]) == 0
    out = capsys.readouterr().out
    long = [line for line in out.splitlines() if len(line) > width]
    assert not long, long
    flat = _words(out)
    for stage, f in _all_fields():
        assert f"{f.name} = " in out, f"{stage}.{f.name} not listed"
        assert _words(f.help) in flat, f"{stage}.{f.name}'s help cut"
        if f.bounds_text:
            assert _words(f.bounds_text) in flat, f"{stage}.{f.name}'s bounds missing"
    assert "relative_pose = plane  [one of plane, image or log]" in out
    assert "max_image_px = 1280 px  [whole number, 0 to 20000]" in out
    assert "min_registered_pct = 30%" in out and "onnx_mean = 0.485,0.456,0.406" in out


def test_stages_listing_of_one_stage_and_an_unknown_one(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["stages", "roof_area"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("roof_area: ") and "\nsfm: " not in out
    assert main(["stages", "roof_aera"]) == 2
    assert "unknown stage roof_aera" in capsys.readouterr().err
    assert main(["stages", "roof_area", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["stages"]
    assert entry["settings"]["relative_pose"]["choices"] == ["plane", "image", "log"]
    assert entry["settings"]["max_pairs"]["minimum"] == 1 and entry["settings"]["simplify_m"]["unit"] == "m"


@pytest.fixture
def _config_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("UVRSAB_CONFIG_DIR", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)


def _visible(widget, screen_size) -> bool:
    r = widget.region
    return r.width > 0 and r.height > 0 and r.y >= 0 and r.y + r.height <= screen_size[1] \
        and r.x + r.width <= screen_size[0]


async def test_the_process_form_shows_each_settings_help_at_100x30(tmp_path, _config_dir):
    from uvrsab_gcs.tui import build_app
    from uvrsab_gcs.tui.forms import FieldHelp, form_fields

    size = (100, 30)
    app = build_app(demo=True, start_screen="process", tlog_dir=tmp_path / "flights")
    app.installed_stages = {n: s for n, s in _installed().items() if n in ("roof_area", "sfm")}
    async with app.run_test(size=size) as pilot:
        await pilot.pause(0.2)
        proc = app.screen
        proc._show_form("roof_area")
        await pilot.pause(0.2)
        helps = {h.spec.name: h for h in proc.query(FieldHelp)}
        assert set(helps) == {f.name for f in form_fields(_installed()["roof_area"].Settings)}
        first = helps["method"]
        assert _visible(first, size), first.region
        assert "auto (the formula near nadir" in str(first.render())
        target = helps["relative_pose"]
        proc.query_one("#set-roof_area-relative_pose").focus()
        await pilot.pause(0.2)
        assert _visible(target, size), target.region
        shown = str(target.render())
        assert "plane" in shown and "image" in shown and "log" in shown
        assert "[1 to 10000]" in str(helps["max_pairs"].render())
        assert "plane (the ground's homography" in str(proc.query_one("#set-roof_area-relative_pose").tooltip)


async def test_the_plan_form_shows_each_settings_help_at_100x30(tmp_path, _config_dir):
    from uvrsab_gcs.tui import build_app
    from uvrsab_gcs.tui.forms import FieldHelp

    size = (100, 30)
    app = build_app(demo=True, start_screen="plan", tlog_dir=tmp_path / "flights")
    async with app.run_test(size=size) as pilot:
        for _ in range(50):
            await pilot.pause(0.1)
            helps = list(app.screen.query(FieldHelp))
            if helps:
                break
        assert helps, "no help under the plan form's fields"
        assert _visible(helps[0], size), helps[0].region
        assert helps[0].spec.help and helps[0].spec.help.split()[0] in str(helps[0].render())
