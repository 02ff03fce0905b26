"""The braille map canvas, the map layers and the session helpers behind the Site screen."""

from __future__ import annotations

import pytest

from uvrsab_gcs.site import site_from_geojson
from uvrsab_gcs.tui.braille import BrailleCanvas
from uvrsab_gcs.tui.forms import FieldSpec, parse_form, parse_value
from uvrsab_gcs.tui.mapview import MapLayers, draw_map, fit_view, layers_for, nice_length_m
from uvrsab_gcs.tui.session import default_selection, pair_gap_m, selection_summary, toggle_selection
from simlogs.demo_site import DEMO_GAP_M, demo_site_geojson


@pytest.fixture(scope="module")
def demo():
    return site_from_geojson(demo_site_geojson(), name="demo")


def test_braille_dot_bits_follow_unicode_order():
    c = BrailleCanvas(2, 1)
    c.dot(0, 0)  # dot 1
    c.dot(3, 3)  # second cell, dot 8
    assert c.rows() == ["\u2801\u2880"]
    c.dot(1, 0)  # dot 4 in the first cell
    assert c.rows()[0][0] == chr(0x2800 + 0x01 + 0x08)


def test_line_sets_one_dot_per_step_and_clips():
    c = BrailleCanvas(10, 3)  # 20 x 12 dots
    c.line(0, 5, 19, 5)
    assert c.dots_set() == 20
    c.line(-50, 0, -10, 11)  # fully left of the canvas: nothing
    assert c.dots_set() == 20
    c.line(0, 0, 11, 11)  # diagonal: 12 dots
    assert c.dots_set() == 20 + 12 - 1  # crosses the first line at (5, 5)


def test_fit_view_keeps_one_scale_and_the_aspect():
    pts = [(0.0, 0.0), (40.0, 0.0), (40.0, 10.0), (0.0, 10.0)]
    view = fit_view(pts, 80, 48, margin_dots=2)
    x0, y0 = view.to_dot(0.0, 0.0)
    x1, y1 = view.to_dot(40.0, 10.0)
    assert x1 - x0 == pytest.approx(76.0)  # width is the limit: 80 - 2 margins
    assert (y0 - y1) / (x1 - x0) == pytest.approx(10.0 / 40.0)  # same scale both ways, north up
    assert 0 <= x0 and x1 <= 79 and 0 <= y1 and y0 <= 47


def test_rectangle_outline_dot_count_matches_its_perimeter():
    ring = ((0.0, 0.0), (30.0, 0.0), (30.0, 15.0), (0.0, 15.0))
    layers = MapLayers(footprints=(("R", ring),))
    canvas = draw_map(layers, 40, 14)
    view = fit_view(layers.points(), canvas.width_dots, canvas.height_dots)
    w = round(30.0 * view.dots_per_m)
    h = round(15.0 * view.dots_per_m)
    # outline dots minus the label cell ("R" hides up to 8 dots) and the scale bar row (text only)
    assert 2 * (w + h) - 8 <= canvas.dots_set() <= 2 * (w + h)


def test_nice_scale_bar_lengths():
    assert nice_length_m(37.0) == 20
    assert nice_length_m(5.0) == 5
    assert nice_length_m(0.7) == pytest.approx(0.5)
    assert nice_length_m(199.0) == 100


def test_demo_layers_and_buffers(demo):
    layers = layers_for(demo, ["A", "B"], buffer_m=3.0)
    assert [n for n, _ in layers.footprints] == ["A", "B", "C"]
    assert len(layers.buffers) == 2
    # A is 20 x 16 m; grown by 3 m with mitred corners it is 26 x 22 m
    es = [p[0] for p in layers.buffers[0]]
    ns = [p[1] for p in layers.buffers[0]]
    assert max(es) - min(es) == pytest.approx(26.0, abs=0.05)
    assert max(ns) - min(ns) == pytest.approx(22.0, abs=0.05)


def test_default_selection_is_the_adjacent_pair(demo):
    assert default_selection(demo) == ["A", "B"]
    assert pair_gap_m(demo, "A", "B") == pytest.approx(DEMO_GAP_M, abs=0.01)
    assert pair_gap_m(demo, "A", "C") is None or pair_gap_m(demo, "A", "C") > 10
    assert "3.00 m" in selection_summary(demo, ["A", "B"])


def test_toggle_selection_keeps_at_most_two():
    assert toggle_selection(["A", "B"], "C") == ["B", "C"]
    assert toggle_selection(["A", "B"], "A") == ["B"]
    assert toggle_selection([], "A") == ["A"]


def test_form_parsing_reports_reasons():
    overlap = FieldSpec("front_overlap", "float", 0.8)
    speed = FieldSpec("speed_m_s", "float", 3.0)
    assert overlap.label == "front overlap (0..1)"
    assert speed.label == "speed (m/s)"
    assert parse_value(speed, " 4.5 ") == 4.5
    with pytest.raises(ValueError, match="not a number"):
        parse_value(speed, "4,5")
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        parse_value(overlap, "80")
    values, errors = parse_form([overlap, speed], {"front_overlap": "0.7", "speed_m_s": ""})
    assert values == {"front_overlap": 0.7}
    assert list(errors) == ["speed_m_s"]
