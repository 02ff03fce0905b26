"""Roofs that measure the same from every frame (issue 25, item 3): per roof the area from every
frame that holds it whole, their spread (``area_cv_pct``) beside the area, and the frames that
disagree named; no spread under 3 such frames or for a roof fused from pieces. Small synthetic
masks and poses, no rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from tests.test_roof_area import _nadir_pose, _views_of_roofs


def _entry(frame, area, touches=False, excluded=None):
    e = {"frame": frame, "touches_border": touches, "area_m2": area}
    if excluded:
        e["excluded"] = excluded
    return e


def test_the_spread_is_the_sample_cv_of_the_frames_that_hold_the_roof_whole():
    from plugins.roof_area.repeatability import area_spread, spread_notes

    per_frame = [_entry("f0", 100.0), _entry("f1", 102.0), _entry("f2", 98.0), _entry("f3", 101.0),
                 _entry("f4", 99.0),
                 _entry("f5", 61.0, touches=True, excluded="roof touches the frame border"),  # a cut roof
                 _entry("f6", None, excluded="camera below the roof plane")]
    s = area_spread(per_frame, "formula")
    assert [r["frame"] for r in s["area_per_frame"]] == ["f0", "f1", "f2", "f3", "f4"]
    # mean 100, squared deviations 0 + 4 + 4 + 1 + 1 = 10 over n - 1 = 4: sd 1.5811
    assert s["area_cv_pct"] == pytest.approx(100 * math.sqrt(10 / 4) / 100, abs=1e-3)
    assert s["area_cv_why"] is None and s["area_per_frame_median_m2"] == 100.0
    # MAD 1 m2: 3 robust sigma = 4.45 % (above the 2 % floor); nobody is that far off
    assert s["disagree_threshold_pct"] == pytest.approx(3 * 1.4826, abs=1e-3)
    assert s["frames_disagreeing"] == [] and s["area_cv_agreeing_pct"] == s["area_cv_pct"]
    assert spread_notes("A", s) == []  # within 2 %: nothing to say
    # frames that scatter (CV 62 %) with none singled out: a note says the spread is over 2 %
    wide = area_spread([_entry(f"h{k}", a) for k, a in enumerate([250.0, 170.0, 55.0])], "formula")
    assert wide["frames_disagreeing"] == [] and wide["area_cv_pct"] > 2.0
    assert "spread" in spread_notes("A", wide)[0] and "no single frame" in spread_notes("A", wide)[0]
    # frames that agree to within 0.1 %: the floor of 2 % is the threshold, 2.5 % off is named
    tight = area_spread([_entry(f"g{k}", a) for k, a in enumerate([200.0, 200.1, 199.9, 200.0, 205.0])], "formula")
    assert tight["disagree_threshold_pct"] == 2.0
    assert tight["frames_disagreeing"] == [{"frame": "g4", "area_m2": 205.0, "deviation_pct": 2.5}]
    assert tight["area_cv_agreeing_pct"] == pytest.approx(100 * np.std([200.0, 200.1, 199.9, 200.0], ddof=1) / 200.0,
                                                          abs=1e-3)


def test_under_three_whole_frames_or_a_roof_in_pieces_has_no_spread_and_says_why():
    from plugins.roof_area.repeatability import area_spread

    two = area_spread([_entry("f0", 100.0), _entry("f1", 120.0), _entry("f2", 70.0, touches=True)], "formula")
    assert two["area_cv_pct"] is None and "only 2 frames hold the roof whole" in two["area_cv_why"]
    assert two["frames_disagreeing"] == [] and len(two["area_per_frame"]) == 2
    cut = [_entry(f"f{k}", 40.0 + k, touches=True, excluded="roof touches the frame border") for k in range(6)]
    for method in ("fused", "mosaic"):
        s = area_spread(cut, method)
        assert s["area_cv_pct"] is None and s["area_per_frame"] == [] and s["frames_disagreeing"] == []
        assert "no frame holds the roof whole" in s["area_cv_why"] and "all 6 frames" in s["area_cv_why"]


# -- through the stage: two buildings, one bad mask ----------------------------------------------

K = np.array([[230.0, 0, 160], [0, 230.0, 90], [0, 0, 1]])
SIZE = (320, 180)
UP_M, ROOF_Z_M = 55.0, 9.0  # 46 m above the roof: 0.2 m a pixel, the frame 64 x 36 m on the roof
CENTRES_E = [0.0, 1.4, 2.8, 4.2, 5.6, 7.0]  # 7 px apart: the same roof pixels in every frame
BAD = 3  # this frame's mask of A takes 8 px of paving along its east side (+13 %)


def _geo(rings):
    from uvrsab_gcs.geo import LocalFrame

    origin = LocalFrame(26.5123, 80.2329, 126.0)
    feats = []
    for name, ring in rings.items():
        coords = [[float(lo), float(la)] for la, lo, _ in (origin.to_wgs84(e, n, 0.0) for e, n in ring + ring[:1])]
        feats.append({"type": "Feature", "properties": {"name": name, "height_m": ROOF_Z_M, "roof": "flat",
                                                        "ground_alt_m": 126.0},
                      "geometry": {"type": "Polygon", "coordinates": [coords]}})
    return {"type": "FeatureCollection", "features": feats}


def _dataset(tmp_path):
    """Six nadir frames over A (12 x 8 m, whole in all) and B (5 x 8 m near the frames' east edge,
    whole in the last two only): each frame's roof mask drawn from the site's footprints."""
    from tests.strecha_data import camera_json
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.site import site_from_geojson

    rect = lambda x0, y0, x1, y1: [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]  # noqa: E731
    geo = _geo({"A": rect(-6.0, -4.0, 6.0, 4.0), "B": rect(31.5, -4.0, 36.5, 4.0)})
    site = site_from_geojson(geo)
    fps = [site.buildings[n].footprint_enu for n in ("A", "B")]
    # the site's ENU frame has its own origin: the poses are in it, the roofs where it puts them
    # (half a pixel off A's centre: no roof edge on a pixel centre, 60 x 40 px in every frame)
    o = np.array(fps[0].centroid.coords[0]) + 0.1
    centres = [(o[0] + e, o[1], UP_M) for e in CENTRES_E]
    views = _views_of_roofs([(box(*fp.bounds), ROOF_Z_M) for fp in fps], centres, K, SIZE)
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof", "site": geo, "buildings": ["A", "B"]})
    poses = [{"east_m": float(c[0]), "north_m": float(c[1]), "up_m": UP_M, "alt_rel_m": UP_M, "yaw_deg": 0.0,
              "gimbal_yaw_deg": 0.0, "gimbal_pitch_deg": -90.0, "has_position": True} for c in centres]
    written = ds.write_frames([(f"f_{k}.png", np.full((SIZE[1], SIZE[0], 3), 120, np.uint8))
                               for k in range(len(centres))], poses=poses)
    with ds.writing_masks("roof_mask") as mw:
        for k, f in enumerate(written):
            a = views[0][k][0].copy()
            if k == BAD:
                ys, xs = np.nonzero(a)
                a[ys.min():ys.max() + 1, xs.max() + 1:xs.max() + 9] = True
            mw.write(f, a | views[1][k][0])
    ds.write_json("camera.json", camera_json(K, SIZE))
    return ds


def test_a_frame_with_a_bad_mask_is_named_and_the_spread_is_published_per_roof(tmp_path, monkeypatch):
    from plugins.roof_area import RoofAreaSettings, RoofAreaStage
    from plugins.roof_area import plane as roof_planes
    from uvrsab_gcs.stages import StageContext

    ds = _dataset(tmp_path)
    monkeypatch.setattr(roof_planes, "roof_plane", lambda ctx, picked: {  # as if measured by parallax
        "source": "parallax", "z_roof_m": ROOF_Z_M, "sigma_m": 0.05, "pairs": []})
    stage = RoofAreaStage()
    out = stage.run(StageContext(ds, RoofAreaSettings(use_sfm=False, height_check=False, method="formula")))
    art = ds.read_json("roof_area.json")
    a, b = art["buildings"]["A"], art["buildings"]["B"]
    assert len(a["area_per_frame"]) == 6 and a["frames_used"] == 6
    areas = {r["frame"]: r["area_m2"] for r in a["area_per_frame"]}
    good = [v for f, v in areas.items() if not f.endswith(f"f_{BAD}.png")]
    assert max(good) - min(good) < 1e-6 and good[0] == pytest.approx(96.0, rel=0.01)  # 60 x 40 px of 0.2 m
    assert a["area_cv_pct"] == pytest.approx(100 * np.std(list(areas.values()), ddof=1) / np.mean(list(areas.values())),
                                             abs=1e-3)
    assert a["area_cv_pct"] > 4.0  # the bad frame's 13 % shows in the spread over all frames ...
    assert a["area_cv_agreeing_pct"] == pytest.approx(0.0, abs=1e-6)  # ... not in the others'
    assert [d["frame"] for d in a["frames_disagreeing"]] == [f"frames/f_{BAD}.png"]
    assert a["frames_disagreeing"][0]["deviation_pct"] == pytest.approx(100 * 8 / 60, abs=0.5)
    assert a["area_m2"] == pytest.approx(good[0], rel=1e-6)  # the median is not moved by it
    note = next(n for n in out.notes if "disagree" in n)
    assert note.startswith("A: 1 of 6 frames") and f"frames/f_{BAD}.png" in note and "+13.3 %" in note
    # B: whole in two frames only (the others cut it at the border): an area, no spread, the reason
    assert len(b["area_per_frame"]) == 2 and b["area_cv_pct"] is None
    assert "only 2 frames hold the roof whole" in b["area_cv_why"]
    assert not any(n.startswith("B:") and "disagree" in n for n in out.notes)
    # the figures: A's unprefixed as its other figures, B's under "B."; the existing names kept
    figs = out.figures
    assert figs["area_cv_pct"].value == a["area_cv_pct"] and figs["area_cv_pct"].unit == "%"
    assert f"frames/f_{BAD}.png" in figs["area_cv_pct"].source
    assert figs["B.area_cv_pct"].value is None and "only 2 frames" in figs["B.area_cv_pct"].source
    assert {"area_m2", "area_uncertainty_m2", "B.area_m2", "frames_used"} <= set(figs)
    # the report's roof section: a row per roof with its spread and the frames that disagree
    from uvrsab_gcs.report import build_report
    from uvrsab_gcs.report.page import render_html
    from uvrsab_gcs.stages import run_stages

    res = run_stages(ds, ["roof_area"], {"roof_area": {"use_sfm": "false", "height_check": "false",
                                                       "method": "formula"}}, stages={"roof_area": stage})
    assert res["stages"]["roof_area"]["status"] == "ok"
    html = render_html(build_report(ds), [ds])
    table = html.split("frames holding it whole", 1)[1].split("</table>", 1)[0]
    assert f"frames/f_{BAD}.png (+13.3 %)" in table and f"{a['area_cv_pct']:.2f} %" in table
    assert "only 2 frames hold the roof whole" in table


def test_a_roof_no_frame_holds_whole_is_fused_and_has_no_spread(monkeypatch):
    """320x180 frames 15 m above a 20 x 16 m roof: every frame cuts it; the area is fused from the
    pieces and no spread over frames is made up for it."""
    from types import SimpleNamespace

    from plugins.roof_area import RoofAreaSettings
    from plugins.roof_area import plane as roof_planes
    from plugins.roof_area.building import measure_building
    from plugins.roof_area.context import RoofContext
    from plugins.roof_area.outputs import figures

    roof = box(-10, -8, 10, 8)
    centres = [(x, y, 27.0) for y in np.arange(-12.0, 13.0, 6.0) for x in np.arange(-14.0, 15.0, 4.0)]
    views = _views_of_roofs([(roof, 12.0)], centres, K, SIZE)[0]
    frames, masks = [], {}
    for k, ((mask, _, _), c) in enumerate(zip(views, centres)):
        f = SimpleNamespace(file=f"frames/f_{k:03d}.png", pose=_nadir_pose(*c))
        frames.append(f)
        masks[f.file] = mask
    monkeypatch.setattr(roof_planes, "roof_plane", lambda ctx, picked: {
        "source": "parallax", "z_roof_m": 12.0, "sigma_m": 0.02, "pairs": []})
    b = SimpleNamespace(name="A", footprint_enu=roof, height_m=12.0)
    ctx = RoofContext(K=K, dist=None, size=SIZE, settings=RoofAreaSettings(simplify_m=0.1, height_check=False),
                      frames=frames, masks=masks, building=b)
    r = measure_building(ctx)
    assert r["method"] == "fused" and r["area_m2"] == pytest.approx(roof.area, rel=0.03)
    assert r["frames_touching_border"] == r["frames_seen"] > 0
    assert r["area_per_frame"] == [] and r["area_cv_pct"] is None and r["frames_disagreeing"] == []
    assert "no frame holds the roof whole" in r["area_cv_why"] and "fused on the roof plane" in r["area_cv_why"]
    fig = figures(r, 230.0)["area_cv_pct"]
    assert fig.value is None and "no frame holds the roof whole" in fig.source
