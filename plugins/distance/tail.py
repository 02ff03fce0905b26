"""How far a side's surface runs past the edge the distance stage found: its sparse tail.

A side measured on an edge (a facade corner seen from the front) has its edge where the cleaned
cloud's density falls (``planes.edge_position``). Near a corner the sfm cloud often thins out:
the last half metre of a facade can hold a tenth of the points of the rest, which the cleaning
(isolated points) and the uniform-density edge model treat as beyond the surface. Seen on
field-noise frontal flights (bench_coverage seed 200000, frontal-00: the far side's facade
corner measured 0.66 m inside the building, its raw sfm points thinning out to where the true
corner is, 23 px from the cloud's edge in the frames; the gap +22 % wide with a 1-sigma of
0.05 m). The edge is then not known better than the tail's length: ``edge_tail_m`` measures it
on the raw cloud (no truth), and the stage counts it in the uncertainty (the true edge anywhere
between the found edge and the tail's end: tail / sqrt 3). It does not move the edge: on the
tuning flights a tail also appears where the edge is right (stray points on the surface's plane).
"""

from __future__ import annotations

import numpy as np


def edge_tail_m(raw_points: np.ndarray, support: np.ndarray, normal_xy: np.ndarray, offset_m: float,
                reach_m: float = 1.5, max_step_m: float = 0.3, tol_m: float = 0.08, min_points: int = 3,
                above_m: float | None = None) -> float:
    """Length (m) of the run of raw cloud points on the surface ``support`` (the edge's inlier
    points) past the edge at ``offset_m = p . normal_xy``: points within ``tol_m`` of the
    surface's plane, inside its extent along the edge, above ``above_m`` (ground and shrubs
    left out), at most ``reach_m`` past the edge, with no empty stretch over ``max_step_m``
    between them. 0 when fewer than ``min_points`` points run on."""
    support = np.asarray(support, float)
    raw = np.asarray(raw_points, float)
    if len(support) < 10 or len(raw) == 0:
        return 0.0
    n2 = np.asarray(normal_xy, float)[:2]
    centre = support.mean(axis=0)
    plane_n = np.linalg.svd(support - centre, full_matrices=False)[2][2]
    along = np.cross(plane_n, [n2[0], n2[1], 0.0])
    along /= max(float(np.linalg.norm(along)), 1e-12)
    t_lo, t_hi = np.quantile((support - centre) @ along, [0.05, 0.95])
    t = (raw - centre) @ along
    past = raw[:, :2] @ n2 - offset_m
    on = (np.abs((raw - centre) @ plane_n) < tol_m) & (t >= t_lo) & (t <= t_hi) & (past > 0) & (past <= reach_m)
    if above_m is not None:
        on &= raw[:, 2] > above_m
    d = np.sort(past[on])
    if len(d) < min_points:
        return 0.0
    steps = np.diff(np.r_[0.0, d])
    broken = np.nonzero(steps > max_step_m)[0]
    run = d[: broken[0]] if len(broken) else d
    return float(run[-1]) if len(run) >= min_points else 0.0
