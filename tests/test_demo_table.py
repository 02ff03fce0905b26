"""The demo's table: measured figures (by their contract names) beside the synthetic truth."""

from __future__ import annotations

import json

from simlogs.demo_table import demo_table, format_table, truth_shape_class
from uvrsab_gcs.artefacts.roof_areas import RoofAreas
from uvrsab_gcs.dataset import FlightDataset

TRUTH = {"buildings": {"A": {"roof_area_m2": 320.0, "nse_occupancy_pct": 1.27,
                             "footprint_enu": [[-21, -28], [-1, -28], [-1, -12], [-21, -12], [-21, -28]]},
                       "B": {"roof_area_m2": 256.0, "nse_occupancy_pct": 3.125,
                             "footprint_enu": [[2, -27], [18, -27], [18, -11], [2, -11], [2, -27]]}},
         "pairs": [{"buildings": ["A", "B"], "gap_m": 3.0}]}


def _fig(v, unit=""):
    return {"value": v, "unit": unit, "description": ""}


def test_shape_classes_of_true_footprints():
    assert truth_shape_class([[0, 0], [10, 0], [10, 8], [0, 8]]) == "rectangular"
    assert truth_shape_class([[0, 0], [10, 0], [10, 4], [4, 4], [4, 10], [0, 10]]) == "L"
    assert truth_shape_class([[0, 0], [30, 0], [30, 25], [20, 25], [20, 10], [10, 10], [10, 25], [0, 25]]) == "U/C"


def test_table_rows_measured_truth_error_and_goal(tmp_path):
    for mode in ("roof", "frontal"):
        (tmp_path / mode / "flight").mkdir(parents=True)
        (tmp_path / mode / "flight" / "truth.json").write_text(json.dumps(TRUTH))
    RoofAreas(buildings={"A": {"area_m2": 326.0}, "B": {"area_m2": 250.0}}, main="A").save(
        FlightDataset.create(tmp_path / "roof" / "dataset"))
    check = {"sync_offset_found_s": 12.40, "sync_offset_true_s": 12.5, "sync_method": "optical-flow",
             "position_rms_horizontal_m": 0.8, "position_rms_vertical_m": 0.2}
    summary = {"out": str(tmp_path), "buildings": ["A", "B"], "modes": {
        "roof": {"rendered": {"fps": 4.0}, "truth_check": check, "stages": {
            "roof_area": {"status": "ok", "figures": {"area_m2": _fig(326.0, "m2"), "shape_class": _fig("rectangular"),
                                                      "B.area_m2": _fig(250.0, "m2"), "B.shape_class": _fig("L")}},
            "roof_layout": {"status": "ok", "figures": {"occupancy_pct": _fig(2.9, "%")}},
            # the buildings stage's detected outlines have areas too: not the roof_area stage's figure
            "buildings": {"status": "ok", "figures": {"A.area_m2": _fig(338.2, "m2"), "B.area_m2": _fig(272.2, "m2")}},
            "distance": {"status": "failed", "error": "too few facade points", "figures": {}}}},
        "frontal": {"rendered": {"fps": 4.0}, "truth_check": check, "stages": {
            "distance": {"status": "ok", "figures": {"gap_m": _fig(3.03, "m")}}}}}}
    table = demo_table(summary)
    rows = {(r["parameter"], r["mode"]): r for r in table}
    assert [r["measured"] for r in table if r["parameter"] == "roof area A"] == [326.0]  # one row, roof_area's
    gap = rows[("gap A/B", "frontal")]
    assert gap["measured"] == 3.03 and gap["truth"] == 3.0 and "+1.00 %" in gap["error"] and gap["within_goal"]
    assert rows[("gap A/B", "roof")]["measured"] is None and "too few facade points" in rows[("gap A/B", "roof")]["note"]
    assert "+1.88 %" in rows[("roof area A", "roof")]["error"] and rows[("roof area A", "roof")]["within_goal"]
    assert rows[("roof area B", "roof")]["error"].endswith("(-2.34 %)") and not rows[("roof area B", "roof")]["within_goal"]
    assert rows[("plan class A", "roof")]["within_goal"] and not rows[("plan class B", "roof")]["within_goal"]
    occ = rows[("NSE occupancy A+B", "roof")]  # one figure for both roofs: NSE area over roof area of A and B
    assert abs(occ["truth"] - (1.27 * 320 + 3.125 * 256) / 576) < 1e-6
    sync = rows[("sync offset", "roof")]
    assert "0.40 frames" in sync["error"] and sync["within_goal"]
    assert rows[("camera position RMS", "frontal")]["measured"] == 0.8
    text = format_table(demo_table(summary))
    assert "why: distance failed: too few facade points" in text and text.splitlines()[0].startswith("parameter")
