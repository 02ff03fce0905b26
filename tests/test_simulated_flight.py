"""A flight rendered by ``uvrsab sim flight`` says so in its own files (``simulated.json``, no truth
in it): ingest records ``capture["simulated"]`` and the stages publish measured figures as
``simulated``; a flight without the marker is not marked."""

from __future__ import annotations

import json
import shutil

import pytest

from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import Figure, Stage, StageOutput, run_stages

pytestmark = pytest.mark.flight  # every test reads one tiny rendered flight (96x54, 4 frames)


class CountFrames(Stage):
    """A stage that measures something from the dataset (the kept frames)."""

    name = "count_frames"
    reads = ("frames.json",)
    writes = ("count.json",)

    def run(self, ctx):
        n = sum(f["kept"] for f in ctx.dataset.read_json("frames.json")["frames"])
        ctx.dataset.write_json("count.json", {"n": n})
        return StageOutput(figures={"frames_kept": Figure(n, "1", "frames kept"),
                                    "height_m": Figure(12.0, "m", "roof height", provenance="map",
                                                       source="site file height_m")})


@pytest.fixture(scope="module")
def sim_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("simflight") / "flight"
    assert main(["sim", "flight", "--site", "demo", "--mode", "roof", "-b", "A", "--resolution", "96x54",
                 "--fps", "2", "--max-frames", "4", "--no-shadows", "--seed", "3", "--out", str(out)]) == 0
    return out


def _ingest(flight, ds_dir) -> FlightDataset:
    assert main(["ingest", "--out", str(ds_dir), "--video", str(flight / "video.mp4"), "--log",
                 str(flight / "flight.tlog"), "--mission", str(flight / "mission.json"), "--fps", "2"]) == 0
    return FlightDataset(ds_dir)


def test_a_simulated_flight_is_marked_and_its_figures_published_as_simulated(sim_flight, tmp_path):
    marker = json.loads((sim_flight / "simulated.json").read_text())
    assert marker["description"] == "uvrsab simulator, noise default, seed 3"
    assert "truth" not in json.dumps(marker) and "gap" not in json.dumps(marker)  # says what, not the answers
    ds = _ingest(sim_flight, tmp_path / "ds")
    assert ds.capture["simulated"] == "uvrsab simulator, noise default, seed 3"
    figs = run_stages(ds, ["count_frames"], stages={"count_frames": CountFrames()})["stages"]["count_frames"]["figures"]
    assert figs["frames_kept"]["provenance"] == "simulated" and figs["frames_kept"]["value"] == 4
    assert "uvrsab simulator" in figs["frames_kept"]["source"]
    assert figs["height_m"]["provenance"] == "map"  # a map value stays a map value
    saved = json.loads((tmp_path / "ds" / "results.json").read_text())
    assert saved["stages"]["count_frames"]["figures"]["frames_kept"]["provenance"] == "simulated"


def test_a_flight_without_the_marker_is_not_marked(sim_flight, tmp_path):
    real = tmp_path / "flight"
    shutil.copytree(sim_flight, real)
    (real / "simulated.json").unlink()
    ds = _ingest(real, tmp_path / "ds")
    assert not ds.capture.get("simulated")
    figs = run_stages(ds, ["count_frames"], stages={"count_frames": CountFrames()})["stages"]["count_frames"]["figures"]
    assert figs["frames_kept"]["provenance"] == "measured"


def test_an_unreadable_marker_names_the_file_and_leaves_nothing(sim_flight, tmp_path, capsys):
    bad = tmp_path / "flight"
    shutil.copytree(sim_flight, bad)
    (bad / "simulated.json").write_text("{not json")
    assert main(["ingest", "--out", str(tmp_path / "ds"), "--video", str(bad / "video.mp4"), "--log",
                 str(bad / "flight.tlog"), "--mission", str(bad / "mission.json"), "--fps", "2"]) == 2
    err = capsys.readouterr().err
    assert "simulated.json" in err and "simulator marker" in err and "Traceback" not in err
    assert not (tmp_path / "ds").exists()
