"""Camera formulas against values computed by hand."""

import json
import math

import numpy as np
import pytest

from uvrsab_gcs.camera import CAMERAS, Camera, load_camera
from uvrsab_gcs.errors import UserError


def test_mavic_mini_gsd_and_footprint_by_hand():
    cam = CAMERAS["mavic_mini"]
    # GSD = D * sensor_w / (image_w * f) = 20 * 6.17 / (4000 * 4.49) m/px
    gsd = 20 * 6.17 / (4000 * 4.49)
    assert cam.gsd_m(20.0) == pytest.approx(gsd, rel=1e-12)
    assert cam.gsd_m(20.0) * 100 == pytest.approx(0.6871, abs=1e-4)  # cm/px
    w, h = cam.footprint_m(20.0)
    assert w == pytest.approx(27.4833, abs=1e-3) and h == pytest.approx(20.6125, abs=1e-3)


def test_lane_spacing_and_trigger_distance_match_qgc():
    cam = CAMERAS["phantom4_pro"]
    d = 40.0
    gsd = d * 13.2 / (5472 * 8.8)
    assert cam.lane_spacing_m(d, 0.70) == pytest.approx(gsd * 5472 * 0.30, rel=1e-12)
    assert cam.trigger_distance_m(d, 0.80) == pytest.approx(gsd * 3648 * 0.20, rel=1e-12)
    with pytest.raises(UserError):
        cam.lane_spacing_m(d, 1.0)


def test_intrinsics_photo_and_video():
    cam = CAMERAS["mavic_mini"]
    K = cam.intrinsics("photo")
    assert K[0, 0] == pytest.approx(4.49 / 6.17 * 4000) and K[0, 2] == 2000 and K[1, 2] == 1500
    Kv = cam.intrinsics("video")
    assert Kv[0, 0] == pytest.approx(4.49 / 6.17 * 2720) and Kv[1, 2] == pytest.approx(765)
    Ks = cam.intrinsics("video", width_px=1280)
    assert Ks[0, 0] == pytest.approx(4.49 / 6.17 * 1280) and Ks[1, 2] == pytest.approx(1530 * 1280 / 2720 / 2)
    hfov, _ = cam.fov_deg("photo")
    assert hfov == pytest.approx(math.degrees(2 * math.atan(6.17 / 2 / 4.49)), rel=1e-9)
    assert hfov == pytest.approx(69.0, abs=0.5)


def test_distance_for_gsd_inverts_gsd():
    cam = CAMERAS["mavic3"]
    assert cam.gsd_m(cam.distance_for_gsd_m(0.01)) == pytest.approx(0.01, rel=1e-12)


def test_custom_camera_file(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text(json.dumps({"sensor_width_mm": 13.2, "sensor_height_mm": 8.8, "focal_length_mm": 8.8,
                             "image_width_px": 5472, "image_height_px": 3648,
                             "distortion": [-0.01, 0.002]}))
    cam = load_camera(p)
    assert cam.name == "cam" and cam.distortion == (-0.01, 0.002, 0.0, 0.0, 0.0)
    assert cam.video_width_px == 5472 and cam.video_height_px == 3078
    assert Camera.from_dict(cam.as_dict()) == cam


@pytest.mark.parametrize("content, needle", [
    ("{", "not valid JSON"),
    (json.dumps({"sensor_width_mm": 1}), "missing"),
    (json.dumps({"name": "x", "sensor_width_mm": -1, "sensor_height_mm": 1, "focal_length_mm": 1,
                 "image_width_px": 10, "image_height_px": 10}), "must be positive"),
    (json.dumps({"name": "x", "sensor_width_mm": 1, "sensor_height_mm": 1, "focal_length_mm": 1,
                 "image_width_px": 10, "image_height_px": 10, "zoom": 3}), "unknown fields"),
])
def test_bad_camera_files(tmp_path, content, needle):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(UserError, match=needle):
        load_camera(p)


def test_unknown_profile_lists_the_profiles():
    with pytest.raises(UserError, match="mavic_mini"):
        load_camera("gopro")
