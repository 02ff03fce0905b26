"""The sfm and distance stages' typed artefacts: the ENU cameras, the scale record, the point
clouds and the gap round-trip through a flight dataset with their schema tags, and a file written
before the tags (or of another kind) is a clear error naming the file and the stage to run."""

import json

import numpy as np
import pytest

from uvrsab_gcs.artefacts import ArtefactError
from uvrsab_gcs.artefacts.gap import Gap
from uvrsab_gcs.artefacts.point_cloud import GapCloud, SfmCloud
from uvrsab_gcs.artefacts.reconstruction import EnuCamera, SfmCameras, SfmScale
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.point_cloud import write_ply_bytes

CAMERA = {"frame": 4, "file": "frames/000004.jpg", "t_s": 2.0, "east_m": 1.5, "north_m": -2.25, "up_m": 7.0,
          "R_world_from_camera": [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]], "inlier": False, "model": 2}
SCALE = {"scale": 0.37, "scale_uncertainty_pct": 0.21, "scale_sources": ["gps", "barometer"], "residual_m": 0.31,
         "inlier_frames": ["a.jpg"], "rejected_frames": [], "unregistered_frames": ["b.jpg"], "method": "m",
         "models": [{"model": 0, "scale_uncertainty_pct": 0.21}, {"model": 3, "scale_uncertainty_pct": 0.5}],
         "models_reconstructed": 2, "timings_s": {"mapping": 1.5}}


@pytest.fixture
def ds(tmp_path):
    return FlightDataset.create(tmp_path / "ds")


def _gap() -> Gap:
    return Gap(mode="in-between", kind="pair", between=["A", "B"], gap_m=3.0035, min_gap_m=3.0006, max_gap_m=3.0063,
               uncertainty_m=0.0114, scale_uncertainty_pct=0.3, scale_sources="gps, baro", fit_sigma_m=0.0012,
               scale_sigma_m=0.009, direction_enu=[1.0, 0.0, 0.0], places_along="north",
               distances=[{"label": "L1", "metres": 3.0006}], planes=[], scale=dict(SCALE), parts=[],
               birge_ratio=1.0, pictured="all", cloud={"points": 10}, registered_frames=30)


def test_cameras_and_scale_round_trip_with_the_file_keys(ds):
    SfmCameras.from_records([CAMERA]).save(ds)
    on_disk = json.loads((ds.root / "sfm/cameras_enu.json").read_text())
    assert on_disk == {"schema": "uvrsab.sfm_cameras/1", "cameras": [CAMERA]}
    cams = SfmCameras.load(ds)
    assert cams.records() == [CAMERA] and len(cams) == 1
    assert cams.cameras[0].centre_m.tolist() == [1.5, -2.25, 7.0]
    SfmScale(**SCALE).save(ds)
    assert json.loads((ds.root / "sfm/scale.json").read_text()) == {"schema": "uvrsab.sfm_scale/1", **SCALE}
    scale = SfmScale.load(ds)
    assert scale.model_uncertainty_pct(3) == 0.5 and scale.model_uncertainty_pct(None) == 0.21
    assert scale.model_uncertainty_pct(7) == 0.21  # a model the record does not hold: the worst


def test_a_cameras_record_from_another_tool_gets_the_defaults():
    cam = SfmCameras.from_records([{"frame": 1, "east_m": 0.0, "north_m": 1.0, "up_m": 2.0,
                                    "R_world_from_camera": np.eye(3).tolist()}]).cameras[0]
    assert (cam.inlier, cam.model, cam.file, cam.t_s) == (True, 0, "", None)
    assert SfmScale(scale=1.0, scale_uncertainty_pct=None, scale_sources=[], residual_m=0.0).to_json() == {
        "scale": 1.0, "scale_uncertainty_pct": None, "scale_sources": [], "residual_m": 0.0}


def test_gap_round_trips_and_keeps_its_figures(ds):
    _gap().save(ds)
    on_disk = json.loads((ds.root / "distance.json").read_text())
    assert on_disk["schema"] == "uvrsab.gap/1" and on_disk["gap_m"] == 3.0035 and on_disk["scale"] == SCALE
    assert list(on_disk)[:4] == ["schema", "mode", "kind", "between"]
    got = Gap.load(ds)
    assert got == _gap()
    assert got.figures() == {"gap_m": 3.0035, "min_gap_m": 3.0006, "max_gap_m": 3.0063, "uncertainty_m": 0.0114,
                             "scale_uncertainty_pct": 0.3, "scale_sources": "gps, baro"}


