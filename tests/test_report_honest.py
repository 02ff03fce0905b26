"""The report says what a reader must know (issue 26, item 3): each figure's provenance and source,
a banner when an input is simulated, an estimated height marked, every ± with its unit and
"1 sigma", m² in the text, an occupancy with its 1 sigma, an area its own stage doubts shown with
the doubt and no error bar, one line of caption per picture, a legend on the overlays, the example
roof mask from the frame that shows the roof, and no "mosaics 1" beside "2 separate mosaics"."""

from __future__ import annotations

import csv
import html as html_lib
import json
import re

import cv2
import numpy as np
import pytest

from report_sites import NOT_CONFIDENT_NOTE, SIMULATED, demo_flight, flight, user_site_flight
from uvrsab_gcs.cli import main
from uvrsab_gcs.report import build_report, fmt_pm, human_text, write_report


def _text(html: str) -> str:
    """What a reader sees: the page without tags, styles and embedded pictures."""
    html = re.sub(r"<style>.*?</style>", "", html, flags=re.S)
    html = re.sub(r"<img[^>]*>", "", html)
    return html_lib.unescape(re.sub(r"<[^>]+>", " ", html))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    ds = demo_flight(tmp_path_factory.mktemp("demo") / "ds")
    html_path, _, rep = write_report(ds)
    return ds, rep, html_path.read_text()


@pytest.fixture(scope="module")
def user(tmp_path_factory):
    ds = user_site_flight(tmp_path_factory.mktemp("user") / "ds")
    html_path, _, rep = write_report(ds)
    return ds, rep, html_path.read_text()


def test_every_figure_carries_its_provenance_and_source(user):
    ds, rep, html = user
    rows = {r["parameter"]: r for r in rep["parameters"]}
    assert rows["gap_m"]["provenance"] == "measured"
    assert (rows["storey_height_m"]["provenance"], rows["storey_height_m"]["source"]) == \
        ("assumed", "default storey height 3.0 m")
    assert (rows["footprint_area_m2"]["provenance"], rows["footprint_area_m2"]["source"]) == \
        ("map", "site file footprint")
    text = _text(html)
    assert "default storey height 3.0 m" in text and "site file footprint" in text  # the sources, shown
    for prov in ("measured", "assumed", "map"):
        assert f"prov-{prov}" in html
    csv_rows = list(csv.DictReader(ds.path("report.csv").open()))
    assert {(r["parameter"], r["provenance"]) for r in csv_rows} >= {("storey_height_m", "assumed"),
                                                                     ("footprint_area_m2", "map")}
    gap = next(f for f in rep["findings"] if f["kind"] == "gap")
    assert gap["provenance"] == "measured" and gap["marks"] == []


def test_a_simulated_flight_has_a_banner_at_the_top(demo, user):
    _, rep, html = demo
    measured_there = sum(1 for r in rep["parameters"] if r["provenance"] == "simulated")
    assert measured_there > 10  # the stages' measured figures, published as simulated
    assert rep["simulated"] == [{"dataset": "ds", "simulated": SIMULATED, "figures_simulated": measured_there}]
    assert {r["provenance"] for r in rep["parameters"]} == {"simulated", "map", "assumed"}
    body = html.split("<body>", 1)[1]
    banner = body.index("class='banner'")
    assert banner < body.index("<section")  # before every section, the findings included
    assert SIMULATED in _text(body[banner:body.index("<section")])
    gap = next(f for f in rep["findings"] if f["kind"] == "gap")
    assert gap["provenance"] == "simulated" and "simulated" in gap["marks"]
    assert "class='banner'" not in user[2] and user[1]["simulated"] == []


def test_a_simulated_figure_alone_raises_the_banner(tmp_path):
    """No capture mark, but a stage published a figure as simulated."""
    from results_fixtures import StandIn
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import Figure, StageOutput, run_stages

    class Sim(StandIn):
        name = "sim"
        writes = ("sim.json",)

        def run(self, ctx):
            ctx.dataset.write_json("sim.json", {}, by=self.name)
            return StageOutput(figures={"gap_m": Figure(3.0, "m", "gap", provenance="simulated", source="sim")})

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal", "buildings": ["A", "B"]})
    ds.write_frames([("f.jpg", np.zeros((8, 8, 3), np.uint8))])
    run_stages(ds, None, stages={"sim": Sim()})
    html_path, _, rep = write_report(ds)
    assert rep["simulated"][0]["figures_simulated"] == 1 and "class='banner'" in html_path.read_text()


