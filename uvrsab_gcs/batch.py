"""Survey scale: many flights, one Dask task each, one table and one map layer of the findings.

``run_batch(survey, out_dir)`` reads a survey (``load_survey``), runs ``pipeline.process_flight``
for every flight as one task on a Dask ``distributed`` cluster (a ``LocalCluster`` of worker
processes on loopback, or a running scheduler at ``tcp://HOST:PORT`` whose workers see the same
file system) and writes

``DIR/flights.csv``
    one row per flight: name, dataset, status (``done``, ``skipped`` when everything was up to
    date, ``failed``), the reason, wall and CPU seconds, the worker that ran it;
``DIR/survey.csv``
    one row per building and per pair of buildings (and per failed flight, saying why): the site
    (its name and file; ``site_id`` a hash of its footprints), gap, roof area, plan class,
    occupancy, screening indicators (yes/no/cannot be judged, and the finding in words), each with
    its unit in the column name, its uncertainty, the dataset it came from and every flight that
    measured it (``GROUP_flights``) and where the chosen value came from (``GROUP_provenance``:
    measured, or map / assumed / simulated with its source);
``DIR/survey.geojson``
    the same rows as Polygon features (a building's footprint; a pair's gap strip between the
    facing facades), WGS84 lon/lat, for QGIS or any GIS;
``DIR/survey_figures.csv``
    every figure of every stage of every flight (stage, figure, value, unit, provenance, source,
    status).

Listed flights are ingested into ``DIR/flights/NAME`` (built in a hidden temporary folder and
renamed into place by ingest); a folder of datasets is analysed in place. Resuming is the stage
runner's: an existing dataset is not ingested again and a stage whose inputs and settings are
unchanged is skipped, so re-running a finished survey does nothing. A worker that dies in the
middle of a flight loses only that attempt: the scheduler gives the task to another worker.

The batch knows no stage by name: it reads figures from ``results.json`` and maps the published
figure names (``FIGURE_COLUMNS``) to the survey's columns, whichever stage made them.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from .dataset import MANIFEST, atomic_write_bytes, atomic_write_json
from .errors import UserError

SURVEY_COLUMNS = ("name", "video", "log", "photos", "telemetry", "srt", "mission", "mode", "site",
                  "buildings", "camera", "fps")
PATH_COLUMNS = ("video", "log", "photos", "telemetry", "srt", "mission", "site")
FLIGHTS_DIR = "flights"

# published figure names -> (survey column group, column); groups are filled from one stage entry
FIGURE_COLUMNS: dict[str, tuple[str, str]] = {
    "gap_m": ("gap", "gap_m"),
    "uncertainty_m": ("gap", "gap_uncertainty_m"),
    "min_gap_m": ("gap", "gap_min_m"),
    "max_gap_m": ("gap", "gap_max_m"),
    "area_m2": ("roof", "roof_area_m2"),
    "area_uncertainty_m2": ("roof", "roof_area_uncertainty_m2"),
    "shape_class": ("roof", "shape_class"),
    "plan_irregular": ("roof", "plan_irregular"),
    "reentrant_ratio": ("roof", "reentrant_ratio"),
    "occupancy_pct": ("occupancy", "occupancy_pct"),
    "occupancy_uncertainty_pct": ("occupancy", "occupancy_uncertainty_pct"),
}
GROUP_KEY = {"gap": "gap_m", "roof": "area_m2", "occupancy": "occupancy_pct"}  # the figure a group needs
GROUP_UNCERTAINTY = {"gap": "uncertainty_m", "roof": "area_uncertainty_m2", "occupancy": "occupancy_uncertainty_pct"}


@dataclass
class Flight:
    """One flight of a survey: where its dataset is and what to ingest into it when absent."""

    name: str
    dataset: str
    inputs: dict = field(default_factory=dict)  # process_flight's ingest keywords (absolute paths)
    buildings: list[str] = field(default_factory=list)
    origin: str = ""  # "survey.csv row 3" or the dataset folder


# ---------------------------------------------------------------------------------------------
# the survey file


def load_survey(path: str | Path, out_dir: str | Path) -> list[Flight]:
    """The flights of a CSV or JSON survey file, or of a folder of flight datasets."""
    path = Path(path)
    if not path.exists():
        raise UserError("survey not found (a CSV or JSON list of flights, or a folder of datasets)", path)
    if path.is_dir():
        return _datasets_in(path)
    if path.suffix.lower() == ".csv":
        try:
            with open(path, newline="", encoding="utf-8-sig") as fh:
                rows = list(csv.DictReader(fh))
        except (UnicodeDecodeError, csv.Error) as exc:
            raise UserError(f"survey CSV is unreadable ({exc})", path) from None
    elif path.suffix.lower() == ".json":
        try:
            obj = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UserError(f"survey is not valid JSON ({exc})", path) from None
        rows = obj.get("flights") if isinstance(obj, dict) else obj
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise UserError("survey JSON must be a list of flight objects (or {\"flights\": [...]})", path)
    else:
        raise UserError("survey must be a .csv or .json file, or a folder of flight datasets", path)
    if not rows:
        raise UserError("survey lists no flight", path)
    flights = [_flight_from_row(r, i + 1, path, Path(out_dir)) for i, r in enumerate(rows)]
    seen: dict[str, str] = {}
    for f in flights:
        if f.name in seen:
            raise UserError(f"{f.origin} and {seen[f.name]} have the same name {f.name!r} "
                            "(give each flight a distinct 'name')", path)
        seen[f.name] = f.origin
    return flights


def _datasets_in(folder: Path) -> list[Flight]:
    if (folder / MANIFEST).is_file():
        roots = [folder]
    else:
        roots = sorted(p.parent for p in folder.rglob(MANIFEST)
                       if not any(part.startswith(".") for part in p.relative_to(folder).parts))
    if not roots:
        raise UserError("folder holds no flight dataset (no manifest.json inside)", folder)
    return [Flight(name=_slug(str(r.relative_to(folder))) if r != folder else _slug(folder.name),
                   dataset=str(r.resolve()), origin=str(r)) for r in roots]


def _flight_from_row(row: dict, number: int, survey: Path, out_dir: Path) -> Flight:
    origin = f"{survey.name} row {number}"
    row = {str(k).strip().lower(): v for k, v in row.items() if k is not None}
    unknown = sorted(set(row) - set(SURVEY_COLUMNS))
    if unknown:
        raise UserError(f"{origin}: unknown column {', '.join(unknown)} (columns: {', '.join(SURVEY_COLUMNS)})",
                        survey)
    val = {k: (v.strip() if isinstance(v, str) else v) for k, v in row.items() if v not in (None, "", [])}
    if ("video" in val) == ("photos" in val):
        raise UserError(f"{origin}: give a video (with its log) or a photos folder", survey)
    _check_capture_columns(val, origin, survey)
    base = survey.parent
    inputs: dict[str, Any] = {}
    for col in PATH_COLUMNS:
        if col in val:
            key = "subtitle" if col == "srt" else col
            inputs[key] = str((base / str(val[col])).resolve())
    buildings = val.get("buildings", [])
    if isinstance(buildings, str):
        buildings = [b.strip() for b in buildings.replace("|", ";").split(";") if b.strip()]
    inputs["buildings"] = [str(b) for b in buildings]
    for col in ("mode", "camera"):
        if col in val:
            inputs[col] = str(val[col])
    if "camera" in val and (base / str(val["camera"])).is_file():
        inputs["camera"] = str((base / str(val["camera"])).resolve())
    if "fps" in val:
        try:
            inputs["fps_hz"] = float(val["fps"])
        except (TypeError, ValueError):
            raise UserError(f"{origin}: fps {val['fps']!r} is not a number", survey) from None
    source = str(val.get("video") or val.get("photos"))
    name = _slug(str(val["name"])) if "name" in val else _slug(str(Path(source).with_suffix("")))
    return Flight(name=name, dataset=str((out_dir / FLIGHTS_DIR / name).resolve()), inputs=inputs,
                  buildings=inputs["buildings"], origin=origin)


def _check_capture_columns(val: dict, origin: str, survey: Path) -> None:
    """The capture columns of one row, checked in the survey's own words (column names, not the
    ingest command's flags)."""
    from missions.model import MODES

    if "mission" in val:
        clash = [c for c in ("mode", "site", "buildings") if c in val]
        if clash:
            raise UserError(f"{origin}: columns mission and {', '.join(clash)} conflict: the mission file holds the "
                            f"mode, site and buildings; fill either mission or {', '.join(clash)}, not both", survey)
    if "mode" in val and str(val["mode"]) not in MODES:
        raise UserError(f"{origin}: column mode is {val['mode']!r}; it must be one of {', '.join(MODES)}", survey)
    if "buildings" in val and "site" not in val:
        raise UserError(f"{origin}: column buildings needs column site (the site file that has them)", survey)
    if "site" in val and "mode" not in val:
        raise UserError(f"{origin}: column site needs column mode ({', '.join(MODES)})", survey)
    if "video" in val and "log" not in val:
        raise UserError(f"{origin}: column video needs column log (the flight log or the video's DJI .SRT)", survey)
    if "photos" in val and "log" in val:
        raise UserError(f"{origin}: with column photos, give a CSV in column telemetry (not log)", survey)


