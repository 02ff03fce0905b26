"""The nominal camera from the files themselves (photo EXIF over a profile, a DJI subtitle's
focal length for video), where each value came from (camera.json's ``sources``), ``calibrated``,
and the camera files that are refused: a focal length of 0 or less, a folding distortion."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uvrsab_gcs.camera import (CAMERAS, FULL_FRAME_DIAGONAL_MM, Camera, load_camera, nominal_photo_camera,
                               nominal_video_camera, radial_fold_radius)
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.ingest import Capture, chosen_camera, photo_camera, video_camera
from uvrsab_gcs.telemetry.photos import photo_infos
from uvrsab_gcs.telemetry.srt import srt_focal_length_35mm

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def shared(name: str) -> Path:
    folder = DATA / name
    if not folder.exists():
        pytest.skip(f"{name} is absent ({DATA} not mounted): real EXIF photos and DJI subtitles live there")
    return folder


# -- photos --------------------------------------------------------------------------------------

def test_exif_focal_length_over_the_profile():
    profile = CAMERAS["mavic_mini"]  # 4.49 mm on 6.17 mm
    cam = nominal_photo_camera(2000, 1500, model="FC7103", focal_length_mm=5.2, profile=profile,
                               profile_why="EXIF model FC7103")
    assert cam.focal_px("photo") == pytest.approx(5.2 / 6.17 * 2000)
    assert cam.sources["focal_length"] == "exif FocalLength 5.2 mm"
    assert cam.sources["sensor_size"].startswith("profile mavic_mini")
    assert (cam.image_width_px, cam.image_height_px) == (2000, 1500) and not cam.calibrated


def test_exif_focal_plane_gives_the_sensor_over_the_profile():
    cam = nominal_photo_camera(1600, 1200, focal_length_mm=4.5, focal_plane_sensor_mm=(6.2, 4.65),
                               profile=CAMERAS["mavic_mini"])
    assert cam.focal_px("photo") == pytest.approx(4.5 / 6.2 * 1600)
    assert "FocalPlaneXResolution" in cam.sources["sensor_size"]


def test_35mm_equivalent_alone_gives_pixels_on_the_diagonal():
    cam = nominal_photo_camera(1600, 1200, model="X", focal_length_35mm_mm=28.0)
    diag = math.hypot(1600, 1200)
    assert cam.focal_px("photo") == pytest.approx(28.0 / FULL_FRAME_DIAGONAL_MM * diag)
    assert cam.sensor_width_mm is None and "FocalLengthIn35mmFilm 28" in cam.sources["focal_length"]
    assert Camera.from_dict(cam.as_dict()) == cam
    # with the focal length in mm, the 35 mm equivalent gives the sensor's diagonal
    cam2 = nominal_photo_camera(1600, 1200, focal_length_mm=5.0, focal_length_35mm_mm=28.0)
    assert cam2.focal_px("photo") == pytest.approx(cam.focal_px("photo"))
    assert math.hypot(cam2.sensor_width_mm, cam2.sensor_height_mm) == pytest.approx(43.27 * 5 / 28, rel=1e-3)


def test_no_exif_at_all_says_it_assumed_the_default():
    cam = nominal_photo_camera(1000, 750)
    assert cam.sources["sensor_size"].startswith("assumed: default profile mavic_mini")
    assert cam.focal_px("photo") == pytest.approx(4.49 / 6.17 * 1000)


@pytest.mark.realdata
def test_real_exif_brighton_caliterra_boruszyn():
    """FC300S (DJI, 35 mm equivalent, no focal plane), Canon SX260 and A3300 (focal plane, no profile)."""
    b = photo_infos(shared("brighton_beach"))
    cam = photo_camera(chosen_camera(None, Capture()), b, 2000, 1125)
    assert cam.name == "phantom3_fc300s" and cam.focal_px("photo") == pytest.approx(3.61 / 6.17 * 2000)
    assert cam.sources["focal_length"] == "exif FocalLength 3.61 mm"
    assert "FocalLengthIn35mmFilm 20 mm" in cam.sources["focal_length_35mm"]
    assert "downscaled from EXIF ExifImageWidth/Length 4000 x 2250" in cam.sources["image_size"]
    c = photo_infos(shared("caliterra"))
    cam = photo_camera(chosen_camera(None, Capture()), c, 1600, 1200)
    # FocalPlaneXResolution 1000000/61 per inch at 4000 px: a 6.198 mm wide sensor
    assert cam.name == "Canon PowerShot SX260 HS" and cam.sensor_width_mm == pytest.approx(4000 * 61 / 1e6 * 25.4)
    assert cam.focal_px("photo") == pytest.approx(4.5 / (4000 * 61 / 1e6 * 25.4) * 1600)
    k = photo_infos(shared("boruszyn"))
    landscape = [i for i in k if (i.width_px, i.height_px) == (1600, 1200)]
    cam = photo_camera(chosen_camera(None, Capture()), landscape, 1600, 1200)
    assert cam.focal_px("photo") == pytest.approx(5.0 / (4608 * 259 / 4608000 * 25.4) * 1600)


@pytest.mark.realdata
def test_brighton_ingest_writes_sources_and_calibrated(tmp_path):
    import shutil

    folder = shared("brighton_beach")
    src = tmp_path / "photos"
    src.mkdir()
    for p in sorted(folder.glob("*.JPG"))[:3]:
        shutil.copyfile(p, src / p.name)
    out = tmp_path / "ds"
    assert main(["ingest", "--photos", str(src), "--out", str(out)]) == 0
    cam = json.loads((out / "camera.json").read_text())
    for key in ("name", "sensor_width_mm", "focal_length_mm", "image_width_px", "distortion", "frame_width_px",
                "frame_height_px", "K", "camera_mode", "undistorted", "equalized"):  # the contract's keys
        assert key in cam, key
    assert cam["calibrated"] is False and cam["sources"]["focal_length"] == "exif FocalLength 3.61 mm"
    assert cam["K"][0][0] == pytest.approx(3.61 / 6.17 * 2000)
    assert cam["sources"]["profile"] == "phantom3_fc300s (EXIF model FC300S)"


# -- video ---------------------------------------------------------------------------------------

@pytest.mark.realdata
def test_srt_focal_len_of_real_subtitles():
    dji = shared("telemetry/dji")
    assert srt_focal_length_35mm(dji / "air2s.srt") == (24.0, "written as 240 in 17 records")
    assert srt_focal_length_35mm(dji / "mavic_air2.srt")[0] == 24.0
    assert srt_focal_length_35mm(dji / "mavic_mini.SRT") is None  # the Mavic Mini writes none


def _srt(tmp_path: Path, focal: str) -> Path:
    p = tmp_path / "DJI_0001.SRT"
    p.write_text("".join(f"{k + 1}\n00:00:0{k},000 --> 00:00:0{k + 1},000\n<font size=\"36\">FrameCnt : {k + 1}\n"
                         f"[iso : 100] [focal_len : {focal}] [latitude: 41.0] [longitude: 2.0] </font>\n\n"
                         for k in range(3)))
    return p


def test_video_default_profile_takes_the_subtitle_focal(tmp_path):
    srt = _srt(tmp_path, "240")
    cam = video_camera(chosen_camera(None, Capture()), 1920, 1080, 30.0, srt)
    diag = math.hypot(6.17, 4.55)  # the default profile's (mavic_mini) sensor
    f_mm = 24.0 * diag / FULL_FRAME_DIAGONAL_MM
    assert cam.focal_length_mm == pytest.approx(f_mm)
    assert cam.intrinsics("video")[0, 0] == pytest.approx(f_mm / 6.17 * 1920)
    assert cam.sources["focal_length"].startswith("srt focal_len 24 mm (35 mm equivalent, DJI_0001.SRT")
    assert cam.sources["video_crop"].startswith("the sensor's full width (6.17 mm), its height cropped to 16:9")
    assert "6.17 x 3.47 mm of 6.17 x 4.55 mm" in cam.sources["video_crop"]


def test_video_named_profile_keeps_its_focal_unless_the_subtitle_is_another_lens(tmp_path):
    near = video_camera(chosen_camera("mavic_mini", Capture()), 1920, 1080, 30.0, _srt(tmp_path, "24.00"))
    assert near.focal_length_mm == 4.49 and "agrees within 5.3 %" in near.sources["focal_length"]
    tele = video_camera(chosen_camera("mavic_mini", Capture()), 1920, 1080, 30.0, _srt(tmp_path, "700"))
    assert tele.focal_length_mm == pytest.approx(70.0 * math.hypot(6.17, 4.55) / FULL_FRAME_DIAGONAL_MM)
    assert "srt focal_len 70 mm" in tele.sources["focal_length"]
    plain = video_camera(chosen_camera("mavic_mini", Capture()), 1920, 1080, 30.0, None)
    assert plain.focal_length_mm == 4.49 and plain.sources["focal_length"] == "profile mavic_mini (4.49 mm)"


def test_a_user_camera_file_is_used_as_given(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text(json.dumps({"name": "mine", "sensor_width_mm": 6.3, "sensor_height_mm": 4.7,
                             "focal_length_mm": 4.4, "image_width_px": 4000, "image_height_px": 3000}))
    cam = video_camera(chosen_camera(p, Capture()), 1920, 1080, 30.0, _srt(tmp_path, "700"))
    assert cam.focal_length_mm == 4.4 and cam.sources["focal_length"] == f"camera file {p}"
    assert not cam.calibrated
    p.write_text(json.dumps({"name": "mine", "focal_length_px": 1500.0, "image_width_px": 1920,
                             "image_height_px": 1080, "calibrated": True, "principal_point_px": [970, 530]}))
    cam = video_camera(chosen_camera(p, Capture()), 1920, 1080, 30.0, None)
    K = cam.intrinsics("video")
    assert cam.calibrated and K[0, 0] == 1500.0 and (K[0, 2], K[1, 2]) == (970.0, 530.0)
    # frames written at half the size: the principal point's offset from the centre scales too
    K2 = cam.intrinsics("video", 960, 540)
    assert K2[0, 0] == 750.0 and (K2[0, 2], K2[1, 2]) == (485.0, 265.0)


# -- refused camera files ------------------------------------------------------------------------

BASE = {"name": "x", "sensor_width_mm": 6.17, "sensor_height_mm": 4.55, "focal_length_mm": 4.49,
        "image_width_px": 4000, "image_height_px": 3000}


@pytest.mark.parametrize("change, needle", [
    ({"focal_length_mm": 0}, "focal_length_mm must be positive, got 0"),
    ({"focal_length_mm": -3.6}, "focal_length_mm must be positive, got -3.6"),
    ({"focal_length_px": 0}, "focal_length_px must be positive, got 0"),
    ({"distortion": [-0.6, 0, 0, 0, 0]}, "k1=-0.6, k2=0, k3=0 folds the image"),
    ({"distortion": [0.05, -0.5, 0, 0, 0]}, "folds the image"),
    ({"distortion": [-0.3]}, "folds the image"),  # r_d peaks at 0.70 before the corner at 0.86
    ({"calibrated": "yes"}, "calibrated must be true or false"),
    ({"focal_length_px": 3000}, "disagrees with focal_length_mm 4.49"),
    ({"principal_point_px": [4100, 1500]}, r"principal_point_px \(4100, 1500\) is outside"),
    ({"principal_point_px": [float("nan"), 1500]}, "is outside"),
])
def test_refused_camera_files(tmp_path, change, needle):
    p = tmp_path / "bad_camera.json"
    p.write_text(json.dumps({**BASE, **change}))
    with pytest.raises(UserError, match=needle) as e:
        load_camera(p)
    assert str(p) in str(e.value)


def test_one_sensor_side_without_the_other_is_refused(tmp_path):
    p = tmp_path / "half.json"
    p.write_text(json.dumps({"name": "h", "focal_length_px": 1000, "sensor_width_mm": 6.17, "image_width_px": 4000,
                             "image_height_px": 3000}))
    with pytest.raises(UserError, match="give both"):
        load_camera(p)


def test_distortion_that_turns_beyond_the_frame_is_a_camera():
    cam = Camera.from_dict({**BASE, "distortion": [-0.1, 0.0, 0.0, 0.0, 0.0]})  # turns at r = 1.83 > 0.86
    assert cam.distortion[0] == -0.1
    assert radial_fold_radius(-0.1, 0, 0, 0.86) is None
    assert radial_fold_radius(-0.6, 0, 0, 0.86) == pytest.approx(1 / math.sqrt(1.8), abs=1e-3)
    # every built-in profile passes
    assert all(c.focal_px() > 0 for c in CAMERAS.values())


def test_ingest_refuses_a_focal_of_zero_with_exit_2_and_no_dataset(tmp_path, capsys):
    bad = tmp_path / "zero.json"
    bad.write_text(json.dumps({**BASE, "focal_length_mm": 0}))
    video, log = tmp_path / "v.mp4", tmp_path / "v.SRT"
    video.write_bytes(b"not read: the camera file is checked first")
    log.write_text("1\n00:00:00,000 --> 00:00:01,000\nGPS (2.0, 41.0, 10)\n")
    out = tmp_path / "ds"
    rc = main(["ingest", "--video", str(video), "--log", str(log), "--camera", str(bad), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and str(bad) in err and "focal_length_mm must be positive, got 0" in err
    assert not out.exists() and not list(tmp_path.glob(".ds.tmp-*"))


def test_ingest_refuses_a_folding_distortion(tmp_path, capsys):
    bad = tmp_path / "fold.json"
    bad.write_text(json.dumps({**BASE, "distortion": [-0.6, 0.0, 0.0, 0.0, 0.0]}))
    photos = tmp_path / "photos"
    photos.mkdir()
    import cv2

    cv2.imwrite(str(photos / "a.jpg"), np.full((30, 40, 3), 100, np.uint8))
    rc = main(["ingest", "--photos", str(photos), "--camera", str(bad), "--out", str(tmp_path / "ds")])
    err = capsys.readouterr().err
    assert rc == 2 and str(bad) in err and "folds the image" in err and "k1=-0.6" in err
    assert not (tmp_path / "ds").exists()


def test_video_ingest_writes_the_subtitle_focal_and_its_sources(tmp_path):
    """A video with its DJI subtitle (Mini 3 layout, focal_len 28.00): the dataset's camera.json
    has the focal length from the subtitle on the default profile's sensor, and says so."""
    from test_ingest_helpers import ALT_REL_M, flight_truth, make_pan_video

    video = make_pan_video(tmp_path / "DJI_0002.mp4", 0.0, duration_s=4.0, fps=10.0)
    truth = flight_truth(np.arange(0, 5) + 0.0)
    srt = tmp_path / "DJI_0002.SRT"
    srt.write_text("\n".join(
        f"{k + 1}\n00:00:{k:02d},000 --> 00:00:{k + 1:02d},000\n<font size=\"28\">FrameCnt: {k + 1}\n"
        f"[iso: 100] [fnum: 2.8] [focal_len: 28.00] [latitude: {truth['lat'][k]:.7f}] "
        f"[longitude: {truth['lon'][k]:.7f}] [rel_alt: {ALT_REL_M:.3f} abs_alt: 130.0]</font>\n" for k in range(5)))
    out = tmp_path / "ds"
    assert main(["ingest", "--video", str(video), "--log", str(srt), "--out", str(out), "--fps", "1",
                 "--blur-ratio", "0"]) == 0
    cam = json.loads((out / "camera.json").read_text())
    f_mm = 28.0 * math.hypot(6.17, 4.55) / FULL_FRAME_DIAGONAL_MM
    assert cam["focal_length_mm"] == pytest.approx(f_mm)
    assert cam["K"][0][0] == pytest.approx(f_mm / 6.17 * cam["frame_width_px"])
    assert cam["calibrated"] is False and cam["camera_mode"] == "video"
    assert cam["sources"]["focal_length"].startswith("srt focal_len 28 mm (35 mm equivalent, DJI_0002.SRT")
    assert cam["sources"]["profile"] == "mavic_mini (the default profile: no --camera given)"
    assert cam["sources"]["video_crop"] == "the whole sensor (6.17 x 4.55 mm; a 4:3 video)"  # 320 x 240