def test_a_height_from_osm_levels_is_marked_estimated(user, demo):
    _, rep, html = user
    heights = {f["subject"][0]: f for f in rep["findings"] if f["kind"] == "building height"}
    assert heights["A"]["value"] == 12.0 and heights["A"]["marks"] == ["estimated"]  # 4 levels x 3 m
    assert heights["B"]["value"] == 9.0 and heights["B"]["marks"] == ["from the map"]  # height=9 in OSM
    assert rep["heights"]["A"]["estimated"] and not rep["heights"]["B"]["estimated"]
    pounding = [s for s in rep["screening"] if s["indicator"].startswith("pounding")]
    assert pounding and all(s["heights_estimated"] == ["A"] and "A estimated" in s["basis"] for s in pounding)
    findings = html.split("<section id='summary'>", 1)[1].split("</section>", 1)[0]
    row = next(r for r in findings.split("<tr>") if "building height" in r and "<td>A</td>" in r)
    assert "estimated" in _text(row)
    demo_heights = [f for f in demo[1]["findings"] if f["kind"] == "building height"]
    assert demo_heights and all("estimated" not in f["marks"] for f in demo_heights)  # the demo's are given


def test_every_plus_minus_has_its_unit_and_one_sigma(user):
    _, rep, html = user
    text = _text(html)
    assert "2.991 m ± 0.015 m (1 sigma)" in text  # the gap (0.0148 m given to two digits)
    assert "254.0 m² ± 3.2 m² (1 sigma)" in text  # B's roof area
    assert "2.991 m ± 0.015 m (1 sigma) and L2 2.990 m ± 0.016 m (1 sigma)" in text  # a stage's note
    assert "+-" not in text and "+/-" not in text
    for m in re.finditer(r"±", text):  # each ± between two values with the same unit, then "(1 sigma"
        after = text[m.end():m.end() + 40]
        assert re.match(r" \d[\d.]*( (m²|m|%))? \(1 sigma", after), after
    assert not re.search(r"(?<![\w/.])m2\b", text)  # one unit style: m² (names like area_m2 stay)
    assert fmt_pm(0.8366934246327118, 0.0123, "%") == "0.837 % ± 0.012 % (1 sigma)"
    assert human_text("roof area on the mosaic 309.0 m2, roof_area stage 300.0 m2") == \
        "roof area on the mosaic 309.0 m², roof_area stage 300.0 m²"


def test_occupancy_is_shown_with_its_one_sigma(user):
    _, rep, html = user
    occ = next(f for f in rep["findings"] if f["kind"] == "occupancy")
    assert (occ["uncertainty"], occ["uncertainty_unit"]) == (0.21, "%")
    assert "1.30 % ± 0.21 % (1 sigma)" in _text(html)


def test_occupancy_uncertainty_from_the_outlines():
    """Half a pixel along each outline: many small objects (a long outline for their area) are less
    certain than one object of the same area; a bigger roof makes the share more certain."""
    from plugins.roof_layout import occupancy

    roof = np.zeros((200, 200), bool)
    roof[20:180, 20:180] = True
    one = np.zeros_like(roof)
    one[50:90, 50:90] = True  # 1600 px in one object
    many = np.zeros_like(roof)
    for y in range(30, 170, 14):
        for x in range(30, 150, 14):
            many[y:y + 4, x:x + 4] = True
    many_px = int((many & roof).sum())
    one_same = np.zeros_like(roof)
    side = int(round(np.sqrt(many_px)))
    one_same[60:60 + side, 60:60 + side] = True
    a, b = occupancy(roof, one_same, 0.05), occupancy(roof, many, 0.05)
    assert a["occupancy_pct"] == pytest.approx(b["occupancy_pct"], rel=0.05)
    assert b["occupancy_uncertainty_pct"] > 3 * a["occupancy_uncertainty_pct"] > 0
    # the model, from its parts: sigma_N = 0.5 boundary px, sigma_R = 0.5 boundary px
    o = occupancy(roof, one, 0.05)
    n, r = 1600, 160 * 160
    expect = 100 * np.hypot(0.5 * o["nse_edge_px"] / r, (n / r) * 0.5 * o["roof_edge_px"] / r)
    assert o["nse_edge_px"] == 4 * 40 - 4 and o["roof_edge_px"] == 4 * 160 - 4
    assert o["occupancy_uncertainty_pct"] == pytest.approx(expect)
    assert o["nse_area_uncertainty_m2"] == pytest.approx(0.5 * o["nse_edge_px"] * 0.05 ** 2)
    # edges known less well (a blurred mosaic, a detector that moves them): a larger 1 sigma, in proportion
    wide = occupancy(roof, one, 0.05, nse_edge_sigma_px=3.0, roof_edge_sigma_px=3.0)
    assert wide["occupancy_uncertainty_pct"] == pytest.approx(6 * o["occupancy_uncertainty_pct"])


