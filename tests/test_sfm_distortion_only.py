"""Self-calibration where the flight does not fix the focal length but shows the lens (issue 24):
a camera translating across its view without turning (a facade flown square on) images the
scene the same with the focal length scaled by a and every depth by a (k1 by a^2), so the focal
length stays nominal with its assumed 1-sigma, but the radial distortion is refined with it
(``selfcal._distortion_only``): an unmodelled lens left the tracks across the frame pixels off,
and on a rendered frontal flight (tuning: bench_coverage seed 0 frontal-08, the lens group of the
field noise alone) the nominal camera gave a gap of 16.81 m for 6.96 m.

Fast: synthetic pycolmap models (no rendering, no matching), test_sfm_selfcal's observed()."""

from __future__ import annotations

import numpy as np
import pytest

from plugins.sfm import camera_figures, camera_record, selfcal
from tests.test_sfm_selfcal import _look_at, observed

W, H = 640, 480
F_TRUE, K1_TRUE = 500.0, -0.10
FOCAL_FACTOR = 1.03  # the camera file's focal length 3 % long


def _project(k1: float):
    def project(Xc: np.ndarray) -> np.ndarray:
        xn = Xc[:, :2] / Xc[:, 2:]
        return xn * (1 + k1 * np.sum(xn ** 2, axis=1, keepdims=True)) * F_TRUE + [W / 2, H / 2]
    return project


def _facade_flown_square_on(rng, k1: float, n_points: int = 500):
    """A facade 10 m ahead (points 0 to 3 m deeper: recesses, the view through a gap) seen from
    three rows of six stations 1.2 m apart, all looking straight at it (no rotation), observed
    through a lens with ``k1``; the model's camera is the nominal pinhole (3 % long, no distortion)."""
    import pycolmap

    X = np.column_stack([rng.uniform(-7, 7, n_points), 10.0 + rng.uniform(0, 3, n_points) ** 2 / 3,
                         rng.uniform(-4, 4, n_points)])
    poses = [(_look_at(C, C + np.array([0.0, 1.0, 0.0])), C)
             for C in (np.array([-3.0 + 1.2 * i, 0.0, -1.5 + 1.5 * j]) for j in range(3) for i in range(6))]
    f_nom = F_TRUE * FOCAL_FACTOR
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=W, height=H, camera_id=1,
                                                    params=[f_nom, f_nom, W / 2, H / 2]))
    return observed(rec, X, poses, _project(k1), rng, 0.3, (W, H))


def _nominal() -> selfcal.Nominal:
    f = F_TRUE * FOCAL_FACTOR
    return selfcal.Nominal(np.array([[f, 0, W / 2 - 0.5], [0, f, H / 2 - 0.5], [0, 0, 1.0]]), (0.0,) * 5)


def test_a_facade_flown_square_on_keeps_the_nominal_focal_length_and_refines_the_lens():
    rec = _facade_flown_square_on(np.random.default_rng(0), K1_TRUE)
    opts = selfcal.SelfCalOptions(nominal_focal_sigma_pct=5.0)
    res = selfcal.self_calibrate([rec], _nominal(), 1.0, opts)
    held = res.checks.get("distortion_only")
    assert held and held["kept"], res.checks
    assert "focal" in held["focal_not_kept"]  # the focal length alone was not determined
    assert res.source == "refined" and res.camera_model == "RADIAL"
    assert res.focal_px == pytest.approx(F_TRUE * FOCAL_FACTOR, rel=1e-9)  # held at the nominal value
    assert res.focal_sigma_px == pytest.approx(0.05 * F_TRUE * FOCAL_FACTOR)  # with its assumed 5 %
    # the lens in the nominal focal length's normalised coordinates: k1 a^2 (a = 1.03)
    assert res.distortion[0] == pytest.approx(K1_TRUE * FOCAL_FACTOR ** 2, abs=0.01)
    assert held["k1_sigma"] < 0.01
    assert res.notes and "not determined by this flight" in res.notes[0]
    cam = camera_record(res, _nominal(), (W, H))
    figures = camera_figures(cam)
    assert figures["k1"].provenance == "measured" and figures["focal_px"].provenance == "assumed"
    assert "not determined" in figures["focal_px"].source


def test_the_same_facade_without_a_lens_distortion_keeps_the_nominal_camera():
    rec = _facade_flown_square_on(np.random.default_rng(1), 0.0)
    res = selfcal.self_calibrate([rec], _nominal(), 1.0, selfcal.SelfCalOptions())
    assert res.source == "nominal", res.checks
    assert not res.checks["distortion_only"]["kept"]  # nothing to gain: the lens is what the file says
    assert res.distortion == (0.0,) * 5


def test_a_focal_length_without_the_turns_that_carry_it_is_refused_when_asked():
    """sfm.selfcal_min_view_spread_deg: the arc's 80 degrees of viewing directions give back the
    true focal length, and asking for more than the arc spreads refuses it, with the reason."""
    from tests.test_sfm_selfcal import _arc_scene, _k_scaled, _reconstruction

    rng = np.random.default_rng(0)
    K_given = _k_scaled(1.03)
    X, poses = _arc_scene(rng)
    nominal = selfcal.Nominal(K_given, (0.0,) * 5)
    kept = selfcal.self_calibrate([_reconstruction(X, poses, K_given, rng)], nominal, 1.0, selfcal.SelfCalOptions())
    assert kept.source == "refined" and kept.focal_px == pytest.approx(500.0, rel=0.002)
    spread = kept.checks["view_spread_deg"]
    opts = selfcal.SelfCalOptions(min_view_spread_deg=spread + 1.0)
    refused = selfcal.self_calibrate([_reconstruction(X, poses, K_given, rng)], nominal, 1.0, opts)
    assert refused.source == "nominal" and "viewing directions lie within" in refused.degenerate_reason
