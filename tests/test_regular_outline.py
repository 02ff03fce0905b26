"""The regular building outline (plugins/roof_area/regular.py, outline.plan_outline) on generated
footprints: rectangles, L, U/C, T and other plans of 100 to 800 m2 at any rotation, rasterised at a
roof flight's 2 to 5 cm per pixel with the raggedness a segmenter leaves (bites and bumps of 1 to
2 m, a clipped corner, a wavy edge). On every one: the class right, the re-entrant ratio within
0.05 of the true footprint's, no irregularity flag on a rectangle, the area within 2 %.

Run with ``-s`` to see the plan-shape table."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from plugins.roof_area.area import outline_px
from plugins.roof_area.outline import plan_outline
from plugins.roof_area.regular import regular_outline
from plugins.roof_area.shape import plan_shape
from simlogs.demo_table import truth_shape_class

SETTINGS = SimpleNamespace(simplify_m=None, regular_notch_m=2.0)


# -- footprints in their own axes (W along x, H along y) ------------------------------------------


def _rect(rng, area_m2):
    aspect = rng.uniform(1.0, 2.5)
    w = math.sqrt(area_m2 * aspect)
    return box(0, 0, w, area_m2 / w)


def _outer(rng, area_m2, solid_share):
    """The outer rectangle whose area is ``area_m2 / solid_share``."""
    return _rect(rng, area_m2 / solid_share).bounds[2:]


def _l_plan(rng, area_m2):
    fx, fy = rng.uniform(0.3, 0.6, 2)
    w, h = _outer(rng, area_m2, 1 - fx * fy)
    return box(0, 0, w, h).difference(box(w * (1 - fx), h * (1 - fy), w + 1, h + 1))


def _u_plan(rng, area_m2):
    fx, fy = rng.uniform(0.3, 0.45), rng.uniform(0.35, 0.6)
    w, h = _outer(rng, area_m2, 1 - fx * fy)
    return box(0, 0, w, h).difference(box(w * (0.5 - fx / 2), h * (1 - fy), w * (0.5 + fx / 2), h + 1))


def _t_plan(rng, area_m2):
    stem, fy = rng.uniform(0.3, 0.45), rng.uniform(0.35, 0.6)
    w, h = _outer(rng, area_m2, 1 - (1 - stem) * fy)
    side = w * (1 - stem) / 2
    return box(0, 0, w, h).difference(box(-1, -1, side, h * fy)).difference(box(w - side, -1, w + 1, h * fy))


def _cross_plan(rng, area_m2):
    fx, fy = rng.uniform(0.28, 0.35, 2)
    w, h = _outer(rng, area_m2, 1 - 4 * fx * fy)
    out = box(0, 0, w, h)
    for x0, y0 in ((-1, -1), (w * (1 - fx), -1), (-1, h * (1 - fy)), (w * (1 - fx), h * (1 - fy))):
        out = out.difference(box(x0, y0, x0 + w * fx + 1, y0 + h * fy + 1))
    return out


def _e_plan(rng, area_m2):
    """Two notches inside one long side (an E): ``other``."""
    fy = rng.uniform(0.35, 0.55)
    w, h = _outer(rng, area_m2, 1 - 2 * 0.2 * fy)
    out = box(0, 0, w, h)
    for x0 in (0.2 * w, 0.6 * w):
        out = out.difference(box(x0, h * (1 - fy), x0 + 0.2 * w, h + 1))
    return out


MAKERS = {"rectangular": lambda rng, a: _rect(rng, a), "L": _l_plan, "U/C": _u_plan, "T": _t_plan,
          "other": lambda rng, a: (_cross_plan if rng.uniform() < 0.5 else _e_plan)(rng, a)}
KINDS = ["rectangular"] * 10 + ["L"] * 7 + ["U/C"] * 5 + ["T"] * 5 + ["other"] * 5  # 32 footprints


def footprint(kind: str, seed: int) -> Polygon:
    rng = np.random.default_rng(seed)
    poly = MAKERS[kind](rng, rng.uniform(110.0, 780.0))
    return affinity.rotate(poly, rng.uniform(0.0, 180.0), origin="centroid")


# -- what a segmenter leaves ------------------------------------------------------------------------


def ragged(poly: Polygon, rng) -> Polygon:
    """Bites and bumps of 1 to 2 m along the edges (in the building's axes) and a clipped corner."""
    ring, angle = poly.exterior, _axis_deg(poly)
    out = poly
    for k in range(4):
        p = ring.interpolate(rng.uniform(0, ring.length))
        w, d = rng.uniform(1.0, 1.8), rng.uniform(0.5, 1.5)
        piece = affinity.rotate(box(p.x - w / 2, p.y - d / 2, p.x + w / 2, p.y + d / 2), angle, origin=p)
        out = out.difference(piece) if k < 3 else out.union(piece)  # three bites, one bump
    bite = ring.interpolate(rng.uniform(0, ring.length))
    out = out.difference(Point(bite).buffer(rng.uniform(0.5, 0.9)))  # a round bite 1 to 1.8 m across
    corner = min(poly.exterior.coords[:-1], key=lambda c: c[0] + c[1])  # a convex corner: an extreme one
    leg = rng.uniform(0.8, 1.4)
    clip = affinity.rotate(box(corner[0] - leg, corner[1] - leg, corner[0] + leg, corner[1] + leg), 45,
                           origin=corner)
    out = out.difference(clip)
    return max(getattr(out, "geoms", [out]), key=lambda g: g.area)


def _axis_deg(poly: Polygon) -> float:
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords)
    d = rect[1] - rect[0]
    return math.degrees(math.atan2(d[1], d[0]))


