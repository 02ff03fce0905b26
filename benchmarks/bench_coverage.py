"""Do the reported uncertainties cover the truth? Seeded field flights per capture mode (issue 24 item 5).

Each flight is a generated pair of flat-roofed buildings P and Q (``simlogs.gen_sites.pair_site_geojson``:
gap, turn, sizes, heights and the offset along the facade drawn from the flight's seed), planned on a
ROUGH map of it (``rough_map_geojson``, seeded: each footprint shifted up to 1 m, turned 2 degrees, grown
4 %, its height 0.5 m off) with the nominal camera, rendered in the EXACT world with ``--noise field`` and
the flight's own seed (a true camera 2 to 5 % off the nominal focal length, lens distortion, rolling
shutter, blur, codec, gimbal tilt, wind, GPS multipath), ingested with the nominal ``camera.json`` the
flight ships, and analysed: ``uvrsab sim flight`` -> ``ingest`` -> ``analyze`` (distance; on roof
flights also roof_area and roof_layout), the same commands a user runs.

Compared with the flight's ``truth.json``:

* gap P/Q per mode (``distance``: ``gap_m``, ``uncertainty_m``), error in % of the true gap;
* roof area of each building at nadir (``roof_area``: ``[B.]area_m2``, ``[B.]area_uncertainty_m2``), in %;
* NSE occupancy (``roof_layout``: ``occupancy_pct``, ``occupancy_uncertainty_pct``), error in points;
* the focal length the stages used (``sfm/camera_refined.json``: ``focal_px``, ``focal_sigma_px``,
  ``intrinsics_source``) against the true one, in %, over all flights and over those where sfm refined it;
  k1 against the true k1 (absolute) in the per-flight table.

Per figure: flights measured, flights that failed (a run or a stage that failed, or a figure missing:
counted, never left out), mean absolute error, max, the share of flights with |error| <= 2 sigma, and
the mean reported 1-sigma over the observed RMS error (about 1 for an honest error bar; the goal is at
least 90 % within 2 sigma and the ratio at most 3). Then one line per flight and figure.

Flights run in a process pool (``--jobs``, 1 or 2), modes interleaved (flight 1 of each mode, then flight
2, ...) so that ``--budget-s`` (no flight starts after it) leaves the modes balanced. ``--json OUT`` is
rewritten after every flight (atomically), so a killed run leaves what it measured.

Run: ``python benchmarks/bench_coverage.py [--flights 20] [--modes frontal in-between roof] [--seed 0]
[--jobs 2] [--resolution 480x270] [--budget-s S] [--json /tmp/coverage.json]``.

``--noise FILE`` flies with a JSON file of ``simlogs.noise.NoiseModel`` fields instead of ``field``
(an ablation: one term or group turned off). ``--keep DIR`` keeps the flights; ``--reanalyze DIR``
(same ``--seed``, ``--flights`` and ``--modes``) flies nothing and re-runs only ``--restage`` (default
roof_area roof_layout; add nse when its artefact changed) on them with the code as it is now, so a
change to those stages is measured on the very same flights in a minute or two a flight instead of
five. Tune on one ``--seed``, report on another.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODES = ("frontal", "in-between", "roof")
PAIR = ["P", "Q"]
# what a flight of each mode is compared on (the focal length on every flight)
FIGURES_BY_MODE = {"frontal": ["gap", "focal"], "in-between": ["gap", "focal"],
                   "roof": ["gap", "roof area", "occupancy", "focal"]}
STAGES_BY_MODE = {"frontal": ["distance"], "in-between": ["distance"],
                  "roof": ["distance", "roof_area", "roof_layout"]}
# the goals, printed beside the statistics
COVERAGE_GOAL = 0.90
SIGMA_RATIO_GOAL = 3.0
ERROR_GOALS = {"gap": "mean <= 1 %, max <= 2.5 %", "roof area": "mean <= 2 %", "occupancy": "<= 2 points",
               "focal": "within 0.5 %", "focal (refined)": "within 0.5 %"}


# -- the flights -----------------------------------------------------------------------------------


def flight_seed(seed: int, mode: str, index: int) -> int:
    """One seed per flight (the noise draws, the rough map and the site): distinct over modes and indices."""
    return int(seed) * 100000 + MODES.index(mode) * 1000 + int(index)


def draw_case(mode: str, index: int, seed: int = 0) -> dict:
    """The site of flight ``index`` of ``mode``: a pair P/Q with its gap, turn, sizes, heights and
    offset drawn from the flight's seed. In-between flights get gaps from 4 to 8 m (the planner needs
    room for the vehicle), the others 2 to 10 m."""
    s = flight_seed(seed, mode, index)
    rng = np.random.default_rng([s, 24])
    gap = rng.uniform(4.0, 8.0) if mode == "in-between" else rng.uniform(2.0, 10.0)
    return {"name": f"{mode}-{index:02d}", "mode": mode, "index": int(index), "seed": s,
            "gap_m": round(float(gap), 2), "rotation_deg": round(float(rng.uniform(-90.0, 90.0)), 1),
            "size_a_m": [round(float(x), 1) for x in rng.uniform((8.0, 10.0), (13.0, 15.0))],
            "size_b_m": [round(float(x), 1) for x in rng.uniform((8.0, 10.0), (13.0, 15.0))],
            "height_a_m": round(float(rng.uniform(6.0, 11.0)), 1),
            "height_b_m": round(float(rng.uniform(6.0, 11.0)), 1),
            "offset_b_m": round(float(rng.uniform(-2.0, 2.0)), 1)}


def case_sites(case: dict) -> tuple[dict, dict]:
    """(exact site, rough map) GeoJSON of a case."""
    from simlogs.gen_sites import pair_site_geojson, rough_map_geojson

    exact = pair_site_geojson(case["gap_m"], case["rotation_deg"], size_a_m=tuple(case["size_a_m"]),
                              size_b_m=tuple(case["size_b_m"]), height_a_m=case["height_a_m"],
                              height_b_m=case["height_b_m"], offset_b_m=case["offset_b_m"])
    exact["name"] = f"bench_coverage {case['name']} (exact)"
    rough, _ = rough_map_geojson(exact, seed=case["seed"])
    rough["name"] = f"bench_coverage {case['name']} (rough map, seed {case['seed']})"
    return exact, rough


def ingest_rate_hz(mode: str, video_fps: float) -> float:
    from uvrsab_gcs.ingest import default_fps_hz

    return min(video_fps, default_fps_hz(mode))


def plan_on_map(rough: dict, mode: str, width_px: int, height_px: int, video_fps: float):
    """The mission planned on the rough map with the nominal camera at the video's size: video
    capture at the ingest rate; below 1280 px the GSD target follows the resolution (as ``uvrsab
    demo`` does)."""
    from missions.plan import plan_mission
    from simlogs.demo import inbetween_clearance_m
    from uvrsab_gcs.camera import load_camera
    from uvrsab_gcs.site import site_from_geojson

    site = site_from_geojson(rough, name="rough")
    settings: dict = {"fps": ingest_rate_hz(mode, video_fps)}
    if mode != "in-between":
        settings["capture"] = "video"
    if mode != "roof" and width_px < 1280:
        settings["gsd_target_cm_px"] = round(1280 / width_px, 2)
    if mode == "in-between":
        clearance = inbetween_clearance_m(site, pair=PAIR)
        if clearance is not None:
            settings["min_clearance_m"] = clearance
    camera = load_camera("sim_720p").with_video(width_px, height_px, video_fps)
    return plan_mission(site, mode, PAIR, camera, settings)


def _uvrsab() -> list[str]:
    exe = ROOT / ".venv" / "bin" / "uvrsab"
    return [str(exe)] if exe.exists() else ["uvrsab"]


class HardStop(Exception):
    """A step killed at ``--stop-s``: the flight is cut, not failed."""


def _run(cmd: list[str], timeout_s: float, stop_unix: float = math.inf) -> str | None:
    """Run a command; None when it succeeded, else why not (its last error lines). Killed after
    ``timeout_s`` (a failure) or at ``stop_unix`` (``HardStop``), whichever comes first."""
    left = stop_unix - time.time()
    if left <= 0:
        raise HardStop()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=min(timeout_s, left))
    except subprocess.TimeoutExpired:
        if left < timeout_s:
            raise HardStop() from None
        return f"timed out after {timeout_s:g} s"
    if r.returncode == 0:
        return None
    tail = (r.stderr.strip() or r.stdout.strip()).splitlines()[-3:]
    return f"exit {r.returncode}: " + " | ".join(tail)[-400:]


def run_flight(case: dict, work: str, opts: dict) -> dict:
    """Plan, render, ingest and analyse one case; returns its record (see ``flight_record``)."""
    from missions.model import save_mission

    if time.time() > opts["deadline_unix"]:
        return {"case": case, "status": "not run", "error": "the --budget-s ran out before it started"}
    d = Path(work) / case["name"]
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    t0 = time.perf_counter()
    mode, fps = case["mode"], opts["video_fps"][case["mode"]]
    walls = {}
    try:
        exact, rough = case_sites(case)
        (d / "exact.geojson").write_text(json.dumps(exact))
        (d / "rough.geojson").write_text(json.dumps(rough))
        mission = plan_on_map(rough, mode, opts["width_px"], opts["height_px"], fps)
        if mission.violations:
            raise RuntimeError("; ".join(str(v.as_dict()) for v in mission.violations)[:400])
        save_mission(mission, d / "mission.json")
    except Exception as exc:  # a plan that fails is a failed flight, reported with its reason
        return {"case": case, "status": "failed", "step": "plan", "error": f"{type(exc).__name__}: {exc}"[:400]}
    uv = _uvrsab()
    steps = [
        ("render", uv + ["sim", "flight", "--site", str(d / "exact.geojson"), "--mode", mode, "-b", PAIR[0], "-b",
                         PAIR[1], "--mission", str(d / "mission.json"), "--out", str(d / "flight"), "--fps", str(fps),
                         "--resolution", f"{opts['width_px']}x{opts['height_px']}", "--noise", opts.get("noise", "field"),
                         "--seed", str(case["seed"])] + (["--no-shadows"] if opts["no_shadows"] else [])),
        ("ingest", uv + ["ingest", "--video", str(d / "flight/video.mp4"), "--log", str(d / "flight/flight.tlog"),
                         "--mission", str(d / "flight/mission.json"), "--camera", str(d / "flight/camera.json"),
                         "--out", str(d / "ds"), "--fps", str(ingest_rate_hz(mode, fps))]),
        ("analyze", uv + ["analyze", str(d / "ds")] + [x for s in STAGES_BY_MODE[mode] for x in ("--stage", s)]),
    ]
    for step, cmd in steps:
        t = time.perf_counter()
        try:
            why = _run(cmd, opts["flight_timeout_s"], opts["stop_unix"])
        except HardStop:
            return {"case": case, "status": "cut", "step": step, "error": f"killed at --stop-s during {step}",
                    "wall_s": walls}
        walls[step] = round(time.perf_counter() - t, 1)
        if why and step != "analyze":  # a failed analysis still has results.json: its stages say what failed
            return {"case": case, "status": "failed", "step": step, "error": why, "wall_s": walls}
    try:
        record = flight_record(case, d)
    except Exception as exc:  # no results to read: say why analyze failed too
        return {"case": case, "status": "failed", "step": "analyze" if why else "read results",
                "error": f"{why + '; ' if why else ''}{type(exc).__name__}: {exc}"[:600], "wall_s": walls}
    walls["total"] = round(time.perf_counter() - t0, 1)
    record["wall_s"] = walls
    if not opts["keep"]:
        shutil.rmtree(d, ignore_errors=True)
    return record


def missing_producers(ds, names: list[str], installed: dict) -> list[str]:
    """The stages (in run order) that write an input of ``names`` missing from ``ds``, and theirs."""
    writer = {w: n for n, st in installed.items() for w in st.writes}
    out: list[str] = []

    def need(name: str) -> None:
        for r in installed[name].reads:
            w = writer.get(r)
            if w and w not in names and w not in out and not ds.has(r):
                need(w)
                out.append(w)

    for n in names:
        need(n)
    return out


def reanalyze_flight(case: dict, work: str, opts: dict) -> dict:
    """Re-run ``opts["restage"]`` (forced) on a flight kept by an earlier ``--keep`` run (its
    ``ds`` folder under ``work``), then read its record as ``run_flight`` does; a flight that was
    not kept, or whose earlier run failed before the analysis, is ``not run``."""
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.stages import discover_stages, run_stages

    d = Path(work) / case["name"]
    if not (d / "ds" / "results.json").exists() or not (d / "flight" / "truth.json").exists():
        return {"case": case, "status": "not run", "error": f"no kept flight at {d}"}
    t0 = time.perf_counter()
    installed, _ = discover_stages()
    names = [n for n in opts["restage"] if n in installed]
    try:
        ds = FlightDataset(d / "ds")
        missing = missing_producers(ds, names, installed)
        if missing:  # the earlier run stopped before them (a step timed out): run them once, as they are
            run_stages(ds, missing, stages={n: installed[n] for n in missing})
        run_stages(ds, names, stages={n: installed[n] for n in names}, force=True)
        record = flight_record(case, d)
    except Exception as exc:  # a stage that crashes is a failed flight, with why
        return {"case": case, "status": "failed", "step": "reanalyze", "error": f"{type(exc).__name__}: {exc}"[:600]}
    record["wall_s"] = {"reanalyze": round(time.perf_counter() - t0, 1)}
    return record


# -- reading one flight ----------------------------------------------------------------------------


def _value(figures: dict, key: str):
    f = figures.get(key)
    return f.get("value") if isinstance(f, dict) else None


def _entry(figure: str, truth, measured, sigma, unit: str, relative: bool, building: str | None = None,
           note: str = "") -> dict:
    """One compared figure. ``error`` and ``sigma_err`` are in the error's unit: % of the truth when
    ``relative``, else the figure's own unit (occupancy: points)."""
    e = {"figure": figure, "building": building, "unit": unit, "truth": truth, "measured": measured,
         "sigma": sigma, "relative": relative, "note": note, "error": None, "sigma_err": None}
    if truth is None or measured is None:
        return e
    scale = 100.0 / abs(truth) if relative else 1.0
    e["error"] = (float(measured) - float(truth)) * scale
    e["sigma_err"] = None if sigma is None else abs(float(sigma)) * scale
    return e


