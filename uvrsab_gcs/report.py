"""The report: every figure in ``results.json`` with its unit, the stage's settings and inputs,
and its pictures, as one self-contained HTML file (pictures embedded) and a JSON copy."""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .dataset import FlightDataset, atomic_write_bytes, atomic_write_json

_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:72em;color:#222}
h1{font-size:1.5em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left}
th{background:#f3f3f3}.ok{color:#070}.failed,.blocked{color:#b00}.skipped,.not-applicable{color:#777}
img{max-width:100%;border:1px solid #ccc;margin:.3em 0}code{font-size:.9em}"""


def build_report(dataset: FlightDataset) -> dict:
    """The report's content as plain data: capture info and, per stage, status, figures, pictures."""
    results = dataset.read_results()
    capture = {k: v for k, v in dataset.capture.items() if k not in ("site", "mission")}
    stages = []
    for name, e in results.get("stages", {}).items():
        stages.append({
            "stage": name, "status": e.get("status"), "error": e.get("error"),
            "figures": e.get("figures", {}), "settings": e.get("settings", {}),
            "inputs": sorted(e.get("inputs", {})), "pictures": [p for p in e.get("pictures", [])
                                                             if dataset.has(p)],
            "wall_s": e.get("wall_s"), "versions": e.get("versions", {}), "notes": e.get("notes", []),
        })
    return {"dataset": str(dataset.root), "capture": capture, "stages": stages}


def render_html(report: dict, dataset: FlightDataset) -> str:
    esc = html.escape
    cap = report["capture"]
    parts = [f"<!doctype html><meta charset='utf-8'><title>uvrsab report</title><style>{_CSS}</style>",
             f"<h1>uvrsab report: {esc(Path(report['dataset']).name)}</h1>",
             "<table>" + "".join(f"<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>" for k, v in cap.items())
             + "</table>"]
    if not report["stages"]:
        parts.append("<p>No stage has run on this dataset yet (<code>uvrsab analyze DATASET</code>).</p>")
    for st in report["stages"]:
        status = st["status"] or "?"
        parts.append(f"<h2>{esc(st['stage'])} <span class='{esc(status)}'>{esc(status)}</span></h2>")
        if st["error"]:
            parts.append(f"<p class='{esc(status)}'>{esc(st['error'])}</p>")
        if st["figures"]:
            rows = "".join(
                f"<tr><td>{esc(k)}</td><td>{esc(str(f.get('value')))}</td><td>{esc(f.get('unit', ''))}</td>"
                f"<td>{esc(f.get('description', ''))}</td></tr>" for k, f in st["figures"].items())
            parts.append(f"<table><tr><th>figure</th><th>value</th><th>unit</th><th>meaning</th></tr>{rows}</table>")
        meta = {"settings": st["settings"], "inputs": ", ".join(st["inputs"]), "wall time (s)": st["wall_s"],
                "versions": st["versions"]}
        parts.append("<table>" + "".join(f"<tr><th>{esc(k)}</th><td><code>{esc(str(v))}</code></td></tr>"
                                         for k, v in meta.items()) + "</table>")
        for note in st["notes"]:
            parts.append(f"<p>note: {esc(note)}</p>")
        for pic in st["pictures"]:
            data = base64.b64encode(dataset.path(pic).read_bytes()).decode()
            mime = "image/jpeg" if pic.lower().endswith((".jpg", ".jpeg")) else "image/png"
            parts.append(f"<figure><img src='data:{mime};base64,{data}' alt='{esc(pic)}'>"
                         f"<figcaption>{esc(pic)}</figcaption></figure>")
    return "\n".join(parts)


def write_report(dataset: FlightDataset, out_html: Path | None = None) -> tuple[Path, Path, dict]:
    """Write ``report.html`` and ``report.json`` (default: in the dataset); returns both paths and the data."""
    report = build_report(dataset)
    html_path = Path(out_html) if out_html else dataset.root / "report.html"
    json_path = html_path.with_suffix(".json")
    atomic_write_bytes(html_path, render_html(report, dataset).encode())
    atomic_write_json(json_path, report)
    return html_path, json_path, report
