"""Self-calibration with a real lens (issue 24): radial distortion in the observations, a camera
file without it and its focal length off; the mapping again with the refined camera
(``plugins.sfm.remap_refined``) and the self-calibration that starts from the camera the model was
mapped with (``selfcal.self_calibrate(..., from_mapped=True)``).

Fast: synthetic pycolmap reconstructions (no rendering, no feature matching)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugins.sfm import SfmSettings, edge_shift_px, remap_refined, selfcal
from tests.test_sfm_selfcal import _look_at, observed

W, H = 640, 480
F_TRUE, K1_TRUE, K2_TRUE = 500.0, -0.10, 0.01


def _project(Xc: np.ndarray) -> np.ndarray:
    """The true lens: OpenCV radial k1, k2 on normalised coordinates, COLMAP pixel centres."""
    xn = Xc[:, :2] / Xc[:, 2:]
    r2 = np.sum(xn ** 2, axis=1, keepdims=True)
    xd = xn * (1 + K1_TRUE * r2 + K2_TRUE * r2 ** 2)
    return xd * F_TRUE + [W / 2, H / 2]


def _lens_reconstruction(rng, model: str, params, n_frames: int = 12, n_points: int = 600, noise_px: float = 0.5):
    """A box of points seen from an arc, observed through the true lens; the model's camera is
    ``model`` / ``params`` (what the mapper was given)."""
    import pycolmap

    X = rng.uniform([-4, -4, -2], [4, 4, 2], size=(n_points, 3))
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=W, height=H, camera_id=1, params=params))

    def poses():  # drawn as the frames are observed (the generator's order: pose, then its noise)
        for a in np.radians(np.linspace(-40, 40, n_frames)):
            C = np.array([10 * math.sin(a), -10 * math.cos(a), 1.0 + rng.normal() * 0.3])
            yield _look_at(C, np.zeros(3)), C

    return observed(rec, X, poses(), _project, rng, noise_px, (W, H))


def _nominal(focal_factor: float = 1.03) -> selfcal.Nominal:
    K = np.array([[F_TRUE * focal_factor, 0, W / 2 - 0.5], [0, F_TRUE * focal_factor, H / 2 - 0.5], [0, 0, 1.0]])
    return selfcal.Nominal(K, (0.0,) * 5)


def test_started_from_the_mapped_camera_the_lens_comes_back_and_the_edge_points_stay():
    """A model mapped with a first refinement (focal 1 % off, k1 -0.08): refined from it, the focal
    length within 0.5 % and k1 within 0.02 of the true lens, and the observations at the image
    edges are not thrown out."""
    rng = np.random.default_rng(3)
    rec = _lens_reconstruction(rng, "RADIAL", [F_TRUE * 1.01, W / 2, H / 2, -0.08, 0.0])
    n_points = rec.num_points3D()
    res = selfcal.self_calibrate([rec], _nominal(), 1.0, selfcal.SelfCalOptions(), from_mapped=True)
    assert res.source == "refined", res.degenerate_reason
    assert res.focal_px == pytest.approx(F_TRUE, rel=0.005)
    assert abs(res.distortion[0] - K1_TRUE) < 0.02
    assert abs(res.focal_px - F_TRUE) < 3 * res.focal_sigma_px + 0.5  # the 1-sigma covers the error
    assert rec.num_points3D() >= 0.95 * n_points


def test_the_edge_shift_of_a_refined_camera():
    nominal = _nominal(1.0)
    same = selfcal.SelfCalResult("refined", nominal.K.copy(), (0.0,) * 5, 1.0, "RADIAL")
    assert edge_shift_px(same, nominal, (W, H)) == pytest.approx(0.0, abs=1e-6)
    K = nominal.K.copy()
    K[0, 0] = K[1, 1] = F_TRUE * 1.02
    longer = selfcal.SelfCalResult("refined", K, (0.0,) * 5, 1.0, "RADIAL")
    corner_px = math.hypot(W / 2 - 0.5, H / 2 - 0.5)
    assert edge_shift_px(longer, nominal, (W, H)) == pytest.approx(0.02 * corner_px, rel=1e-3)
    barrel = selfcal.SelfCalResult("refined", nominal.K.copy(), (K1_TRUE, 0.0, 0.0, 0.0, 0.0), 1.0, "RADIAL")
    r = corner_px / F_TRUE
    assert edge_shift_px(barrel, nominal, (W, H)) == pytest.approx(abs(K1_TRUE) * r ** 3 * F_TRUE, rel=1e-3)


def test_a_refinement_that_barely_moves_the_edges_is_not_mapped_again():
    from plugins.sfm import SfmInputs

    nominal = _nominal(1.0)
    inp = SfmInputs(nominal.K, (W, H), [0.0] * 5, False, None, None, None, nominal=nominal)
    K = nominal.K.copy()
    K[0, 0] = K[1, 1] = F_TRUE * 1.001  # 0.4 px at the corners
    first = (selfcal.SelfCalResult("refined", K, (0.0,) * 5, 1.0, "RADIAL"), [], ["note"])
    called = []
    out = remap_refined(None, first, [], inp, 1.0, SfmSettings(selfcal_remap_px=1.0), None, {},
                        lambda: called.append(1))
    assert out is first and not called
    out = remap_refined(None, first, [], inp, 1.0, SfmSettings(selfcal_remap_px=0.0), None, {},
                        lambda: called.append(1))
    assert out is first and not called  # 0: never
