"""The report carries every figure with its unit and embeds the pictures."""

import base64
import json

import cv2
import numpy as np

from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import Figure, Stage, StageOutput, run_stages


class Gap(Stage):
    name = "gap"
    reads = ("in.json",)
    writes = ("figures/gap.png",)

    def run(self, ctx):
        ctx.dataset.write_image("figures/gap.png", np.full((8, 8, 3), 200, np.uint8))
        return StageOutput(figures={"gap_m": Figure(3.04, "m", "mean gap <A & B>")}, pictures=["figures/gap.png"])


def test_report_html_and_json(tmp_path, capsys):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal", "buildings": ["A", "B"]})
    ds.write_json("in.json", 1)
    run_stages(ds, None, stages={"gap": Gap()})
    assert main(["report", str(ds.root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stages"][0]["figures"]["gap_m"] == {"value": 3.04, "unit": "m", "description": "mean gap <A & B>",
                                                       "provenance": "measured", "source": ""}
    html = (ds.root / "report.html").read_text()
    assert "3.04" in html and "<td>m</td>" in html and "mean gap &lt;A &amp; B&gt;" in html
    png = base64.b64encode(ds.path("figures/gap.png").read_bytes()).decode()
    assert png in html
    assert json.loads((ds.root / "report.json").read_text())["capture"]["mode"] == "frontal"


# --- the inspection report over several datasets, in a real browser ------------------------------

import csv  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402

import pytest  # noqa: E402

from results_fixtures import make_dataset  # noqa: E402
from uvrsab_gcs.report import build_report, fmt_value  # noqa: E402
from uvrsab_gcs.report.screening import pounding_fema, pounding_is1893  # noqa: E402

SECTIONS = ("summary", "site", "distance", "roof", "mosaic", "screening", "parameters", "provenance", "warnings")


def test_values_are_written_for_people():
    assert fmt_value(["A", "B"]) == "A, B"
    assert fmt_value({"name": "sim_720p", "fps": 4.0}) == "name: sim_720p; fps: 4"
    assert fmt_value(3.0152) == "3.015" and fmt_value(318.04) == "318.0" and fmt_value(None) == "—"
    assert fmt_value(True) == "yes"


def test_pounding_rules():
    # IS 1893 cl. 7.11.3 with displacements at the 0.004 drift limit, R = 5: 5 * 0.004 * (12 + 9) = 0.42 m
    assert pounding_is1893(0.3, 12.0, 9.0)["required"] == pytest.approx(0.42)
    assert pounding_is1893(0.3, 12.0, 9.0)["flag"] is True
    assert pounding_is1893(0.3, 12.0, 9.0, floors_aligned=True)["flag"] is False  # R/2: 0.21 m
    # FEMA P-154 style: 1.5 % of the shorter building
    assert pounding_fema(0.1, 12.0, 9.0)["required"] == pytest.approx(0.135) and pounding_fema(0.1, 12, 9)["flag"]
    assert pounding_fema(None, 12.0, 9.0)["flag"] is None


def test_report_brings_several_flights_together(tmp_path):
    roof = make_dataset(tmp_path / "roof", "roof", ("distance", "roof_area", "roof_layout", "broken"))
    frontal = make_dataset(tmp_path / "frontal", "frontal", ("distance",))
    rep = build_report([roof, frontal])
    kinds = [(f["kind"], f["mode"]) for f in rep["findings"]]
    assert kinds == [("gap", "roof"), ("roof area", "roof"), ("plan", "roof"), ("roof area", "roof"),
                     ("plan", "roof"), ("occupancy", "roof"), ("gap", "frontal"),
                     ("building height", None), ("building height", None)]  # the site file's, for the screening
    assert [f["subject"] for f in rep["findings"] if f["kind"] == "roof area"] == [["A"], ["B"]]
    plan_b = [s for s in rep["screening"] if s["subject"] == "B" and "re-entrant" in s["indicator"]]
    assert [s["flag"] for s in plan_b] == [True, False]  # 0.2: beyond IS 1893's 15 %, within FEMA's 25 %
    gap_row = next(r for r in rep["parameters"] if r["parameter"] == "gap_m" and r["mode"] == "frontal")
    assert gap_row["uncertainty"] == 0.04 and gap_row["unit"] == "m" and gap_row["method"]
    area_row = next(r for r in rep["parameters"] if r["parameter"] == "area_m2")
    assert area_row["uncertainty"] == 9.0 and area_row["method"] == "segmentation"
    assert all(s["indicative"] for s in rep["screening"])
    assert {s["indicator"] for s in rep["screening"]} >= {"pounding (IS 1893)", "pounding (FEMA P-154 style)",
                                                          "plan irregularity (re-entrant corner)",
                                                          "rooftop NSE occupancy"}
    assert any("broken failed" in w and "fly closer" in w for w in rep["warnings"]["roof"])


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium is not installed (scripts/setup.sh installs it)")
def test_report_in_headless_chromium(tmp_path, capsys):
    roof = make_dataset(tmp_path / "site" / "roof", "roof", ("distance", "roof_area", "roof_layout", "broken"))
    frontal = make_dataset(tmp_path / "site" / "frontal", "frontal", ("distance",))
    assert main(["report", str(roof.root), str(frontal.root)]) == 0
    html_path = tmp_path / "site" / "report.html"
    assert str(html_path) in capsys.readouterr().out
    html = html_path.read_text()
    assert "http://" not in html and "https://" not in html and "<script" not in html  # self-contained
    rows = list(csv.DictReader(html_path.with_suffix(".csv").open()))
    assert {"gap_m", "area_m2", "occupancy_pct"} <= {r["parameter"] for r in rows}
    chromium = ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(chromium + ["--dump-dom", html_path.as_uri()], capture_output=True, text=True,
                         timeout=120).stdout
    for section in SECTIONS:  # every section is in the page the browser built
        assert f'<section id="{section}">' in dom, section
    assert "stage broken failed" in dom and "fly closer" in dom  # the failed stage shows its reason
    assert dom.count("<img") >= 6  # the site map and the stages' pictures, embedded
    shot = tmp_path / "shot.png"
    subprocess.run(chromium + ["--window-size=1200,2400", f"--screenshot={shot}", html_path.as_uri()],
                   capture_output=True, timeout=120)
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (2400, 1200)
    ink = (img.min(axis=2) < 200).mean()  # share of pixels that are not (nearly) white
    assert ink > 0.03, f"screenshot is nearly blank ({ink:.1%} ink)"


def test_report_mistakes_are_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "not a flight dataset" in capsys.readouterr().err
    ds = make_dataset(tmp_path / "ds", "roof", ("distance",))
    assert main(["report", str(ds.root), "--out", str(tmp_path / "no" / "such" / "r.html")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["report", str(ds.root), "--out", str(tmp_path / "r.pdf")]) == 2
    assert "ending in .html" in capsys.readouterr().err
    assert not (tmp_path / "r.pdf").exists()
