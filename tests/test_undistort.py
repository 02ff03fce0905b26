"""The one copy of undistortion (uvrsab_gcs/undistort.py): the tables both ways agree with each
other and with OpenCV's points, a mask goes to the pinhole image and back, and a camera without
distortion is left alone."""

import numpy as np
import pytest

from uvrsab_gcs.undistort import (coefficients, redistort_mask, redistort_maps, undistort_mask, undistort_maps,
                                  undistort_points)

K = np.array([[500.0, 0, 160.0], [0, 500.0, 120.0], [0, 0, 1]])
DIST = (-0.25, 0.08, 0.001, -0.0005, 0.0)
SIZE = (320, 240)


def test_no_distortion_is_left_alone():
    assert coefficients(None) is None and coefficients([0, 0, 0, 0, 0]) is None
    assert undistort_maps(K, [0.0] * 5, SIZE) is None and redistort_maps(K, None, SIZE) is None
    mask = np.zeros((240, 320), bool)
    mask[50:90, 60:200] = True
    assert undistort_mask(mask, K, None) is mask and redistort_mask(mask, K, (0, 0, 0, 0, 0)) is mask
    pts = np.array([[10.0, 20.0], [300.5, 200.25]])
    assert np.array_equal(undistort_points(pts, K, None), pts)


def test_the_tables_both_ways_agree_with_the_points():
    fwd = undistort_maps(K, DIST, SIZE)
    inv = redistort_maps(K, DIST, SIZE)
    # the pinhole image's pixel (x, y) comes from frame pixel fwd(x, y); undistorting that frame pixel gives (x, y)
    x, y = 250, 40
    frame_px = np.array([[fwd[0][y, x], fwd[1][y, x]]])
    assert undistort_points(frame_px, K, DIST)[0] == pytest.approx([x, y], abs=0.02)
    # the inverse table at a frame pixel is that pixel undistorted
    assert [inv[0][200, 20], inv[1][200, 20]] == pytest.approx(undistort_points(np.array([[20.0, 200.0]]), K, DIST)[0],
                                                                abs=1e-3)
    # barrel distortion (k1 < 0): a corner of the frame lies further out in the pinhole image
    corner = undistort_points(np.array([[0.0, 0.0]]), K, DIST)[0]
    assert corner[0] < 0 and corner[1] < 0
    # short coefficient lists are padded (k1, k2, p1, p2 only)
    assert undistort_points(np.array([[0.0, 0.0]]), K, DIST[:4])[0] == pytest.approx(corner)


def test_a_mask_goes_to_the_pinhole_image_and_back():
    mask = np.zeros((240, 320), bool)
    mask[40:200, 30:290] = True
    und = undistort_mask(mask, K, DIST)
    assert und.sum() != mask.sum()  # the distortion moves the edges
    back = redistort_mask(und, K, DIST)
    assert (back != mask).mean() < 0.01  # a pixel's width along the edges at most