def roof_mask(poly: Polygon, gsd_m: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """The polygon as a mask at ``gsd_m`` with a wavy edge (smoothed noise, about 2 px), and the
    mask's origin (metres)."""
    x0, y0, x1, y1 = poly.bounds
    origin = np.array([x0 - 2.0, y0 - 2.0])
    w, h = int((x1 - x0 + 4.0) / gsd_m), int((y1 - y0 + 4.0) / gsd_m)
    m = np.zeros((h, w), np.uint8)
    inner = poly.buffer(-0.5 * gsd_m, join_style=2)  # fillPoly takes the pixels the edge touches too
    xy = np.round((np.asarray(inner.exterior.coords) - origin) / gsd_m * 8).astype(np.int32)
    cv2.fillPoly(m, [xy], 1, shift=3)
    coarse = cv2.GaussianBlur(rng.normal(0, 1, (h // 4 + 1, w // 4 + 1)).astype(np.float32), (0, 0), 2)
    noise = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR)  # smooth over about 8 px
    soft = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 3)
    wavy = soft + 0.2 * noise / max(float(noise.std()), 1e-9) > 0.5
    n, lab, stats, _ = cv2.connectedComponentsWithStats(wavy.astype(np.uint8), connectivity=8)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])), origin  # the roof (the stage's footprint picks it)


def measure(kind: str, seed: int) -> dict:
    """One case: the true footprint's class and ratio, the measured ones and the area error."""
    true = footprint(kind, seed)
    rng = np.random.default_rng(1000 + seed)
    gsd = rng.uniform(0.02, 0.05)
    mask, origin = roof_mask(ragged(true, rng), gsd, rng)
    raw = affinity.affine_transform(outline_px(mask), [gsd, 0, 0, gsd, origin[0] - 0.5 * gsd, origin[1] - 0.5 * gsd])
    plan = plan_outline(raw, SETTINGS, 0.5 * gsd)
    area = float(mask.sum()) * gsd * gsd * plan["area_scale"]  # the pixels' area, as the regular outline fills it
    t, s = plan_shape(true), plan["shape"]
    return {"case": f"{kind}#{seed}", "true_class": truth_shape_class(list(true.exterior.coords)),
            "true_class_shape": t["shape_class"], "true_ratio": t["reentrant_ratio"], "true_area_m2": true.area,
            "class": s["shape_class"], "ratio": s["reentrant_ratio"], "ratio_sigma": s["reentrant_ratio_sigma"],
            "confidence": s["shape_confidence"], "irregular": s["plan_irregular"], "area_m2": area,
            "area_err_pct": 100.0 * (area / true.area - 1.0), "area_source": plan["area_source"],
            "raw_class": plan_shape(plan["raw"])["shape_class"], "gsd_m": gsd,
            "raw_area_err_pct": 100.0 * (float(mask.sum()) * gsd * gsd / true.area - 1.0)}


CASES = [(kind, seed) for seed, kind in enumerate(KINDS)]


@pytest.fixture(scope="module")
def table() -> list[dict]:
    rows = [measure(kind, seed) for kind, seed in CASES]
    print("\ncase            true class   ratio  measured     ratio (sigma)  conf  irreg  area err  raw err  source")
    for r in rows:
        print(f"{r['case']:<15} {r['true_class']:<12} {r['true_ratio']:.3f}  {r['class']:<12} {r['ratio']:.3f} "
              f"({r['ratio_sigma']:.3f})  {r['confidence']:.2f}  {str(r['irregular']):<5}  "
              f"{r['area_err_pct']:+6.2f} %  {r['raw_area_err_pct']:+6.2f} %  {r['area_source']}")
    return rows