def _stage_error(stages: dict, stage: str) -> str:
    e = stages.get(stage)
    if e is None:
        return f"stage {stage} did not run"
    return f"{stage} {e.get('status')}: {e.get('error')}"


def _true_occupancy_pct(truth: dict, names: list[str]) -> float | None:
    """The true occupancy of the roofs ``names`` together (NSE area over roof area)."""
    bs = [truth["buildings"][n] for n in names if n in truth.get("buildings", {})]
    if not bs:
        return None
    roof = sum(b["roof_area_m2"] for b in bs)
    return 100.0 * sum(b.get("nse_occupancy_pct", 0.0) * b["roof_area_m2"] / 100.0 for b in bs) / max(roof, 1e-9)


def flight_record(case: dict, d: Path) -> dict:
    """The compared figures of one analysed flight folder ``d`` (``flight/truth.json``,
    ``ds/results.json``, ``ds/sfm/camera_refined.json``); a figure the stages did not give is an
    entry with ``measured`` None and why in ``note``."""
    truth = json.loads((d / "flight" / "truth.json").read_text())
    stages = json.loads((d / "ds" / "results.json").read_text()).get("stages", {})
    entries = []
    dist = stages.get("distance", {})
    true_gap = truth["pairs"][0]["gap_m"]
    if dist.get("status") == "ok":
        f = dist.get("figures", {})
        entries.append(_entry("gap", true_gap, _value(f, "gap_m"), _value(f, "uncertainty_m"), "m", True))
    else:
        entries.append(_entry("gap", true_gap, None, None, "m", True, note=_stage_error(stages, "distance")))
    if case["mode"] == "roof":
        entries += _roof_entries(truth, stages, _roof_area_main(d / "ds" / "roof_area.json"))
    entries.append(_focal_entry(truth, d / "ds" / "sfm" / "camera_refined.json", stages))
    cam = truth.get("camera") or {}
    return {"case": case, "status": "ok", "entries": entries,
            "true_camera": {"focal_px": (cam.get("true") or {}).get("focal_px"),
                            "nominal_focal_px": (cam.get("nominal") or {}).get("focal_px"),
                            "k1": ((cam.get("true") or {}).get("distortion") or [None])[0]},
            "stage_status": {k: v.get("status") for k, v in stages.items()}}


