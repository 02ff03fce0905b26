"""benchmarks/bench_coverage.py: its statistics on made-up flight records (no flight is flown: one field
flight takes 2 to 6 minutes here, so there is no end-to-end test; the benchmark itself is that)."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_coverage", ROOT / "benchmarks" / "bench_coverage.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _gap(bench, truth, measured, sigma):
    return bench._entry("gap", truth, measured, sigma, "m", True)


def _record(bench, mode, index, entries, status="ok"):
    case = {"name": f"{mode}-{index:02d}", "mode": mode, "index": index, "seed": index, "gap_m": 5.0,
            "rotation_deg": 0.0}
    return {"case": case, "status": status, "entries": entries, "true_camera": {}}


def test_an_entry_gives_its_error_and_sigma_in_percent_or_points(bench):
    g = _gap(bench, 4.0, 4.1, 0.05)
    assert g["error"] == pytest.approx(2.5)  # 0.1 m of 4 m
    assert g["sigma_err"] == pytest.approx(1.25)  # 0.05 m of 4 m
    occ = bench._entry("occupancy", 10.0, 11.5, 0.5, "%", False)
    assert occ["error"] == pytest.approx(1.5) and occ["sigma_err"] == pytest.approx(0.5)  # points
    missing = bench._entry("gap", 4.0, None, None, "m", True, note="distance failed: x")
    assert missing["error"] is None and missing["sigma_err"] is None


def test_figure_stats_mean_max_rms_coverage_and_sigma_ratio(bench):
    # errors 1, -2, 3, -4 %; sigmas 1, 1, 2, 1 %: within 2 sigma are 1 (<=2), -2 (<=2), 3 (<=4); -4 is not
    entries = [_gap(bench, 10.0, 10.0 + e / 10.0, s / 10.0) for e, s in ((1, 1), (-2, 1), (3, 2), (-4, 1))]
    s = bench.figure_stats(entries, failed=1)
    assert s["measured"] == 4 and s["failed"] == 1 and s["with_sigma"] == 4
    assert s["mean_abs_error"] == pytest.approx(2.5)
    assert s["max_abs_error"] == pytest.approx(4.0)
    assert s["mean_error"] == pytest.approx(-0.5)
    rms = math.sqrt((1 + 4 + 9 + 16) / 4)
    assert s["rms_error"] == pytest.approx(rms)
    assert s["within_2_sigma"] == 3 and s["within_2_sigma_share"] == pytest.approx(0.75)
    assert s["mean_sigma"] == pytest.approx(1.25)
    assert s["sigma_over_rms"] == pytest.approx(1.25 / rms)


def test_figure_stats_exactly_two_sigma_is_inside_and_no_sigma_is_left_out_of_coverage(bench):
    entries = [_gap(bench, 10.0, 10.2, 0.1), _gap(bench, 10.0, 9.9, None)]
    s = bench.figure_stats(entries)
    assert s["measured"] == 2 and s["with_sigma"] == 1
    assert s["within_2_sigma_share"] == pytest.approx(1.0)
    assert s["mean_abs_error"] == pytest.approx(1.5)  # both errors count in the error statistics
    assert bench.figure_stats([])["mean_abs_error"] is None


def test_summarise_counts_failed_flights_and_missing_figures_per_figure(bench):
    ok = _record(bench, "frontal", 0, [_gap(bench, 5.0, 5.05, 0.05),
                                       bench._entry("focal", 340.0, 343.4, 3.4, "px", True, note="refined")])
    ok["entries"][1]["source"] = "refined"
    nominal = _record(bench, "frontal", 1, [_gap(bench, 5.0, 4.9, 0.02),
                                            bench._entry("focal", 340.0, 350.2, 17.5, "px", True)])
    nominal["entries"][1]["source"] = "nominal"
    no_gap = _record(bench, "frontal", 2, [bench._entry("gap", 5.0, None, None, "m", True, note="distance failed"),
                                           bench._entry("focal", 340.0, None, None, "px", True, note="sfm failed")])
    crashed = {"case": {"name": "roof-00", "mode": "roof", "index": 0}, "status": "failed", "step": "render",
               "error": "exit 1"}
    skipped = {"case": {"name": "roof-01", "mode": "roof", "index": 1}, "status": "not run", "error": "budget"}
    cut = {"case": {"name": "roof-02", "mode": "roof", "index": 2}, "status": "cut", "step": "analyze"}
    stats = bench.summarise([ok, nominal, no_gap, crashed, skipped, cut])
    assert stats["gap frontal"]["measured"] == 2 and stats["gap frontal"]["failed"] == 1
    assert stats["gap frontal"]["mean_abs_error"] == pytest.approx(1.5)  # +1 % and -2 %
    assert stats["gap frontal"]["within_2_sigma"] == 1  # -2 % against a 0.4 % sigma is out
    assert stats["focal"]["measured"] == 2 and stats["focal"]["failed"] == 2  # frontal-02 and the crashed roof
    assert stats["focal (refined)"]["measured"] == 1
    assert stats["focal (refined)"]["mean_abs_error"] == pytest.approx(1.0)
    # the crashed roof flight fails each figure its mode expects; the skipped and the cut ones count nowhere
    assert stats["gap roof"] == {**stats["gap roof"], "measured": 0, "failed": 1}
    assert stats["roof area"]["failed"] == 1 and stats["occupancy"]["failed"] == 1
    counts = bench.flight_counts([ok, nominal, no_gap, crashed, skipped, cut])
    assert counts["frontal"] == {"asked": 3, "ok": 3, "failed": 0, "not_run": 0, "cut": 0, "failed_at": {}}
    assert counts["roof"] == {"asked": 3, "ok": 0, "failed": 1, "not_run": 1, "cut": 1, "failed_at": {"render": 1}}


def test_a_figure_a_flight_should_have_and_does_not_report_is_a_failure(bench):
    only_gap = _record(bench, "in-between", 0, [_gap(bench, 4.0, 4.04, 0.02)])
    stats = bench.summarise([only_gap])
    assert stats["focal"]["measured"] == 0 and stats["focal"]["failed"] == 1
    assert stats["gap in-between"]["failed"] == 0


def test_the_tables_print_every_flight_and_figure(bench):
    rec = _record(bench, "in-between", 3, [_gap(bench, 4.0, 4.04, 0.02)])
    failed = {"case": {"name": "roof-02", "mode": "roof", "index": 2, "gap_m": 3.0, "rotation_deg": 10.0},
              "status": "failed", "step": "ingest", "error": "exit 2: no frames"}
    lines = bench.flight_lines(rec) + bench.flight_lines(failed)
    assert "in-between-03" in lines[0] and "+1.00%" in lines[0] and "2.0" in lines[0]  # |e|/sigma = 1 / 0.5
    assert "FAILED at ingest: exit 2: no frames" in lines[1]
    table = bench.format_summary(bench.summarise([rec, failed]))
    assert "gap in-between" in table and "1/1 100%" in table and "gap roof" in table


def test_flight_record_reads_truth_results_and_the_refined_camera(bench, tmp_path):
    truth = {"pairs": [{"buildings": ["P", "Q"], "gap_m": 5.0}],
             "buildings": {"P": {"roof_area_m2": 100.0, "nse_occupancy_pct": 10.0},
                           "Q": {"roof_area_m2": 50.0, "nse_occupancy_pct": 4.0}},
             "camera": {"nominal": {"focal_px": 350.0}, "true": {"focal_px": 340.0, "distortion": [-0.1, 0.01]}}}
    fig = lambda v: {"value": v}  # noqa: E731
    results = {"stages": {
        "sfm": {"status": "ok", "figures": {}},
        "distance": {"status": "ok", "figures": {"gap_m": fig(5.1), "uncertainty_m": fig(0.05)}},
        "roof_area": {"status": "ok", "figures": {"area_m2": fig(102.0), "area_uncertainty_m2": fig(2.0),
                                                  "P.area_m2": fig(102.0), "P.area_uncertainty_m2": fig(2.0),
                                                  "Q.area_m2": fig(49.0), "Q.area_uncertainty_m2": fig(1.0)}},
        "roof_layout": {"status": "failed", "error": "no mosaic"}}}
    (tmp_path / "flight").mkdir()
    (tmp_path / "ds" / "sfm").mkdir(parents=True)
    (tmp_path / "flight" / "truth.json").write_text(json.dumps(truth))
    (tmp_path / "ds" / "results.json").write_text(json.dumps(results))
    (tmp_path / "ds" / "sfm" / "camera_refined.json").write_text(json.dumps(
        {"focal_px": 341.7, "focal_sigma_px": 1.0, "intrinsics_source": "refined", "k1": -0.09}))
    rec = bench.flight_record({"name": "roof-00", "mode": "roof", "index": 0}, tmp_path)
    by = {(e["figure"], e["building"]): e for e in rec["entries"]}
    assert by[("gap", None)]["error"] == pytest.approx(2.0)
    assert by[("roof area", "P")]["error"] == pytest.approx(2.0)  # the unprefixed main area counted once
    assert by[("roof area", "Q")]["error"] == pytest.approx(-2.0)
    assert len([e for e in rec["entries"] if e["figure"] == "roof area"]) == 2
    occ = by[("occupancy", None)]
    assert occ["measured"] is None and "roof_layout failed: no mosaic" in occ["note"]
    assert occ["truth"] == pytest.approx(100.0 * (10.0 + 2.0) / 150.0)  # NSE area over roof area, both roofs
    focal = by[("focal", None)]
    assert focal["error"] == pytest.approx(0.5) and focal["source"] == "refined"
    assert rec["true_camera"] == {"focal_px": 340.0, "nominal_focal_px": 350.0, "k1": -0.1}


def test_cases_are_seeded_distinct_and_in_between_gaps_leave_room(bench):
    a = [bench.draw_case(m, i, seed=0) for m in bench.MODES for i in range(5)]
    assert a == [bench.draw_case(m, i, seed=0) for m in bench.MODES for i in range(5)]
    assert len({c["seed"] for c in a}) == len(a)
    assert all(4.0 <= c["gap_m"] <= 8.0 for c in a if c["mode"] == "in-between")
    assert bench.draw_case("roof", 0, seed=1) != bench.draw_case("roof", 0, seed=0)


def test_a_step_past_its_timeout_fails_and_one_past_the_stop_is_cut(bench):
    import sys
    import time

    sleep = [sys.executable, "-c", "import time; time.sleep(5)"]
    assert bench._run([sys.executable, "-c", "pass"], 30.0) is None
    assert "exit 3" in bench._run([sys.executable, "-c", "import sys; sys.exit(3)"], 30.0)
    assert bench._run(sleep, 0.5) == "timed out after 0.5 s"
    with pytest.raises(bench.HardStop):
        bench._run(sleep, 30.0, stop_unix=time.time() + 0.5)
    with pytest.raises(bench.HardStop):
        bench._run(sleep, 30.0, stop_unix=time.time() - 1.0)


def test_reanalyze_and_noise_options_check_their_input_and_a_flight_not_kept_is_not_run(bench, tmp_path):
    with pytest.raises(SystemExit):
        bench.parse_args(["--noise", str(tmp_path / "nope.json")])
    with pytest.raises(SystemExit):
        bench.parse_args(["--reanalyze", str(tmp_path / "nothing_here")])
    noise = tmp_path / "no_lens.json"
    noise.write_text(json.dumps({"lens_k1_min": 0.0, "lens_k1_max": 0.0}))
    args = bench.parse_args(["--noise", str(noise), "--reanalyze", str(tmp_path), "--restage", "roof_area"])
    assert args.noise == str(noise) and args.restage == ["roof_area"]
    case = bench.draw_case("roof", 0, 5)
    rec = bench.reanalyze_flight(case, str(tmp_path), {"restage": ["roof_area"]})
    assert rec["status"] == "not run" and case["name"] in rec["error"]
    assert bench.summarise([rec]) == {}  # not counted as measured nor as failed
