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
    assert out["stages"][0]["figures"]["gap_m"] == {"value": 3.04, "unit": "m", "description": "mean gap <A & B>"}
    html = (ds.root / "report.html").read_text()
    assert "3.04" in html and "<td>m</td>" in html and "mean gap &lt;A &amp; B&gt;" in html
    png = base64.b64encode(ds.path("figures/gap.png").read_bytes()).decode()
    assert png in html
    assert json.loads((ds.root / "report.json").read_text())["capture"]["mode"] == "frontal"
