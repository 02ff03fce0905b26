"""``uvrsab batch``: a survey of small synthetic flights on a real Dask LocalCluster (2 worker
processes on loopback): figures as ``uvrsab analyze`` gives them, a worker killed mid-task, a
broken flight failing alone, a finished survey re-run doing nothing; the survey's table and map."""

from __future__ import annotations

import csv
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from uvrsab_gcs.batch import load_survey, run_batch, survey_geojson, survey_rows
from uvrsab_gcs.cli import main
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError

pytestmark = [pytest.mark.filterwarnings("ignore::DeprecationWarning"),
              pytest.mark.filterwarnings("ignore:Port .* is already in use")]  # the cluster's HTTP port moves


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    """Two tiny renders of the demo pair (160x90, 12 frames at 2 fps: 6 frames ingested each)."""
    from simlogs.synthetic import FlightSettings, synthetic_flight

    root = tmp_path_factory.mktemp("batch_flights")
    for mode in ("roof", "frontal"):
        synthetic_flight(None, mode, ["A", "B"], root / mode,
                         FlightSettings(fps=2.0, width_px=160, height_px=90, max_frames=12, shadows=False))
    return root


def write_survey(root: Path, rows: list[dict], name: str = "survey.csv") -> Path:
    path = root / name
    cols = ["name", "video", "log", "mission", "fps"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})
    return path


