"""The inspection report over one or several flight datasets of a site, as plain data.

``build_report(datasets)`` gathers, for each dataset, its capture, sync, flagged frames, every
stage's figures (with unit, uncertainty and method), settings, versions and wall time from
``results.json``, the artefacts the stages wrote (``distance.json``, ``roof_area.json``,
``roof_plan.geojson``, ``roof_layout.json`` when present), the findings of the site brought
together across datasets, and the screening indicators (``uvrsab_gcs.screening``, indicative).
``write_report`` writes it as one self-contained HTML file (``report_html``), its JSON twin and a
CSV of the parameters. The report knows no stage by name: it groups what ``results.json`` holds,
and its distance, roof and mosaic sections appear when their artefacts exist.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import io
import os
from pathlib import Path
from typing import Iterable

from .dataset import FlightDataset, atomic_write_bytes, dumps
from .errors import UserError
from .screening import screening_indicators

# the artefacts a section is built on (the contracts of the stages that write them)
SECTION_ARTEFACTS = {
    "distance": ("distance.json",),
    "roof": ("roof_area.json", "roof_plan.geojson"),
    "mosaic": ("roof_layout.json",),
}
UNIT_SUFFIXES = ("_m2", "_px", "_pct", "_deg", "_s", "_m")
LOW_SYNC_CONFIDENCE = 0.3


def fmt_value(value, unit: str = "") -> str:
    """A value as a person writes it: numbers rounded to what they mean, lists joined, no reprs."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value != value:  # NaN
            return "—"
        a = abs(value)
        if a >= 1000:
            text = f"{value:.0f}"
        elif a >= 100:
            text = f"{value:.1f}"
        elif a >= 1:
            text = f"{value:.3f}".rstrip("0").rstrip(".")
        else:
            text = f"{value:.3g}"
        return f"{text} {unit}".strip() if unit else text
    if isinstance(value, (list, tuple)):
        return ", ".join(fmt_value(v) for v in value)
    if isinstance(value, dict):
        return "; ".join(f"{k}: {fmt_value(v)}" for k, v in value.items())
    return f"{value} {unit}".strip() if unit else str(value)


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
        from .stages import discover_stages

        return {n: s.description for n, s in discover_stages()[0].items()}
    except Exception:  # the report is written even when a plugin is broken
        return {}


def _split_unit(name: str) -> tuple[str, str]:
    for suffix in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)], suffix
    return name, ""


def uncertainty_of(name: str, figures: dict) -> dict | None:
    """The figure that is ``name``'s uncertainty: ``BASE_uncertainty_UNIT``, else the stage's one
    ``uncertainty_UNIT`` for the first figure with that unit."""
    base, suffix = _split_unit(name)
    if "uncertainty" in base:
        return None
    own = figures.get(f"{base}_uncertainty{suffix}")
    if own is not None:
        return own
    shared = figures.get(f"uncertainty{suffix}")
    if shared is not None and suffix:
        first = next((n for n in figures if _split_unit(n)[1] == suffix and "uncertainty" not in n), None)
        if first == name:
            return shared
    return None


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
            })
    return rows


