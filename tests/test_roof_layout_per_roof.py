"""roof_layout per roof (issue 25): the mosaic's roof mask split by the buildings' footprints (or,
without them or anchoring, by connected component), each roof's own occupancy beside the overall
one, which stays as it was. Synthetic mosaics and masks built here (no flight)."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from plugins.roof_layout import RoofLayoutStage, layout_figures, layout_record, occupancy, outline_band
from uvrsab_gcs.artefacts import Mosaic, Occupancy
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.geo import LocalFrame
from uvrsab_gcs.image_masks import edge_sigma_px
from uvrsab_gcs.site import Building, Site
from uvrsab_gcs.stages import NoSettings, StageContext

MPP = 0.05  # 5 cm per pixel; east = 0.05 x - 5, north = 5 - 0.05 y
ENU_FROM_CANVAS = [[MPP, 0.0, -5.0], [0.0, -MPP, 5.0]]
RMSE_PX = 0.4


def _masks():
    """Two flat roofs on a 300 x 500 mosaic: A (80 x 140 px) with a 20 x 20 px object, B (140 x 160
    px) with a 30 x 30 and a 10 x 40 px object, all well inside their roofs; a 40 px object on the
    ground between them (outside every roof)."""
    roof = np.zeros((300, 500), bool)
    nse = np.zeros_like(roof)
    roof[40:120, 40:180] = True  # A: 11200 px
    roof[60:200, 260:420] = True  # B: 22400 px
    nse[60:80, 80:100] = True  # on A: 400 px
    nse[100:130, 300:330] = True  # on B: 900 px
    nse[150:160, 350:390] = True  # on B: 400 px
    nse[250:255, 200:208] = True  # on the ground
    return roof, nse


def _mosaic(anchored=True) -> Mosaic:
    return Mosaic(anchored=anchored, units="m" if anchored else "px", gsd_m=MPP if anchored else None,
                  gsd_measured=anchored, m_per_px=MPP if anchored else None, canvas_px=[500, 300],
                  origin_enu_m=[0.0, 0.0, 0.0] if anchored else None,
                  enu_from_canvas=ENU_FROM_CANVAS if anchored else None, frames_total=12, frames_used=12,
                  frames_left_out=[], mosaics=[{}], breaks=[], rmse_px=RMSE_PX, gps_residual_m=None, pairs={},
                  timing={}, notes=[], roof_source="roof_mask stage (per-frame masks warped and fused, 12 of 12 "
                  "frames)", roof_measured=True)


def _footprint(x0, y0, x1, y1, off_m=(0.0, 0.0)) -> Polygon:
    """The ENU footprint of canvas box [x0, x1) x [y0, y1), shifted by ``off_m`` (a rough map)."""
    e0, e1 = MPP * x0 - 5.0 + off_m[0], MPP * x1 - 5.0 + off_m[0]
    n0, n1 = 5.0 - MPP * y1 + off_m[1], 5.0 - MPP * y0 + off_m[1]
    return Polygon([(e0, n0), (e1, n0), (e1, n1), (e0, n1)])


def _site(**footprints) -> Site:
    return Site(name="t", frame=LocalFrame(50.0, 8.0), buildings={
        name: Building(name=name, footprint_enu=fp, height_m=8.0) for name, fp in footprints.items()})


def _whole(roof, nse):
    s = edge_sigma_px(RMSE_PX)
    return occupancy(roof, nse, MPP, s, s, outline_band_px=outline_band(s))


def test_two_roofs_each_its_own_occupancy_the_overall_unchanged():
    roof, nse = _masks()
    # the map is rough: B's footprint 1 m east and 0.6 m south of its roof, A's 0.5 m short of its west side
    site = _site(A=_footprint(50, 40, 180, 120), B=_footprint(260, 60, 420, 200, off_m=(1.0, -0.6)))
    record, notes = layout_record(_mosaic(), roof, nse, None, None, site=site)
    whole = _whole(roof, nse)
    assert record.occupancy_pct == whole["occupancy_pct"] == pytest.approx(100 * 1700 / 33600)
    assert record.occupancy_uncertainty_pct == whole["occupancy_uncertainty_pct"]
    assert record.roof_px == 33600 and record.nse_px == 1700 and record.nse_outside_roof_px == 40
    assert list(record.roofs) == ["A", "B"]
    a, b = record.roofs["A"], record.roofs["B"]
    assert a["occupancy_pct"] == pytest.approx(100 * 400 / 11200) and b["occupancy_pct"] == pytest.approx(
        100 * 1300 / 22400)
    assert a["roof_area_m2"] == pytest.approx(11200 * MPP ** 2) and b["roof_area_m2"] == pytest.approx(28 * 2.0)
    assert a["nse_area_m2"] == pytest.approx(1.0) and b["nse_area_m2"] == pytest.approx(3.25)
    # each roof's 1 sigma is the formula's on that roof alone (the crop changes nothing)
    only_b = roof.copy()
    only_b[:, :250] = False
    assert b["occupancy_uncertainty_pct"] == pytest.approx(_whole(only_b, nse)["occupancy_uncertainty_pct"], rel=1e-12)
    assert 0 < a["occupancy_uncertainty_pct"] < a["occupancy_pct"]
    assert a["footprint"] == "site" and a["components"] == 1 and a["bbox_px"] == [40, 40, 140, 80]
    assert b["centre_enu"] == pytest.approx([MPP * 339.5 - 5.0, 5.0 - MPP * 129.5])
    assert sorted(o.area_px for o in record.objects if o.id in b["objects"]) == [400, 900]
    assert [o.area_px for o in record.objects if o.id in a["objects"]] == [400]
    figures = layout_figures(record, _mosaic())
    assert figures["A.occupancy_pct"].value == pytest.approx(3.571, abs=1e-3)
    assert figures["B.occupancy_pct"].value == pytest.approx(5.804, abs=1e-3)
    assert figures["B.occupancy_uncertainty_pct"].value == pytest.approx(b["occupancy_uncertainty_pct"], abs=1e-3)
    assert figures["occupancy_pct"].value == pytest.approx(5.060, abs=1e-3) and not notes


def test_a_roof_in_pieces_and_a_component_of_no_building():
    """A's roof cut in two by the mask (both pieces its), a shed no footprint reaches: in no roof."""
    roof, nse = _masks()
    roof[40:120, 108:112] = False  # A in two pieces
    roof[230:260, 20:50] = True  # a shed far from both footprints
    site = _site(A=_footprint(40, 40, 180, 120), B=_footprint(260, 60, 420, 200), C=_footprint(440, 250, 490, 290))
    record, notes = layout_record(_mosaic(), roof, nse, None, None, site=site)
    assert list(record.roofs) == ["A", "B"] and record.roofs["A"]["components"] == 2
    assert record.roofs["A"]["roof_px"] == 11200 - 320
    assert record.roof_px == 11200 - 320 + 22400 + 900
    assert any("900 roof px in 1 components" in n for n in notes)
    assert any("no roof on the mosaic for C" in n for n in notes)


