"""The inspection report over one or several flight datasets of a site, as plain data.

``build_report(datasets)`` gathers, for each dataset, its capture, sync, flagged frames, every
stage's figures (with unit, uncertainty and method), settings, versions and wall time from
``results.json``, the artefacts the stages wrote (read through their types: the gap, the roof
areas and plan, the occupancy, when present; see ``text.SECTION_ARTEFACT_TYPES``), the findings
of the site brought together across datasets, and the screening indicators (``screening``,
indicative). ``write_report`` writes it as one self-contained HTML file (``page``), its JSON twin
and a CSV of the parameters. The report knows no stage by name: it groups what ``results.json`` holds,
and its distance, roof and mosaic sections appear when their artefacts exist.

What a reader must know is said where the figure is: each figure's provenance (``measured``,
``map``, ``assumed``, ``simulated``) and source; a banner when any input is simulated; a building
height from OSM ``building:levels`` marked *estimated* (the site keeps ``height_estimated``);
every uncertainty as ``VALUE UNIT ± SIGMA UNIT (1 sigma)``, the value rounded to its sigma; m² in
the text (the JSON's unit strings stay as the stages wrote them); an area whose own stage says
it has no confident area shown with that warning and no error bar.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import io
import os
import re
from pathlib import Path
from typing import Iterable

from ..artefacts.base import ArtefactError
from ..artefacts.camera_refined import CameraRefined
from ..artefacts.gap import Gap
from ..artefacts.roof_areas import RoofAreas
from ..dataset import FRAMES_JSON, POSES_JSON, SYNC_JSON, FlightDataset, atomic_write_bytes, dumps
from ..errors import UserError
from .text import (  # noqa: F401 (the report's text helpers, imported from here by its readers)
    HUMAN_UNITS, SECTION_ARTEFACT_TYPES, SECTION_ARTEFACTS, UNIT_SUFFIXES, fmt_pm, fmt_value, human_text, human_unit,
    uncertainty_of)
from .screening import screening_indicators

LOW_SYNC_CONFIDENCE = 0.3


# a stage's note or figure saying its area is not to be trusted as a measurement
NOT_CONFIDENT = re.compile(r"no confident|not confident", re.I)
PROVENANCE_MARKS = {"measured": "", "simulated": "simulated", "map": "from the map", "assumed": "assumed"}
# what each of the project's pictures shows and what to look at in it (a plugin's own picture is
# captioned with its stage's description)
PICTURE_CAPTIONS = {
    "figures/distance_top.png": "Top view of the two facades' points with the fitted planes: the lines L1..Ln "
                                "are the measured gaps; check that each plane lies on its facade.",
    "figures/distance_along_gap.png": "Looking along the gap: the two facades as vertical bands; the gap is the "
                                      "space between the yellow planes at each height.",
    "figures/roof_mask_overlay.jpg": "The frame that shows the roof best (whole roof in view, largest roof share), "
                                     "roof mask tinted: check the tint covers the roof and nothing beside it.",
    "figures/roof_area_mask.jpg": "The frame the roof plan was taken from, measured roof mask tinted: the "
                                  "outline should follow the roof edge all round.",
    "figures/roof_plan.png": "The measured roof plan (north up) with edge lengths and area: compare its shape "
                             "with the building.",
    "figures/nse_overlay.jpg": "The roof mosaic with the rooftop objects found (red) inside the roof outline "
                               "(green): check every tank, AC unit or panel is red and little else is.",
    "figures/roof_layout_overlay.jpg": "Roof layout: roof tinted green, objects red with their boxes; the "
                                       "occupancy is the red area over the roof area.",
    "figures/vegetation_overlay.jpg": "The frame with the most vegetation (left) and its vegetation mask "
                                      "(magenta, right): check the mask keeps to trees and grass.",
    "figures/stitch_mosaic.jpg": "The stitched roof mosaic (largest piece): look for doubled edges or tears, "
                                 "which mean the frames were placed wrong.",
    "figures/sfm_cloud.png": "Top view of the reconstructed point cloud with the camera centres: the roof and "
                             "walls should be sharp, the cameras on the flown track.",
}


def _sha256(path: Path) -> str | None:
    try:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    except OSError:
        return None


def _stage_descriptions() -> dict[str, str]:
    try:
        from ..stages import discover_stages

        return {n: s.description for n, s in discover_stages()[0].items()}
    except Exception:  # the report is written even when a plugin is broken
        return {}


def parameter_rows(ds_entry: dict, descriptions: dict[str, str]) -> list[dict]:
    """One row per figure of every stage: value, unit, uncertainty, method, meaning."""
    rows = []
    for st in ds_entry["stages"]:
        figs = st["figures"]
        method_fig = figs.get("method")
        method = (str(method_fig.get("value")) if method_fig else "") or descriptions.get(st["stage"], "") \
            or f"stage {st['stage']}"
        for name, f in figs.items():
            if not isinstance(f, dict):
                continue
            unc = uncertainty_of(name, figs)
            rows.append({
                "dataset": ds_entry["name"], "mode": ds_entry["mode"], "stage": st["stage"], "parameter": name,
                "value": f.get("value"), "unit": f.get("unit", ""),
                "uncertainty": unc.get("value") if unc else None, "method": method,
                "description": f.get("description", ""),
                "provenance": f.get("provenance") or "measured", "source": f.get("source") or "",
            })
    return rows


def _frames_flagged(ds: FlightDataset) -> list[dict]:
    if not ds.has(FRAMES_JSON):
        return []
    entries = ds.read_json(FRAMES_JSON).get("frames", [])
    reasons: dict[str, list[int]] = {}
    for e in entries:
        if not e.get("kept", True):
            reasons.setdefault(e.get("reason") or "rejected", []).append(e.get("index"))
    return [{"reason": r, "count": len(ix), "frames": ix[:20]} for r, ix in reasons.items()]


def _sources(capture: dict) -> list[dict]:
    out = []
    for kind, path in (capture.get("sources") or {}).items():
        if kind.endswith("_format") or not isinstance(path, str):
            continue
        p = Path(path)
        out.append({"kind": kind, "path": path, "bytes": p.stat().st_size if p.is_file() else None,
                    "sha256": _sha256(p) if p.is_file() else None})
    return out


def _track(ds: FlightDataset) -> list[list[float]]:
    if not ds.has(POSES_JSON):
        return []
    return [[p["east_m"], p["north_m"]] for p in ds.read_json(POSES_JSON).get("poses", [])
            if p.get("east_m") is not None and p.get("north_m") is not None]


def camera_record(ds: FlightDataset) -> dict | None:
    """The camera the figures were measured with: the nominal one that ingest wrote (its values and
    where each came from) and what the sfm stage made of it (``sfm/camera_refined.json``: refined,
    calibrated or the nominal kept, and why), or None for a dataset without a camera file."""
    if not ds.has("camera.json"):
        return None
    nominal = ds.read_json("camera.json")
    K = nominal.get("K") or [[None, 0, None], [0, None, None]]
    record = {"name": nominal.get("name"), "calibrated": bool(nominal.get("calibrated")),
              "sources": nominal.get("sources") or {},
              "nominal": {"focal_px": K[0][0], "cx_px": K[0][2], "cy_px": K[1][2],
                          "distortion": nominal.get("distortion"),
                          "frame_size_px": [nominal.get("frame_width_px"), nominal.get("frame_height_px")]},
              "used": None, "note": None}
    if CameraRefined.exists(ds):
        try:
            r = CameraRefined.load(ds)
        except ArtefactError as exc:
            record["note"] = str(exc)
            return record
        record["used"] = {"intrinsics_source": r.intrinsics_source, "focal_px": r.focal_px,
                          "focal_sigma_px": r.focal_sigma_px, "focal_change_pct": r.focal_change_pct,
                          "cx_px": r.cx_px, "cy_px": r.cy_px, "k1": r.k1, "k2": r.k2, "p1": r.p1, "p2": r.p2,
                          "degenerate_reason": r.degenerate_reason, "camera_model": r.camera_model}
    return record


def dataset_entry(ds: FlightDataset) -> dict:
    """Everything the report says about one dataset, as plain data."""
    results = ds.read_results()
    capture = ds.capture
    stages = []
    for name, e in results.get("stages", {}).items():
        stages.append({
            "stage": name, "status": e.get("status"), "error": e.get("error"),
            "figures": e.get("figures", {}), "settings": e.get("settings", {}),
            "inputs": sorted(e.get("inputs", {})), "pictures": [p for p in e.get("pictures", []) if ds.has(p)],
            "wall_s": e.get("wall_s"), "versions": e.get("versions", {}), "notes": e.get("notes", []),
            "fix": e.get("fix"),
        })
    artefacts, artefact_notes = {}, []
    for kinds in SECTION_ARTEFACT_TYPES.values():
        for kind in kinds:
            if kind.exists(ds):
                artefacts[kind.FILE], note = kind.read_keys(ds)
                if note:
                    artefact_notes.append(note)
    sync = ds.read_json(SYNC_JSON) if ds.has(SYNC_JSON) else None
    producers = {n: a.get("by") for n, a in ds.artefacts().items()}
    return {
        "name": ds.root.name if ds.root.name != "dataset" else f"{ds.root.parent.name}/{ds.root.name}",
        "path": str(ds.root), "mode": capture.get("mode"), "buildings": capture.get("buildings") or [],
        "site": (capture.get("site") or {}).get("name"),
        "camera": (capture.get("camera") or {}).get("name"), "camera_model": camera_record(ds),
        "capture": {k: v for k, v in capture.items() if k not in ("site", "mission")},
        "sources": _sources(capture), "ingest": capture.get("ingest"),
        "sync": {k: sync.get(k) for k in ("offset_s", "method", "confidence")} if sync else None,
        "frames": len(ds.frames()) if ds.has(FRAMES_JSON) else 0,
        "frames_flagged": _frames_flagged(ds), "track_enu": _track(ds),
        "stages": stages, "artefacts": artefacts, "producers": producers, "artefact_notes": artefact_notes,
    }


def _per_building(ds_entry: dict, name: str) -> list[tuple[str, str | None, dict]]:
    """(stage, building or None, figures) for every ok stage's figure ``name`` or ``BUILDING.name``
    (a stage that measures several buildings prefixes the others' figures with their names)."""
    out = []
    for st in ds_entry["stages"]:
        if st["status"] != "ok":
            continue
        for key in st["figures"]:
            prefix, dot, rest = key.rpartition(".")
            if rest == name and isinstance(st["figures"][key], dict):
                out.append((st["stage"], prefix if dot else None, st["figures"]))
    return out


def _value(figures: dict, building: str | None, name: str):
    f = figures.get(f"{building}.{name}" if building else name)
    return f.get("value") if isinstance(f, dict) else None


def _figure(figures: dict, building: str | None, name: str) -> dict:
    f = figures.get(f"{building}.{name}" if building else name)
    return f if isinstance(f, dict) else {}


def _stage_of(entry: dict, name: str) -> dict:
    return next((st for st in entry["stages"] if st["stage"] == name), {"notes": [], "figures": {}})


def _related_notes(entry: dict, stage: str, subject: list[str], pattern: re.Pattern) -> list[str]:
    """The stage's notes matching ``pattern`` that are about ``subject``: a note that names one of
    the subject's buildings, or that names none of the dataset's buildings (about the whole flight)."""
    names = [str(b) for b in entry["buildings"]]
    out = []
    for note in _stage_of(entry, stage).get("notes") or []:
        if not pattern.search(str(note)):
            continue
        named = [b for b in names if re.search(rf"(?<![\w]){re.escape(b)}(?![\w])", str(note))]
        if not named or any(b in named for b in subject):
            out.append(human_text(note))
    return out


def _confident(figs: dict, building: str | None, base: str) -> bool | None:
    """False when the stage says so in a figure (``BASE_confident`` or ``confident``)."""
    for key in (f"{base}_confident", "confident"):
        v = _value(figs, building, key)
        if v is not None:
            return str(v).lower() not in ("false", "no", "0")
    return None


def _finding(kind: str, subject: list, value_fig: dict, unit: str, sigma, entry: dict | None, stage: str | None,
             **extra) -> dict:
    prov = value_fig.get("provenance") or "measured"
    marks = [PROVENANCE_MARKS[prov]] if PROVENANCE_MARKS.get(prov) else []
    out = {"kind": kind, "subject": subject, "dataset": entry["name"] if entry else None,
           "value": value_fig.get("value"), "unit": unit, "uncertainty": sigma,
           "uncertainty_unit": unit if sigma is not None else None,
           "provenance": prov, "figure_source": value_fig.get("source") or "", "marks": marks,
           "confident": True, "warnings": [],
           "mode": entry["mode"] if entry else None,
           "source": f"{entry['name']} ({entry['mode']})" if entry else "site file", "stage": stage}
    out.update(extra)
    return out


def finding_text(f: dict) -> str:
    """The finding's value as the report writes it: with its unit and 1 sigma, or the reason it
    has none (an area its stage calls not confident)."""
    unit = "" if f["unit"] in ("ratio", "") else f["unit"]
    if f.get("shape_class"):
        return f"shape {f['shape_class']}, re-entrant ratio {fmt_value(f['value'])}"
    if f.get("uncertainty") is not None and f.get("confident", True):
        return fmt_pm(f["value"], f["uncertainty"], unit)
    text = fmt_value(f["value"], unit)
    if not f.get("confident", True):
        text += " (no confident area: no 1 sigma given)"
    return text


def findings(entries: list[dict], heights: dict[str, dict] | None = None) -> list[dict]:
    """The site's findings across datasets: each gap, roof plan and occupancy, with where it came
    from (provenance, source) and what it rests on; then the building heights the screening
    uses (from the site file: a map, marked *estimated* when from OSM storeys)."""
    out = []
    for e in entries:
        dist = e["artefacts"].get(Gap.FILE) or {}
        for stage, _, figs in _per_building(e, "gap_m")[:1]:
            pair = list(dist.get("between") or e["buildings"][:2])
            out.append(_finding("gap", pair, _figure(figs, None, "gap_m"), "m", _value(figs, None, "uncertainty_m"),
                                e, stage))
        roof = e["artefacts"].get(RoofAreas.FILE) or {}
        main = roof.get("main") if isinstance(roof, dict) else None
        for stage, building, figs in _per_building(e, "area_m2"):
            who = [building] if building else ([main] if main else e["buildings"])
            f = _finding("roof area", who, _figure(figs, building, "area_m2"), "m²",
                         _value(figs, building, "area_uncertainty_m2"), e, stage,
                         figure=f"{building}.area_m2" if building else "area_m2")
            doubts = _related_notes(e, stage, [str(b) for b in who], NOT_CONFIDENT)
            if _confident(figs, building, "area") is False or doubts:
                f["confident"] = False
                f["uncertainty_stage"] = f["uncertainty"]
                f["uncertainty"] = f["uncertainty_unit"] = None
                f["warnings"] = doubts or ["the stage marks this area as not confident"]
                f["marks"].append("not confident")
            out.append(f)
            ratio = _value(figs, building, "reentrant_ratio")
            shape = _value(figs, building, "shape_class")
            if ratio is not None or shape is not None:
                out.append(_finding("plan", who, _figure(figs, building, "reentrant_ratio"), "ratio", None, e, stage,
                                    shape_class=shape))
        for stage, building, figs in _per_building(e, "occupancy_pct"):
            out.append(_finding("occupancy", [building] if building else e["buildings"],
                                _figure(figs, building, "occupancy_pct"), "%",
                                _value(figs, building, "occupancy_uncertainty_pct"), e, stage))
    chosen = list(dict.fromkeys(b for e in entries for b in e["buildings"]))
    for name in chosen:
        h = (heights or {}).get(name)
        if not h:
            continue
        fig = {"value": h["height_m"], "provenance": "map", "source": h["source"]}
        f = _finding("building height", [name], fig, "m", None, None, None)
        f["marks"] = ["estimated"] if h["estimated"] else ["from the map"]
        out.append(f)
    for f in out:
        f["text"] = finding_text(f)
    return out


def height_records(datasets: list[FlightDataset]) -> dict[str, dict]:
    """Each building's height from the site file, with where it came from: ``estimated`` when the
    site has it from OSM ``building:levels`` (storeys x a storey height), else the file's
    ``height_m`` (a map's value: not measured by the flights either)."""
    for ds in datasets:
        site = ds.site()
        if site is not None:
            return {n: {"height_m": b.height_m, "estimated": bool(b.height_estimated),
                        "source": ("site file: estimated from OSM building:levels x storey height"
                                   if b.height_estimated else "site file: height_m (a map, not measured)")}
                    for n, b in site.buildings.items()}
    return {}


def _heights(datasets: list[FlightDataset]) -> dict[str, float]:
    return {n: h["height_m"] for n, h in height_records(datasets).items()}


def simulated_inputs(entries: list[dict]) -> list[dict]:
    """The datasets whose inputs are simulated: the capture says so (``capture["simulated"]``,
    set by ingest from the simulator's marker), or a figure is published as ``simulated``."""
    out = []
    for e in entries:
        why = e["capture"].get("simulated")
        figs = [f"{st['stage']}.{k}" for st in e["stages"] for k, f in st["figures"].items()
                if isinstance(f, dict) and f.get("provenance") == "simulated"]
        if why or figs:
            out.append({"dataset": e["name"], "simulated": why if isinstance(why, str) else (bool(why) or None),
                        "figures_simulated": len(figs)})
    return out


def warnings(entry: dict) -> list[str]:
    out = []
    out.extend(entry.get("artefact_notes") or [])
    if entry["capture"].get("simulated"):
        out.append(f"simulated flight ({entry['capture']['simulated']}): its figures measure the method on "
                   "simulated imagery and log, not a real building")
    for st in entry["stages"]:
        if st["status"] in ("failed", "blocked"):
            fix = st.get("fix")
            out.append(f"stage {st['stage']} {st['status']}: {human_text(st['error'])}" + (f" ({fix})" if fix and
                       fix not in str(st["error"]) else ""))
        for note in st["notes"]:
            out.append(f"stage {st['stage']}: {human_text(note)}")
    for fl in entry["frames_flagged"]:
        out.append(f"{fl['count']} frame(s) left out: {fl['reason']}")
    sync = entry["sync"]
    if sync and sync.get("confidence") is not None and sync["confidence"] < LOW_SYNC_CONFIDENCE:
        out.append(f"time sync confidence {sync['confidence']:.2f} is low ({sync.get('method')}): "
                   "check the offset before trusting positions")
    if not entry["stages"]:
        out.append("no stage has run on this dataset yet (uvrsab analyze DATASET)")
    return out


def build_report(datasets: FlightDataset | Iterable[FlightDataset]) -> dict:
    """The report's content as plain data (see the module doc)."""
    dss = [datasets] if isinstance(datasets, FlightDataset) else list(datasets)
    if not dss:
        raise UserError("give at least one flight dataset")
    descriptions = _stage_descriptions()
    entries = [dataset_entry(ds) for ds in dss]
    for e in entries:  # one line per picture saying what to look at
        for st in e["stages"]:
            st["captions"] = {p: picture_caption(p, st["stage"], descriptions.get(st["stage"], ""))
                              for p in st["pictures"]}
    records = height_records(dss)
    heights = {n: h["height_m"] for n, h in records.items()}
    found = findings(entries, records)
    sites = sorted({e["site"] for e in entries if e["site"]})
    rows = [r for e in entries for r in parameter_rows(e, descriptions)]
    doubtful = {(f["dataset"], f["stage"], f["figure"]): f["warnings"] for f in found
                if not f.get("confident", True) and f.get("figure")}
    for r in rows:  # an area its stage calls not confident: its 1 sigma is not shown as one
        why = doubtful.get((r["dataset"], r["stage"], r["parameter"]))
        if why is not None:
            r["confident"], r["warnings"] = False, why
    report = {
        "title": f"Inspection report: {', '.join(sites) or 'flights'}",
        "generated_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "sites": sites, "datasets": entries, "findings": found,
        "screening": screening_indicators([f for f in found if f["kind"] != "building height"], heights,
                                          "site file (heights are not measured by the flights)",
                                          estimated={n for n, h in records.items() if h["estimated"]}),
        "parameters": rows,
        "warnings": {e["name"]: warnings(e) for e in entries},
        "heights_m": heights,
        "heights": records,
        "simulated": simulated_inputs(entries),
    }
    if len(sites) > 1:
        report["warnings"]["(all)"] = [f"the datasets are of different sites: {', '.join(sites)}"]
    # the single-dataset view kept at the top level (``uvrsab report DS --json``)
    report.update({"dataset": entries[0]["path"], "capture": entries[0]["capture"], "stages": entries[0]["stages"]})
    return report


def picture_caption(picture: str, stage: str, description: str = "") -> str:
    """One line saying what the picture shows and what to look at (never its file path)."""
    if picture in PICTURE_CAPTIONS:
        return PICTURE_CAPTIONS[picture]
    return f"{stage}: {human_text(description)}" if description else f"a picture of stage {stage}"


def parameters_csv(report: dict) -> str:
    buf = io.StringIO()
    cols = ["dataset", "mode", "stage", "parameter", "value", "unit", "uncertainty", "method", "description",
            "provenance", "source"]
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in report["parameters"]:
        w.writerow({k: r.get(k) if not isinstance(r.get(k), (list, dict)) else fmt_value(r.get(k)) for k in cols})
    return buf.getvalue()


def default_report_path(datasets: list[FlightDataset]) -> Path:
    """One dataset: ``DATASET/report.html``; several: ``report.html`` in the folder they share."""
    if len(datasets) == 1:
        return datasets[0].root / "report.html"
    common = Path(os.path.commonpath([str(d.root.resolve()) for d in datasets]))
    return common / "report.html"


def write_report(datasets: FlightDataset | Iterable[FlightDataset], out_html: Path | None = None
                 ) -> tuple[Path, Path, dict]:
    """Write ``report.html``, ``report.json`` and ``report.csv`` (the parameters); returns the HTML
    and JSON paths and the data."""
    from .page import render_html

    dss = [datasets] if isinstance(datasets, FlightDataset) else list(datasets)
    if not dss:
        raise UserError("give at least one flight dataset")
    html_path = Path(out_html) if out_html else default_report_path(dss)
    if html_path.suffix.lower() not in (".html", ".htm"):
        raise UserError("the report is an HTML file: give --out a name ending in .html", html_path)
    if not html_path.parent.is_dir():
        raise UserError("the folder for the report does not exist", html_path.parent)
    report = build_report(dss)
    json_path = html_path.with_suffix(".json")
    csv_path = html_path.with_suffix(".csv")
    report["files"] = {"html": str(html_path), "json": str(json_path), "csv": str(csv_path)}
    _write_files(dss, {html_path: render_html(report, dss).encode(), json_path: dumps(report).encode(),
                       csv_path: parameters_csv(report).encode()})
    return html_path, json_path, report


def _write_files(dss: list[FlightDataset], files: dict[Path, bytes]) -> None:
    """A one-dataset report in its dataset's root goes through the dataset (artefacts made by
    ``report``); elsewhere (a site's report over several flights, ``--out``) atomic files."""
    inside = len(dss) == 1 and all(p.parent.resolve() == dss[0].root.resolve() for p in files)
    for path, data in files.items():
        if inside:
            dss[0].write_bytes(path.name, data, by="report")
        else:
            atomic_write_bytes(path, data)