def test_the_roof_layout_stage_publishes_occupancy_with_its_one_sigma(tmp_path):
    from plugins.roof_layout import RoofLayoutStage
    from uvrsab_gcs.artefacts import Mosaic, NseObjects
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    mosaic = np.full((120, 160, 3), 150, np.uint8)
    roof = np.zeros((120, 160), np.uint8)
    roof[20:100, 20:140] = 255
    nse = np.zeros_like(roof)
    nse[40:60, 40:70] = 255
    ds.write_image("stitch/mosaic.png", mosaic, by="stitch")
    ds.write_image("stitch/roof_mask.png", roof, by="stitch")
    ds.write_image("stitch/nse_mask.png", nse, by="nse")
    Mosaic(anchored=True, units="m", gsd_m=0.05, gsd_measured=True, m_per_px=0.05, canvas_px=[160, 120],
           origin_enu_m=[0.0, 0.0, 0.0], enu_from_canvas=[[0.05, 0, 0], [0, -0.05, 0]], frames_total=9, frames_used=9,
           frames_left_out=[], mosaics=[{}], breaks=[], rmse_px=0.4, gps_residual_m=None, pairs={}, timing={},
           notes=[], roof_source="roof_mask stage", roof_measured=True, roof_mask="stitch/roof_mask.png").save(ds)
    NseObjects(backend="classical", height_test=False, objects=1, nse_px=600, nse_boundary_px=96, edge_sigma_px=2.0,
               roof_px=9600, roof_boundary_px=396, nse_area_m2=1.5).save(ds)
    res = run_stages(ds, ["roof_layout"], stages={"roof_layout": RoofLayoutStage()})["stages"]["roof_layout"]
    assert res["status"] == "ok", res.get("error")
    figs = res["figures"]
    assert figs["occupancy_pct"]["value"] == pytest.approx(100 * 600 / 9600, abs=1e-3)
    assert 0 < figs["occupancy_uncertainty_pct"]["value"] < figs["occupancy_pct"]["value"]
    # the objects' edges as far off as nse says (2 px), the roof's by the mosaic's misfit and half a pixel
    from plugins.roof_layout import edge_sigma_px, occupancy

    expect = occupancy(roof > 0, nse > 0, 0.05, 2.0, edge_sigma_px(0.4))["occupancy_uncertainty_pct"]
    assert figs["occupancy_uncertainty_pct"]["value"] == pytest.approx(expect, abs=1e-3)
    assert edge_sigma_px(0.4) == pytest.approx(np.hypot(0.5, 0.4))
    assert expect > 3 * occupancy(roof > 0, nse > 0, 0.05)["occupancy_uncertainty_pct"]  # not half a pixel
    assert ds.read_json("roof_layout.json")["occupancy_uncertainty_pct"] == pytest.approx(
        figs["occupancy_uncertainty_pct"]["value"], abs=1e-3)
    occ = next(f for f in build_report(ds)["findings"] if f["kind"] == "occupancy")
    assert occ["uncertainty"] == figs["occupancy_uncertainty_pct"]["value"]


def test_an_area_its_stage_doubts_shows_the_doubt_and_no_error_bar(user):
    _, rep, html = user
    a = next(f for f in rep["findings"] if f["kind"] == "roof area" and f["subject"] == ["A"])
    assert a["confident"] is False and a["uncertainty"] is None and a["uncertainty_stage"] == 1.7
    assert a["warnings"] == [NOT_CONFIDENT_NOTE]
    b = next(f for f in rep["findings"] if f["kind"] == "roof area" and f["subject"] == ["B"])
    assert b["confident"] and b["uncertainty"] == 3.2  # the note names A only
    text = _text(html)
    assert "309.0 m² ± 1.7" not in text and "309 m² ± 1.7" not in text
    roof = _text(html.split("<section id='roof'>", 1)[1].split("</section>", 1)[0])
    assert "309.0 m² (no confident area: no 1 sigma given)" in roof and "no confident area; the area" in roof
    summary = _text(html.split("<section id='summary'>", 1)[1].split("</section>", 1)[0])
    assert "309.0 m² (no confident area" in summary and "roof not fully visible" in summary