def flight_row(name: str, mode: str, **extra) -> dict:
    return {"name": name, "video": f"{mode}/video.mp4", "log": f"{mode}/flight.tlog",
            "mission": f"{mode}/mission.json", "fps": "1", **extra}


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def no_temporaries(folder: Path) -> bool:
    return not [p for p in folder.rglob("*") if ".tmp-" in p.name]


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of 2 worker processes (with nannies that restart a killed worker)."""
    import logging

    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                     dashboard_address=None, silence_logs=logging.ERROR)
    yield c
    c.close()


@pytest.mark.slow
@pytest.mark.flight
def test_survey_on_a_local_cluster_matches_analyze_and_resumes(flights, tmp_path, capsys):
    survey = write_survey(flights, [flight_row("roof-1", "roof"), flight_row("frontal-1", "frontal"),
                                    flight_row("roof-2", "roof")], "survey_ok.csv")
    out = tmp_path / "out"
    assert main(["batch", str(survey), "--out", str(out), "--workers", "2", "--stage", "vegetation"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("survey: 3 flights (3 done, 0 skipped, 0 failed) in ")
    figures = read_csv(out / "survey_figures.csv")
    flights_csv = {r["name"]: r for r in read_csv(out / "flights.csv")}
    assert len({r["worker_pid"] for r in flights_csv.values()}) == 2  # both workers took flights
    for name in ("roof-1", "frontal-1", "roof-2"):
        ds = out / "flights" / name
        assert flights_csv[name]["status"] == "done" and flights_csv[name]["ran"] == "vegetation"
        assert main(["analyze", str(ds), "--stage", "vegetation", "--force", "--json"]) == 0
        alone = json.loads(capsys.readouterr().out)["stages"]["vegetation"]["figures"]
        batch = {r["figure"]: r for r in figures if r["flight"] == name and r["stage"] == "vegetation"}
        assert set(batch) == set(alone)
        for fig, v in alone.items():
            assert batch[fig]["value"] == str(v["value"]) and batch[fig]["unit"] == v["unit"]
    # three flights of the same pair and site: one survey row for the pair, naming all three datasets
    rows = read_csv(out / "survey.csv")
    assert [(r["kind"], r["subject"], r["datasets"]) for r in rows] == [("pair", "A / B", "roof-1;frontal-1;roof-2")]
    gj = json.loads((out / "survey.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and gj["features"][0]["geometry"]["type"] == "Polygon"
    # interrupted before roof-2 was written: a re-run redoes roof-2 only and touches nothing else
    import shutil

    shutil.rmtree(out / "flights" / "roof-2")
    stamps = {p: p.stat().st_mtime_ns for p in (out / "flights").rglob("*") if p.is_file()}
    assert main(["batch", str(survey), "--out", str(out), "--workers", "2", "--stage", "vegetation"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("survey: 3 flights (1 done, 2 skipped, 0 failed)")
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert FlightDataset(out / "flights" / "roof-2").read_results()["stages"]["vegetation"]["status"] == "ok"
    # a finished survey re-run: nothing to do, no dataset touched
    stamps = {p: p.stat().st_mtime_ns for p in (out / "flights").rglob("*") if p.is_file()}
    assert main(["batch", str(survey), "--out", str(out), "--workers", "2", "--stage", "vegetation"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("survey: nothing to do: all 3 flights up to date (0 done, 3 skipped, 0 failed)")
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


@pytest.mark.slow
@pytest.mark.flight
def test_a_worker_killed_mid_task_is_retried_and_leaves_no_partial_dataset(flights, tmp_path, cluster):
    from distributed import Client

    survey = write_survey(flights, [flight_row("victim", "frontal"), flight_row("other", "roof")],
                          "survey_kill.csv")
    out = tmp_path / "out"
    killed: dict = {}

    def kill_during_ingest() -> None:
        with Client(cluster.scheduler_address) as client:
            pids = client.run(os.getpid)  # worker address -> PID, asked before the run starts
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                # poll the file system only (fast): the victim's dataset is being written right now
                if (out / "flights").is_dir() and any((out / "flights").glob(".victim.tmp-*")):
                    busy = [w for w, keys in client.processing().items() if any("flight-victim-" in k for k in keys)]
                    if busy:
                        os.kill(pids[busy[0]], signal.SIGKILL)
                        killed.update(pid=pids[busy[0]], worker=busy[0])
                        return
                time.sleep(0.001)

    watcher = threading.Thread(target=kill_during_ingest, daemon=True)
    watcher.start()
    summary = run_batch(survey, out, scheduler=cluster.scheduler_address, stages=["vegetation"])
    watcher.join(timeout=5)
    assert killed, "the victim's ingest was never seen in progress"
    assert summary.counts == {"done": 2, "skipped": 0, "failed": 0}
    victim = next(r for r in summary.flights if r["name"] == "victim")
    assert victim["worker_pid"] != killed["pid"]
    assert no_temporaries(out)
    for name in ("victim", "other"):
        ds = FlightDataset(out / "flights" / name)
        kept = [f for f in ds.read_json("frames.json")["frames"] if f["kept"]]
        assert len(ds.frames()) == len(kept) == 6
        assert ds.read_results()["stages"]["vegetation"]["status"] == "ok"
        assert all(ds.has_mask("vegetation", f) for f in ds.frames())


@pytest.mark.slow
@pytest.mark.flight
def test_a_broken_flight_fails_alone_with_its_reason(flights, tmp_path, cluster, capsys):
    (flights / "garbage.mp4").write_bytes(b"not a video at all" * 100)
    survey = write_survey(flights, [flight_row("good", "roof"),
                                    {**flight_row("no-video", "roof"), "video": "roof/missing.mp4"},
                                    {**flight_row("garbled", "roof"), "video": "garbage.mp4"}], "survey_bad.csv")
    out = tmp_path / "out"
    rc = main(["batch", str(survey), "--out", str(out), "--scheduler", cluster.scheduler_address,
               "--stage", "vegetation"])
    captured = capsys.readouterr()
    assert rc == 1
    assert captured.out.strip().splitlines()[-1].startswith("survey: 3 flights (1 done, 0 skipped, 2 failed) in ")
    by_name = {r["name"]: r for r in read_csv(out / "flights.csv")}
    assert by_name["good"]["status"] == "done"
    assert by_name["no-video"]["status"] == "failed" and "missing.mp4" in by_name["no-video"]["error"]
    assert by_name["garbled"]["status"] == "failed" and "garbage.mp4" in by_name["garbled"]["error"]
    assert not (out / "flights" / "no-video").exists() and not (out / "flights" / "garbled").exists()
    assert FlightDataset(out / "flights" / "good").read_results()["stages"]["vegetation"]["status"] == "ok"
    failed_rows = [r for r in read_csv(out / "survey.csv") if r["kind"] == "failed flight"]
    assert {r["datasets"]: bool(r["error"]) for r in failed_rows} == {"no-video": True, "garbled": True}
    assert "failed: garbled (survey_bad.csv row 3): " in captured.err


def test_survey_file_mistakes_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "s.csv"
    bad.write_text("name,video,log,colour\nx,a.mp4,a.tlog,red\n")
    with pytest.raises(UserError, match="unknown column colour"):
        load_survey(bad, tmp_path / "out")
    (tmp_path / "twice.json").write_text(json.dumps([{"video": "a/v.mp4", "log": "l"}, {"video": "a/v.mp4", "log": "m"}]))
    with pytest.raises(UserError, match="same name"):
        load_survey(tmp_path / "twice.json", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 2
    assert "no flight dataset" in capsys.readouterr().err
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps({"flights": [{"video": "v/a.mp4", "log": "v/a.tlog", "mode": "roof",
                                           "site": "site.geojson", "buildings": "A;B"}]}))
    (f,) = load_survey(ok, tmp_path / "out")
    assert f.name == "v-a" and f.buildings == ["A", "B"]
    assert f.inputs["video"] == str((tmp_path / "v" / "a.mp4").resolve())
    assert f.dataset == str((tmp_path / "out" / "flights" / "v-a").resolve())
    assert main(["batch", str(ok), "--out", str(tmp_path / "out"), "--stage", "no_such_stage"]) == 2
    assert "unknown stage no_such_stage" in capsys.readouterr().err


def test_survey_rows_keep_the_best_measurement_and_map_the_gap(tmp_path):
    from simlogs.demo_site import demo_site_geojson

    site = demo_site_geojson()

    def record(name, mode, gap, unc, area=None):
        figs = {"gap_m": {"value": gap, "unit": "m"}, "uncertainty_m": {"value": unc, "unit": "m"}}
        stages = {"distance": {"status": "ok", "figures": figs}}
        if area is not None:
            stages["roof_area"] = {"status": "ok", "figures": {  # the first building plain, the others prefixed
                "area_m2": {"value": area, "unit": "m2"}, "shape_class": {"value": "rectangular", "unit": ""},
                "reentrant_ratio": {"value": 0.0, "unit": "ratio"}, "B.area_m2": {"value": 180.0, "unit": "m2"},
                "B.reentrant_ratio": {"value": 0.3, "unit": "ratio"}, "B.shape_class": {"value": "L", "unit": ""}}}
        return {"name": name, "dataset": name, "status": "done",
                "capture": {"mode": mode, "buildings": ["A", "B"], "site": site}, "stages": stages}

    recs = [record("f", "frontal", 3.05, 0.08), record("i", "in-between", 2.98, 0.03),
            record("r", "roof", 3.2, 0.2, area=250.0),
            {"name": "x", "dataset": "x", "status": "failed", "error": "video file not found", "capture": {},
             "stages": {}, "buildings_listed": ["A", "C"]}]
    rows = survey_rows(recs)
    pair, a, b, failed = rows
    assert (pair["gap_m"], pair["gap_uncertainty_m"], pair["gap_dataset"], pair["gap_mode"]) == (2.98, 0.03, "i", "in-between")
    assert pair["gap_flights"] == "f (frontal): 3.05; i (in-between): 2.98; r (roof): 3.2"
    assert "roof_area_m2" not in pair and pair["datasets"] == ["f", "i", "r"]
    assert (a["subject"], a["roof_area_m2"], a["shape_class"], a["roof_dataset"]) == ("A", 250.0, "rectangular", "r")
    assert (b["subject"], b["roof_area_m2"], b["shape_class"], b["datasets"]) == ("B", 180.0, "L", ["r"])
    # indicative screening (the report's rules): the demo pair is 12 m and 9 m tall, IS 1893 asks for
    # R x 0.004 x (12 + 9) = 0.42 m, which a 2.98 m gap clears; B's 0.3 re-entrant projection is beyond 15 %
    assert (pair["screen_pounding_is1893"], pair["screen_pounding_is1893_required_m"]) == (False, 0.42)
    assert (a["screen_plan_irregularity_is1893"], b["screen_plan_irregularity_is1893"]) == (False, True)
    assert (failed["kind"], failed["subject"], failed["error"]) == ("failed flight", "A / C", "video file not found")
    features = survey_geojson(rows)["features"]
    assert [f["properties"]["subject"] for f in features] == ["A / B", "A", "B"]
    feature = features[0]
    # the pair's feature is the strip between the facing facades: 3 m wide on the demo site
    from shapely.geometry import shape

    from uvrsab_gcs.site import site_from_geojson

    s = site_from_geojson(site)
    ring = feature["geometry"]["coordinates"][0]
    e, n, _ = s.frame.to_enu([p[1] for p in ring], [p[0] for p in ring])
    strip = shape({"type": "Polygon", "coordinates": [list(zip(e, n))]})
    assert strip.is_valid and strip.distance(s.building("A").footprint_enu) < 0.01
    assert s.building("A").footprint_enu.distance(s.building("B").footprint_enu) == pytest.approx(3.0, abs=0.01)
    rect = list(strip.minimum_rotated_rectangle.exterior.coords)
    sides = sorted(((rect[i][0] - rect[i + 1][0]) ** 2 + (rect[i][1] - rect[i + 1][1]) ** 2) ** 0.5 for i in range(4))
    assert sides[0] == pytest.approx(3.0, abs=0.05)  # as wide as the gap
    assert feature["properties"]["gap_m"] == 2.98