def _frames_flagged(ds: FlightDataset) -> list[dict]:
    if not ds.has("frames.json"):
        return []
    entries = ds.read_json("frames.json").get("frames", [])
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
    if not ds.has("poses.json"):
        return []
    return [[p["east_m"], p["north_m"]] for p in ds.read_json("poses.json").get("poses", [])
            if p.get("east_m") is not None and p.get("north_m") is not None]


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
        })
    artefacts = {}
    for names in SECTION_ARTEFACTS.values():
        for n in names:
            if ds.has(n):
                try:
                    artefacts[n] = ds.read_json(n)
                except (ValueError, UserError):
                    artefacts[n] = None
    sync = ds.read_json("sync.json") if ds.has("sync.json") else None
    producers = {n: a.get("by") for n, a in ds.artefacts().items()}
    return {
        "name": ds.root.name if ds.root.name != "dataset" else f"{ds.root.parent.name}/{ds.root.name}",
        "path": str(ds.root), "mode": capture.get("mode"), "buildings": capture.get("buildings") or [],
        "site": (capture.get("site") or {}).get("name"),
        "camera": (capture.get("camera") or {}).get("name"),
        "capture": {k: v for k, v in capture.items() if k not in ("site", "mission")},
        "sources": _sources(capture), "ingest": capture.get("ingest"),
        "sync": {k: sync.get(k) for k in ("offset_s", "method", "confidence")} if sync else None,
        "frames": len(ds.frames()) if ds.has("frames.json") else 0,
        "frames_flagged": _frames_flagged(ds), "track_enu": _track(ds),
        "stages": stages, "artefacts": artefacts, "producers": producers,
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


def findings(entries: list[dict]) -> list[dict]:
    """The site's findings across datasets: each gap, roof plan and occupancy, with where it came from."""
    out = []
    for e in entries:
        src = f"{e['name']} ({e['mode']})"
        dist = e["artefacts"].get("distance.json") or {}
        for stage, _, figs in _per_building(e, "gap_m")[:1]:
            pair = list(dist.get("between") or e["buildings"][:2])
            out.append({"kind": "gap", "subject": pair, "value": _value(figs, None, "gap_m"), "unit": "m",
                        "uncertainty": _value(figs, None, "uncertainty_m"), "mode": e["mode"], "source": src,
                        "stage": stage})
        roof = e["artefacts"].get("roof_area.json") or {}
        main = roof.get("main") if isinstance(roof, dict) else None
        for stage, building, figs in _per_building(e, "area_m2"):
            who = [building] if building else ([main] if main else e["buildings"])
            out.append({"kind": "roof area", "subject": who, "value": _value(figs, building, "area_m2"),
                        "unit": "m²", "uncertainty": _value(figs, building, "area_uncertainty_m2"),
                        "mode": e["mode"], "source": src, "stage": stage})
            ratio = _value(figs, building, "reentrant_ratio")
            shape = _value(figs, building, "shape_class")
            if ratio is not None or shape is not None:
                out.append({"kind": "plan", "subject": who, "value": ratio, "unit": "ratio", "shape_class": shape,
                            "mode": e["mode"], "source": src, "stage": stage})
        for stage, building, figs in _per_building(e, "occupancy_pct"):
            out.append({"kind": "occupancy", "subject": [building] if building else e["buildings"],
                        "value": _value(figs, building, "occupancy_pct"), "unit": "%", "uncertainty": None,
                        "mode": e["mode"], "source": src, "stage": stage})
    return out


def _heights(datasets: list[FlightDataset]) -> dict[str, float]:
    for ds in datasets:
        site = ds.site()
        if site is not None:
            return {n: b.height_m for n, b in site.buildings.items()}
    return {}


def warnings(entry: dict) -> list[str]:
    out = []
    for st in entry["stages"]:
        if st["status"] in ("failed", "blocked"):
            out.append(f"stage {st['stage']} {st['status']}: {st['error']}")
        for note in st["notes"]:
            out.append(f"stage {st['stage']}: {note}")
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
    found = findings(entries)
    heights = _heights(dss)
    sites = sorted({e["site"] for e in entries if e["site"]})
    rows = [r for e in entries for r in parameter_rows(e, descriptions)]
    report = {
        "title": f"Inspection report: {', '.join(sites) or 'flights'}",
        "generated_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "sites": sites, "datasets": entries, "findings": found,
        "screening": screening_indicators(found, heights, "site file (heights are not measured by the flights)"),
        "parameters": rows,
        "warnings": {e["name"]: warnings(e) for e in entries},
        "heights_m": heights,
    }
    if len(sites) > 1:
        report["warnings"]["(all)"] = [f"the datasets are of different sites: {', '.join(sites)}"]
    # the single-dataset view kept at the top level (``uvrsab report DS --json``)
    report.update({"dataset": entries[0]["path"], "capture": entries[0]["capture"], "stages": entries[0]["stages"]})
    return report


def parameters_csv(report: dict) -> str:
    buf = io.StringIO()
    cols = ["dataset", "mode", "stage", "parameter", "value", "unit", "uncertainty", "method", "description"]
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
    from .report_html import render_html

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