def _slug(text: str) -> str:
    out = "".join(c if c.isalnum() or c in "-_." else "-" for c in text.replace("\\", "/").replace("/", "-"))
    return out.strip("-.") or "flight"


# ---------------------------------------------------------------------------------------------
# the task (runs on a worker)


def run_flight_task(flight: dict, stages: list[str] | None, settings: dict | None, threads: int | None) -> dict:
    """Process one flight on a worker; never raises for a bad flight (its reason is returned)."""
    from .pipeline import process_flight

    if threads:
        import cv2

        cv2.setNumThreads(int(threads))
    t0, c0 = time.perf_counter(), time.process_time()
    record = {"name": flight["name"], "dataset": flight["dataset"], "status": "failed", "error": None,
              "ran": [], "stages": {}, "capture": {}, "worker_pid": os.getpid(), "threads": threads,
              "cpu_s_by_step": {}}
    started: dict[str, float] = {}

    def on_event(ev) -> None:  # CPU seconds of this process (all its threads) per step: ingest, stages, report
        if ev.kind == "start":
            started[ev.stage] = time.process_time()
        elif ev.stage in started and ev.kind in ("done", "failed"):
            record["cpu_s_by_step"][ev.stage] = round(time.process_time() - started.pop(ev.stage), 3)

    try:
        res = process_flight(flight["dataset"], **flight["inputs"], stages=stages, settings=settings,
                             on_event=on_event)
        record.update(status=res.status, error=res.error, ran=res.ran, stages=res.stages, report=res.report)
    except UserError as exc:
        record["error"] = str(exc)
    except Exception as exc:  # one flight's crash must not stop the survey
        record["error"] = f"{type(exc).__name__}: {exc}"
    if (Path(flight["dataset"]) / MANIFEST).is_file():
        from .dataset import FlightDataset

        with contextlib.suppress(UserError):
            cap = FlightDataset(flight["dataset"]).capture
            record["capture"] = {"mode": cap.get("mode"), "buildings": cap.get("buildings") or [],
                                 "site": cap.get("site")}
    record["wall_s"] = round(time.perf_counter() - t0, 3)
    record["cpu_s"] = round(time.process_time() - c0, 3)
    return record