def _dataset(tmp_path, anchored):
    roof, nse = _masks()
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    ds.write_image("stitch/nse_mask.png", nse.astype(np.uint8) * 255)
    _mosaic(anchored).save(ds, images=[np.full((300, 500, 3), 150, np.uint8)], roof=roof)
    return ds


def test_a_mosaic_without_anchoring_has_its_roofs_by_component(tmp_path):
    ds = _dataset(tmp_path, anchored=False)
    out = RoofLayoutStage().run(StageContext(ds, NoSettings()))
    layout = Occupancy.load(ds)
    assert list(layout.roofs) == ["roof1", "roof2"]  # the largest first
    r1, r2 = layout.roofs["roof1"], layout.roofs["roof2"]
    assert r1["roof_px"] == 22400 and r2["roof_px"] == 11200 and r1["footprint"] is None
    assert r1["occupancy_pct"] == pytest.approx(100 * 1300 / 22400) and r2["occupancy_pct"] == pytest.approx(
        100 * 400 / 11200)
    assert r1["roof_area_m2"] is None and r1["centre_enu"] is None  # pixels only
    assert out.figures["roof1.occupancy_pct"].value == pytest.approx(5.804, abs=1e-3)
    assert out.figures["occupancy_pct"].value == pytest.approx(100 * 1700 / 33600, abs=1e-3)
    on_disk = ds.read_json(Occupancy.FILE)
    assert on_disk["schema"] == "uvrsab.occupancy/1" and on_disk["roofs"]["roof2"]["nse_px"] == 400