def test_every_picture_has_a_one_line_caption_not_a_path(tmp_path):
    from results_fixtures import make_dataset

    ds = make_dataset(tmp_path / "ds", "roof", ("distance", "roof_area", "roof_layout"))
    html = write_report(ds)[0].read_text()
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", html, flags=re.S)
    assert len(captions) >= 5  # the site map, two distance pictures, the roof mask, the mosaic, the plan
    for c in captions:
        c = _text(c).strip()
        assert "\n" not in c and 20 < len(c) < 260, c
        assert not re.search(r"figures/|\.png|\.jpg", c), c  # what to look at, not where the file is
    assert any("check that each plane lies on its facade" in _text(c) for c in captions)


def _overlay_case():
    img = np.full((120, 200, 3), 128, np.uint8)
    mask = np.zeros((120, 200), bool)
    mask[30:90, 50:150] = True
    return img, mask


def test_every_overlay_has_a_legend(tmp_path):
    """The pictures that tint or outline something carry a legend strip under them, with a
    swatch of each colour the overlay uses."""
    from plugins.nse import NseStage  # noqa: F401 (the plugin imports its legend)
    from plugins.roof_layout import overlay_picture
    from uvrsab_gcs.overlay_legend import tinted

    img, mask = _overlay_case()
    nse = np.zeros_like(mask)
    nse[40:50, 60:80] = True
    out = overlay_picture(img, mask, nse, [{"bbox_px": [60, 40, 20, 10]}])
    assert out.shape[0] > img.shape[0] and out.shape[1] == img.shape[1]
    strip = out[img.shape[0]:]
    for colour in (tinted((128, 128, 128), (0, 200, 0), 0.25), tinted((128, 128, 128), (0, 0, 255), 0.6)):
        assert (np.abs(strip.astype(int) - colour).max(axis=2) <= 2).sum() > 20, colour
    assert (strip < 110).all(axis=2).sum() > 20  # the labels' text


def test_the_vegetation_overlay_has_a_legend(tmp_path):
    from plugins.vegetation import VegetationStage
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.overlay_legend import tinted
    from uvrsab_gcs.stages import run_stages

    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "frontal"})
    img = np.full((60, 80, 3), (60, 60, 60), np.uint8)
    img[10:50, 10:40] = (40, 160, 40)  # grass
    ds.write_frames([("f0.png", img)])
    res = run_stages(ds, ["vegetation"], stages={"vegetation": VegetationStage()})["stages"]["vegetation"]
    assert res["status"] == "ok", res.get("error")
    pic = ds.read_image("figures/vegetation_overlay.jpg")
    assert pic.shape[0] > 60 and pic.shape[1] == 160
    strip = pic[60:]
    swatch = tinted((128, 128, 128), (255, 0, 255), 0.5)
    assert (np.abs(strip.astype(int) - swatch).max(axis=2) <= 12).sum() > 20  # the magenta swatch (JPEG)


def _example_roof_mask(tmp_path, monkeypatch, masks, used):
    """The roof_mask stage's example picture (its frame part) for frames of grey 40, 120, 200...
    whose masks (and the site's buildings seeding them) are ``masks`` and ``used``."""
    from plugins.roof_mask import RoofMaskStage
    from uvrsab_gcs.camera import load_camera
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import run_stages

    H, W = masks[0].shape
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    ds.write_frames([(f"f{k}.png", np.full((H, W, 3), 40 + 80 * k, np.uint8)) for k in range(len(masks))])
    K = np.array([[100.0, 0, W / 2], [0, 100.0, H / 2], [0, 0, 1]])
    ds.write_json("camera.json", {**load_camera("sim_720p").as_dict(), "distortion": [0.0] * 5, "K": K.tolist(),
                                  "frame_width_px": W, "frame_height_px": H}, by="ingest")
    calls = iter(range(len(masks)))

    def fake(self, img, *a, **k):
        i = next(calls)
        return masks[i], used[i]

    monkeypatch.setattr(RoofMaskStage, "_frame_mask", fake)
    res = run_stages(ds, ["roof_mask"], stages={"roof_mask": RoofMaskStage()})["stages"]["roof_mask"]
    assert res["status"] == "ok", res.get("error")
    pic = ds.read_image("figures/roof_mask_overlay.jpg")
    assert pic.shape[0] > H  # the legend strip below
    return pic[:H]