def test_at_least_30_footprints_of_every_class_and_size(table):
    assert len(table) >= 30
    assert {r["true_class"] for r in table} == {"rectangular", "L", "U/C", "T", "other"}
    areas = [r["true_area_m2"] for r in table]
    assert min(areas) >= 100 and max(areas) <= 800
    for r in table:  # the generator's class is the one both class rules give the true footprint
        assert r["true_class"] == r["true_class_shape"] == r["case"].split("#")[0], r["case"]


@pytest.mark.parametrize("i", range(len(CASES)), ids=[f"{k}#{s}" for k, s in CASES])
def test_the_regular_outline_gives_the_class_ratio_and_area(table, i):
    r = table[i]
    assert r["class"] == r["true_class"], r
    assert abs(r["ratio"] - r["true_ratio"]) <= 0.05, r
    assert abs(r["area_err_pct"]) <= 2.0, r
    if r["true_class"] == "rectangular":
        assert r["irregular"] is False, r


def test_the_raggedness_alone_would_mislead(table):
    """Without the regular outline the same masks read wrong: the ragged rectangles' areas short
    by more than 2 % on some, or the raw outline's class wrong on some (what the issue saw)."""
    rows = [r for r in table if r["true_class"] == "rectangular"]
    assert any(r["raw_class"] != "rectangular" or r["raw_area_err_pct"] < -2.0 for r in rows)


def test_an_edge_at_another_angle_keeps_it():
    """A plan with a real 30-degree cut corner (7 m legs): the cut stays a cut, not a right angle."""
    poly = Polygon([(0, 0), (20, 0), (20, 9), (14, 14), (0, 14)])
    reg, info = regular_outline(poly, 2.0)
    assert info["regularised"] and info["oblique_edges"] == 1
    assert reg.symmetric_difference(poly).area < 0.01 * poly.area


def test_right_angles_and_straight_edges_on_a_ragged_rotated_rectangle():
    rng = np.random.default_rng(7)
    true = affinity.rotate(box(0, 0, 24, 15), 33.0, origin="centroid")
    gsd = 0.03
    mask, origin = roof_mask(ragged(true, rng), gsd, rng)
    raw = affinity.affine_transform(outline_px(mask), [gsd, 0, 0, gsd, origin[0] - 0.5 * gsd, origin[1] - 0.5 * gsd])
    reg, info = regular_outline(raw, 2.0)
    assert len(reg.exterior.coords) == 5  # four straight edges
    xy = np.asarray(reg.exterior.coords)[:-1]
    d = np.roll(xy, -1, axis=0) - xy
    cos = [abs(float(a @ b)) / (np.hypot(*a) * np.hypot(*b)) for a, b in zip(d, np.roll(d, -1, axis=0))]
    assert max(cos) < 1e-9  # right angles
    assert info["axis_deg"] % 90 == pytest.approx(33.0, abs=0.5)
    assert reg.symmetric_difference(true).area < 0.02 * true.area


def test_irregular_only_beyond_the_uncertainty():
    """An L whose notch is 17 % of the plan: irregular with sharp edges, not with 0.5 m edges' sigma
    on a 20 m plan (0.17 - 2 x 0.035 < 0.15)."""
    poly = Polygon([(0, 0), (20, 0), (20, 16.6), (16.6, 16.6), (16.6, 20), (0, 20)])
    sharp, blurred = plan_shape(poly), plan_shape(poly, edge_sigma_m=0.5)
    assert sharp["reentrant_ratio"] == pytest.approx(0.17, abs=0.005)
    assert sharp["plan_irregular"] is True and blurred["plan_irregular"] is False
    assert blurred["reentrant_ratio_sigma"] == pytest.approx(math.sqrt(2) * 0.5 / 20, abs=1e-3)
    assert sharp["shape_confidence"] == 1.0 and 0.5 < blurred["shape_confidence"] < 1.0


def test_no_regular_outline_when_the_setting_is_zero():
    poly = box(0, 0, 20, 10)
    plan = plan_outline(poly, SimpleNamespace(simplify_m=None, regular_notch_m=0.0))
    assert plan["regular"] is None and plan["area_source"] == "raw" and plan["area_scale"] == 1.0


