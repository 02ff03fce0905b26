"""The flight dataset: atomic writes, fingerprints, results."""

import json

import numpy as np
import pytest

from uvrsab_gcs.dataset import FlightDataset, atomic_write_json
from uvrsab_gcs.errors import UserError


def test_create_open_and_capture(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof", "buildings": ["A"]})
    again = FlightDataset(tmp_path / "ds")
    assert again.capture == {"mode": "roof", "buildings": ["A"]}
    with pytest.raises(UserError, match="already exists"):
        FlightDataset.create(tmp_path / "ds")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.txt").write_text("keep me")
    with pytest.raises(UserError, match="not empty"):
        FlightDataset.create(tmp_path / "full")
    assert (tmp_path / "full" / "x.txt").read_text() == "keep me"
    with pytest.raises(UserError, match="not a flight dataset"):
        FlightDataset(tmp_path / "nothing")
    assert ds.root == tmp_path / "ds"


def test_json_arrays_and_images_round_trip(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    ds.write_json("poses.json", [{"t_s": np.float64(1.5), "n": np.int64(3)}])
    assert ds.read_json("poses.json") == [{"t_s": 1.5, "n": 3}]
    ds.write_arrays("telemetry.npz", t_s=np.arange(5.0))
    assert ds.read_arrays("telemetry.npz")["t_s"].tolist() == [0, 1, 2, 3, 4]
    img = (np.arange(60 * 80 * 3) % 251).astype(np.uint8).reshape(60, 80, 3)
    ds.write_image("figures/test.png", img)
    assert np.array_equal(ds.read_image("figures/test.png"), img)
    assert ds.has("figures/test.png") and not ds.has("nope.json")
    with pytest.raises(UserError, match="has no 'nope.json'"):
        ds.read_json("nope.json")


def test_interrupted_write_leaves_old_artefact_and_no_partial_file(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    ds.write_json("a.json", {"v": 1})
    fp = ds.fingerprint("a.json")
    with pytest.raises(RuntimeError):
        with ds.writing("a.json") as tmp:
            tmp.write_text('{"v": 2, "trunc')
            raise RuntimeError("killed mid-write")
    assert ds.read_json("a.json") == {"v": 1}
    assert ds.fingerprint("a.json") == fp
    leftovers = [p.name for p in (tmp_path / "ds").iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_interrupted_folder_write(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    with ds.writing("frames", folder=True) as tmp:
        (tmp / "f0.txt").write_text("0")
    with pytest.raises(KeyboardInterrupt):
        with ds.writing("frames", folder=True) as tmp:
            (tmp / "f1.txt").write_text("1")
            raise KeyboardInterrupt
    assert sorted(p.name for p in ds.path("frames").iterdir()) == ["f0.txt"]
    assert ds.has("frames/f0.txt") and not ds.has("frames/f1.txt")
    assert ds.read_bytes("frames/f0.txt") == b"0"
    assert ds.fingerprint("frames/f0.txt") is None  # only registered artefacts carry fingerprints
    assert [p.name for p in (tmp_path / "ds").iterdir() if p.name.startswith(".")] == []


def test_leftover_temporaries_from_a_killed_process_are_removed_on_open(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    (tmp_path / "ds" / ".poses.json.tmp-deadbeef").write_text("partial")
    (tmp_path / "ds" / ".frames.tmp-cafe").mkdir()
    FlightDataset(tmp_path / "ds")
    assert not any(p.name.startswith(".") for p in (tmp_path / "ds").iterdir())
    assert ds.root.exists()


def test_fingerprint_changes_with_content(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    ds.write_json("a.json", {"v": 1})
    f1 = ds.fingerprint("a.json")
    ds.write_json("a.json", {"v": 2})
    assert ds.fingerprint("a.json") != f1
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert manifest["artefacts"]["a.json"]["fingerprint"] == ds.fingerprint("a.json")


def test_artefact_names_stay_inside(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    for bad in ("../escape.json", "/etc/passwd", "manifest.json", "results.json"):
        with pytest.raises(ValueError):
            ds.path(bad)


def test_atomic_write_json_refuses_nan_without_touching_old(tmp_path):
    p = tmp_path / "x.json"
    atomic_write_json(p, {"ok": 1})
    with pytest.raises(ValueError):
        atomic_write_json(p, {"bad": float("nan")})
    assert json.loads(p.read_text()) == {"ok": 1}
    assert [q.name for q in tmp_path.iterdir()] == ["x.json"]


def test_domain_accessors_frames_poses_masks_pictures(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    img = np.full((20, 30, 3), 90, np.uint8)
    poses = [{"east_m": 1.5, "north_m": -2.0, "up_m": 30.0, "yaw_deg": 45.0, "has_position": True},
             {"east_m": None, "north_m": None, "up_m": None, "has_position": False}]
    frames = ds.write_frames([("frame_000010.jpg", img), ("frame_000020.jpg", img)], poses, times_s=[1.0, 2.0])
    assert ds.mode == "roof"
    assert [(f.index, f.file, f.stem, f.t_s) for f in frames] == [
        (0, "frames/frame_000010.jpg", "frame_000010", 1.0), (1, "frames/frame_000020.jpg", "frame_000020", 2.0)]
    assert frames[0].pose.enu_m.tolist() == [1.5, -2.0, 30.0] and frames[0].pose.yaw_deg == 45.0
    assert frames[1].pose.enu_m is None
    assert ds.frame_image(frames[0]).shape == (20, 30, 3)
    mask = np.zeros((20, 30), bool)
    mask[5:10, 3:7] = True
    with ds.writing_masks("roof_mask") as masks:
        for f in frames:
            masks.write(f, mask)
    assert ds.has_mask("roof_mask", frames[1]) and not ds.has_mask("nse", frames[1])
    assert (ds.read_mask("roof_mask", frames[0]) == mask).all()
    assert ds.has("masks/roof_mask") and ds.fingerprint("masks/roof_mask")
    name = ds.write_picture("roof_mask", "overlay.png", img)
    assert name == "figures/overlay.png" and ds.read_image(name).shape == (20, 30, 3)
    assert ds.site() is None
