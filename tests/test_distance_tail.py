"""The sparse tail past a side's edge (plugins/distance/tail.py) and its share of the gap's 1-sigma."""
import math

import numpy as np

from plugins.distance import Target, edge_tails_sigma_m
from plugins.distance.planes import GapMeasurement, SidePlane
from plugins.distance.tail import edge_tail_m


def facade(rng, s_lo, s_hi, count, y=0.0):
    """Points of an upright facade in the plane north = y, east in [s_lo, s_hi], up in [2, 8]."""
    return np.column_stack([rng.uniform(s_lo, s_hi, count), y + rng.normal(0, 0.01, count),
                            rng.uniform(2.0, 8.0, count)])


def test_the_tail_is_the_run_of_points_on_the_surface_past_the_edge():
    rng = np.random.default_rng(0)
    dense = facade(rng, -6.0, 0.0, 3000)  # the surface the edge was found on, ending at east = 0
    sparse = facade(rng, 0.0, 0.6, 40)  # thinly reconstructed: the true corner is at 0.6
    stray = facade(rng, 1.2, 1.4, 30)  # beyond an empty 0.6 m: not this surface
    off_plane = np.column_stack([rng.uniform(0.6, 1.2, 50), rng.uniform(1.0, 3.0, 50), rng.uniform(2, 8, 50)])
    ground = np.column_stack([rng.uniform(0.6, 1.2, 50), rng.normal(0, 0.01, 50), rng.uniform(0.0, 0.3, 50)])
    raw = np.vstack([dense, sparse, stray, off_plane, ground])
    tail = edge_tail_m(raw, dense, np.array([1.0, 0.0]), 0.0, above_m=1.0)
    assert 0.5 < tail <= 0.6
    assert edge_tail_m(np.vstack([dense, stray]), dense, np.array([1.0, 0.0]), 0.0) == 0.0
    # the same surface seen from the other side (normal pointing west, edge at east = -6)
    assert edge_tail_m(np.vstack([dense, facade(rng, -6.5, -6.0, 40)]), dense, np.array([-1.0, 0.0]), 6.0) > 0.4


def test_a_sparse_tail_widens_the_uncertainty_and_is_named():
    rng = np.random.default_rng(1)
    pa, pb = facade(rng, -6.0, 0.0, 2000), facade(rng, 3.0, 9.0, 2000)
    raw = np.vstack([pa, pb, facade(rng, 2.4, 3.0, 40)])  # B's surface runs on 0.6 m towards A
    planes = {"a": SidePlane(np.array([1.0, 0.0]), 0.0, np.arange(len(pa)), 0.1, "edge"),
              "b": SidePlane(np.array([-1.0, 0.0]), -3.0, np.arange(len(pb)), 0.1, "edge")}
    m = GapMeasurement(np.array([1.0, 0.0]), [{"label": "L1", "metres": 3.0, "at_enu": [0, 0, 5]}], planes, 0.01, "up")
    target = Target("pair", ["P", "Q"], pa, pb, np.array([1.0, 0.0]), np.zeros(len(raw), np.uint8), [])
    sigma = edge_tails_sigma_m(raw, m, target, above_m=1.0)
    assert 0.5 / math.sqrt(3) < sigma <= 0.6 / math.sqrt(3)
    assert any(note.startswith("side B:") and "past the edge" in note for note in m.notes)
    assert not any(note.startswith("side A:") for note in m.notes)