# ---------------------------------------------------------------------------------------------
# the cluster


def default_threads(workers: int) -> int:
    """Each local worker's share of this machine's cores, for the stages' own thread pools."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))


@contextlib.contextmanager
def dask_client(scheduler: str, workers: int, threads: int | None) -> Iterator[Any]:
    """A ``distributed.Client``: a new LocalCluster of ``workers`` processes on loopback, or the
    running scheduler at ``tcp://HOST:PORT``."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler == "local":
        if workers < 1:
            raise UserError(f"--workers must be at least 1, not {workers}")
        env = {k: int(threads or 1) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        env["GLOG_minloglevel"] = 2  # libraries' glog chatter (COLMAP) would drown the progress bar
        with dask.config.set({"distributed.nanny.pre-spawn-environ": {"MALLOC_TRIM_THRESHOLD_": 65536, **env}}), \
                warnings.catch_warnings():
            # its HTTP endpoint (loopback) moves to a free port when 8787 is taken: nothing to warn about
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    if not scheduler.startswith("tcp://"):
        raise UserError(f"--scheduler takes 'local' or tcp://HOST:PORT, not {scheduler!r}")
    try:
        client = Client(scheduler, timeout="15s")
    except (OSError, TimeoutError) as exc:
        raise UserError(f"could not reach the Dask scheduler at {scheduler} ({exc}); start it with "
                        "'dask scheduler' and workers with 'dask worker tcp://HOST:8786'") from None
    with client:
        yield client


# ---------------------------------------------------------------------------------------------
# the run


@dataclass
class BatchSummary:
    flights: list[dict]
    out: str
    wall_s: float
    counts: dict[str, int]
    outputs: dict[str, str]
    startup_s: float = 0.0  # of wall_s: until the cluster was there (workers start and import)

    @property
    def line(self) -> str:
        c = self.counts
        head = (f"nothing to do: all {c['skipped']} flights up to date" if c["skipped"] == len(self.flights)
                else f"{len(self.flights)} flights")
        return (f"survey: {head} ({c['done']} done, {c['skipped']} skipped, {c['failed']} failed) "
                f"in {self.wall_s:.1f} s; {self.outputs['survey_csv']}, {self.outputs['survey_geojson']}")


def run_batch(survey: str | Path, out_dir: str | Path, scheduler: str = "local", workers: int = 2,
              stages: list[str] | None = None, settings: dict | None = None, threads: int | None = None,
              on_flight: Callable[[dict, int, int], None] | None = None) -> BatchSummary:
    """Process every flight of ``survey`` on a Dask cluster and write the survey's outputs."""
    from distributed import as_completed

    t0 = time.perf_counter()
    out = Path(out_dir)
    flights = load_survey(survey, out)
    _check_stages(stages, settings)
    if threads is None and scheduler == "local":
        threads = default_threads(workers)
    settings = with_thread_settings(settings, threads)
    records: dict[str, dict] = {}
    with dask_client(scheduler, workers, threads) as client:
        try:
            client.wait_for_workers(1, timeout=120)
        except TimeoutError:
            raise UserError(f"no Dask worker joined the scheduler at {scheduler} within 120 s; start one "
                            f"with 'dask worker {scheduler}'") from None
        startup_s = time.perf_counter() - t0
        (out / FLIGHTS_DIR).mkdir(parents=True, exist_ok=True)  # only once the cluster is there
        run_id = os.urandom(3).hex()  # two surveys on one scheduler must not share task keys
        futures = {client.submit(run_flight_task, vars(f), stages, settings, threads,
                                 key=f"flight-{f.name}-{run_id}", pure=False): f for f in flights}
        for n, fut in enumerate(as_completed(futures), 1):
            f = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # the task's worker died too often (KilledWorker) or similar
                rec = {"name": f.name, "dataset": f.dataset, "status": "failed", "ran": [], "stages": {},
                       "capture": {}, "error": f"{type(exc).__name__}: {exc}"}
            rec["origin"] = f.origin
            rec["buildings_listed"] = f.buildings
            rec["site_file"] = f.inputs.get("site") or None
            rec["mission_file"] = f.inputs.get("mission") or None
            records[f.name] = rec
            if on_flight:
                on_flight(rec, n, len(flights))
    _sweep_staging(out / FLIGHTS_DIR)
    ordered = [records[f.name] for f in flights]
    outputs = write_survey(ordered, out)
    counts = {k: sum(r["status"] == k for r in ordered) for k in ("done", "skipped", "failed")}
    return BatchSummary(ordered, str(out), round(time.perf_counter() - t0, 2), counts, outputs, round(startup_s, 2))


def with_thread_settings(settings: dict | None, threads: int | None) -> dict:
    """``num_threads = threads`` for every installed stage whose settings have that field and
    where the user set none (a stage's own pool would otherwise take every core of the machine
    in each worker). It is a setting like any other: changing it re-runs those stages."""
    from dataclasses import fields, is_dataclass

    from .stages import discover_stages

    out = {k: dict(v) for k, v in (settings or {}).items()}
    if not threads:
        return out
    for name, stage in discover_stages()[0].items():
        if is_dataclass(stage.Settings) and "num_threads" in {f.name for f in fields(stage.Settings)}:
            out.setdefault(name, {}).setdefault("num_threads", int(threads))
    return out


def _check_stages(stages: list[str] | None, settings: dict | None) -> None:
    """Unknown stage names and bad setting values (a choice not offered, a number out of bounds)
    are the user's mistake for the whole survey, not each flight's failure."""
    from .stages import check_stage_settings, discover_stages

    installed, _ = discover_stages()
    unknown = [n for n in list(stages or []) + list(settings or {}) if n not in installed]
    if unknown:
        raise UserError(f"unknown stage {', '.join(unknown)} (installed: {', '.join(installed) or 'none'}; "
                        "see 'uvrsab stages')")
    check_stage_settings(installed, settings or {})


def _sweep_staging(folder: Path) -> None:
    """Remove ingest temporaries that a killed worker left behind (all tasks have ended)."""
    for p in folder.glob(".*.tmp-*"):
        shutil.rmtree(p, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# the survey's outputs


def _site_id(site: dict | None) -> str:
    if not site:
        return ""
    return hashlib.sha1(json.dumps(site, sort_keys=True).encode()).hexdigest()[:8]


def site_label(rec: dict) -> str:
    """The site as a person names it in survey.csv: its name and the file it came from
    (``campus (campus_osm.geojson)``, ``demo (in mission.json)``); ``site_id`` keeps the hash
    that tells two versions of a file apart."""
    site = (rec.get("capture") or {}).get("site")
    name = site.get("name") if isinstance(site, dict) and isinstance(site.get("name"), str) else None
    if rec.get("site_file"):
        file = Path(rec["site_file"]).name
        return file if not name or name == Path(file).stem else f"{name} ({file})"
    if rec.get("mission_file"):
        return f"{name or 'the site'} (in {Path(rec['mission_file']).name})"
    if name:
        return name
    return f"site {_site_id(site)}" if site else ""


def figures_of(rec: dict) -> dict[str, tuple[str, dict]]:
    """Figure name -> (stage, figure dict) over a flight's stages that ran ok (first stage wins)."""
    out: dict[str, tuple[str, dict]] = {}
    for stage, entry in rec.get("stages", {}).items():
        if entry.get("status") != "ok":
            continue
        for name, fig in entry.get("figures", {}).items():
            out.setdefault(name, (stage, fig))
    return out


def _group_values(figs: dict, group: str, prefix: str = "") -> dict | None:
    """The columns of one group from one flight, taken from the stage that made the group's key figure."""
    key = figs.get(prefix + GROUP_KEY[group])
    if key is None:
        return None
    stage = key[0]
    values = {}
    for name, (g, col) in FIGURE_COLUMNS.items():
        hit = figs.get(prefix + name)
        if g == group and hit is not None and hit[0] == stage:
            values[col] = hit[1].get("value")
    unc = figs.get(prefix + GROUP_UNCERTAINTY[group])
    prov = key[1].get("provenance") or "measured"
    source = key[1].get("source") or ""
    return {"values": values, "uncertainty": unc[1].get("value") if unc and unc[0] == stage else None,
            "stage": stage, "provenance": f"{prov}: {source}" if source and prov != "measured" else prov}


def _subjects(rec: dict, buildings: list[str]) -> list[tuple[str, tuple[str, ...], str, tuple[str, ...]]]:
    """(kind, building names, figure-name prefix, groups) that a flight's figures describe.

    As in the report: a stage that measures several buildings reports the first one's figures
    plain and prefixes the others' with their names (``B.area_m2``); a gap and an occupancy
    without a prefix are the flight's buildings together."""
    every = tuple(GROUP_KEY)
    if len(buildings) < 2:
        return [("building" if buildings else "flight", tuple(buildings) or (rec["name"],), "", every)]
    out = [("pair" if len(buildings) == 2 else "buildings", tuple(buildings), "", ("gap", "occupancy")),
           ("building", (buildings[0],), "", ("roof",))]
    return out + [("building", (b,), f"{b}.", ("roof", "occupancy")) for b in buildings]


def survey_rows(records: list[dict]) -> list[dict]:
    """One row per (site, building or pair) with the best value of each group of figures (the
    smallest uncertainty over the flights that measured it; ``GROUP_flights`` lists them all when
    several did), plus a row per failed flight. Which row a figure lands in: ``_subjects``."""
    rows: dict[tuple, dict] = {}
    found: dict[tuple, dict[str, list]] = {}
    for rec in records:
        cap = rec.get("capture") or {}
        if not cap:
            continue
        site, figs = _site_id(cap.get("site")), figures_of(rec)
        label = site_label(rec)
        for kind, names, prefix, allowed in _subjects(rec, list(cap.get("buildings") or [])):
            groups = {g: v for g in allowed if (v := _group_values(figs, g, prefix))}
            key = (site, kind, names)
            if kind == "building" and len(names) == 1 and names != tuple(cap.get("buildings") or []) and not groups:
                continue  # a building of a pair flight gets a row only for what was measured of it alone
            row = rows.setdefault(key, {"site": label, "site_id": site, "kind": kind, "subject": " / ".join(names),
                                        "datasets": [], "_site": cap.get("site"), "_names": names})
            if rec["name"] not in row["datasets"]:
                row["datasets"].append(rec["name"])
            for g, v in groups.items():
                found.setdefault(key, {}).setdefault(g, []).append({**v, "dataset": rec["name"],
                                                                     "mode": cap.get("mode")})
    for key, row in rows.items():
        for group, cands in found.get(key, {}).items():
            best = min(cands, key=lambda c: (not isinstance(c["uncertainty"], (int, float)),
                                             c["uncertainty"] if isinstance(c["uncertainty"], (int, float)) else 0))
            row.update(best["values"])
            row[f"{group}_dataset"], row[f"{group}_mode"] = best["dataset"], best["mode"]
            row[f"{group}_provenance"] = best["provenance"]  # measured, or map / assumed / simulated and the source
            # every flight that measured it, the chosen one too (one flight: that one)
            row[f"{group}_flights"] = "; ".join(
                f"{c['dataset']} ({c['mode']}): {c['values'].get(FIGURE_COLUMNS[GROUP_KEY[group]][1])}"
                for c in cands)
    out = list(rows.values())
    failures = [r for r in records if r["status"] == "failed"]
    for row in out:
        bad = [r for r in failures if r["name"] in row["datasets"]]
        row["status"] = "incomplete" if bad else "ok"
        if bad:
            row["error"] = "; ".join(f"{r['name']}: {r.get('error')}" for r in bad)
    for rec in failures:
        cap = rec.get("capture") or {}
        names = cap.get("buildings") or rec.get("buildings_listed") or []
        out.append({"site": site_label(rec), "site_id": _site_id(cap.get("site")), "kind": "failed flight",
                    "subject": " / ".join(names) or rec["name"],
                    "datasets": [rec["name"]], "status": "failed", "error": rec.get("error")})
    _add_screening(out)
    return out


def _add_screening(rows: list[dict]) -> None:
    """Indicative screening columns (``uvrsab_gcs.report.screening``, the report's rules) from each row's
    measured gap, re-entrant ratio and occupancy; heights from the site file, as in the report:
    ``screen_<indicator>_<rule>`` is True (raised), False (clear) or None (cannot be judged; in
    survey.csv: yes, no, cannot be judged), ``..._finding`` the finding in words and
    ``..._required_<unit>`` the limit it was held against."""
    from .report.screening import screening_indicators

    for row in rows:
        names = list(row.get("_names") or ())
        found = []
        if row["kind"] in ("pair", "building") and "gap_m" in row:
            found.append({"kind": "gap", "subject": names, "value": row["gap_m"]})
        if "reentrant_ratio" in row or "shape_class" in row:
            found.append({"kind": "plan", "subject": names, "value": row.get("reentrant_ratio"),
                          "shape_class": row.get("shape_class")})
        if "occupancy_pct" in row:
            found.append({"kind": "occupancy", "subject": names, "value": row["occupancy_pct"]})
        if not found:
            continue
        for ind in screening_indicators(found, _heights(row.get("_site")), "site file"):
            rule = ind.get("rule", "")
            code = "is1893" if "IS 1893" in rule else "fema_p154" if "FEMA" in rule else "note"
            col = "screen_" + _slug(ind["indicator"].split(" (")[0]).replace("-", "_").lower() + "_" + code
            unit = {"m": "_m", "%": "_pct", "m2": "_m2", "ratio": "_ratio"}.get(ind.get("unit"), "")
            row[col] = ind.get("flag")
            row[f"{col}_required{unit}"] = ind.get("required")
            row[f"{col}_finding"] = ind.get("result")


def _heights(site: dict | None) -> dict[str, float]:
    if not site:
        return {}
    out = {}
    for f in site.get("features", []):
        p = f.get("properties") or {}
        if isinstance(p.get("height_m"), (int, float)):
            out[str(p.get("name"))] = float(p["height_m"])
    return out


CSV_HEAD = ("site", "site_id", "kind", "subject", "datasets", "gap_m", "gap_uncertainty_m", "gap_min_m", "gap_max_m", "gap_dataset",
            "gap_mode", "gap_flights", "roof_area_m2", "roof_area_uncertainty_m2", "shape_class",
            "plan_irregular", "reentrant_ratio", "roof_dataset", "roof_mode", "occupancy_pct",
            "occupancy_uncertainty_pct", "occupancy_dataset", "occupancy_mode")


def _csv_cell(key: str, value) -> str:
    """A value as survey.csv writes it: a flag as yes/no (a screening flag that cannot be judged
    as such), lists joined with ';', a missing value empty."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "cannot be judged" if key.startswith("screen_") and "_required" not in key and \
            not key.endswith("_finding") else ""
    if isinstance(value, list):
        return ";".join(str(v) for v in value)
    return value


def _csv_text(rows: list[dict], head: tuple[str, ...], tail: tuple[str, ...] = ("status", "error")) -> str:
    extra = sorted({k for r in rows for k in r if not k.startswith("_")} - set(head) - set(tail))
    cols = list(head) + extra + list(tail)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _csv_cell(k, v) for k, v in r.items()})
    return buf.getvalue()


def survey_geojson(rows: list[dict]) -> dict:
    """Polygon features: a building's footprint, a pair's gap strip (lon/lat, WGS84)."""
    from shapely.geometry import MultiPoint, Polygon
    from shapely.geometry.polygon import orient

    from .site import facing_facades, site_from_geojson

    features = []
    sites: dict[str, Any] = {}
    for row in rows:
        site_gj = row.get("_site")
        if not site_gj or row["kind"] == "failed flight":
            continue
        sid = row.get("site_id") or row["site"]
        if sid not in sites:
            try:
                sites[sid] = site_from_geojson(site_gj)
            except UserError:
                sites[sid] = None
        site = sites[sid]
        names = row["_names"]
        if site is None or not all(n in site.buildings for n in names):
            continue
        if row["kind"] == "pair":
            pair = facing_facades(site.building(names[0]), site.building(names[1]))
            strip = MultiPoint([tuple(p) for p in (*pair.edge_a, *pair.edge_b)]).convex_hull
            if strip.geom_type != "Polygon":
                continue
            ring = [list(map(float, site.frame.to_wgs84(e, n)[1::-1])) for e, n in strip.exterior.coords]
        elif row["kind"] == "building":
            ring = [list(map(float, c)) for c in site.building(names[0]).footprint_wgs84]
            if ring and ring[0] != ring[-1]:
                ring.append(ring[0])
        else:
            continue
        if len(ring) < 4:
            continue
        ring = [list(c) for c in orient(Polygon(ring), 1.0).exterior.coords]  # RFC 7946: exterior anticlockwise
        props = {k: (";".join(v) if isinstance(v, list) else v) for k, v in row.items() if not k.startswith("_")}
        features.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                         "properties": props})
    return {"type": "FeatureCollection", "name": "uvrsab survey", "features": features}


def figure_rows(records: list[dict]) -> list[dict]:
    rows = []
    for rec in records:
        for stage, entry in rec.get("stages", {}).items():
            figs = entry.get("figures") or {}
            for name, fig in figs.items():
                rows.append({"flight": rec["name"], "dataset": rec["dataset"], "stage": stage,
                             "status": entry.get("status"), "figure": name, "value": fig.get("value"),
                             "unit": fig.get("unit"), "description": fig.get("description"),
                             "provenance": fig.get("provenance") or "measured", "source": fig.get("source") or ""})
            if not figs:
                rows.append({"flight": rec["name"], "dataset": rec["dataset"], "stage": stage,
                             "status": entry.get("status"), "error": entry.get("error")})
    return rows


def write_survey(records: list[dict], out: Path) -> dict[str, str]:
    """Write flights.csv, survey.csv, survey.geojson and survey_figures.csv (each atomically)."""
    rows = survey_rows(records)
    paths = {k: out / n for k, n in (("flights_csv", "flights.csv"), ("survey_csv", "survey.csv"),
                                      ("survey_geojson", "survey.geojson"), ("figures_csv", "survey_figures.csv"))}
    flight_rows = [{"name": r["name"], "dataset": r["dataset"], "origin": r.get("origin"), "status": r["status"],
                    "error": r.get("error"), "ran": r.get("ran") or [], "wall_s": r.get("wall_s"),
                    "cpu_s": r.get("cpu_s"), "worker_pid": r.get("worker_pid")} for r in records]
    atomic_write_bytes(paths["flights_csv"], _csv_text(flight_rows, ("name", "dataset", "origin", "ran",
                                                                     "wall_s", "cpu_s", "worker_pid")).encode())
    atomic_write_bytes(paths["survey_csv"], _csv_text(rows, CSV_HEAD).encode())
    atomic_write_json(paths["survey_geojson"], survey_geojson(rows))
    atomic_write_bytes(paths["figures_csv"], _csv_text(
        figure_rows(records), ("flight", "dataset", "stage", "figure", "value", "unit", "description", "provenance",
                               "source")).encode())
    return {k: str(p) for k, p in paths.items()}