def _roof_area_main(path: Path) -> str | None:
    """The building roof_area published without a prefix (``main`` in roof_area.json), or None."""
    try:
        main = json.loads(path.read_text()).get("main")
    except (OSError, ValueError):
        return None
    return main if isinstance(main, str) else None


def _roof_entries(truth: dict, stages: dict, main: str | None = None) -> list[dict]:
    """Roof area per building and occupancy; ``main``: the building of the unprefixed area."""
    out = []
    ra = stages.get("roof_area", {})
    if ra.get("status") == "ok":
        f = ra.get("figures", {})
        main = main or _main_building(f, truth)
        for key in sorted(f):
            prefix, _, rest = key.rpartition(".")
            if rest != "area_m2":
                continue
            b = prefix or main
            tb = truth["buildings"].get(b, {})
            sig_key = f"{prefix}.area_uncertainty_m2" if prefix else "area_uncertainty_m2"
            if prefix == "" and any(k == f"{main}.area_m2" for k in f):
                continue  # the main building's figure published twice: count it once
            out.append(_entry("roof area", tb.get("roof_area_m2"), _value(f, key), _value(f, sig_key), "m2", True, b))
    if not out:
        why = _stage_error(stages, "roof_area") if ra.get("status") != "ok" else "roof_area gave no area_m2"
        out.append(_entry("roof area", None, None, None, "m2", True, note=why))
    rl = stages.get("roof_layout", {})
    f = rl.get("figures", {}) if rl.get("status") == "ok" else {}
    occ = [(k.rpartition(".")[0], k) for k in f if k.rpartition(".")[2] == "occupancy_pct"]
    for prefix, key in occ:
        names = [prefix] if prefix in truth.get("buildings", {}) else list(PAIR)
        sig_key = f"{prefix}.occupancy_uncertainty_pct" if prefix else "occupancy_uncertainty_pct"
        out.append(_entry("occupancy", _true_occupancy_pct(truth, names), _value(f, key), _value(f, sig_key),
                          "%", False, "+".join(names)))
    if not occ:
        why = _stage_error(stages, "roof_layout") if rl.get("status") != "ok" else "roof_layout gave no occupancy_pct"
        out.append(_entry("occupancy", _true_occupancy_pct(truth, PAIR), None, None, "%", False, note=why))
    return out