def test_photos_of_two_zoom_settings_say_so_and_a_zero_exif_focal_is_unknown(tmp_path):
    from uvrsab_gcs.telemetry.photos import PhotoInfo

    infos = [PhotoInfo(tmp_path / "a.jpg", 1600, 1200, "FC7103", 4.49), PhotoInfo(tmp_path / "b.jpg", 1600, 1200,
                                                                                  "FC7103", 6.0)]
    cam = photo_camera(chosen_camera(None, Capture()), infos, 1600, 1200)
    assert cam.name == "mavic_mini" and "focal lengths are 4.49, 6.0 mm" in cam.sources["focal_length"]
    # EXIF writes 0 for an unknown focal length: the photo reader gives None, the profile's is used
    none = [PhotoInfo(tmp_path / "a.jpg", 1600, 1200, "FC7103", None)]
    cam = photo_camera(chosen_camera(None, Capture()), none, 1600, 1200)
    assert cam.focal_length_mm == 4.49 and cam.sources["focal_length"].startswith("profile mavic_mini")


def test_photos_with_a_calibrated_camera_file_keep_its_values(tmp_path):
    from uvrsab_gcs.telemetry.photos import PhotoInfo

    p = tmp_path / "cal.json"
    p.write_text(json.dumps({"name": "cal", "focal_length_px": 2400.0, "principal_point_px": [2010.0, 1490.0],
                             "image_width_px": 4000, "image_height_px": 3000, "distortion": [-0.1, 0.02],
                             "calibrated": True, "sources": {"focal_length": "calibration: chessboard:9x6:0.025"}}))
    infos = [PhotoInfo(tmp_path / "a.jpg", 2000, 1500, "FC7103", 4.49)]
    cam = photo_camera(chosen_camera(p, Capture()), infos, 2000, 1500)
    K = cam.intrinsics("photo", 2000, 1500)
    assert cam.calibrated and K[0, 0] == 1200.0 and (K[0, 2], K[1, 2]) == (1005.0, 745.0)
    assert cam.sources["focal_length"] == "calibration: chessboard:9x6:0.025"