def test_one_roof_is_the_overall_and_an_older_file_still_reads(tmp_path):
    ds = _dataset(tmp_path, anchored=True)
    roof = np.zeros((300, 500), bool)
    roof[40:120, 40:180] = True
    Mosaic.load(ds).save(ds, roof=roof)
    out = RoofLayoutStage().run(StageContext(ds, NoSettings()))
    on_disk = ds.read_json(Occupancy.FILE)
    only = on_disk["roofs"]["roof1"]
    for k in ("occupancy_pct", "occupancy_uncertainty_pct", "roof_area_m2", "nse_area_m2", "roof_px", "nse_px"):
        assert only[k] == on_disk[k], k
    assert on_disk["occupancy_pct"] == pytest.approx(100 * 400 / 11200)
    assert not [k for k in out.figures if "." in k]  # no per-roof figures repeating the overall ones
    # a roof_layout.json from before stage version 4 (no "roofs") still loads
    del on_disk["roofs"]
    ds.write_json(Occupancy.FILE, on_disk)
    assert Occupancy.load(ds).roofs is None


def test_the_stage_names_the_roofs_by_the_captures_site(tmp_path):
    """The capture's site (WGS84, in its own ENU frame) picks the roofs on an anchored mosaic."""
    frame = LocalFrame(50.0, 8.0)
    features = []
    for name, fp in (("A", _footprint(40, 40, 180, 120)), ("B", _footprint(260, 60, 420, 200))):
        e, n = np.asarray(fp.exterior.coords).T
        lat, lon, _ = frame.to_wgs84(e, n)
        features.append({"type": "Feature", "properties": {"name": name, "height_m": 8.0},
                         "geometry": {"type": "Polygon", "coordinates": [np.column_stack([lon, lat]).tolist()]}})
    ds = FlightDataset.create(tmp_path / "site", capture={"mode": "roof", "site": {"type": "FeatureCollection",
                                                                                   "features": features}})
    roof, nse = _masks()
    ds.write_image("stitch/nse_mask.png", nse.astype(np.uint8) * 255)
    # the site's frame is at its footprints' mean: the mosaic's ENU is that frame's (as the poses' are)
    shift = np.subtract(ds.site().buildings["A"].footprint_enu.bounds[:2], _footprint(40, 40, 180, 120).bounds[:2])
    mosaic = _mosaic()
    mosaic.enu_from_canvas = [[MPP, 0.0, -5.0 + shift[0]], [0.0, -MPP, 5.0 + shift[1]]]
    mosaic.save(ds, images=[np.full((300, 500, 3), 150, np.uint8)], roof=roof)
    out = RoofLayoutStage().run(StageContext(ds, NoSettings()))
    layout = Occupancy.load(ds)
    assert list(layout.roofs) == ["A", "B"] and layout.roofs["A"]["footprint"] == "site"
    assert out.figures["A.occupancy_pct"].value == pytest.approx(100 * 400 / 11200, abs=1e-3)
    assert out.figures["B.occupancy_pct"].value == pytest.approx(100 * 1300 / 22400, abs=1e-3)