def _main_building(figures: dict, truth: dict) -> str:
    """Without roof_area.json's ``main``: the building whose prefixed area equals the unprefixed
    one, else the first of the pair (roof_area's own order)."""
    v = _value(figures, "area_m2")
    for b in truth.get("buildings", {}):
        if v is not None and _value(figures, f"{b}.area_m2") == v:
            return b
    return PAIR[0]


def _focal_entry(truth: dict, refined_path: Path, stages: dict) -> dict:
    true_f = ((truth.get("camera") or {}).get("true") or {}).get("focal_px")
    if not refined_path.exists():
        sfm = stages.get("sfm", {})
        why = "sfm wrote no camera_refined.json" if sfm.get("status") == "ok" else _stage_error(stages, "sfm")
        return _entry("focal", true_f, None, None, "px", True, note=why)
    cam = json.loads(refined_path.read_text())
    e = _entry("focal", true_f, cam.get("focal_px"), cam.get("focal_sigma_px"), "px", True,
               note=str(cam.get("intrinsics_source") or ""))
    e["source"] = cam.get("intrinsics_source")
    e["k1"] = cam.get("k1")
    e["degenerate_reason"] = cam.get("degenerate_reason")
    return e


# -- statistics ------------------------------------------------------------------------------------


def figure_key(record: dict, entry: dict) -> str:
    """The row of the summary an entry counts in: the gap per mode, the others over all modes."""
    if entry["figure"] == "gap":
        return f"gap {record['case']['mode']}"
    return entry["figure"]


