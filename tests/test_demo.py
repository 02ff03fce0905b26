"""The end-to-end demo on the built-in site: plan, fly through MAVSDK, render, ingest, analyse."""

import json

import pytest

from simlogs.demo import DemoSettings, run_demo
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError


@pytest.mark.slow
def test_demo_in_between_end_to_end(tmp_path):
    out = tmp_path / "demo"
    summary = run_demo(out, ("in-between",), DemoSettings(width_px=320, height_px=180, video_fps=4.0, speedup=40))
    e = summary["modes"]["in-between"]
    assert e["flown"]["items_reached"] == e["flown"]["items_uploaded"] > 10
    assert e["ingested"]["frames_kept"] >= 60
    tc = e["truth_check"]
    assert tc["poses_compared"] == e["ingested"]["frames_kept"]
    # the consumer-drone noise model: 0.3 m white GPS noise plus a bias walking to ~1 m
    assert tc["position_rms_horizontal_m"] < 2.0 and tc["position_rms_vertical_m"] < 0.6
    assert tc["sync_error_s"] <= 1.0 / 4.0  # within one video frame
    assert e["stages"]["vegetation"]["status"] == "ok"
    assert e["truth_gap_m"] == pytest.approx(3.0, abs=1e-3)
    assert (out / "in-between" / "dataset" / "report.html").exists()
    assert json.loads((out / "summary.json").read_text())["modes"]["in-between"]["waypoints"] == e["waypoints"]


def test_demo_refuses_a_used_folder(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("keep")
    with pytest.raises(UserError, match="not empty"):
        run_demo(tmp_path, ("roof",))
    assert main(["demo", "--out", str(tmp_path), "--mode", "roof"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "old.txt").read_text() == "keep"
    assert main(["demo", "--out", str(tmp_path / "new"), "--mode", "sideways"]) == 2
    assert not (tmp_path / "new").exists()