def _tinted_grey(pic, region, grey) -> bool:
    """The region holds frame grey ``grey`` tinted red by the overlay (red high, blue half the grey)."""
    inside = pic[region].astype(int)
    return abs(inside[..., 2].mean() - (0.5 * grey + 0.5 * 255)) < 12 and abs(inside[..., 0].mean() - grey / 2) < 12


def test_the_example_roof_mask_is_the_frame_that_shows_the_roof(tmp_path, monkeypatch):
    """A first frame with a small blob on the paving (clear of the border) and a later frame
    whose mask is the whole roof: the example picture is the later one."""
    H, W = 90, 120
    masks = [np.zeros((H, W), bool) for _ in range(3)]
    masks[0][60:66, 10:18] = True  # a blob on the paving
    masks[1][15:75, 20:100] = True  # the roof, whole
    masks[2][0:80, 0:110] = True  # the roof cut by the border
    pic = _example_roof_mask(tmp_path, monkeypatch, masks, [[], [], []])
    assert _tinted_grey(pic, np.s_[20:70, 25:95], 120)


def test_the_example_roof_mask_is_of_a_building_flown(tmp_path, monkeypatch):
    """A low roof flight: no frame holds the flown roof whole. A frame with no footprint in view
    (its mask seeded at the centre: another roof, or paving) must not be the example; of the
    frames seeded by the flown building, the one with most of the roof and of its edge."""
    H, W = 90, 120
    masks = [np.zeros((H, W), bool) for _ in range(3)]
    masks[0][20:70, 30:90] = True  # clear of the border, but seeded at the centre (no building in view)
    masks[1][0:90, 0:120] = True  # building A filling the frame: no edge seen
    masks[2][0:60, 0:80] = True  # building A cut on two sides, its other two edges in view
    pic = _example_roof_mask(tmp_path, monkeypatch, masks, [[], ["A"], ["A"]])
    assert _tinted_grey(pic, np.s_[10:50, 10:70], 200)


def test_mosaic_count_and_the_chain_notes_agree():
    """A frame that matched no other is left out, not counted as a second mosaic: the stage's
    ``mosaics`` figure counts the components of two frames or more, and the notes say the same."""
    from plugins.stitch.chain import component_notes

    notes = component_notes([list(range(20)), [20]])
    assert not any("separate mosaics" in n for n in notes)
    assert any("1 frame(s) matched no other frame" in n and "20" in n for n in notes)
    two = component_notes([list(range(12)), list(range(12, 20)), [20]])
    assert any("2 separate mosaics (sizes 12, 8)" in n for n in two)


def test_report_json_keeps_its_contract(user):
    """The names that existed stay (the JSON twin and ``--json`` are a contract); the new ones are added."""
    _, rep, _ = user
    for key in ("title", "sites", "datasets", "findings", "screening", "parameters", "warnings", "heights_m",
                "dataset", "capture", "stages"):
        assert key in rep
    assert {"heights", "simulated"} <= set(rep)  # added
    f = rep["findings"][0]
    assert {"kind", "subject", "value", "unit", "uncertainty", "mode", "source", "stage"} <= set(f)
    assert {"provenance", "figure_source", "marks", "confident", "warnings", "uncertainty_unit", "text"} <= set(f)
    assert {"provenance", "source"} <= set(rep["parameters"][0])
    assert json.loads(json.dumps(rep, default=str))


def test_cli_report_of_a_simulated_flight(tmp_path, capsys):
    from simlogs.demo_site import demo_site_geojson

    ds = flight(tmp_path / "ds", demo_site_geojson(), SIMULATED, stages=("distance",), mode="frontal")
    assert main(["report", str(ds.root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["simulated"][0]["simulated"] == SIMULATED
    assert any(w.startswith("simulated flight") for w in out["warnings"]["ds"])
    assert main(["report", str(ds.root)]) == 0
    assert "simulated input (ds): the report says so in a banner" in capsys.readouterr().out


def test_cli_report_says_which_heights_are_estimated(tmp_path, capsys):
    ds = user_site_flight(tmp_path / "ds")
    assert main(["report", str(ds.root)]) == 0
    out = capsys.readouterr().out
    assert "height of A estimated from OSM building:levels" in out and "simulated" not in out