def expected_keys(mode: str) -> list[str]:
    return [f"gap {mode}" if f == "gap" else f for f in FIGURES_BY_MODE[mode]]


def figure_stats(entries: list[dict], failed: int = 0) -> dict:
    """Statistics of one figure over its measured entries (``error`` and ``sigma_err`` in the
    error's unit): mean |error|, max |error|, RMS error, the share of the entries with a 1-sigma
    whose |error| is at most 2 sigma, and the mean 1-sigma over the RMS error. ``failed``: the
    flights where the figure was expected and not measured."""
    errs = np.array([e["error"] for e in entries if e.get("error") is not None], float)
    with_sigma = [e for e in entries if e.get("error") is not None and e.get("sigma_err") is not None]
    out = {"measured": int(len(errs)), "failed": int(failed), "with_sigma": len(with_sigma),
           "mean_abs_error": None, "max_abs_error": None, "rms_error": None, "mean_error": None,
           "within_2_sigma": None, "within_2_sigma_share": None, "mean_sigma": None, "sigma_over_rms": None}
    if len(errs):
        out.update(mean_abs_error=float(np.mean(np.abs(errs))), max_abs_error=float(np.max(np.abs(errs))),
                   rms_error=float(np.sqrt(np.mean(errs ** 2))), mean_error=float(np.mean(errs)))
    if with_sigma:
        e = np.array([x["error"] for x in with_sigma], float)
        s = np.array([x["sigma_err"] for x in with_sigma], float)
        inside = int(np.sum(np.abs(e) <= 2.0 * s * (1 + 1e-9)))  # exactly 2 sigma is inside
        rms = float(np.sqrt(np.mean(e ** 2)))
        out.update(within_2_sigma=inside, within_2_sigma_share=inside / len(with_sigma), mean_sigma=float(np.mean(s)),
                   sigma_over_rms=float(np.mean(s)) / rms if rms > 0 else math.inf)
    return out