@pytest.mark.parametrize("kind", [SfmCloud, GapCloud])
def test_point_clouds_round_trip_with_the_schema_line(ds, kind):
    xyz = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 9.0], [0.5, 0.5, 0.5]])
    rgb = np.array([[255, 0, 10], [1, 2, 3], [40, 50, 60]], np.uint8)
    model = np.array([0, 3, 3]) if kind is SfmCloud else None
    kind(xyz, rgb, model).save(ds)
    data = (ds.root / kind.FILE).read_bytes()
    assert b"\ncomment schema uvrsab.point_cloud/1\n" in data.split(b"end_header")[0]
    back = kind.load(ds)
    assert np.allclose(back.points, xyz) and (back.rgb == rgb).all() and np.allclose(back.colours * 255, rgb)
    if model is None:
        assert back.model is None and back.model_ids().tolist() == [0, 0, 0]
    else:
        assert back.model.tolist() == [0, 3, 3]
    colours = GapCloud.from_colours(xyz, rgb / 255.0)
    assert (colours.rgb == rgb).all()


@pytest.mark.parametrize("name, content, message", [
    ("sfm/cameras_enu.json", [CAMERA], "written before its schema was versioned: run the sfm stage again"),
    ("sfm/cameras_enu.json", {"schema": "uvrsab.sfm_scale/1", "cameras": []}, "'uvrsab.sfm_scale/1' file where"),
    ("sfm/scale.json", SCALE, "written before its schema was versioned: run the sfm stage again"),
    ("sfm/scale.json", {"schema": "uvrsab.sfm_scale/1", "scale": 1.0}, "lacks scale_uncertainty_pct"),
    ("distance.json", {"gap_m": 3.0}, "written before its schema was versioned: run the distance stage again"),
])
def test_old_or_foreign_json_is_a_clear_error(ds, name, content, message):
    ds.write_json(name, content)
    kind = {"sfm/cameras_enu.json": SfmCameras, "sfm/scale.json": SfmScale, "distance.json": Gap}[name]
    with pytest.raises(ArtefactError) as err:
        kind.load(ds)
    assert message in str(err.value) and str(ds.root / name) in str(err.value)


@pytest.mark.parametrize("data, message", [
    (write_ply_bytes(np.zeros((2, 3)), np.zeros((2, 3), np.uint8)), "written before its schema was versioned"),
    (write_ply_bytes(np.zeros((2, 3)), np.zeros((2, 3), np.uint8), comments=("schema uvrsab.point_cloud/0",)),
     "schema version 0 of uvrsab.point_cloud, this uvrsab reads 1"),
    (write_ply_bytes(np.zeros((2, 3)), np.zeros((2, 3), np.uint8), comments=("schema uvrsab.point_cloud/1",))[:-4],
     "truncated"),
    (b"\x89PNG not a cloud", "not a uvrsab.point_cloud PLY file"),
])
def test_old_foreign_or_broken_cloud_is_a_clear_error(ds, data, message):
    ds.write_bytes(SfmCloud.FILE, data)
    with pytest.raises(ArtefactError) as err:
        SfmCloud.load(ds)
    assert message in str(err.value) and "run the sfm stage again" in str(err.value)
    assert str(ds.root / SfmCloud.FILE) in str(err.value)


def test_missing_artefacts_name_the_stage(ds):
    for kind, stage in ((SfmCloud, "sfm"), (SfmCameras, "sfm"), (SfmScale, "sfm"), (Gap, "distance"),
                        (GapCloud, "distance")):
        assert not kind.exists(ds)
        with pytest.raises(ArtefactError, match=f"no {kind.FILE} in the dataset \\(run the {stage} stage\\)"):
            kind.load(ds)


def test_distance_on_an_sfm_run_before_the_tags_is_a_recorded_failure(ds):
    """A dataset whose sfm outputs predate the schema tags: the distance stage fails saying so."""
    from plugins.distance import DistanceStage
    from uvrsab_gcs.stages import run_stages

    ds.write_bytes(SfmCloud.FILE, write_ply_bytes(np.zeros((400, 3)), np.zeros((400, 3), np.uint8)), by="sfm")
    ds.write_json(SfmCameras.FILE, [CAMERA], by="sfm")
    ds.write_json(SfmScale.FILE, SCALE, by="sfm")
    e = run_stages(ds, ["distance"], stages={"distance": DistanceStage()})["stages"]["distance"]
    assert e["status"] == "failed" and "sfm/points.ply" in e["error"] and "run the sfm stage again" in e["error"]
    assert EnuCamera(**CAMERA).frame == 4
