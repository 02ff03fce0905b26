"""The report says which camera the figures were measured with (issue 24): the nominal camera
that ingest wrote, what the sfm stage made of it (refined, calibrated, or the nominal kept and
why), and where each nominal value came from."""

from __future__ import annotations

import pytest

from uvrsab_gcs.artefacts.camera_refined import CameraRefined
from uvrsab_gcs.camera import load_camera
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.report import build_report, write_report


def _dataset(tmp_path, refined: CameraRefined | None = None) -> FlightDataset:
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "in-between", "buildings": ["A", "B"]})
    K = [[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]]
    ds.write_json("camera.json", {**load_camera("sim_720p").as_dict(), "K": K, "frame_width_px": 1280,
                                  "frame_height_px": 720, "calibrated": False,
                                  "sources": {"focal_length": "exif FocalLength 4.49 mm"}}, by="ingest")
    if refined is not None:
        refined.save(ds)
    return ds


def _refined(source: str, focal_px: float, reason: str | None = None) -> CameraRefined:
    return CameraRefined(focal_px=focal_px, fx_px=focal_px, fy_px=focal_px, cx_px=643.5, cy_px=357.0, k1=-0.081,
                         k2=0.012, p1=0.0, p2=0.0, frame_width_px=1280, frame_height_px=720, nominal_focal_px=1100.0,
                         nominal_cx_px=640.0, nominal_cy_px=360.0, nominal_distortion=[0.0] * 5,
                         focal_change_pct=100.0 * (focal_px / 1100.0 - 1.0), focal_sigma_px=2.4,
                         intrinsics_source=source, degenerate_reason=reason, camera_model="OPENCV")


def test_the_report_shows_the_refined_camera_beside_the_nominal_one(tmp_path):
    ds = _dataset(tmp_path, _refined("refined", 1133.0))
    html_path, _, report = write_report(ds)
    cam = report["datasets"][0]["camera_model"]
    assert cam["nominal"]["focal_px"] == 1100.0 and cam["used"]["focal_px"] == 1133.0
    assert cam["used"]["intrinsics_source"] == "refined" and cam["used"]["k1"] == pytest.approx(-0.081)
    page = html_path.read_text()
    section = page[page.index("id='camera'"):page.index("id='provenance'")]
    assert "1133.0 px ± 2.4 px (1 sigma), +3.00 % from nominal" in section
    assert "refined from this flight" in section and "exif FocalLength 4.49 mm" in section
    assert "643.5, 357.0 px" in section and "-0.081" in section


def test_a_kept_nominal_camera_says_why(tmp_path):
    ds = _dataset(tmp_path, _refined("nominal", 1100.0, "a flat scene seen straight on"))
    page = write_report(ds)[0].read_text()
    section = page[page.index("id='camera'"):page.index("id='provenance'")]
    assert "nominal: the flight could not tell the focal length" in section
    assert "Why the nominal camera was kept: a flat scene seen straight on" in section


def test_without_sfm_the_report_says_the_nominal_camera_was_used(tmp_path):
    report = build_report(_dataset(tmp_path))
    assert report["datasets"][0]["camera_model"]["used"] is None
    page = write_report(FlightDataset(tmp_path / "ds"))[0].read_text()
    assert "no sfm stage ran: the nominal camera" in page


def test_a_foreign_refined_camera_file_is_a_warning_not_a_traceback(tmp_path):
    ds = _dataset(tmp_path)
    ds.write_json(CameraRefined.FILE, {"focal_px": 1.0}, by="sfm")  # no schema tag: an older or foreign file
    cam = build_report(ds)["datasets"][0]["camera_model"]
    assert cam["used"] is None and "run the sfm stage again" in cam["note"]