def summarise(records: list[dict]) -> dict:
    """Per figure (``figure_key``), the statistics over the flights that ran. A flight that failed
    counts as failed for every figure its mode expects; a figure missing from a flight that ran
    counts as failed for that figure. Flights that were not run (budget) are counted apart."""
    by_key: dict[str, list[dict]] = {}
    failed: dict[str, int] = {}
    for r in records:
        if r["status"] in ("not run", "cut"):
            continue
        keys = expected_keys(r["case"]["mode"])
        for k in keys:
            by_key.setdefault(k, [])
            failed.setdefault(k, 0)
        if r["status"] != "ok":
            for k in keys:
                failed[k] += 1
            continue
        seen = set()
        for e in r["entries"]:
            k = figure_key(r, e)
            if e["error"] is None:
                if k not in seen:  # one failure per flight and figure
                    failed[k] = failed.get(k, 0) + 1
            else:
                by_key.setdefault(k, []).append(e)
                if k == "focal" and e.get("source") == "refined":
                    by_key.setdefault("focal (refined)", []).append(e)
            seen.add(k)
        for k in keys:
            if k not in seen:  # expected and not even reported as missing
                failed[k] += 1
    order = [f"gap {m}" for m in MODES] + ["roof area", "occupancy", "focal", "focal (refined)"]
    keys = [k for k in order if k in by_key] + [k for k in by_key if k not in order]
    return {k: figure_stats(by_key[k], failed.get(k, 0)) for k in keys}


def flight_counts(records: list[dict]) -> dict:
    """Flights per mode: asked, ok (analysed), failed (and at which step), not run."""
    out = {}
    for r in records:
        m = out.setdefault(r["case"]["mode"], {"asked": 0, "ok": 0, "failed": 0, "not_run": 0, "cut": 0,
                                                "failed_at": {}})
        m["asked"] += 1
        if r["status"] == "ok":
            m["ok"] += 1
        elif r["status"] == "not run":
            m["not_run"] += 1
        elif r["status"] == "cut":
            m["cut"] += 1
        else:
            m["failed"] += 1
            m["failed_at"][r.get("step", "?")] = m["failed_at"].get(r.get("step", "?"), 0) + 1
    return out


# -- printing --------------------------------------------------------------------------------------


def _f(v, fmt: str = "{:.2f}", none: str = "-") -> str:
    return none if v is None else fmt.format(v)


def error_unit(key: str) -> str:
    return "points" if key == "occupancy" else "%"


def format_summary(stats: dict) -> str:
    head = f"{'figure':18s} {'unit':>6s} {'flights':>7s} {'failed':>6s} {'mean|err|':>9s} {'max|err|':>8s} " \
           f"{'RMS':>6s} {'<=2 sigma':>12s} {'sigma/RMS':>9s}  goal"
    lines = [head, "-" * len(head)]
    for k, s in stats.items():
        share = "-" if s["within_2_sigma_share"] is None else \
            f"{s['within_2_sigma']}/{s['with_sigma']} {100 * s['within_2_sigma_share']:.0f}%"
        goal = ERROR_GOALS.get(k.split(" ")[0] if k.startswith("gap") else k, "")
        lines.append(f"{k:18s} {error_unit(k):>6s} {s['measured']:7d} {s['failed']:6d} {_f(s['mean_abs_error']):>9s} "
                     f"{_f(s['max_abs_error']):>8s} {_f(s['rms_error']):>6s} {share:>12s} "
                     f"{_f(s['sigma_over_rms']):>9s}  {goal}; >= {100 * COVERAGE_GOAL:.0f} % within 2 sigma, "
                     f"sigma/RMS <= {SIGMA_RATIO_GOAL:g}")
    return "\n".join(lines)


def _num(v, unit: str) -> str:
    if v is None:
        return "-"
    return f"{v:.1f}" if unit in ("m2", "px") else f"{v:.3f}"