def test_both_outlines_go_into_the_plan_geojson_and_the_figures_say_which_gave_the_area():
    from plugins.roof_area.outline import plan_entries
    from plugins.roof_area.outputs import figures, plan_features
    from uvrsab_gcs.geo import LocalFrame

    rng = np.random.default_rng(3)
    true, gsd = box(0, 0, 20, 20), 0.03
    mask, origin = roof_mask(ragged(true, rng), gsd, rng)
    raw = affinity.affine_transform(outline_px(mask), [gsd, 0, 0, gsd, origin[0] - 0.5 * gsd, origin[1] - 0.5 * gsd])
    plan = plan_outline(raw, SETTINGS, 0.5 * gsd)
    r = {"area_m2": 400.0, "area_uncertainty_m2": 4.0, "method": "formula", "d_m": 15.0, "frames_used": 5,
         "roof_plane": {"source": "parallax"}, **plan_entries(plan)}
    (feature,) = plan_features({"A": r}, LocalFrame(45.0, 7.0, 0.0))
    props = feature["properties"]
    assert {"name", "area_m2", "shape_class", "method"} <= set(props) and props["outline"] == "raw"
    reg = props["regular"]
    assert reg["geometry"]["type"] == "Polygon" and len(reg["geometry"]["coordinates"][0]) == 5
    assert reg["shape_class"] == "rectangular" and reg["plan_irregular"] is False
    assert reg["area_source"] == plan["area_source"] == "regular"
    assert r["polygon_regular_wgs84"] == reg["geometry"]["coordinates"][0]
    fig = figures(r, 1000.0)
    assert "regular outline" in fig["area_m2"].source and "IoU" in fig["area_m2"].source
    assert fig["shape_confidence"].value == 1.0 and fig["plan_irregular"].value is False


def test_the_plan_picture_draws_the_regular_outline_over_the_raw_one():
    from plugins.roof_area.outline import plan_entries
    from plugins.roof_area.outputs import plan_picture

    rng = np.random.default_rng(4)
    gsd = 0.03
    mask, origin = roof_mask(ragged(box(0, 0, 18, 12), rng), gsd, rng)
    raw = affinity.affine_transform(outline_px(mask), [gsd, 0, 0, gsd, origin[0] - 0.5 * gsd, origin[1] - 0.5 * gsd])
    r = {"area_m2": 216.0, **plan_entries(plan_outline(raw, SETTINGS, 0.5 * gsd))}
    img = plan_picture([("A", r)])
    red = (img[:, :, 2] == 200) & (img[:, :, 0] == 40)
    assert img.shape == (700, 700, 3) and red.sum() > 1000  # the regular outline's four edges


def test_the_raw_outlines_holes_stay_out_of_the_area():
    """A rooftop tank the mask left out (a 3 m square hole): the regular outline's area keeps it out."""
    poly = box(0, 0, 20, 10).difference(box(8, 4, 11, 7))
    plan = plan_outline(poly, SETTINGS)
    assert plan["outline"]["holes_m2"] == pytest.approx(9.0, abs=0.1)
    assert plan["area_scale"] * poly.area == pytest.approx(191.0, abs=0.5)
    assert plan["shape"]["shape_class"] == "rectangular"


def test_a_curved_plan_keeps_its_raw_outline_for_the_shape_and_the_area():
    """A round roof is no set of straight edges: the regular outline fits it worse, so neither the
    plan shape nor the area comes from it."""
    disc = Point(0, 0).buffer(8.0)
    plan = plan_outline(disc, SETTINGS)
    assert plan["outline"]["shape_source"] == "raw" and plan["shape"] == plan["shape_raw"]
    assert plan["outline"]["iou_clean_mask"] < plan["outline"]["raw_iou_clean_mask"] - 0.02
    assert plan["area_source"] == "raw" and plan["area_scale"] == 1.0


def test_a_regular_outline_that_misses_a_wing_gives_no_area():
    """An outline whose regular version lost a real part (here: the L's wing cut off by hand) is
    measured against the pixels: the misfit is wider than the notch, so the area stays the raw one."""
    from plugins.roof_area.regular import rasterise, wide_misfit_share

    l_plan = Polygon([(0, 0), (20, 0), (20, 8), (8, 8), (8, 16), (0, 16)])
    cell = 0.1
    origin = (-3.0, -3.0)
    mask = rasterise(l_plan, (220, 260), origin, cell)
    assert wide_misfit_share(l_plan, mask, origin, cell, 21) == 0.0
    assert wide_misfit_share(box(0, 0, 20, 8), mask, origin, cell, 21) > 0.2