def flight_lines(record: dict) -> list[str]:
    """The per-flight table's lines of one record: case, figure, truth, measured, error, 1 sigma,
    |error| / sigma, and the focal length the stages used against the true one."""
    c = record["case"]
    site = f"gap {c['gap_m']:g} turn {c['rotation_deg']:g}"
    if record["status"] != "ok":
        return [f"{c['name']:14s} {site:20s} {record['status'].upper()} at {record.get('step', '-')}: "
                f"{record.get('error')}"]
    focal = next((e for e in record["entries"] if e["figure"] == "focal"), None)
    tc = record.get("true_camera") or {}
    fcol = "-"
    if focal is not None and focal["measured"] is not None:
        fcol = (f"{focal['measured']:.1f} vs {tc.get('focal_px') or 0:.1f} px ({focal.get('source')}, nominal "
                f"{tc.get('nominal_focal_px') or 0:.1f}); k1 {_f(focal.get('k1'), '{:+.3f}')} vs "
                f"{_f(tc.get('k1'), '{:+.3f}')}")
    out = []
    for e in record["entries"]:
        name = e["figure"] + (f" {e['building']}" if e.get("building") and e["figure"] != "focal" else "")
        eu = "pt" if not e["relative"] else "%"
        if e["error"] is None:
            out.append(f"{c['name']:14s} {site:20s} {name:16s} {_num(e['truth'], e['unit']):>8s} {'MISSING':>9s}  "
                       f"{e['note']}")
            continue
        ratio = "-" if not e["sigma_err"] else f"{abs(e['error']) / e['sigma_err']:.1f}"
        out.append(f"{c['name']:14s} {site:20s} {name:16s} {_num(e['truth'], e['unit']):>8s} "
                   f"{_num(e['measured'], e['unit']):>9s} {e['error']:+7.2f}{eu:2s} {_num(e['sigma'], e['unit']):>8s} "
                   f"{ratio:>5s}  {fcol if e['figure'] == 'focal' else ''}")
    return out


FLIGHT_HEAD = (f"{'case':14s} {'site':20s} {'figure':16s} {'truth':>8s} {'measured':>9s} {'error':>9s} "
               f"{'1 sigma':>8s} {'|e|/s':>5s}  focal used vs true (source, nominal); k1 vs true")


def sfm_provenance() -> str:
    """Which plugins/sfm ran: its last commit, and whether the working tree differs from it."""
    def git(*args):
        r = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
        return r.stdout.strip()

    last = git("log", "-1", "--format=%h %ci %s", "--", "plugins/sfm")[:120]
    dirty = git("status", "--short", "--", "plugins/sfm").splitlines()
    state = "clean" if not dirty else f"working tree differs: {', '.join(x.strip() for x in dirty)}"
    selfcal = (ROOT / "plugins" / "sfm" / "selfcal.py").exists()
    digest = hashlib.sha256()
    for p in sorted((ROOT / "plugins" / "sfm").glob("*.py")):
        digest.update(p.name.encode() + b"\0" + p.read_bytes())
    return f"HEAD {git('rev-parse', '--short', 'HEAD')}; plugins/sfm last commit {last}; {state}; " \
           f"selfcal.py {'present' if selfcal else 'absent'}; sha256 of plugins/sfm/*.py {digest.hexdigest()[:12]}"


def write_json_atomic(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)


# -- main ------------------------------------------------------------------------------------------


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=20, help="flights per mode")
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--seed", type=int, default=0, help="base seed (each flight has its own from it)")
    ap.add_argument("--jobs", type=int, default=1, choices=(1, 2), help="flights at once")
    ap.add_argument("--resolution", default="480x270", help="rendered video WIDTHxHEIGHT")
    ap.add_argument("--fps", type=float, default=None,
                    help="video frame rate (default: each mode's ingest rate, 2 or 3 frames/s)")
    ap.add_argument("--no-shadows", action="store_true", help="render without sun shadows (faster)")
    ap.add_argument("--budget-s", type=float, default=0.0, help="start no flight after this many seconds (0: none)")
    ap.add_argument("--stop-s", type=float, default=0.0,
                    help="kill the flights still running after this many seconds and report them as cut (0: none)")
    ap.add_argument("--flight-timeout-s", type=float, default=900.0, help="each step of a flight at most this long")
    ap.add_argument("--json", type=Path, help="write the records and statistics here (rewritten after each flight)")
    ap.add_argument("--keep", type=Path, help="keep each flight's folder here (default: a temporary folder, removed)")
    ap.add_argument("--noise", default="field",
                    help="the simulator's noise: field (default), default, none, or a JSON file of NoiseModel fields "
                         "(an ablation: a field term or group turned off)")
    ap.add_argument("--reanalyze", type=Path,
                    help="fly nothing: re-run the stages in --restage (forced, with the code as it is now) on the "
                         "flights kept in this folder by an earlier --keep run of the same --seed and --flights, "
                         "and compare them again (the stages before them are not re-run)")
    ap.add_argument("--restage", nargs="+", default=["roof_area", "roof_layout"],
                    help="--reanalyze: the stages re-run (default: roof_area roof_layout)")
    args = ap.parse_args(argv)
    if args.flights < 1:
        ap.error("--flights must be at least 1")
    if args.noise not in ("field", "default", "none") and not Path(args.noise).is_file():
        ap.error(f"--noise takes field, default, none or a JSON file; {args.noise!r} is none of these")
    if args.reanalyze is not None and not args.reanalyze.is_dir():
        ap.error(f"--reanalyze: {args.reanalyze} is not a folder")
    try:
        args.width_px, args.height_px = (int(x) for x in args.resolution.lower().split("x"))
    except ValueError:
        ap.error(f"--resolution takes WIDTHxHEIGHT, got {args.resolution!r}")
    return args


def main(argv=None) -> int:
    from uvrsab_gcs.ingest import default_fps_hz

    args = parse_args(argv)
    t_start = time.time()
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_coverage_"))
    fps = {m: args.fps or default_fps_hz(m) for m in MODES}
    opts = {"width_px": args.width_px, "height_px": args.height_px, "video_fps": fps, "no_shadows": args.no_shadows,
            "flight_timeout_s": args.flight_timeout_s, "keep": args.keep is not None,
            "noise": str(Path(args.noise).resolve()) if Path(args.noise).is_file() else args.noise,
            "reanalyze": str(args.reanalyze) if args.reanalyze else None, "restage": list(args.restage),
            "deadline_unix": t_start + args.budget_s if args.budget_s > 0 else math.inf,
            "stop_unix": t_start + args.stop_s if args.stop_s > 0 else math.inf}
    cases = [draw_case(m, i, args.seed) for i in range(args.flights) for m in args.modes]
    header = {"started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_start)), "sfm": sfm_provenance(),
              "settings": {"flights_per_mode": args.flights, "modes": args.modes, "seed": args.seed,
                           "jobs": args.jobs, "resolution": args.resolution, "video_fps": fps,
                           "ingest_fps": {m: ingest_rate_hz(m, fps[m]) for m in MODES},
                           "shadows": not args.no_shadows, "budget_s": args.budget_s, "stop_s": args.stop_s,
                           "noise": args.noise, "reanalyze": str(args.reanalyze) if args.reanalyze else None}}
    print(f"bench_coverage: {args.flights} field flights per mode ({', '.join(args.modes)}), seed {args.seed}, "
          f"{args.resolution}, video {', '.join(f'{m} {fps[m]:g}' for m in args.modes)} frames/s, jobs {args.jobs}, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs, work {work}")
    print(f"sfm: {header['sfm']}", flush=True)
    records: list[dict] = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        job = reanalyze_flight if args.reanalyze else run_flight
        futures = [pool.submit(job, c, str(args.reanalyze or work), opts) for c in cases]
        for fut, case in zip(futures, cases):
            try:
                rec = fut.result()
            except Exception as exc:  # a crashed worker is a failed flight
                rec = {"case": case, "status": "failed", "step": "worker", "error": f"{type(exc).__name__}: {exc}"}
            records.append(rec)
            if rec["status"] not in ("not run", "cut"):
                for line in flight_lines(rec):
                    print("  " + line, flush=True)
            if args.json:
                write_json_atomic(args.json, {**header, "records": records, "summary": summarise(records)})
    wall = time.time() - t_start
    stats = summarise(records)
    counts = flight_counts(records)
    print()
    print(f"flights per mode: " + "; ".join(
        f"{m} {c['ok']} analysed of {c['asked']}" + (f", {c['failed']} failed ({c['failed_at']})" if c["failed"] else "")
        + (f", {c['not_run']} not run (--budget-s)" if c["not_run"] else "")
        + (f", {c['cut']} cut unfinished (--stop-s)" if c["cut"] else "") for m, c in counts.items()))
    print(f"errors: gap, roof area and focal in % of the truth, occupancy in points; sigma/RMS: the mean reported "
          f"1 sigma over the observed RMS error")
    print(format_summary(stats))
    print()
    print(FLIGHT_HEAD)
    for r in sorted(records, key=lambda r: (MODES.index(r["case"]["mode"]), r["case"]["index"])):
        if r["status"] != "not run":  # a cut flight is listed as cut
            for line in flight_lines(r):
                print(line)
    print(f"\nwall {wall:.0f} s, load average now {os.getloadavg()[0]:.1f}")
    sfm_now = sfm_provenance()
    header["sfm_at_end"] = sfm_now
    print("sfm unchanged during the run" if sfm_now == header["sfm"] else f"sfm CHANGED during the run, now: {sfm_now}")
    if args.json:
        write_json_atomic(args.json, {**header, "wall_s": wall, "counts": counts, "records": records,
                                      "summary": stats})
        print(f"wrote {args.json}")
    if args.keep is None and not args.reanalyze:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
